/* The request kept and carried: the draft in localStorage (a reload loses nothing: every field as
 * typed, the backdrop frame, the pose points), and the
 * request as JSON out of and into the form (export, import, download request.json). */
import {emit, on} from "./bus.js";
import {$, el} from "./dom.js";
import {applyRawFields, collectRequest, fillForm, rawFields} from "./form.js";
import {posePointsDraft, restorePosePoints} from "./pose.js";
import {backdropDraft, restoreBackdrop} from "./backdrop.js";
import {restorePreviewIndex} from "./preview.js";
import {onObjectsInput} from "./scene.js";
import {state} from "./state.js";
import {debounce} from "./util.js";

const DRAFT_STORAGE = "shadowgt.draft";

/** Keep what the form holds in localStorage, every field as typed (broken objects JSON too), the
 * backdrop frame and the pose points, so a reload loses nothing. */
export function saveDraft() {
  const draft = {v: 2, raw: rawFields(), preset: $("#preset").value, previewIndex: Number($("#preview-index").value) || 0,
                 base: state.base, clean: state.cleanJson, backdrop: backdropDraft(), pose: posePointsDraft()};
  try { draft.request = collectRequest(); } catch (e) { /* the raw fields carry it */ }
  // The backdrop's small copy is what may not fit: then keep the rest (its id still serves previews).
  for (const d of [draft, {...draft, backdrop: draft.backdrop && {...draft.backdrop, dataUrl: null}}]) {
    try { localStorage.setItem(DRAFT_STORAGE, JSON.stringify(d)); return; } catch (e) { /* storage full or off */ }
  }
}
const saveDraftSoon = debounce(saveDraft, 300);

/** Fill the form from the saved draft; false when there is none. */
export function restoreDraft() {
  let draft = null;
  try { draft = JSON.parse(localStorage.getItem(DRAFT_STORAGE) || "null"); } catch (e) { draft = null; }
  if (!draft || !(draft.raw || draft.request)) return false;
  if (draft.preset) $("#preset").value = draft.preset;
  // The request loaded before the edits gives the fields the form has no input for; the raw values
  // give every edit, the ones that do not make a request yet (broken JSON, a blank step) included.
  fillForm(draft.base && Object.keys(draft.base).length ? draft.base : draft.request || {});
  if (draft.raw) applyRawFields(draft.raw);
  else if (typeof draft.objectsText === "string") $("#objects-editor").value = draft.objectsText;  // a draft of the page before
  onObjectsInput();
  restorePreviewIndex(draft.previewIndex || 0);
  if (draft.base) state.base = draft.base;
  state.cleanJson = draft.clean ?? null;
  if (draft.backdrop) restoreBackdrop(draft.backdrop);
  if (Array.isArray(draft.pose)) restorePosePoints(draft.pose);
  emit("form:filled");  // the parts that follow the form follow the restored fields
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
  on("backdrop:changed", saveDraftSoon);
  on("pose:changed", saveDraftSoon);
}
