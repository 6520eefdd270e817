/* The top-down sketch under the camera fields: the camera and its field of view, the objects'
 * footprints, north, and the sun's direction at the preview frame (ENU, north up). */
import {on} from "./bus.js";
import {$, svgEl} from "./dom.js";
import {collectRequest} from "./form.js";
import {parseObjects} from "./objects.js";
import {previewIndex} from "./preview.js";
import {state} from "./state.js";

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
  const row = state.sunRows[previewIndex()];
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

export function wireSketch() {
  on("form:filled", drawSketch);
  on("form:edited", drawSketch);
  on("frame:picked", drawSketch);
}
