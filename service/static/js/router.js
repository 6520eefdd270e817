/* The page's two views by URL: "/" (the form) and "/jobs/<id>" ("/?job=<id>" too), so a job page
 * can be bookmarked and reloaded. The router only moves the URL; main.js says what a route shows. */

let onRouteChange = () => {};

/** What to do when the URL changes (main.js shows the view). */
export function onRoute(fn) {
  onRouteChange = fn;
}

export function jobIdFromUrl() {
  const m = /^\/jobs\/([0-9a-f]{32})\/?$/.exec(location.pathname);
  if (m) return m[1];
  return new URLSearchParams(location.search).get("job");
}

export function navigate(url) {
  if (url !== location.pathname + location.search + location.hash) history.pushState({}, "", url);
  onRouteChange();
  window.scrollTo(0, 0);
}

/** Links marked data-nav move within the page; back and forward follow. */
export function wireRouter() {
  document.addEventListener("click", (ev) => {
    const a = ev.target.closest("a[data-nav]");
    if (!a || ev.metaKey || ev.ctrlKey || ev.shiftKey || ev.button !== 0) return;
    ev.preventDefault();
    navigate(a.getAttribute("href"));
  });
  window.addEventListener("popstate", () => onRouteChange());
}

