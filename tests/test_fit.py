"""The fit recovers known perturbations (issue 22): labels rendered from a perturbed copy of a small scene
(96 × 72, four frames an hour apart), the fit started from the nominal one.

Tolerances, for clean labels at 96 × 72 (0.78° a pixel across): yaw, pitch and hfov 0.1° (an eighth
of a pixel), the camera's and an object's position 2 cm, an object's height and a buildings height
scale 1 %, an object's yaw 1°, the clock 20 s (the shadows' tips move about a pixel a minute here);
several parameters together: twice those.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

import shadowgt
from shadowgt.errors import FitError
from tests.fit_scene import SCENE, labels_of, polygons_of, render_at

pytestmark = pytest.mark.timeout(300)

ONE_AT_A_TIME = [
    # path, bounds, true value, tolerance
    ("camera.rotation_deg.yaw", [8.0, 16.0], 13.37, 0.1),
    ("camera.rotation_deg.pitch", [-44.0, -36.0], -41.23, 0.1),
    ("camera.position_m[0]", [-2.0, 0.0], -0.63, 0.02),
    ("camera.hfov_deg", [70.0, 80.0], 76.4, 0.1),
    ("scene.objects[0].height_m", [7.5, 10.5], 9.65, 0.01 * 9.65),
    ("scene.objects[3].center_m[0]", [-5.0, -3.0], -4.37, 0.02),
    ("scene.objects[3].yaw_deg", [0.0, 30.0], 23.0, 1.0),
    ("time.clock_offset_s", [-600.0, 600.0], 137.0, 20.0),
]


def fitted_value(result, path: str) -> float:
    return next(p["fitted"] for p in result.parameters if p["name"] == path)


@pytest.mark.parametrize("path,bounds,true,tol", ONE_AT_A_TIME, ids=[p for p, *_ in ONE_AT_A_TIME])
def test_one_parameter_is_recovered(path, bounds, true, tol):
    labels = labels_of(SCENE, render_at(SCENE, {path: true}))
    result = shadowgt.fit(SCENE, labels, free={path: bounds})
    assert result.search["method"] == "exact-1d"
    assert abs(fitted_value(result, path) - true) <= tol, (path, fitted_value(result, path), true)
    p = result.parameters[0]
    assert p["identifiable"] and p["uncertainty"] is not None and p["uncertainty"] > 0 and not p["at_bound"]
    before, after = (result.overall["fitted"][k]["iou"] for k in ("before", "after"))
    assert after >= 0.97 and after > before


def buildings_scene() -> dict:
    """The scene with its first building as a map's ``buildings`` (a GeoJSON feature, 9 m) instead of a prism."""
    import math

    d = copy.deepcopy(SCENE)
    ring = [[-12, 8], [-4, 8], [-4, 16], [-12, 16], [-12, 8]]
    lat0, lon0 = d["location"]["latitude_deg"], d["location"]["longitude_deg"]
    # Metres to degrees near the origin (the footprint lands within millimetres of the prism's).
    r = 6_378_137.0
    lonlat = [[lon0 + math.degrees(e / (r * math.cos(math.radians(lat0)))), lat0 + math.degrees(n / r)]
              for e, n in ring]
    feature = {"type": "Feature", "properties": {"height": 9.0},
               "geometry": {"type": "Polygon", "coordinates": [lonlat]}}
    d["scene"]["objects"][0] = {"type": "buildings", "geojson": {"type": "FeatureCollection", "features": [feature]}}
    return d


def test_a_buildings_height_scale_is_recovered():
    d = buildings_scene()
    labels = labels_of(d, render_at(d, {"scene.objects[0].height_scale": 1.07}))
    result = shadowgt.fit(d, labels, free={"scene.objects[0].height_scale": [0.8, 1.2]})
    assert abs(fitted_value(result, "scene.objects[0].height_scale") - 1.07) <= 0.01
    feature = result.request.scene.objects[0].geojson["features"][0]
    assert abs(feature["properties"]["height"] - 9.0 * 1.07) <= 0.09


def test_several_parameters_together_are_recovered():
    truth = {"camera.rotation_deg.yaw": 13.2, "camera.rotation_deg.pitch": -40.7,
             "time.clock_offset_s": 90.0, "scene.objects[0].height_m": 9.6}
    free = {"camera.rotation_deg.yaw": [9.0, 15.0], "camera.rotation_deg.pitch": [-43.0, -37.0],
            "time.clock_offset_s": [-300.0, 300.0], "scene.objects[0].height_m": [8.0, 10.0]}
    tol = {"camera.rotation_deg.yaw": 0.2, "camera.rotation_deg.pitch": 0.2, "time.clock_offset_s": 40.0,
           "scene.objects[0].height_m": 0.02 * 9.6}
    labels = labels_of(SCENE, render_at(SCENE, truth))
    result = shadowgt.fit(SCENE, labels, free=free, max_renders=900)
    assert result.search["method"] == "cmaes"
    for path, v in truth.items():
        assert abs(fitted_value(result, path) - v) <= tol[path], (path, fitted_value(result, path), v)
    assert result.overall["fitted"]["after"]["iou"] >= 0.95


