/* Errors beside the fields they name: the slots ([data-error-for]), the API's 422 details placed
 * in them, and the form's own box for what has no field. */
import {$, $$, el} from "./dom.js";
import {OBJECT_TYPES} from "./objects.js";

/** A field the page checks itself while typing: the form's value cannot be read until it is fixed. */
export class ClientError extends Error {
  constructor(loc, msg) { super(msg); this.loc = loc; }
}

const ownChecks = new Map();  // slot key -> the check that fills it again

/** A slot that keeps its own check: clearing every error runs the check instead of emptying the slot. */
export function keepOwnCheck(key, recheck) {
  ownChecks.set(key, recheck);
}

export function setSlot(slot, msgs) {
  if (!slot) return;
  slot.replaceChildren(...msgs.map((m) => el("span", {class: "msg", text: m})));
  slot.classList.toggle("shown", msgs.length > 0);
  if (slot.id === "form-error") slot.hidden = msgs.length === 0;
}

/** Empty the slots (all, or those under the given prefixes, e.g. ["location", "time"]). */
export function clearErrors(prefixes = null) {
  for (const slot of $$("[data-error-for]")) {
    const key = slot.dataset.errorFor;
    if (ownChecks.has(key) && prefixes === null) continue;  // the editor keeps its own check
    if (prefixes && !prefixes.some((p) => key === p || key.startsWith(p + "."))) continue;
    setSlot(slot, []);
    slot.closest(".field")?.classList.remove("invalid");
  }
  if (prefixes === null) for (const recheck of ownChecks.values()) recheck();
}

export function showFormError(msg) {
  setSlot($("#form-error"), msg ? [msg] : []);
}

// A location part that is no field of the contract: a validator's name for a branch of a union
// ("function-after[…]", "TimeRange", "json-or-python[…]"). The API leaves them out; so does the page.
const BRANCH = /^[A-Z]|[[\]()]|^(function|json|lax|tagged|nullable|constrained|chain|default|union|model|typed)-/;

/** A 422 location in the contract's terms: the branch names gone, "body" (and `drop`'s heads) gone. */
export function plainLoc(loc, drop = []) {
  let out = (loc || []).filter((p) => typeof p === "number" || !BRANCH.test(String(p)));
  if (out[0] === "body") out = out.slice(1);
  for (const d of drop) if (out[0] === d) out = out.slice(1);
  return out;
}

/** A location as a field path: time.step_s, points[2].world_m[0]. */
export function fieldPath(loc) {
  return loc.reduce((s, p) => (typeof p === "number" ? `${s}[${p}]` : s ? `${s}.${p}` : String(p)), "");
}

/** An error body's detail as plain lines ("field: why"), never as JSON. */
export function describeDetail(detail) {
  if (typeof detail === "string") return [detail];
  if (!Array.isArray(detail)) return ["the service answered an error it did not explain"];
  return detail.map((e) => { const p = fieldPath(plainLoc(e.loc)); return p ? `${p}: ${e.msg}` : String(e.msg); });
}

function describeRest(slotKey, rest) {
  if (!rest.length) return "";
  if (slotKey === "scene.objects") {
    // ["scene", "objects", 0, "cylinder", "radius_m"]: pydantic names the object's type after its index.
    const [i, ...more] = rest;
    const type = OBJECT_TYPES.includes(more[0]) ? more.shift() : null;
    return `object ${i}${type ? ` (${type})` : ""}${more.length ? " " + more.join(".") : ""}: `;
  }
  return fieldPath(rest) + ": ";
}

/** FastAPI's 422 detail → messages beside the fields they name. Returns how many were placed. */
export function showApiErrors(detail, {drop = [], scroll = true} = {}) {
  if (!Array.isArray(detail)) { showFormError(describeDetail(detail).join("; ")); return 0; }
  const bySlot = new Map();
  let first = null;
  for (const err of detail) {
    const loc = plainLoc(err.loc, drop);
    // The longest leading part of the location that has a slot on the page.
    let k = loc.length, slot = null;
    for (; k > 0 && !slot; k--) slot = document.querySelector(`[data-error-for="${CSS.escape(loc.slice(0, k).join("."))}"]`);
    if (slot) k += 1; else { slot = $("#form-error"); k = 0; }
    const text = describeRest(loc.slice(0, k).join("."), loc.slice(k)) + err.msg;
    if (!bySlot.has(slot)) bySlot.set(slot, []);
    bySlot.get(slot).push(text);
    first ??= slot;
  }
  for (const [slot, msgs] of bySlot) {
    setSlot(slot, msgs);
    slot.closest(".field")?.classList.add("invalid");
  }
  if (first && scroll) first.closest(".field, .card, .error-box")?.scrollIntoView({block: "center", behavior: "smooth"});
  return bySlot.size;
}

/** Tie every error slot to its inputs (aria-describedby), so a screen reader reads the reason with the field. */
export function linkErrors() {
  let n = 0;
  for (const slot of $$("[data-error-for]")) {
    const key = slot.dataset.errorFor;
    if (!key) continue;
    slot.id ||= `err-${key.replace(/[^A-Za-z0-9_-]/g, "-")}-${n++}`;
    slot.setAttribute("aria-live", "polite");
    const owner = slot.closest(".field") || null;
    const inputs = owner ? $$("input, select, textarea", owner) : [];
    for (const i of inputs) {
      const ids = new Set((i.getAttribute("aria-describedby") || "").split(/\s+/).filter(Boolean));
      ids.add(slot.id);
      i.setAttribute("aria-describedby", [...ids].join(" "));
    }
  }
}
