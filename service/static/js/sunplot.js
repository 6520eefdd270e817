/* The sun over the form's place and time: POST /v1/sun for every frame (state.sunRows), the frame
 * count, the warning when the time zone does not match the coordinates, and the plot of elevation
 * and azimuth over the range (click it to pick the preview frame). */
import {api} from "./api.js";
import {emit, on} from "./bus.js";
import {$, svgEl} from "./dom.js";
import {clearErrors, showApiErrors} from "./errors.js";
import {updateEstimate} from "./estimate.js";
import {collectRequest} from "./form.js";
import {onPreviewIndex, pickFrame, previewIndex, setFrameCount} from "./preview.js";
import {state} from "./state.js";
import {answeredFor, currentGeneration} from "./summary.js";
import {debounce, localClock} from "./util.js";

let sunSeq = 0;    // ignore stale /v1/sun answers
let plot = null;   // the drawn plot's time axis, for clicks

export const refreshSun = debounce(async () => {
  const seq = ++sunSeq, gen = currentGeneration();
  let body;
  try {
    const req = collectRequest(["location", "time"]);
    body = {location: req.location || {}, time: req.time || {}};
  } catch (e) { return; }
  let r;
  try { r = await api("POST", "/v1/sun", body); } catch (e) {
    if (seq !== sunSeq || gen !== currentGeneration()) return;
    state.sunRows = [];
    answeredFor(gen);
    $("#frame-count").textContent = "–";
    $("#frame-count-note").textContent = `cannot reach the API: ${e.message}`;
    return;
  }
  // Edited since it was asked (the next answer fills the summary) or overtaken by a later ask.
  if (seq !== sunSeq || gen !== currentGeneration()) return;
  clearErrors(["location", "time"]);
  state.sunRows = r.ok ? r.data : [];
  answeredFor(gen);
  emit("sun:answered", r.ok ? JSON.parse(r.headers.get("X-Shadowgt-Warnings") || "[]") : []);
  if (!r.ok) {
    $("#frame-count").textContent = "–";
    $("#frame-count-note").textContent = r.status === 422 ? "fix the fields marked in red" : `HTTP ${r.status}`;
    if (r.status === 422) showApiErrors(r.data.detail, {scroll: false});  // checked while typing: stay put
    onPreviewIndex();
    updateEstimate();
    return;
  }
  const n = r.data.length;
  const night = r.data.filter((x) => x.sun_apparent_elevation_deg <= 0).length;
  $("#frame-count").textContent = n.toLocaleString();
  $("#frame-count-note").textContent = n === 0 ? "the range, window or night leave no frame" :
    `${localClock(r.data[0].time_local)} → ${localClock(r.data[n - 1].time_local)}${night ? `, ${night} at night (all-zero masks)` : ""}`;
  setFrameCount(n);
  updateEstimate();
  document.body.dataset.sunSeq = seq;  // the browser tests wait for the answer to an edit
}, 300);

