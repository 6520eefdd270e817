"""Bounded disk and Redis (issue 14 item 9): the per-key byte quota, purge, retention and the
nearly-full data directory, with a real redis-server, real workers and real POV-Ray."""

from __future__ import annotations

import time

from fastapi.testclient import TestClient

from shadowgt.queue import JobQueue, job_key
from shadowgt.settings import Settings
from tests.conftest import make_request
from tests.stack import stack_env, start_worker, stop_process, wait_for

TINY = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 32, "height_px": 24}
SMALL_JOB = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:09:00", "step_s": 60},
                         camera=TINY)
"""Ten frames, mask only."""
TWO_CHUNKS = make_request(time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:47:00", "step_s": 60},
                          camera=TINY)
"""48 frames: two chunks of 24."""


def client_for(redis_server, data, **settings) -> TestClient:
    from service.app import create_app

    return TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=data, **settings)))


def files_bytes(folder) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*.png"))


def wait_end(c, url, headers=None, timeout_s=180):
    return wait_for(lambda: (lambda s: s if s["status"] in ("finished", "failed", "canceled") else None)(
        c.get(url, headers=headers).json()), timeout_s, what=f"{url} to end")


def job_keys(redis_server, job_id):
    return sorted(k.decode() for k in redis_server.client().scan_iter(f"shadowgt:*{job_id}*"))


def test_quota_stops_a_job_and_refuses_new_ones_until_purged(redis_server, tmp_path):
    redis_server.client().flushall()
    data = tmp_path / "data"
    keys = {"SHADOWGT_API_KEYS": "k1,k2"}
    # One chunk's masks are well over 500 bytes: the first chunk uses the quota up.
    c = client_for(redis_server, data, SHADOWGT_QUOTA_BYTES_PER_KEY=500, SHADOWGT_CHUNKS_AHEAD=1, **keys)
    k1, k2 = {"X-API-Key": "k1"}, {"X-API-Key": "k2"}
    w = start_worker(stack_env(redis_server.url, data, SHADOWGT_RENDER_PROCESSES="1"), log=tmp_path / "w.log")
    try:
        job = c.post("/v1/jobs", json=TWO_CHUNKS, headers=k1).json()
        st = wait_end(c, job["status_url"], k1)
        assert st["status"] == "failed" and "quota_bytes_per_key is 500" in st["error"], st
        assert 0 < st["frames_done"] < 48
        q = JobQueue(redis_server.client())
        owner = q.summary(job["id"]).owner
        # What the quota counts is exactly what the job's files weigh on disk.
        assert q.bytes_used(owner) == files_bytes(data / "jobs" / job["id"]) > 500
        r = c.post("/v1/jobs", json=SMALL_JOB, headers=k1)
        assert r.status_code == 507 and r.json()["detail"][0]["loc"] == ["quota_bytes_per_key"], r.text
        assert c.post("/v1/jobs", json=SMALL_JOB, headers=k2).status_code == 202  # another key's quota
        # Purging gives the bytes back: the key may submit again.
        assert c.delete(f"{job['status_url']}?purge=true", headers=k1).status_code == 200
        assert q.bytes_used(owner) == 0
        assert c.post("/v1/jobs", json=SMALL_JOB, headers=k1).status_code == 202
    finally:
        stop_process(w)


def test_purge_removes_files_and_state_plain_delete_keeps_them(redis_server, tmp_path):
    redis_server.client().flushall()
    data = tmp_path / "data"
    c = client_for(redis_server, data)
    w = start_worker(stack_env(redis_server.url, data), log=tmp_path / "w.log")
    try:
        kept = c.post("/v1/jobs", json=SMALL_JOB).json()
        gone = c.post("/v1/jobs", json=SMALL_JOB).json()
        for j in (kept, gone):
            assert wait_end(c, j["status_url"])["status"] == "finished"
        assert c.delete(kept["status_url"]).status_code == 200
        r = c.delete(f"{gone['status_url']}?purge=true")
        assert r.status_code == 200 and r.json()["status"] == "finished"  # it had ended: cancel changes nothing
        assert c.get(gone["status_url"]).status_code == 404
        assert c.get(f"{gone['status_url']}/frames/0/mask.png").status_code == 404
        assert job_keys(redis_server, gone["id"]) == []
        assert [j["id"] for j in c.get("/v1/jobs").json()] == [kept["id"]]
        wait_for(lambda: not (data / "jobs" / gone["id"]).exists(), 60, what="the purged job's folder to go")
        # The plain DELETE is the contract's cancel: the ended job and its files stay.
        assert c.get(kept["status_url"]).json()["status"] == "finished"
        assert c.get(f"{kept['status_url']}/frames/0/mask.png").status_code == 200
        assert c.delete(f"{gone['status_url']}?purge=true").status_code == 404
        assert JobQueue(redis_server.client()).bytes_used("") == files_bytes(data / "jobs" / kept["id"]) > 0
    finally:
        stop_process(w)


