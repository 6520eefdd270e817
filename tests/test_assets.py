"""``/v1/assets``: meshes and images stored by content, every bad file a 4xx naming ``file``."""

from __future__ import annotations

import hashlib
import io
import struct

import numpy as np
import pytest
import trimesh
from fastapi.testclient import TestClient
from PIL import Image

from shadowgt.assets import AssetStore, parse_asset, sniff_format
from shadowgt.settings import Settings

BOX_OBJ = b"""# a 2 x 4 x 6 m box, one corner at the origin
v 0 0 0
v 2 0 0
v 2 4 0
v 0 4 0
v 0 0 6
v 2 0 6
v 2 4 6
v 0 4 6
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
"""


def client(redis_server, tmp_path, **settings) -> TestClient:
    from service.app import create_app

    redis_server.client().flushall()
    s = Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data", **settings)
    return TestClient(create_app(s))


def upload(c: TestClient, data: bytes, name: str = "file.bin", **headers):
    return c.post("/v1/assets", files={"file": (name, data, "application/octet-stream")}, headers=headers)


def box_mesh() -> trimesh.Trimesh:
    return trimesh.load(io.BytesIO(BOX_OBJ), file_type="obj", process=False, force="mesh")


def png_bytes(w=7, h=5, mode="RGB") -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.random.default_rng(1).integers(0, 255, (h, w, 3), dtype=np.uint8)).convert(mode).save(buf, "PNG")
    return buf.getvalue()


def stored_ids(tmp_path) -> list[str]:
    root = tmp_path / "data" / "assets"
    return sorted(p.name for p in root.iterdir()) if root.is_dir() else []


@pytest.mark.parametrize("fmt", ["obj", "ply", "stl", "stl_ascii", "off", "glb"])
def test_each_mesh_format_is_read_with_its_counts_and_bounds(redis_server, tmp_path, fmt):
    mesh = box_mesh()
    data = BOX_OBJ if fmt == "obj" else mesh.export(file_type="stl_ascii" if fmt == "stl_ascii" else fmt)
    if isinstance(data, str):
        data = data.encode()
    c = client(redis_server, tmp_path)
    r = upload(c, data, f"box.{fmt.split('_')[0]}")
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["id"] == hashlib.sha256(data).hexdigest()
    assert body["kind"] == "mesh" and body["format"] == fmt.split("_")[0]
    assert body["triangles"] == 12
    assert body["vertices"] in (8, 36)  # STL stores three corners a facet
    assert np.allclose(body["bounds_m"], [[0, 0, 0], [2, 4, 6]])
    assert "width_px" not in body
    # The same bytes again: 200, the same answer; GET gives it too.
    again = upload(c, data, "other-name.bin")
    assert again.status_code == 200 and again.json() == body
    assert c.get(f"/v1/assets/{body['id']}").json() == body
    # A worker reads the triangles without parsing the file again.
    v, f = AssetStore(tmp_path / "data" / "assets").mesh(body["id"])
    assert f.shape == (12, 3) and np.allclose(v[f].reshape(-1, 3).min(0), [0, 0, 0])


@pytest.mark.parametrize("fmt", ["PNG", "JPEG"])
def test_images_are_stored_with_their_size(redis_server, tmp_path, fmt):
    buf = io.BytesIO()
    Image.new("RGB", (64, 48), (10, 200, 30)).save(buf, fmt)
    c = client(redis_server, tmp_path)
    r = upload(c, buf.getvalue(), "frame")
    assert r.status_code == 201, r.text
    assert r.json() == {"id": hashlib.sha256(buf.getvalue()).hexdigest(), "kind": "image", "format": fmt.lower(),
                        "size_bytes": len(buf.getvalue()), "width_px": 64, "height_px": 48, "mode": "RGB"}


def _binary_stl_truncated() -> bytes:
    data = box_mesh().export(file_type="stl")
    return data[: len(data) - 30]


