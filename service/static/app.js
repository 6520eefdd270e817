/* shadowgt lab: compose, preview, follow and download a job, on the v1 API.
 *
 * A plain script, no build step, no library: everything is served by the API.
 * Views: "/" (the form and the recent jobs) and "/jobs/<id>" (one job; "/?job=<id>"
 * works too), so a job page can be bookmarked and reloaded.
 */
"use strict";

const $ = (sel, root = document) => root.querySelector(sel);
const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));
const TERMINAL = new Set(["finished", "failed", "canceled"]);
const PRESETS = ["paper_cylinder", "paper_tree", "urban_block"];

const state = {
  sunRows: [],            // POST /v1/sun rows for the form's place and time
  sunSeq: 0,              // ignore stale /v1/sun answers
  rates: null,            // GET /v1/estimate-rates
  lastPreview: null,      // the latest finished preview's status
  previewSeq: 0,
  objectSchemas: null,    // per object type, from /openapi.json
  job: null,              // the job page: its status, frames, timers
  base: {},               // the request last loaded (preset, job, import, draft): fields the form has no input for survive
  cleanJson: null,        // the form's request right after it was filled: edits since make it "dirty"
  previewJson: null,      // what the latest preview was rendered from: any change makes it "outdated"
  backdrop: null,         // {id, width_px, height_px, url} of the uploaded backdrop frame
  posePoints: [],         // [{u, v, x, y, z}] clicked on the backdrop
};

// ------------------------------------------------------------------ helpers

// With SHADOWGT_API_KEYS set the API wants a key on every /v1 call: the page keeps it in
// localStorage and sends it as X-API-Key. <img>, <canvas> and downloads cannot send a
// header, so with a key their files are fetched and handed over as blob: URLs.
const KEY_STORAGE = "shadowgt.apiKey";
const apiKey = () => localStorage.getItem(KEY_STORAGE) || "";

function authHeaders() {
  return apiKey() ? {"X-API-Key": apiKey()} : {};
}

async function api(method, url, body) {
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
async function fileSrc(url) {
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
  $("#key-msg").textContent = msg || "";
}

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== undefined && v !== null && v !== false) e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) e.append(c);
  return e;
}

function debounce(fn, ms) {
  let t = null;
  return (...args) => { clearTimeout(t); t = setTimeout(() => fn(...args), ms); };
}

function fmtDuration(s) {
  if (!isFinite(s)) return "–";
  s = Math.max(0, Math.round(s));
  if (s < 60) return `${s} s`;
  const m = Math.floor(s / 60), h = Math.floor(m / 60), d = Math.floor(h / 24);
  if (d > 0) return `${d} d ${h % 24} h`;
  if (h > 0) return `${h} h ${m % 60} min`;
  return `${m} min ${s % 60} s`;
}

function fmtWhen(iso) {
  if (!iso) return "–";
  const d = new Date(iso);
  return isNaN(d) ? iso : d.toLocaleString(undefined, {dateStyle: "short", timeStyle: "medium"});
}

function localClock(timeLocal) {  // "2012-06-23T15:04:00-05:00" -> "06-23 15:04:00"
  return timeLocal ? timeLocal.slice(5, 19).replace("T", " ") : "";
}

function getPath(obj, path) {
  return path.split(".").reduce((o, k) => (o == null ? undefined : o[k]), obj);
}

function setPath(obj, path, value) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k] ??= {};
  o[keys[keys.length - 1]] = value;
}

function badge(status) {
  return el("span", {class: `badge status-${status}`, text: status});
}

// ------------------------------------------------------------------ the form: values

function lensMode() {
  return $("input[name=lens-mode]:checked").value;
}

function setLensMode(mode) {
  $(`input[name=lens-mode][value=${mode}]`).checked = true;
  $$(".lens-fov").forEach((e) => (e.hidden = mode !== "fov"));
  $$(".lens-sensor").forEach((e) => (e.hidden = mode !== "sensor"));
  $$(".lens-intrinsics").forEach((e) => (e.hidden = mode !== "intrinsics"));
}

function orientMode() {
  return $("input[name=orient-mode]:checked").value;
}

function setOrientMode(mode) {
  $(`input[name=orient-mode][value=${mode}]`).checked = true;
  for (const m of ["look_at", "rotation", "matrix"]) $$(`.orient-${m}`).forEach((e) => (e.hidden = mode !== m));
}

// Which fields each mode leaves out of the request (the other modes' inputs keep their values).
const MODE_FIELDS = {
  lens: {fov: ["camera.hfov_deg"], sensor: ["camera.sensor_width_mm", "camera.focal_length_mm"],
         intrinsics: ["camera.intrinsics."]},
  orient: {look_at: ["camera.look_at_m", "camera.up_m"], rotation: ["camera.rotation_deg."], matrix: ["camera.rotation_matrix"]},
};

function leftOut(path) {
  for (const [group, mode] of [["lens", lensMode()], ["orient", orientMode()]]) {
    for (const [m, paths] of Object.entries(MODE_FIELDS[group])) {
      if (m !== mode && paths.some((p) => path === p || (p.endsWith(".") && path.startsWith(p)))) return true;
    }
  }
  return false;
}

function numberOrRaw(text) {
  const n = Number(text);
  return text.trim() !== "" && isFinite(n) ? n : text;
}

class ClientError extends Error {
  constructor(loc, msg) { super(msg); this.loc = loc; }
}

/** The value a data-field element holds, or undefined to leave the key out. */
function fieldValue(f) {
  const kind = f.dataset.kind, optional = f.hasAttribute("data-optional");
  if (kind === "number") {
    const v = f.value.trim();
    return v === "" ? undefined : numberOrRaw(v);
  }
  if (kind === "text") {
    const v = f.value.trim();
    return v === "" && optional ? undefined : v;
  }
  if (kind === "bool") return f.checked;
  if (kind === "vec3") {
    const vs = $$("input", f).map((i) => i.value.trim());
    if (optional && vs.every((v) => v === "")) return undefined;
    return vs.map((v) => (v === "" ? null : numberOrRaw(v)));
  }
  if (kind === "mat3") {
    const vs = $$("input", f).map((i) => i.value.trim());
    if (vs.every((v) => v === "")) return undefined;
    const n = vs.map((v) => (v === "" ? null : numberOrRaw(v)));
    return [n.slice(0, 3), n.slice(3, 6), n.slice(6, 9)];
  }
  if (kind === "window") {
    if (!$(".win-on", f).checked) return undefined;
    return [$(".win-a", f).value, $(".win-b", f).value];
  }
  if (kind === "jsonobject") {
    const text = $("textarea", f).value.trim();
    if (text === "") return undefined;
    try { return JSON.parse(text); } catch (e) { throw new ClientError(f.dataset.field.split("."), `not valid JSON: ${e.message}`); }
  }
  if (kind === "json") {
    const parsed = parseObjects($("textarea", f).value);
    if (parsed.error) throw new ClientError(["scene", "objects"], parsed.error);
    return parsed.value;
  }
  throw new Error(`unknown field kind ${kind}`);
}

function setFieldValue(f, v) {
  const kind = f.dataset.kind;
  if (kind === "number" || kind === "text") {
    if (f.tagName === "SELECT") f.value = v ?? f.options[0].value;
    else f.value = v ?? "";
  } else if (kind === "bool") {
    f.checked = v ?? f.defaultChecked;
  } else if (kind === "vec3") {
    const ins = $$("input", f);
    ins.forEach((inp, i) => (inp.value = v && v[i] != null ? v[i] : ""));
  } else if (kind === "mat3") {
    const flat = Array.isArray(v) ? v.flat() : [];
    $$("input", f).forEach((inp, i) => (inp.value = flat[i] != null ? flat[i] : ""));
  } else if (kind === "window") {
    $(".win-on", f).checked = Array.isArray(v);
    if (Array.isArray(v)) { $(".win-a", f).value = v[0]; $(".win-b", f).value = v[1]; }
  } else if (kind === "json") {
    $("textarea", f).value = formatObjects(v || []);
  } else if (kind === "jsonobject") {
    $("textarea", f).value = v == null ? "" : JSON.stringify(v);
  }
}

const DEFAULTS = {"output.images": true, "output.antialias": false, "time.skip_night": false,
                  "location.north_reference": "true", "output.mask_method": "exact", "output.distortion": "none",
                  "output.attached_shadow_mask": false};
// Parents whose every field has an input: the form's value replaces the loaded one whole.
const OWNED_PARENTS = ["camera.rotation_deg", "camera.intrinsics", "camera.distortion"];

function deletePath(obj, path) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) { if (o == null || typeof o !== "object") return; o = o[k]; }
  if (o && typeof o === "object") delete o[keys[keys.length - 1]];
}

function pruneEmpty(o) {
  if (!o || typeof o !== "object" || Array.isArray(o)) return o;
  for (const [k, v] of Object.entries(o)) {
    if (v && typeof v === "object" && !Array.isArray(v)) {
      pruneEmpty(v);
      if (!Object.keys(v).length) delete o[k];
    }
  }
  return o;
}

/** The job request the form describes; sections = which top-level keys to collect. */
function collectRequest(sections = ["location", "time", "camera", "scene", "output"]) {
  // Start from the loaded request, so a field the form has no input for (a newer API's) is kept as it was.
  const req = JSON.parse(JSON.stringify(state.base || {}));
  for (const k of Object.keys(req)) if (!sections.includes(k)) delete req[k];
  for (const p of OWNED_PARENTS) deletePath(req, p);
  const fields = $$("[data-field]", $("#job-form"));
  for (const f of fields) deletePath(req, f.dataset.field);
  pruneEmpty(req);
  for (const f of fields) {
    const path = f.dataset.field;
    if (!sections.includes(path.split(".")[0])) continue;
    if (leftOut(path)) continue;
    if (path === "output.threshold" && $("[data-field='output.mask_method']").value !== "difference") continue;
    const v = fieldValue(f);
    if (v !== undefined) setPath(req, path, v);
  }
  return req;
}

