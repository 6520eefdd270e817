/* shadowgt lab: compose, preview, follow and download a job, on the v1 API.
 *
 * Native ES modules, no build step, no library: everything is served by the API from /static.
 * Views: "/" (the form and the recent jobs) and "/jobs/<id>" (one job; "/?job=<id>" works
 * too), so a job page can be bookmarked and reloaded. The parts, in js/:
 *
 *   dom.js util.js   DOM helpers; formatting and dotted paths
 *   bus.js           the events by which a part tells the others (form:filled, form:edited, …)
 *   state.js         what more than one part reads (the sun rows, the job, the loaded request)
 *   api.js           the fetch wrapper, the API key and its form (shown where the service has keys)
 *   assets.js        asset uploads and records (POST, GET /v1/assets)
 *   objects.js       the scene objects' JSON: format, parse, schema check
 *   errors.js        messages beside the fields they name, in the contract's field paths
 *   lens.js          lens and orientation in each mode, and the conversions between them (no DOM)
 *   form.js          the request form: collect and fill, raw values for the draft, modes that convert
 *   scene.js         the objects editor and mesh uploads
 *   summary.js       whether the frame count and estimate describe the form now (Submit waits)
 *   estimate.js      the time estimate
 *   preview.js       the frame picker, one-frame previews
 *   backdrop.js      the backdrop frame: upload, size note, its copy in the draft
 *   sunplot.js       the sun over the range: frame count, the plot (click or keys)
 *   zone.js          the time zone at the coordinates, offered in one click
 *   enu.js           map coordinates to the scene's metres (as shadowgt/geo.py)
 *   footprints.js    footprints, mesh hulls, terrain contours (no DOM)
 *   sketch.js        the top-down sketch
 *   pose.js          pose points on the backdrop (click, type, drag) and the pose solver
 *   presets.js       the example requests
 *   draft.js         the draft in localStorage, the request as JSON in and out
 *   submit.js        POST /v1/jobs
 *   router.js        the URL's view
 *   recent.js        the recent-jobs tables
 *   job.js viewer.js the job page; its frames painted and the lightbox
 *   main.js          the wiring and the start
 */
import {start} from "./js/main.js";

start();
