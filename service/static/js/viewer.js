/* A job's frames as pictures: each file loaded once, a frame painted in a mode (overlay: the
 * mask tinted red over the image; image; mask; shadowless), and the lightbox's larger view. */
import {fileSrc} from "./api.js";
import {$} from "./dom.js";
import {state} from "./state.js";

const imageCache = new Map();  // url -> Promise<HTMLImageElement>
const frameCache = new Map();  // "job:index:mode" -> Promise<canvas>

function loadImage(url) {
  if (!imageCache.has(url)) {
    imageCache.set(url, fileSrc(url).then((src) => new Promise((res, rej) => {
      const img = new Image();
      img.onload = () => res(img);
      img.onerror = () => rej(new Error(`cannot load ${url}`));
      img.src = src;
    })));
    imageCache.get(url).catch(() => imageCache.delete(url));
  }
  return imageCache.get(url);
}

/** A canvas with frame `row` in `mode`: overlay (mask tinted red over the image), image, mask, shadowless. */
function frameCanvas(row, mode) {
  const key = `${state.job.id}:${row.index}:${mode}`;
  if (!frameCache.has(key)) {
    frameCache.set(key, (async () => {
      const url = mode === "overlay" ? row.image_url || row.mask_url : row[`${mode}_url`];
      if (!url) throw new Error(`this job has no ${mode} images`);
      const base = await loadImage(url);
      const c = document.createElement("canvas");
      c.width = base.naturalWidth; c.height = base.naturalHeight;
      const ctx = c.getContext("2d");
      if (mode !== "overlay") { ctx.drawImage(base, 0, 0); return c; }
      const mask = await loadImage(row.mask_url);
      if (row.image_url) ctx.drawImage(base, 0, 0); else { ctx.fillStyle = "#333"; ctx.fillRect(0, 0, c.width, c.height); }
      const m = document.createElement("canvas");
      m.width = c.width; m.height = c.height;
      const mctx = m.getContext("2d");
      mctx.drawImage(mask, 0, 0);
      const md = mctx.getImageData(0, 0, c.width, c.height).data;
      const img = ctx.getImageData(0, 0, c.width, c.height), d = img.data, a = 0.55;
      for (let p = 0; p < d.length; p += 4) {
        if (md[p] > 127) {
          d[p] = d[p] * (1 - a) + 255 * a; d[p + 1] *= 1 - a; d[p + 2] *= 1 - a;
        }
      }
      ctx.putImageData(img, 0, 0);
      return c;
    })());
    frameCache.get(key).catch(() => frameCache.delete(key));
  }
  return frameCache.get(key);
}

/** Paint frame `row` in `mode` onto the canvas `target` (sized to the frame). */
export async function paint(target, row, mode) {
  const src = await frameCanvas(row, mode);
  target.width = src.width; target.height = src.height;
  target.getContext("2d").drawImage(src, 0, 0);
  target.dataset.index = row.index;
}

export function frameInfo(f) {
  return `frame ${f.index} · ${f.time_local} (UTC ${f.time_utc.slice(11, 19)}) · sun azimuth ${f.sun_azimuth_deg.toFixed(2)}°, ` +
    `elevation ${f.sun_apparent_elevation_deg.toFixed(2)}° · ${f.status === "done" ? `${f.shadow_pixels.toLocaleString()} shadow px` : f.status}`;
}

export async function openLightbox(index) {
  const j = state.job, f = j.frames[index];
  if (!f) return;
  const box = $("#lightbox");
  box.dataset.index = index;
  $("#lightbox-title").textContent = `frame ${index} of 0–${j.frames.length - 1}`;
  $("#lightbox-info").textContent = f.status === "done" ? frameInfo(f) : `frame ${index}: ${f.status}`;
  if (!box.open) box.showModal();
  if (f.status === "done") await paint($("#lightbox-canvas"), f, $("#view-mode").value);
}

function stepLightbox(d) {
  const j = state.job, box = $("#lightbox");
  const done = j.frames.filter((f) => f.status === "done").map((f) => f.index);
  const pos = done.indexOf(Number(box.dataset.index));
  const next = done[Math.min(done.length - 1, Math.max(0, pos + d))];
  if (next !== undefined) openLightbox(next);
}

export function wireLightbox() {
  $("#lightbox-close").addEventListener("click", () => $("#lightbox").close());
  $("#lightbox-prev").addEventListener("click", () => stepLightbox(-1));
  $("#lightbox-next").addEventListener("click", () => stepLightbox(1));
  $("#lightbox").addEventListener("click", (ev) => { if (ev.target.id === "lightbox") $("#lightbox").close(); });
  document.addEventListener("keydown", (ev) => {
    if (!$("#lightbox").open) return;
    if (ev.key === "ArrowLeft") stepLightbox(-1);
    if (ev.key === "ArrowRight") stepLightbox(1);
  });
}