/** The request as JSON text, or null while a field cannot be read (the objects' JSON is broken). */
function requestJson() {
  try { return JSON.stringify(collectRequest()); } catch (e) { return null; }
}

function fillForm(req) {
  for (const f of $$("[data-field]", $("#job-form"))) {
    const path = f.dataset.field;
    let v = getPath(req, path);
    if (v === undefined && path in DEFAULTS) v = DEFAULTS[path];
    setFieldValue(f, v);
  }
  const cam = req.camera || {};
  setLensMode(cam.intrinsics ? "intrinsics" :
    cam.hfov_deg == null && (cam.sensor_width_mm != null || cam.focal_length_mm != null) ? "sensor" : "fov");
  setOrientMode(cam.rotation_matrix ? "matrix" : cam.rotation_deg ? "rotation" : "look_at");
  state.base = JSON.parse(JSON.stringify(req));
  clearErrors();
  onObjectsInput();
  updateDerived();
  refreshSun();
  state.cleanJson = requestJson();
  markOutdated();
  drawSketch();
}

async function loadPreset(name, {ask = true} = {}) {
  // body[data-preset-pending] counts loads in flight (the browser tests wait for 0).
  const body = document.body;
  body.dataset.presetPending = Number(body.dataset.presetPending || 0) + 1;
  try {
    // A preset replaces every field: ask first when the form holds edits.
    if (ask && state.cleanJson !== null && requestJson() !== state.cleanJson &&
        !confirm("Load the preset? It replaces the edits you made in the form.")) return;
    const r = await api("GET", `/static/presets/${name}.json`);
    if (!r.ok) { showFormError(`cannot load the preset ${name}: HTTP ${r.status}`); return; }
    $("#preset").value = name;
    state.lastPreview = null;
    $("#preview-result").hidden = true;
    $("#preview-status").textContent = "";
    $("#preview-index").value = 0;
    fillForm(r.data);
  } finally {
    body.dataset.presetPending = Number(body.dataset.presetPending) - 1;
  }
}

function updateDerived() {
  const g = (p) => Number($(`[data-field='${p}']`).value);
  const w = g("camera.width_px"), h = g("camera.height_px");
  let txt = "";
  if (w > 0 && h > 0) txt = `${(w * h / 1e6).toFixed(2)} MP, aspect ${(w / h).toFixed(3)}`;
  if (lensMode() === "sensor") {
    const d = g("camera.sensor_width_mm"), f = g("camera.focal_length_mm");
    if (d > 0 && f > 0) txt += ` · hfov = 2·atan(d / 2f) = ${(2 * Math.atan(d / (2 * f)) * 180 / Math.PI).toFixed(2)}°`;
  }
  $("#camera-derived").textContent = txt;
  $$(".threshold").forEach((e) => (e.hidden = $("[data-field='output.mask_method']").value !== "difference"));
}

// ------------------------------------------------------------------ the objects editor

const OBJECT_TYPES = ["box", "cylinder", "sphere", "cone", "prism", "tree", "mesh", "buildings"];

function formatObjects(objects) {
  // One object a line: readable for a cylinder and for a city block alike.
  if (!objects.length) return "[]";
  return "[\n" + objects.map((o) => "  " + oneLine(o)).join(",\n") + "\n]";
}

function oneLine(v) {
  if (Array.isArray(v)) return "[" + v.map(oneLine).join(", ") + "]";
  if (v && typeof v === "object") return "{" + Object.entries(v).map(([k, x]) => `${JSON.stringify(k)}: ${oneLine(x)}`).join(", ") + "}";
  return JSON.stringify(v);
}

function jsonErrorPosition(text, err) {
  const m = /line (\d+) column (\d+)/.exec(err.message);
  if (m) return `line ${m[1]}, column ${m[2]}`;
  const p = /position (\d+)/.exec(err.message);
  if (!p) return "";
  const before = text.slice(0, Number(p[1]));
  const line = before.split("\n").length, col = before.length - before.lastIndexOf("\n");
  return `line ${line}, column ${col}`;
}

function parseObjects(text) {
  let value;
  try {
    value = JSON.parse(text);
  } catch (e) {
    const where = jsonErrorPosition(text, e);
    const why = e.message.replace(/^JSON\.parse: /, "").replace(/,? (in JSON )?at position \d+.*$/, "");
    return {error: `not valid JSON${where ? " at " + where : ""}: ${why}`};
  }
  if (!Array.isArray(value)) return {error: "must be a JSON array of objects: [ {\"type\": \"box\", …}, … ]"};
  return {value};
}

async function loadObjectSchemas() {
  const r = await api("GET", "/openapi.json");
  if (!r.ok) return;
  const schemas = r.data.components.schemas;
  const mapping = schemas.Scene?.properties?.objects?.items?.discriminator?.mapping || {};
  const out = {};
  for (const t of OBJECT_TYPES) {
    const ref = mapping[t] || `#/components/schemas/${t[0].toUpperCase()}${t.slice(1)}`;
    out[t] = schemas[ref.split("/").pop()];
  }
  state.objectSchemas = {types: out, all: schemas};
  onObjectsInput();
}

/** A small JSON-schema check (the subset pydantic writes for the object models). */
function checkSchema(schema, v, path, errs) {
  const all = state.objectSchemas.all;
  if (!schema) return;
  if (schema.$ref) schema = all[schema.$ref.split("/").pop()];
  if (schema.anyOf) {
    const tries = schema.anyOf.map((s) => { const e = []; checkSchema(s, v, path, e); return e; });
    if (tries.some((e) => !e.length)) return;
    errs.push(...tries.find((e, i) => schema.anyOf[i].type !== "null") || tries[0]);
    return;
  }
  const where = path || "value";
  if (schema.const !== undefined && v !== schema.const) { errs.push(`${where} must be ${JSON.stringify(schema.const)}`); return; }
  if (schema.enum && !schema.enum.includes(v)) { errs.push(`${where} must be one of ${schema.enum.join(", ")}`); return; }
  switch (schema.type) {
    case "number":
    case "integer":
      if (typeof v !== "number" || !isFinite(v) || (schema.type === "integer" && !Number.isInteger(v))) {
        errs.push(`${where} must be a ${schema.type}`); return;
      }
      if (schema.minimum !== undefined && v < schema.minimum) errs.push(`${where} must be ≥ ${schema.minimum}`);
      if (schema.maximum !== undefined && v > schema.maximum) errs.push(`${where} must be ≤ ${schema.maximum}`);
      if (schema.exclusiveMinimum !== undefined && v <= schema.exclusiveMinimum) errs.push(`${where} must be > ${schema.exclusiveMinimum}`);
      if (schema.exclusiveMaximum !== undefined && v >= schema.exclusiveMaximum) errs.push(`${where} must be < ${schema.exclusiveMaximum}`);
      return;
    case "string":
      if (typeof v !== "string") errs.push(`${where} must be a string`);
      return;
    case "boolean":
      if (typeof v !== "boolean") errs.push(`${where} must be true or false`);
      return;
    case "array":
      if (!Array.isArray(v)) { errs.push(`${where} must be an array`); return; }
      if (schema.minItems !== undefined && v.length < schema.minItems) errs.push(`${where} needs at least ${schema.minItems} items`);
      if (schema.maxItems !== undefined && v.length > schema.maxItems) errs.push(`${where} takes at most ${schema.maxItems} items`);
      v.forEach((x, i) => checkSchema(schema.items, x, `${where}[${i}]`, errs));
      return;
    case "object":
      if (typeof v !== "object" || v === null || Array.isArray(v)) { errs.push(`${where} must be an object`); return; }
      for (const k of schema.required || []) if (!(k in v)) errs.push(`${path ? path + "." : ""}${k} is required`);
      for (const [k, x] of Object.entries(v)) {
        const sub = schema.properties?.[k];
        if (!sub) {
          if (schema.additionalProperties === false) errs.push(`${path ? path + "." : ""}${k} is not a field of this object`);
          continue;
        }
        checkSchema(sub, x, `${path ? path + "." : ""}${k}`, errs);
      }
      return;
  }
}

function validateObjects(objects) {
  const errs = [];
  objects.forEach((o, i) => {
    const head = `object ${i}`;
    if (typeof o !== "object" || o === null || Array.isArray(o)) { errs.push(`${head}: must be a JSON object`); return; }
    if (!OBJECT_TYPES.includes(o.type)) {
      errs.push(`${head}: "type" must be one of ${OBJECT_TYPES.join(", ")}${o.type !== undefined ? ` (got ${JSON.stringify(o.type)})` : ""}`);
      return;
    }
    if (!state.objectSchemas) return;
    const e = [];
    checkSchema(state.objectSchemas.types[o.type], o, "", e);
    if (o.type === "mesh" && typeof o.asset === "string" && o.asset && !ASSET_ID.test(o.asset)) {
      e.push(`asset ${JSON.stringify(o.asset)} is a file name: upload the file with "Upload a mesh" to put its asset id here`);
    }
    e.forEach((m) => errs.push(`${head} (${o.type}): ${m}`));
  });
  return errs;
}

function onObjectsInput() {
  const text = $("#objects-editor").value;
  const slot = $("[data-error-for='scene.objects']");
  const status = $("#objects-status");
  const parsed = parseObjects(text);
  let errs = parsed.error ? [parsed.error] : validateObjects(parsed.value);
  setSlot(slot, errs);
  $("[data-field='scene.objects']").classList.toggle("invalid", errs.length > 0);
  if (!errs.length) {
    const counts = {};
    parsed.value.forEach((o) => (counts[o.type] = (counts[o.type] || 0) + 1));
    const parts = Object.entries(counts).map(([t, n]) => `${n} ${t}${n > 1 ? (t === "box" ? "es" : "s") : ""}`);
    status.textContent = `✓ ${parsed.value.length} object${parsed.value.length === 1 ? "" : "s"}${parts.length ? ": " + parts.join(", ") : ""}`;
  } else {
    status.textContent = "";
  }
}

