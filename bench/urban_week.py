"""The paper's urban week, really run (issue 15, item 3): every frame of examples/urban_block.json
(17,640 at 512×384, 37 objects) end to end through a real stack (redis-server, 2 workers, the
API), images on; wall time from the POST to ``finished``, frames/s, peak memory of the API, the
workers (with their RQ work horses) and their POV-Ray processes, Redis's peak, and the size of
what the job stored. The mask method is the service's default, ``exact`` (the example asks for
the paper's ``difference``, whose image pair keeps rendering directly: ``--method difference``).

Writes a section between markers into docs/BENCHMARKS.md and docs/urban_week.json.

    python3 bench/urban_week.py [--quick] [--method exact|difference] [--out docs]
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import hms, load_example, log, machine_info, md_table, publish, scratch  # noqa: E402
from bench.stack import Stack, run_job  # noqa: E402

BEGIN, END = "<!-- urban:begin -->", "<!-- urban:end -->"
TARGET_MIN = 15.0


class PeakMemory:
    """Samples the resident memory of the stack's processes every ``interval_s``: the API, each
    worker with its Python descendants (RQ's work horse), and all their POV-Ray processes."""

    def __init__(self, api_pid: int, worker_pids: list[int], interval_s: float = 0.5):
        self.api_pid, self.worker_pids, self.interval_s = api_pid, worker_pids, interval_s
        self.peak = {"api_mb": 0.0, "worker_mb": 0.0, "povray_mb": 0.0, "povray_processes": 0}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()

    @staticmethod
    def _rss(p: psutil.Process) -> float:
        try:
            return p.memory_info().rss / 2**20
        except psutil.Error:
            return 0.0

    def _run(self):
        while not self._stop.is_set():
            try:
                self.peak["api_mb"] = max(self.peak["api_mb"], self._rss(psutil.Process(self.api_pid)))
            except psutil.Error:
                pass
            pov_mb, pov_n = 0.0, 0
            for pid in self.worker_pids:
                try:
                    w = psutil.Process(pid)
                    kids = w.children(recursive=True)
                except psutil.Error:
                    continue
                py = self._rss(w) + sum(self._rss(k) for k in kids if "povray" not in _name(k))
                self.peak["worker_mb"] = max(self.peak["worker_mb"], py)
                pov = [k for k in kids if "povray" in _name(k)]
                pov_mb += sum(self._rss(k) for k in pov)
                pov_n += len(pov)
            self.peak["povray_mb"] = max(self.peak["povray_mb"], pov_mb)
            self.peak["povray_processes"] = max(self.peak["povray_processes"], pov_n)
            self._stop.wait(self.interval_s)


def _name(p: psutil.Process) -> str:
    try:
        return p.name()
    except psutil.Error:
        return ""


def du(path: Path) -> tuple[int, int]:
    size = files = 0
    for f in path.rglob("*"):
        if f.is_file():
            size += f.stat().st_size
            files += 1
    return size, files


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="one afternoon hour only")
    ap.add_argument("--method", default="exact", choices=["exact", "difference"])
    ap.add_argument("--out", default="docs")
    a = ap.parse_args()
    req = load_example("urban_block.json")
    req["output"] = {"mask_method": a.method, "images": True}
    if a.quick:
        req["time"]["end"] = "2011-10-27T10:09:59"
    info = machine_info()
    load0 = os.getloadavg()
    with scratch("shadowgt-urban-") as d:
        with Stack(d, workers=2) as st:
            api_pid = st.procs[-1].pid
            workers = [p.pid for p in st.procs[:-1]]
            log(f"urban week: submitting {req['time']} ({a.method} + images) to the stack")
            t0 = time.time()
            with PeakMemory(api_pid, workers) as mem:
                last = [0.0]

                def progress(now, state):
                    if now - last[0] >= 60:
                        last[0] = now
                        log(f"urban week: {now:.0f} s, {state['frames_done']:,} of {state['frames_total']:,} done, "
                            f"peak memory so far {mem.peak}")

                job = run_job(st.api, req, timeout_s=4 * 3600, poll_s=1.0, progress=progress)
            log(f"urban week: {job['status']} after {hms(job['wall_s'])}")
            import redis

            rinfo = redis.Redis.from_url(st.redis_url).info("memory")
            store = st.data_dir / "jobs" / job["id"]
            size, files = du(store)
            sizes = {sub: du(store / sub)[0] for sub in ("masks", "images", "shadowless", "cache")}
    res = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(t0)), "machine": info, "load_start": load0,
           "load_end": os.getloadavg(), "method": a.method, "job": job, "fps": job["frames_done"] / job["wall_s"],
           "memory": mem.peak, "redis_peak_mb": rinfo["used_memory_peak"] / 2**20, "data_bytes": size,
           "data_files": files, "data_bytes_by_folder": sizes, "quick": a.quick,
           "render_processes_per_worker": int(os.environ.get("SHADOWGT_RENDER_PROCESSES", 0)) or None}
    out = ROOT / a.out
    publish(res, markdown(res), json_path=out / "urban_week.json", page=out / "BENCHMARKS.md", markers=(BEGIN, END))
    return 0 if job["status"] == "finished" else 1


