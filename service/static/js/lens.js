/* The camera's lens and orientation in each of the form's modes, and the conversions between them
 * (shadowgt/camera.py's conventions). No DOM: numbers in, numbers out, null where a mode's values
 * cannot be read.
 *
 * Lens: hfov_deg; sensor_width_mm with focal_length_mm (hfov = 2·atan(d / 2f)); intrinsics
 * {fx_px, fy_px, cx_px, cy_px} (hfov = 2·atan((W/2) / fx) for a centred principal point).
 * Orientation: look_at_m (with up_m, default Up); rotation_deg {yaw clockwise from north, pitch
 * above the horizontal, roll clockwise seen from behind}; rotation_matrix (OpenCV's world → camera
 * R, rows right, down, forward in ENU).
 */

const RAD = Math.PI / 180;
const fin = (...xs) => xs.every((x) => typeof x === "number" && isFinite(x));

export const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
export const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
export const norm = (a) => Math.hypot(a[0], a[1], a[2]);
const unit = (a) => { const n = norm(a); return n > 0 ? a.map((x) => x / n) : null; };

// ------------------------------------------------------------------ lens

/** Horizontal field of view (degrees) of a lens in any mode; null when it cannot be read. */
export function hfovOf(mode, v, widthPx) {
  if (mode === "fov") return fin(v.hfov_deg) && v.hfov_deg > 0 && v.hfov_deg < 180 ? v.hfov_deg : null;
  if (mode === "sensor") return fin(v.sensor_width_mm, v.focal_length_mm) && v.sensor_width_mm > 0 && v.focal_length_mm > 0 ?
    2 * Math.atan(v.sensor_width_mm / (2 * v.focal_length_mm)) / RAD : null;
  if (mode === "intrinsics") return fin(v.fx_px, widthPx) && v.fx_px > 0 && widthPx > 0 ? 2 * Math.atan(widthPx / 2 / v.fx_px) / RAD : null;
  return null;
}

/** The values of lens mode `to` that give the field of view `hfov` (keeping what `prev` holds where it fits). */
export function lensValues(to, hfov, widthPx, heightPx, prev = {}) {
  const t = Math.tan((hfov * RAD) / 2);
  if (to === "fov") return {hfov_deg: round(hfov)};
  if (to === "sensor") {
    // Keep the sensor the user typed (or a full-frame 36 mm one) and find the focal length.
    const d = fin(prev.sensor_width_mm) && prev.sensor_width_mm > 0 ? prev.sensor_width_mm : 36;
    return {sensor_width_mm: d, focal_length_mm: round(d / (2 * t))};
  }
  if (to === "intrinsics") {
    const f = round(widthPx / 2 / t);
    const sameF = fin(prev.fx_px) && Math.abs(prev.fx_px - f) <= 1e-6 * f;
    return {fx_px: sameF ? prev.fx_px : f, fy_px: sameF && fin(prev.fy_px) ? prev.fy_px : f,
            cx_px: fin(prev.cx_px) ? prev.cx_px : widthPx / 2, cy_px: fin(prev.cy_px) ? prev.cy_px : heightPx / 2};
  }
  return {};
}

function round(x) {
  return Number(x.toPrecision(12));  // what a person would type; exact to well under a micro-pixel
}

// ------------------------------------------------------------------ orientation

/** (forward, right, up) unit vectors in ENU from yaw, pitch, roll (degrees), as rotation_forward_right_up. */
export function frameFromRotation({yaw, pitch, roll = 0}) {
  if (!fin(yaw, pitch, roll)) return null;
  const psi = yaw * RAD, th = pitch * RAD, ph = roll * RAD;
  const forward = [Math.sin(psi) * Math.cos(th), Math.cos(psi) * Math.cos(th), Math.sin(th)];
  const right0 = [Math.cos(psi), -Math.sin(psi), 0];
  const up0 = cross(right0, forward);
  const right = right0.map((x, i) => Math.cos(ph) * x - Math.sin(ph) * up0[i]);
  const up = right0.map((x, i) => Math.sin(ph) * x + Math.cos(ph) * up0[i]);
  return {forward, right, up};
}

/** The frame of a camera at `position` looking at `target` with `up` (default Up), as the server builds it. */
export function frameFromLookAt(position, target, up = null) {
  if (!Array.isArray(position) || !Array.isArray(target) || !fin(...position, ...target)) return null;
  const forward = unit(target.map((x, i) => x - position[i]));
  if (!forward) return null;
  const hint = up && fin(...up) && norm(up) > 0 ? unit(up) : [0, 0, 1];
  let right = cross(forward, hint);
  if (norm(right) < 1e-9) right = cross(forward, [0, 1, 0]);
  if (norm(right) < 1e-9) right = cross(forward, [0, 0, 1]);
  right = unit(right);
  return {forward, right, up: cross(right, forward)};
}

/** The frame of OpenCV's R (rows right, down, forward); null unless it is a rotation (to 1e-3). */
export function frameFromMatrix(m) {
  if (!Array.isArray(m) || m.length !== 3 || !m.every((r) => Array.isArray(r) && r.length === 3 && fin(...r))) return null;
  const [right, down, forward] = m;
  const ok = [right, down, forward].every((r) => Math.abs(norm(r) - 1) < 1e-3) &&
    Math.abs(dot(right, down)) < 1e-3 && Math.abs(dot(right, forward)) < 1e-3 && Math.abs(dot(down, forward)) < 1e-3;
  return ok ? {forward, right, up: down.map((x) => -x)} : null;
}

/** Yaw, pitch, roll (degrees) of a frame, the inverse of frameFromRotation (shadowgt.pose.rotation_deg_from_matrix). */
export function rotationOfFrame({forward, right}) {
  const horiz = Math.hypot(forward[0], forward[1]);
  const pitch = Math.atan2(forward[2], horiz) / RAD;
  if (horiz < 1e-12) return {yaw: Math.atan2(-right[1], right[0]) / RAD, pitch, roll: 0};
  const yaw = Math.atan2(forward[0], forward[1]);
  const right0 = [Math.cos(yaw), -Math.sin(yaw), 0];
  const up0 = cross(right0, unit(forward));
  return {yaw: yaw / RAD, pitch, roll: Math.atan2(-dot(right, up0), dot(right, right0)) / RAD};
}

/** OpenCV's R of a frame: rows right, down, forward. */
export function matrixOfFrame({forward, right, up}) {
  return [right, up.map((x) => -x), forward];
}

/** A target point for a frame: `distance` metres along the axis (where the axis meets the ground when it looks down). */
export function targetOfFrame(position, {forward}, distance = null, groundZ = 0) {
  let d = distance;
  if (!(d > 0)) d = forward[2] < -0.05 ? (position[2] - groundZ) / -forward[2] : 10;
  if (!(d > 0) || !isFinite(d)) d = 10;
  return position.map((x, i) => x + d * forward[i]);
}

/** The up vector a target-point camera needs to keep a frame's roll (null when Up, the default, gives it). */
export function upOfFrame(frame) {
  const level = frameFromLookAt([0, 0, 0], frame.forward, null);
  if (level && dot(level.up, frame.up) > 1 - 1e-9) return null;
  return frame.up;
}

/** Round each value to what a person types back (12 significant digits), for fields filled by a conversion. */
export function tidy(x) {
  return typeof x === "number" && isFinite(x) ? (Math.abs(x) < 1e-12 ? 0 : round(x)) : x;
}
