/* Pose points on the backdrop frame: click a point, type its world coordinates (ENU m), and
 * POST /v1/camera-poses solves the camera's position and rotation into the camera fields. */
import {api} from "./api.js";
import {on} from "./bus.js";
import {$, el, svgEl} from "./dom.js";
import {setSlot} from "./errors.js";
import {formEdited, lensMode, num, setFieldValue, setOrientMode} from "./form.js";
import {state} from "./state.js";

let posePoints = [];  // [{u, v, x, y, z}] clicked on the backdrop

function backdropClick(ev) {
  const img = $("#backdrop-img"), b = state.backdrop;
  if (!b) return;
  const box = img.getBoundingClientRect();
  // Continuous pixel coordinates of the contract: the image spans [0, W] × [0, H].
  const u = ((ev.clientX - box.left) / box.width) * b.width_px, v = ((ev.clientY - box.top) / box.height) * b.height_px;
  posePoints.push({u: +u.toFixed(2), v: +v.toFixed(2), x: "", y: "", z: ""});
  renderPosePoints();
  $(`#pose-points tr:last-child input[data-k='x']`)?.focus();
}

function renderPosePoints(result = null) {
  const body = $("#pose-points");
  body.replaceChildren(...posePoints.map((p, i) => {
    const cell = (k, label) => el("td", {}, el("input", {type: "number", step: "any", value: p[k], "data-k": k, "aria-label": `point ${i} ${label}`,
      oninput: (ev) => { p[k] = ev.target.value; drawPoseMarks(); }}));
    const res = result ? result.points[i] : null;
    return el("tr", {"data-index": i, class: res && !res.inlier ? "outlier" : ""},
      el("td", {text: String(i)}), cell("u", "u px"), cell("v", "v px"), cell("x", "x m"), cell("y", "y m"), cell("z", "z m"),
      el("td", {class: "residual", text: res ? `${res.residual_px.toFixed(2)} px${res.inlier ? "" : " (outlier)"}` : ""}),
      el("td", {}, el("button", {type: "button", class: "small", "aria-label": `remove point ${i}`, text: "✕",
        onclick: () => { posePoints.splice(i, 1); renderPosePoints(); }})));
  }));
  drawPoseMarks();
}

function drawPoseMarks() {
  const svg = $("#backdrop-marks"), b = state.backdrop;
  if (!b) return;
  svg.setAttribute("viewBox", `0 0 ${b.width_px} ${b.height_px}`);
  svg.replaceChildren(...posePoints.flatMap((p, i) => {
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
                points: posePoints.map((p) => ({image_px: [Number(p.u), Number(p.v)], world_m: [Number(p.x), Number(p.y), Number(p.z)]}))};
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
  formEdited();
}

export function wirePose() {
  $("#backdrop-img").addEventListener("click", backdropClick);
  $("#solve-pose").addEventListener("click", solvePose);
  on("backdrop:changed", () => { posePoints = []; renderPosePoints(); });
}
