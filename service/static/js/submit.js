/* Submitting the form: POST /v1/jobs, then the job page; a 422's problems beside their fields. */
import {api} from "./api.js";
import {on} from "./bus.js";
import {$} from "./dom.js";
import {saveDraft} from "./draft.js";
import {ClientError, clearErrors, describeDetail, showApiErrors, showFormError} from "./errors.js";
import {collectRequest} from "./form.js";
import {navigate} from "./router.js";
import {isStale} from "./summary.js";

let submitting = false;

/** Submit waits while sending, and while the summary is stale (it would promise another request's frames). */
function updateButton() {
  const btn = $("#submit-btn"), stale = isStale();
  btn.disabled = submitting || stale;
  $("#submit-wait").hidden = !stale || submitting;
}

async function submitJob(ev) {
  ev.preventDefault();
  if (isStale()) return;  // Enter in a field submits the form even with the button disabled
  clearErrors();
  showFormError("");
  let request;
  try { request = collectRequest(); } catch (e) {
    if (e instanceof ClientError) { showApiErrors([{loc: e.loc, msg: e.message}]); return; }
    throw e;
  }
  const status = $("#submit-status");
  submitting = true;
  updateButton();
  status.textContent = "submitting…";
  try {
    const r = await api("POST", "/v1/jobs", request);
    if (r.status === 202) {
      status.textContent = "";
      saveDraft();
      navigate(`/jobs/${r.data.id}`);
      return;
    }
    if (r.status === 422) {
      const n = showApiErrors(r.data.detail);
      status.textContent = `not submitted: ${r.data.detail.length} problem${r.data.detail.length === 1 ? "" : "s"} (marked in red)`;
      if (!n) showFormError(describeDetail(r.data.detail).join("; "));
    } else {
      status.textContent = "";
      showFormError(`not submitted (HTTP ${r.status}): ${describeDetail(r.data?.detail).join("; ")}`);
    }
  } catch (e) {
    status.textContent = "";
    showFormError(`cannot reach the API: ${e.message}`);
  } finally {
    submitting = false;
    updateButton();
  }
}

export function wireSubmit() {
  $("#job-form").addEventListener("submit", submitJob);
  // An edit makes the last submit's messages stale.
  on("form:edited", () => { $("#submit-status").textContent = ""; showFormError(""); });
  on("summary:changed", updateButton);
}