// ------------------------------------------------------------------ assets (meshes) for the editor

const ASSET_ID = /^[0-9a-f]{64}$/;

/** Upload the chosen file to POST /v1/assets; put its id where a mesh names the file, else add a mesh. */
async function uploadAsset() {
  const input = $("#asset-file"), file = input.files[0];
  const status = $("#asset-status");
  setSlot($("[data-error-for='file']"), []);
  if (!file) return;
  status.textContent = `uploading ${file.name}…`;
  const form = new FormData();
  form.append("file", file, file.name);
  const r = await fetch("/v1/assets", {method: "POST", headers: authHeaders(), body: form});
  let data = null;
  try { data = await r.json(); } catch (e) { data = {detail: `HTTP ${r.status}`}; }
  input.value = "";
  if (!r.ok) {
    status.textContent = "";
    const msgs = Array.isArray(data.detail) ? data.detail.map((d) => d.msg) : [String(data.detail)];
    setSlot($("[data-error-for='file']"), msgs.map((m) => `${file.name}: ${m}`));
    return;
  }
  const parsed = parseObjects($("#objects-editor").value);
  const objects = parsed.value || [];
  let placed = 0;
  if (data.kind === "mesh") {
    for (const o of objects) {
      // A preset (or the CLI's request file) names the mesh by its file: swap in the id.
      if (o && o.type === "mesh" && typeof o.asset === "string" && !ASSET_ID.test(o.asset)
          && o.asset.split("/").pop() === file.name) { o.asset = data.id; placed++; }
    }
    if (!placed) { objects.push({type: "mesh", asset: data.id, position_m: [0, 0, 0]}); placed = -1; }
    $("#objects-editor").value = formatObjects(objects);
    onObjectsInput();
  }
  const what = data.kind === "mesh" ? `mesh, ${data.triangles} triangles` : `image, ${data.width_px}×${data.height_px} px`;
  const where = placed > 0 ? `; put in ${placed} mesh object${placed > 1 ? "s" : ""}` : placed < 0 ? "; added a mesh object" : "";
  status.textContent = `✓ ${file.name}: asset ${data.id.slice(0, 12)}… (${what})${where}`;
  status.dataset.assetId = data.id;
}

// ------------------------------------------------------------------ errors next to their fields

function setSlot(slot, msgs) {
  if (!slot) return;
  slot.replaceChildren(...msgs.map((m) => el("span", {class: "msg", text: m})));
  slot.classList.toggle("shown", msgs.length > 0);
  if (slot.id === "form-error") slot.hidden = msgs.length === 0;
}

function clearErrors(prefixes = null) {
  for (const slot of $$("[data-error-for]")) {
    const key = slot.dataset.errorFor;
    if (key === "scene.objects" && prefixes === null) continue;  // the editor keeps its own check
    if (prefixes && !prefixes.some((p) => key === p || key.startsWith(p + "."))) continue;
    setSlot(slot, []);
    slot.closest(".field")?.classList.remove("invalid");
  }
  if (prefixes === null) onObjectsInput();
}

function showFormError(msg) {
  setSlot($("#form-error"), msg ? [msg] : []);
}

function describeRest(slotKey, rest) {
  if (!rest.length) return "";
  if (slotKey === "scene.objects") {
    // ["scene", "objects", 0, "cylinder", "radius_m"]: pydantic names the object's type after its index.
    const [i, ...more] = rest;
    const type = OBJECT_TYPES.includes(more[0]) ? more.shift() : null;
    return `object ${i}${type ? ` (${type})` : ""}${more.length ? " " + more.join(".") : ""}: `;
  }
  return rest.map((r) => (typeof r === "number" ? `[${r}]` : r)).join(".") + ": ";
}

/** FastAPI's 422 detail → messages beside the fields they name. Returns how many were placed. */
function showApiErrors(detail, {drop = [], scroll = true} = {}) {
  if (!Array.isArray(detail)) { showFormError(typeof detail === "string" ? detail : JSON.stringify(detail)); return 0; }
  const bySlot = new Map();
  let first = null;
  for (const err of detail) {
    let loc = (err.loc || []).filter((p) => p !== "TimeRange");
    if (loc[0] === "body") loc = loc.slice(1);
    for (const d of drop) if (loc[0] === d) loc = loc.slice(1);
    // POST /v1/sun's time is "an instant or a range": we always send a range.
    if (loc.length === 2 && loc[0] === "time" && loc[1] === "datetime") continue;
    // The longest leading part of the location that has a slot on the page.
    let k = loc.length, slot = null;
    for (; k > 0 && !slot; k--) slot = document.querySelector(`[data-error-for="${CSS.escape(loc.slice(0, k).join("."))}"]`);
    if (slot) k += 1; else { slot = $("#form-error"); k = 0; }
    const text = describeRest(loc.slice(0, k).join("."), loc.slice(k)) + err.msg;
    if (!bySlot.has(slot)) bySlot.set(slot, []);
    bySlot.get(slot).push(text);
    first ??= slot;
  }
  for (const [slot, msgs] of bySlot) {
    setSlot(slot, msgs);
    slot.closest(".field")?.classList.add("invalid");
  }
  if (first && scroll) first.closest(".field, .card, .error-box")?.scrollIntoView({block: "center", behavior: "smooth"});
  return bySlot.size;
}

// ------------------------------------------------------------------ frames, sun plot and estimate

const refreshSun = debounce(async () => {
  const seq = ++state.sunSeq;
  let body;
  try {
    const req = collectRequest(["location", "time"]);
    body = {location: req.location || {}, time: req.time || {}};
  } catch (e) { return; }
  const r = await api("POST", "/v1/sun", body);
  if (seq !== state.sunSeq) return;
  clearErrors(["location", "time"]);
  showZoneWarning(r.ok ? JSON.parse(r.headers.get("X-Shadowgt-Warnings") || "[]") : []);
  if (!r.ok) {
    state.sunRows = [];
    $("#frame-count").textContent = "–";
    $("#frame-count-note").textContent = r.status === 422 ? "fix the fields marked in red" : `HTTP ${r.status}`;
    if (r.status === 422) showApiErrors(r.data.detail, {scroll: false});  // checked while typing: stay put
    onPreviewIndex();
    updateEstimate();
    return;
  }
  state.sunRows = r.data;
  const n = r.data.length;
  const night = r.data.filter((x) => x.sun_apparent_elevation_deg <= 0).length;
  $("#frame-count").textContent = n.toLocaleString();
  $("#frame-count-note").textContent = n === 0 ? "the range, window or night leave no frame" :
    `${localClock(r.data[0].time_local)} → ${localClock(r.data[n - 1].time_local)}${night ? `, ${night} at night (all-zero masks)` : ""}`;
  const slider = $("#preview-slider");
  slider.max = Math.max(0, n - 1);
  const idx = Math.min(Number($("#preview-index").value) || 0, Math.max(0, n - 1));
  $("#preview-index").value = idx;
  $("#preview-index").max = Math.max(0, n - 1);
  slider.value = idx;
  onPreviewIndex();
  updateEstimate();
  document.body.dataset.sunSeq = seq;  // the browser tests wait for the answer to an edit
}, 300);

/** A time zone that does not match the coordinates: the warning beside the zone, the suggested zone one click away. */
function showZoneWarning(warnings) {
  const w = warnings.find((x) => (x.loc || []).join(".") === "location.timezone");
  const box = $("#tz-warning");
  box.hidden = !w;
  $("#tz-warning-msg").textContent = w ? w.msg + " " : "";
  const use = $("#tz-use");
  use.hidden = !(w && w.suggested);
  use.textContent = w && w.suggested ? `Use ${w.suggested}` : "";
  use.dataset.zone = w?.suggested || "";
}

function svgEl(tag, attrs) {
  const e = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}

