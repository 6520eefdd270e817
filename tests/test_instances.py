"""Which object casts each shadow: ids against an analytic nearest-occluder reference (real POV-Ray)."""

from __future__ import annotations

import io
import json
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from pycocotools import mask as coco_mask

from shadowgt.instances import instance_solids, read_id_png
from shadowgt.povray import PovrayRunner
from shadowgt.request import JobRequest
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.truth.instances import instance_path, write_instance_files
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


@dataclass
class RecordingRunner(PovrayRunner):
    """The real POV-Ray, recording the traced region and the casting instances of each caster process
    (passes 11, 13 and 15: only some instances cast shadows), and the rays of each nearest-occluder render."""

    caster_passes: list = field(default_factory=list)
    occluder_rays: list = field(default_factory=list)

    def render_batch(self, scene_text, *args, region=None, **kwargs):
        if re.search(r"#declare Passes = array\[FrameCount\] \{ 21\b", scene_text):
            self.occluder_rays.append(args[1])  # one row, a pixel a ray
        if re.search(r"#declare Passes = array\[FrameCount\] \{ 1[135]\b", scene_text):
            row = re.search(r"#declare Casters = array\[FrameCount\]\[CasterWidth\] \{ \{([^}]*)\}", scene_text)
            self.caster_passes.append((region, {int(x) for x in row.group(1).split(",")} - {-1}))
        return super().render_batch(scene_text, *args, region=region, **kwargs)


