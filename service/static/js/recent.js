/* The recent-jobs tables (under the form and under a job page): GET /v1/jobs. */
import {api} from "./api.js";
import {$, badge, el} from "./dom.js";
import {state} from "./state.js";
import {fmtWhen} from "./util.js";

export async function refreshRecent() {
  const bodies = [$("#recent-jobs"), $("#recent-jobs-2")];
  const r = await api("GET", "/v1/jobs?limit=20");
  if (!r.ok) {
    bodies.forEach((b) => b.replaceChildren(el("tr", {}, el("td", {colspan: 5, class: "muted", text: `cannot list jobs: HTTP ${r.status}`}))));
    return;
  }
  for (const body of bodies) {
    if (!r.data.length) { body.replaceChildren(el("tr", {}, el("td", {colspan: 5, class: "muted", text: "no job yet"}))); continue; }
    body.replaceChildren(...r.data.map((j) => el("tr", {"data-job-id": j.id, class: state.job?.id === j.id ? "current" : ""},
      el("td", {}, el("a", {href: `/jobs/${j.id}`, "data-nav": true, class: "mono", text: j.id.slice(0, 12) + "…"})),
      el("td", {}, badge(j.status)),
      el("td", {text: `${j.frames_done.toLocaleString()} / ${j.frames_total.toLocaleString()}${j.frames_failed ? ` (${j.frames_failed} failed)` : ""}`}),
      el("td", {text: fmtWhen(j.created_at)}),
      el("td", {text: fmtWhen(j.finished_at)}),
    )));
  }
}