function drawSunPlot() {
  const svg = $("#sun-plot");
  svg.replaceChildren();
  const rows = state.sunRows;
  const W = 640, H = 250, L = 44, R = 40, T = 12, B = 34;
  const pw = W - L - R, ph = H - T - B;
  if (!rows.length) {
    svg.append(svgEl("text", {x: W / 2, y: H / 2, "text-anchor": "middle", class: "muted"}));
    svg.lastChild.textContent = "no frames";
    return;
  }
  const ts = rows.map((r) => Date.parse(r.time_utc));
  const t0 = ts[0], t1 = ts[ts.length - 1], span = Math.max(t1 - t0, 1);
  const els = rows.map((r) => r.sun_apparent_elevation_deg);
  const lo = Math.floor(Math.min(0, ...els) / 10) * 10, hi = Math.max(lo + 10, Math.ceil(Math.max(10, ...els) / 10) * 10);
  const x = (t) => L + (rows.length === 1 ? pw / 2 : ((t - t0) / span) * pw);
  const yEl = (e) => T + ph - ((e - lo) / (hi - lo)) * ph;
  const yAz = (a) => T + ph - (a / 360) * ph;
  state.plot = {ts, x, L, pw, W};

  const grid = svgEl("g", {class: "grid"});
  for (let e = lo; e <= hi; e += (hi - lo) > 60 ? 20 : 10) {
    grid.append(svgEl("line", {x1: L, x2: L + pw, y1: yEl(e), y2: yEl(e), class: e === 0 ? "horizon" : ""}));
    const t = svgEl("text", {x: L - 6, y: yEl(e) + 4, "text-anchor": "end", class: "tick el"}); t.textContent = `${e}°`; grid.append(t);
  }
  [["N", 0], ["E", 90], ["S", 180], ["W", 270], ["N", 360]].forEach(([name, a]) => {
    const t = svgEl("text", {x: L + pw + 6, y: yAz(a) + 4, class: "tick az"}); t.textContent = `${name} ${a}°`; grid.append(t);
  });
  const nt = Math.min(5, rows.length);
  const sameDay = rows[0].time_local.slice(0, 10) === rows[rows.length - 1].time_local.slice(0, 10);
  for (let k = 0; k < nt; k++) {
    const i = nt === 1 ? 0 : Math.round((k * (rows.length - 1)) / (nt - 1));
    const t = svgEl("text", {x: x(ts[i]), y: H - 12, "text-anchor": k === 0 ? "start" : k === nt - 1 ? "end" : "middle", class: "tick"});
    t.textContent = sameDay ? rows[i].time_local.slice(11, 16) : localClock(rows[i].time_local).slice(0, 11);
    grid.append(t);
  }
  grid.append(svgEl("rect", {x: L, y: T, width: pw, height: ph, class: "frame"}));
  svg.append(grid);

  // Downsample to ~1200 points; break the lines across gaps (daily windows, skipped nights).
  const stride = Math.max(1, Math.ceil(rows.length / 1200));
  const step = rows.length > 1 ? Math.min(...ts.slice(1, 50).map((t, i) => t - ts[i])) : 1;
  const paths = {el: "", az: ""};
  let prevT = null, prevAz = null;
  for (let i = 0; i < rows.length; i += stride) {
    const gap = prevT === null || ts[i] - prevT > step * stride * 1.5;
    const az = rows[i].sun_azimuth_deg;
    const wrap = prevAz !== null && Math.abs(az - prevAz) > 180;
    paths.el += `${gap ? "M" : "L"}${x(ts[i]).toFixed(1)},${yEl(els[i]).toFixed(1)}`;
    paths.az += `${gap || wrap ? "M" : "L"}${x(ts[i]).toFixed(1)},${yAz(az).toFixed(1)}`;
    prevT = ts[i]; prevAz = az;
  }
  if (rows.length === 1) {
    svg.append(svgEl("circle", {cx: x(ts[0]), cy: yEl(els[0]), r: 4, class: "el-dot"}));
    svg.append(svgEl("circle", {cx: x(ts[0]), cy: yAz(rows[0].sun_azimuth_deg), r: 4, class: "az-dot"}));
  }
  svg.append(svgEl("path", {d: paths.az, class: "az-line"}));
  svg.append(svgEl("path", {d: paths.el, class: "el-line"}));
  const idx = Number($("#preview-index").value) || 0;
  if (rows[idx]) {
    const mx = x(ts[idx]);
    svg.append(svgEl("line", {x1: mx, x2: mx, y1: T, y2: T + ph, class: "marker"}));
    svg.append(svgEl("circle", {cx: mx, cy: yEl(els[idx]), r: 4, class: "marker-dot"}));
  }
}

function plotClick(ev) {
  if (!state.plot || !state.sunRows.length) return;
  const svg = $("#sun-plot"), box = svg.getBoundingClientRect();
  const px = ((ev.clientX - box.left) / box.width) * state.plot.W;
  const {ts, L, pw} = state.plot;
  const t = ts[0] + ((px - L) / pw) * (ts[ts.length - 1] - ts[0]);
  let lo = 0, hi = ts.length - 1;
  while (lo < hi) { const m = (lo + hi) >> 1; if (ts[m] < t) lo = m + 1; else hi = m; }
  const i = lo > 0 && Math.abs(ts[lo - 1] - t) < Math.abs(ts[lo] - t) ? lo - 1 : lo;
  $("#preview-index").value = i;
  $("#preview-slider").value = i;
  onPreviewIndex();
}

function onPreviewIndex() {
  const i = Number($("#preview-index").value) || 0;
  const row = state.sunRows[i];
  $("#preview-frame-info").textContent = row ?
    `frame ${i} of 0–${state.sunRows.length - 1} · ${row.time_local} · sun azimuth ${row.sun_azimuth_deg.toFixed(1)}°, elevation ${row.sun_apparent_elevation_deg.toFixed(1)}°${row.sun_apparent_elevation_deg <= 0 ? " (night: the mask is empty)" : ""}` : "";
  drawSunPlot();
  drawSketch();
}

async function loadRates() {
  const r = await api("GET", "/v1/estimate-rates");
  if (r.ok) state.rates = r.data;
  updateEstimate();
}

function passesFactor(req) {
  // The reference rates were measured with the exact mask and images (3 renders a frame).
  const out = req.output || {};
  const passes = out.mask_method === "difference" ? 2 : out.images === false ? 1 : 3;
  return passes / 3;
}

function updateEstimate() {
  const rates = state.rates, rows = state.sunRows;
  const est = $("#estimate"), note = $("#estimate-note");
  if (!rates || !rows.length) { est.textContent = "–"; note.textContent = ""; return; }
  let req;
  try { req = collectRequest(["camera", "output"]); } catch (e) { req = {}; }
  const cam = req.camera || {};
  const mp = (Number(cam.width_px) || 0) * (Number(cam.height_px) || 0) / 1e6;
  const day = rows.filter((r) => r.sun_apparent_elevation_deg > 0).length;
  let k = 1, basis = "reference rates of a 2-core machine";
  const p = state.lastPreview;
  if (p && p.render_s) {
    const pmp = (p.width_px * p.height_px) / 1e6;
    const model = rates.preview_startup_s + rates.frame_overhead_s + pmp * rates.s_per_megapixel;
    k = Math.min(10, Math.max(0.2, p.render_s / model));
    basis = `rates scaled by the preview's ${p.render_s.toFixed(2)} s render`;
  }
  const workers = Math.max(1, rates.workers || 0);
  const perFrame = k * (rates.frame_overhead_s + mp * rates.s_per_megapixel * passesFactor(req));
  const seconds = (day * perFrame) / workers;
  est.textContent = `≈ ${fmtDuration(seconds)}`;
  note.textContent = `an estimate: ${day.toLocaleString()} daylight frames × ${perFrame.toFixed(2)} s ÷ ${workers} worker${workers === 1 ? "" : "s"} (${basis})`;
}

// ------------------------------------------------------------------ preview

async function previewView() {
  const p = state.lastPreview;
  if (!p) return;
  const which = $("input[name=preview-view]:checked").value;
  $("#preview-img").src = await fileSrc(p[`${which}_url`]);
}

async function runPreview() {
  const seq = ++state.previewSeq;
  const status = $("#preview-status");
  clearErrors();
  showFormError("");
  let request;
  try { request = collectRequest(); } catch (e) {
    if (e instanceof ClientError) { showApiErrors([{loc: e.loc, msg: e.message}]); return; }
    throw e;
  }
  const frame_index = Number($("#preview-index").value) || 0;
  $("#preview-btn").disabled = true;
  status.textContent = "sending…";
  const body = {request, frame_index};
  if (state.backdrop) body.backdrop = state.backdrop.id;
  const sentJson = previewKey();
  try {
    const r = await api("POST", "/v1/previews", body);
    if (!r.ok) {
      status.textContent = r.status === 422 ? "the request is not valid: see the fields marked in red" : `HTTP ${r.status}: ${JSON.stringify(r.data?.detail)}`;
      if (r.status === 422) showApiErrors(r.data.detail, {drop: ["request"]});
      return;
    }
    const t0 = performance.now();
    for (;;) {
      if (seq !== state.previewSeq) return;
      const s = await api("GET", r.data.status_url);
      if (!s.ok) { status.textContent = `HTTP ${s.status}`; return; }
      const p = s.data;
      if (p.status === "finished") {
        state.lastPreview = p;
        state.previewJson = sentJson;
        $("#preview-result").hidden = false;
        $("#preview-view-backdrop").hidden = !p.backdrop_overlay_url;
        if (p.backdrop_overlay_url) $("input[name=preview-view][value=backdrop_overlay]").checked = true;
        else if ($("input[name=preview-view]:checked").value === "backdrop_overlay") $("input[name=preview-view][value=overlay]").checked = true;
        markOutdated();
        await previewView();
        const f = p.frame;
        $("#preview-meta").textContent = `frame ${f.index} of 0–${Math.max(0, state.sunRows.length - 1)} · ${f.time_local} · sun az ${f.sun_azimuth_deg.toFixed(1)}°, el ${f.sun_apparent_elevation_deg.toFixed(1)}° · ${p.width_px}×${p.height_px} px preview · ${f.shadow_pixels} shadow px`;
        status.textContent = `rendered in ${p.render_s.toFixed(2)} s (${((performance.now() - t0) / 1000).toFixed(1)} s with the queue)`;
        loadRates();
        return;
      }
      if (p.status === "failed") { status.textContent = `the preview failed: ${p.error}`; return; }
      status.textContent = p.status === "queued" ? "waiting for a worker…" : "rendering…";
      if (performance.now() - t0 > 180000) { status.textContent = "no worker took the preview in 3 minutes: is `shadowgt worker` running?"; return; }
      await new Promise((res) => setTimeout(res, 250));
    }
  } finally {
    if (seq === state.previewSeq) $("#preview-btn").disabled = false;
  }
}

// ------------------------------------------------------------------ submit

async function submitJob(ev) {
  ev.preventDefault();
  clearErrors();
  showFormError("");
  let request;
  try { request = collectRequest(); } catch (e) {
    if (e instanceof ClientError) { showApiErrors([{loc: e.loc, msg: e.message}]); return; }
    throw e;
  }
  const btn = $("#submit-btn"), status = $("#submit-status");
  btn.disabled = true;
  status.textContent = "submitting…";
  try {
    const r = await api("POST", "/v1/jobs", request);
    if (r.status === 202) {
      status.textContent = "";
      saveDraft();
      navigate(`/jobs/${r.data.id}`);
      return;
    }
    if (r.status === 422) {
      const n = showApiErrors(r.data.detail);
      status.textContent = `not submitted: ${r.data.detail.length} problem${r.data.detail.length === 1 ? "" : "s"} (marked in red)`;
      if (!n) showFormError(JSON.stringify(r.data.detail));
    } else {
      status.textContent = "";
      showFormError(`the API answered HTTP ${r.status}: ${typeof r.data?.detail === "string" ? r.data.detail : JSON.stringify(r.data)}`);
    }
  } catch (e) {
    status.textContent = "";
    showFormError(`cannot reach the API: ${e.message}`);
  } finally {
    btn.disabled = false;
  }
}

