/* The job page: GET /v1/jobs/<id> polled until the job ends (status, progress, time left,
 * warnings), its frame table a page at a time, the frame slider and thumbnails, cancel,
 * the downloads, and "new job from this request". */
import {api, apiKey, authHeaders} from "./api.js";
import {emit} from "./bus.js";
import {$, badge, el} from "./dom.js";
import {saveDraft} from "./draft.js";
import {fillForm} from "./form.js";
import {refreshRecent} from "./recent.js";
import {navigate} from "./router.js";
import {state} from "./state.js";
import {fmtDuration, fmtWhen, localClock} from "./util.js";
import {frameInfo, openLightbox, paint} from "./viewer.js";

const TERMINAL = new Set(["finished", "failed", "canceled"]);
const FRAME_PAGE = 1000;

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

function stopJobPolling() {
  if (state.job?.timer) clearTimeout(state.job.timer);
}

const FOOTAGE_MODES = [["footage_overlay", "footage with the truth"], ["footage", "footage"]];

const footageTimed = (req) => !!(req?.time && typeof req.time === "object" && "footage" in req.time);

/** A job timed by footage: its view modes, the footage, truth and mask side by side, the overlay video; gone for another job. */
function showFootageParts(on) {
  const sel = $("#view-mode");
  for (const [value, label] of FOOTAGE_MODES) {
    const opt = sel.querySelector(`option[value='${value}']`);
    if (on && !opt) sel.append(el("option", {value, text: label}));
    if (!on && opt) { if (sel.value === value) sel.value = "overlay"; opt.remove(); }
  }
  $("#footage-side").hidden = !on;
  $("#overlay-video-link").hidden = !on;
  if (!on) { $("#overlay-video-box").hidden = true; $("#overlay-video").removeAttribute("src"); }
}

/** Once a footage-timed job has ended: its overlay.mp4 (encoded after the last frame) in the player and the link. */
async function loadOverlayVideo(j) {
  const url = `/v1/jobs/${j.id}/overlay.mp4`, status = $("#overlay-video-status");
  $("#overlay-video-box").hidden = false;
  for (let tries = 0; tries < 120 && state.job === j; tries++) {
    const r = await fetch(url, {headers: {...authHeaders(), Range: "bytes=0-0"}});
    if (state.job !== j) return;
    if (r.ok) {
      // A key cannot ride on <video src>: then the file comes as a blob.
      $("#overlay-video").src = apiKey() ? URL.createObjectURL(await (await fetch(url, {headers: authHeaders()})).blob()) : url;
      status.textContent = "";
      return;
    }
    const detail = (await r.json().catch(() => ({}))).detail;
    if (r.status !== 409 || /could not be made/.test(detail || "")) { status.textContent = `no overlay video: ${detail || `HTTP ${r.status}`}`; return; }
    status.textContent = "the overlay video is being made…";
    await new Promise((res) => setTimeout(res, 1000 * Math.min(5, Number(r.headers.get("Retry-After")) || 2)));
  }
}

/** Leave the job page: stop following the job. */
export function closeJob() {
  stopJobPolling();
  state.job = null;
  delete document.body.dataset.jobStatus;
}