def markdown(res: dict) -> str:
    j, m = res["job"], res["memory"]
    gb = res["data_bytes"] / 1e9
    minutes = j["wall_s"] / 60
    rows = [
        ["frames", f"{j['frames_total']:,} ({j['frames_done']:,} done, {j['frames_failed']} failed), status {j['status']}"],
        ["wall, POST → finished", f"**{hms(j['wall_s'])}** (target ≤ {TARGET_MIN:g} min: "
                                  f"**{'yes' if minutes <= TARGET_MIN else 'NO'}**); POST answered in {j['accepted_s']:.2f} s, "
                                  f"first frame after {j['first_frame_s']:.1f} s"],
        ["frames/s", f"{res['fps']:.2f}"],
        ["peak RSS, API", f"{m['api_mb']:.0f} MB"],
        ["peak RSS, a worker with its work horse", f"{m['worker_mb']:.0f} MB"],
        ["peak RSS, all POV-Ray processes at once", f"{m['povray_mb']:.0f} MB ({m['povray_processes']} processes at most)"],
        ["Redis, used_memory_peak", f"{res['redis_peak_mb']:.1f} MB"],
        ["data stored", f"{gb:.2f} GB in {res['data_files']:,} files (masks {res['data_bytes_by_folder']['masks'] / 1e6:,.0f} MB, "
                        f"images {res['data_bytes_by_folder']['images'] / 1e6:,.0f} MB, shadowless "
                        f"{res['data_bytes_by_folder']['shadowless'] / 1e6:,.0f} MB, buffer cache "
                        f"{res['data_bytes_by_folder']['cache'] / 1e6:.1f} MB)"],
    ]
    lines = [BEGIN, "## J. The urban week, really run", "",
             f"Written by `python3 bench/urban_week.py` on {res['date_utc']} UTC, code at {res['machine']['git']} (load "
             f"average {res['load_start'][0]:.2f} at start, {res['load_end'][0]:.2f} at end, the stack's own POV-Ray "
             "processes included). examples/urban_block.json as it is (7 days × 10:00–17:00 every 10 s, 37 objects, 512×384), "
             f"mask method **{res['method']}** with images on"
             + (" (deferred shading)" if res["method"] == "exact" else " (the paper's pair, rendered directly)")
             + ", submitted once to a real stack (redis-server, 2 workers with the default POV-Ray processes each, the "
             "API), every frame rendered and stored; memory sampled every 0.5 s." + (" **Quick: one hour only.**" if res["quick"] else ""),
             "", md_table(["", ""], rows, "ll"), "", END]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