def test_retention_purges_ended_jobs_and_their_keys_expire(redis_server, tmp_path):
    redis_server.client().flushall()
    data = tmp_path / "data"
    retention = {"SHADOWGT_RETENTION_DAYS": "0.00005", "SHADOWGT_SWEEP_INTERVAL_S": "1"}  # 4.3 s
    c = client_for(redis_server, data, **retention)
    w = start_worker(stack_env(redis_server.url, data, **retention), log=tmp_path / "w.log")
    try:
        old = c.post("/v1/jobs", json=SMALL_JOB).json()
        assert wait_end(c, old["status_url"])["status"] == "finished"
        ttl = redis_server.client().ttl(job_key(old["id"]))
        assert 0 < ttl <= 2 * 86400 + 5, ttl  # the retention plus the slack the sweep has
        time.sleep(5)
        # The next job's POST puts a sweep on the queue; the worker purges the old job, not the new one.
        new = c.post("/v1/jobs", json=SMALL_JOB).json()
        wait_for(lambda: c.get(old["status_url"]).status_code == 404, 60, what="the sweep to purge the old job")
        wait_for(lambda: not (data / "jobs" / old["id"]).exists(), 30, what="its folder to go")
        assert job_keys(redis_server, old["id"]) == []
        assert wait_end(c, new["status_url"])["status"] == "finished"
        assert (data / "jobs" / new["id"] / "masks").is_dir()
    finally:
        stop_process(w)


def test_a_nearly_full_data_directory_refuses_jobs_and_stops_running_ones(redis_server, tmp_path):
    redis_server.client().flushall()
    data = tmp_path / "data"
    huge = str(10**18)
    c = client_for(redis_server, data, SHADOWGT_MIN_FREE_DISK_BYTES=huge)
    r = c.post("/v1/jobs", json=SMALL_JOB)
    assert r.status_code == 507 and r.json()["detail"][0]["loc"] == ["data_dir"], r.text
    assert "min_free_disk_bytes" in r.json()["detail"][0]["msg"]
    # A worker that sees the disk nearly full stops the job with the reason.
    ok = client_for(redis_server, data)
    job = ok.post("/v1/jobs", json=SMALL_JOB).json()
    w = start_worker(stack_env(redis_server.url, data, SHADOWGT_MIN_FREE_DISK_BYTES=huge), log=tmp_path / "w.log")
    try:
        st = wait_end(ok, job["status_url"])
        assert st["status"] == "failed" and "min_free_disk_bytes" in st["error"] and st["frames_done"] == 0
    finally:
        stop_process(w)


# --- everything stored counts (issue 26 item 3) ---------------------------------------------

def png_bytes(seed: int, w: int = 32, h: int = 24, channels: int = 3) -> bytes:
    import io

    import numpy as np
    from PIL import Image

    shape = (h, w, channels) if channels > 1 else (h, w)
    buf = io.BytesIO()
    Image.fromarray(np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)).save(buf, "PNG")
    return buf.getvalue()


def zip_bytes(files: dict[str, bytes]) -> bytes:
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, b in files.items():
            zf.writestr(name, b)
    return buf.getvalue()


def folder_bytes(folder, skip=("charge.json", "result.json")) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and p.name not in skip)


def uploads(c, headers, job_id, masks: dict[str, bytes], seed: int, footage_frames: int = 1) -> dict:
    """One upload of each stored kind for ``job_id``: the responses."""
    footage = {f"{i:06d}.png": png_bytes(seed + i) for i in range(footage_frames)}
    obj = f"v 0 0 0\nv 1 0 0\nv 0 1 {seed}\nf 1 2 3\n".encode()
    cal = {"pattern_cols": "3", "pattern_rows": "3", "square_size_m": "0.1"}
    return {
        "footage": c.post(f"/v1/jobs/{job_id}/footage", headers=headers,
                          files={"frames": ("f.zip", zip_bytes(footage), "application/zip")}),
        "asset": c.post("/v1/assets", headers=headers, files={"file": ("t.obj", obj)}),
        "calibration": c.post("/v1/calibrations", headers=headers, data=cal,
                              files=[("files", (f"v{k}.png", png_bytes(seed + k, 64, 48), "image/png")) for k in range(3)]),
        "evaluation": c.post(f"/v1/jobs/{job_id}/evaluate", headers=headers,
                             files={"predictions": ("p.zip", zip_bytes(masks), "application/zip")}),
    }


