"""Which object casts each shadow: ids against an analytic nearest-occluder reference (real POV-Ray)."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from PIL import Image
from pycocotools import mask as coco_mask

from shadowgt.instances import read_id_png
from shadowgt.models import JobRequest
from shadowgt.pipeline import FrameRenderer, FrameStatus, instance_path, write_instance_files
from shadowgt.plan import FramePlan
from shadowgt.store import FileKind, FrameStore
from tests.analytic import boundary_band, iou, reference_instances, reference_masks
from tests.conftest import make_request

# Three solids in a row towards the west: a low sun there casts the tall tower's shadow over the
# box and the short post, and theirs over the ground, so shadows overlap and occlude each other.
OBJECTS = [
    {"type": "box", "center_m": [0.0, 0.0, 0.3], "size_m": [0.6, 0.5, 0.6], "yaw_deg": 20.0, "color": [0.8, 0.3, 0.3]},
    {"type": "cylinder", "base_m": [-1.2, 0.1, 0.0], "radius_m": 0.2, "height_m": 2.0, "color": [0.3, 0.8, 0.3]},
    {"type": "cylinder", "base_m": [0.9, -0.2, 0.0], "radius_m": 0.12, "height_m": 0.9, "color": [0.3, 0.3, 0.8]},
]
CAMERA = {"position_m": [1.5, -5.0, 3.0], "look_at_m": [0.8, 0.0, 0.2], "hfov_deg": 60, "width_px": 160,
          "height_px": 120}
SUNS = [(265.0, 18.0), (280.0, 30.0), (250.0, 12.0)]


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("instances")
    request = JobRequest.model_validate(make_request(
        camera=CAMERA, scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": OBJECTS},
        output={"mask_method": "exact", "images": False, "instances": True}))
    plan = FramePlan.for_known_suns(SUNS)
    store = FrameStore(out)
    results = FrameRenderer(request, plan, store).render(range(len(SUNS)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    write_instance_files(store, request, plan, [r.index for r in results])
    return store


def test_shadow_ids_are_the_nearest_occluder(rendered):
    overlapping = 0
    for i, sun in enumerate(SUNS):
        shadows = read_id_png(instance_path(rendered, "shadows", i))
        mask = np.asarray(Image.open(rendered.frame_path(FileKind.mask, i))) > 127
        assert ((shadows > 0) == mask).all(), "the shadow ids' support is exactly the cast-shadow mask"
        _, ref = reference_instances(CAMERA, OBJECTS, *sun)
        for k in range(1, len(OBJECTS) + 1):
            assert (ref == k).sum() > 20, f"sun {sun}: object {k} casts no visible shadow in this view"
            score = iou(shadows == k, ref == k)
            band = boundary_band(ref == k, width=1)
            wrong = ((shadows == k) != (ref == k)) & ~band
            assert score >= 0.99 and wrong.sum() <= 3, (sun, k, score, int(wrong.sum()))
        overlapping += int(((ref > 0) & (ref != shadows)).sum() <= 10)
    assert overlapping == len(SUNS)


def test_shadow_ids_need_the_order_where_shadows_overlap(rendered):
    """Some pixels are blocked by two objects: the nearer one's id is there, not the other's."""
    multi = 0
    for i, sun in enumerate(SUNS):
        shadows = read_id_png(instance_path(rendered, "shadows", i))
        _, ref = reference_instances(CAMERA, OBJECTS, *sun)
        # Pixels that another object, further along the ray, also shadows.
        also = np.zeros(ref.shape, bool)
        for k in range(1, len(OBJECTS) + 1):
            alone, _ = reference_masks(CAMERA, [OBJECTS[k - 1]], *sun)
            also |= alone & (ref > 0) & (ref != k)
        multi += int(also.sum())
        inner = also & ~boundary_band(ref > 0, *(ref == k for k in range(1, 4)), width=1)
        assert (shadows[inner] == ref[inner]).all(), f"sun {sun}: {int((shadows[inner] != ref[inner]).sum())} wrong"
    assert multi > 60, f"only {multi} pixels are blocked by more than one object: the test needs overlapping shadows"


def test_object_ids_are_the_visible_object(rendered):
    seen_ref, _ = reference_instances(CAMERA, OBJECTS, *SUNS[0])
    for i in range(len(SUNS)):
        objects = read_id_png(instance_path(rendered, "objects", i))
        for k in range(1, len(OBJECTS) + 1):
            wrong = ((objects == k) != (seen_ref == k)) & ~boundary_band(seen_ref == k, width=1)
            assert iou(objects == k, seen_ref == k) >= 0.99 and wrong.sum() <= 3


def test_annotations_decode_to_exactly_the_pngs(rendered):
    doc = json.loads((rendered.root / "annotations.json").read_text())
    assert [c["name"] for c in doc["categories"]] == ["Object", "Shadow"]
    assert [im["file_name"] for im in doc["images"]] == [f"{i:06d}.png" for i in range(len(SUNS))]
    by_image = {}
    for a in doc["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    for im in doc["images"]:
        i = im["frame_index"]
        objects = read_id_png(instance_path(rendered, "objects", i))
        shadows = read_id_png(instance_path(rendered, "shadows", i))
        anns = by_image[im["id"]]
        for a in anns:
            ids = objects if a["category_id"] == 1 else shadows
            rle = dict(a["segmentation"], counts=a["segmentation"]["counts"].encode())
            decoded = coco_mask.decode(rle).astype(bool)
            assert (decoded == (ids == a["instance_id"])).all()
            assert a["area"] == int(decoded.sum())
            ys, xs = np.nonzero(decoded)
            assert a["bbox"] == [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1),
                                 float(ys.max() - ys.min() + 1)]
        # Every instance with both an object and a shadow annotation is one association pair.
        pairs = [p for p in doc["associations"] if p["image_id"] == im["id"]]
        both = {a["instance_id"] for a in anns if a["category_id"] == 1} & {a["instance_id"] for a in anns if a["category_id"] == 2}
        assert {p["instance_id"] for p in pairs} == both and len(both) == 3
    csv = (rendered.root / "instances.csv").read_text().splitlines()
    assert csv == ["id,object_index,type,feature", "1,0,box,", "2,1,cylinder,", "3,2,cylinder,"]


def test_instances_need_the_exact_method():
    with pytest.raises(ValueError, match="instances"):
        JobRequest.model_validate(make_request(output={"mask_method": "difference", "instances": True}))


def test_instances_through_the_service(stack):
    """A job with output.instances: the id PNGs served, annotations.json, and the SOBA archive layout."""
    from tests.stack import wait_for

    client, worker, _data, _tmp = stack
    req = make_request(time={"start": "2012-06-23T17:00:00", "end": "2012-06-23T17:10:00", "step_s": 600},
                       camera={**CAMERA, "width_px": 80, "height_px": 60},
                       scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": OBJECTS},
                       output={"mask_method": "exact", "images": True, "instances": True})
    job = client.post("/v1/jobs", json=req).json()
    worker()
    wait_for(lambda: client.get(job["status_url"]).json()["status"] == "finished", 120, what="the job")
    base = job["status_url"]
    mask = np.asarray(Image.open(io.BytesIO(client.get(f"{base}/frames/1/mask.png").content))) > 127
    shadows = np.asarray(Image.open(io.BytesIO(client.get(f"{base}/frames/1/shadows.png").content)))
    objects = np.asarray(Image.open(io.BytesIO(client.get(f"{base}/frames/1/objects.png").content)))
    assert shadows.dtype == np.uint16 or shadows.max() <= 3
    assert ((shadows > 0) == mask).all() and set(np.unique(objects).tolist()) == {0, 1, 2, 3}
    z = zipfile.ZipFile(io.BytesIO(client.get(f"{base}/archive.zip").content))
    names = set(z.namelist())
    assert {"objects/000000.png", "shadows/000001.png", "annotations.json", "instances.csv"} <= names
    doc = json.loads(z.read("annotations.json"))
    assert len(doc["images"]) == 2 and {a["category_id"] for a in doc["annotations"]} == {1, 2}
    soba = zipfile.ZipFile(io.BytesIO(client.get(f"{base}/archive.zip", params={"layout": "soba"}).content))
    assert {"SOBA/000000.png", "SOBA/000001.png", "annotations/SOBA_train.json"} <= set(soba.namelist())
    assert not any(n.startswith("masks/") for n in soba.namelist())
    plain = client.post("/v1/jobs", json=make_request(time=req["time"], camera=req["camera"])).json()
    wait_for(lambda: client.get(plain["status_url"]).json()["status"] == "finished", 120, what="the plain job")
    r = client.get(f"{plain['status_url']}/archive.zip", params={"layout": "soba"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "layout"]
    assert client.get(f"{plain['status_url']}/frames/0/shadows.png").status_code == 404


def test_the_python_api_writes_the_instance_files(tmp_path):
    import shadowgt

    req = make_request(time={"start": "2012-06-23T17:00:00", "end": "2012-06-23T17:00:00", "step_s": 60},
                       camera={**CAMERA, "width_px": 48, "height_px": 36},
                       scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": OBJECTS},
                       output={"mask_method": "exact", "images": False, "instances": True})
    shadowgt.render(req, tmp_path)
    doc = json.loads((tmp_path / "annotations.json").read_text())
    assert len(doc["images"]) == 1 and doc["annotations"]
    assert (tmp_path / "instances.csv").is_file() and (tmp_path / "objects" / "000000.png").is_file()


def test_instances_of_a_real_scene_mesh_buildings_and_terrain(tmp_path):
    """The campus example (GeoJSON buildings, a mesh, terrain) with instances: every id an object of it."""
    from pathlib import Path

    import shadowgt

    src = Path(__file__).resolve().parents[1] / "examples" / "campus.json"
    req = json.loads(src.read_text())
    req["time"] = {"start": req["time"]["start"], "end": req["time"]["start"], "step_s": 60}
    req["camera"].update(width_px=96, height_px=72)
    req["output"] = {"mask_method": "exact", "images": False, "instances": True}
    path = tmp_path / "campus.json"
    path.write_text(json.dumps(req))
    for extra in src.parent.glob("campus*.obj"):
        (tmp_path / extra.name).write_bytes(extra.read_bytes())
    result = shadowgt.render(path, tmp_path / "out")
    assert result.failed.empty, result.failed
    shadows = read_id_png(tmp_path / "out" / "shadows" / "000000.png")
    objects = read_id_png(tmp_path / "out" / "objects" / "000000.png")
    mask = np.asarray(Image.open(result.mask_path(0))) > 127
    n = len(req["scene"]["objects"])
    assert ((shadows > 0) == mask).all() and mask.any()
    assert set(np.unique(shadows).tolist()) - {0} <= set(range(1, n + 1))
    assert set(np.unique(objects).tolist()) - {0} <= set(range(1, n + 1)) and objects.max() > 0