// ------------------------------------------------------------------ recent jobs

async function refreshRecent() {
  const bodies = [$("#recent-jobs"), $("#recent-jobs-2")];
  const r = await api("GET", "/v1/jobs?limit=20");
  if (!r.ok) {
    bodies.forEach((b) => b.replaceChildren(el("tr", {}, el("td", {colspan: 5, class: "muted", text: `cannot list jobs: HTTP ${r.status}`}))));
    return;
  }
  for (const body of bodies) {
    if (!r.data.length) { body.replaceChildren(el("tr", {}, el("td", {colspan: 5, class: "muted", text: "no job yet"}))); continue; }
    body.replaceChildren(...r.data.map((j) => el("tr", {"data-job-id": j.id, class: state.job?.id === j.id ? "current" : ""},
      el("td", {}, el("a", {href: `/jobs/${j.id}`, "data-nav": true, class: "mono", text: j.id.slice(0, 12) + "…"})),
      el("td", {}, badge(j.status)),
      el("td", {text: `${j.frames_done.toLocaleString()} / ${j.frames_total.toLocaleString()}${j.frames_failed ? ` (${j.frames_failed} failed)` : ""}`}),
      el("td", {text: fmtWhen(j.created_at)}),
      el("td", {text: fmtWhen(j.finished_at)}),
    )));
  }
}

// ------------------------------------------------------------------ the job page

const imageCache = new Map();  // url -> Promise<HTMLImageElement>
const frameCache = new Map();  // "index:mode" -> Promise<canvas>

function loadImage(url) {
  if (!imageCache.has(url)) {
    imageCache.set(url, fileSrc(url).then((src) => new Promise((res, rej) => {
      const img = new Image();
      img.onload = () => res(img);
      img.onerror = () => rej(new Error(`cannot load ${url}`));
      img.src = src;
    })));
    imageCache.get(url).catch(() => imageCache.delete(url));
  }
  return imageCache.get(url);
}

async function downloadArchive(ev) {
  if (!apiKey()) return;  // a plain link: the browser streams the zip to disk
  // With a key the archive is fetched into memory first (a header cannot ride on a link).
  ev.preventDefault();
  const a = ev.currentTarget, label = a.textContent;
  a.textContent = "Downloading…";
  try {
    const r = await fetch(a.href, {headers: authHeaders()});
    if (!r.ok) throw new Error(`HTTP ${r.status}`);
    const url = URL.createObjectURL(await r.blob());
    const tmp = el("a", {href: url, download: `shadowgt-${state.job.id}.zip`});
    document.body.append(tmp);
    tmp.click();
    tmp.remove();
    setTimeout(() => URL.revokeObjectURL(url), 60000);
  } catch (e) {
    $("#job-error").hidden = false;
    $("#job-error").textContent = `download failed: ${e.message}`;
  } finally {
    a.textContent = label;
  }
}

/** A canvas with frame `row` in `mode`: overlay (mask tinted red over the image), image, mask, shadowless. */
function frameCanvas(row, mode) {
  const key = `${state.job.id}:${row.index}:${mode}`;
  if (!frameCache.has(key)) {
    frameCache.set(key, (async () => {
      const url = mode === "overlay" ? row.image_url || row.mask_url : row[`${mode}_url`];
      if (!url) throw new Error(`this job has no ${mode} images`);
      const base = await loadImage(url);
      const c = document.createElement("canvas");
      c.width = base.naturalWidth; c.height = base.naturalHeight;
      const ctx = c.getContext("2d");
      if (mode !== "overlay") { ctx.drawImage(base, 0, 0); return c; }
      const mask = await loadImage(row.mask_url);
      if (row.image_url) ctx.drawImage(base, 0, 0); else { ctx.fillStyle = "#333"; ctx.fillRect(0, 0, c.width, c.height); }
      const m = document.createElement("canvas");
      m.width = c.width; m.height = c.height;
      const mctx = m.getContext("2d");
      mctx.drawImage(mask, 0, 0);
      const md = mctx.getImageData(0, 0, c.width, c.height).data;
      const img = ctx.getImageData(0, 0, c.width, c.height), d = img.data, a = 0.55;
      for (let p = 0; p < d.length; p += 4) {
        if (md[p] > 127) {
          d[p] = d[p] * (1 - a) + 255 * a; d[p + 1] *= 1 - a; d[p + 2] *= 1 - a;
        }
      }
      ctx.putImageData(img, 0, 0);
      return c;
    })());
    frameCache.get(key).catch(() => frameCache.delete(key));
  }
  return frameCache.get(key);
}

async function paint(target, row, mode) {
  const src = await frameCanvas(row, mode);
  target.width = src.width; target.height = src.height;
  target.getContext("2d").drawImage(src, 0, 0);
  target.dataset.index = row.index;
}

function stopJobPolling() {
  if (state.job?.timer) clearTimeout(state.job.timer);
}

function showJob(id) {
  stopJobPolling();
  delete document.body.dataset.jobStatus;
  state.job = {id, status: null, frames: [], samples: [], follow: true, timer: null, lastFramesAt: 0, thumbsKey: ""};
  $("#job-id").textContent = id;
  $("#job-status").replaceWith(Object.assign(badge("…"), {id: "job-status"}));
  $("#job-error").hidden = true;
  $("#job-meta").textContent = "";
  $("#thumbs").replaceChildren(el("p", {class: "muted", text: "no frame rendered yet"}));
  $("#frame-slider").value = 0;
  $("#frame-slider").max = 0;
  $("#download-link").href = `/v1/jobs/${id}/archive.zip`;
  $("#download-istd").href = `/v1/jobs/${id}/archive.zip?layout=istd`;
  $("#download-istd-test").href = `/v1/jobs/${id}/archive.zip?layout=istd&split=test`;
  $("#job-warnings").hidden = true;
  $("#failed-frames").hidden = true;
  setProgress(0, 0, 0);
  pollJob();
}

function setProgress(done, failed, total) {
  const pct = total ? Math.floor((100 * (done + failed)) / total) : 0;
  const bar = $("#progress-bar");
  bar.style.width = `${pct}%`;
  bar.classList.toggle("has-failed", failed > 0);
  $("#job-progress").setAttribute("aria-valuenow", pct);
  $("#progress-label").textContent = `${pct}%`;
  $("#frames-done").textContent = done.toLocaleString();
  $("#frames-failed").textContent = failed.toLocaleString();
  $("#frames-total").textContent = total.toLocaleString();
}

function timeLeft(job) {
  const j = state.job, now = Date.now();
  const ended = job.frames_done + job.frames_failed, left = job.frames_total - ended;
  if (job.status === "finished") return "done";
  if (TERMINAL.has(job.status)) return "–";
  if (ended === 0) return job.status === "queued" ? "waiting for a worker" : "starting…";
  j.samples.push([now, ended]);
  while (j.samples.length > 2 && now - j.samples[0][0] > 60000) j.samples.shift();
  const [t0, n0] = j.samples[0];
  let rate = null;
  if (ended > n0 && now - t0 > 1500) rate = (ended - n0) / ((now - t0) / 1000);
  else {
    const el = (now - Date.parse(job.created_at)) / 1000;
    if (el > 0) rate = ended / el;
  }
  return rate ? `≈ ${fmtDuration(left / rate)}` : "estimating…";
}

function describeRequest(req) {
  const loc = req.location || {}, t = req.time || {}, cam = req.camera || {}, n = (req.scene?.objects || []).length;
  return `${loc.latitude_deg}°, ${loc.longitude_deg}° (${loc.timezone}) · ${t.start} → ${t.end} every ${t.step_s} s` +
    `${t.daily_window ? `, ${t.daily_window[0]}–${t.daily_window[1]}` : ""} · ${cam.width_px}×${cam.height_px} px · ` +
    `${n} object${n === 1 ? "" : "s"} · ${req.output?.mask_method || "exact"} mask`;
}

async function pollJob() {
  const j = state.job;
  if (!j) return;
  const id = j.id;
  const r = await api("GET", `/v1/jobs/${id}`);
  if (state.job !== j) return;
  if (!r.ok) {
    $("#job-error").hidden = false;
    $("#job-error").textContent = r.status === 404 ? "No job with this id (it may have been removed)." : `The API answered HTTP ${r.status}; retrying.`;
    if (r.status !== 404) j.timer = setTimeout(pollJob, 3000);
    return;
  }
  const job = r.data;
  const statusChanged = j.status !== job.status;
  j.status = job.status;
  j.request = job.request;
  if (statusChanged) {
    const b = Object.assign(badge(job.status), {id: "job-status"});
    b.setAttribute("role", "status");
    b.setAttribute("aria-live", "polite");
    $("#job-status").replaceWith(b);
    refreshRecent();  // the recent-jobs table below shows this job's new status too
  }
  const warnings = job.warnings || [];
  $("#job-warnings").hidden = !warnings.length;
  $("#job-warnings").textContent = warnings.map((w) => `warning (${(w.loc || []).join(".")}): ${w.msg}`).join(" ");
  $("#job-meta").textContent = `${describeRequest(job.request)} · created ${fmtWhen(job.created_at)}${job.finished_at ? ` · ended ${fmtWhen(job.finished_at)}` : ""}`;
  setProgress(job.frames_done, job.frames_failed, job.frames_total);
  $("#time-left").textContent = timeLeft(job);
  const end = job.finished_at ? Date.parse(job.finished_at) : Date.now();
  $("#elapsed").textContent = fmtDuration((end - Date.parse(job.created_at)) / 1000);
  $("#job-error").hidden = !job.error;
  $("#job-error").textContent = job.error || "";
  $("#cancel-btn").hidden = TERMINAL.has(job.status);
  const terminal = TERMINAL.has(job.status);
  // The frame table grows with the job: fetch it less often for big jobs.
  const framesEvery = Math.min(10000, Math.max(1000, job.frames_total));
  const changed = job.frames_done + job.frames_failed !== j.lastCount;
  j.framesDone = job.frames_done;
  if (terminal || (changed && Date.now() - j.lastFramesAt >= framesEvery) || !j.loaded) {
    // One page of the table around the frames that have ended, never the whole table (a job may
    // have a million frames); the slider loads the page of a frame it reaches.
    const ended = Math.min(job.frames_done + job.frames_failed, job.frames_total);
    if (await loadFrames(j, job.frames_total, Math.max(0, ended - FRAME_PAGE + 100))) {
      j.lastFramesAt = Date.now();
      j.lastCount = job.frames_done + job.frames_failed;
      updateFrames();
    }
    if (state.job !== j) return;
  }
  document.body.dataset.jobStatus = job.status;
  if (!terminal) j.timer = setTimeout(pollJob, job.frames_total > 5000 ? 2000 : 1000);
  else refreshRecent();
}

