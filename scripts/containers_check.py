"""The checks scripts/containers-test.sh runs against the containers: one job through the API,
its archive compared with what ``shadowgt render`` wrote on the host for the same request.

    python3 scripts/containers_check.py request --end 15:30 --width 160 --height 120 > req.json
    python3 scripts/containers_check.py job --api URL --request req.json --host-out DIR --work DIR \
        [--kill-worker PREFIX]

``job`` submits the request, waits for it (with ``--kill-worker``: SIGKILLs, through
``podman kill -s KILL``, the worker container named PREFIX* that is running POV-Ray once the
job is under way), downloads ``archive.zip`` and checks that the job finished with every frame
exactly once (counters, frame list and archive) and that every mask equals the host's pixel for
pixel. It prints one JSON line of figures and exits 1 on any difference.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import httpx
import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "paper_cylinder.json"
POLL_S = 0.2
JOB_TIMEOUT_S = 300.0
API_START_TIMEOUT_S = 90.0


def make_request(end: str, width_px: int, height_px: int, images: bool) -> dict:
    """The paper's cylinder sequence (June 23 2012 from 15:00, every 60 s) up to ``end`` local
    time, at a small image size."""
    req = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    req["time"]["end"] = f"2012-06-23T{end}:00"
    req["camera"].update(width_px=width_px, height_px=height_px)
    req["output"]["images"] = images
    return req


def wait_for_api(c: httpx.Client) -> None:
    deadline = time.monotonic() + API_START_TIMEOUT_S
    last = "no answer"
    while time.monotonic() < deadline:
        try:
            r = c.get("/healthz")
            if r.status_code == 200:
                return
            last = r.text
        except httpx.TransportError as e:
            last = repr(e)
        time.sleep(0.5)
    raise SystemExit(f"containers_check: the API is not healthy after {API_START_TIMEOUT_S:.0f} s: {last}")


def busy_worker(prefix: str) -> str | None:
    """A running container named ``prefix*`` with a povray process, or None."""
    names = subprocess.run(["podman", "ps", "--filter", f"name=^{prefix}", "--format", "{{.Names}}"],
                           capture_output=True, text=True, check=True).stdout.split()
    for name in sorted(names):
        top = subprocess.run(["podman", "top", name, "comm"], capture_output=True, text=True)
        if top.returncode == 0 and "povray" in top.stdout.split():
            return name
    return None


def mask_arrays(files: dict[str, bytes]) -> dict[str, np.ndarray]:
    return {name: np.asarray(Image.open(io.BytesIO(data))) for name, data in files.items()}


def compare_masks(host_dir: Path, archive: zipfile.ZipFile) -> dict:
    """Pixel and byte comparison of ``masks/`` in the archive with ``host_dir/masks``."""
    host = {p.name: p.read_bytes() for p in sorted((host_dir / "masks").glob("*.png"))}
    names = [n for n in archive.namelist() if n.startswith("masks/")]
    ours = {n.split("/", 1)[1]: archive.read(n) for n in names}
    problems = []
    if len(names) != len(set(names)):
        problems.append("the archive holds a mask twice")
    if set(host) != set(ours):
        problems.append(f"mask names differ: only on the host {sorted(set(host) - set(ours))[:5]}, "
                        f"only in the job {sorted(set(ours) - set(host))[:5]}")
    h, o = mask_arrays(host), mask_arrays(ours)
    differing = [n for n in sorted(set(h) & set(o)) if h[n].shape != o[n].shape or not np.array_equal(h[n], o[n])]
    if differing:
        problems.append(f"{len(differing)} masks differ from the host's, first {differing[:5]}")
    shadow_px = int(sum(int((a > 127).sum()) for a in o.values()))
    return {"masks": len(ours), "masks_pixel_identical": len(set(h) & set(o)) - len(differing),
            "masks_byte_identical": sum(host[n] == ours[n] for n in set(host) & set(ours)),
            "shadow_pixels_total": shadow_px, "problems": problems}


def run_job(api: str, request: dict, host_out: Path, work: Path, kill_prefix: str | None) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    figures: dict = {}
    with httpx.Client(base_url=api, timeout=60) as c:
        wait_for_api(c)
        t0 = time.monotonic()
        r = c.post("/v1/jobs", json=request)
        if r.status_code != 202:
            raise SystemExit(f"containers_check: the job was refused ({r.status_code}): {r.text}")
        job = r.json()
        killed = None
        deadline = t0 + JOB_TIMEOUT_S
        while True:
            st = c.get(job["status_url"]).json()
            if st["status"] in ("finished", "failed", "canceled"):
                break
            if kill_prefix and killed is None and 0 < st["frames_done"] < st["frames_total"]:
                victim = busy_worker(kill_prefix)
                if victim:
                    subprocess.run(["podman", "kill", "--signal", "KILL", victim], check=True, capture_output=True)
                    killed = {"container": victim, "frames_done_at_kill": st["frames_done"],
                              "at_s": round(time.monotonic() - t0, 2)}
                    print(f"containers_check: SIGKILLed {victim} at {st['frames_done']}/{st['frames_total']} frames",
                          file=sys.stderr)
            if time.monotonic() > deadline:
                raise SystemExit(f"containers_check: job {job['id']} not done after {JOB_TIMEOUT_S:.0f} s: {st}")
            time.sleep(POLL_S)
        figures["job_s"] = round(time.monotonic() - t0, 2)
        frames = c.get(f"{job['status_url']}/frames").json()
        resp = c.get(f"{job['status_url']}/archive.zip")
        resp.raise_for_status()
    (work / "archive.zip").write_bytes(resp.content)
    archive = zipfile.ZipFile(io.BytesIO(resp.content))
    problems = []
    if kill_prefix and killed is None:
        problems.append("no worker was killed mid-job (the job ended before one was seen rendering)")
    total = st["frames_total"]
    if st["status"] != "finished" or st["frames_done"] != total or st["frames_failed"] != 0:
        problems.append(f"job ended {st['status']} with {st['frames_done']} done, {st['frames_failed']} failed of {total}")
    indices = [f["index"] for f in frames]
    if sorted(indices) != list(range(total)) or any(f["status"] != "done" for f in frames):
        problems.append("the frame list does not hold every frame exactly once, done")
    table = list(csv.DictReader(io.StringIO(archive.read("frames.csv").decode())))
    if sorted(int(row["index"]) for row in table) != list(range(total)):
        problems.append("frames.csv does not hold every frame exactly once")
    host_table = list(csv.DictReader((host_out / "frames.csv").open(encoding="utf-8")))
    if [row["shadow_pixels"] for row in sorted(table, key=lambda r: int(r["index"]))] != \
            [row["shadow_pixels"] for row in sorted(host_table, key=lambda r: int(r["index"]))]:
        problems.append("frames.csv's shadow_pixels differ from the host's")
    cmp = compare_masks(host_out, archive)
    problems += cmp.pop("problems")
    if killed:
        # Whether the engine brought the killed container back (restart: unless-stopped).
        killed["restarts"] = int(subprocess.run(
            ["podman", "inspect", "--format", "{{.RestartCount}}", killed["container"]],
            capture_output=True, text=True).stdout.strip() or -1)
    figures.update(job=job["id"], frames=total, frames_done=st["frames_done"], frames_failed=st["frames_failed"],
                   killed=killed, **cmp, problems=problems)
    return figures


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="action", required=True)
    rq = sub.add_parser("request", help="print a cylinder request")
    rq.add_argument("--end", default="15:30", help="local end time HH:MM (inclusive, every 60 s from 15:00)")
    rq.add_argument("--width", type=int, default=160)
    rq.add_argument("--height", type=int, default=120)
    rq.add_argument("--no-images", action="store_true")
    jb = sub.add_parser("job", help="run a request through the API and compare it with a host render")
    jb.add_argument("--api", required=True)
    jb.add_argument("--request", required=True)
    jb.add_argument("--host-out", required=True, help="what `shadowgt render` wrote for the same request")
    jb.add_argument("--work", required=True)
    jb.add_argument("--kill-worker", metavar="PREFIX", help="SIGKILL a busy worker container named PREFIX* mid-job")
    a = p.parse_args(argv)
    if a.action == "request":
        print(json.dumps(make_request(a.end, a.width, a.height, not a.no_images), indent=2))
        return 0
    figures = run_job(a.api, json.loads(Path(a.request).read_text(encoding="utf-8")), Path(a.host_out),
                      Path(a.work), a.kill_worker)
    print(json.dumps(figures))
    for problem in figures["problems"]:
        print(f"containers_check: {problem}", file=sys.stderr)
    return 1 if figures["problems"] else 0


if __name__ == "__main__":
    sys.exit(main())
