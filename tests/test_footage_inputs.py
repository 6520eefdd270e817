"""``POST /v1/footage``: real videos and stills made here, timed to the microsecond, bad input named,
the API never probing or decoding itself, a key's footage its own, counted and expired.

The reference for each time is what was written (the container's ``creation_time``, the pts the
frames were given, the EXIF tags), never read back through the code under test.
"""

from __future__ import annotations

import io
import threading
import time
import zipfile
from datetime import datetime, timezone
from fractions import Fraction
from pathlib import Path

import httpx
import numpy as np
import psutil
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from shadowgt.settings import Settings
from tests.conftest import make_request
from tests.footage_media import H, W, frame_number, still, write_video, zip_of

pytestmark = pytest.mark.timeout(300)

T0 = datetime(2012, 6, 23, 20, 0, 3, tzinfo=timezone.utc)
T0_NS = int(T0.timestamp()) * 10**9


def ns_of(text: str) -> int:
    """An ISO 8601 ``…Z`` time with up to nine fraction digits, in integer nanoseconds (no floats)."""
    assert text.endswith("Z"), text
    whole, _, frac = text[:-1].partition(".")
    secs = int(datetime.fromisoformat(whole).replace(tzinfo=timezone.utc).timestamp())
    return secs * 10**9 + int((frac + "000000000")[:9])


def app_client(redis_server, data: Path, **settings) -> TestClient:
    from service.app import create_app

    return TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=data, **settings)))


@pytest.fixture()
def client(redis_server, tmp_path):
    redis_server.client().flushall()
    return app_client(redis_server, tmp_path / "data")


def upload(client, path: Path, headers=None, **fields):
    return client.post("/v1/footage", files={"file": (path.name, path.read_bytes())},
                       data={k: str(v) for k, v in fields.items()}, headers=headers)


def leftovers(data: Path) -> list[str]:
    """What the footage folder holds besides committed footage (staging folders left by a refusal)."""
    root = data / "footage"
    return sorted(p.name for p in root.iterdir() if p.name.startswith(".")) if root.is_dir() else []


# --- what an upload answers ----------------------------------------------------------------

def test_an_upload_answers_what_the_footage_holds(client, tmp_path):
    path = write_video(tmp_path / "cam.mp4", 30, rate=25)
    r = upload(client, path)
    assert r.status_code == 201, r.text
    doc = r.json()
    assert r.headers["location"] == f"/v1/footage/{doc['id']}"
    assert {k: doc[k] for k in ("kind", "frames", "width_px", "height_px", "time_source", "fps",
                                "variable_frame_rate", "warnings", "filename")} == {
        "kind": "video", "frames": 30, "width_px": W, "height_px": H, "time_source": "container", "fps": 25.0,
        "variable_frame_rate": False, "warnings": [], "filename": "cam.mp4"}
    assert doc["start_utc"] == "2012-06-23T20:00:03Z" and doc["end_utc"] == "2012-06-23T20:00:04.160000Z"
    assert doc["size_bytes"] >= path.stat().st_size
    assert client.get(doc["id"] and f"/v1/footage/{doc['id']}").json() == doc
    assert (tmp_path / "data" / "footage" / doc["id"] / "source").read_bytes() == path.read_bytes()
    assert leftovers(tmp_path / "data") == []


def times(client, footage_id: str, **params) -> list[dict]:
    r = client.get(f"/v1/footage/{footage_id}/times", params=params)
    assert r.status_code == 200, r.text
    return r.json()


def test_video_times_to_the_nanosecond_with_start_and_speedup(client, tmp_path):
    path = write_video(tmp_path / "lapse.mp4", 20, rate=25)
    fid = upload(client, path)
    rows = times(client, fid.json()["id"])
    assert [ns_of(r["time_utc"]) for r in rows] == [T0_NS + k * 40_000_000 for k in range(20)]
    assert [r["frame"] for r in rows] == list(range(20))
    # start overrides creation_time (with microseconds and an offset); speedup stretches the pts.
    doc = upload(client, path, start="2012-06-23T15:00:00.123456-05:00", speedup=60).json()
    assert doc["time_source"] == "given"
    start_ns = T0_NS - 3 * 10**9 + 123_456_000
    got = [ns_of(r["time_utc"]) for r in times(client, doc["id"])]
    assert got == [start_ns + k * 2_400_000_000 for k in range(20)]  # 1/25 s × 60
    page = times(client, doc["id"], offset=5, limit=3)
    assert [r["frame"] for r in page] == [5, 6, 7] and [ns_of(r["time_utc"]) for r in page] == got[5:8]
    assert client.get(f"/v1/footage/{doc['id']}/times", params={"limit": 2}).headers["x-total-count"] == "20"


