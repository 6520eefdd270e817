/* The v1 API from the page: one fetch wrapper, the API key, and the form that asks for it.
 *
 * With SHADOWGT_API_KEYS set the API wants a key on every /v1 call: the page keeps it in
 * localStorage and sends it as X-API-Key. <img>, <canvas> and downloads cannot send a
 * header, so with a key their files are fetched and handed over as blob: URLs.
 */
import {$} from "./dom.js";

const KEY_STORAGE = "shadowgt.apiKey";
export const apiKey = () => localStorage.getItem(KEY_STORAGE) || "";

export function authHeaders() {
  return apiKey() ? {"X-API-Key": apiKey()} : {};
}

/** {ok, status, data, headers}: data is the parsed JSON body (or {detail: text} when it is not JSON). */
export async function api(method, url, body) {
  const opts = {method, headers: authHeaders()};
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(url, opts);
  if (r.status === 401) showKeyForm("This service needs an API key.");
  let data = null;
  const text = await r.text();
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = {detail: text}; }
  return {ok: r.ok, status: r.status, data, headers: r.headers};
}

/** A URL an <img> can load: the URL itself, or with an API key a blob: URL of the file. */
export async function fileSrc(url) {
  if (!apiKey() || !url) return url;
  const r = await fetch(url, {headers: authHeaders()});
  if (!r.ok) throw new Error(`cannot load ${url}: HTTP ${r.status}`);
  return URL.createObjectURL(await r.blob());
}

function showKeyForm(msg) {
  const f = $("#key-form");
  // Several calls start at once and each 401 lands here: only the first may fill the
  // field, or a late one wipes the key the user is typing.
  if (f.hidden) $("#api-key").value = apiKey();
  f.hidden = false;
  $("#key-toggle").hidden = false;
  $("#key-msg").textContent = msg || "";
}

/** The "API key" link only where it means something: the service has keys (GET /healthz says), or a key is kept. */
export async function showKeyLinkIfNeeded() {
  let needed = !!apiKey();
  if (!needed) {
    try {
      const r = await fetch("/healthz");
      needed = !!(await r.json()).api_keys;
    } catch (e) { needed = true; }  // cannot tell: offer it
  }
  $("#key-toggle").hidden = !needed;
}

export function wireKeyForm() {
  $("#key-toggle").addEventListener("click", (ev) => { ev.preventDefault(); $("#key-form").hidden ? showKeyForm("") : ($("#key-form").hidden = true); });
  $("#key-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const k = $("#api-key").value.trim();
    if (k) localStorage.setItem(KEY_STORAGE, k); else localStorage.removeItem(KEY_STORAGE);
    location.reload();
  });
}
