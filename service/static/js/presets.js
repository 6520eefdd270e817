/* The example requests the form starts from (service/static/presets/, copies of examples/). A
 * preset whose mesh is named by its file (as `shadowgt render` takes it) brings the file along
 * (service/static/presets/<file>): the loader uploads it (POST /v1/assets) and puts its asset id
 * in, so the preset can be previewed and submitted as it is loaded. */
import {api} from "./api.js";
import {postAsset} from "./assets.js";
import {$} from "./dom.js";
import {showFormError} from "./errors.js";
import {fillForm, requestJson} from "./form.js";
import {ASSET_ID} from "./objects.js";
import {resetPreview} from "./preview.js";
import {state} from "./state.js";

export const PRESETS = ["paper_cylinder", "paper_tree", "urban_block", "campus"];

/** Upload the files the preset's meshes name and put their ids in; a note of what was done. */
async function uploadPresetMeshes(req) {
  const meshes = (req.scene?.objects || []).filter((o) => o?.type === "mesh" && typeof o.asset === "string" && !ASSET_ID.test(o.asset));
  const notes = [];
  for (const file of new Set(meshes.map((o) => o.asset))) {
    const got = await fetch(`/static/presets/${encodeURIComponent(file)}`);
    if (!got.ok) { notes.push(`${file}: not shipped with the presets (HTTP ${got.status}): upload it`); continue; }
    const {ok, data} = await postAsset(await got.blob(), file);
    if (!ok) { notes.push(`${file}: the upload was refused: ${Array.isArray(data.detail) ? data.detail.map((d) => d.msg).join("; ") : data.detail}`); continue; }
    for (const o of meshes) if (o.asset === file) o.asset = data.id;
    notes.push(`✓ ${file} (from the preset): asset ${data.id.slice(0, 12)}… (mesh, ${data.triangles} triangles)`);
  }
  return notes;
}

export async function loadPreset(name, {ask = true} = {}) {
  // body[data-preset-pending] counts loads in flight (the browser tests wait for 0).
  const body = document.body;
  body.dataset.presetPending = Number(body.dataset.presetPending || 0) + 1;
  try {
    // A preset replaces every field: ask first when the form holds edits.
    if (ask && state.cleanJson !== null && requestJson() !== state.cleanJson &&
        !confirm("Load the preset? It replaces the edits you made in the form.")) return;
    const r = await api("GET", `/static/presets/${name}.json`);
    if (!r.ok) { showFormError(`cannot load the preset ${name}: HTTP ${r.status}`); return; }
    const notes = await uploadPresetMeshes(r.data);
    $("#preset").value = name;
    resetPreview();
    fillForm(r.data);
    $("#asset-status").textContent = notes.join(" · ");
  } finally {
    body.dataset.presetPending = Number(body.dataset.presetPending) - 1;
  }
}

export function wirePresets() {
  $("#load-preset").addEventListener("click", () => loadPreset($("#preset").value));
}