def render_instances(out, objects: list[dict], runner: PovrayRunner | None = None) -> FrameStore:
    """``objects`` on a grey ground under SUNS, with ``output.instances``: the store, instance files written."""
    request = JobRequest.model_validate(make_request(
        camera=CAMERA, scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": objects},
        output={"mask_method": "exact", "images": False, "instances": True}))
    plan = FramePlan.for_known_suns(SUNS)
    store = FrameStore(out)
    results = FrameRenderer(request, plan, store, runner=runner).render(range(len(SUNS)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    write_instance_files(store, request, plan, [r.index for r in results])
    store.request, store.plan = request, plan
    return store


def instance_regions(request: JobRequest, plan) -> dict[int, list]:
    """Each instance's shadow region in each frame of ``plan`` (None: none seen), as the job finds them."""
    job = FrameRenderer(request, plan, FrameStore(Path("/nonexistent"))).job
    return {inst.id: [job.shadow_region(s, casters) for s in plan.sun_direction_enu]
            for inst, _, casters in instance_solids(request)}


def assert_passes_keep_shadows_apart(passes: list, regions: dict[int, list]) -> None:
    """Every instance seen in exactly one caster pass, and no two instances of a pass with regions that
    share a pixel in any frame (there a shadow could be either's); each pass traced in its instances'
    regions' box."""
    ids = sorted(k for _, members in passes for k in members)
    assert ids == sorted(k for k, r in regions.items() if any(x is not None for x in r)), ids
    for traced, members in passes:
        box = None
        for k in sorted(members):
            for x in regions[k]:
                box = box if x is None else x.union(box)
            for j in sorted(members):
                meet = [f for f, (a, b) in enumerate(zip(regions[k], regions[j]))
                        if j > k and a is not None and b is not None and a.meets(b)]
                assert not meet, f"instances {k} and {j} share a pass, their shadow regions meet in frames {meet}"
        assert traced == box, (sorted(members), traced, box)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    runner = RecordingRunner()
    store = render_instances(tmp_path_factory.mktemp("instances"), OBJECTS, runner)
    store.caster_passes = runner.caster_passes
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


def test_instances_whose_shadow_regions_meet_never_share_a_caster_pass(rendered):
    """A pass where several instances cast tells their shadows apart by region alone: here the tower's
    shadow region meets the box's and the post's in every frame, so each needs a pass of its own."""
    regions = instance_regions(rendered.request, rendered.plan)
    assert any(a is not None and b is not None and a.meets(b) for a, b in zip(regions[1], regions[2]))
    assert_passes_keep_shadows_apart(rendered.caster_passes, regions)


def test_shared_caster_passes_write_the_files_of_a_pass_an_instance(tmp_path):
    """Posts whose shadow regions are apart share caster passes (a tower's region meets some): the files
    are byte for byte those of a pass an instance over the whole image (no regions at all), every frame,
    and where two instances block a pixel is the same (as many nearest-occluder rays)."""
    posts = [{"type": "cylinder", "base_m": [x, y, 0.0], "radius_m": 0.08, "height_m": 0.25}
             for x, y in ((0.0, -1.6), (1.8, 1.2), (2.6, -1.2), (-0.6, 1.4), (0.9, -0.2), (3.2, 0.4))]
    objects = [OBJECTS[1], *posts]
    request = JobRequest.model_validate(make_request(
        camera={**CAMERA, "width_px": 96, "height_px": 72}, scene={"objects": objects},
        output={"mask_method": "exact", "images": False, "instances": True}))
    plan = FramePlan.for_known_suns(SUNS)
    files, rays = {}, {}
    for name, regions in (("shared", True), ("alone", False)):
        runner = RecordingRunner()
        store = FrameStore(tmp_path / name)
        res = FrameRenderer(request, plan, store, runner=runner,
                            trace_only_shadow_region=regions).render(range(len(SUNS)))
        assert all(r.status is FrameStatus.done for r in res), [r.error for r in res]
        files[name] = {p.relative_to(store.root): p.read_bytes() for p in sorted(store.root.rglob("*.png"))}
        passes, rays[name] = runner.caster_passes, sum(runner.occluder_rays)
        if regions:
            assert_passes_keep_shadows_apart(passes, instance_regions(request, plan))
            assert max(len(m) for _, m in passes) >= 3 and len(passes) < len(objects), passes
        else:
            assert sorted(tuple(m) for _, m in passes) == [(k,) for k in range(1, len(objects) + 1)], passes
    assert len(files["shared"]) == 3 * len(SUNS) and files["shared"] == files["alone"]
    assert rays["shared"] == rays["alone"] > 0, rays
    shadows = [read_id_png(tmp_path / "shared" / "shadows" / f"{i:06d}.png") for i in range(len(SUNS))]
    assert all(len(np.unique(s)) == 1 + len(objects) for s in shadows), [np.unique(s) for s in shadows]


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
    assert csv == ["id,object_index,type,feature,feature_id", "1,0,box,,", "2,1,cylinder,,", "3,2,cylinder,,"]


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
    # Instance ids: the buildings object's features one each (instances.csv lists them).
    n = len((tmp_path / "out" / "instances.csv").read_text().splitlines()) - 1
    assert n > len(req["scene"]["objects"])
    assert ((shadows > 0) == mask).all() and mask.any()
    assert set(np.unique(shadows).tolist()) - {0} <= set(range(1, n + 1))
    assert set(np.unique(objects).tolist()) - {0} <= set(range(1, n + 1)) and objects.max() > 0


# --- a buildings object: one instance a GeoJSON feature ------------------------------------------

# The tower and the post above as two features of one buildings object (the tower an L, concave),
# then the box: ids 1 and 2 are the features, 3 the box (the object after the buildings).
L_TOWER_M = [[-1.45, -0.15], [-0.95, -0.15], [-0.95, 0.05], [-1.15, 0.05], [-1.15, 0.35], [-1.45, 0.35]]
POST_M = [[0.78, -0.32], [1.02, -0.32], [1.02, -0.08], [0.78, -0.08]]
BOX = OBJECTS[0]


def _buildings_scene():
    from tests.test_buildings import ring

    geojson = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "id": "tower-A", "properties": {"height": 2.0},
         "geometry": {"type": "Polygon", "coordinates": [ring(L_TOWER_M)]}},
        {"type": "Feature", "properties": {"height": 0.9, "name": "post, east"},
         "geometry": {"type": "Polygon", "coordinates": [ring(POST_M)]}},
    ]}
    objects = [{"type": "buildings", "geojson": geojson, "color": [0.7, 0.7, 0.7]}, BOX]
    # The same solids for the analytic reference, one a feature, in instance order.
    reference = [{"type": "prism", "footprint_m": L_TOWER_M, "height_m": 2.0},
                 {"type": "prism", "footprint_m": POST_M, "height_m": 0.9}, BOX]
    return objects, reference


@pytest.fixture(scope="module")
def rendered_buildings(tmp_path_factory):
    return render_instances(tmp_path_factory.mktemp("instances-buildings"), _buildings_scene()[0])


