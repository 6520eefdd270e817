/* Assets on the API: uploads (POST /v1/assets) and their records (GET /v1/assets/{id}), each
 * record asked for once; the sketch draws a mesh by its record's footprint hull (assets:loaded). */
import {api, authHeaders} from "./api.js";
import {emit} from "./bus.js";

const records = new Map();  // id -> record, or null while asked / when unknown

/** POST a file (a File or a Blob with a name) to /v1/assets: {ok, status, data}. */
export async function postAsset(blob, name) {
  const form = new FormData();
  form.append("file", blob, name);
  const r = await fetch("/v1/assets", {method: "POST", headers: authHeaders(), body: form});
  let data = null;
  try { data = await r.json(); } catch (e) { data = {detail: `HTTP ${r.status}`}; }
  if (r.ok) records.set(data.id, data);
  return {ok: r.ok, status: r.status, data};
}

/** The record of asset `id` when known; else undefined, and it is asked for (assets:loaded when it comes). */
export function assetRecord(id) {
  if (records.has(id)) return records.get(id) || undefined;
  records.set(id, null);
  api("GET", `/v1/assets/${id}`).then((r) => {
    if (r.ok) { records.set(id, r.data); emit("assets:loaded", id); }
  }).catch(() => records.delete(id));
  return undefined;
}
