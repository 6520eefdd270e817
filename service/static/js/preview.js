/* One frame rendered before submitting: the frame picker, POST /v1/previews and its polling, and
 * the "outdated" mark when the request (or the backdrop frame, backdrop.js) changes after it. */
import {api, fileSrc} from "./api.js";
import {emit, on} from "./bus.js";
import {$, $$} from "./dom.js";
import {ClientError, clearErrors, describeDetail, setSlot, showApiErrors, showFormError} from "./errors.js";
import {loadRates} from "./estimate.js";
import {collectRequest, requestJson} from "./form.js";
import {state} from "./state.js";

// A preview takes about a second: polled every 250 ms, the picture came 125 ms late on average.
// After a few seconds (a queue in front of it) the page asks less often.
const PREVIEW_POLL_MS = 100;
const PREVIEW_POLL_SLOW_MS = 500;
const PREVIEW_POLL_FAST_FOR_MS = 5000;

let previewSeq = 0;       // ignore a preview the user has since replaced
let previewJson = null;   // what the latest preview was rendered from: any change makes it "outdated"

// ------------------------------------------------------------------ the frame picker

/** The frame the preview renders (and the sun plot and sketch mark): an index into state.sunRows. */
export function previewIndex() {
  return Number($("#preview-index").value) || 0;
}

/** Pick frame i (the plot's click): the number and the slider follow. */
export function pickFrame(i) {
  $("#preview-index").value = i;
  $("#preview-slider").value = i;
  onPreviewIndex();
}

/** The frames the sun rows give: the picker's range, the index kept inside it. */
export function setFrameCount(n) {
  const slider = $("#preview-slider");
  slider.max = Math.max(0, n - 1);
  const idx = Math.min(Number($("#preview-index").value) || 0, Math.max(0, n - 1));
  $("#preview-index").value = idx;
  $("#preview-index").max = Math.max(0, n - 1);
  slider.value = idx;
  onPreviewIndex();
}

/** A draft's frame: the index alone (the next sun answer brings the slider along). */
export function restorePreviewIndex(i) {
  $("#preview-index").value = i;
}

/** The frame's line under the picker; the plot and the sketch redraw (frame:picked). */
export function onPreviewIndex() {
  const i = Number($("#preview-index").value) || 0;
  const row = state.sunRows[i];
  $("#preview-frame-info").textContent = row ?
    `frame ${i} of 0–${state.sunRows.length - 1} · ${row.time_local} · sun azimuth ${row.sun_azimuth_deg.toFixed(1)}°, elevation ${row.sun_apparent_elevation_deg.toFixed(1)}°${row.sun_apparent_elevation_deg <= 0 ? " (night: the mask is empty)" : ""}` : "";
  emit("frame:picked");
}

// ------------------------------------------------------------------ the preview

/** Forget the preview shown (a preset replaces the request). */
export function resetPreview() {
  state.lastPreview = null;
  $("#preview-result").hidden = true;
  $("#preview-status").textContent = "";
  $("#preview-index").value = 0;
}

async function previewView() {
  const p = state.lastPreview;
  if (!p) return;
  const which = $("input[name=preview-view]:checked").value;
  $("#preview-img").src = await fileSrc(p[`${which}_url`]);
}

async function runPreview() {
  const seq = ++previewSeq;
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
      status.textContent = r.status === 422 ? "the request is not valid: see the fields marked in red" : `the preview was refused (HTTP ${r.status}): ${describeDetail(r.data?.detail).join("; ")}`;
      if (r.status === 422) showApiErrors(r.data.detail, {drop: ["request"]});
      return;
    }
    const t0 = performance.now();
    for (;;) {
      if (seq !== previewSeq) return;
      const s = await api("GET", r.data.status_url);
      if (!s.ok) { status.textContent = `HTTP ${s.status}`; return; }
      const p = s.data;
      if (p.status === "finished") {
        state.lastPreview = p;
        previewJson = sentJson;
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
      const waited = performance.now() - t0;
      await new Promise((res) => setTimeout(res, waited < PREVIEW_POLL_FAST_FOR_MS ? PREVIEW_POLL_MS : PREVIEW_POLL_SLOW_MS));
    }
  } finally {
    if (seq === previewSeq) $("#preview-btn").disabled = false;
  }
}

/** What a preview depends on: the request, the frame and the backdrop. */
function previewKey() {
  return JSON.stringify([requestJson(), Number($("#preview-index").value) || 0, state.backdrop?.id || null]);
}

function markOutdated() {
  const outdated = !!state.lastPreview && previewJson !== null && previewKey() !== previewJson;
  $("#preview-outdated").hidden = !outdated;
  $("#preview-result").classList.toggle("is-outdated", outdated);
}

export function wirePreview() {
  const picked = (from, to) => () => {
    $(to).value = $(from).value;
    setSlot($("[data-error-for='frame_index']"), []);
    onPreviewIndex();
    markOutdated();
  };
  $("#preview-index").addEventListener("input", picked("#preview-index", "#preview-slider"));
  $("#preview-slider").addEventListener("input", picked("#preview-slider", "#preview-index"));
  $("#preview-btn").addEventListener("click", runPreview);
  $$("input[name=preview-view]").forEach((r) => r.addEventListener("change", previewView));
  on("form:filled", markOutdated);
  on("form:edited", markOutdated);
  on("backdrop:changed", markOutdated);
}
