"""Which object casts each shadow: instance ids for objects and their cast shadows.

``output.instances`` adds two 16-bit grey PNGs a frame, both of *instance ids*:
1-based and dense, the scene's objects in order, each one id, but a ``buildings``
object one id a GeoJSON feature, in feature order (:func:`instance_table`;
``instances.csv`` maps each id to its object index, type and feature):

* ``objects/000000.png``: the id of the instance seen at the pixel (0: ground
  or sky). The camera and the scene do not move, so one flat pass (each
  instance's colour is its id) serves every frame.
* ``shadows/000000.png``: the id of the *nearest occluder*, the instance that
  first blocks the sun along the ray from the pixel towards it; 0 where there
  is no cast shadow. Its non-zero pixels are exactly the cast-shadow mask.

Method. Per frame and instance ``k``, one exact-mask pass in which only ``k``
casts shadows, traced only in ``k``'s shadow region (a feature's: from the
bounds of its own polygons, so a city block of 40 features makes 40 small
passes, not 40 over the whole image), gives the pixels ``k`` blocks. Where
several instances block a pixel, POV-Ray is asked which one a ray from the
pixel's point (the depth pass, :mod:`shadowgt.depth`) towards the sun meets
first (:mod:`shadowgt.occluder`): exact for any solid, a box in an L's notch, a
building in a courtyard, meshes hooked into each other. Only where that ray
meets none of the blocking instances (an edge tie) does their order along the
sun decide: two disjoint convex solids met by one line parallel to the sun are
met in the same order by every such line, so one line through the overlap of
their shadows, cut with their convex hulls, orders them for the whole frame.
Terrain is ground (0): a shadow the terrain casts on itself takes the id of the
nearest shadow beside it.

``annotations.json`` (SOBA's COCO style): ``images`` are frames, ``categories``
1 = Object and 2 = Shadow, one object and one shadow annotation per (frame,
instance) with a pycocotools RLE ``segmentation``, ``bbox`` and ``area``, each
with ``association`` (the id of its pair in ``associations``, 0 when the instance has no pair in
that frame: its object or its shadow is out of view), and ``associations`` listing the pairs:
``object_annotation_id``, ``shadow_annotation_id`` and the ``bbox`` (COCO ``[x, y, w, h]``) of both.

References
----------
.. [1] Wang, T., Hu, X., Wang, Q., Heng, P.-A. and Fu, C.-W. (2020).
   Instance Shadow Detection. CVPR.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass

import numpy as np

from shadowgt.request import Box, Buildings, Cone, CrownShape, Cylinder, JobRequest, Mesh, Prism, Sphere, Tree

OBJECTS_DIR = "objects"
SHADOWS_DIR = "shadows"
INSTANCES_CSV = "instances.csv"
ANNOTATIONS_JSON = "annotations.json"
CIRCLE_SEGMENTS = 64
"""Points a circle's hull is sampled with (only the order of solids depends on it)."""
CATEGORIES = [{"id": 1, "name": "Object", "supercategory": "Object"},
              {"id": 2, "name": "Shadow", "supercategory": "Shadow"}]


def _circle(centre, radius, z, n=CIRCLE_SEGMENTS) -> np.ndarray:
    a = 2 * math.pi * np.arange(n) / n
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), np.full(n, z)])


