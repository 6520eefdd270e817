"""Hostile uploads against a real API process: it stays responsive and its memory stays flat (issue 26 items 1, 2).

A real ``shadowgt api`` (uvicorn) and redis-server; while each upload is
handled, one thread polls ``/healthz`` and another samples the API's RSS
(psutil). Bounds: every ``/healthz`` answers within ``HEALTHZ_BOUND_S``, the
RSS grows by at most ``RSS_BOUND_BYTES`` over what it was after a small upload
of the same kind. The figures are printed (``-s``) for docs/RELIABILITY.md.

* A footage zip bomb: frames padded with zeros (the issue's 24 camera-size
  PNGs, here 8 of 60 MiB each, a 0.5 MB zip): refused from the zip's directory.
* Footage that is big but no bomb (4 frames of 16 MiB at about 100:1): stored,
  streamed to disk a megabyte at a time.
* A GLB of 50,000 nodes instancing one triangle (2.4 MB), and an OBJ with one face
  of 3,000,000 corners (a fan of 3 million triangles, 6 MB): refused from what
  they declare, in the bounded parse process.
* A 200,000-triangle STL (10 MB) whose parse needs more memory than its bound:
  a 413 from the bounded process, the API untouched.
"""

from __future__ import annotations

import io
import json
import os
import struct
import threading
import time
import zipfile

import httpx
import numpy as np
import psutil
import pytest
from PIL import Image

from tests.conftest import make_request
from tests.stack import free_port, stack_env, start_api, stop_process

HEALTHZ_BOUND_S = 1.0
RSS_BOUND_BYTES = 64 * 1024 * 1024
"""Mesh uploads: the body, its multipart copy and the bytes sent to the parse process (6 MB here, 64 MiB at most)."""
FOOTAGE_RSS_BOUND_BYTES = 32 * 1024 * 1024
"""Footage: frames are streamed to disk a block at a time; holding the 4 × 16 MiB frames would pass this."""
W, H = 128, 96


def png_frame(seed: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)).save(buf, "PNG")
    return buf.getvalue()


def deflated_zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


def glb_of_nodes(n: int) -> bytes:
    """A binary glTF of ``n`` nodes, all instancing one mesh of one triangle."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    doc = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": len(pos)}],
           "bufferViews": [{"buffer": 0, "byteLength": len(pos)}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                          "min": [0, 0, 0], "max": [1, 1, 0]}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
           "nodes": [{"mesh": 0, "translation": [float(i), 0.0, 0.0]} for i in range(n)],
           "scenes": [{"nodes": list(range(n))}], "scene": 0}
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(pos), 0x004E4942) + pos
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def obj_fan(vertices_in_face: int) -> bytes:
    """One polygon of ``vertices_in_face`` corners over three vertices: trimesh fans it into that many − 2 triangles."""
    return b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 " + b"2 3 " * (vertices_in_face // 2) + b"\n"


class Watch:
    """Poll /healthz and sample the API's RSS while a request runs."""

    def __init__(self, base: str, pid: int):
        self.base, self.proc = base, psutil.Process(pid)
        self.latencies: list[float] = []
        self.rss: list[int] = []
        self._stop = threading.Event()

    def _poll(self):
        with httpx.Client(timeout=60) as c:
            while not self._stop.is_set():
                t0 = time.monotonic()
                c.get(f"{self.base}/healthz")
                self.latencies.append(time.monotonic() - t0)
                self._stop.wait(0.05)

    def _sample(self):
        while not self._stop.is_set():
            self.rss.append(self.proc.memory_info().rss)
            self._stop.wait(0.01)

    def __enter__(self):
        self.before = self.proc.memory_info().rss
        self.threads = [threading.Thread(target=f, daemon=True) for f in (self._poll, self._sample)]
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc):
        time.sleep(0.2)  # one more /healthz after the answer
        self._stop.set()
        for t in self.threads:
            t.join(60)

    def check(self, label: str, rss_bound: int = RSS_BOUND_BYTES) -> None:
        growth = max(self.rss) - self.before
        worst = max(self.latencies)
        print(f"\n{label}: /healthz {len(self.latencies)} polls, worst {worst:.3f} s; "
              f"API RSS {self.before / 2**20:.0f} MB before, peak {max(self.rss) / 2**20:.0f} MB "
              f"(+{growth / 2**20:.1f} MB)")
        assert worst < HEALTHZ_BOUND_S, f"{label}: /healthz waited {worst:.2f} s"
        assert growth < rss_bound, f"{label}: the API's RSS grew by {growth / 2**20:.0f} MB"