def test_an_object_whose_shadow_is_in_no_label_is_not_identifiable():
    d = copy.deepcopy(SCENE)
    # Far behind the camera: its shadow is in no frame of the camera, so its height moves no labelled pixel.
    d["scene"]["objects"].append({"type": "cylinder", "base_m": [0, -40, 0], "radius_m": 0.5, "height_m": 3.0})
    labels = labels_of(d, render_at(d, {"camera.rotation_deg.yaw": 13.37}))
    free = {"camera.rotation_deg.yaw": [8.0, 16.0], "scene.objects[4].height_m": [2.0, 4.0]}
    result = shadowgt.fit(d, labels, free=free)
    flat = next(p for p in result.parameters if p["name"] == "scene.objects[4].height_m")
    assert flat["identifiable"] is False and flat["uncertainty"] is None and flat["fitted"] == 3.0
    assert any(w["loc"] == ["free", "scene.objects[4].height_m"] and "not identifiable" in w["msg"]
               for w in result.warnings), result.warnings
    assert abs(fitted_value(result, "camera.rotation_deg.yaw") - 13.37) <= 0.1
    with pytest.raises(FitError) as e:
        shadowgt.fit(d, labels, free={"scene.objects[4].height_m": [2.0, 4.0]})
    assert e.value.loc == ("free",)


def test_png_coco_and_labelme_labels_give_the_same_fit(tmp_path):
    from shadowgt.fit.labels import encode_label_png, rasterize_coco

    masks = render_at(SCENE, {"time.clock_offset_s": 137.0})
    polys = [polygons_of(m) for m in masks]
    drawn = [rasterize_coco(p, 96, 72, ("x",)) for p in polys]
    # Holes (a pole's shadow across a building's) are not traced: the drawn labels hold them filled.
    assert all((a | m).sum() - (a & m).sum() <= 0.02 * m.sum() for a, m in zip(drawn, masks))
    times = [lab["time"] for lab in labels_of(SCENE, masks)]
    as_png = [{"time": t, "mask": encode_label_png(m)} for t, m in zip(times, drawn)]
    as_coco = [{"time": t, "polygons": p} for t, p in zip(times, polys)]
    as_labelme = [{"time": t, "labelme": {"imageWidth": 96, "imageHeight": 72, "shapes": [
        {"label": "shadow", "shape_type": "polygon", "points": np.reshape(q, (-1, 2)).tolist()} for q in p]}}
        for t, p in zip(times, polys)]
    free = {"time.clock_offset_s": [-600.0, 600.0]}
    results = [shadowgt.fit(SCENE, labels, free=free) for labels in (as_png, as_coco, as_labelme)]
    fits = [json.dumps(r.as_dict()["parameters"]) for r in results]
    assert fits[0] == fits[1] == fits[2]
    assert abs(results[0].parameters[0]["fitted"] - 137.0) <= 40.0


def test_the_fitted_request_renders_the_labels_back_at_the_reported_iou(tmp_path):
    from shadowgt.evaluation import confusion, scores
    from shadowgt.mask import read_mask_png

    masks = render_at(SCENE, {"camera.rotation_deg.yaw": 13.37, "time.clock_offset_s": 61.0})
    labels = [{"footage_frame": k, "mask": m} for k, m in enumerate(masks)]
    free = {"camera.rotation_deg.yaw": [8.0, 16.0], "time.clock_offset_s": [-300.0, 300.0]}
    result = shadowgt.fit(SCENE, labels, free=free, holdout=[1], max_renders=500)
    rendered = shadowgt.render(result.request.model_dump(mode="json"), tmp_path / "again")
    assert len(rendered.frames) == len(labels)
    for k, lab in enumerate(labels):
        again = read_mask_png(rendered.mask_path(k))
        s = scores(confusion(lab["mask"], again))
        assert s["iou"] == pytest.approx(result.frames[k]["after"]["iou"], abs=1e-12), k
        assert result.frames[k]["holdout"] is (k == 1)
    assert result.overall["holdout"]["after"]["iou"] >= 0.95
