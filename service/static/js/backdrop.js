/* The backdrop frame: a real camera's image, uploaded as an asset (POST /v1/assets), that previews
 * draw their shadows over and pose points are clicked on. Its note says whether the camera's size
 * matches (and offers the photo's size in one click); the draft keeps it across a reload: its
 * asset id (what previews use) and a small copy to show (a JPEG data URL of at most
 * DRAFT_SIDE_PX a side; the pose points are in the frame's own pixels, whatever size is shown). */
import {authHeaders} from "./api.js";
import {emit, on} from "./bus.js";
import {$} from "./dom.js";
import {setSlot} from "./errors.js";
import {num} from "./form.js";
import {state} from "./state.js";

const DRAFT_SIDE_PX = 1024;
const DRAFT_MAX_CHARS = 1_500_000;  // about 1.1 MB of JPEG: the draft's share of the browser's ~5 MB

/** A small JPEG of the image, for the draft; null when it cannot be made or is too large. */
async function smallCopy(blob) {
  try {
    const bmp = await createImageBitmap(blob);
    const k = Math.min(1, DRAFT_SIDE_PX / Math.max(bmp.width, bmp.height));
    const c = document.createElement("canvas");
    c.width = Math.max(1, Math.round(bmp.width * k));
    c.height = Math.max(1, Math.round(bmp.height * k));
    c.getContext("2d").drawImage(bmp, 0, 0, c.width, c.height);
    const url = c.toDataURL("image/jpeg", 0.85);
    return url.length <= DRAFT_MAX_CHARS ? url : null;
  } catch (e) {
    return null;
  }
}

function show(b) {
  state.backdrop = b;
  // The stage keeps the frame's shape with or without the picture (a draft may keep only its id).
  $(".backdrop-stage").style.aspectRatio = `${b.width_px} / ${b.height_px}`;
  $("#backdrop-img").hidden = !b.url;
  if (b.url) $("#backdrop-img").src = b.url;
  $("#backdrop-box").hidden = false;
  updateNote();
}

/** The note beside the backdrop: its size, and whether the camera's matches (else "use the photo's size"). */
export function updateNote() {
  const b = state.backdrop, status = $("#backdrop-status"), use = $("#backdrop-use-size");
  if (!b) { use.hidden = true; return; }
  const w = num("camera.width_px"), h = num("camera.height_px");
  const match = w === b.width_px && h === b.height_px;
  const name = b.name ? `${b.name}: ` : "";
  status.textContent = `${name}${b.width_px}×${b.height_px} px` + (match ?
    (b.url ? " — click points you know the world coordinates of" : " — kept for previews; upload it again to see it here") :
    ` — the camera is ${isFinite(w) ? w : "?"}×${isFinite(h) ? h : "?"} px: previews need the camera's size`);
  use.hidden = match;
  use.textContent = `Use the photo's size (${b.width_px}×${b.height_px})`;
  // A preview's "the backdrop is W×H" error is answered once the sizes match.
  if (match) setSlot($("[data-error-for='backdrop']"), []);
}

function useSize() {
  const b = state.backdrop;
  if (!b) return;
  $("[data-field='camera.width_px']").value = b.width_px;
  $("[data-field='camera.height_px']").value = b.height_px;
  for (const p of ["camera.width_px", "camera.height_px"]) {
    setSlot($(`[data-error-for='${p}']`), []);
    $(`[data-field='${p}']`).closest(".field")?.classList.remove("invalid");
  }
  // As if typed: the sun, the estimate, the preview's "outdated" and the draft follow.
  $("[data-field='camera.width_px']").dispatchEvent(new Event("input", {bubbles: true}));
}

async function uploadBackdrop() {
  const file = $("#backdrop-file").files[0];
  const status = $("#backdrop-status");
  setSlot($("[data-error-for='backdrop']"), []);
  if (!file) return;
  status.textContent = "uploading…";
  const fd = new FormData();
  fd.append("file", file, file.name);
  const r = await fetch("/v1/assets", {method: "POST", body: fd, headers: authHeaders()});
  const data = await r.json().catch(() => ({}));
  if (!r.ok) {
    status.textContent = "";
    const d = Array.isArray(data.detail) ? data.detail.map((e) => e.msg).join("; ") : data.detail;
    setSlot($("[data-error-for='backdrop']"), [`not usable as a backdrop: ${d}`]);
    return;
  }
  if (data.kind !== "image") { status.textContent = ""; setSlot($("[data-error-for='backdrop']"), ["the file is not an image"]); return; }
  if (state.backdrop?.url?.startsWith("blob:")) URL.revokeObjectURL(state.backdrop.url);
  show({id: data.id, width_px: data.width_px, height_px: data.height_px, name: file.name, url: URL.createObjectURL(file), dataUrl: null});
  emit("backdrop:changed");
  state.backdrop.dataUrl = await smallCopy(file);
  emit("backdrop:changed", {keepPoints: true});  // the draft takes the small copy
}

/** What the draft keeps of the backdrop (null when there is none). */
export function backdropDraft() {
  const b = state.backdrop;
  return b ? {id: b.id, width_px: b.width_px, height_px: b.height_px, name: b.name || "", dataUrl: b.dataUrl || null} : null;
}

/** A draft's backdrop: previews use its id again, its small copy is shown. */
export function restoreBackdrop(d) {
  if (!d || typeof d.id !== "string" || !(d.width_px > 0 && d.height_px > 0)) return;
  show({...d, url: d.dataUrl || null});
}

export function wireBackdrop() {
  $("#backdrop-file").addEventListener("change", uploadBackdrop);
  $("#backdrop-use-size").addEventListener("click", useSize);
  on("form:filled", updateNote);
  on("form:edited", updateNote);
}
