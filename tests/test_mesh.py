"""Mesh objects: a 12-triangle box against the ``box`` primitive, a 512-segment cylinder
against the analytic cylinder, placement (up axis, yaw, scale), and bad references."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from pydantic import ValidationError

from shadowgt.assets import AssetStore, parse_asset
from shadowgt.camera import camera_frame
from shadowgt.mask import read_mask_png
from shadowgt.request import JobRequest, format_validation_errors
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.region import cast_shadow_region
from shadowgt.scene import object_bounds, prepare_scene, shadow_casters
from shadowgt.store import FileKind, FrameStore
from tests.analytic import boundary_band, iou, reference_masks, sun_vector
from tests.conftest import known_sun_plan, make_request, render_known_suns

SWEEP = [(90.0, 10.0), (135.0, 25.0), (180.0, 40.0), (225.0, 55.0), (270.0, 70.0), (315.0, 62.0), (20.0, 30.0)]
CAMERA = {"position_m": [3.0, -4.0, 2.5], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 55, "width_px": 160,
          "height_px": 120}


@pytest.fixture()
def store(asset_store) -> AssetStore:
    return asset_store


def put(store: AssetStore, mesh: trimesh.Trimesh, name: str = "m.ply") -> str:
    data = mesh.export(file_type=name.rsplit(".", 1)[1])
    data = data.encode() if isinstance(data, str) else data
    info, _ = store.put(parse_asset(data, name), data)
    return info.id


def render(request: dict, suns, out_dir, context=None) -> list[np.ndarray]:
    req = JobRequest.model_validate(request, context=context)
    plan = known_sun_plan(suns)
    results = FrameRenderer(req, plan, FrameStore(out_dir)).render(range(len(plan)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    return [read_mask_png(FrameStore(out_dir).frame_path(FileKind.mask, i)) for i in range(len(plan))]


def file_box(lo, hi, up_axis: str) -> trimesh.Trimesh:
    """A 12-triangle box whose scene-axis extents (before placement) are lo..hi, written in ``up_axis`` file axes."""
    m = trimesh.creation.box(bounds=[lo, hi])
    assert len(m.faces) == 12
    if up_axis == "y":
        # scene (x, y, z) = file (x, -z, y)  ⇒  file (x, y, z) = scene (x, z, -y)
        v = m.vertices.copy()
        m = trimesh.Trimesh(np.column_stack([v[:, 0], v[:, 2], -v[:, 1]]), m.faces, process=False)
    return m


@pytest.mark.parametrize("up_axis", ["z", "y"])
@pytest.mark.parametrize("yaw_deg, scale", [(0.0, 1.0), (35.0, 0.5), (-120.0, 2.0)])
def test_box_mesh_equals_box_primitive(tmp_path, store, up_axis, yaw_deg, scale):
    """The same solid as ``box`` and as a 12-triangle mesh: identical masks but for edge ties."""
    # Off-centre in the file, so placement errors (axis, sign, order of yaw and scale) show.
    lo, hi = np.array([0.1, -0.3, 0.0]), np.array([0.7, 0.1, 0.8])
    asset = put(store, file_box(lo / scale, hi / scale, up_axis))
    position = np.array([-0.2, 0.3, 0.0])
    yaw = math.radians(yaw_deg)
    rot = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    centre = position + rot @ ((lo + hi) / 2)
    mesh = {"type": "mesh", "asset": asset, "position_m": position.tolist(), "yaw_deg": yaw_deg, "scale": scale,
            "up_axis": up_axis}
    box = {"type": "box", "center_m": centre.tolist(), "size_m": (hi - lo).tolist(), "yaw_deg": yaw_deg}
    got = render(make_request(camera=CAMERA, scene={"objects": [mesh]}), SWEEP, tmp_path / "mesh")
    want = render(make_request(camera=CAMERA, scene={"objects": [box]}), SWEEP, tmp_path / "box")
    assert sum(int(b.sum()) for b in want) > 300  # shadows to compare (some suns hide them behind the box)
    for sun, a, b in zip(SWEEP, got, want):
        differ = a != b
        assert not (differ & ~boundary_band(b)).any(), f"sun {sun}: pixels differ away from an edge"
        assert differ.sum() <= max(2, 0.01 * b.sum()), f"sun {sun}: {int(differ.sum())} edge pixels differ"


def test_cylinder_mesh_against_analytic_cylinder(tmp_path, store):
    """A closed 512-segment cylinder mesh against the analytic cylinder: IoU ≥ 0.99 every frame."""
    radius, height = 0.3, 1.2
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=512)  # centred on the origin
    asset = put(store, m, "cyl.stl")
    mesh = {"type": "mesh", "asset": asset, "position_m": [0.0, 0.0, height / 2]}
    cyl = {"type": "cylinder", "base_m": [0.0, 0.0, 0.0], "radius_m": radius, "height_m": height}
    masks = render(make_request(camera=CAMERA, scene={"objects": [mesh]}), SWEEP, tmp_path)
    for sun, mask in zip(SWEEP, masks):
        ref, _ = reference_masks(CAMERA, [cyl], *sun)
        assert ref.sum() > 50
        assert iou(mask, ref) >= 0.99, f"sun {sun}: IoU {iou(mask, ref):.4f}"


def test_bounds_are_the_transformed_mesh(store):
    asset = put(store, file_box([0, 0, 0], [2, 1, 3], "y"))
    req = JobRequest.model_validate(make_request(scene={"objects": [
        {"type": "mesh", "asset": asset, "position_m": [10, 20, 0], "yaw_deg": 90, "scale": 0.5, "up_axis": "y"}]}))
    lo, hi = object_bounds(req.scene.objects[0])
    # box [0,2]x[0,1]x[0,3] in scene axes, ×0.5, turned 90° ccw: x → y, y → −x
    np.testing.assert_allclose(lo, [9.5, 20.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(hi, [10.0, 21.0, 1.5], atol=1e-12)
    assert [tuple(b[0]) for b in shadow_casters(req)] == [tuple(lo)]


def test_shadow_region_follows_the_placed_mesh(tmp_path, store):
    """A mesh moved out of view casts no visible shadow: the region is empty, as for the box."""
    asset = put(store, file_box([0, 0, 0], [0.5, 0.5, 0.5], "z"))
    cam = {**CAMERA, "width_px": 64, "height_px": 48}
    near = JobRequest.model_validate(make_request(camera=cam, scene={"objects": [
        {"type": "mesh", "asset": asset, "position_m": [0, 0, 0]}]}))
    far = JobRequest.model_validate(make_request(camera=cam, scene={"objects": [
        {"type": "mesh", "asset": asset, "position_m": [0, 300, 0]}]}))
    sun = sun_vector(180, 40)
    assert cast_shadow_region(camera_frame(near.camera), shadow_casters(near), sun, 0.0) is not None
    assert cast_shadow_region(camera_frame(far.camera), shadow_casters(far), sun, 0.0) is None


def test_mesh_text_is_numbers_only(store):
    asset = put(store, file_box([0, 0, 0], [1, 1, 1], "z"))
    req = JobRequest.model_validate(make_request(scene={"objects": [{"type": "mesh", "asset": asset}]}))
    import povtemplates

    text = prepare_scene(req).objects_text
    assert "mesh2" in text and "face_indices { 12," in text
    assert povtemplates.foreign_words(text) == []


def test_cli_and_python_api_take_a_path_relative_to_the_request(tmp_path, monkeypatch):
    import shadowgt
    from shadowgt.cli import main

    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "box.obj").write_text(
        file_box([-0.2, -0.2, 0], [0.2, 0.2, 0.6], "z").export(file_type="obj"))
    req = make_request(scene={"objects": [{"type": "mesh", "asset": "models/box.obj"}]})
    req["time"]["end"] = req["time"]["start"]
    path = tmp_path / "req.json"
    path.write_text(json.dumps(req))
    monkeypatch.chdir("/")
    assert main(["render", str(path), "--out", str(tmp_path / "out")]) == 0
    assert read_mask_png(tmp_path / "out" / "masks" / "000000.png").sum() > 20
    result = shadowgt.render(path, tmp_path / "out2")
    assert result.frames["status"].tolist() == ["done"]
    assert np.array_equal(read_mask_png(tmp_path / "out" / "masks" / "000000.png"),
                          read_mask_png(tmp_path / "out2" / "masks" / "000000.png"))
    # A missing file names the field.
    req["scene"]["objects"][0]["asset"] = "models/nope.obj"
    path.write_text(json.dumps(req))
    with pytest.raises(SystemExit):
        main(["render", str(path), "--out", str(tmp_path / "out3")])
    with pytest.raises(ValidationError) as e:
        shadowgt.render(path, tmp_path / "out3")
    assert format_validation_errors(e.value)[0].startswith("scene.objects.0.mesh.asset: cannot read")


def _errors(req, **kw) -> list[str]:
    with pytest.raises(ValidationError) as e:
        JobRequest.model_validate(req, **kw)
    return format_validation_errors(e.value)


def test_without_a_request_file_paths_are_refused():
    """What the API and workers validate with: an asset id or nothing."""
    lines = _errors(make_request(scene={"objects": [{"type": "mesh", "asset": "/etc/passwd"}]}))
    assert lines[0].startswith("scene.objects.0.mesh.asset: must be an asset id")


@pytest.mark.parametrize("field, value, reason", [
    ("scale", 0.0, "greater than 0"), ("scale", float("nan"), "finite"), ("scale", 1e309, "finite"),
    ("scale", 1e7, "less than or equal"), ("yaw_deg", 400.0, "less than or equal"), ("up_axis", "x", "'z' or 'y'"),
    ("position_m", [0, 0], "at least 3"), ("position_m", [0, 0, float("inf")], "finite"),
    ("scale", True, "not true or false"),
])
def test_bad_mesh_fields_name_the_field(store, field, value, reason):
    asset = put(store, file_box([0, 0, 0], [1, 1, 1], "z"))
    lines = _errors(make_request(scene={"objects": [{"type": "mesh", "asset": asset, field: value}]}))
    assert any(line.startswith(f"scene.objects.0.mesh.{field}") and reason in line for line in lines), lines


def test_unknown_or_foreign_asset_is_named_with_the_store_in_context(store, tmp_path):
    mesh_id = put(store, file_box([0, 0, 0], [1, 1, 1], "z"))
    req = make_request(scene={"objects": [{"type": "box", "center_m": [0, 0, 0.5], "size_m": [1, 1, 1]},
                                          {"type": "mesh", "asset": "0" * 64}]})
    lines = _errors(req, context={"assets": store, "owner": ""})
    assert lines == ["scene.objects.1.asset: no such asset (upload the mesh with POST /v1/assets and use its id)"]
    req["scene"]["objects"][1]["asset"] = mesh_id
    JobRequest.model_validate(req, context={"assets": store, "owner": ""})
    lines = _errors(req, context={"assets": store, "owner": "someone-else"})
    assert lines[0].startswith("scene.objects.1.asset: no such asset")
    # Placed, the 1 m box must stay within the scene's extent.
    req["scene"]["objects"][1].update(scale=5e5, position_m=[6e5, 0, 0])
    lines = _errors(req, context={"assets": store, "owner": ""})
    assert lines[0].startswith("scene.objects.1.scale: the placed mesh would reach 1.1e+06 m"), lines


LOW_SUNS = [(280.0, 1.0), (100.0, 2.0), (200.0, 3.0), (45.0, 0.5)]


def test_box_mesh_on_the_ground_against_analytic_low_suns(tmp_path, store):
    """A mesh standing on the ground under suns 0.5°–3° up: no speckle where it meets the ground."""
    cam = {"position_m": [2.0, -3.0, 0.4], "look_at_m": [0.0, 0.0, 0.1], "hfov_deg": 50, "width_px": 160,
           "height_px": 120}
    asset = put(store, file_box([-0.3, -0.2, 0.0], [0.3, 0.2, 0.5], "z"))
    masks = render(make_request(camera=cam, scene={"objects": [{"type": "mesh", "asset": asset}]}), LOW_SUNS, tmp_path)
    box = {"type": "box", "center_m": [0, 0, 0.25], "size_m": [0.6, 0.4, 0.5]}
    for sun, mask in zip(LOW_SUNS, masks):
        ref, sil = reference_masks(cam, [box], *sun)
        assert ref.sum() > 100
        assert not ((mask != ref) & ~boundary_band(ref, sil)).any(), sun
        assert iou(mask, ref) >= 0.99


# --- through the HTTP API (a real Redis; the request is only validated and queued) -----------------

def test_api_checks_mesh_assets_for_the_caller(redis_server, tmp_path):
    from tests.test_assets import BOX_OBJ, client, upload

    c = client(redis_server, tmp_path, SHADOWGT_API_KEYS="key-a,key-b")
    a, b = {"X-API-Key": "key-a"}, {"X-API-Key": "key-b"}
    asset = upload(c, BOX_OBJ, "box.obj", **a).json()["id"]
    req = make_request(scene={"objects": [{"type": "box", "center_m": [0, 0, 0.5], "size_m": [1, 1, 1]},
                                          {"type": "mesh", "asset": asset, "scale": 0.1}]})
    assert c.post("/v1/jobs", json=req, headers=a).status_code == 202
    for headers, body in ((b, req), (a, {**req, "scene": {"objects": [{"type": "mesh", "asset": "f" * 64}]}})):
        r = c.post("/v1/jobs", json=body, headers=headers)
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["loc"][:4] == ["body", "scene", "objects", len(body["scene"]["objects"]) - 1] \
            and r.json()["detail"][0]["loc"][-1] == "asset", r.json()
    r = c.post("/v1/previews", json={"request": req, "frame_index": 0}, headers=b)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "request", "scene", "objects", 1, "asset"]
    # A path is never taken by the API.
    r = c.post("/v1/jobs", json={**req, "scene": {"objects": [{"type": "mesh", "asset": "../../etc/passwd"}]}}, headers=a)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "scene", "objects", 0, "mesh", "asset"]
    # An image is not a mesh.
    from tests.test_assets import png_bytes

    image = upload(c, png_bytes(), "p.png", **a).json()["id"]
    r = c.post("/v1/jobs", json={**req, "scene": {"objects": [{"type": "mesh", "asset": image}]}}, headers=a)
    assert r.status_code == 422 and "image, not a mesh" in r.json()["detail"][0]["msg"]


# NaN and 1e309 cells are refused by the model (tests/test_terrain.py); over HTTP their 422 needs the
# API's error handler not to echo the NaN back (the api branch's input_excerpt).
@pytest.mark.parametrize("body, loc", [
    ('"elevations_m": [[0, 1], ["high", 1]]', ["scene", "ground", "heightfield", "elevations_m", 1, 0]),
    ('"elevations_m": [[0, 1], [-0.5, 1]]', ["scene", "ground", "heightfield", "elevations_m", 1, 0]),
    ('"elevations_m": [[0, 1], [0]]', ["scene", "ground", "heightfield", "elevations_m", 1]),
])
def test_api_bad_terrain_and_buildings_are_422_naming_the_field(redis_server, tmp_path, body, loc):
    from tests.test_assets import client

    c = client(redis_server, tmp_path)
    req = make_request()
    text = json.dumps(req).replace('"ground": {"color": [0.6, 0.6, 0.6]}',
                                   '"ground": {"heightfield": {"origin_m": [0, 0], "cell_m": 1, ' + body + '}}')
    r = c.post("/v1/jobs", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", *loc], r.json()
    gj = {"type": "Feature", "properties": {"height": None},
          "geometry": {"type": "Polygon", "coordinates": [[[-100.37, 20.57], [-100.3699, 20.57], [-100.3699, 20.5701],
                                                           [-100.37, 20.57]]]}}
    r = c.post("/v1/jobs", json=make_request(scene={"objects": [{"type": "buildings", "geojson": gj}]}))
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "scene", "objects", 0, "buildings", "geojson", "properties", "height"]


# --- what a mesh file declares, counted before parsing (issue 26 item 2) ---------------------

def _glb(doc: dict, bin_: bytes = b"") -> bytes:
    import struct

    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    if bin_:
        body += struct.pack("<II", len(bin_), 0x004E4942) + bin_
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _one_triangle_doc(nodes: list, scenes: list) -> dict:
    return {"asset": {"version": "2.0"}, "buffers": [{"byteLength": 36}],
            "bufferViews": [{"buffer": 0, "byteLength": 36}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                           "min": [0, 0, 0], "max": [1, 1, 0]}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": nodes, "scenes": scenes}


TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
# Node 0 has node 1 twice as a child, node 1 node 2 twice, …: 2^20 instances from 21 nodes.
DAG = [{"mesh": 0, "children": [k + 1, k + 1]} for k in range(20)] + [{"mesh": 0}]


@pytest.mark.parametrize("case, words", [
    ("flat", "node instances"),    # 10,001 nodes in one scene: one more than the bound
    ("dag", "node instances"),     # a node reached along 2^20 paths
    ("cycle", "node instances"),   # a node its own descendant
    ("accessor", "accessors declare more than"),
])
def test_a_glb_that_declares_too_much_is_a_413_before_trimesh_reads_it(case, words, monkeypatch):
    doc = {"flat": lambda: _one_triangle_doc([{"mesh": 0}] * 10_001, [{"nodes": list(range(10_001))}]),
           "dag": lambda: _one_triangle_doc(DAG, [{"nodes": [0]}]),
           "cycle": lambda: _one_triangle_doc([{"mesh": 0, "children": [1]}, {"mesh": 0, "children": [0]}],
                                              [{"nodes": [0]}]),
           "accessor": lambda: {**_one_triangle_doc([{"mesh": 0}], [{"nodes": [0]}]),
                                "buffers": [{"byteLength": 1 << 20}], "bufferViews": [{"buffer": 0, "byteLength": 1 << 20}],
                                "accessors": [{"bufferView": 0, "componentType": 5126, "count": (1 << 20) // 12,
                                               "type": "VEC3"}] * 200}}[case]()
    if case == "accessor":  # 200 accessors over one 1 MiB view: 200 MiB declared, each read on its own
        from shadowgt.meshcount import count_mesh

        with pytest.raises(Exception) as e:
            count_mesh(_glb(doc, bytes(1 << 20)), "glb", max_accessor_bytes=100 * 1024 * 1024)
        assert words in str(e.value)
        return
    monkeypatch.setattr(trimesh, "load", lambda *a, **k: pytest.fail("trimesh ran before the count"))
    from shadowgt.assets import AssetError

    with pytest.raises(AssetError) as e:
        parse_asset(_glb(doc, TRIANGLE), "bomb.glb")
    assert e.value.status == 413 and words in e.value.msg, e.value.msg


@pytest.mark.parametrize("fmt, data, triangles", [
    ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 " + b"2 3 " * 6 + b"\n", 11),     # a fan: 13 corners
    ("off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n13 0 1 2 1 2 1 2 1 2 1 2 1 2\n", 11),
    ("ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
            b"13 0 1 2 1 2 1 2 1 2 1 2 1 2\n", 11),
])
def test_a_polygon_fan_is_counted_from_its_lines_before_parsing(fmt, data, triangles, monkeypatch):
    from shadowgt.assets import AssetError
    from shadowgt.meshcount import count_mesh

    assert count_mesh(data, fmt).triangles == triangles
    monkeypatch.setattr(trimesh, "load", lambda *a, **k: pytest.fail("trimesh ran before the count"))
    with pytest.raises(AssetError) as e:
        parse_asset(data, f"fan.{fmt}", max_triangles=10)
    assert e.value.status == 413 and f"{triangles} triangles" in e.value.msg, e.value.msg
