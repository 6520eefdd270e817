/* The scene section: the objects editor (checked as you type against the models' schemas) and
 * asset uploads (POST /v1/assets) that put a mesh's id into the editor. */
import {api} from "./api.js";
import {postAsset} from "./assets.js";
import {$} from "./dom.js";
import {describeDetail, keepOwnCheck, setSlot} from "./errors.js";
import {formEdited} from "./form.js";
import {ASSET_ID, OBJECT_TYPES, formatObjects, parseObjects, setObjectSchemas, validateObjects} from "./objects.js";
import {debounce, plural} from "./util.js";

/** Check the editor's JSON; the messages go in its slot, a count of the objects beside it. */
export function onObjectsInput() {
  const text = $("#objects-editor").value;
  const slot = $("[data-error-for='scene.objects']");
  const status = $("#objects-status");
  const parsed = parseObjects(text);
  let errs = parsed.error ? [parsed.error] : validateObjects(parsed.value);
  setSlot(slot, errs);
  $("[data-field='scene.objects']").classList.toggle("invalid", errs.length > 0);
  if (!errs.length) {
    const counts = {};
    parsed.value.forEach((o) => (counts[o.type] = (counts[o.type] || 0) + 1));
    const parts = Object.entries(counts).map(([t, n]) => plural(n, t));
    status.textContent = `✓ ${plural(parsed.value.length, "object")}${parts.length ? ": " + parts.join(", ") : ""}`;
  } else {
    status.textContent = "";
  }
}

export async function loadObjectSchemas() {
  const r = await api("GET", "/openapi.json");
  if (!r.ok) return;
  const schemas = r.data.components.schemas;
  const mapping = schemas.Scene?.properties?.objects?.items?.discriminator?.mapping || {};
  const out = {};
  for (const t of OBJECT_TYPES) {
    const ref = mapping[t] || `#/components/schemas/${t[0].toUpperCase()}${t.slice(1)}`;
    out[t] = schemas[ref.split("/").pop()];
  }
  setObjectSchemas({types: out, all: schemas});
  onObjectsInput();
}

/** Upload the chosen file to POST /v1/assets; put its id where a mesh names the file, else add a mesh. */
async function uploadAsset() {
  const input = $("#asset-file"), file = input.files[0];
  const status = $("#asset-status");
  setSlot($("[data-error-for='file']"), []);
  if (!file) return;
  status.textContent = `uploading ${file.name}…`;
  const {ok, data} = await postAsset(file, file.name);
  input.value = "";
  if (!ok) {
    status.textContent = "";
    setSlot($("[data-error-for='file']"), describeDetail(data.detail).map((m) => `${file.name}: ${m}`));
    return;
  }
  const parsed = parseObjects($("#objects-editor").value);
  const objects = parsed.value || [];
  let placed = 0;
  if (data.kind === "mesh") {
    for (const o of objects) {
      // A preset (or the CLI's request file) names the mesh by its file: swap in the id.
      if (o && o.type === "mesh" && typeof o.asset === "string" && !ASSET_ID.test(o.asset)
          && o.asset.split("/").pop() === file.name) { o.asset = data.id; placed++; }
    }
    if (!placed) { objects.push({type: "mesh", asset: data.id, position_m: [0, 0, 0]}); placed = -1; }
    $("#objects-editor").value = formatObjects(objects);
    onObjectsInput();
    formEdited();  // the sketch, the preview's "outdated" and the draft follow the new objects
  }
  const what = data.kind === "mesh" ? `mesh, ${data.triangles} triangles` : `image, ${data.width_px}×${data.height_px} px`;
  const where = placed > 0 ? `; put in ${placed} mesh object${placed > 1 ? "s" : ""}` : placed < 0 ? "; added a mesh object" : "";
  status.textContent = `✓ ${file.name}: asset ${data.id.slice(0, 12)}… (${what})${where}`;
  status.dataset.assetId = data.id;
}

export function wireScene() {
  keepOwnCheck("scene.objects", onObjectsInput);
  $("#objects-editor").addEventListener("input", debounce(onObjectsInput, 250));
  $("#format-objects").addEventListener("click", () => {
    const p = parseObjects($("#objects-editor").value);
    if (p.value) $("#objects-editor").value = formatObjects(p.value);
    onObjectsInput();
  });
  $("#asset-file").addEventListener("change", uploadAsset);
}
