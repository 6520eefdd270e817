/* The example requests the form starts from (service/static/presets/, copies of examples/). */
import {api} from "./api.js";
import {$} from "./dom.js";
import {showFormError} from "./errors.js";
import {fillForm, requestJson} from "./form.js";
import {resetPreview} from "./preview.js";
import {state} from "./state.js";

export const PRESETS = ["paper_cylinder", "paper_tree", "urban_block"];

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
    $("#preset").value = name;
    resetPreview();
    fillForm(r.data);
  } finally {
    body.dataset.presetPending = Number(body.dataset.presetPending) - 1;
  }
}

export function wirePresets() {
  $("#load-preset").addEventListener("click", () => loadPreset($("#preset").value));
}
