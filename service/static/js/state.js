/* What more than one part of the page reads. A part's private state lives in its own module. */

export const state = {
  sunRows: [],            // POST /v1/sun rows for the form's place and time (written by sunplot.js)
  lastPreview: null,      // the latest finished preview's status (preview.js)
  job: null,              // the job page: its status, frames, timers (job.js)
  base: {},               // the request last loaded (preset, job, import, draft): fields the form has no input for survive (form.js, draft.js)
  cleanJson: null,        // the form's request right after it was filled: edits since make it "dirty" (form.js, draft.js)
  backdrop: null,         // {id, width_px, height_px, url} of the uploaded backdrop frame (preview.js); a footage frame's has footage, footageFrame
  footage: null,          // GET /v1/footage/{id}: the probe of the footage uploaded or named by time.footage (footage.js)
};
