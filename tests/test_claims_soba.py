"""Claim: ``output.instances`` writes SOBA-style COCO annotations whose every field says what the masks say
(docs/outputs.md#instances: categories 1 Object and 2 Shadow, one annotation per (frame, instance) with a
pycocotools RLE, ``bbox``, ``area`` and ``association``, the pair's id, and an ``associations`` list).

Every field of every image, annotation and association is checked against the PNGs it names
(``objects/`` and ``shadows/``, decoded independently of the writer), the frame table and the
camera; the file loads with ``pycocotools.coco.COCO``. In process (``shadowgt.render``) and through
the service (real Redis and worker, ``annotations.json`` of the archive and
``annotations/SOBA_train.json`` of ``?layout=soba``).
"""

from __future__ import annotations

import csv
import io
import json
import zipfile
from pathlib import Path

import numpy as np
from PIL import Image
from pycocotools import mask as coco_mask
from pycocotools.coco import COCO

import shadowgt
from tests.conftest import make_request

# A box and two posts whose shadows overlap (the sun is low in the west-north-west); a box floating above
# the view's top whose shadow falls out of view at the lowest suns (an object annotation without a pair);
# and a pole west of the view whose long shadow reaches into it (a shadow annotation without a pair).
OBJECTS = [
    {"type": "box", "center_m": [0.0, 0.0, 0.3], "size_m": [0.6, 0.5, 0.6], "yaw_deg": 20.0},
    {"type": "cylinder", "base_m": [-1.2, 0.1, 0.0], "radius_m": 0.2, "height_m": 2.0},
    {"type": "cylinder", "base_m": [0.9, -0.2, 0.0], "radius_m": 0.12, "height_m": 0.9},
    {"type": "box", "center_m": [-1.0, 1.5, 2.2], "size_m": [0.4, 0.4, 0.2]},
    {"type": "cylinder", "base_m": [-5.5, 1.5, 0.0], "radius_m": 0.15, "height_m": 2.0},
]
CAMERA = {"position_m": [1.5, -5.0, 3.0], "look_at_m": [0.8, 0.0, 0.2], "hfov_deg": 60, "width_px": 80,
          "height_px": 60}
# 18:30, 19:00 and 19:30 local on 23 June 2012 at the paper's site: the sun at 24°, 18° and 11°.
TIME = {"start": "2012-06-23T18:30:00", "end": "2012-06-23T19:30:00", "step_s": 1800}


def soba_request(images: bool) -> dict:
    return make_request(time=TIME, camera=CAMERA, scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": OBJECTS},
                        output={"mask_method": "exact", "images": images, "instances": True})


def bbox_of(mask: np.ndarray) -> list[float]:
    """COCO's ``[x, y, width, height]`` of a mask's pixels, counted here from the mask itself."""
    ys, xs = np.nonzero(mask)
    return [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)]


def decode(segmentation: dict) -> np.ndarray:
    counts = segmentation["counts"]
    rle = dict(segmentation, counts=counts.encode() if isinstance(counts, str) else counts)
    return coco_mask.decode(rle).astype(bool)