def hull_points(obj) -> np.ndarray:
    """Points (N, 3), ENU metres, whose convex hull is the object's (or bounds a non-convex one)."""
    if isinstance(obj, Box):
        c = np.asarray(obj.center_m, float)
        h = np.asarray(obj.size_m, float) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        yaw = math.radians(obj.yaw_deg)
        rot = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        return corners @ rot.T + c
    if isinstance(obj, Cylinder):
        b = obj.base_m
        return np.vstack([_circle(b, obj.radius_m, b[2]), _circle(b, obj.radius_m, b[2] + obj.height_m)])
    if isinstance(obj, Cone):
        b = obj.base_m
        top = _circle(b, obj.top_radius_m, b[2] + obj.height_m) if obj.top_radius_m > 0 else \
            np.array([[b[0], b[1], b[2] + obj.height_m]])
        return np.vstack([_circle(b, obj.radius_m, b[2]), top])
    if isinstance(obj, Sphere):
        n = 400
        k = np.arange(n) + 0.5
        phi = np.arccos(1 - 2 * k / n)
        theta = math.pi * (1 + 5 ** 0.5) * k
        unit = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
        return np.asarray(obj.center_m) + obj.radius_m * unit
    if isinstance(obj, Prism):
        fp = np.asarray(obj.footprint_m, float)
        return np.vstack([np.column_stack([fp, np.full(len(fp), z)]) for z in (obj.base_z_m, obj.base_z_m + obj.height_m)])
    if isinstance(obj, Tree):
        b = obj.base_m
        trunk_top = b[2] + obj.trunk_height_m
        pts = [_circle(b, obj.trunk_radius_m, b[2]), _circle(b, obj.trunk_radius_m, trunk_top)]
        if obj.crown_shape is CrownShape.cone:
            pts += [_circle(b, obj.crown_radius_m, trunk_top), np.array([[b[0], b[1], trunk_top + obj.crown_height_m]])]
        else:
            mid = trunk_top + obj.crown_height_m / 2
            for t in np.linspace(-1, 1, 9):
                r = obj.crown_radius_m * math.sqrt(max(0.0, 1 - t * t))
                pts.append(_circle(b, r, mid + t * obj.crown_height_m / 2, 32) if r > 0 else
                           np.array([[b[0], b[1], mid + t * obj.crown_height_m / 2]]))
        return np.vstack(pts)
    if isinstance(obj, Mesh):
        from shadowgt.scene import mesh_vertices

        v, f = mesh_vertices(obj)
        return v[np.unique(f)]
    if isinstance(obj, Buildings):
        # The whole object (every feature); an instance's hull is its feature's (instance_solids).
        pts = _footprint_points(obj, obj.footprints())
        if len(pts):
            return pts
    # Anything else: the corners of its bounds (only the order of solids depends on the hull).
    from shadowgt.scene import object_bounds

    lo, hi = object_bounds(obj)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _footprint_points(obj: Buildings, footprints: list) -> np.ndarray:
    """The shells' corners at the base and the top of each polygon (holes lie inside the shell's hull)."""
    pts = [np.column_stack([shell, np.full(len(shell), z)])
           for _, shell, _, height in footprints for z in (obj.base_z_m, obj.base_z_m + height)]
    return np.vstack(pts) if pts else np.zeros((0, 3))


