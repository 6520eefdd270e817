/* Submitting the form: POST /v1/jobs, then the job page; a 422's problems beside their fields. */
import {api} from "./api.js";
import {on} from "./bus.js";
import {$} from "./dom.js";
import {saveDraft} from "./draft.js";
import {ClientError, clearErrors, showApiErrors, showFormError} from "./errors.js";
import {collectRequest} from "./form.js";
import {navigate} from "./router.js";

async function submitJob(ev) {
  ev.preventDefault();
  clearErrors();
  showFormError("");
  let request;
  try { request = collectRequest(); } catch (e) {
    if (e instanceof ClientError) { showApiErrors([{loc: e.loc, msg: e.message}]); return; }
    throw e;
  }
  const btn = $("#submit-btn"), status = $("#submit-status");
  btn.disabled = true;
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
      if (!n) showFormError(JSON.stringify(r.data.detail));
    } else {
      status.textContent = "";
      showFormError(`the API answered HTTP ${r.status}: ${typeof r.data?.detail === "string" ? r.data.detail : JSON.stringify(r.data)}`);
    }
  } catch (e) {
    status.textContent = "";
    showFormError(`cannot reach the API: ${e.message}`);
  } finally {
    btn.disabled = false;
  }
}

export function wireSubmit() {
  $("#job-form").addEventListener("submit", submitJob);
  // An edit makes the last submit's messages stale.
  on("form:edited", () => { $("#submit-status").textContent = ""; showFormError(""); });
}
