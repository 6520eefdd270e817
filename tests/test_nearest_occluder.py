"""Instance ids exact for any solid: where shadows overlap, the nearest occluder pixel by pixel.

Three layouts whose instances' convex hulls hold each other (the order of hulls got each wrong on
some pixels), rendered with real POV-Ray and compared with the
analytic nearest-occluder ray cast of tests.analytic (numpy, every solid as the boxes it is made of).
"""

from __future__ import annotations

import numpy as np
import pytest

from shadowgt.instances import read_id_png
from shadowgt.request import JobRequest
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.plan import FramePlan
from shadowgt.store import FrameStore
from shadowgt.truth.instances import instance_path
from tests.analytic import reference_instances, reference_masks
from tests.conftest import make_request

MORNING = [(110.0, 25.0), (125.0, 35.0)]
AGREEMENT = 0.9999


def _box(lo, hi) -> dict:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return {"type": "box", "center_m": ((lo + hi) / 2).tolist(), "size_m": (hi - lo).tolist()}


def _box_triangles(boxes: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (axis-aligned) as one triangle mesh: 8 vertices and 12 triangles a box."""
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    verts, faces = [], []
    for b in boxes:
        c, h = np.asarray(b["center_m"]), np.asarray(b["size_m"]) / 2
        base = 8 * len(verts)
        verts.append(np.array([[c[0] + sx * h[0], c[1] + sy * h[1], c[2] + sz * h[2]]
                               for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]))
        for a, b1, c1, d in quads:
            faces += [[base + a, base + b1, base + c1], [base + a, base + c1, base + d]]
    return np.vstack(verts), np.asarray(faces, np.int32)


def _render(tmp_path, camera: dict, objects: list[dict], meshes: dict[int, list[dict]] | None = None) -> FrameStore:
    request = JobRequest.model_validate(make_request(
        camera=camera, scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": objects},
        output={"mask_method": "exact", "images": False, "instances": True}))
    for k, boxes in (meshes or {}).items():
        request.scene.objects[k].attach_geometry(*_box_triangles(boxes))
    store = FrameStore(tmp_path)
    results = FrameRenderer(request, FramePlan.for_known_suns(MORNING), store).render(range(len(MORNING)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    return store


def _check(store: FrameStore, camera: dict, solids: list[dict], ids: list[int]) -> None:
    """Ids agree with the analytic nearest occluder on ≥ AGREEMENT of the pixels both call shadow, and the
    shadows overlap: many pixels are blocked by both instances."""
    overlapping = 0
    for i, sun in enumerate(MORNING):
        shadows = read_id_png(instance_path(store, "shadows", i))
        _, ref = reference_instances(camera, solids, *sun, ids=ids)
        both = (shadows > 0) & (ref > 0)
        agree = float((shadows[both] == ref[both]).mean())
        assert both.sum() > 500 and agree >= AGREEMENT, (sun, agree, int((shadows[both] != ref[both]).sum()))
        alone = [reference_masks(camera, [s for s, j in zip(solids, ids) if j == k], *sun)[0] for k in (1, 2)]
        overlap = alone[0] & alone[1] & (ref > 0)
        overlapping += int(overlap.sum())
    assert overlapping > 100, f"only {overlapping} pixels are blocked by both instances"


L_FOOTPRINT = [[0.0, 0.0], [10.0, 0.0], [10.0, 4.0], [4.0, 4.0], [4.0, 10.0], [0.0, 10.0]]
L_CAMERA = {"position_m": [22.0, 22.0, 26.0], "look_at_m": [4.0, 4.0, 0.0], "hfov_deg": 70, "width_px": 160,
            "height_px": 120}


def test_a_box_in_an_l_shaped_buildings_notch(tmp_path):
    box = _box([5.5, 5.5, 0.0], [8.5, 8.5, 5.0])
    store = _render(tmp_path, L_CAMERA, [{"type": "prism", "footprint_m": L_FOOTPRINT, "height_m": 12.0}, box])
    l_boxes = [_box([0, 0, 0], [10, 4, 12]), _box([0, 4, 0], [4, 10, 12])]
    _check(store, L_CAMERA, [*l_boxes, box], [1, 1, 2])


def test_a_building_standing_in_a_courtyard(tmp_path):
    from tests.test_buildings import COURT, FOUR_BOXES, HEIGHT, SHELL, ring

    inner = [[-1.5, -1.5], [1.5, -1.5], [1.5, 1.5], [-1.5, 1.5]]
    geojson = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"height": HEIGHT},
         "geometry": {"type": "Polygon", "coordinates": [ring(SHELL), ring(COURT)]}},
        {"type": "Feature", "properties": {"height": 4.0}, "geometry": {"type": "Polygon", "coordinates": [ring(inner)]}},
    ]}
    camera = {"position_m": [-14.0, -20.0, 24.0], "look_at_m": [0.0, 0.0, 0.0], "hfov_deg": 60, "width_px": 160,
              "height_px": 120}
    store = _render(tmp_path, camera, [{"type": "buildings", "geojson": geojson}])
    _check(store, camera, [*FOUR_BOXES, _box([-1.5, -1.5, 0.0], [1.5, 1.5, 4.0])], [1, 1, 1, 1, 2])


# Two links of a chain: an upright arch, and a flat ring at mid-height through the arch, round its west leg.
ARCH = [_box([0, -0.5, 0], [1, 0.5, 8]), _box([5, -0.5, 0], [6, 0.5, 8]), _box([1, -0.5, 7], [5, 0.5, 8])]
RING = [_box([2.5, -4, 3], [3.5, 4, 4]), _box([-3, -4, 3], [-2, 4, 4]), _box([-2, -4, 3], [2.5, -3, 4]),
        _box([-2, 3, 3], [2.5, 4, 4])]


def test_two_interlocked_meshes(tmp_path):
    mesh = {"type": "mesh", "asset": "0" * 64, "position_m": [0.0, 0.0, 0.0]}
    camera = {"position_m": [-16.0, -18.0, 20.0], "look_at_m": [0.0, 0.0, 2.0], "hfov_deg": 60, "width_px": 160,
              "height_px": 120}
    store = _render(tmp_path, camera, [mesh, dict(mesh)], meshes={0: ARCH, 1: RING})
    _check(store, camera, [*ARCH, *RING], [1] * len(ARCH) + [2] * len(RING))


def test_the_fallback_hull_of_a_building_feature_is_its_own():
    """Where no ray decides (an edge tie), features are ordered by their own hulls, not the whole object's."""
    from shadowgt.instances import instance_solids
    from tests.test_instances import L_TOWER_M, POST_M, _buildings_scene

    request = JobRequest.model_validate(make_request(scene={"objects": _buildings_scene()[0]}))
    solids = instance_solids(request)
    for (inst, hull, _), (footprint, height) in zip(solids, ((L_TOWER_M, 2.0), (POST_M, 0.9))):
        xy = np.asarray(footprint)
        assert inst.feature is not None
        assert np.allclose(hull[:, :2].min(axis=0), xy.min(axis=0)) and np.allclose(hull[:, :2].max(axis=0), xy.max(axis=0))
        assert np.isclose(hull[:, 2].max(), height)
