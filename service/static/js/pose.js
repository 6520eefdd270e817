/* Pose points on the backdrop frame: click a point (or type its u, v and press Enter), drag it to
 * where it belongs, type its world coordinates (ENU m), and POST /v1/camera-poses solves the
 * camera's position and rotation into the camera fields. A row left blank is that row's error,
 * never a point at (0, 0, 0); the solver's warnings (points that fix the pose badly) and the
 * position's standard error are shown with the result. */
import {api} from "./api.js";
import {emit, on} from "./bus.js";
import {$, $$, el, svgEl} from "./dom.js";
import {fieldPath, plainLoc, setSlot} from "./errors.js";
import {formEdited, lensMode, num, setFieldValue, setOrientMode} from "./form.js";
import {state} from "./state.js";

let posePoints = [];  // [{u, v, x, y, z}] as typed (strings) or clicked (numbers)
const KEYS = [["u", "u px"], ["v", "v px"], ["x", "x m"], ["y", "y m"], ["z", "z m"]];

function changed() {
  emit("pose:changed");
}

/** Continuous pixel coordinates of the contract (the image spans [0, W] × [0, H]) under a pointer event. */
function framePx(ev) {
  const box = $(".backdrop-stage").getBoundingClientRect(), b = state.backdrop;
  const u = Math.min(b.width_px, Math.max(0, ((ev.clientX - box.left) / box.width) * b.width_px));
  const v = Math.min(b.height_px, Math.max(0, ((ev.clientY - box.top) / box.height) * b.height_px));
  return [+u.toFixed(2), +v.toFixed(2)];
}

function addPoint(u, v) {
  posePoints.push({u, v, x: "", y: "", z: ""});
  renderPosePoints();
  changed();
  $("#pose-points tr:last-child input[data-k='x']")?.focus();
}

function backdropClick(ev) {
  if (!state.backdrop) return;
  addPoint(...framePx(ev));
}

/** u, v typed in the "add a point" row: Enter (or the button) adds it. */
function addTyped() {
  const u = $("#pose-add-u"), v = $("#pose-add-v"), slot = $("[data-error-for='pose-add']");
  const b = state.backdrop;
  const nu = Number(u.value), nv = Number(v.value);
  const bad = [];
  if (u.value.trim() === "" || !isFinite(nu) || nu < 0 || nu > b.width_px) bad.push(`u must be a number from 0 to ${b.width_px} (pixels from the left)`);
  if (v.value.trim() === "" || !isFinite(nv) || nv < 0 || nv > b.height_px) bad.push(`v must be a number from 0 to ${b.height_px} (pixels from the top)`);
  setSlot(slot, bad);
  if (bad.length) { (bad[0].startsWith("u") ? u : v).focus(); return; }
  u.value = ""; v.value = "";
  addPoint(nu, nv);
}

function renderPosePoints(result = null) {
  const body = $("#pose-points");
  body.replaceChildren(...posePoints.map((p, i) => {
    const cell = (k, label) => el("td", {}, el("input", {type: "number", step: "any", value: p[k], "data-k": k, "aria-label": `point ${i} ${label}`,
      oninput: (ev) => { p[k] = ev.target.value; ev.target.removeAttribute("aria-invalid"); drawPoseMarks(); changed(); }}));
    const res = result ? result.points[i] : null;
    return el("tr", {"data-index": i, class: res && !res.inlier ? "outlier" : ""},
      el("td", {text: String(i)}), ...KEYS.map(([k, label]) => cell(k, label)),
      el("td", {class: "residual", text: res ? `${res.residual_px.toFixed(2)} px${res.inlier ? "" : " (outlier)"}` : ""}),
      el("td", {}, el("button", {type: "button", class: "small", "aria-label": `remove point ${i}`, text: "✕",
        onclick: () => { posePoints.splice(i, 1); renderPosePoints(); changed(); }})));
  }));
  drawPoseMarks();
}

function drawPoseMarks() {
  const svg = $("#backdrop-marks"), b = state.backdrop;
  if (!b) return;
  svg.setAttribute("viewBox", `0 0 ${b.width_px} ${b.height_px}`);
  const r = Math.max(3, b.width_px / 90);
  svg.replaceChildren(...posePoints.flatMap((p, i) => {
    if (!isFinite(Number(p.u)) || !isFinite(Number(p.v)) || p.u === "" || p.v === "") return [];
    const t = svgEl("text", {x: Number(p.u) + r + 2, y: Number(p.v) - r - 2, class: "pose-label"}); t.textContent = String(i);
    return [svgEl("circle", {cx: Number(p.u), cy: Number(p.v), r, class: "pose-mark", "data-index": i}), t];
  }));
}

/** Drag a mark: its u, v follow the pointer. The marks layer lets clicks through to the picture
 * (pointer-events: none), its marks take them (style.css). */