def test_each_building_feature_is_its_own_instance(rendered_buildings):
    """Shadow and object ids per feature against the analytic nearest occluder: IoU ≥ 0.999 per id and frame."""
    _, reference = _buildings_scene()
    multi = 0
    for i, sun in enumerate(SUNS):
        shadows = read_id_png(instance_path(rendered_buildings, "shadows", i))
        objects = read_id_png(instance_path(rendered_buildings, "objects", i))
        mask = np.asarray(Image.open(rendered_buildings.frame_path(FileKind.mask, i))) > 127
        assert ((shadows > 0) == mask).all()
        seen, ref = reference_instances(CAMERA, reference, *sun)
        assert set(np.unique(shadows).tolist()) == set(np.unique(ref).tolist()) == {0, 1, 2, 3}
        for k in (1, 2, 3):
            assert (ref == k).sum() > 100, f"sun {sun}: instance {k} casts too small a shadow to score"
            assert iou(shadows == k, ref == k) >= 0.999, (sun, k, iou(shadows == k, ref == k))
            assert iou(objects == k, seen == k) >= 0.999, (sun, k, iou(objects == k, seen == k))
        # The order matters: pixels another instance, further along the ray, also shadows.
        for k, solid in enumerate(reference, start=1):
            alone, _ = reference_masks(CAMERA, [solid], *sun)
            multi += int((alone & (ref > 0) & (ref != k)).sum())
    assert multi > 200, f"only {multi} pixels are blocked by two instances: the shadows must overlap"


def test_buildings_instances_csv_and_annotations(rendered_buildings):
    rows = (rendered_buildings.root / "instances.csv").read_text().splitlines()
    assert rows == ["id,object_index,type,feature,feature_id", "1,0,buildings,0,tower-A",
                    '2,0,buildings,1,"post, east"', "3,1,box,,"]
    doc = json.loads((rendered_buildings.root / "annotations.json").read_text())
    assert [(d["id"], d["object_index"], d["feature"], d["feature_id"]) for d in doc["instances"]] == \
        [(1, 0, 0, "tower-A"), (2, 0, 1, "post, east"), (3, 1, None, None)]
    for im in doc["images"]:
        i = im["frame_index"]
        ids = {1: read_id_png(instance_path(rendered_buildings, "objects", i)),
               2: read_id_png(instance_path(rendered_buildings, "shadows", i))}
        anns = [a for a in doc["annotations"] if a["image_id"] == im["id"]]
        # One object and one shadow annotation per instance, and their RLEs are exactly the PNGs' pixels.
        assert sorted((a["instance_id"], a["category_id"]) for a in anns) == [(k, c) for k in (1, 2, 3) for c in (1, 2)]
        for a in anns:
            decoded = coco_mask.decode(dict(a["segmentation"], counts=a["segmentation"]["counts"].encode()))
            assert (decoded.astype(bool) == (ids[a["category_id"]] == a["instance_id"])).all()
            assert a["area"] == int(decoded.sum())
        assert sorted(p["instance_id"] for p in doc["associations"] if p["image_id"] == im["id"]) == [1, 2, 3]


def _over_the_id_limit() -> dict:
    """65,536 instances: 13 buildings objects of 5,000 features and 536 boxes (about 6 MB of JSON)."""
    from shadowgt import settings as limits

    feature = {"type": "Feature", "geometry": {"type": "Polygon",
                                               "coordinates": [[[0, 0], [1e-4, 0], [0, 1e-4], [0, 0]]]}}
    buildings = {"type": "buildings", "default_height_m": 3.0,
                 "geojson": {"type": "FeatureCollection", "features": [feature] * limits.MAX_BUILDING_FEATURES}}
    box = {"type": "box", "center_m": [0, 0, 0.5], "size_m": [1, 1, 1]}
    over = limits.MAX_INSTANCE_IDS + 1 - 13 * limits.MAX_BUILDING_FEATURES
    return make_request(scene={"objects": [buildings] * 13 + [box] * over},
                        output={"mask_method": "exact", "images": False, "instances": True})


def test_instance_ids_are_bounded_by_16_bits():
    """65,536 instances are refused, naming the field; one fewer passes that check."""
    from pydantic import ValidationError

    from shadowgt.request import format_validation_errors

    req = _over_the_id_limit()
    with pytest.raises(ValidationError) as e:
        JobRequest.model_validate(req)
    (line,) = format_validation_errors(e.value)
    assert line.startswith("output.instances:") and "65536 instances" in line and "65535" in line
    # One fewer is within the limit (the check fires before the footprints are placed: far from the location here).
    req["scene"]["objects"].pop()
    with pytest.raises(ValidationError) as e:
        JobRequest.model_validate(req)
    assert all(not ln.startswith("output.instances") for ln in format_validation_errors(e.value))


def test_too_many_instance_ids_are_a_422_naming_output_instances(stack):
    client, _worker, _data, _tmp = stack
    body = json.dumps(_over_the_id_limit(), separators=(",", ":"))
    r = client.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text[:300]
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "output", "instances"] and "65535" in d["msg"], d


