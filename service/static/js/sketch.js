/* The top-down sketch under the camera fields (ENU, north up): every object at its true footprint
 * (footprints.js: map buildings with their courtyards, meshes as their convex hulls), the terrain's
 * contour lines, the camera and its field of view reaching to the far side of the scene, its
 * target point, north, and the sun's direction at the preview frame.
 *
 * The svg's data-scale (px a metre) and data-cx, data-cy (the metres at its centre) let a test
 * read the drawn footprints back in metres. */
import {assetRecord} from "./assets.js";
import {on} from "./bus.js";
import {$, svgEl} from "./dom.js";
import {collectRequest} from "./form.js";
import {footprints, terrainContours} from "./footprints.js";
import {frameFromLookAt, frameFromMatrix, frameFromRotation, hfovOf} from "./lens.js";
import {parseObjects} from "./objects.js";
import {previewIndex} from "./preview.js";
import {state} from "./state.js";

/** The camera from the fields: its position, heading (unit [east, north] of the axis, null looking straight down or up), hfov, target. */
function sketchCamera(c) {
  const p = c.position_m;
  if (!Array.isArray(p) || !p.every((x) => typeof x === "number" && isFinite(x))) return null;
  let frame = null;
  if (c.rotation_matrix) frame = frameFromMatrix(c.rotation_matrix);
  else if (c.rotation_deg) frame = frameFromRotation({roll: 0, ...c.rotation_deg});
  else frame = frameFromLookAt(p, c.look_at_m, c.up_m);
  if (!frame) return null;
  const [fx, fy] = frame.forward, h = Math.hypot(fx, fy);
  const w = Number(c.width_px) || 1;
  const hfov = c.intrinsics ? hfovOf("intrinsics", c.intrinsics, w) :
    c.sensor_width_mm != null ? hfovOf("sensor", c, w) : hfovOf("fov", c, w);
  const target = !c.rotation_matrix && !c.rotation_deg && Array.isArray(c.look_at_m) ? c.look_at_m : null;
  return {p, heading: h > 1e-9 ? [fx / h, fy / h] : null, hfov: hfov ?? 50, target};
}

function ringPath(ring, X, Y) {
  return "M" + ring.map((q) => `${X(q[0]).toFixed(2)},${Y(q[1]).toFixed(2)}`).join("L") + "Z";
}