def test_a_variable_frame_rate_is_timed_by_each_frames_pts(client, tmp_path):
    pts_ms = [0, 100, 150, 400, 410, 900, 1200, 2000]
    path = write_video(tmp_path / "vfr.mkv", len(pts_ms), pts=pts_ms, time_base=Fraction(1, 1000),
                       creation_time="2012-06-23T20:00:03.250000Z")
    doc = upload(client, path).json()
    assert doc["variable_frame_rate"] is True and doc["time_source"] == "container"
    got = [ns_of(r["time_utc"]) for r in times(client, doc["id"])]
    assert got == [T0_NS + 250_000_000 + ms * 1_000_000 for ms in pts_ms]


def test_stills_are_timed_by_exif_to_the_microsecond_and_ordered_by_time(client, tmp_path):
    # Written out of order, with sub-seconds and two offsets: frame k is the k-th in time.
    tags = {"b.jpg": ("2012:06:23 15:00:07", "5", "-05:00"), "a.jpg": ("2012:06:23 22:00:05", "250001", "+02:00"),
            "c.jpg": ("2012:06:23 20:00:06", "000999", "+00:00")}
    files = {name: still(i, date_time=dt, subsec=sub, offset=off) for i, (name, (dt, sub, off)) in enumerate(tags.items())}
    doc = upload(client, zip_of(tmp_path / "lapse.zip", files)).json()
    assert (doc["kind"], doc["frames"], doc["time_source"]) == ("stills", 3, "exif"), doc
    got = [ns_of(r["time_utc"]) for r in times(client, doc["id"])]
    assert got == [T0_NS + 2 * 10**9 + 250_001_000, T0_NS + 3 * 10**9 + 999_000, T0_NS + 4 * 10**9 + 500_000_000]


def test_an_avi_without_a_creation_time_needs_start(client, tmp_path):
    path = write_video(tmp_path / "cam.avi", 5, codec="mjpeg", pix_fmt="yuvj420p", creation_time=None)
    r = upload(client, path)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "start"], r.text
    assert "give start" in r.json()["detail"][0]["msg"]
    doc = upload(client, path, start="2012-06-23T20:00:03Z").json()
    assert [ns_of(r["time_utc"]) for r in times(client, doc["id"])] == [T0_NS + k * 40_000_000 for k in range(5)]


# --- the API never probes or decodes in its own interpreter ----------------------------------

