/* The request kept and carried: the draft in localStorage (a reload loses nothing), and the
 * request as JSON out of and into the form (export, import, download request.json). */
import {on} from "./bus.js";
import {$, el} from "./dom.js";
import {collectRequest, fillForm} from "./form.js";
import {restorePreviewIndex} from "./preview.js";
import {onObjectsInput} from "./scene.js";
import {state} from "./state.js";
import {debounce} from "./util.js";

const DRAFT_STORAGE = "shadowgt.draft";

/** Keep what the form holds in localStorage (even broken objects JSON), so a reload loses nothing. */
export function saveDraft() {
  let request = null;
  try { request = collectRequest(); } catch (e) { request = null; }
  const draft = {request: request || state.base, objectsText: $("#objects-editor").value, preset: $("#preset").value,
                 previewIndex: Number($("#preview-index").value) || 0, base: state.base, clean: state.cleanJson};
  try { localStorage.setItem(DRAFT_STORAGE, JSON.stringify(draft)); } catch (e) { /* storage full or off: nothing to do */ }
}
const saveDraftSoon = debounce(saveDraft, 300);

/** Fill the form from the saved draft; false when there is none. */
export function restoreDraft() {
  let draft = null;
  try { draft = JSON.parse(localStorage.getItem(DRAFT_STORAGE) || "null"); } catch (e) { draft = null; }
  if (!draft || !draft.request) return false;
  if (draft.preset) $("#preset").value = draft.preset;
  fillForm(draft.request);
  if (typeof draft.objectsText === "string") { $("#objects-editor").value = draft.objectsText; onObjectsInput(); }
  restorePreviewIndex(draft.previewIndex || 0);
  // The draft's edits are still edits: what counts as unedited is what was loaded before them.
  if (draft.base) state.base = draft.base;
  state.cleanJson = draft.clean ?? null;
  $("#draft-note").textContent = "Your draft was restored (the form is saved in this browser as you type).";
  return true;
}

function exportJson() {
  const box = $("#request-json"), status = $("#request-json-status");
  try {
    box.value = JSON.stringify(collectRequest(), null, 2);
    status.textContent = "the form as a job request (POST /v1/jobs takes it as it is)";
  } catch (e) {
    status.textContent = `cannot export: ${e.message}`;
  }
}

function importJson() {
  const status = $("#request-json-status");
  let req;
  try { req = JSON.parse($("#request-json").value); } catch (e) { status.textContent = `not JSON: ${e.message}`; return; }
  if (!req || typeof req !== "object" || Array.isArray(req)) { status.textContent = "must be a JSON object (a job request)"; return; }
  fillForm(req);
  saveDraft();
  status.textContent = "the form now holds this request";
}

function downloadJson() {
  exportJson();
  const url = URL.createObjectURL(new Blob([$("#request-json").value], {type: "application/json"}));
  const a = el("a", {href: url, download: "request.json"});
  document.body.append(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 60000);
}

export function wireDraft() {
  $("#export-json").addEventListener("click", exportJson);
  $("#import-json").addEventListener("click", importJson);
  $("#download-json").addEventListener("click", downloadJson);
  $("#json-io").addEventListener("toggle", () => { if ($("#json-io").open) exportJson(); });
  on("form:edited", saveDraftSoon);
}
