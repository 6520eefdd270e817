/* The page's wiring: each part wires its own elements and subscriptions (in this order, which is
 * the order bus handlers run in), the form's input fans out to the parts that follow it, the
 * router shows a view, and start() fills the form and marks the page ready. */
import {api, showKeyLinkIfNeeded, wireKeyForm} from "./api.js";
import {wireBackdrop} from "./backdrop.js";
import {$, el} from "./dom.js";
import {restoreDraft, wireDraft} from "./draft.js";
import {linkErrors, setSlot} from "./errors.js";
import {loadRates, updateEstimate} from "./estimate.js";
import {formEdited, lensMode, orientMode, setTimeMode, switchLensMode, switchOrientMode, timeMode, updateDerived} from "./form.js";
import {wireFootage} from "./footage.js";
import {wireFit} from "./fit.js";
import {closeJob, showJob, wireJob} from "./job.js";
import {wirePose} from "./pose.js";
import {PRESETS, loadPreset, wirePresets} from "./presets.js";
import {wirePreview} from "./preview.js";
import {refreshRecent} from "./recent.js";
import {jobIdFromUrl, onRoute, wireRouter} from "./router.js";
import {loadObjectSchemas, wireScene} from "./scene.js";
import {wireSketch} from "./sketch.js";
import {state} from "./state.js";
import {wireSubmit} from "./submit.js";
import {wireSummary} from "./summary.js";
import {refreshSun, wireSunPlot} from "./sunplot.js";
import {wireLightbox} from "./viewer.js";
import {wireZone} from "./zone.js";

/** "/" shows the form and the recent jobs, "/jobs/<id>" one job. */
function route() {
  const id = jobIdFromUrl();
  $("#form-view").hidden = !!id;
  $("#job-view").hidden = !id;
  if (id) {
    document.title = `shadowgt job ${id.slice(0, 8)}`;
    if (state.job?.id !== id) showJob(id);
  } else {
    closeJob();
    document.title = "shadowgt lab";
    if (location.hash === "#recent") $("#recent").scrollIntoView();
  }
  refreshRecent();
}

async function loadTimezones() {
  const r = await api("GET", "/v1/timezones");
  if (r.ok) $("#tz-list").replaceChildren(...r.data.map((z) => el("option", {value: z})));
}

/** Any input in the form: its field's stale error goes, the sun follows place and time, the rest follows the request. */
function wireForm() {
  const form = $("#job-form");
  form.addEventListener("input", (ev) => {
    const f = ev.target.closest("[data-field]");
    if (f) {
      const key = f.dataset.field;
      if (key !== "scene.objects") {
        setSlot($(`[data-error-for="${CSS.escape(key)}"]`), []);
        f.closest(".field")?.classList.remove("invalid");
      }
      if (key.startsWith("location.") || key.startsWith("time.")) refreshSun();
    }
    updateDerived();
    updateEstimate();
    formEdited();
  });
  form.addEventListener("change", (ev) => {
    // A mode switch converts the values shown (field of view ↔ intrinsics, target ↔ rotation), never leaves blanks.
    if (ev.target.name === "lens-mode") { switchLensMode(lensMode()); updateDerived(); }
    if (ev.target.name === "orient-mode") switchOrientMode(orientMode());
    if (ev.target.name === "time-mode") { setTimeMode(timeMode()); refreshSun(); }
    formEdited();
    if (ev.target.closest("[data-field^='time.'], [data-field^='location.']")) refreshSun();
  });
}

function wire() {
  wireKeyForm();
  wireSummary();
  wireScene();
  wirePresets();
  wireSubmit();
  wireSunPlot();
  wirePreview();
  wireBackdrop();
  wireFootage();
  wireZone();
  wireSketch();
  wirePose();
  wireDraft();
  wireFit();
  wireJob();
  wireLightbox();
  wireForm();
  onRoute(route);
  wireRouter();
  setInterval(() => { if (!document.hidden && !$("#form-view").hidden) refreshRecent(); }, 5000);
}

export async function start() {
  // The browser tests call api(…) and read state.sunRows in the page: the page's only globals.
  Object.assign(window, {api, state});
  wire();
  linkErrors();
  route();
  const restored = restoreDraft();
  await Promise.all([loadTimezones(), loadObjectSchemas(), loadRates(), showKeyLinkIfNeeded(),
                     restored ? null : loadPreset(PRESETS[0], {ask: false})]);
  document.body.dataset.ready = "1";
}