function drawSketch() {
  const svg = $("#sketch");
  if (!svg) return;
  svg.replaceChildren();
  const S = 320, M = 22;
  let req = {};
  try { req = collectRequest(["camera", "location"]); } catch (e) { /* drawn from what reads */ }
  let hf = null;
  try { hf = collectRequest(["scene"]).scene?.ground?.heightfield ?? null; } catch (e) { hf = null; }
  const cam = sketchCamera(req.camera || {});
  const parsed = parseObjects($("#objects-editor").value);
  const polys = footprints(parsed.value || [], {location: req.location, assetRecord});
  const terrain = terrainContours(hf);
  const pts = polys.flatMap((f) => f.rings[0]);
  if (terrain) pts.push(...terrain.extent);
  if (cam) pts.push([cam.p[0], cam.p[1]]);
  if (cam?.target) pts.push([cam.target[0], cam.target[1]]);
  if (!pts.length) { svg.dataset.objects = 0; return; }
  const xs = pts.map((q) => q[0]), ys = pts.map((q) => q[1]);
  const [xa, xb, ya, yb] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const cx = (xa + xb) / 2, cy = (ya + yb) / 2;
  const span = Math.max(1e-6, xb - xa, yb - ya) * 1.08;
  const k = (S - 2 * M) / span;
  const X = (x) => S / 2 + (x - cx) * k, Y = (y) => S / 2 - (y - cy) * k;  // north up
  Object.assign(svg.dataset, {scale: k, cx, cy, size: S});
  svg.append(svgEl("rect", {x: 0, y: 0, width: S, height: S, class: "sk-bg"}));
  if (terrain) {
    const g = svgEl("g", {class: "sk-terrain"});
    const [[tx0, ty0], [tx1, ty1]] = terrain.extent;
    g.append(svgEl("rect", {x: X(tx0), y: Y(ty1), width: (tx1 - tx0) * k, height: (ty1 - ty0) * k, class: "sk-terrain-extent"}));
    for (const line of terrain.lines) {
      const d = line.segments.map(([a, b]) => `M${X(a[0]).toFixed(2)},${Y(a[1]).toFixed(2)}L${X(b[0]).toFixed(2)},${Y(b[1]).toFixed(2)}`).join("");
      g.append(svgEl("path", {d, class: "sk-contour", "data-level": line.level}));
    }
    svg.append(g);
    svg.dataset.contours = terrain.lines.length;
  } else delete svg.dataset.contours;
  const g = svgEl("g", {class: "sk-objects"});
  for (const f of polys) {
    // Holes cut out by the even-odd rule: a courtyard shows the ground.
    g.append(svgEl("path", {d: f.rings.map((r) => ringPath(r, X, Y)).join(""), "fill-rule": "evenodd", class: `sk-object sk-${f.type}`,
                            "data-index": f.index, "data-type": f.type}));
  }
  svg.append(g);
  svg.dataset.objects = polys.length;
  if (cam) {
    const px = X(cam.p[0]), py = Y(cam.p[1]);
    if (cam.heading) {
      // To the far side of everything drawn: the target, the objects and the terrain lie within reach.
      const reach = Math.max(...pts.map((q) => Math.hypot(q[0] - cam.p[0], q[1] - cam.p[1]))) * 1.05 * k;
      const L = Math.max(S * 0.3, reach), half = Math.min(85, cam.hfov / 2) * Math.PI / 180;
      const a = Math.atan2(cam.heading[0], cam.heading[1]);  // clockwise from north
      const ray = (d) => `${(px + L * Math.sin(a + d)).toFixed(1)},${(py - L * Math.cos(a + d)).toFixed(1)}`;
      svg.append(svgEl("polygon", {points: `${px.toFixed(1)},${py.toFixed(1)} ${ray(-half)} ${ray(half)}`, class: "sk-fov"}));
    } else {
      svg.append(svgEl("circle", {cx: px, cy: py, r: 14, class: "sk-fov"}));  // looking straight down or up
    }
    if (cam.target) {
      const tx = X(cam.target[0]), ty = Y(cam.target[1]);
      svg.append(svgEl("path", {d: `M${tx - 5},${ty - 5}L${tx + 5},${ty + 5}M${tx - 5},${ty + 5}L${tx + 5},${ty - 5}`, class: "sk-target"}));
    }
    svg.append(svgEl("circle", {cx: px, cy: py, r: 5, class: "sk-camera"}));
  }
  // North arrow (the scene's +y).
  const n = svgEl("g", {class: "sk-north"});
  n.append(svgEl("path", {d: `M${S - 18},40 L${S - 24},56 L${S - 18},52 L${S - 12},56 Z`}));
  const nt = svgEl("text", {x: S - 18, y: 34, "text-anchor": "middle"}); nt.textContent = "N"; n.append(nt);
  svg.append(n);
  scaleBar(svg, S, k);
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

/** A scale bar of a round length (1, 2 or 5 × 10ⁿ m) about a fifth of the sketch wide. */
function scaleBar(svg, S, k) {
  const want = (S / 5) / k, p = 10 ** Math.floor(Math.log10(want));
  const m = [1, 2, 5, 10].map((x) => x * p).filter((x) => x <= want).pop() || p;
  const w = m * k, x0 = 10, y0 = 22;
  svg.append(svgEl("path", {d: `M${x0},${y0 - 5}V${y0}H${x0 + w}V${y0 - 5}`, class: "sk-scale"}));
  const t = svgEl("text", {x: x0 + w + 5, y: y0, class: "sk-label"});
  t.textContent = m >= 1000 ? `${m / 1000} km` : `${Number(m.toPrecision(3))} m`;
  svg.append(t);
}

export function wireSketch() {
  on("form:filled", drawSketch);
  on("form:edited", drawSketch);
  on("frame:picked", drawSketch);
  on("assets:loaded", drawSketch);
}