def test_a_city_block_traces_each_feature_only_in_its_own_shadow_region(tmp_path):
    """40 features, one frame: each feature's shadow region a small part of the image, features whose
    regions are apart packed into one caster pass traced in their regions' box (far fewer passes than
    features), and every feature's id right against the analytic reference."""
    from tests.test_buildings import ring

    camera = {"position_m": [0.0, -7.0, 5.0], "look_at_m": [0.3, 0.3, 0.0], "hfov_deg": 36, "width_px": 160,
              "height_px": 120}
    squares = [[[x, y], [x + 0.3, y], [x + 0.3, y + 0.3], [x, y + 0.3]]
               for y in np.arange(-1.25, 1.25, 0.5) for x in np.arange(-2.0, 2.0, 0.5)]
    heights = [0.3 + 0.1 * (k % 7) for k in range(len(squares))]
    assert len(squares) == 40
    features = [{"type": "Feature", "properties": {"height": h}, "geometry": {"type": "Polygon", "coordinates": [ring(sq)]}}
                for sq, h in zip(squares, heights)]
    request = JobRequest.model_validate(make_request(
        camera=camera, scene={"objects": [{"type": "buildings", "geojson": {"type": "FeatureCollection",
                                                                            "features": features}}]},
        output={"mask_method": "exact", "images": False, "instances": True}))
    sun = (240.0, 25.0)
    runner = RecordingRunner()
    store = FrameStore(tmp_path)
    plan = FramePlan.for_known_suns([sun])
    [result] = FrameRenderer(request, plan, store, runner=runner).render([0])
    assert result.status is FrameStatus.done, result.error
    whole = camera["width_px"] * camera["height_px"]
    regions = instance_regions(request, plan)
    own = [r[0].pixels for r in regions.values() if r[0] is not None]
    assert len(own) == 40 and max(own) < whole / 8, (len(own), max(own))
    assert_passes_keep_shadows_apart(runner.caster_passes, regions)
    traced = [r.pixels for r, _ in runner.caster_passes]
    assert len(traced) <= 20, f"{len(traced)} caster passes for 40 features"
    assert sum(traced) < 4 * whole, f"{len(traced)} caster passes traced {sum(traced) / whole:.2f} images"
    shadows = read_id_png(instance_path(store, "shadows", 0))
    reference = [{"type": "prism", "footprint_m": sq, "height_m": h} for sq, h in zip(squares, heights)]
    _, ref = reference_instances(camera, reference, *sun)
    scored = 0
    for k in range(1, 41):
        if (ref == k).sum() >= 20:
            scored += 1
            assert iou(shadows == k, ref == k) >= 0.99, (k, iou(shadows == k, ref == k))
    # Every id right but for edge ties (this run: none).
    assert scored >= 30 and int((shadows != ref).sum()) <= 3, (scored, int((shadows != ref).sum()))


def test_instance_ids_are_dense_over_features_multipolygons_and_empty_buildings():
    """A MultiPolygon feature is one instance (both its polygons carry its id); a buildings object without
    features gives no id; the objects after them take the next ids."""
    import re

    from shadowgt.instances import instance_solids, instance_table
    from shadowgt.scene import prepare_scene
    from tests.test_buildings import ring

    sq = lambda x, y, s=0.4: [[x, y], [x + s, y], [x + s, y + s], [x, y + s]]  # noqa: E731
    geojson = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "id": 17, "properties": {"height": 1.0}, "geometry": {"type": "Polygon",
                                                                                "coordinates": [ring(sq(-2, 0))]}},
        {"type": "Feature", "properties": {"height": 2.0}, "geometry": {
            "type": "MultiPolygon", "coordinates": [[ring(sq(0, 0))], [ring(sq(1, 1))]]}},
    ]}
    empty = {"type": "buildings", "geojson": {"type": "FeatureCollection", "features": []}}
    request = JobRequest.model_validate(make_request(
        scene={"objects": [{"type": "buildings", "geojson": geojson}, empty, BOX]},
        output={"mask_method": "exact", "instances": True}))
    table = instance_table(request)
    assert [(i.id, i.object_index, i.type, i.feature, i.feature_id) for i in table] == [
        (1, 0, "buildings", 0, "17"), (2, 0, "buildings", 1, None), (3, 2, "box", None, None)]
    # The scene text: each feature's prisms follow its id; the box follows id 3.
    text = prepare_scene(request).objects_text
    ids = [int(i) for i in re.findall(r"#declare ObjId = (\d+);", text)]
    blocks = re.split(r"#declare ObjId = \d+;", text)[1:]
    assert ids == [1, 2, 3, 0] and [b.count("prism {") for b in blocks] == [1, 2, 0, 0]
    solids = instance_solids(request)
    assert [len(bounds) for _, _, bounds in solids] == [1, 2, 1]
    np.testing.assert_allclose(solids[1][2][1][0][:2], [1.0, 1.0], atol=1e-6)