@pytest.fixture(scope="module")
def api(redis_server, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bombs")
    port = free_port()
    proc = start_api(stack_env(redis_server.url, tmp / "data"), port, log=tmp / "api.log")
    yield f"http://127.0.0.1:{port}", proc, tmp / "data"
    stop_process(proc)


def ended_job(c: httpx.Client, frames: int) -> str:
    req = make_request(time={"start": "2012-06-23T15:00:00", "end": f"2012-06-23T15:{frames - 1:02d}:00", "step_s": 60},
                       camera={"width_px": W, "height_px": H})
    job_id = c.post("/v1/jobs", json=req).json()["id"]
    assert c.delete(f"/v1/jobs/{job_id}").json()["status"] == "canceled"  # ended: footage may be uploaded
    return job_id


def post_footage(c: httpx.Client, job_id: str, body: bytes) -> httpx.Response:
    return c.post(f"/v1/jobs/{job_id}/footage", files={"frames": ("f.zip", body, "application/zip")})


def test_a_footage_zip_bomb_costs_the_api_nothing(api):
    base, proc, data = api
    with httpx.Client(base_url=base, timeout=120) as c:
        job_id = ended_job(c, 10)
        assert post_footage(c, job_id, deflated_zip({"000000.png": png_frame(0)})).status_code == 202  # warm
        first = png_frame(1)
        bomb = deflated_zip({f"{i:06d}.png": first + b"\0" * ((60 << 20) - len(first)) for i in range(8)})
        print(f"\nfootage bomb: {len(bomb)} bytes, {8 * 60} MiB inflated")
        with Watch(base, proc.pid) as w:
            r = post_footage(c, job_id, bomb)
        assert r.status_code == 422 and "zip bomb" in r.json()["detail"][0]["msg"], r.text
        w.check("footage zip bomb", FOOTAGE_RSS_BOUND_BYTES)
        assert c.get(f"/v1/jobs/{job_id}/footage").json()["frames"] == 1, "the earlier upload stays"


def test_big_footage_is_streamed_to_disk(api):
    base, proc, data = api
    with httpx.Client(base_url=base, timeout=120) as c:
        job_id = ended_job(c, 10)
        assert post_footage(c, job_id, deflated_zip({"000000.png": png_frame(0)})).status_code == 202  # warm
        rng = np.random.default_rng(2)
        frames = {f"{i:06d}.png": png_frame(10 + i) + rng.bytes(120_000) + b"\0" * (16 << 20) for i in range(4)}
        body = deflated_zip(frames)
        print(f"\nbig footage: {len(body)} bytes, {sum(map(len, frames.values())) >> 20} MiB inflated")
        with Watch(base, proc.pid) as w:
            r = post_footage(c, job_id, body)
        assert r.status_code == 202 and r.json()["frames"] == 4, r.text
        w.check("big footage (4 × 16 MiB)", FOOTAGE_RSS_BOUND_BYTES)
        stored = data / "jobs" / job_id / "footage"
        assert sorted(p.stat().st_size for p in stored.iterdir()) == sorted(map(len, frames.values()))


@pytest.mark.parametrize("case", ["glb_nodes", "obj_fan"])
def test_a_mesh_bomb_is_refused_before_parsing_and_costs_the_api_nothing(api, case):
    base, proc, data = api
    with httpx.Client(base_url=base, timeout=180) as c:
        # The first upload starts the bounded parses' fork server (imports numpy and trimesh once).
        tiny = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
        assert c.post("/v1/assets", files={"file": ("t.obj", tiny)}).status_code in (200, 201)
        name, body, words = {
            "glb_nodes": ("bomb.glb", glb_of_nodes(50_000), "node instances"),
            "obj_fan": ("fan.obj", obj_fan(3_000_000), "triangles"),
        }[case]
        print(f"\n{case}: {len(body)} bytes")
        with Watch(base, proc.pid) as w:
            t0 = time.monotonic()
            r = c.post("/v1/assets", files={"file": (name, body)})
            took = time.monotonic() - t0
        assert r.status_code == 413, r.text
        msg = r.json()["detail"][0]["msg"]
        assert words in msg and "counted before parsing" in msg, msg
        print(f"{case}: 413 in {took:.2f} s: {msg}")
        w.check(case)


def binary_stl(n: int) -> bytes:
    tri = np.random.default_rng(0).random((n, 3, 3)).astype(np.float32)
    rec = np.zeros(n, dtype=[("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["v"] = tri
    return b"\0" * 80 + n.to_bytes(4, "little") + rec.tobytes()


def test_a_parse_past_its_memory_bound_is_a_413_and_the_api_lives_on(redis_server, tmp_path):
    """The parse runs in a process of its own, bounded: 64 MiB more than its imports here, which a
    200,000-triangle STL (10 MB, under every count limit) needs more than."""
    port = free_port()
    env = stack_env(redis_server.url, tmp_path / "data", SHADOWGT_ASSET_PARSE_MEMORY_BYTES=str(64 << 20))
    proc = start_api(env, port, log=tmp_path / "api.log")
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=180) as c:
            tiny = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
            assert c.post("/v1/assets", files={"file": ("t.obj", tiny)}).status_code == 201
            with Watch(f"http://127.0.0.1:{port}", proc.pid) as w:
                r = c.post("/v1/assets", files={"file": ("big.stl", binary_stl(200_000))})
            assert r.status_code == 413, r.text
            assert "memory" in r.json()["detail"][0]["msg"], r.text
            w.check("STL over the parse's memory bound")
            assert c.get("/healthz").status_code == 200
    finally:
        stop_process(proc)
