/* The job page's fit to labelled frames (POST /v1/fits): cast shadows labelled on frames (polygons
 * drawn on the frame or on your own footage frame, or an uploaded mask), the free parameters with
 * their bounds, the fit's progress, its parameters with uncertainties, the before/after plot and
 * overlays, and a new job from the fitted request. The fit itself runs in a worker. */
import {api, fileSrc} from "./api.js";
import {postAsset} from "./assets.js";
import {on} from "./bus.js";
import {$, el} from "./dom.js";
import {saveDraft} from "./draft.js";
import {describeDetail} from "./errors.js";
import {fillForm} from "./form.js";
import {frameFromLookAt, rotationOfFrame} from "./lens.js";
import {navigate} from "./router.js";
import {state} from "./state.js";
import {paint} from "./viewer.js";

const ENDED = new Set(["finished", "failed", "canceled"]);
// A free parameter's default half-width around its value (in the field's unit), by the path's end.
const SPANS = [[/rotation_deg\./, () => 3], [/position_m\[/, () => 1], [/hfov_deg$/, () => 5], [/fx_px$/, (v) => 0.1 * v],
               [/clock_offset_s$/, () => 600], [/yaw_deg$/, () => 10], [/scale$/, () => 0.2],
               [/_m$/, (v) => 0.2 * Math.abs(v) || 1]];
const spanOf = (path, v) => (SPANS.find(([re]) => re.test(path))?.[1] ?? ((x) => Math.max(0.1 * Math.abs(x), 0.1)))(v);

let fit = null;  // this job's labels, polygons, background and fit; reset with each job shown

function reset(jobId) {
  if (fit?.timer) clearTimeout(fit.timer);
  fit = {jobId, labels: [], polygons: [], current: [], background: null, id: null, timer: null, seq: 0};
  $("#fit-labels").replaceChildren();
  $("#fit-free").replaceChildren();
  $("#fit-result").hidden = true;
  $("#fit-run").hidden = true;
  $("#fit-cancel").hidden = true;
  showError([]);
  $("#fit-status").textContent = "";
  $("#fit-progress-bar").style.width = "0%";
  $("#fit-progress-label").textContent = "0%";
  delete document.body.dataset.fitStatus;
  showLabels();
}

function showError(lines) {
  $("#fit-error").hidden = !lines.length;
  $("#fit-error").replaceChildren(...lines.map((t) => el("span", {class: "msg", text: t})));
}

const cameraSize = () => [Number(state.job?.request?.camera?.width_px) || 0, Number(state.job?.request?.camera?.height_px) || 0];
const frameIndex = () => Number($("#frame-slider").value) || 0;
const round = (x) => Number(x.toPrecision(6));

// ------------------------------------------------------------------ labelling a frame

async function drawCanvas() {
  const [w, h] = cameraSize();
  const c = $("#fit-canvas"), f = state.job?.frames?.[frameIndex()];
  if (!w || !h) return;
  $("#fit-frame").textContent = `frame ${frameIndex()}`;
  let under = null;
  if (!fit.background && f?.status === "done") {
    under = document.createElement("canvas");
    try { await paint(under, f, f.image_url ? "image" : "mask"); } catch (e) { under = null; }
  }
  if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  const ctx = c.getContext("2d");
  ctx.fillStyle = "#40464f";
  ctx.fillRect(0, 0, w, h);
  if (fit.background || under) ctx.drawImage(fit.background || under, 0, 0, w, h);
  ctx.lineWidth = Math.max(1, w / 320);
  for (const poly of [...fit.polygons, fit.current]) {
    if (!poly.length) continue;
    ctx.beginPath();
    poly.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    if (poly !== fit.current) { ctx.closePath(); ctx.fillStyle = "rgba(0, 200, 255, 0.45)"; ctx.fill(); }
    ctx.strokeStyle = "#00c8ff";
    ctx.stroke();
  }
  ctx.fillStyle = "#ffd400";
  for (const [x, y] of fit.current) ctx.fillRect(x - ctx.lineWidth, y - ctx.lineWidth, 2 * ctx.lineWidth, 2 * ctx.lineWidth);
  $("#fit-points").textContent = `${fit.polygons.length} polygon${fit.polygons.length === 1 ? "" : "s"}` +
    (fit.current.length ? `, ${fit.current.length} point${fit.current.length === 1 ? "" : "s"} of the next` : "");
}

function addPoint(ev) {
  const c = $("#fit-canvas"), r = c.getBoundingClientRect();
  // Camera pixels, continuous: pixel (i, j) spans [i, i + 1) × [j, j + 1); COCO's convention.
  fit.current.push([round((ev.clientX - r.left) * c.width / r.width), round((ev.clientY - r.top) * c.height / r.height)]);
  drawCanvas();
}

function closePolygon() {
  if (fit.current.length >= 3) fit.polygons.push(fit.current);
  fit.current = [];
  drawCanvas();
}

function addDrawnLabel() {
  closePolygon();
  if (!fit.polygons.length) { showError(["draw a polygon first: click its corners on the frame (three at least)"]); return; }
  fit.labels.push({frame: frameIndex(), polygons: fit.polygons.map((p) => p.flat()), holdout: false});
  fit.polygons = [];
  showError([]);
  showLabels();
  drawCanvas();
}

async function uploadMask(ev) {
  const file = ev.target.files[0];
  ev.target.value = "";
  if (!file) return;
  const r = await postAsset(file, file.name);
  if (!r.ok) { showError([`the mask was not stored: ${describeDetail(r.data?.detail).join("; ")}`]); return; }
  fit.labels.push({frame: frameIndex(), mask: r.data.id, name: file.name, url: URL.createObjectURL(file), holdout: false});
  showError([]);
  showLabels();
}

function loadBackground(ev) {
  const file = ev.target.files[0];
  if (!file) { fit.background = null; drawCanvas(); return; }
  const img = new Image();
  img.onload = () => { fit.background = img; drawCanvas(); };
  img.src = URL.createObjectURL(file);
}

function showLabels() {
  $("#fit-labels").replaceChildren(...fit.labels.map((lab, k) => el("tr", {},
    el("td", {text: `${k}`}), el("td", {text: `frame ${lab.frame}`}),
    el("td", {text: lab.mask ? `mask ${lab.name}` : `${lab.polygons.length} polygon${lab.polygons.length === 1 ? "" : "s"}`}),
    el("td", {}, el("label", {}, el("input", {type: "checkbox", class: "fit-holdout", checked: lab.holdout,
      onchange: (e) => { lab.holdout = e.target.checked; }}), " held out")),
    el("td", {}, el("button", {type: "button", class: "small", "aria-label": `remove label ${k}`,
      onclick: () => { fit.labels.splice(k, 1); showLabels(); }}, "✕")))));
  $("#fit-labels-none").hidden = fit.labels.length > 0;
}

// ------------------------------------------------------------------ free parameters

/** A request's value at a dotted path with [i] indices; what the fit takes as nominal where a field is left out. */
export function nominalOf(req, path) {
  if (path === "time.clock_offset_s") return req.time?.clock_offset_s ?? 0;
  const rot = /^camera\.rotation_deg\.(yaw|pitch|roll)$/.exec(path);
  if (rot && !req.camera?.rotation_deg && req.camera?.look_at_m) {
    const frame = frameFromLookAt(req.camera.position_m, req.camera.look_at_m, req.camera.up_m);
    return frame ? rotationOfFrame(frame)[rot[1]] : null;
  }
  const keys = path.split(/\.|\[(\d+)\]/).filter((k) => k !== undefined && k !== "");
  const v = keys.reduce((o, k) => (o == null ? undefined : o[/^\d+$/.test(k) ? Number(k) : k]), req);
  if (typeof v === "number") return v;
  if (/(^|\.)(height_)?scale$/.test(path)) return 1;
  if (/(yaw_deg|roll)$/.test(path)) return 0;
  return null;
}

function suggestedPaths(req) {
  const cam = req.camera || {};
  const out = ["camera.rotation_deg.yaw", "camera.rotation_deg.pitch", "camera.rotation_deg.roll",
               "camera.position_m[0]", "camera.position_m[1]", "camera.position_m[2]",
               cam.intrinsics ? "camera.intrinsics.fx_px" : "camera.hfov_deg", "time.clock_offset_s"];
  (req.scene?.objects || []).forEach((o, k) => {
    if (o.type === "buildings") { out.push(`scene.objects[${k}].height_scale`); return; }
    for (const [key, v] of Object.entries(o)) {
      if (typeof v === "number") out.push(`scene.objects[${k}].${key}`);
      else if (Array.isArray(v) && v.length === 3 && v.every((x) => typeof x === "number")) v.forEach((_, i) => out.push(`scene.objects[${k}].${key}[${i}]`));
    }
  });
  return out;
}

function addFreeRow(path = "") {
  const low = el("input", {type: "number", step: "any", class: "fit-low", "aria-label": "lower bound"});
  const high = el("input", {type: "number", step: "any", class: "fit-high", "aria-label": "upper bound"});
  const name = el("input", {type: "text", list: "fit-paths", class: "fit-path", spellcheck: "false", value: path,
                            placeholder: "camera.rotation_deg.yaw", "aria-label": "free parameter's path in the request"});
  const nominal = el("td", {class: "mono fit-nominal"});
  const fill = () => {
    const v = nominalOf(state.job?.request || {}, name.value.trim());
    nominal.textContent = v == null ? "" : `${round(v)}`;
    if (v == null || low.value || high.value) return;
    const d = spanOf(name.value.trim(), v);
    low.value = round(v - d); high.value = round(v + d);
  };
  name.addEventListener("change", fill);
  const row = el("tr", {}, el("td", {}, name), nominal, el("td", {}, low), el("td", {}, high),
    el("td", {}, el("button", {type: "button", class: "small", "aria-label": "remove this parameter", onclick: () => row.remove()}, "✕")));
  $("#fit-free").append(row);
  if (path) fill();
  return row;
}

function freeBody(errors) {
  const free = {};
  for (const row of $("#fit-free").children) {
    const path = $(".fit-path", row).value.trim(), lo = $(".fit-low", row).value, hi = $(".fit-high", row).value;
    if (!path) continue;
    if (lo === "" || hi === "") errors.push(`free.${path}: give both bounds, in the field's unit`);
    else free[path] = [Number(lo), Number(hi)];
  }
  if (!Object.keys(free).length && !errors.length) errors.push("free: add a parameter to fit (its path and bounds)");
  return free;
}

// ------------------------------------------------------------------ the fit

/** When a label was seen: its frame's index; a footage-timed job's frame by its instant on the camera's clock. */
function labelWhen(lab) {
  const req = state.job.request, row = state.job.frames[lab.frame];
  if (!req.time?.footage || !row) return {footage_frame: lab.frame};
  return {time: new Date(Date.parse(row.time_utc) - 1000 * (req.time.clock_offset_s || 0)).toISOString()};
}

function labelSpec(lab) {
  return {...labelWhen(lab), ...(lab.mask ? {mask: lab.mask} : {polygons: lab.polygons})};
}

async function startFit() {
  const j = state.job, errors = [];
  if (!j?.request) return;
  if (!fit.labels.length) errors.push("labels: label the cast shadows of a frame first (polygons or a mask)");
  const free = freeBody(errors);
  if (errors.length) { showError(errors); return; }
  const body = {request: j.request, labels: fit.labels.map(labelSpec), free,
                holdout: fit.labels.flatMap((lab, k) => (lab.holdout ? [k] : []))};
  const max = $("#fit-max-renders").value;
  if (max) body.max_renders = Number(max);
  showError([]);
  $("#fit-start").disabled = true;
  const r = await api("POST", "/v1/fits", body);
  $("#fit-start").disabled = false;
  if (!r.ok) { showError(describeDetail(r.data?.detail).map((t) => `not started (HTTP ${r.status}): ${t}`)); return; }
  fit.id = r.data.id;
  fit.seq += 1;
  fit.sent = body;
  $("#fit-result").hidden = true;
  $("#fit-run").hidden = false;
  pollFit(fit.seq);
}

async function pollFit(seq) {
  const mine = fit;
  const r = await api("GET", `/v1/fits/${mine.id}`);
  if (fit !== mine || seq !== mine.seq) return;
  if (!r.ok) { $("#fit-status").textContent = `HTTP ${r.status}; retrying`; mine.timer = setTimeout(() => pollFit(seq), 2000); return; }
  const s = r.data, p = s.progress;
  const pct = s.status === "finished" ? 100 : Math.floor(100 * Math.min(1, p?.fraction || 0));
  $("#fit-progress-bar").style.width = `${pct}%`;
  $("#fit-progress").setAttribute("aria-valuenow", pct);
  $("#fit-progress-label").textContent = `${pct}%`;
  $("#fit-status").textContent = `${s.status}` + (p ? ` · ${p.stage} · ${p.renders} of at most ${p.max_renders} renders` +
    (p.best_objective != null ? ` · best 1 − IoU ${p.best_objective.toFixed(4)}` : "") : "") + (s.error ? ` · ${s.error}` : "");
  $("#fit-cancel").hidden = ENDED.has(s.status);
  document.body.dataset.fitStatus = s.status;
  if (s.status === "finished") await showResult(s.result);
  else if (!ENDED.has(s.status)) mine.timer = setTimeout(() => pollFit(seq), 500);
}

async function cancelFit() {
  if (!fit.id) return;
  const r = await api("DELETE", `/v1/fits/${fit.id}`);
  if (!r.ok) showError([`cancel failed: HTTP ${r.status}`]);
}

const fmt = (x, d = 3) => (x == null ? "–" : x.toFixed(d));

async function showResult(res) {
  $("#fit-params").replaceChildren(...res.parameters.map((p) => el("tr", {},
    el("td", {class: "mono", text: p.name}), el("td", {text: `${round(p.nominal)}`}),
    el("td", {class: "fit-fitted", text: `${round(p.fitted)}${p.uncertainty != null ? ` ± ${round(p.uncertainty)}` : ""}`}),
    el("td", {text: `[${round(p.low)}, ${round(p.high)}]`}),
    el("td", {class: "fit-note", text: [p.identifiable ? "" : "not identifiable from these labels", p.at_bound ? "at a bound: widen it" : ""].filter(Boolean).join("; ")}))));
  const rows = [["fitted labels", res.overall.fitted], ["held-out labels", res.overall.holdout]].filter(([, v]) => v);
  $("#fit-overall").replaceChildren(...rows.map(([name, v]) => el("tr", {}, el("td", {text: name}),
    ...["iou", "precision", "recall"].map((k) => el("td", {text: `${fmt(v.before[k])} → ${fmt(v.after[k])}`})))));
  $("#fit-warnings").replaceChildren(...(res.warnings || []).map((w) => el("li", {text: `${(w.loc || []).join(".")}: ${w.msg}`})));
  $("#fit-warnings").hidden = !res.warnings?.length;
  $("#fit-summary").textContent = `${res.renders} renders in ${res.elapsed_s.toFixed(1)} s`;
  $("#fit-plot").src = await fileSrc(res.plot_url);
  fit.result = res;
  $("#fit-result").hidden = false;
  showOverlays(res);
}

// ------------------------------------------------------------------ before/after overlays

function loadImg(src) {
  return new Promise((res, rej) => { const i = new Image(); i.onload = () => res(i); i.onerror = () => rej(new Error("cannot load")); i.src = src; });
}

/** A mask as booleans at w × h: a label's polygons or PNG, or a rendered mask image. */
async function maskBits(w, h, {polygons, url}) {
  const c = Object.assign(document.createElement("canvas"), {width: w, height: h}), ctx = c.getContext("2d");
  if (polygons) {
    ctx.fillStyle = "#fff";
    for (const p of polygons) {
      ctx.beginPath();
      for (let i = 0; i < p.length; i += 2) (i ? ctx.lineTo(p[i], p[i + 1]) : ctx.moveTo(p[i], p[i + 1]));
      ctx.fill();
    }
  } else {
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(await loadImg(url), 0, 0, w, h);
  }
  const d = ctx.getImageData(0, 0, w, h).data, out = new Uint8Array(w * h);
  for (let i = 0; i < out.length; i++) out[i] = d[4 * i] > 127;
  return out;
}

/** Render frame `index` of `request` as a preview: its mask's URL. */
async function previewMask(request, index) {
  const r = await api("POST", "/v1/previews", {request, frame_index: index});
  if (!r.ok) throw new Error(describeDetail(r.data?.detail).join("; "));
  for (;;) {
    const s = await api("GET", r.data.status_url);
    if (s.ok && s.data.status === "finished") return fileSrc(s.data.mask_url);
    if (!s.ok || s.data.status === "failed") throw new Error(s.data?.error || `HTTP ${s.status}`);
    await new Promise((res) => setTimeout(res, 250));
  }
}

/** Label against render: both (agreed) green, the render alone red, the label alone blue. */
function overlay(w, h, label, render) {
  const c = Object.assign(document.createElement("canvas"), {width: w, height: h, class: "fit-overlay"});
  const ctx = c.getContext("2d"), img = ctx.createImageData(w, h), d = img.data;
  for (let i = 0; i < label.length; i++) {
    const [r, g, b] = label[i] && render[i] ? [46, 160, 67] : render[i] ? [214, 52, 52] : label[i] ? [47, 111, 223] : [232, 235, 239];
    d.set([r, g, b, 255], 4 * i);
  }
  ctx.putImageData(img, 0, 0);
  return c;
}

async function showOverlays(res) {
  const mine = fit, [w, h] = cameraSize(), box = $("#fit-overlays");
  box.replaceChildren();
  for (const [k, lab] of fit.labels.entries()) {
    const fr = res.frames.find((f) => f.label === k);
    const fig = el("figure", {class: "fit-pair", "data-label": k});
    box.append(fig);
    try {
      const job = state.job.frames[lab.frame];
      const [label, before, after] = await Promise.all([
        maskBits(w, h, lab.mask ? {url: lab.url} : {polygons: lab.polygons}),
        job?.status === "done" ? fileSrc(job.mask_url).then((u) => maskBits(w, h, {url: u})) :
          previewMask(fit.sent.request, lab.frame).then((u) => maskBits(w, h, {url: u})),
        previewMask(res.request, lab.frame).then((u) => maskBits(w, h, {url: u}))]);
      if (fit !== mine) return;
      fig.append(overlay(w, h, label, before), overlay(w, h, label, after));
    } catch (e) {
      fig.append(el("p", {class: "muted", text: `no overlay: ${e.message}`}));
    }
    fig.append(el("figcaption", {text: `label ${k} (frame ${lab.frame}${lab.holdout ? ", held out" : ""}): before IoU ` +
      `${fmt(fr?.before.iou)}, after ${fmt(fr?.after.iou)}`}));
  }
  box.dataset.done = "1";
}

function newJobFromFit() {
  const req = fit?.result?.request;
  if (!req) return;
  navigate("/");
  fillForm(req);
  saveDraft();
}

export function wireFit() {
  on("job:shown", (id) => {
    reset(id);
    $("#fit-max-renders").value = "";
  });
  on("job:frames", () => { if (fit) drawCanvas(); });
  on("job:loaded", () => {
    if (!$("#fit-free").children.length) addFreeRow();
    $("#fit-paths").replaceChildren(...suggestedPaths(state.job.request).map((p) => el("option", {value: p})));
    drawCanvas();
  });
  $("#frame-slider").addEventListener("input", () => { if (fit) drawCanvas(); });
  $("#fit-canvas").addEventListener("click", addPoint);
  $("#fit-close-poly").addEventListener("click", closePolygon);
  $("#fit-undo").addEventListener("click", () => { fit.current.length ? fit.current.pop() : fit.polygons.pop(); drawCanvas(); });
  $("#fit-clear").addEventListener("click", () => { fit.current = []; fit.polygons = []; drawCanvas(); });
  $("#fit-add-label").addEventListener("click", addDrawnLabel);
  $("#fit-mask-file").addEventListener("change", uploadMask);
  $("#fit-background").addEventListener("change", loadBackground);
  $("#fit-add-free").addEventListener("click", () => addFreeRow());
  $("#fit-start").addEventListener("click", startFit);
  $("#fit-cancel").addEventListener("click", cancelFit);
  $("#fit-apply").addEventListener("click", newJobFromFit);
}