def test_instance_ids_beyond_8_bits_come_back_exactly():
    """300 features seen from above: the object-id pass gives each its own id, 1 … 300, at its footprint."""
    from tests.test_buildings import ring

    centres = [(-2.85 + 0.3 * (k % 20), -2.1 + 0.3 * (k // 20)) for k in range(300)]
    features = [{"type": "Feature", "properties": {"height": 0.1},
                 "geometry": {"type": "Polygon", "coordinates": [ring([[x - 0.1, y - 0.1], [x + 0.1, y - 0.1],
                                                                       [x + 0.1, y + 0.1], [x - 0.1, y + 0.1]])]}}
                for x, y in centres]
    camera = {"position_m": [0.0, 0.0, 20.0], "look_at_m": [0.0, 0.0, 0.0], "hfov_deg": 18, "width_px": 160,
              "height_px": 120}
    request = JobRequest.model_validate(make_request(
        camera=camera, scene={"objects": [{"type": "buildings", "geojson": {"type": "FeatureCollection",
                                                                            "features": features}}]},
        output={"mask_method": "exact", "images": False, "instances": True}))
    renderer = FrameRenderer(request, FramePlan.for_known_suns([(180.0, 60.0)]), FrameStore(Path("/nonexistent")))
    ids = renderer.object_ids()
    assert set(np.unique(ids).tolist()) == set(range(301))
    # Each id where its feature is: the pixel under its centre (looking down, north up, east right).
    from shadowgt.camera import camera_frame

    cam = camera_frame(request.camera)
    col, row, _ = cam.project(np.array([[x, y, 0.1] for x, y in centres]))
    got = ids[np.floor(row).astype(int), np.floor(col).astype(int)]
    assert got.tolist() == list(range(1, 301))


def test_a_courtyard_feature_against_its_four_walls(tmp_path):
    """A courtyard building, a tower west of it and a box east, all three shadowing each other: ids against
    the analytic nearest occluder with the courtyard feature as its four walls (boxes), IoU ≥ 0.999."""
    from tests.test_buildings import COURT, FOUR_BOXES, HEIGHT, SHELL, ring

    tower = [[-16.0, -1.5], [-13.0, -1.5], [-13.0, 1.5], [-16.0, 1.5]]
    box = {"type": "box", "center_m": [11.0, 0.0, 2.0], "size_m": [3.0, 3.0, 4.0]}
    geojson = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"height": 14.0}, "geometry": {"type": "Polygon", "coordinates": [ring(tower)]}},
        {"type": "Feature", "properties": {"height": HEIGHT},
         "geometry": {"type": "Polygon", "coordinates": [ring(SHELL), ring(COURT)]}},
    ]}
    camera = {"position_m": [0.0, -30.0, 24.0], "look_at_m": [-2.0, 0.0, 0.0], "hfov_deg": 60, "width_px": 160,
              "height_px": 120}
    suns = [(260.0, 35.0), (245.0, 28.0), (280.0, 45.0)]
    request = JobRequest.model_validate(make_request(
        camera=camera, scene={"objects": [{"type": "buildings", "geojson": geojson}, box]},
        output={"mask_method": "exact", "images": False, "instances": True}))
    store = FrameStore(tmp_path)
    results = FrameRenderer(request, FramePlan.for_known_suns(suns), store).render(range(len(suns)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    solids = [{"type": "prism", "footprint_m": tower, "height_m": 14.0}, *FOUR_BOXES, box]
    ids = [1, 2, 2, 2, 2, 3]
    multi = 0
    for i, sun in enumerate(suns):
        shadows = read_id_png(instance_path(store, "shadows", i))
        objects = read_id_png(instance_path(store, "objects", i))
        seen, ref = reference_instances(camera, solids, *sun, ids=ids)
        for k in (1, 2, 3):
            assert (ref == k).sum() > 100, (sun, k)
            assert iou(shadows == k, ref == k) >= 0.999, (sun, k, iou(shadows == k, ref == k))
            assert iou(objects == k, seen == k) >= 0.999, (sun, k, iou(objects == k, seen == k))
            alone, _ = reference_masks(camera, [s for s, j in zip(solids, ids) if j == k], *sun)
            multi += int((alone & (ref > 0) & (ref != k)).sum())
    assert multi > 150, f"only {multi} pixels are blocked by two instances: the shadows must overlap"
