/* Footage as an input: a video or a zip of stills sent to POST /v1/footage, its probe shown (frames,
 * frame rate, first and last instants, size, warnings), its first frame made the backdrop (pose
 * points are clicked on it), and in one click each the request timed by it (time.footage) and the
 * camera of its size. In footage mode a preview draws the shadows over the very footage frame it
 * renders (footageBackdrop), and the note under every_s says how many of the footage's frames the
 * request takes. A request that names footage (a draft, a job's request) shows that footage's probe. */
import {api, authHeaders} from "./api.js";
import {on} from "./bus.js";
import {$, el} from "./dom.js";
import {describeDetail, setSlot} from "./errors.js";
import {useAsBackdrop, useCameraSize} from "./backdrop.js";
import {num, setTimeMode, timeMode} from "./form.js";
import {state} from "./state.js";

const frameUrl = (id, n) => `/v1/footage/${id}/frames/${n}.png`;

function describe(f) {
  const rate = f.fps ? `${f.fps.toFixed(f.fps < 10 ? 3 : 2)} fps${f.variable_frame_rate ? " (variable)" : ""}` : "–";
  const rows = [["Footage", `${f.filename || f.id.slice(0, 12)} (${f.kind})`], ["Frames", f.frames.toLocaleString()],
                ["Frame rate", rate], ["First frame", `${f.start_utc} (from the ${f.time_source === "given" ? "time given" : f.time_source})`],
                ["Last frame", f.end_utc], ["Size", `${f.width_px}×${f.height_px} px`]];
  for (const w of f.warnings || []) rows.push(["Warning", `${(w.loc || []).join(".")}: ${w.msg}`]);
  return rows.flatMap(([k, v]) => [el("dt", {text: k}), el("dd", {text: v})]);
}

/** Show footage `f`'s probe and the buttons that use it. */
function showFootage(f) {
  state.footage = f;
  $("#footage-probe").replaceChildren(...describe(f));
  $("#footage-probe").hidden = false;
  $("#footage-actions").hidden = false;
  updateNotes();
}

/** The buttons' and every_s's notes follow the form (its camera size, its frame count). */
function updateNotes() {
  const f = state.footage, note = $("#footage-every-note");
  if (!f) { note.hidden = true; return; }
  const sized = num("camera.width_px") === f.width_px && num("camera.height_px") === f.height_px;
  const use = $("#footage-use-size");
  use.hidden = sized;
  use.textContent = `Use the footage's size (${f.width_px}×${f.height_px})`;
  const mine = timeMode() === "footage" && $("[data-field='time.footage']").value.trim() === f.id;
  $("#footage-use-time").hidden = mine;
  note.hidden = !mine;
  if (mine) {
    const n = state.sunRows.length, every = num("time.every_s");
    note.textContent = `${f.frames.toLocaleString()} footage frame${f.frames === 1 ? "" : "s"} from ${f.start_utc} to ${f.end_utc}` +
      `${f.fps ? ` at ${f.fps.toFixed(2)} fps` : ""}: ${isFinite(every) ? `one every ${every} s` : "every frame"} takes ${n.toLocaleString()}`;
  }
}

async function frameBlob(id, n) {
  const r = await fetch(frameUrl(id, n), {headers: authHeaders()});
  if (!r.ok) throw new Error(`frame ${n} of the footage: HTTP ${r.status}`);
  return r.blob();
}

async function uploadFootage() {
  const file = $("#footage-file").files[0], status = $("#footage-status"), slot = $("[data-error-for='footage']");
  setSlot(slot, []);
  if (!file) return;
  status.textContent = "uploading and probing…";
  const fd = new FormData();
  fd.append("file", file, file.name);
  const start = $("#footage-start").value.trim(), speedup = $("#footage-speedup").value.trim();
  if (start) fd.append("start", start);
  if (speedup) fd.append("speedup", speedup);
  let r, data;
  try {
    r = await fetch("/v1/footage", {method: "POST", body: fd, headers: authHeaders()});
    data = await r.json().catch(() => ({}));
  } catch (e) { status.textContent = ""; setSlot(slot, [`the upload failed: ${e.message}`]); return; }
  if (!r.ok) {
    status.textContent = "";
    setSlot(slot, [`not usable as footage (HTTP ${r.status}): ${describeDetail(data.detail).join("; ")}`]);
    return;
  }
  showFootage(data);
  status.textContent = `${file.name}: ${data.frames} frames, ${data.width_px}×${data.height_px} px — its first frame is the backdrop`;
  try {
    await useAsBackdrop(await frameBlob(data.id, 0), `${file.name} frame 0`, {extra: {footage: data.id, footageFrame: 0}});
  } catch (e) { setSlot(slot, [e.message]); }
}

/** In footage mode, before a preview of the planned frame `row`: that footage frame becomes the backdrop
 * (the pose points stay: the camera is the same). An error's text, or null. */
export async function footageBackdrop(row) {
  const id = $("[data-field='time.footage']").value.trim();
  if (timeMode() !== "footage" || row?.footage_frame == null || state.footage?.id !== id) return null;
  const b = state.backdrop;
  if (b && b.footage === id && b.footageFrame === row.footage_frame) return null;
  try {
    const ok = await useAsBackdrop(await frameBlob(id, row.footage_frame), `${state.footage.filename || "footage"} frame ${row.footage_frame}`,
                                   {extra: {footage: id, footageFrame: row.footage_frame}, keepPoints: true});
    return ok ? null : "the footage frame could not be the backdrop";
  } catch (e) { return e.message; }
}

function useTime() {
  const f = state.footage;
  if (!f) return;
  setTimeMode("footage");
  const input = $("[data-field='time.footage']");
  input.value = f.id;
  input.dispatchEvent(new Event("input", {bubbles: true}));  // as if typed: the sun, the count, the draft follow
}

let asked = null;  // the footage id last looked up for a filled form

/** A filled form that names footage (a draft, a job's request): show that footage's probe. */
async function followFilled() {
  const id = $("[data-field='time.footage']").value.trim();
  if (timeMode() !== "footage" || !id || state.footage?.id === id || asked === id) { updateNotes(); return; }
  asked = id;
  const r = await api("GET", `/v1/footage/${encodeURIComponent(id)}`);
  if (r.ok && $("[data-field='time.footage']").value.trim() === id) showFootage(r.data);
}

export function wireFootage() {
  $("#footage-file").addEventListener("change", uploadFootage);
  $("#footage-use-time").addEventListener("click", useTime);
  $("#footage-use-size").addEventListener("click", () => state.footage && useCameraSize(state.footage.width_px, state.footage.height_px));
  on("form:filled", followFilled);
  on("form:edited", updateNotes);
  on("sun:answered", updateNotes);
}
