"""A fit's inputs (issue 22): labels as PNG, COCO (polygons, RLE) and LabelMe, folders of labels, free
parameters by path; each bad input refused before any render, naming its field."""

from __future__ import annotations

import copy
import io
import json

import numpy as np
import pytest
from PIL import Image

import shadowgt
from shadowgt.errors import FitError
from shadowgt.fit.labels import (encode_label_png, folder_label_specs, label_from_spec, labelme_polygons,
                                 rasterize_coco, stem_instant)
from shadowgt.fit.parameters import ParameterSpace, buildings_with_height_scale, parse_path
from shadowgt.request import EXAMPLE_REQUEST, JobRequest
from tests.fit_scene import H, SCENE, W

pytestmark = pytest.mark.timeout(60)

T0 = "2012-06-23T16:00:00"


def square(r0=20, r1=30, c0=40, c1=60) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[r0:r1, c0:c1] = True
    return m


def refused(labels=None, free=None, **kw) -> FitError:
    labels = [{"time": T0, "mask": square()}] if labels is None else labels
    free = {"camera.rotation_deg.yaw": [8.0, 16.0]} if free is None else free
    with pytest.raises(FitError) as e:
        shadowgt.fit(SCENE, labels, free=free, **kw)
    return e.value


def png(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def test_a_label_of_the_wrong_size_names_its_mask():
    e = refused([{"time": T0, "mask": square()}, {"time": T0, "mask": png(np.zeros((H, W + 1), np.uint8))}])
    assert e.loc == ("labels", 1, "mask") and f"{W}×{H}" in e.msg


def test_a_label_that_is_not_binary_names_its_mask():
    grey = np.where(square(), 255, 0).astype(np.uint8)
    grey[0, 0] = 128
    e = refused([{"time": T0, "mask": png(grey)}])
    assert e.loc == ("labels", 0, "mask") and "not binary" in e.msg


def test_labels_with_no_shadow_are_refused():
    e = refused([{"time": T0, "mask": np.zeros((H, W), bool)}])
    assert e.loc == ("labels",) and "no label shows any cast shadow" in e.msg
    # Shadow only under an ignore mask, or only in held-out labels, is no shadow to fit either.
    e = refused([{"time": T0, "mask": square(), "ignore": square()}])
    assert e.loc == ("labels",)
    e = refused([{"time": T0, "mask": square()}, {"time": T0, "mask": np.zeros((H, W), bool)}], holdout=[0])
    assert e.loc == ("labels",)


def test_a_label_when_the_sun_is_down_names_its_time():
    e = refused([{"time": T0, "mask": square()}, {"time": "2012-06-23T22:30:00", "mask": square()}])
    assert e.loc == ("labels", 1, "time") and "below the horizon" in e.msg


def test_a_footage_frame_the_request_does_not_plan_names_it():
    e = refused([{"footage_frame": 4, "mask": square()}])
    assert e.loc == ("labels", 0, "footage_frame") and "plans 4 frames" in e.msg


@pytest.mark.parametrize("path,bounds,words", [
    ("scene.objects[9].height_m", [1, 2], "no such field"),
    ("camera.intrinsics.fx_px", [100, 200], "no such field"),
    ("camera.position_m", [0, 1], "not a number"),
    ("scene.objects[0].heigth_m", [1, 2], "no such field"),
    ("camera..hfov_deg", [70, 80], "not a field path"),
    ("scene.objects[2].height_scale", [0.5, 2], "buildings"),
    ("camera.rotation_deg.yaw", [20, 30], "exclude the request's value 12"),
    ("camera.rotation_deg.yaw", [16, 8], "low < high"),
    ("camera.position_m[2]", [-1, 20], "not valid"),
])
def test_a_bad_free_parameter_names_it(path, bounds, words):
    e = refused(free={path: bounds})
    assert e.loc[:2] == ("free", path) or e.loc == ("free", path), e.loc
    assert words in e.msg, e.msg


def test_holdout_and_max_renders_are_checked():
    labels = [{"time": T0, "mask": square()}, {"time": "2012-06-23T17:00:00", "mask": square()}]
    assert refused(labels, holdout=[0, 1]).loc == ("holdout",)
    assert refused(labels, holdout=[2]).loc == ("holdout", 0)
    e = refused(labels, max_renders=10**6)
    assert e.loc == ("max_renders",) and "SHADOWGT_MAX_FIT_RENDERS" in e.msg
    e = refused(labels, max_renders=5)
    assert e.loc == ("max_renders",) and "needs at least" in e.msg


def test_coco_polygons_and_rle_rasterise_alike():
    from pycocotools import mask as mask_utils

    m = rasterize_coco([[40, 20, 60, 20, 60, 30, 40, 30]], W, H, ("p",))
    assert np.array_equal(m, square())  # a pixel is in when its centre is
    rle = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
    text = {"size": [H, W], "counts": rle["counts"].decode()}
    assert np.array_equal(rasterize_coco(text, W, H, ("p",)), m)
    flat = m.ravel(order="F").astype(int)
    runs, cur, n = [], 0, 0
    for v in flat:
        if v != cur:
            runs.append(n)
            cur, n = v, 0
        n += 1
    runs.append(n)
    assert np.array_equal(rasterize_coco({"size": [H, W], "counts": runs}, W, H, ("p",)), m)
    with pytest.raises(FitError) as e:
        rasterize_coco({"size": [H + 1, W], "counts": runs}, W, H, ("labels", 0, "polygons"))
    assert e.value.loc == ("labels", 0, "polygons", "size")
    with pytest.raises(FitError) as e:
        rasterize_coco([[1, 2, 3]], W, H, ("labels", 0, "polygons"))
    assert e.value.loc == ("labels", 0, "polygons", 0)


def test_labelme_shapes_are_shadow_or_ignored():
    doc = {"imageWidth": W, "imageHeight": H, "shapes": [
        {"label": "shadow", "shape_type": "polygon", "points": [[40, 20], [60, 20], [60, 30], [40, 30]]},
        {"label": "Ignore", "shape_type": "rectangle", "points": [[0, 0], [10, 10]]},
        {"label": "shadow", "shape_type": "circle", "points": [[80, 50], [84, 50]]}]}
    lab = label_from_spec({"time": T0, "labelme": doc}, W, H, ("labels", 0))
    assert lab.mask[25, 50] and lab.mask[50, 80] and not lab.mask[50, 86] and not lab.mask[5, 5]
    assert lab.ignore[5, 5] and not lab.ignore[25, 50]
    assert abs(int(lab.mask[40:60, 70:90].sum()) - round(np.pi * 16)) <= 6
    bad = copy.deepcopy(doc)
    bad["shapes"][1]["label"] = "person"
    with pytest.raises(FitError) as e:
        labelme_polygons(bad, W, H, ("labels", 3, "labelme"))
    assert e.value.loc == ("labels", 3, "labelme", "shapes", 1, "label")
    with pytest.raises(FitError) as e:
        labelme_polygons({**doc, "imageWidth": W * 2}, W, H, ("labels", 3, "labelme"))
    assert e.value.loc == ("labels", 3, "labelme", "imageWidth")


def test_a_folder_of_labels_is_read_by_instant(tmp_path):
    assert stem_instant("000123") == {"footage_frame": 123}
    assert stem_instant("2012-06-23T15-00-00-05-00") == {"time": "2012-06-23T15:00:00-05:00"}
    assert stem_instant("2012-06-23T15:00:00") == {"time": "2012-06-23T15:00:00"}
    assert stem_instant("2012-06-23T20:00:00Z") == {"time": "2012-06-23T20:00:00Z"}
    assert stem_instant("frame one") is None
    (tmp_path / "2012-06-23T16-00-00.png").write_bytes(encode_label_png(square()))
    (tmp_path / "2012-06-23T16-00-00.ignore.png").write_bytes(encode_label_png(square(0, 5, 0, 5)))
    (tmp_path / "000002.json").write_text(json.dumps({"shapes": [
        {"label": "shadow", "points": [[1, 1], [9, 1], [9, 9]]}]}))
    specs, source = folder_label_specs(tmp_path)
    assert [s.get("time") or s.get("footage_frame") for s in specs] == [2, "2012-06-23T16:00:00"]
    labels = [label_from_spec(s, W, H, ("labels", k), source=source) for k, s in enumerate(specs)]
    assert labels[1].ignore[2, 2] and labels[1].mask.sum() == square().sum() and labels[0].mask.sum() > 0
    (tmp_path / "notes.png").write_bytes(b"")
    with pytest.raises(FitError) as e:
        folder_label_specs(tmp_path)
    assert e.value.loc == ("labels", "notes.png")


def test_paths_and_the_request_at_given_values():
    assert parse_path("scene.objects[3].position_m[1]") == ("scene", "objects", 3, "position_m", 1)
    req = JobRequest.model_validate(EXAMPLE_REQUEST)  # looks by look_at_m
    space = ParameterSpace(req, {"camera.rotation_deg.yaw": [-40.0, -30.0], "time.clock_offset_s": [-60, 60]})
    assert space.converted_from == "look_at_m"
    assert space.nominal[0] == pytest.approx(-33.690067525979785)
    from shadowgt.camera import camera_frame

    a, b = camera_frame(req.camera), camera_frame(space.request_at(space.nominal).camera)
    assert np.allclose(a.forward, b.forward, atol=1e-12) and np.allclose(a.up, b.up, atol=1e-12)
    fitted = space.fitted_request([-33.0, 30.0])
    assert fitted.camera.look_at_m is None and fitted.camera.rotation_deg.yaw == -33.0
    assert fitted.time.clock_offset_s == 30.0 and fitted.time.start == req.time.start
    assert (fitted.start_utc - req.start_utc).total_seconds() == 30.0
    b = buildings_with_height_scale({"type": "buildings", "height_property": "h", "default_height_m": 5.0,
                                     "geojson": {"type": "FeatureCollection", "features": [
                                         {"type": "Feature", "properties": {"h": "12 m"}},
                                         {"type": "Feature", "properties": None}]}}, 1.5)
    assert b["default_height_m"] == 7.5
    assert [f["properties"]["h"] for f in b["geojson"]["features"]] == [18.0, 7.5]
