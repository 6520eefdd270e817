/* Whether the side panel's summary (the frame count, the estimate) describes the form as it is now.
 *
 * Every edit of the place or the time is a new generation; the summary is stale from that edit
 * until the sun's answer (POST /v1/sun) for that very generation has come back: meanwhile it
 * reads "computing…" and Submit waits (summary:changed). A big range takes seconds to answer,
 * and a count from the request before would be a wrong promise. */
import {emit, on} from "./bus.js";
import {$} from "./dom.js";
import {collectRequest} from "./form.js";

let generation = 0;   // bumped by each edit that changes the place or the time
let answered = -1;    // the generation the summary shows
let lastKey = null;

function sunKey() {
  try {
    const r = collectRequest(["location", "time"]);
    return JSON.stringify([r.location ?? null, r.time ?? null]);
  } catch (e) {
    return null;
  }
}

/** The generation now (refreshSun sends it along and hands it back with the answer). */
export function currentGeneration() {
  return generation;
}

export function isStale() {
  return answered !== generation;
}

/** An edit: a new generation when the place or the time changed. */
export function noteEdit() {
  const key = sunKey();
  if (key === lastKey) return;
  lastKey = key;
  generation++;
  show();
}

/** The answer for generation `g` is in the summary: fresh again, unless the form moved on since. */
export function answeredFor(g) {
  if (g !== generation) return false;
  answered = g;
  show();
  return true;
}

function show() {
  const stale = isStale();
  document.body.dataset.summary = stale ? "stale" : "fresh";  // the browser tests wait on it
  if (stale) {
    $("#frame-count").textContent = "computing…";
    $("#frame-count-note").textContent = "the sun for this place and time";
    $("#estimate").textContent = "computing…";
    $("#estimate-note").textContent = "";
  }
  emit("summary:changed", stale);
}

export function wireSummary() {
  on("form:filled", noteEdit);
  on("form:edited", noteEdit);
}