def test_the_probe_and_the_decode_run_in_a_child_process(client, tmp_path, monkeypatch):
    import sys

    # shadowgt.footage's names shadow its modules (shadowgt.footage.probe is the function there).
    probe, decode = sys.modules["shadowgt.footage.probe"], sys.modules["shadowgt.footage.decode"]
    import shadowgt.footage.stills as stills

    def never(*a, **k):
        raise AssertionError("the API's own interpreter probed or decoded footage")

    # Patched here, in the API's process, below the functions the bounded children are given by name
    # (those must pickle as themselves): a fork server's children do not see the patches.
    for mod, name in ((probe, "scan_video"), (probe, "_video_info"), (stills, "probe_stills"),
                      (decode, "iter_frames")):
        monkeypatch.setattr(mod, name, never)
    path = write_video(tmp_path / "cam.mp4", 30)
    r = upload(client, path)
    assert r.status_code == 201, r.text
    fid = r.json()["id"]
    for n in (0, 17, 29):
        r = client.get(f"/v1/footage/{fid}/frames/{n}.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png", r.text[:300]
        assert frame_number(np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB"))) == n


def test_a_decoded_frame_is_kept_and_counted(client, redis_server, tmp_path):
    from shadowgt.queue import owner_bytes_key

    fid = upload(client, write_video(tmp_path / "cam.mp4", 30)).json()["id"]
    before = client.get(f"/v1/footage/{fid}").json()["size_bytes"]
    assert int(redis_server.client().get(owner_bytes_key("")) or 0) == before
    first = client.get(f"/v1/footage/{fid}/frames/12.png")
    kept = tmp_path / "data" / "footage" / fid / "frames" / "000012.png"
    assert kept.read_bytes() == first.content
    after = client.get(f"/v1/footage/{fid}").json()["size_bytes"]
    assert after == before + len(first.content) == int(redis_server.client().get(owner_bytes_key("")))
    assert client.get(f"/v1/footage/{fid}/frames/12.png").content == first.content
    for bad in (30, 1000):
        assert client.get(f"/v1/footage/{fid}/frames/{bad}.png").status_code == 404


# --- bad input: 422 naming the field -------------------------------------------------------

def _cases(tmp: Path) -> list[tuple[str, Path, dict, str, str]]:
    full = write_video(tmp / "full.mkv", 40, codec="libx264")
    cut = tmp / "cut.mkv"
    cut.write_bytes(full.read_bytes()[: int(full.stat().st_size * 0.6)])
    junk = tmp / "junk.mp4"
    junk.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    text = tmp / "notes.mp4"
    text.write_text("hello world\n" * 100)
    ok = write_video(tmp / "ok.mp4", 3)
    sizes = zip_of(tmp / "sizes.zip", {"0.jpg": still(0, date_time="2021:06:23 12:00:00", offset="+00:00"),
                                       "big.jpg": still(1, size=(W + 16, H), date_time="2021:06:23 12:00:01",
                                                        offset="+00:00")})
    local = zip_of(tmp / "local.zip", {f"{i}.jpg": still(i, date_time=f"2021:06:23 12:00:0{i}") for i in range(2)})
    bomb = tmp / "bomb.zip"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("0.png", b"\0" * (4 << 20))
    turned = write_video(tmp / "turned.mp4", 3, rotation=45)
    wide = write_video(tmp / "wide.avi", 2, codec="mjpeg", pix_fmt="yuvj420p", size=(4096 + 16, 16), creation_time=None)
    return [
        ("corrupt", junk, {}, "file", "not a readable video"),
        ("truncated", cut, {}, "file", "truncated"),
        ("unknown container", text, {}, "file", "not a readable video"),
        ("no timestamp", write_video(tmp / "bare.mkv", 3, creation_time=None), {}, "start", "give start"),
        ("lax speedup", ok, {"speedup": "2_0"}, "speedup", "as JSON writes one"),
        ("zero speedup", ok, {"speedup": "0"}, "speedup", ""),
        ("interval for a video", ok, {"interval_s": "2"}, "interval_s", "give speedup"),
        ("bad timezone", ok, {"timezone": "Mars/Olympus_Mons"}, "timezone", ""),
        ("bad start", ok, {"start": "yesterday"}, "start", ""),
        ("mixed still sizes", sizes, {}, "file", "big.jpg"),
        ("local exif without a zone", local, {}, "timezone", ""),
        ("zip bomb", bomb, {}, "file", "zip bomb"),
        ("rotation", turned, {}, "file", "upright"),
        ("over the camera limit", wide, {"start": "2012-06-23T20:00:03Z"}, "file", "camera limit"),
        ("unknown field", ok, {"speed": "2"}, "speed", "no such field"),
    ]


def test_bad_input_names_the_field(client, tmp_path):
    seen = []
    for name, path, fields, field, words in _cases(tmp_path):
        r = upload(client, path, **fields)
        assert r.status_code == 422, (name, r.status_code, r.text)
        [err] = r.json()["detail"]
        assert err["loc"] == ["body", field] and words in err["msg"], (name, err)
        assert "Value error" not in err["msg"] and "pydantic" not in err["msg"], (name, err)
        seen.append(name)
    assert len(seen) == 15
    assert leftovers(tmp_path / "data") == [] and not any((tmp_path / "data" / "footage").iterdir())


def test_a_body_that_is_not_a_form_or_has_no_file(client, tmp_path):
    r = client.post("/v1/footage", json={"file": "cam.mp4"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "file"], r.text
    r = client.post("/v1/footage", data={"start": "2012-06-23T20:00:03Z"}, files={"other": ("x", b"1")})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "other"], r.text
    r = client.post("/v1/footage", files={"file": ("e.mp4", b"")})
    assert r.status_code == 422 and "empty" in r.json()["detail"][0]["msg"], r.text


def test_an_upload_over_max_footage_bytes_is_refused_and_leaves_nothing(redis_server, tmp_path):
    redis_server.client().flushall()
    c = app_client(redis_server, tmp_path / "data", SHADOWGT_MAX_FOOTAGE_BYTES=4096)
    video = write_video(tmp_path / "cam.mp4", 60).read_bytes()
    assert len(video) > 4096
    r = c.post("/v1/footage", files={"file": ("cam.mp4", video)})  # within the body's slack: the form counts it
    assert r.status_code == 413 and r.json()["detail"][0]["loc"] == ["body", "file"], r.text
    assert "max_footage_bytes" in r.text
    big = np.random.default_rng(0).integers(0, 256, 200_000, dtype=np.uint8).tobytes()
    r = c.post("/v1/footage", files={"file": ("big.mp4", big)})  # declared: refused before it is read
    assert r.status_code == 413 and "max_footage_bytes" in r.text, r.text
    boundary = "b0undary"
    body = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"big.mp4\"\r\n\r\n".encode()
            + big + f"\r\n--{boundary}--\r\n".encode())

    def chunks():  # no Content-Length: counted as it streams
        for k in range(0, len(body), 8192):
            yield body[k:k + 8192]

    r = c.post("/v1/footage", content=chunks(), headers={"content-type": f"multipart/form-data; boundary={boundary}"})
    assert r.status_code == 413 and "max_footage_bytes" in r.text, r.text
    assert leftovers(tmp_path / "data") == []
    assert not any((tmp_path / "data" / "footage").iterdir())


# --- a key's own, counted, expired ---------------------------------------------------------

def test_another_key_sees_no_footage_of_a_key(redis_server, tmp_path):
    redis_server.client().flushall()
    c = app_client(redis_server, tmp_path / "data", SHADOWGT_API_KEYS="key-a,key-b")
    a, b = {"X-API-Key": "key-a"}, {"X-API-Key": "key-b"}
    fid = upload(c, write_video(tmp_path / "cam.mp4", 5), headers=a).json()["id"]
    for url in (f"/v1/footage/{fid}", f"/v1/footage/{fid}/times", f"/v1/footage/{fid}/frames/0.png"):
        assert c.get(url, headers=a).status_code == 200, url
        r = c.get(url, headers=b)
        assert r.status_code == 404 and r.json() == {"detail": "not found"}, url
    assert c.delete(f"/v1/footage/{fid}", headers=b).status_code == 404
    req = make_request(camera={"width_px": W, "height_px": H})
    req["time"] = {"footage": fid}
    r = c.post("/v1/jobs", json=req, headers=b)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "time", "footage"], r.text
    assert c.get(f"/v1/footage/{fid}", headers=a).status_code == 200