def check_annotations(doc: dict, objects: dict[int, np.ndarray], shadows: dict[int, np.ndarray],
                      masks: dict[int, np.ndarray], times_utc: dict[int, str], instance_rows: list[dict]) -> dict:
    """Assert every field of ``doc`` against the id PNGs (``objects``/``shadows``/``masks`` by frame index);
    counts of what was checked."""
    h, w = CAMERA["height_px"], CAMERA["width_px"]
    assert doc["categories"] == [{"id": 1, "name": "Object", "supercategory": "Object"},
                                 {"id": 2, "name": "Shadow", "supercategory": "Shadow"}]
    assert doc["instances"] == instance_rows
    # Images: one a done frame, the frame's own file name, size and time.
    images = {im["id"]: im for im in doc["images"]}
    assert len(images) == len(doc["images"]) == len(objects)
    for im in doc["images"]:
        i = im["frame_index"]
        assert im == {"id": i + 1, "file_name": f"{i:06d}.png", "width": w, "height": h, "frame_index": i,
                      "time_utc": times_utc[i]}
    # Annotations: ids 1…N, one per (image, category, instance) present in the PNGs, nothing else.
    anns = {a["id"]: a for a in doc["annotations"]}
    assert sorted(anns) == list(range(1, len(doc["annotations"]) + 1))
    by_key = {}
    for a in doc["annotations"]:
        assert set(a) == {"id", "image_id", "category_id", "instance_id", "association", "segmentation", "area",
                          "bbox", "iscrowd"}, sorted(a)
        assert a["image_id"] in images and a["category_id"] in (1, 2) and a["iscrowd"] == 0
        key = (a["image_id"], a["category_id"], a["instance_id"])
        assert key not in by_key, f"two annotations for {key}"
        by_key[key] = a
        i = images[a["image_id"]]["frame_index"]
        ids = objects[i] if a["category_id"] == 1 else shadows[i]
        want = ids == a["instance_id"]
        assert want.any() and a["segmentation"]["size"] == [h, w]
        got = decode(a["segmentation"])
        assert np.array_equal(got, want), f"annotation {a['id']}: its RLE is not instance {a['instance_id']}'s pixels"
        assert a["area"] == int(want.sum())
        assert a["bbox"] == bbox_of(want), f"annotation {a['id']}: bbox {a['bbox']}, the mask's is {bbox_of(want)}"
        enc = coco_mask.encode(np.asfortranarray(want.astype(np.uint8)))
        assert a["bbox"] == [float(v) for v in coco_mask.toBbox(enc)]
    for i in objects:
        # The shadow ids' support is exactly the cast-shadow mask.
        assert np.array_equal(shadows[i] > 0, masks[i]), f"frame {i}"
        for cat, ids in ((1, objects[i]), (2, shadows[i])):
            present = set(np.unique(ids).tolist()) - {0}
            assert {k for (im, c, k) in by_key if im == i + 1 and c == cat} == present, (i, cat)
    # Associations: ids 1…M; each pairs an object and a shadow annotation (in that order) of one instance in one
    # image; every instance with both in a frame has exactly one; its bbox is COCO [x, y, w, h] of their union.
    pairs = doc["associations"]
    assert [p["id"] for p in pairs] == list(range(1, len(pairs) + 1))
    paired = set()
    for p in pairs:
        assert set(p) == {"id", "image_id", "instance_id", "object_annotation_id", "shadow_annotation_id", "bbox"}
        obj, sha = anns[p["object_annotation_id"]], anns[p["shadow_annotation_id"]]
        assert obj["category_id"] == 1, f"association {p['id']}: its object_annotation_id names a {obj['category_id']}"
        assert sha["category_id"] == 2, f"association {p['id']}: its shadow_annotation_id names a {sha['category_id']}"
        assert obj["image_id"] == sha["image_id"] == p["image_id"]
        assert obj["instance_id"] == sha["instance_id"] == p["instance_id"]
        union = decode(obj["segmentation"]) | decode(sha["segmentation"])
        assert p["bbox"] == bbox_of(union), f"association {p['id']}: bbox {p['bbox']}, the pair's is {bbox_of(union)}"
        # The annotations name their pair by its id; each is in at most one pair.
        assert obj["association"] == sha["association"] == p["id"]
        assert (p["image_id"], p["instance_id"]) not in paired
        paired.add((p["image_id"], p["instance_id"]))
    both = {(im, k) for (im, c, k) in by_key if c == 1 and (im, 2, k) in by_key}
    assert paired == both
    unpaired = [a for a in doc["annotations"] if (a["image_id"], a["instance_id"]) not in paired]
    assert all(a["association"] == 0 for a in unpaired)
    return {"pairs": len(pairs), "frames_with_pairs": len({p["image_id"] for p in pairs}),
            "unpaired_objects": sum(a["category_id"] == 1 for a in unpaired),
            "unpaired_shadows": sum(a["category_id"] == 2 for a in unpaired)}


def assert_covers_every_case(seen: dict) -> None:
    # Pairs in several frames (an id restarting each frame would pass with one), and both kinds of lone annotation.
    assert seen["frames_with_pairs"] == 3 and seen["pairs"] >= 10, seen
    assert seen["unpaired_objects"] >= 1 and seen["unpaired_shadows"] >= 1, seen


