/* The request form: each [data-field] element holds one field of the job request (its path in
 * data-field, how to read it in data-kind). collectRequest reads the form into a request,
 * fillForm writes one into it; the lens and orientation modes choose which fields count. */
import {emit} from "./bus.js";
import {$, $$} from "./dom.js";
import {ClientError, clearErrors} from "./errors.js";
import {frameFromLookAt, frameFromMatrix, frameFromRotation, hfovOf, lensValues, matrixOfFrame, norm, rotationOfFrame,
        targetOfFrame, tidy, upOfFrame, dot} from "./lens.js";
import {formatObjects, parseObjects} from "./objects.js";
import {state} from "./state.js";
import {deletePath, getPath, pruneEmpty, setPath} from "./util.js";

export function lensMode() {
  return $("input[name=lens-mode]:checked").value;
}

let shownLens = "fov", shownOrient = "look_at";  // the modes whose fields are shown (what a switch converts from)

export function setLensMode(mode) {
  shownLens = mode;
  $(`input[name=lens-mode][value=${mode}]`).checked = true;
  $$(".lens-fov").forEach((e) => (e.hidden = mode !== "fov"));
  $$(".lens-sensor").forEach((e) => (e.hidden = mode !== "sensor"));
  $$(".lens-intrinsics").forEach((e) => (e.hidden = mode !== "intrinsics"));
}

export function orientMode() {
  return $("input[name=orient-mode]:checked").value;
}

export function setOrientMode(mode) {
  shownOrient = mode;
  $(`input[name=orient-mode][value=${mode}]`).checked = true;
  for (const m of ["look_at", "rotation", "matrix"]) $$(`.orient-${m}`).forEach((e) => (e.hidden = mode !== m));
}

// ------------------------------------------------------------------ switching modes converts the values

function setNum(path, v) {
  const f = $(`[data-field='${path}']`);
  if (f && typeof v === "number" && isFinite(v)) f.value = String(tidy(v));
}

function vec(path) {
  const ins = $$(`[data-field='${path}'] input`);
  const v = ins.map((i) => (i.value.trim() === "" ? NaN : Number(i.value)));
  return v.every(isFinite) ? v : null;
}

const LENS_PATHS = {fov: ["hfov_deg"], sensor: ["sensor_width_mm", "focal_length_mm"], intrinsics: ["fx_px", "fy_px", "cx_px", "cy_px"]};

function lensFields(mode) {
  const out = {};
  for (const k of LENS_PATHS[mode]) out[k] = num(mode === "intrinsics" ? `camera.intrinsics.${k}` : `camera.${k}`);
  return out;
}

/** Show lens mode `to`, its fields filled from the mode shown before when they describe another lens (or none). */
export function switchLensMode(to) {
  const from = shownLens, w = num("camera.width_px"), h = num("camera.height_px");
  const hfov = from === to ? null : hfovOf(from, lensFields(from), w);
  if (hfov !== null && !(to === "intrinsics" && !(w > 0 && h > 0))) {
    const prev = lensFields(to), had = hfovOf(to, prev, w);
    if (had === null || Math.abs(had - hfov) > 1e-9) {
      for (const [k, v] of Object.entries(lensValues(to, hfov, w, h, prev))) setNum(to === "intrinsics" ? `camera.intrinsics.${k}` : `camera.${k}`, v);
    }
  }
  setLensMode(to);
}

function orientFrame(mode, position) {
  if (mode === "look_at") return position && frameFromLookAt(position, vec("camera.look_at_m"), vec("camera.up_m"));
  if (mode === "rotation") return frameFromRotation({yaw: num("camera.rotation_deg.yaw"), pitch: num("camera.rotation_deg.pitch"), roll: num("camera.rotation_deg.roll")});
  const m = $$("[data-field='camera.rotation_matrix'] input").map((i) => (i.value.trim() === "" ? NaN : Number(i.value)));
  return frameFromMatrix([m.slice(0, 3), m.slice(3, 6), m.slice(6, 9)]);
}