def test_footage_assets_calibrations_and_evaluations_count_to_the_quota_and_a_full_disk_is_507(redis_server,
                                                                                                 tmp_path):
    """A key over its quota stored 63 MB of footage (issue 26): now each upload counts, exactly what its
    files weigh, and is refused when it would pass the quota or fill the disk."""
    redis_server.client().flushall()
    data = tmp_path / "data"
    keys = {"SHADOWGT_API_KEYS": "k1,k2"}
    c = client_for(redis_server, data, **keys)
    k1, k2 = {"X-API-Key": "k1"}, {"X-API-Key": "k2"}
    w = start_worker(stack_env(redis_server.url, data, SHADOWGT_RENDER_PROCESSES="1"), log=tmp_path / "w.log")
    try:
        job = c.post("/v1/jobs", json=SMALL_JOB, headers=k1).json()
        assert wait_end(c, job["status_url"], k1)["status"] == "finished"
        q = JobQueue(redis_server.client())
        owner = q.summary(job["id"]).owner
        root = data / "jobs" / job["id"]
        frames = q.bytes_used(owner)
        masks = {p.name: p.read_bytes() for p in sorted((root / "masks").glob("*.png"))}
        r = uploads(c, k1, job["id"], masks, seed=1)
        assert {k: v.status_code for k, v in r.items()} == {"footage": 202, "asset": 201, "calibration": 202,
                                                            "evaluation": 202}, {k: v.text for k, v in r.items()}
        wait_end(c, f"{job['status_url']}/footage", k1)
        stored = (folder_bytes(root / "footage") + folder_bytes(root / "overlays") + (root / "objects.png").stat().st_size
                  + folder_bytes(data / "assets" / r["asset"].json()["id"])
                  + folder_bytes(data / "calibrations" / r["calibration"].json()["id"])
                  + folder_bytes(data / "evaluations" / r["evaluation"].json()["id"]))
        used = q.bytes_used(owner)
        assert used == frames + stored, (used, frames, stored)

        # 100 bytes below the next upload of each kind (footage that replaces the first by three frames,
        # a net gain of kilobytes): every one is refused, naming the quota.
        tight = client_for(redis_server, data, SHADOWGT_QUOTA_BYTES_PER_KEY=str(used + 100), **keys)
        r = uploads(tight, k1, job["id"], masks, seed=2, footage_frames=3)
        for kind, resp in r.items():
            assert resp.status_code == 507, (kind, resp.status_code, resp.text)
            assert resp.json()["detail"][0]["loc"] == ["quota_bytes_per_key"], (kind, resp.text)
        assert q.bytes_used(owner) == used
        assert tight.get(f"{job['status_url']}/footage", headers=k1).json()["generation"] == 1, "the footage stays"
        assert tight.post("/v1/assets", headers=k2, files={"file": ("t.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")}
                          ).status_code == 201, "another key's quota"

        # A nearly full disk: 507 naming data_dir, for these and for a job.
        full = client_for(redis_server, data, SHADOWGT_MIN_FREE_DISK_BYTES=str(10**18), **keys)
        r = uploads(full, k1, job["id"], masks, seed=3)
        r["job"] = full.post("/v1/jobs", json=SMALL_JOB, headers=k1)
        for kind, resp in r.items():
            assert resp.status_code == 507 and resp.json()["detail"][0]["loc"] == ["data_dir"], (kind, resp.text)
        assert q.bytes_used(owner) == used

        # Purging the job gives back its frames and its footage; the rest stays counted until it goes.
        assert c.delete(f"{job['status_url']}?purge=true", headers=k1).status_code == 200
        assert q.bytes_used(owner) == used - frames - folder_bytes(root / "footage") - folder_bytes(root / "overlays") \
            - (root / "objects.png").stat().st_size
    finally:
        stop_process(w)


def test_a_write_that_meets_a_full_disk_is_507_not_503(redis_server, tmp_path, monkeypatch):
    """ENOSPC while an asset is written (a fake: the error path): 507 naming data_dir, nothing left behind."""
    import errno

    import shadowgt.assets as assets

    redis_server.client().flushall()
    data = tmp_path / "data"
    c = client_for(redis_server, data)

    def full(path, blob):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(assets, "atomic_write", full)
    r = c.post("/v1/assets", files={"file": ("t.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")})
    assert r.status_code == 507 and r.json()["detail"][0]["loc"] == ["data_dir"], r.text
    assert not any((data / "assets").iterdir()) if (data / "assets").exists() else True
    assert JobQueue(redis_server.client()).bytes_used("") == 0


def test_expired_calibrations_and_evaluations_give_their_bytes_back(redis_server, tmp_path):
    import time

    from shadowgt.task import INPUT_DIR, TaskKind, TaskStore

    redis_server.client().flushall()
    tasks = TaskStore(redis_server.client(), tmp_path / "data")
    q = JobQueue(redis_server.client())
    ids = {}
    for kind in TaskKind:
        ids[kind] = tasks.reserve(kind, "o1", 5, "limit")
        folder = tasks.folder(kind, ids[kind])
        (folder / INPUT_DIR).mkdir(parents=True)
        (folder / INPUT_DIR / "x.bin").write_bytes(b"x" * 1000)
        assert tasks.charge(kind, ids[kind], "o1") == 1000
    assert q.bytes_used("o1") == 1000 * len(TaskKind)  # calibrations, evaluations and fits
    assert sum(tasks.prune_old(kind) for kind in TaskKind) == 0, "not expired yet"
    assert sum(tasks.prune_old(kind, now_s=time.time() + 8 * 86400) for kind in TaskKind) == len(TaskKind)
    assert q.bytes_used("o1") == 0
    assert not any(tasks.folder(kind, ids[kind]).exists() for kind in TaskKind)