def _sun_basis(sun: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = sun / np.linalg.norm(sun)
    helper = np.array([0.0, 0.0, 1.0]) if abs(s[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, s)
    u /= np.linalg.norm(u)
    return s, u, np.cross(s, u)


def _interval_along(hull, origin: np.ndarray, s: np.ndarray) -> tuple[float, float] | None:
    """The parameter interval [t0, t1] of origin + t·s inside a convex hull (scipy's facet equations)."""
    a, b = hull.equations[:, :3], hull.equations[:, 3]
    num = -(a @ origin + b)  # a·(o + t s) + b ≤ 0  ⇔  t (a·s) ≤ -(a·o + b)
    den = a @ s
    lo, hi = -np.inf, np.inf
    par = np.abs(den) < 1e-15
    if np.any(par & (num < 0)):
        return None
    pos, neg = den > 1e-15, den < -1e-15
    if pos.any():
        hi = float(np.min(num[pos] / den[pos]))
    if neg.any():
        lo = float(np.max(num[neg] / den[neg]))
    return (lo, hi) if lo <= hi else None


def nearer_to_receiver(points_a: np.ndarray, points_b: np.ndarray, sun_enu: np.ndarray) -> int | None:
    """Which of two solids a line parallel to the sun meets first on its way towards the sun.

    Returns
    -------
    int or None
        0 when solid ``a`` is nearer the receiver (further from the sun), 1
        for ``b``, None when no such line meets both.

    Examples
    --------
    >>> low = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    >>> nearer_to_receiver(low, low + [0, 0, 5], np.array([0.0, 0.0, 1.0]))
    0
    >>> nearer_to_receiver(low + [0, 0, 5], low, np.array([0.0, 0.0, 1.0]))
    1
    >>> nearer_to_receiver(low, low + [9, 0, 0], np.array([0.0, 0.0, 1.0])) is None
    True
    """
    from scipy.spatial import ConvexHull, QhullError
    from shapely.geometry import MultiPoint

    s, u, v = _sun_basis(np.asarray(sun_enu, float))
    pa = MultiPoint((points_a @ np.column_stack([u, v])).tolist()).convex_hull
    pb = MultiPoint((points_b @ np.column_stack([u, v])).tolist()).convex_hull
    overlap = pa.intersection(pb)
    if overlap.is_empty or overlap.area <= 0:
        return None
    x = overlap.representative_point()
    origin = x.x * u + x.y * v
    try:
        ha, hb = ConvexHull(points_a), ConvexHull(points_b)
    except QhullError:
        return None
    ia, ib = _interval_along(ha, origin, s), _interval_along(hb, origin, s)
    if ia is None or ib is None:
        return None
    return 0 if (ia[0] + ia[1]) < (ib[0] + ib[1]) else 1


def nearest_occluder(blocked: dict[int, np.ndarray], hulls: dict[int, np.ndarray], sun_enu: np.ndarray,
                     mask: np.ndarray, hits: np.ndarray | None = None) -> np.ndarray:
    """Per pixel, the id of the nearest object among those that block the sun there (uint16; 0 none).

    Parameters
    ----------
    blocked : dict of id → bool array (H, W)
        Where each object alone casts a shadow.
    hulls : dict of id → (N, 3) points
        Each object's hull points (:func:`hull_points`).
    sun_enu : numpy.ndarray, shape (3,)
        Unit vector to the sun.
    mask : bool array (H, W)
        The frame's cast-shadow mask (all objects together): the result is
        non-zero exactly there.
    hits : uint16 array (H, W), optional
        Per pixel the instance a ray towards the sun meets first (:func:`shadowgt.occluder.nearest_hits`;
        0 where none was shot). Where it names one of the instances blocking the pixel it decides, exactly;
        elsewhere the order of hulls does.
    """
    ids = [k for k, b in blocked.items() if b.any()]
    out = np.zeros(mask.shape, np.uint16)
    beaten = {k: np.zeros(mask.shape, bool) for k in ids}
    # Only instances whose blocked pixels' boxes meet can share a pixel: a city map's thousands of
    # features would otherwise cost a whole-image AND per pair.
    box = np.array([[r[0], r[-1], c[0], c[-1]] for r, c in
                    ((np.flatnonzero(blocked[k].any(axis=1)), np.flatnonzero(blocked[k].any(axis=0))) for k in ids)]
                   ).reshape(-1, 4)
    # Pixels the rays decide need no order of hulls: a pair whose shared pixels are all decided is skipped.
    decided = np.zeros(mask.shape, bool)
    if hits is not None:
        for k in ids:
            decided |= blocked[k] & (hits == k)
    meet = ((box[:, None, 0] <= box[None, :, 1]) & (box[None, :, 0] <= box[:, None, 1])
            & (box[:, None, 2] <= box[None, :, 3]) & (box[None, :, 2] <= box[:, None, 3]))
    for i, j in np.argwhere(np.triu(meet, 1)):
        a, b = ids[i], ids[j]
        both = blocked[a] & blocked[b]
        if not (both & ~decided).any():
            continue
        which = nearer_to_receiver(hulls[a], hulls[b], sun_enu)
        if which is None:
            # Both block some pixel, so some line meets both: hulls too thin to tell; keep a stable choice.
            which = 0 if a < b else 1
        far = b if which == 0 else a
        beaten[far] |= both
    for k in ids:
        out[blocked[k] & ~beaten[k] & (out == 0)] = k
    if hits is not None:
        for k in ids:
            out[blocked[k] & (hits == k)] = k
    out[~mask] = 0
    # A pixel of the joint mask no single-caster pass found (an edge tie between passes): its neighbours' id.
    lost = mask & (out == 0)
    if lost.any():
        from scipy.ndimage import distance_transform_edt

        if (out > 0).any():
            _, (ri, ci) = distance_transform_edt(out == 0, return_indices=True)
            out[lost] = out[ri[lost], ci[lost]]
    return out


@dataclass(frozen=True)
class Instance:
    """One id of the instance PNGs.

    Attributes
    ----------
    id : int
        1-based instance id (0 is the ground).
    object_index : int
        0-based index in ``scene.objects``.
    type : str
        The object's ``type``.
    feature : int or None
        A ``buildings`` object's feature index (0-based, the GeoJSON's order); None for other types.
    feature_id : str or None
        That feature's GeoJSON ``id`` (else ``properties.name``) as text, as given: data only.
    """

    id: int
    object_index: int
    type: str
    feature: int | None = None
    feature_id: str | None = None


def instance_table(request: JobRequest) -> list[Instance]:
    """The scene's instances: dense 1-based ids, objects in order, a ``buildings`` object one id a feature."""
    out: list[Instance] = []
    for n, obj in enumerate(request.scene.objects):
        if isinstance(obj, Buildings):
            out += [Instance(id=len(out) + 1 + f, object_index=n, type=obj.type, feature=f, feature_id=name)
                    for f, name in enumerate(obj.feature_names)]
        else:
            out.append(Instance(id=len(out) + 1, object_index=n, type=obj.type))
    return out


def instance_solids(request: JobRequest) -> list[tuple[Instance, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]]:
    """Each instance with its hull points (N, 3) and its casters' ENU bounds [(low, high)]:
    a building feature's own polygons, one box an other object (its shadow region is made from them)."""
    from shadowgt.scene import object_bounds

    out = []
    by_object: dict[int, list] = {}
    for inst in instance_table(request):
        obj = request.scene.objects[inst.object_index]
        if inst.feature is None:
            out.append((inst, hull_points(obj), [object_bounds(obj)]))
            continue
        if inst.object_index not in by_object:
            by_object[inst.object_index] = obj.feature_footprints()
        polys = by_object[inst.object_index][inst.feature]
        bounds = [(np.append(shell.min(axis=0), obj.base_z_m), np.append(shell.max(axis=0), obj.base_z_m + height))
                  for _, shell, _, height in polys]
        out.append((inst, _footprint_points(obj, polys), bounds))
    return out


INSTANCE_COLUMNS = ["id", "object_index", "type", "feature", "feature_id"]


def instances_csv(request: JobRequest) -> bytes:
    """``instances.csv``: :data:`INSTANCE_COLUMNS`, one row an id; empty cells where a field is None."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(INSTANCE_COLUMNS)
    for inst in instance_table(request):
        w.writerow(["" if getattr(inst, c) is None else getattr(inst, c) for c in INSTANCE_COLUMNS])
    return buf.getvalue().encode()


def encode_id_png(ids: np.ndarray) -> bytes:
    """A (H, W) id array as a 16-bit grey PNG."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(ids.astype(np.uint16))).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def read_id_png(path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im).astype(np.uint16)


def rle(mask: np.ndarray) -> dict:
    """COCO's compressed RLE of a bool mask (pycocotools), with a text ``counts``."""
    from pycocotools import mask as coco_mask

    r = coco_mask.encode(np.asfortranarray(mask.astype(np.uint8)))
    r["counts"] = r["counts"].decode("ascii")
    return r


def frame_annotations(image_id: int, objects: np.ndarray, shadows: np.ndarray, next_id: int) -> tuple[list, list, int]:
    """COCO annotations of one frame: (annotations, associations, next annotation id)."""
    from pycocotools import mask as coco_mask

    anns, assoc = [], []
    for inst in sorted((set(np.unique(objects).tolist()) | set(np.unique(shadows).tolist())) - {0}):
        pair = []
        for cat, ids in ((1, objects), (2, shadows)):
            m = ids == inst
            if not m.any():
                continue
            r = rle(m)
            enc = dict(r, counts=r["counts"].encode("ascii"))
            anns.append({"id": next_id, "image_id": image_id, "category_id": cat, "instance_id": int(inst),
                         "association": 0, "segmentation": r, "area": int(coco_mask.area(enc)),
                         "bbox": [float(x) for x in coco_mask.toBbox(enc)], "iscrowd": 0})
            pair.append(next_id)
            next_id += 1
        if len(pair) == 2:
            x0 = min(anns[-1]["bbox"][0], anns[-2]["bbox"][0])
            y0 = min(anns[-1]["bbox"][1], anns[-2]["bbox"][1])
            x1 = max(a["bbox"][0] + a["bbox"][2] for a in anns[-2:])
            y1 = max(a["bbox"][1] + a["bbox"][3] for a in anns[-2:])
            assoc.append({"id": len(assoc) + 1, "image_id": image_id, "instance_id": int(inst),
                          "object_annotation_id": pair[0], "shadow_annotation_id": pair[1],
                          "bbox": [x0, y0, x1 - x0, y1 - y0]})
    return anns, assoc, next_id


def annotations_json(request: JobRequest, frames: list[tuple[int, str, str]], read_objects, read_shadows) -> bytes:
    """The job's ``annotations.json``; ``frames`` are (index, file name, time_utc) of the done frames."""
    cam = request.camera
    images, annotations, associations = [], [], []
    next_id = 1
    for index, name, time_utc in frames:
        images.append({"id": index + 1, "file_name": name, "width": cam.width_px, "height": cam.height_px,
                       "frame_index": index, "time_utc": time_utc})
        anns, assoc, next_id = frame_annotations(index + 1, read_objects(index), read_shadows(index), next_id)
        by_id = {a["id"]: a for a in anns}
        for a in assoc:
            a["id"] = len(associations) + 1
            # The pair's own annotations name it by this id (unique in the file, not a frame's instance id).
            by_id[a["object_annotation_id"]]["association"] = by_id[a["shadow_annotation_id"]]["association"] = a["id"]
            associations.append(a)
        annotations += anns
    doc = {"info": {"description": "shadowgt instance ground truth (SOBA style: Object and Shadow pairs)",
                    "version": "1.0"},
           "images": images, "annotations": annotations, "categories": CATEGORIES, "associations": associations,
           "instances": [inst.__dict__ for inst in instance_table(request)]}
    return json.dumps(doc).encode()
