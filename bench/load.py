"""Load test: many clients submit, poll and download at once while workers render.

Loopback only, bounded in count and time. Starts its own redis-server, API and
workers; each client has its own API key, submits small jobs, polls their
status until they end, downloads the archive and checks it: every frame
exactly once. Reports requests per second and status-endpoint latency.

    python3 bench/load.py [--clients 50] [--jobs-per-client 1] [--workers 2] [--time-limit-s 600]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import publish  # noqa: E402
from shadowgt.stack import free_port, start_local_redis  # noqa: E402

JOB = {
    "location": {"latitude_deg": 20.57, "longitude_deg": -100.37, "elevation_m": 1857, "timezone": "America/Mexico_City"},
    "time": {"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:05:00", "step_s": 60},
    "camera": {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 128, "height_px": 96},
    "scene": {"objects": [{"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0}]},
    "output": {"mask_method": "exact", "images": False},
}
FRAMES_PER_JOB = 6
POLL_INTERVAL_S = 0.25


def percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))] if s else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--jobs-per-client", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--time-limit-s", type=float, default=600)
    ap.add_argument("--json", default=None, help="write the results here too")
    a = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="shadowgt-load-"))
    redis_proc, url = start_local_redis(tmp)
    keys = [f"load-key-{i:03d}" for i in range(a.clients)]
    env = dict(os.environ, REDIS_URL=url, SHADOWGT_DATA_DIR=str(tmp / "data"), SHADOWGT_API_KEYS=",".join(keys),
               PYTHONPATH=str(ROOT))
    port = free_port()
    procs = [subprocess.Popen([sys.executable, "-m", "shadowgt.cli", "worker"], env=env, cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(a.workers)]
    procs.append(subprocess.Popen([sys.executable, "-m", "shadowgt.cli", "api", "--port", str(port)], env=env, cwd=ROOT,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while True:
        try:
            if httpx.get(base + "/healthz", timeout=2).status_code == 200:
                break
        except httpx.TransportError:
            pass
        if time.monotonic() > deadline:
            raise SystemExit("the API did not come up")
        time.sleep(0.2)

    lock = threading.Lock()
    status_latency: list[float] = []
    counts = {"requests": 0, "errors_5xx": 0, "other_errors": 0}
    outcomes: list[dict] = []
    stop_at = time.monotonic() + a.time_limit_s

    def client(key: str) -> None:
        h = {"X-API-Key": key}
        with httpx.Client(base_url=base, headers=h, timeout=60) as c:
            for _ in range(a.jobs_per_client):
                r = c.post("/v1/jobs", json=JOB)
                with lock:
                    counts["requests"] += 1
                if r.status_code != 202:
                    with lock:
                        counts["errors_5xx" if r.status_code >= 500 else "other_errors"] += 1
                        outcomes.append({"id": None, "status": f"rejected {r.status_code}"})
                    continue
                job = r.json()
                st = None
                while time.monotonic() < stop_at:
                    t0 = time.perf_counter()
                    r = c.get(job["status_url"])
                    dt = time.perf_counter() - t0
                    with lock:
                        counts["requests"] += 1
                        status_latency.append(dt)
                        if r.status_code >= 500:
                            counts["errors_5xx"] += 1
                    if r.status_code == 200 and r.json()["status"] in ("finished", "failed", "canceled"):
                        st = r.json()
                        break
                    time.sleep(POLL_INTERVAL_S)
                if st is None:
                    with lock:
                        outcomes.append({"id": job["id"], "status": "unfinished at the time limit"})
                    continue
                z = c.get(job["status_url"] + "/archive.zip")
                with lock:
                    counts["requests"] += 1
                names = zipfile.ZipFile(io.BytesIO(z.content)).namelist()
                masks = [n for n in names if n.startswith("masks/")]
                with lock:
                    outcomes.append({"id": job["id"], "status": st["status"], "frames_done": st["frames_done"],
                                     "masks": len(masks), "unique": len(set(names)) == len(names)})

    t_start = time.monotonic()
    threads = [threading.Thread(target=client, args=(k,)) for k in keys]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=max(1.0, stop_at - time.monotonic() + 60))
    elapsed = time.monotonic() - t_start

    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
    redis_proc.terminate()

    expected = a.clients * a.jobs_per_client
    finished_ok = [o for o in outcomes if o["status"] == "finished" and o["frames_done"] == FRAMES_PER_JOB
                   and o["masks"] == FRAMES_PER_JOB and o["unique"]]
    lost = expected - len(finished_ok)
    duplicated = sum(1 for o in outcomes if o.get("unique") is False or o.get("masks", 0) > FRAMES_PER_JOB)
    result = {
        "clients": a.clients,
        "jobs": expected,
        "workers": a.workers,
        "frames_per_job": FRAMES_PER_JOB,
        "elapsed_s": round(elapsed, 1),
        "requests": counts["requests"],
        "requests_per_s": round(counts["requests"] / elapsed, 1),
        "status_p50_ms": round(1000 * statistics.median(status_latency), 1) if status_latency else None,
        "status_p99_ms": round(1000 * percentile(status_latency, 99), 1) if status_latency else None,
        "errors_5xx": counts["errors_5xx"],
        "other_errors": counts["other_errors"],
        "jobs_finished_complete": len(finished_ok),
        "jobs_lost": lost,
        "jobs_duplicated": duplicated,
        "load_average": os.getloadavg(),
    }
    publish(result, json_path=a.json, printed=json.dumps(result, indent=2))
    return 0 if lost == 0 and duplicated == 0 and counts["errors_5xx"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