const FRAME_PAGE = 1000;

/** Load frames offset… (one page, GET …/frames?offset=&limit=) into the job's sparse frame list. */
async function loadFrames(j, total, offset) {
  const f = await api("GET", `/v1/jobs/${j.id}/frames?offset=${offset}&limit=${FRAME_PAGE}`);
  if (state.job !== j || !f.ok) return false;
  if (j.frames.length !== total) j.frames.length = total;
  for (const fr of f.data) j.frames[fr.index] = fr;
  j.loaded = true;
  return true;
}

function updateFrames() {
  const j = state.job, frames = j.frames;
  const done = frames.filter((f) => f.status === "done");
  const slider = $("#frame-slider");
  slider.max = Math.max(0, frames.length - 1);
  if (j.follow && done.length) slider.value = done[done.length - 1].index;
  showSliderFrame();
  // Thumbnails: the latest frames rendered.
  const latest = done.slice(-8);
  const key = latest.map((f) => f.index).join(",");
  if (key !== j.thumbsKey) {
    j.thumbsKey = key;
    if (!latest.length) $("#thumbs").replaceChildren(el("p", {class: "muted", text: "no frame rendered yet"}));
    else {
      $("#thumbs").replaceChildren(...latest.map((f) => {
        const c = el("canvas", {width: 4, height: 3});
        const b = el("button", {type: "button", class: "thumb", "data-index": f.index, title: `frame ${f.index}: open a larger view`,
                                onclick: () => openLightbox(f.index)},
          c, el("span", {class: "cap", text: `frame ${f.index} · ${localClock(f.time_local).slice(6)}`}));
        paint(c, f, "overlay").then(() => b.classList.add("loaded")).catch(() => {});
        return b;
      }));
    }
  }
  const failed = frames.filter((f) => f.status === "failed");
  $("#failed-frames").hidden = !failed.length;
  $("#failed-list").replaceChildren(...failed.slice(0, 50).map((f) => el("li", {text: `frame ${f.index} (${f.time_local}): ${f.error}`})));
  const nDone = j.framesDone ?? done.length;
  $("#download-link").textContent = `Download archive (.zip, ${nDone.toLocaleString()} frame${nDone === 1 ? "" : "s"})`;
}

function frameInfo(f) {
  return `frame ${f.index} · ${f.time_local} (UTC ${f.time_utc.slice(11, 19)}) · sun azimuth ${f.sun_azimuth_deg.toFixed(2)}°, ` +
    `elevation ${f.sun_apparent_elevation_deg.toFixed(2)}° · ${f.status === "done" ? `${f.shadow_pixels.toLocaleString()} shadow px` : f.status}`;
}

async function showSliderFrame() {
  const j = state.job;
  if (!j || !j.frames.length) return;
  const i = Number($("#frame-slider").value);
  const f = j.frames[i];
  if (!f) {
    if (i < j.frames.length && j.loadingAt !== i) {
      j.loadingAt = i;
      if (await loadFrames(j, j.frames.length, Math.max(0, i - FRAME_PAGE / 2)) && j.frames[i]) showSliderFrame();
    }
    return;
  }
  $("#frame-slider-label").textContent = `frame ${i} of 0–${j.frames.length - 1}`;
  $("#frame-info").textContent = frameInfo(f);
  const canvas = $("#frame-canvas"), ph = $("#frame-placeholder");
  if (f.status !== "done") {
    canvas.hidden = true; ph.hidden = false;
    ph.textContent = f.status === "failed" ? `frame ${i} failed: ${f.error}` : "not rendered yet";
    return;
  }
  try {
    await paint(canvas, f, $("#view-mode").value);
    if (Number($("#frame-slider").value) === i) { canvas.hidden = false; ph.hidden = true; }
  } catch (e) {
    canvas.hidden = true; ph.hidden = false; ph.textContent = e.message;
  }
}

async function openLightbox(index) {
  const j = state.job, f = j.frames[index];
  if (!f) return;
  const box = $("#lightbox");
  box.dataset.index = index;
  $("#lightbox-title").textContent = `frame ${index} of 0–${j.frames.length - 1}`;
  $("#lightbox-info").textContent = f.status === "done" ? frameInfo(f) : `frame ${index}: ${f.status}`;
  if (!box.open) box.showModal();
  if (f.status === "done") await paint($("#lightbox-canvas"), f, $("#view-mode").value);
}

function stepLightbox(d) {
  const j = state.job, box = $("#lightbox");
  const done = j.frames.filter((f) => f.status === "done").map((f) => f.index);
  const pos = done.indexOf(Number(box.dataset.index));
  const next = done[Math.min(done.length - 1, Math.max(0, pos + d))];
  if (next !== undefined) openLightbox(next);
}

async function cancelJob() {
  const j = state.job;
  if (!j || !confirm("Cancel this job? No further frames are rendered; what is done stays downloadable.")) return;
  $("#cancel-btn").disabled = true;
  const r = await api("DELETE", `/v1/jobs/${j.id}`);
  $("#cancel-btn").disabled = false;
  if (!r.ok) { $("#job-error").hidden = false; $("#job-error").textContent = `cancel failed: HTTP ${r.status}`; return; }
  stopJobPolling();
  pollJob();
}

function reuseRequest() {
  const req = state.job?.request;
  if (!req) return;
  navigate("/");
  fillForm(req);
  saveDraft();
}

// ------------------------------------------------------------------ drafts, outdated previews, JSON in and out

const DRAFT_STORAGE = "shadowgt.draft";

/** Keep what the form holds in localStorage (even broken objects JSON), so a reload loses nothing. */
function saveDraft() {
  let request = null;
  try { request = collectRequest(); } catch (e) { request = null; }
  const draft = {request: request || state.base, objectsText: $("#objects-editor").value, preset: $("#preset").value,
                 previewIndex: Number($("#preview-index").value) || 0, base: state.base, clean: state.cleanJson};
  try { localStorage.setItem(DRAFT_STORAGE, JSON.stringify(draft)); } catch (e) { /* storage full or off: nothing to do */ }
}
const saveDraftSoon = debounce(saveDraft, 300);

function restoreDraft() {
  let draft = null;
  try { draft = JSON.parse(localStorage.getItem(DRAFT_STORAGE) || "null"); } catch (e) { draft = null; }
  if (!draft || !draft.request) return false;
  if (draft.preset) $("#preset").value = draft.preset;
  fillForm(draft.request);
  if (typeof draft.objectsText === "string") { $("#objects-editor").value = draft.objectsText; onObjectsInput(); }
  $("#preview-index").value = draft.previewIndex || 0;
  // The draft's edits are still edits: what counts as unedited is what was loaded before them.
  if (draft.base) state.base = draft.base;
  state.cleanJson = draft.clean ?? null;
  $("#draft-note").textContent = "Your draft was restored (the form is saved in this browser as you type).";
  return true;
}

/** What a preview depends on: the request, the frame and the backdrop. */
function previewKey() {
  return JSON.stringify([requestJson(), Number($("#preview-index").value) || 0, state.backdrop?.id || null]);
}

function markOutdated() {
  const outdated = !!state.lastPreview && state.previewJson !== null && previewKey() !== state.previewJson;
  $("#preview-outdated").hidden = !outdated;
  $("#preview-result").classList.toggle("is-outdated", outdated);
}

function exportJson() {
  const box = $("#request-json"), status = $("#request-json-status");
  try {
    box.value = JSON.stringify(collectRequest(), null, 2);
    status.textContent = "the form as a job request (POST /v1/jobs takes it as it is)";
  } catch (e) {
    status.textContent = `cannot export: ${e.message}`;
  }
}

function importJson() {
  const status = $("#request-json-status");
  let req;
  try { req = JSON.parse($("#request-json").value); } catch (e) { status.textContent = `not JSON: ${e.message}`; return; }
  if (!req || typeof req !== "object" || Array.isArray(req)) { status.textContent = "must be a JSON object (a job request)"; return; }
  fillForm(req);
  saveDraft();
  status.textContent = "the form now holds this request";
}

function downloadJson() {
  exportJson();
  const url = URL.createObjectURL(new Blob([$("#request-json").value], {type: "application/json"}));
  const a = el("a", {href: url, download: "request.json"});
  document.body.append(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 60000);
}

/** Tie every error slot to its inputs (aria-describedby), so a screen reader reads the reason with the field. */
function linkErrors() {
  let n = 0;
  for (const slot of $$("[data-error-for]")) {
    const key = slot.dataset.errorFor;
    if (!key) continue;
    slot.id ||= `err-${key.replace(/[^A-Za-z0-9_-]/g, "-")}-${n++}`;
    slot.setAttribute("aria-live", "polite");
    const owner = slot.closest(".field") || null;
    const inputs = owner ? $$("input, select, textarea", owner) : [];
    for (const i of inputs) {
      const ids = new Set((i.getAttribute("aria-describedby") || "").split(/\s+/).filter(Boolean));
      ids.add(slot.id);
      i.setAttribute("aria-describedby", [...ids].join(" "));
    }
  }
}

// ------------------------------------------------------------------ the top-down sketch

function num(path) {
  const f = $(`[data-field='${path}']`);
  const v = f ? Number(f.value) : NaN;
  return f && f.value.trim() !== "" && isFinite(v) ? v : NaN;
}

