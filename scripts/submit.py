"""Submit a request to a running shadowgt API, wait for it, download the archive.

    python3 scripts/submit.py examples/paper_cylinder.json --api http://127.0.0.1:8000 --out out/
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import httpx


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("request")
    p.add_argument("--api", default="http://127.0.0.1:8000")
    p.add_argument("--out", default="out")
    p.add_argument("--timeout-s", type=float, default=3600)
    a = p.parse_args()
    with httpx.Client(base_url=a.api, timeout=60) as c:
        deadline = time.monotonic() + 60
        while True:
            try:
                if c.get("/healthz").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                print("the API did not come up", file=sys.stderr)
                return 1
            time.sleep(0.5)
        r = c.post("/v1/jobs", json=json.loads(Path(a.request).read_text()))
        if r.status_code != 202:
            print(f"rejected ({r.status_code}): {r.text}", file=sys.stderr)
            return 2
        job = r.json()
        print(f"job {job['id']} accepted", file=sys.stderr)
        deadline = time.monotonic() + a.timeout_s
        while True:
            st = c.get(job["status_url"]).json()
            print(f"\r{st['status']}: {st['frames_done']}/{st['frames_total']} frames, {st['frames_failed']} failed  ",
                  end="", file=sys.stderr)
            if st["status"] in ("finished", "failed", "canceled"):
                break
            if time.monotonic() > deadline:
                print("\ntimed out", file=sys.stderr)
                return 1
            time.sleep(1)
        print(file=sys.stderr)
        out = Path(a.out) / f"shadowgt-{job['id']}.zip"
        out.parent.mkdir(parents=True, exist_ok=True)
        with c.stream("GET", f"{job['status_url']}/archive.zip") as resp, open(out, "wb") as f:
            for chunk in resp.iter_bytes():
                f.write(chunk)
        print(f"archive: {out.resolve()}")
        return 0 if st["status"] == "finished" else 3


if __name__ == "__main__":
    sys.exit(main())
