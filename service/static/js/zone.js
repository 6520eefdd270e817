/* The time zone at the form's coordinates (GET /v1/timezone), offered in one click whenever the
 * zone field is blank, not an IANA name, or does not match the place (the sun's warning). */
import {api} from "./api.js";
import {on} from "./bus.js";
import {$} from "./dom.js";
import {num} from "./form.js";

const zones = new Map();   // "lat,lon" (to 1e-4°, ~10 m) -> IANA name or null
let seq = 0;

async function zoneAt(lat, lon) {
  const key = `${lat.toFixed(4)},${lon.toFixed(4)}`;
  if (!zones.has(key)) {
    const r = await api("GET", `/v1/timezone?latitude_deg=${encodeURIComponent(lat)}&longitude_deg=${encodeURIComponent(lon)}`);
    if (!r.ok) return null;  // not cached: a 401 or a restart may answer next time
    zones.set(key, r.data.timezone ?? null);
  }
  return zones.get(key);
}

function isIana(name) {
  const list = $("#tz-list");
  // Until the list is in, the API's own check (the field's error) is the judge.
  return !list.options.length || !!list.querySelector(`option[value="${CSS.escape(name)}"]`);
}

/** After each answer of the sun (its warnings, [] when it failed): the hint beside the zone. */
export async function updateZoneHint(warnings = []) {
  const mine = ++seq;
  const typed = $("[data-field='location.timezone']").value.trim();
  const w = warnings.find((x) => (x.loc || []).join(".") === "location.timezone");
  const lat = num("location.latitude_deg"), lon = num("location.longitude_deg");
  let zone = w?.suggested ?? null;
  if (Math.abs(lat) <= 90 && Math.abs(lon) <= 180) zone = (await zoneAt(lat, lon)) ?? zone;
  if (mine !== seq) return;
  let msg = "";
  if (!typed) msg = zone ? `No time zone yet: at these coordinates it is ${zone}.` : "";
  else if (!isIana(typed)) msg = `“${typed}” is not an IANA time zone name` + (zone ? `; at these coordinates it is ${zone}.` : ".");
  else if (w) msg = w.msg;
  const offer = msg && zone && zone !== typed ? zone : "";
  $("#tz-warning").hidden = !msg;
  $("#tz-warning-msg").textContent = msg ? msg + " " : "";
  const use = $("#tz-use");
  use.hidden = !offer;
  use.textContent = offer ? `Use ${offer}` : "";
  use.dataset.zone = offer;
}

export function wireZone() {
  $("#tz-use").addEventListener("click", () => {
    const f = $("[data-field='location.timezone']");
    f.value = $("#tz-use").dataset.zone;
    f.dispatchEvent(new Event("input", {bubbles: true}));
  });
  on("sun:answered", updateZoneHint);
}