/** Show job `id` and follow it until it ends. */
export function showJob(id) {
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
  $("#overlay-video-link").href = `/v1/jobs/${id}/overlay.mp4`;
  showFootageParts(false);
  $("#job-warnings").hidden = true;
  $("#failed-frames").hidden = true;
  setProgress(0, 0, 0);
  $("#job-activity").textContent = "";
  $("#no-frames").hidden = true;
  $("#reuse-btn").classList.remove("primary");
  ["#download-link", "#download-istd", "#download-istd-test"].forEach((sel) => ($(sel).hidden = false));
  if (!jobRates) api("GET", "/v1/estimate-rates").then((r) => { if (r.ok) jobRates = r.data; });
  emit("job:shown", id);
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

let jobRates = null;  // GET /v1/estimate-rates, once a job page is shown

/** The main action once a job has ended: the archive when it holds frames, else a new job from the request. */
function showDownloads(job) {
  const none = TERMINAL.has(job.status) && job.frames_done === 0;
  const links = ["#download-link", "#download-istd", "#download-istd-test"];
  for (const sel of links) $(sel).hidden = none;
  $("#no-frames").hidden = !none;
  $("#no-frames").textContent = none ? `No frame was rendered before the job ${job.status === "canceled" ? "was canceled" : "ended"}: there is nothing to download.` : "";
  $("#reuse-btn").classList.toggle("primary", none);
}

/** What the job is doing while no frame has come yet (or since): its chunks, and when the first frames are due. */
export function describeActivity(job, rates) {
  if (TERMINAL.has(job.status)) return "";
  const total = job.chunks_total, queued = job.chunks_queued ?? 0, running = job.chunks_running ?? 0;
  const parts = [];
  if (total != null) {
    const frames = job.chunk_frames ? ` of up to ${job.chunk_frames.toLocaleString()} frames` : "";
    parts.push(`${total.toLocaleString()} chunk${total === 1 ? "" : "s"}${frames}: ${running} rendering, ${queued} on the queue, ${(job.chunks_ended ?? 0)} done`);
  }
  const ended = job.frames_done + job.frames_failed;
  if (job.status === "queued" || (!running && !ended)) {
    const w = rates?.workers;
    parts.unshift(w === 0 ? "waiting for a worker: none is running (start one with `shadowgt worker`)" :
      `waiting for a worker${w ? ` (${w} registered, busy with earlier work)` : ""}`);
  } else if (!ended) {
    parts.unshift("rendering the first batch of frames");
    const due = firstFramesDue(job, rates);
    if (due) {
      const left = (due - Date.now()) / 1000;
      parts.push(left > 1 ? `the first frames are due in about ${fmtDuration(left)}` : "the first frames are due any moment now");
    }
  }
  return parts.join(" · ");
}

/** When a chunk's first batch should end: its start + POV-Ray's start-up + a process's share of the chunk's frames. */
function firstFramesDue(job, rates) {
  if (!rates || !job.started_at || !job.chunk_frames) return null;
  const cam = job.request?.camera || {}, out = job.request?.output || {};
  const mp = (Number(cam.width_px) || 0) * (Number(cam.height_px) || 0) / 1e6;
  const passes = out.mask_method === "difference" ? 2 : out.images === false ? 1 : 3;
  const perFrame = rates.frame_overhead_s + mp * rates.s_per_megapixel * passes / 3;
  const batch = Math.ceil(job.chunk_frames / Math.max(1, rates.render_processes || 1));
  return Date.parse(job.started_at) + 1000 * (rates.preview_startup_s + batch * perFrame);
}

function describeRequest(req) {
  const loc = req.location || {}, t = req.time || {}, cam = req.camera || {}, n = (req.scene?.objects || []).length;
  const when = footageTimed(req) ? `footage ${String(t.footage).slice(0, 12)}… ${t.every_s ? `one frame every ${t.every_s} s` : t.every_frames ? `every ${t.every_frames}th frame` : "every frame"}` :
    t.instants ? `${t.instants.length} instants` : `${t.start} → ${t.end} every ${t.step_s} s`;
  return `${loc.latitude_deg}°, ${loc.longitude_deg}° (${loc.timezone}) · ${when}` +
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
  const first = !j.request;
  if (first && footageTimed(job.request)) showFootageParts(true);
  j.request = job.request;
  if (first) emit("job:loaded");
  if (statusChanged && job.status === "finished" && footageTimed(job.request)) loadOverlayVideo(j);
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
  $("#job-activity").textContent = describeActivity(job, jobRates);
  showDownloads(job);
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
  emit("job:frames");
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
  if (f.footage_url) paintSideBySide(f);
  try {
    await paint(canvas, f, $("#view-mode").value);
    if (Number($("#frame-slider").value) === i) { canvas.hidden = false; ph.hidden = true; }
  } catch (e) {
    canvas.hidden = true; ph.hidden = false; ph.textContent = e.message;
  }
}

/** The slider's frame as the footage with the truth, the mask and the footage, side by side. */
function paintSideBySide(f) {
  for (const mode of ["footage_overlay", "mask", "footage"]) paint($(`#side-${mode}`), f, mode).catch(() => {});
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

export function wireJob() {
  $("#download-istd").addEventListener("click", downloadArchive);
  $("#download-istd-test").addEventListener("click", downloadArchive);
  $("#frame-slider").addEventListener("input", () => { if (state.job) state.job.follow = false; showSliderFrame(); });
  $("#view-mode").addEventListener("change", showSliderFrame);
  $("#cancel-btn").addEventListener("click", cancelJob);
  $("#download-link").addEventListener("click", downloadArchive);
  $("#reuse-btn").addEventListener("click", reuseRequest);
  $("#frame-canvas").addEventListener("click", () => openLightbox(Number($("#frame-slider").value)));
}