/** The camera's heading (unit [east, north] of the optical axis) and horizontal field of view from the fields. */
function sketchCamera() {
  let req;
  try { req = collectRequest(["camera"]); } catch (e) { return null; }
  const c = req.camera || {};
  const p = c.position_m;
  if (!Array.isArray(p) || !p.slice(0, 2).every((x) => typeof x === "number" && isFinite(x))) return null;
  let fwd = null;
  if (c.rotation_matrix) fwd = c.rotation_matrix[2];
  else if (c.rotation_deg) {
    const y = (c.rotation_deg.yaw || 0) * Math.PI / 180, t = (c.rotation_deg.pitch || 0) * Math.PI / 180;
    fwd = [Math.sin(y) * Math.cos(t), Math.cos(y) * Math.cos(t), Math.sin(t)];
  } else if (Array.isArray(c.look_at_m)) fwd = c.look_at_m.map((x, i) => x - p[i]);
  if (!fwd || !fwd.every((x) => typeof x === "number" && isFinite(x))) return null;
  const h = Math.hypot(fwd[0], fwd[1]);
  const heading = h > 1e-9 ? [fwd[0] / h, fwd[1] / h] : null;  // straight down or up: no heading
  const w = Number(c.width_px) || 1;
  let hfov = c.hfov_deg;
  if (c.intrinsics) hfov = 2 * Math.atan(w / 2 / c.intrinsics.fx_px) * 180 / Math.PI;
  else if (c.sensor_width_mm && c.focal_length_mm) hfov = 2 * Math.atan(c.sensor_width_mm / (2 * c.focal_length_mm)) * 180 / Math.PI;
  return {p, heading, hfov: Number(hfov) || 50};
}

/** Each object's footprint as a polygon of [east, north] points (circles as 24-gons). */
function footprints(objects) {
  const circle = (c, r) => Array.from({length: 24}, (_, k) => [c[0] + r * Math.cos(k * Math.PI / 12), c[1] + r * Math.sin(k * Math.PI / 12)]);
  const out = [];
  for (const o of objects || []) {
    if (!o || typeof o !== "object") continue;
    try {
      if (o.type === "box") {
        const [sx, sy] = o.size_m, a = (o.yaw_deg || 0) * Math.PI / 180, [cx, cy] = o.center_m;
        out.push([[-1, -1], [1, -1], [1, 1], [-1, 1]].map(([u, v]) => {
          const x = u * sx / 2, y = v * sy / 2;
          return [cx + x * Math.cos(a) - y * Math.sin(a), cy + x * Math.sin(a) + y * Math.cos(a)];
        }));
      } else if (["cylinder", "cone"].includes(o.type)) out.push(circle(o.base_m, o.radius_m));
      else if (o.type === "tree") out.push(circle(o.base_m, Math.max(o.crown_radius_m, o.trunk_radius_m)));
      else if (o.type === "sphere") out.push(circle(o.center_m, o.radius_m));
      else if (o.type === "prism") out.push(o.footprint_m.map((q) => [q[0], q[1]]));
      else if (Array.isArray(o.position_m)) out.push(circle(o.position_m, 0.5));  // newer types: a marker
    } catch (e) { /* a half-typed object has no footprint yet */ }
  }
  return out.filter((f) => f.every((q) => isFinite(q[0]) && isFinite(q[1])));
}

function drawSketch() {
  const svg = $("#sketch");
  if (!svg) return;
  svg.replaceChildren();
  const S = 320, M = 26;
  const cam = sketchCamera();
  const parsed = parseObjects($("#objects-editor").value);
  const polys = footprints(parsed.value || []);
  const pts = polys.flat();
  if (cam) pts.push([cam.p[0], cam.p[1]]);
  if (!pts.length) { svg.dataset.objects = 0; return; }
  const xs = pts.map((q) => q[0]), ys = pts.map((q) => q[1]);
  const cx = (Math.min(...xs) + Math.max(...xs)) / 2, cy = (Math.min(...ys) + Math.max(...ys)) / 2;
  const span = Math.max(1e-6, Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys)) * 1.25;
  const k = (S - 2 * M) / span;
  const X = (x) => S / 2 + (x - cx) * k, Y = (y) => S / 2 - (y - cy) * k;  // north up
  svg.append(svgEl("rect", {x: 0, y: 0, width: S, height: S, class: "sk-bg"}));
  const g = svgEl("g", {class: "sk-objects"});
  for (const poly of polys) g.append(svgEl("polygon", {points: poly.map((q) => `${X(q[0]).toFixed(1)},${Y(q[1]).toFixed(1)}`).join(" "), class: "sk-object"}));
  svg.append(g);
  svg.dataset.objects = polys.length;
  if (cam) {
    const px = X(cam.p[0]), py = Y(cam.p[1]);
    if (cam.heading) {
      const L = S * 0.6, half = Math.min(85, cam.hfov / 2) * Math.PI / 180;
      const a = Math.atan2(cam.heading[0], cam.heading[1]);  // clockwise from north
      const ray = (d) => `${(px + L * Math.sin(a + d)).toFixed(1)},${(py - L * Math.cos(a + d)).toFixed(1)}`;
      svg.append(svgEl("polygon", {points: `${px.toFixed(1)},${py.toFixed(1)} ${ray(-half)} ${ray(half)}`, class: "sk-fov"}));
    } else {
      svg.append(svgEl("circle", {cx: px, cy: py, r: 14, class: "sk-fov"}));  // looking straight down or up
    }
    svg.append(svgEl("circle", {cx: px, cy: py, r: 5, class: "sk-camera"}));
  }
  // North arrow (the scene's +y).
  const n = svgEl("g", {class: "sk-north"});
  n.append(svgEl("path", {d: `M${S - 18},40 L${S - 24},56 L${S - 18},52 L${S - 12},56 Z`}));
  const nt = svgEl("text", {x: S - 18, y: 34, "text-anchor": "middle"}); nt.textContent = "N"; n.append(nt);
  svg.append(n);
  // The sun at the preview frame: an arrow towards it from the middle (shadows fall the other way).
  const row = state.sunRows[Number($("#preview-index").value) || 0];
  if (row && row.sun_apparent_elevation_deg > 0) {
    const a = row.sun_azimuth_scene_deg * Math.PI / 180, r = S * 0.42;
    const sx = S / 2 + r * Math.sin(a), sy = S / 2 - r * Math.cos(a);
    svg.append(svgEl("line", {x1: S / 2, y1: S / 2, x2: sx, y2: sy, class: "sk-sun-ray"}));
    svg.append(svgEl("circle", {cx: sx, cy: sy, r: 8, class: "sk-sun"}));
    const t = svgEl("text", {x: 8, y: S - 8, class: "sk-label"});
    t.textContent = `sun: azimuth ${row.sun_azimuth_scene_deg.toFixed(0)}°, elevation ${row.sun_apparent_elevation_deg.toFixed(0)}°`;
    svg.append(t);
    svg.dataset.sun = row.sun_azimuth_scene_deg.toFixed(3);
  } else delete svg.dataset.sun;
}

// ------------------------------------------------------------------ backdrop and camera pose

async function uploadBackdrop() {
  const file = $("#backdrop-file").files[0];
  const status = $("#backdrop-status");
  setSlot($("[data-error-for='backdrop']"), []);
  if (!file) return;
  status.textContent = "uploading…";
  const fd = new FormData();
  fd.append("file", file, file.name);
  const r = await fetch("/v1/assets", {method: "POST", body: fd, headers: authHeaders()});
  const data = await r.json().catch(() => ({}));
  if (!r.ok) {
    status.textContent = "";
    const d = Array.isArray(data.detail) ? data.detail.map((e) => e.msg).join("; ") : data.detail;
    setSlot($("[data-error-for='backdrop']"), [`not usable as a backdrop: ${d}`]);
    return;
  }
  if (data.kind !== "image") { status.textContent = ""; setSlot($("[data-error-for='backdrop']"), ["the file is not an image"]); return; }
  if (state.backdrop?.url) URL.revokeObjectURL(state.backdrop.url);
  state.backdrop = {id: data.id, width_px: data.width_px, height_px: data.height_px, url: URL.createObjectURL(file)};
  state.posePoints = [];
  $("#backdrop-img").src = state.backdrop.url;
  $("#backdrop-box").hidden = false;
  const w = num("camera.width_px"), h = num("camera.height_px");
  status.textContent = `${data.width_px}×${data.height_px} px` + (w !== data.width_px || h !== data.height_px ?
    ` — the camera is ${w}×${h} px: previews need the camera's size` : " — click points you know the world coordinates of");
  renderPosePoints();
  markOutdated();
}

function backdropClick(ev) {
  const img = $("#backdrop-img"), b = state.backdrop;
  if (!b) return;
  const box = img.getBoundingClientRect();
  // Continuous pixel coordinates of the contract: the image spans [0, W] × [0, H].
  const u = ((ev.clientX - box.left) / box.width) * b.width_px, v = ((ev.clientY - box.top) / box.height) * b.height_px;
  state.posePoints.push({u: +u.toFixed(2), v: +v.toFixed(2), x: "", y: "", z: ""});
  renderPosePoints();
  $(`#pose-points tr:last-child input[data-k='x']`)?.focus();
}

function renderPosePoints(result = null) {
  const body = $("#pose-points");
  body.replaceChildren(...state.posePoints.map((p, i) => {
    const cell = (k, label) => el("td", {}, el("input", {type: "number", step: "any", value: p[k], "data-k": k, "aria-label": `point ${i} ${label}`,
      oninput: (ev) => { p[k] = ev.target.value; drawPoseMarks(); }}));
    const res = result ? result.points[i] : null;
    return el("tr", {"data-index": i, class: res && !res.inlier ? "outlier" : ""},
      el("td", {text: String(i)}), cell("u", "u px"), cell("v", "v px"), cell("x", "x m"), cell("y", "y m"), cell("z", "z m"),
      el("td", {class: "residual", text: res ? `${res.residual_px.toFixed(2)} px${res.inlier ? "" : " (outlier)"}` : ""}),
      el("td", {}, el("button", {type: "button", class: "small", "aria-label": `remove point ${i}`, text: "✕",
        onclick: () => { state.posePoints.splice(i, 1); renderPosePoints(); }})));
  }));
  drawPoseMarks();
}