function drawSunPlot() {
  const svg = $("#sun-plot");
  svg.replaceChildren();
  const rows = state.sunRows;
  // Drawn at the size it is shown (one unit a CSS pixel), so its text stays 13 px on a phone too.
  const W = Math.round(Math.max(280, svg.clientWidth || 640)), H = Math.round(Math.min(250, Math.max(190, W * 0.42)));
  const L = 44, R = 56, T = 12, B = 34;
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const pw = W - L - R, ph = H - T - B;
  if (!rows.length) {
    svg.append(svgEl("text", {x: W / 2, y: H / 2, "text-anchor": "middle", class: "muted"}));
    svg.lastChild.textContent = "no frames";
    return;
  }
  const ts = rows.map((r) => Date.parse(r.time_utc));
  const t0 = ts[0], t1 = ts[ts.length - 1], span = Math.max(t1 - t0, 1);
  const els = rows.map((r) => r.sun_apparent_elevation_deg);
  const lo = Math.floor(Math.min(0, ...els) / 10) * 10, hi = Math.max(lo + 10, Math.ceil(Math.max(10, ...els) / 10) * 10);
  const x = (t) => L + (rows.length === 1 ? pw / 2 : ((t - t0) / span) * pw);
  const yEl = (e) => T + ph - ((e - lo) / (hi - lo)) * ph;
  const yAz = (a) => T + ph - (a / 360) * ph;
  plot = {ts, x, L, pw, W};

  const grid = svgEl("g", {class: "grid"});
  for (let e = lo; e <= hi; e += (hi - lo) > 60 ? 20 : 10) {
    grid.append(svgEl("line", {x1: L, x2: L + pw, y1: yEl(e), y2: yEl(e), class: e === 0 ? "horizon" : ""}));
    const t = svgEl("text", {x: L - 6, y: yEl(e) + 4, "text-anchor": "end", class: "tick el"}); t.textContent = `${e}°`; grid.append(t);
  }
  [["N", 0], ["E", 90], ["S", 180], ["W", 270], ["N", 360]].forEach(([name, a]) => {
    const t = svgEl("text", {x: L + pw + 6, y: yAz(a) + 4, class: "tick az"}); t.textContent = `${name} ${a}°`; grid.append(t);
  });
  const nt = Math.min(W < 420 ? 3 : 5, rows.length);
  const sameDay = rows[0].time_local.slice(0, 10) === rows[rows.length - 1].time_local.slice(0, 10);
  for (let k = 0; k < nt; k++) {
    const i = nt === 1 ? 0 : Math.round((k * (rows.length - 1)) / (nt - 1));
    const t = svgEl("text", {x: x(ts[i]), y: H - 12, "text-anchor": k === 0 ? "start" : k === nt - 1 ? "end" : "middle", class: "tick"});
    t.textContent = sameDay ? rows[i].time_local.slice(11, 16) : localClock(rows[i].time_local).slice(0, 11);
    grid.append(t);
  }
  grid.append(svgEl("rect", {x: L, y: T, width: pw, height: ph, class: "frame"}));
  svg.append(grid);

  // Downsample to ~1200 points; break the lines across gaps (daily windows, skipped nights).
  const stride = Math.max(1, Math.ceil(rows.length / 1200));
  const step = rows.length > 1 ? Math.min(...ts.slice(1, 50).map((t, i) => t - ts[i])) : 1;
  const paths = {el: "", az: ""};
  let prevT = null, prevAz = null;
  for (let i = 0; i < rows.length; i += stride) {
    const gap = prevT === null || ts[i] - prevT > step * stride * 1.5;
    const az = rows[i].sun_azimuth_deg;
    const wrap = prevAz !== null && Math.abs(az - prevAz) > 180;
    paths.el += `${gap ? "M" : "L"}${x(ts[i]).toFixed(1)},${yEl(els[i]).toFixed(1)}`;
    paths.az += `${gap || wrap ? "M" : "L"}${x(ts[i]).toFixed(1)},${yAz(az).toFixed(1)}`;
    prevT = ts[i]; prevAz = az;
  }
  if (rows.length === 1) {
    svg.append(svgEl("circle", {cx: x(ts[0]), cy: yEl(els[0]), r: 4, class: "el-dot"}));
    svg.append(svgEl("circle", {cx: x(ts[0]), cy: yAz(rows[0].sun_azimuth_deg), r: 4, class: "az-dot"}));
  }
  svg.append(svgEl("path", {d: paths.az, class: "az-line"}));
  svg.append(svgEl("path", {d: paths.el, class: "el-line"}));
  const idx = previewIndex();
  svg.setAttribute("aria-valuemax", rows.length - 1);
  svg.setAttribute("aria-valuenow", Math.min(idx, rows.length - 1));
  if (rows[idx]) svg.setAttribute("aria-valuetext", `frame ${idx}, ${rows[idx].time_local}, sun elevation ${rows[idx].sun_apparent_elevation_deg.toFixed(1)}°`);
  if (rows[idx]) {
    const mx = x(ts[idx]);
    svg.append(svgEl("line", {x1: mx, x2: mx, y1: T, y2: T + ph, class: "marker"}));
    svg.append(svgEl("circle", {cx: mx, cy: yEl(els[idx]), r: 4, class: "marker-dot"}));
  }
}

function plotClick(ev) {
  if (!plot || !state.sunRows.length) return;
  const svg = $("#sun-plot"), box = svg.getBoundingClientRect();
  const px = ((ev.clientX - box.left) / box.width) * plot.W;
  const {ts, L, pw} = plot;
  const t = ts[0] + ((px - L) / pw) * (ts[ts.length - 1] - ts[0]);
  let lo = 0, hi = ts.length - 1;
  while (lo < hi) { const m = (lo + hi) >> 1; if (ts[m] < t) lo = m + 1; else hi = m; }
  const i = lo > 0 && Math.abs(ts[lo - 1] - t) < Math.abs(ts[lo] - t) ? lo - 1 : lo;
  pickFrame(i);
}

/** The plot as a slider: arrows step a frame, Page Up / Page Down a tenth of the range, Home / End the ends. */
function plotKey(ev) {
  const n = state.sunRows.length;
  if (!n) return;
  const i = previewIndex(), big = Math.max(1, Math.round(n / 10));
  const to = {ArrowRight: i + 1, ArrowUp: i + 1, ArrowLeft: i - 1, ArrowDown: i - 1, PageUp: i + big, PageDown: i - big, Home: 0, End: n - 1}[ev.key];
  if (to === undefined) return;
  ev.preventDefault();
  pickFrame(Math.min(n - 1, Math.max(0, to)));
}

export function wireSunPlot() {
  const svg = $("#sun-plot");
  svg.addEventListener("click", plotClick);
  svg.addEventListener("keydown", plotKey);
  let lastW = 0;
  new ResizeObserver(debounce(() => { if (svg.clientWidth && Math.abs(svg.clientWidth - lastW) > 2) { lastW = svg.clientWidth; drawSunPlot(); } }, 100)).observe(svg);
  on("form:filled", refreshSun);
  on("frame:picked", drawSunPlot);
}