function wireDrag() {
  const svg = $("#backdrop-marks");
  let dragging = null;
  svg.addEventListener("pointerdown", (ev) => {
    const mark = ev.target.closest(".pose-mark");
    if (!mark || !state.backdrop) return;
    ev.preventDefault();
    dragging = {i: Number(mark.dataset.index), id: ev.pointerId};
    mark.setPointerCapture(ev.pointerId);  // the moves follow the mark (they bubble here), past the picture's edge too
  });
  svg.addEventListener("pointermove", (ev) => {
    if (!dragging || ev.pointerId !== dragging.id) return;
    const [u, v] = framePx(ev), p = posePoints[dragging.i];
    p.u = u; p.v = v;
    const row = $(`#pose-points tr[data-index='${dragging.i}']`);
    if (row) { $("input[data-k='u']", row).value = u; $("input[data-k='v']", row).value = v; }
    // Move the mark itself: redrawing would drop the element that holds the pointer capture.
    const mark = $(`.pose-mark[data-index='${dragging.i}']`, svg), label = mark?.nextElementSibling;
    if (mark) { mark.setAttribute("cx", u); mark.setAttribute("cy", v); }
    if (label) { const r = Number(mark.getAttribute("r")); label.setAttribute("x", u + r + 2); label.setAttribute("y", v - r - 2); }
  });
  const end = (ev) => {
    if (!dragging || ev.pointerId !== dragging.id) return;
    dragging = null;
    drawPoseMarks();
    changed();
  };
  svg.addEventListener("pointerup", end);
  svg.addEventListener("pointercancel", end);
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

/** Each row's blank or unreadable values, as messages naming the row; the inputs are marked. */
function checkRows() {
  const msgs = [];
  posePoints.forEach((p, i) => {
    const bad = KEYS.filter(([k]) => String(p[k]).trim() === "" || !isFinite(Number(p[k])));
    for (const [k] of bad) $(`#pose-points tr[data-index='${i}'] input[data-k='${k}']`)?.setAttribute("aria-invalid", "true");
    if (bad.length) {
      const names = bad.map(([, label]) => label.split(" ")[0]).join(", ");
      msgs.push(`point ${i}: ${names} ${bad.length === 1 ? "is" : "are"} blank or not a number: type ${bad.some(([k]) => "xyz".includes(k)) ?
        "where the point is in the world (ENU metres)" : "where it is in the picture (pixels)"}, or remove the row`);
    }
  });
  return msgs;
}

function apiMessages(detail) {
  if (!Array.isArray(detail)) return [typeof detail === "string" ? detail : "the pose could not be solved"];
  return detail.map((e) => {
    const loc = plainLoc(e.loc);
    // points[2].world_m → "point 2 world_m": the row the table shows.
    const where = loc[0] === "points" && typeof loc[1] === "number" ? `point ${loc[1]}${loc.length > 2 ? " " + fieldPath(loc.slice(2)) : ""}` : fieldPath(loc);
    return where ? `${where}: ${e.msg}` : e.msg;
  });
}

function fmtSigma(s) {
  if (!Array.isArray(s) || !s.every((x) => typeof x === "number" && isFinite(x))) return "not known (too few points)";
  const big = Math.max(...s);
  const digits = big < 0.01 ? 4 : big < 1 ? 3 : 2;
  return `±(${s.map((x) => x.toFixed(digits)).join(", ")}) m`;
}

async function solvePose() {
  const status = $("#pose-status"), warn = $("#pose-warnings");
  setSlot($("[data-error-for='points']"), []);
  warn.hidden = true;
  $$("#pose-points input[aria-invalid]").forEach((i) => i.removeAttribute("aria-invalid"));
  const blank = checkRows();
  if (blank.length) { status.textContent = ""; setSlot($("[data-error-for='points']"), blank); return; }
  const dist = {};
  for (const k of ["k1", "k2", "p1", "p2", "k3"]) { const v = num(`camera.distortion.${k}`); if (isFinite(v)) dist[k] = v; }
  const body = {intrinsics: poseIntrinsics(), width_px: num("camera.width_px"), height_px: num("camera.height_px"),
                points: posePoints.map((p) => ({image_px: [Number(p.u), Number(p.v)], world_m: [Number(p.x), Number(p.y), Number(p.z)]}))};
  if (Object.keys(dist).length) body.distortion = dist;
  status.textContent = "solving…";
  const r = await api("POST", "/v1/camera-poses", body);
  if (!r.ok) {
    status.textContent = "";
    setSlot($("[data-error-for='points']"), apiMessages(r.data?.detail));
    return;
  }
  const a = r.data;
  setOrientMode("matrix");
  setFieldValue($("[data-field='camera.rotation_matrix']"), a.rotation_matrix);
  setFieldValue($("[data-field='camera.position_m']"), a.position_m);
  renderPosePoints(a);
  status.textContent = `solved: RMS ${a.reprojection_error_px.toFixed(3)} px over ${a.points.length - a.outliers.length} points` +
    (a.outliers.length ? `; outliers ${a.outliers.join(", ")}` : "") +
    ` · position ${fmtSigma(a.position_sigma_m)}` +
    ` · yaw ${a.rotation_deg.yaw.toFixed(2)}°, pitch ${a.rotation_deg.pitch.toFixed(2)}°, roll ${a.rotation_deg.roll.toFixed(2)}°`;
  $("#pose-sigma").textContent = fmtSigma(a.position_sigma_m);
  const warnings = a.warnings || [];
  warn.hidden = !warnings.length;
  warn.replaceChildren(...warnings.map((w) => el("span", {class: "msg", text: w.msg})));
  formEdited();
}

/** What the draft keeps: the points as typed. */
export function posePointsDraft() {
  return posePoints.map((p) => ({...p}));
}

export function restorePosePoints(points) {
  posePoints = points.filter((p) => p && typeof p === "object").map((p) => ({u: p.u ?? "", v: p.v ?? "", x: p.x ?? "", y: p.y ?? "", z: p.z ?? ""}));
  renderPosePoints();
}

export function wirePose() {
  $("#backdrop-img").addEventListener("click", backdropClick);
  $("#pose-add").addEventListener("click", addTyped);
  for (const id of ["#pose-add-u", "#pose-add-v"]) {
    $(id).addEventListener("keydown", (ev) => { if (ev.key === "Enter") { ev.preventDefault(); addTyped(); } });
  }
  $("#solve-pose").addEventListener("click", solvePose);
  wireDrag();
  on("backdrop:changed", (opts) => {
    if (!opts?.keepPoints) { posePoints = []; $("#pose-status").textContent = ""; $("#pose-warnings").hidden = true; }
    renderPosePoints();
  });
}