function drawPoseMarks() {
  const svg = $("#backdrop-marks"), b = state.backdrop;
  if (!b) return;
  svg.setAttribute("viewBox", `0 0 ${b.width_px} ${b.height_px}`);
  svg.replaceChildren(...state.posePoints.flatMap((p, i) => {
    const t = svgEl("text", {x: Number(p.u) + 6, y: Number(p.v) - 6, class: "pose-label"}); t.textContent = String(i);
    return [svgEl("circle", {cx: Number(p.u), cy: Number(p.v), r: Math.max(2, b.width_px / 160), class: "pose-mark"}), t];
  }));
}

/** The camera's pinhole from the lens fields: calibrated intrinsics, or the field of view's centred square pixels. */
function poseIntrinsics() {
  const w = num("camera.width_px"), h = num("camera.height_px");
  if (lensMode() === "intrinsics") {
    return {fx_px: num("camera.intrinsics.fx_px"), fy_px: num("camera.intrinsics.fy_px"),
            cx_px: num("camera.intrinsics.cx_px"), cy_px: num("camera.intrinsics.cy_px")};
  }
  const hfov = lensMode() === "sensor" ? 2 * Math.atan(num("camera.sensor_width_mm") / (2 * num("camera.focal_length_mm"))) : num("camera.hfov_deg") * Math.PI / 180;
  const f = w / 2 / Math.tan(hfov / 2);
  return {fx_px: f, fy_px: f, cx_px: w / 2, cy_px: h / 2};
}

async function solvePose() {
  const status = $("#pose-status");
  setSlot($("[data-error-for='points']"), []);
  const dist = {};
  for (const k of ["k1", "k2", "p1", "p2", "k3"]) { const v = num(`camera.distortion.${k}`); if (isFinite(v)) dist[k] = v; }
  const body = {intrinsics: poseIntrinsics(), width_px: num("camera.width_px"), height_px: num("camera.height_px"),
                points: state.posePoints.map((p) => ({image_px: [Number(p.u), Number(p.v)], world_m: [Number(p.x), Number(p.y), Number(p.z)]}))};
  if (Object.keys(dist).length) body.distortion = dist;
  status.textContent = "solving…";
  const r = await api("POST", "/v1/camera-poses", body);
  if (!r.ok) {
    status.textContent = "";
    const msgs = Array.isArray(r.data?.detail) ? r.data.detail.map((e) => `${(e.loc || []).slice(1).join(".")}: ${e.msg}`) : [String(r.data?.detail)];
    setSlot($("[data-error-for='points']"), msgs);
    return;
  }
  const a = r.data;
  setOrientMode("matrix");
  setFieldValue($("[data-field='camera.rotation_matrix']"), a.rotation_matrix);
  setFieldValue($("[data-field='camera.position_m']"), a.position_m);
  renderPosePoints(a);
  status.textContent = `solved: RMS ${a.reprojection_error_px.toFixed(3)} px over ${a.points.length - a.outliers.length} points` +
    (a.outliers.length ? `; outliers ${a.outliers.join(", ")}` : "") +
    ` · yaw ${a.rotation_deg.yaw.toFixed(2)}°, pitch ${a.rotation_deg.pitch.toFixed(2)}°, roll ${a.rotation_deg.roll.toFixed(2)}°`;
  onFormEdited();
}

/** After any edit: stale messages go, previews are marked outdated, the sketch and the draft follow. */
function onFormEdited() {
  $("#submit-status").textContent = "";
  showFormError("");
  markOutdated();
  drawSketch();
  saveDraftSoon();
}

// ------------------------------------------------------------------ routing

function jobIdFromUrl() {
  const m = /^\/jobs\/([0-9a-f]{32})\/?$/.exec(location.pathname);
  if (m) return m[1];
  return new URLSearchParams(location.search).get("job");
}

function route() {
  const id = jobIdFromUrl();
  $("#form-view").hidden = !!id;
  $("#job-view").hidden = !id;
  if (id) {
    document.title = `shadowgt job ${id.slice(0, 8)}`;
    if (state.job?.id !== id) showJob(id);
  } else {
    stopJobPolling();
    state.job = null;
    document.title = "shadowgt lab";
    delete document.body.dataset.jobStatus;
    if (location.hash === "#recent") $("#recent").scrollIntoView();
  }
  refreshRecent();
}

function navigate(url) {
  if (url !== location.pathname + location.search + location.hash) history.pushState({}, "", url);
  route();
  window.scrollTo(0, 0);
}

// ------------------------------------------------------------------ start

async function loadTimezones() {
  const r = await api("GET", "/v1/timezones");
  if (r.ok) $("#tz-list").replaceChildren(...r.data.map((z) => el("option", {value: z})));
}

function wire() {
  const form = $("#job-form");
  form.addEventListener("submit", submitJob);
  form.addEventListener("input", (ev) => {
    const f = ev.target.closest("[data-field]");
    if (f) {
      const key = f.dataset.field;
      if (key !== "scene.objects") {
        setSlot($(`[data-error-for="${CSS.escape(key)}"]`), []);
        f.closest(".field")?.classList.remove("invalid");
      }
      if (key.startsWith("location.") || key.startsWith("time.")) refreshSun();
    }
    updateDerived();
    updateEstimate();
    onFormEdited();
  });
  form.addEventListener("change", (ev) => {
    if (ev.target.name === "lens-mode") { setLensMode(lensMode()); updateDerived(); }
    if (ev.target.name === "orient-mode") setOrientMode(orientMode());
    onFormEdited();
    if (ev.target.closest("[data-field^='time.'], [data-field^='location.']")) refreshSun();
  });
  $("#objects-editor").addEventListener("input", debounce(onObjectsInput, 250));
  $("#format-objects").addEventListener("click", () => {
    const p = parseObjects($("#objects-editor").value);
    if (p.value) $("#objects-editor").value = formatObjects(p.value);
    onObjectsInput();
  });
  $("#load-preset").addEventListener("click", () => loadPreset($("#preset").value));
  $("#asset-file").addEventListener("change", uploadAsset);
  $("#tz-use").addEventListener("click", () => {
    const f = $("[data-field='location.timezone']");
    f.value = $("#tz-use").dataset.zone;
    f.dispatchEvent(new Event("input", {bubbles: true}));
  });
  $("#export-json").addEventListener("click", exportJson);
  $("#import-json").addEventListener("click", importJson);
  $("#download-json").addEventListener("click", downloadJson);
  $("#json-io").addEventListener("toggle", () => { if ($("#json-io").open) exportJson(); });
  $("#backdrop-file").addEventListener("change", uploadBackdrop);
  $("#backdrop-img").addEventListener("click", backdropClick);
  $("#solve-pose").addEventListener("click", solvePose);
  $("#download-istd").addEventListener("click", downloadArchive);
  $("#download-istd-test").addEventListener("click", downloadArchive);
  $("#preview-index").addEventListener("input", () => {
    $("#preview-slider").value = $("#preview-index").value;
    setSlot($("[data-error-for='frame_index']"), []);
    onPreviewIndex();
    markOutdated();
  });
  $("#preview-slider").addEventListener("input", () => {
    $("#preview-index").value = $("#preview-slider").value;
    setSlot($("[data-error-for='frame_index']"), []);
    onPreviewIndex();
    markOutdated();
  });
  $("#sun-plot").addEventListener("click", plotClick);
  $("#preview-btn").addEventListener("click", runPreview);
  $$("input[name=preview-view]").forEach((r) => r.addEventListener("change", previewView));

  $("#frame-slider").addEventListener("input", () => { if (state.job) state.job.follow = false; showSliderFrame(); });
  $("#view-mode").addEventListener("change", showSliderFrame);
  $("#cancel-btn").addEventListener("click", cancelJob);
  $("#download-link").addEventListener("click", downloadArchive);
  $("#key-toggle").addEventListener("click", (ev) => { ev.preventDefault(); $("#key-form").hidden ? showKeyForm("") : ($("#key-form").hidden = true); });
  $("#key-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const k = $("#api-key").value.trim();
    if (k) localStorage.setItem(KEY_STORAGE, k); else localStorage.removeItem(KEY_STORAGE);
    location.reload();
  });
  $("#reuse-btn").addEventListener("click", reuseRequest);
  $("#frame-canvas").addEventListener("click", () => openLightbox(Number($("#frame-slider").value)));
  $("#lightbox-close").addEventListener("click", () => $("#lightbox").close());
  $("#lightbox-prev").addEventListener("click", () => stepLightbox(-1));
  $("#lightbox-next").addEventListener("click", () => stepLightbox(1));
  $("#lightbox").addEventListener("click", (ev) => { if (ev.target.id === "lightbox") $("#lightbox").close(); });
  document.addEventListener("keydown", (ev) => {
    if (!$("#lightbox").open) return;
    if (ev.key === "ArrowLeft") stepLightbox(-1);
    if (ev.key === "ArrowRight") stepLightbox(1);
  });
  document.addEventListener("click", (ev) => {
    const a = ev.target.closest("a[data-nav]");
    if (!a || ev.metaKey || ev.ctrlKey || ev.shiftKey || ev.button !== 0) return;
    ev.preventDefault();
    navigate(a.getAttribute("href"));
  });
  window.addEventListener("popstate", route);
  setInterval(() => { if (!document.hidden && !$("#form-view").hidden) refreshRecent(); }, 5000);
}

async function main() {
  wire();
  linkErrors();
  route();
  const restored = restoreDraft();
  await Promise.all([loadTimezones(), loadObjectSchemas(), loadRates(), restored ? null : loadPreset(PRESETS[0], {ask: false})]);
  document.body.dataset.ready = "1";
}

main();
