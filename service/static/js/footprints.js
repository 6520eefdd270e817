/* What the top-down sketch draws, in the scene's east/north metres: each object's footprint at its
 * true size (courtyards and prism holes as holes), a mesh as the convex hull of its vertices
 * (the asset record's footprint_hull_m, placed as the server places the mesh), and the terrain's
 * contour lines. No DOM. */
import {enuConverter} from "./enu.js";

const RAD = Math.PI / 180;
const CIRCLE_SIDES = 96;  // a 96-gon's area is 0.07 % under the circle's

const finite2 = (q) => Array.isArray(q) && isFinite(q[0]) && isFinite(q[1]) && typeof q[0] === "number" && typeof q[1] === "number";

function circle(c, r) {
  return Array.from({length: CIRCLE_SIDES}, (_, k) => [c[0] + r * Math.cos((2 * Math.PI * k) / CIRCLE_SIDES), c[1] + r * Math.sin((2 * Math.PI * k) / CIRCLE_SIDES)]);
}

/** Turn counter-clockwise by `deg` (seen from above, as box and mesh yaw_deg) and move by `at`. */
function place(points, deg, at, scale = 1) {
  const a = (deg || 0) * RAD, c = Math.cos(a), s = Math.sin(a);
  return points.map(([x, y]) => [at[0] + scale * (x * c - y * s), at[1] + scale * (x * s + y * c)]);
}

/** A mesh's footprint in its file's axes (scale and yaw not yet applied): the record's hull for its up axis, else its bounds. */
function meshFootprint(record, upAxis) {
  const hull = record.footprint_hull_m?.[upAxis];
  if (Array.isArray(hull) && hull.length >= 3) return hull;
  const b = record.bounds_m;
  if (!Array.isArray(b)) return null;
  const [x0, y0, z0] = b[0], [x1, y1, z1] = b[1];
  // up_axis "y" reads file (x, y, z) as scene (x, −z, y).
  const [ya, yb] = upAxis === "y" ? [-z1, -z0] : [y0, y1];
  return [[x0, ya], [x1, ya], [x1, yb], [x0, yb]];
}

function geojsonPolygons(geo) {
  const out = [];
  const geom = (g) => {
    if (!g) return;
    if (g.type === "Polygon") out.push(g.coordinates);
    else if (g.type === "MultiPolygon") out.push(...g.coordinates);
  };
  if (geo?.type === "FeatureCollection") (geo.features || []).forEach((f) => geom(f?.geometry));
  else if (geo?.type === "Feature") geom(geo.geometry);
  else geom(geo);
  return out;
}

/**
 * Each object's footprint: [{type, index, rings: [outer, ...holes]}], rings of [east, north] m.
 *
 * `location` places GeoJSON; `assetRecord(id)` gives a mesh's record (undefined while unknown:
 * that mesh is left out until it comes).
 */
export function footprints(objects, {location = null, assetRecord = () => undefined} = {}) {
  const out = [];
  const toEnu = location ? enuConverter(location) : null;
  (objects || []).forEach((o, index) => {
    if (!o || typeof o !== "object") return;
    const add = (...rings) => out.push({type: o.type, index, rings});
    try {
      if (o.type === "box") {
        const [sx, sy] = o.size_m;
        add(place([[-sx / 2, -sy / 2], [sx / 2, -sy / 2], [sx / 2, sy / 2], [-sx / 2, sy / 2]], o.yaw_deg, o.center_m));
      } else if (o.type === "cylinder" || o.type === "cone") add(circle(o.base_m, o.radius_m));
      else if (o.type === "tree") add(circle(o.base_m, Math.max(o.crown_radius_m, o.trunk_radius_m)));
      else if (o.type === "sphere") add(circle(o.center_m, o.radius_m));
      else if (o.type === "prism") add(o.footprint_m.map((q) => [q[0], q[1]]), ...(o.holes_m || []).map((h) => h.map((q) => [q[0], q[1]])));
      else if (o.type === "mesh") {
        const rec = typeof o.asset === "string" ? assetRecord(o.asset) : undefined;
        const fp = rec && meshFootprint(rec, o.up_axis === "y" ? "y" : "z");
        if (fp) add(place(fp, o.yaw_deg, o.position_m || [0, 0, 0], o.scale ?? 1));
      } else if (o.type === "buildings" && toEnu) {
        for (const poly of geojsonPolygons(o.geojson)) add(...poly.map((ring) => ring.map(toEnu)));
      }
    } catch (e) { /* a half-typed object has no footprint yet */ }
  });
  return out.filter((f) => f.rings.length && f.rings.every((r) => r.length >= 3 && r.every(finite2)));
}

/** Rounded levels between lo and hi: about `n` of them, at 1, 2 or 5 × a power of ten. */
export function contourLevels(lo, hi, n = 6) {
  if (!(hi > lo)) return [];
  const raw = (hi - lo) / n, p = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * p).find((s) => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v < hi; v += step) if (v > lo) out.push(Number(v.toPrecision(12)));
  return out;
}

/**
 * The terrain's contour lines (marching squares): [{level, segments: [[[x, y], [x, y]], ...]}] and
 * its extent [[x0, y0], [x1, y1]]; null when the heightfield cannot be read.
 */
export function terrainContours(hf) {
  const z = hf?.elevations_m, [x0, y0] = hf?.origin_m || [], cell = hf?.cell_m;
  if (!Array.isArray(z) || z.length < 2 || !Array.isArray(z[0]) || z[0].length < 2 || !(cell > 0) || !isFinite(x0) || !isFinite(y0)) return null;
  const rows = z.length, cols = z[0].length;
  if (!z.every((r) => Array.isArray(r) && r.length === cols && r.every((v) => typeof v === "number" && isFinite(v)))) return null;
  const flat = z.flat(), lo = Math.min(...flat), hi = Math.max(...flat);
  const at = (r, c) => [x0 + c * cell, y0 + r * cell];  // rows go north, columns east
  const lines = contourLevels(lo, hi).map((level) => {
    const segments = [];
    for (let r = 0; r + 1 < rows; r++) {
      for (let c = 0; c + 1 < cols; c++) {
        // Corners counter-clockwise from the south-west; an edge is crossed where its ends straddle the level.
        const k = [[r, c], [r, c + 1], [r + 1, c + 1], [r + 1, c]];
        const pts = [];
        for (let e = 0; e < 4; e++) {
          const [ra, ca] = k[e], [rb, cb] = k[(e + 1) % 4], za = z[ra][ca], zb = z[rb][cb];
          if ((za < level) !== (zb < level)) {
            const t = (level - za) / (zb - za), pa = at(ra, ca), pb = at(rb, cb);
            pts.push([pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1])]);
          }
        }
        if (pts.length === 2) segments.push([pts[0], pts[1]]);
        else if (pts.length === 4) {
          // A saddle: the cell's mean says which corners join.
          const mid = (z[r][c] + z[r][c + 1] + z[r + 1][c + 1] + z[r + 1][c]) / 4;
          if ((mid < level) === (z[r][c] < level)) { segments.push([pts[0], pts[1]], [pts[2], pts[3]]); }
          else { segments.push([pts[0], pts[3]], [pts[1], pts[2]]); }
        }
      }
    }
    return {level, segments};
  }).filter((l) => l.segments.length);
  return {lines, extent: [at(0, 0), at(rows - 1, cols - 1)], lo, hi};
}