def test_footage_counts_to_the_quota_and_gives_it_back(redis_server, tmp_path):
    from shadowgt.queue import owner_bytes_key

    redis_server.client().flushall()
    path = write_video(tmp_path / "cam.mp4", 30)
    c = app_client(redis_server, tmp_path / "data", SHADOWGT_QUOTA_BYTES_PER_KEY=path.stat().st_size // 2)
    r = upload(c, path)
    assert r.status_code == 507 and r.json()["detail"][0]["loc"] == ["quota_bytes_per_key"], r.text
    assert leftovers(tmp_path / "data") == []
    c = app_client(redis_server, tmp_path / "data", SHADOWGT_QUOTA_BYTES_PER_KEY=10 * path.stat().st_size)
    doc = upload(c, path).json()
    used = int(redis_server.client().get(owner_bytes_key("")))
    assert used == doc["size_bytes"] > path.stat().st_size
    assert c.delete(f"/v1/footage/{doc['id']}").status_code == 204
    assert int(redis_server.client().get(owner_bytes_key(""))) == 0
    assert not (tmp_path / "data" / "footage" / doc["id"]).exists()
    assert c.get(f"/v1/footage/{doc['id']}").status_code == 404


def test_footage_expires_like_jobs_unless_a_running_job_uses_it(redis_server, tmp_path, monkeypatch):
    from shadowgt.queue import owner_bytes_key
    from shadowgt.settings import get_settings
    from worker.jobs import sweep

    redis_server.client().flushall()
    data = tmp_path / "data"
    c = app_client(redis_server, data, SHADOWGT_RETENTION_DAYS=1)
    kept = upload(c, write_video(tmp_path / "a.mp4", 5)).json()["id"]
    gone = upload(c, write_video(tmp_path / "b.mp4", 5)).json()["id"]
    req = make_request(camera={"width_px": W, "height_px": H})
    req["time"] = {"footage": kept}
    assert c.post("/v1/jobs", json=req).status_code == 202  # no worker: it stays queued
    for k, v in {"REDIS_URL": redis_server.url, "SHADOWGT_DATA_DIR": str(data), "SHADOWGT_RETENTION_DAYS": "1"}.items():
        monkeypatch.setenv(k, v)
    get_settings.cache_clear()
    try:
        assert sweep(now_s=time.time() + 3600)["footage_removed"] == 0  # not old yet
        out = sweep(now_s=time.time() + 2 * 86400)
    finally:
        get_settings.cache_clear()
    assert out["footage_removed"] == 1
    assert c.get(f"/v1/footage/{gone}").status_code == 404 and not (data / "footage" / gone).exists()
    assert c.get(f"/v1/footage/{kept}").status_code == 200
    left = c.get(f"/v1/footage/{kept}").json()["size_bytes"]
    assert int(redis_server.client().get(owner_bytes_key(""))) == left


# --- streamed, never held: a real API process ------------------------------------------------

def test_a_big_upload_is_streamed_to_disk_not_held_in_memory(redis_server, tmp_path):
    from tests.stack import free_port, stack_env, start_api, stop_process

    port = free_port()
    proc = start_api(stack_env(redis_server.url, tmp_path / "data"), port, log=tmp_path / "api.log")
    base = f"http://127.0.0.1:{port}"
    size = 96 << 20
    boundary = "b0undary"
    head = f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"big.mp4\"\r\n\r\n".encode()
    tail = f"\r\n--{boundary}--\r\n".encode()
    block = np.random.default_rng(1).integers(0, 256, 1 << 20, dtype=np.uint8).tobytes()

    def body():
        yield head
        for _ in range(size >> 20):
            yield block
        yield tail

    try:
        with httpx.Client(base_url=base, timeout=120) as c:
            small = write_video(tmp_path / "cam.mp4", 5)
            r = c.post("/v1/footage", files={"file": ("cam.mp4", small.read_bytes())})  # warm: imports, fork server
            assert r.status_code == 201, r.text
            api = psutil.Process(proc.pid)
            before, peak, stop = api.memory_info().rss, [0], threading.Event()

            def sample():
                while not stop.is_set():
                    peak[0] = max(peak[0], api.memory_info().rss)
                    stop.wait(0.01)

            t = threading.Thread(target=sample, daemon=True)
            t.start()
            r = c.post("/v1/footage", content=body(), headers={
                "content-type": f"multipart/form-data; boundary={boundary}",
                "content-length": str(len(head) + size + len(tail))})
            stop.set()
            t.join()
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "file"], r.text
        growth = peak[0] - before
        print(f"\n96 MiB footage upload: API RSS {before >> 20} MB before, +{growth / 2**20:.1f} MB at its peak")
        assert growth < 32 << 20, f"the API's RSS grew by {growth >> 20} MB for a 96 MiB upload"
        assert leftovers(tmp_path / "data") == []
    finally:
        stop_process(proc)