BAD_FILES = {
    "random bytes": (b"\x00\x01\x02 not a mesh \xff" * 20, "x.bin", "not a mesh"),
    "empty": (b"", "x.obj", "empty"),
    "truncated png": (png_bytes()[:60], "x.png", "cannot be decoded"),
    "png header only": (b"\x89PNG\r\n\x1a\n", "x.png", "cannot be decoded"),
    "obj with nan": (BOX_OBJ.replace(b"v 2 4 6", b"v nan 4 6"), "x.obj", "non-finite"),
    "obj with inf": (BOX_OBJ.replace(b"v 2 4 6", b"v 2 inf 6"), "x.obj", "non-finite"),
    "obj with 1e309": (BOX_OBJ.replace(b"v 2 4 6", b"v 2 1e309 6"), "x.obj", "non-finite"),
    "obj without faces": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "x.obj", "triangles"),
    "degenerate triangles": (b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "x.obj", "degenerate"),
    "truncated binary stl": (_binary_stl_truncated(), "x.stl", ""),
    "ply header only": (b"ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\n", "x.ply", ""),
    "glb magic only": (b"glTF" + struct.pack("<II", 2, 12), "x.glb", ""),
    "face index out of range": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "x.obj", ""),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_files_are_a_422_naming_file_and_nothing_is_stored(redis_server, tmp_path, case):
    data, name, words = BAD_FILES[case]
    c = client(redis_server, tmp_path)
    r = upload(c, data, name)
    assert r.status_code == 422, (r.status_code, r.text)
    [err] = r.json()["detail"]
    assert err["loc"] == ["body", "file"]
    assert words in err["msg"]
    assert stored_ids(tmp_path) == []


def test_size_and_triangle_limits_are_413_naming_file(redis_server, tmp_path):
    c = client(redis_server, tmp_path, SHADOWGT_MAX_ASSET_BYTES=200, SHADOWGT_MAX_MESH_TRIANGLES=10)
    r = upload(c, BOX_OBJ, "box.obj")  # 12 triangles but > 200 bytes
    assert r.status_code == 413
    c = client(redis_server, tmp_path, SHADOWGT_MAX_MESH_TRIANGLES=10)
    r = upload(c, BOX_OBJ, "box.obj")
    assert r.status_code == 413 and r.json()["detail"][0]["loc"] == ["body", "file"]
    assert "12 triangles" in r.json()["detail"][0]["msg"]
    assert stored_ids(tmp_path) == []


def test_an_asset_belongs_to_the_key_that_uploaded_it(redis_server, tmp_path):
    c = client(redis_server, tmp_path, SHADOWGT_API_KEYS="key-a,key-b")
    assert upload(c, BOX_OBJ, "box.obj").status_code == 401
    r = upload(c, BOX_OBJ, "box.obj", **{"X-API-Key": "key-a"})
    assert r.status_code == 201
    aid = r.json()["id"]
    assert c.get(f"/v1/assets/{aid}", headers={"X-API-Key": "key-a"}).status_code == 200
    assert c.get(f"/v1/assets/{aid}", headers={"X-API-Key": "key-b"}).status_code == 404
    # key-b uploading the same bytes is a new asset for key-b (201), stored once on disk.
    assert upload(c, BOX_OBJ, "box.obj", **{"X-API-Key": "key-b"}).status_code == 201
    assert c.get(f"/v1/assets/{aid}", headers={"X-API-Key": "key-b"}).status_code == 200
    assert stored_ids(tmp_path) == [aid]


@pytest.mark.parametrize("bad_id", ["nope", "0" * 63, "G" * 64, "../../etc/passwd", "0" * 64])
def test_unknown_or_malformed_ids_are_404(redis_server, tmp_path, bad_id):
    c = client(redis_server, tmp_path)
    assert c.get(f"/v1/assets/{bad_id}").status_code == 404


def test_sniffing_trusts_bytes_over_names():
    assert sniff_format(png_bytes(), "mesh.obj") == "png"
    assert sniff_format(BOX_OBJ, "picture.png") is None or sniff_format(BOX_OBJ, "picture.png") != "png"
    assert sniff_format(BOX_OBJ, None) == "obj"
    assert parse_asset(BOX_OBJ, "b.obj").info.triangles == 12


# --- what a key keeps: bounds, quota, retention (issue 26 item 3) ----------------------------

def tri_obj(k: int) -> bytes:
    """A different one-triangle OBJ for each ``k``."""
    return f"v 0 0 0\nv 1 0 0\nv 0 1 {k}\nf 1 2 3\n".encode()