const sameFrame = (a, b) => a && b && dot(a.forward, b.forward) > 1 - 1e-12 && dot(a.right, b.right) > 1 - 1e-12;

/** Show orientation mode `to`, its fields filled from the mode shown before when they describe another orientation (or none). */
export function switchOrientMode(to) {
  const from = shownOrient, position = vec("camera.position_m");
  const frame = from === to ? null : orientFrame(from, position);
  if (frame && !sameFrame(frame, orientFrame(to, position))) {
    if (to === "rotation") {
      const r = rotationOfFrame(frame);
      for (const k of ["yaw", "pitch", "roll"]) setNum(`camera.rotation_deg.${k}`, r[k]);
    } else if (to === "matrix") {
      setFieldValue($("[data-field='camera.rotation_matrix']"), matrixOfFrame(frame).map((row) => row.map(tidy)));
    } else if (position) {
      // Keep the old target's distance: only its direction changes.
      const old = vec("camera.look_at_m");
      const dist = old ? norm(old.map((x, i) => x - position[i])) : null;
      const groundZ = num("scene.ground.z_m");
      setFieldValue($("[data-field='camera.look_at_m']"), targetOfFrame(position, frame, dist, isFinite(groundZ) ? groundZ : 0).map(tidy));
      const up = upOfFrame(frame);
      setFieldValue($("[data-field='camera.up_m']"), up ? up.map(tidy) : null);
    }
  }
  setOrientMode(to);
}

// ------------------------------------------------------------------ raw values (the draft)

/** Every field's text as typed (the objects' JSON too, broken or not) and the modes: what a reload restores. */
export function rawFields() {
  const fields = {};
  for (const f of $$("[data-field]", $("#job-form"))) {
    const ins = f.matches("input, select, textarea") ? [f] : $$("input, select, textarea", f);
    fields[f.dataset.field] = ins.map((i) => (i.type === "checkbox" ? i.checked : i.value));
  }
  return {fields, lens: lensMode(), orient: orientMode()};
}

/** Put back what rawFields() read (fields the page no longer has are skipped). */
export function applyRawFields(raw) {
  for (const f of $$("[data-field]", $("#job-form"))) {
    const vals = raw.fields?.[f.dataset.field];
    if (!Array.isArray(vals)) continue;
    const ins = f.matches("input, select, textarea") ? [f] : $$("input, select, textarea", f);
    ins.forEach((i, k) => {
      if (k >= vals.length) return;
      if (i.type === "checkbox") i.checked = !!vals[k]; else i.value = vals[k];
    });
  }
  if (raw.lens) setLensMode(raw.lens);
  if (raw.orient) setOrientMode(raw.orient);
  updateDerived();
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

export function setFieldValue(f, v) {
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

/** A number field's value, NaN when blank or not a number. */
export function num(path) {
  const f = $(`[data-field='${path}']`);
  const v = f ? Number(f.value) : NaN;
  return f && f.value.trim() !== "" && isFinite(v) ? v : NaN;
}

const DEFAULTS = {"output.images": true, "output.antialias": false, "time.skip_night": false,
                  "location.north_reference": "true", "output.mask_method": "exact", "output.distortion": "none",
                  "output.attached_shadow_mask": false};
// Parents whose every field has an input: the form's value replaces the loaded one whole.
const OWNED_PARENTS = ["camera.rotation_deg", "camera.intrinsics", "camera.distortion"];

/** The job request the form describes; sections = which top-level keys to collect. */
export function collectRequest(sections = ["location", "time", "camera", "scene", "output"]) {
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
export function requestJson() {
  try { return JSON.stringify(collectRequest()); } catch (e) { return null; }
}

/** Fill every field from a request; what it was filled with counts as unedited. Emits form:filled. */
export function fillForm(req) {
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
  updateDerived();
  state.cleanJson = requestJson();
  emit("form:filled");
}

/** After any edit to the request (by the user or a solver): the other parts follow (form:edited). */
export function formEdited() {
  emit("form:edited");
}

export function updateDerived() {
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
