/* The page's events: how a part tells the others that something changed, without importing them.
 *
 * A module imports the parts below it and calls them; it tells the parts above it (or beside it)
 * by emitting an event they subscribed to with `on`. Handlers run synchronously, in the order
 * they subscribed (main.js wires the parts in a fixed order).
 *
 *   form:filled       the form was filled from a request (preset, job, import, draft)
 *   form:edited       the request changed (typed, a mode switched, the pose solver filled the camera)
 *   frame:picked      the preview frame (its index) changed, or the sun rows it points into did
 *   backdrop:changed  a new backdrop frame was uploaded (state.backdrop); {keepPoints: true} when only its draft copy came
 *   pose:changed      a pose point was added, moved, typed or removed (pose.js)
 *   sun:answered      POST /v1/sun answered the form's place and time (its warnings; [] when it failed)
 *   summary:changed   the summary (frame count, estimate) became stale or fresh again (summary.js): Submit follows
 *   job:shown         the job page shows a job (its id): what belonged to the job before is dropped (fit.js)
 *   job:loaded        the job's request came in (state.job.request)
 *   job:frames        a page of the job's frame table came in (state.job.frames)
 *   assets:loaded     an asset record the sketch asked for came in (assets.js)
 */

const handlers = new Map();  // event name -> [handler]

export function on(name, fn) {
  if (!handlers.has(name)) handlers.set(name, []);
  handlers.get(name).push(fn);
}

export function emit(name, ...args) {
  for (const fn of handlers.get(name) || []) fn(...args);
}