def test_a_key_keeps_a_bounded_number_and_size_of_assets(redis_server, tmp_path):
    from shadowgt.queue import JobQueue

    c = client(redis_server, tmp_path, SHADOWGT_API_KEYS="a,b", SHADOWGT_MAX_ASSETS_PER_KEY=2)
    a, b = {"X-API-Key": "a"}, {"X-API-Key": "b"}
    ids = [upload(c, tri_obj(k), "t.obj", **a).json()["id"] for k in (1, 2)]
    r = upload(c, tri_obj(3), "t.obj", **a)
    assert r.status_code == 507 and r.json()["detail"][0]["loc"] == ["max_assets_per_key"], r.text
    assert upload(c, tri_obj(1), "t.obj", **a).status_code == 200, "the same bytes again: no new asset"
    assert upload(c, tri_obj(3), "t.obj", **b).status_code == 201, "another key's bound"
    assert sorted(stored_ids(tmp_path)) == sorted(ids + [upload(c, tri_obj(3), "t.obj", **b).json()["id"]])
    # Each key pays for what it keeps, the bytes of the files on disk (counted once per key).
    q = JobQueue(redis_server.client())
    from service.auth import owner_of_key

    on_disk = sum(p.stat().st_size for i in ids for p in (tmp_path / "data" / "assets" / i).iterdir() if p.is_file())
    assert q.bytes_used(owner_of_key("a")) == on_disk
    c = client(redis_server, tmp_path, SHADOWGT_MAX_ASSET_BYTES_PER_KEY=500)
    r = upload(c, tri_obj(4), "t.obj")
    assert r.status_code == 507 and r.json()["detail"][0]["loc"] == ["max_asset_bytes_per_key"], r.text
    assert stored_ids(tmp_path) == sorted(ids + [hashlib.sha256(tri_obj(3)).hexdigest()]), "nothing kept"


def test_unused_assets_expire_unless_an_active_job_uses_them(redis_server, tmp_path, monkeypatch):
    import time

    from shadowgt import asset_claims
    from shadowgt.queue import JobQueue
    from shadowgt.settings import get_settings
    from tests.conftest import make_request
    from worker.jobs import sweep_assets

    c = client(redis_server, tmp_path, SHADOWGT_API_KEYS="a,b")
    a, b = {"X-API-Key": "a"}, {"X-API-Key": "b"}
    used, unused, shared = (upload(c, tri_obj(k), "t.obj", **a).json()["id"] for k in (1, 2, 3))
    assert upload(c, tri_obj(3), "t.obj", **b).status_code == 201
    mesh = {"type": "mesh", "asset": used, "position_m": [0.0, 0.0, 0.0]}
    job = c.post("/v1/jobs", json=make_request(scene={"objects": [mesh]}), headers=a).json()  # no worker: queued
    q = JobQueue(redis_server.client())
    from service.auth import owner_of_key

    owner_a = owner_of_key("a")
    before = q.bytes_used(owner_a)
    monkeypatch.setenv("SHADOWGT_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("SHADOWGT_ASSET_RETENTION_DAYS", "1")
    get_settings.cache_clear()
    try:
        later = time.time() + 2 * 86400
        asset_claims.touch(redis_server.client(), owner_of_key("b"), [shared], now_s=later)  # b used it since
        assert sweep_assets(q, later) == 2  # a's unused and a's shared
        assert c.get(f"/v1/assets/{used}", headers=a).status_code == 200, "a queued job uses it"
        for gone in (unused, shared):
            assert c.get(f"/v1/assets/{gone}", headers=a).status_code == 404
        assert c.get(f"/v1/assets/{shared}", headers=b).status_code == 200, "b still keeps it"
        assert stored_ids(tmp_path) == sorted([used, shared]), "no key claims the unused one: its files went"
        size = lambda i: sum(p.stat().st_size for p in (tmp_path / "data" / "assets" / i).iterdir() if p.is_file())
        assert q.bytes_used(owner_a) == size(used) < before, "their bytes went back to the key"
        assert q.bytes_used(owner_of_key("b")) == size(shared)
        # Once the job has ended, the asset it used expires too.
        assert c.delete(job["status_url"], headers=a).json()["status"] == "canceled"
        assert sweep_assets(q, later + 2 * 86400) == 2
        assert stored_ids(tmp_path) == [] and q.bytes_used(owner_a) == 0 == q.bytes_used(owner_of_key("b"))
        assert asset_claims.usage(redis_server.client(), owner_a) == (0, 0)
    finally:
        get_settings.cache_clear()
