"""Issue 14 item 6: what one big request costs the API, and whether /healthz keeps answering.

Starts a redis-server and one API process (``shadowgt api``, no workers) from the checkout
given by ``--root`` (default: this one), posts the issue's payload (2,000 prisms × 256
vertices, about 8.2 MB) while a thread times ``GET /healthz`` every 0.1 s, then times
``GET /v1/jobs``, ``GET /v1/jobs/{id}/frames`` and a second ``POST``; prints one JSON line.

    python3 scripts/measure_big_request.py [--root /work/main] [--prisms 2000] [--vertices 256]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

HERE = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(HERE))

from tests.conftest import make_request  # noqa: E402
from tests.stack import RedisServer, free_port, stop_process, wait_for  # noqa: E402


def _up(port: int) -> bool:
    try:
        return httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code < 500
    except httpx.TransportError:
        return False


def payload(prisms: int, vertices: int) -> bytes:
    req = make_request()
    objects = []
    for k in range(prisms):
        cx, cy = 10.0 * (k % 50), 10.0 * (k // 50) + 20.0
        ring = [[round(cx + 3 * math.cos(2 * math.pi * i / vertices), 2), round(cy + 3 * math.sin(2 * math.pi * i / vertices), 2)]
                for i in range(vertices)]
        objects.append({"type": "prism", "footprint_m": ring, "height_m": 5.0})
    req["scene"]["objects"] = objects
    req["time"]["end"] = req["time"]["start"]  # one frame: planning is not what is measured
    return json.dumps(req, separators=(",", ":")).encode()


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", default=str(HERE))
    ap.add_argument("--prisms", type=int, default=2000)
    ap.add_argument("--vertices", type=int, default=256)
    args = ap.parse_args()
    # SIGTERM (timeout, Ctrl-C from a wrapper) must still stop the API and redis-server it started.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    body = payload(args.prisms, args.vertices)
    tmp = Path(tempfile.mkdtemp(prefix="shadowgt-big-"))
    redis = RedisServer(tmp / "redis")
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWGT_")}
    env.update(REDIS_URL=redis.url, SHADOWGT_DATA_DIR=str(tmp / "data"), PYTHONPATH=args.root)
    # python -m puts the working directory first on sys.path: run the API from the checkout measured.
    api = subprocess.Popen([sys.executable, "-m", "shadowgt.cli", "api", "--port", str(port)], env=env, cwd=args.root,
                           stdout=open(tmp / "api.log", "ab"), stderr=subprocess.STDOUT, start_new_session=True)
    wait_for(lambda: _up(port), 60, what="the API")
    base = f"http://127.0.0.1:{port}"
    out = {"root": args.root, "body_bytes": len(body), "prisms": args.prisms, "vertices": args.vertices}
    try:
        with httpx.Client(base_url=base, timeout=600) as c:
            c.get("/healthz")
            out["rss_before_mb"] = round(rss_mb(api.pid), 1)
            stop = threading.Event()
            waits: list[float] = []

            def poll():
                with httpx.Client(base_url=base, timeout=600) as h:
                    while not stop.is_set():
                        t = time.monotonic()
                        h.get("/healthz")
                        waits.append(time.monotonic() - t)
                        time.sleep(0.1)

            th = threading.Thread(target=poll)
            th.start()
            t = time.monotonic()
            r = c.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
            out["post_s"] = round(time.monotonic() - t, 2)
            out["post_status"] = r.status_code
            time.sleep(0.3)
            stop.set()
            th.join()
            out["healthz_max_s"] = round(max(waits), 3)
            out["healthz_calls"] = len(waits)
            out["rss_after_post_mb"] = round(rss_mb(api.pid), 1)
            job = r.json()["id"]
            for name, path in (("list_s", "/v1/jobs"), ("frames_s", f"/v1/jobs/{job}/frames"),
                               ("status_s", f"/v1/jobs/{job}"), ("mask_404_s", f"/v1/jobs/{job}/frames/0/mask.png")):
                t = time.monotonic()
                c.get(path)
                out[name] = round(time.monotonic() - t, 3)
            t = time.monotonic()
            r2 = c.post("/v1/jobs", json=make_request())
            out["second_small_post_s"] = round(time.monotonic() - t, 3)
            out["rss_end_mb"] = round(rss_mb(api.pid), 1)
    finally:
        stop_process(api)
        redis.stop()
    out["loadavg_1min"] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
