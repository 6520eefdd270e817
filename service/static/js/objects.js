/* The scene's objects as JSON text: one-line formatting, parsing with a position, and a check
 * against the object models' JSON schemas (from /openapi.json), before the API sees them. No DOM. */

export const OBJECT_TYPES = ["box", "cylinder", "sphere", "cone", "prism", "tree", "mesh", "buildings"];
export const ASSET_ID = /^[0-9a-f]{64}$/;

let objectSchemas = null;  // {types: {type: schema}, all: components.schemas}, once /openapi.json answered

export function setObjectSchemas(schemas) {
  objectSchemas = schemas;
}

export function formatObjects(objects) {
  // One object a line: readable for a cylinder and for a city block alike.
  if (!objects.length) return "[]";
  return "[\n" + objects.map((o) => "  " + oneLine(o)).join(",\n") + "\n]";
}

function oneLine(v) {
  if (Array.isArray(v)) return "[" + v.map(oneLine).join(", ") + "]";
  if (v && typeof v === "object") return "{" + Object.entries(v).map(([k, x]) => `${JSON.stringify(k)}: ${oneLine(x)}`).join(", ") + "}";
  return JSON.stringify(v);
}

function jsonErrorPosition(text, err) {
  const m = /line (\d+) column (\d+)/.exec(err.message);
  if (m) return `line ${m[1]}, column ${m[2]}`;
  const p = /position (\d+)/.exec(err.message);
  if (!p) return "";
  const before = text.slice(0, Number(p[1]));
  const line = before.split("\n").length, col = before.length - before.lastIndexOf("\n");
  return `line ${line}, column ${col}`;
}

/** {value} (the array) or {error} (a message saying where the JSON breaks). */
export function parseObjects(text) {
  let value;
  try {
    value = JSON.parse(text);
  } catch (e) {
    const where = jsonErrorPosition(text, e);
    const why = e.message.replace(/^JSON\.parse: /, "").replace(/,? (in JSON )?at position \d+.*$/, "");
    return {error: `not valid JSON${where ? " at " + where : ""}: ${why}`};
  }
  if (!Array.isArray(value)) return {error: "must be a JSON array of objects: [ {\"type\": \"box\", …}, … ]"};
  return {value};
}

/** A small JSON-schema check (the subset pydantic writes for the object models). */
function checkSchema(schema, v, path, errs) {
  const all = objectSchemas.all;
  if (!schema) return;
  if (schema.$ref) schema = all[schema.$ref.split("/").pop()];
  if (schema.anyOf) {
    const tries = schema.anyOf.map((s) => { const e = []; checkSchema(s, v, path, e); return e; });
    if (tries.some((e) => !e.length)) return;
    errs.push(...tries.find((e, i) => schema.anyOf[i].type !== "null") || tries[0]);
    return;
  }
  const where = path || "value";
  if (schema.const !== undefined && v !== schema.const) { errs.push(`${where} must be ${JSON.stringify(schema.const)}`); return; }
  if (schema.enum && !schema.enum.includes(v)) { errs.push(`${where} must be one of ${schema.enum.join(", ")}`); return; }
  switch (schema.type) {
    case "number":
    case "integer":
      if (typeof v !== "number" || !isFinite(v) || (schema.type === "integer" && !Number.isInteger(v))) {
        errs.push(`${where} must be a ${schema.type}`); return;
      }
      if (schema.minimum !== undefined && v < schema.minimum) errs.push(`${where} must be ≥ ${schema.minimum}`);
      if (schema.maximum !== undefined && v > schema.maximum) errs.push(`${where} must be ≤ ${schema.maximum}`);
      if (schema.exclusiveMinimum !== undefined && v <= schema.exclusiveMinimum) errs.push(`${where} must be > ${schema.exclusiveMinimum}`);
      if (schema.exclusiveMaximum !== undefined && v >= schema.exclusiveMaximum) errs.push(`${where} must be < ${schema.exclusiveMaximum}`);
      return;
    case "string":
      if (typeof v !== "string") errs.push(`${where} must be a string`);
      return;
    case "boolean":
      if (typeof v !== "boolean") errs.push(`${where} must be true or false`);
      return;
    case "array":
      if (!Array.isArray(v)) { errs.push(`${where} must be an array`); return; }
      if (schema.minItems !== undefined && v.length < schema.minItems) errs.push(`${where} needs at least ${schema.minItems} items`);
      if (schema.maxItems !== undefined && v.length > schema.maxItems) errs.push(`${where} takes at most ${schema.maxItems} items`);
      v.forEach((x, i) => checkSchema(schema.items, x, `${where}[${i}]`, errs));
      return;
    case "object":
      if (typeof v !== "object" || v === null || Array.isArray(v)) { errs.push(`${where} must be an object`); return; }
      for (const k of schema.required || []) if (!(k in v)) errs.push(`${path ? path + "." : ""}${k} is required`);
      for (const [k, x] of Object.entries(v)) {
        const sub = schema.properties?.[k];
        if (!sub) {
          if (schema.additionalProperties === false) errs.push(`${path ? path + "." : ""}${k} is not a field of this object`);
          continue;
        }
        checkSchema(sub, x, `${path ? path + "." : ""}${k}`, errs);
      }
      return;
  }
}

/** Messages, one a problem, each naming its object by index and type. */
export function validateObjects(objects) {
  const errs = [];
  objects.forEach((o, i) => {
    const head = `object ${i}`;
    if (typeof o !== "object" || o === null || Array.isArray(o)) { errs.push(`${head}: must be a JSON object`); return; }
    if (!OBJECT_TYPES.includes(o.type)) {
      errs.push(`${head}: "type" must be one of ${OBJECT_TYPES.join(", ")}${o.type !== undefined ? ` (got ${JSON.stringify(o.type)})` : ""}`);
      return;
    }
    if (!objectSchemas) return;
    const e = [];
    checkSchema(objectSchemas.types[o.type], o, "", e);
    if (o.type === "mesh" && typeof o.asset === "string" && o.asset && !ASSET_ID.test(o.asset)) {
      e.push(`asset ${JSON.stringify(o.asset)} is a file name: upload the file with "Upload a mesh" to put its asset id here`);
    }
    e.forEach((m) => errs.push(`${head} (${o.type}): ${m}`));
  });
  return errs;
}
