/* Small pure helpers: timing, formatting, and dotted paths into plain objects. */

export function debounce(fn, ms) {
  let t = null;
  return (...args) => { clearTimeout(t); t = setTimeout(() => fn(...args), ms); };
}

export function fmtDuration(s) {
  if (!isFinite(s)) return "–";
  s = Math.max(0, Math.round(s));
  if (s < 60) return `${s} s`;
  const m = Math.floor(s / 60), h = Math.floor(m / 60), d = Math.floor(h / 24);
  if (d > 0) return `${d} d ${h % 24} h`;
  if (h > 0) return `${h} h ${m % 60} min`;
  return `${m} min ${s % 60} s`;
}

export function fmtWhen(iso) {
  if (!iso) return "–";
  const d = new Date(iso);
  return isNaN(d) ? iso : d.toLocaleString(undefined, {dateStyle: "short", timeStyle: "medium"});
}

export function localClock(timeLocal) {  // "2012-06-23T15:04:00-05:00" -> "06-23 15:04:00"
  return timeLocal ? timeLocal.slice(5, 19).replace("T", " ") : "";
}

export function getPath(obj, path) {
  return path.split(".").reduce((o, k) => (o == null ? undefined : o[k]), obj);
}

export function setPath(obj, path, value) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k] ??= {};
  o[keys[keys.length - 1]] = value;
}

export function deletePath(obj, path) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) { if (o == null || typeof o !== "object") return; o = o[k]; }
  if (o && typeof o === "object") delete o[keys[keys.length - 1]];
}

export function pruneEmpty(o) {
  if (!o || typeof o !== "object" || Array.isArray(o)) return o;
  for (const [k, v] of Object.entries(o)) {
    if (v && typeof v === "object" && !Array.isArray(v)) {
      pruneEmpty(v);
      if (!Object.keys(v).length) delete o[k];
    }
  }
  return o;
}

/** "1 box", "2 boxes", "2 meshes", "3 buildings" (a word that already ends in s stays as it is). */
export function plural(n, word) {
  if (n === 1 || word.endsWith("s")) return `${n} ${word}`;
  return `${n} ${/(sh|ch|x|z)$/.test(word) ? word + "es" : word + "s"}`;
}