def coco_loads(doc: dict, path: Path) -> COCO:
    """pycocotools' own reader, and its annToMask against the RLE."""
    path.write_text(json.dumps(doc))
    coco = COCO(str(path))
    assert sorted(coco.getCatIds()) == [1, 2] and len(coco.getImgIds()) == len(doc["images"])
    for a in doc["annotations"][:5]:
        assert np.array_equal(coco.annToMask(coco.loadAnns(a["id"])[0]).astype(bool), decode(a["segmentation"]))
    return coco


def read_png(data) -> np.ndarray:
    with Image.open(data) as im:
        return np.asarray(im)


def instance_rows(csv_text: str) -> list[dict]:
    rows = list(csv.DictReader(io.StringIO(csv_text)))
    return [{"id": int(r["id"]), "object_index": int(r["object_index"]), "type": r["type"],
             "feature": None if r["feature"] == "" else int(r["feature"]),
             "feature_id": None if r["feature_id"] == "" else r["feature_id"]} for r in rows]


def test_every_annotation_field_in_process(tmp_path):
    out = tmp_path / "soba"
    result = shadowgt.render(soba_request(images=False), out)
    assert list(result.frames["status"]) == ["done"] * 3
    frames = range(3)
    doc = json.loads((out / "annotations.json").read_text())
    seen = check_annotations(
        doc,
        {i: read_png(out / "objects" / f"{i:06d}.png") for i in frames},
        {i: read_png(out / "shadows" / f"{i:06d}.png") for i in frames},
        {i: read_png(result.mask_path(i)) > 127 for i in frames},
        {i: result.frames.loc[i, "time_utc"] for i in frames},
        instance_rows((out / "instances.csv").read_text()))
    assert_covers_every_case(seen)
    coco_loads(doc, tmp_path / "coco.json")


def test_every_annotation_field_through_the_service(stack, tmp_path):
    from tests.stack import wait_for

    client, worker, _data, _tmp = stack
    job = client.post("/v1/jobs", json=soba_request(images=True))
    assert job.status_code == 202, job.text
    base = job.json()["status_url"]
    worker()
    wait_for(lambda: client.get(base).json()["status"] == "finished", 120, what="the job")
    z = zipfile.ZipFile(io.BytesIO(client.get(f"{base}/archive.zip").content))
    frames = range(3)
    table = {int(r["index"]): r for r in csv.DictReader(io.StringIO(z.read("frames.csv").decode()))}
    objects = {i: read_png(io.BytesIO(z.read(f"objects/{i:06d}.png"))) for i in frames}
    shadows = {i: read_png(io.BytesIO(z.read(f"shadows/{i:06d}.png"))) for i in frames}
    masks = {i: read_png(io.BytesIO(z.read(f"masks/{i:06d}.png"))) > 127 for i in frames}
    args = (objects, shadows, masks, {i: table[i]["time_utc"] for i in frames},
            instance_rows(z.read("instances.csv").decode()))
    doc = json.loads(z.read("annotations.json"))
    assert_covers_every_case(check_annotations(doc, *args))
    # The served id PNGs are the archive's.
    assert np.array_equal(read_png(io.BytesIO(client.get(f"{base}/frames/2/shadows.png").content)), shadows[2])
    soba = zipfile.ZipFile(io.BytesIO(client.get(f"{base}/archive.zip", params={"layout": "soba"}).content))
    soba_doc = json.loads(soba.read("annotations/SOBA_train.json"))
    check_annotations(soba_doc, *args)
    coco = coco_loads(soba_doc, tmp_path / "SOBA_train.json")
    # Each image the file names is in SOBA/, the frame rendered with shadows.
    for im in coco.loadImgs(coco.getImgIds()):
        img = read_png(io.BytesIO(soba.read(f"SOBA/{im['file_name']}")))
        assert img.shape == (im["height"], im["width"], 3)
        assert np.array_equal(img, read_png(io.BytesIO(z.read(f"images/{im['file_name']}"))))
