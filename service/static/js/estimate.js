/* The time estimate beside the submit button: the reference rates (GET /v1/estimate-rates), scaled
 * by how long the latest preview took on the real workers, times the daylight frames. */
import {api} from "./api.js";
import {$} from "./dom.js";
import {collectRequest} from "./form.js";
import {state} from "./state.js";
import {isStale} from "./summary.js";
import {fmtDuration} from "./util.js";

let rates = null;  // GET /v1/estimate-rates

export async function loadRates() {
  const r = await api("GET", "/v1/estimate-rates");
  if (r.ok) rates = r.data;
  updateEstimate();
}

function passesFactor(req) {
  // The reference rates were measured with the exact mask and images (3 renders a frame).
  const out = req.output || {};
  const passes = out.mask_method === "difference" ? 2 : out.images === false ? 1 : 3;
  return passes / 3;
}

export function updateEstimate() {
  const rows = state.sunRows;
  const est = $("#estimate"), note = $("#estimate-note");
  if (isStale()) { est.textContent = "computing…"; note.textContent = ""; return; }  // the frames are being counted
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
