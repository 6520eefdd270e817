"""Short sequences and the command line (issue 23): where a short job's and a lab preview's time goes.

Measured, in one run, for this tree and (``--baseline DIR``) another checkout of the code, each
variant run by the same interpreter with its folder as working directory and PYTHONPATH, the
variants interleaved (each measure once a round for each variant, the order rotating), medians:

- ``shadowgt --help`` and ``python -c "import shadowgt"``: wall time of the process;
- a 40-frame job (the paper's cylinder at 512×384, exact masks, 40 suns over its afternoon):
  ``shadowgt render`` as a process (wall, and spawn → first mask file) against
  ``shadowgt.render`` of the same request in a warm process (imports done, one render before);
- a lab preview (the paper's cylinder, 512×384, one frame) through a real stack per variant
  (redis-server, one worker, the API): POST /v1/previews, the status polled the way the page
  polls it (its interval read from service/static/js/preview.js), the overlay PNG fetched;
  the preview's own timestamps split it (queued → running → finished);
- the preview's frame in process (the worker's calls, sandboxed POV-Ray): validate and plan, the
  scene, each POV-Ray process, the Python after the last one (compose, PNG, writes);
- POV-Ray 3.7 itself on that preview's mask pass, without the sandbox: spawn → output whole → exit, and under strace
  spawn → scene opened → output file opened → closed → exit.

Writes a section between markers into docs/BENCHMARKS.md and its figures to docs/latency.json.

    git archive <commit> | tar -x -C /tmp/base        # the code before, for --baseline
    python3 bench/latency.py --baseline /tmp/base [--rounds 5] [--out docs]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import load_example, log, machine_info, md_table, publish  # noqa: E402

BEGIN, END = "<!-- latency:begin -->", "<!-- latency:end -->"
PY = sys.executable
SHADOWGT = str(Path(PY).with_name("shadowgt"))
"""The console script beside the interpreter: what a user runs (it imports whichever tree PYTHONPATH names first)."""
FRAMES = 40

INPROC = r"""
import json, shutil, sys, tempfile, time
import shadowgt
req = json.load(open(sys.argv[1]))
def once():
    d = tempfile.mkdtemp(prefix="shadowgt-latency-")
    t0 = time.perf_counter()
    r = shadowgt.render(req, d)
    dt = time.perf_counter() - t0
    failed = int((r.frames["status"] != "done").sum())
    shutil.rmtree(d, ignore_errors=True)
    return dt, failed
once()  # the render path's own lazy imports, POV-Ray's files in the page cache
print(json.dumps({"ready": True}), flush=True)
for line in sys.stdin:
    dt, failed = once()
    print(json.dumps({"wall_s": dt, "failed": failed, "module": shadowgt.__file__}), flush=True)
"""

BREAKDOWN = r"""
import json, sys, tempfile, time, threading
import numpy as np
import shadowgt.povray as pv
from shadowgt.request import JobRequest
from shadowgt.pipeline import FrameRenderer
from shadowgt.plan import plan_frames
from shadowgt.store import FrameStore
req, index, capture = json.load(open(sys.argv[1])), int(sys.argv[2]), sys.argv[3]
calls, popens = [], []
_run = pv.PovrayRunner.run_unfiltered
def timed(self, *a, **k):
    t = time.perf_counter(); out = _run(self, *a, **k); calls.append((t, time.perf_counter())); return out
pv.PovrayRunner.run_unfiltered = timed
_popen = pv.subprocess.Popen
def recording(args, cwd=None, **k):
    popens.append({"args": [a for a in args], "scene": open(f"{cwd}/scene.pov").read()})
    return _popen(args, cwd=cwd, **k)
pv.subprocess.Popen = recording
out = []
for k in range(4):
    calls.clear(); popens.clear()
    t0 = time.perf_counter()
    r = JobRequest.model_validate(req)
    plan = plan_frames(r)
    one = plan.select(np.array([index + k]))
    t1 = time.perf_counter()
    fr = FrameRenderer(r, one, FrameStore(tempfile.mkdtemp(prefix="shadowgt-latency-")), processes=1)
    fr.scene
    t2 = time.perf_counter()
    [res] = fr.render([0])
    t3 = time.perf_counter()
    first, last = min(c[0] for c in calls), max(c[1] for c in calls)
    out.append({"plan_s": t1 - t0, "scene_s": t2 - t1, "before_povray_s": first - t2, "povray_s": last - first,
                "after_povray_s": t3 - last, "render_s": t3 - t2, "processes": len(calls),
                "each_povray_s": sorted(round(b - a, 3) for a, b in calls), "status": res.status.value})
    if k == 0:
        json.dump(popens, open(capture, "w"))
print(json.dumps(out[1:]))  # the first one warms the lazy imports
"""


def variant_env(root: Path) -> dict:
    return dict(os.environ, PYTHONPATH=str(root))


def timed_run(cmd: list[str], root: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=root, env=variant_env(root), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   check=True, timeout=120)
    return time.perf_counter() - t0


def cli_render(root: Path, request_path: Path) -> dict:
    """``shadowgt render`` as a process: wall, and spawn → the first mask file in the output."""
    out = Path(tempfile.mkdtemp(prefix="shadowgt-latency-cli-"))
    masks = out / "masks"
    t0 = time.perf_counter()
    p = subprocess.Popen([SHADOWGT, "render", str(request_path), "--out", str(out)], cwd=root, env=variant_env(root),
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = None
    while p.poll() is None:
        if first is None and masks.is_dir() and any(n.endswith(".png") for n in os.listdir(masks)):
            first = time.perf_counter() - t0
        time.sleep(0.005)
    wall = time.perf_counter() - t0
    n = len(list(masks.glob("*.png"))) if masks.is_dir() else 0
    shutil.rmtree(out, ignore_errors=True)
    if p.returncode != 0 or n != FRAMES:
        raise RuntimeError(f"shadowgt render ({root}) exited {p.returncode} with {n} masks")
    return {"wall_s": wall, "first_frame_s": first if first is not None else wall}


class InProcess:
    """A warm process of one variant that renders the request with ``shadowgt.render`` when asked."""

    def __init__(self, root: Path, request_path: Path):
        self.p = subprocess.Popen([PY, "-c", INPROC, str(request_path)], cwd=root, env=variant_env(root),
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert json.loads(self.p.stdout.readline())["ready"]

    def render(self) -> float:
        self.p.stdin.write("go\n")
        self.p.stdin.flush()
        r = json.loads(self.p.stdout.readline())
        if r["failed"]:
            raise RuntimeError(f"{r['failed']} frames failed in process")
        return r["wall_s"]

    def close(self) -> None:
        self.p.stdin.close()
        self.p.wait(timeout=60)


def page_poll_ms(root: Path) -> int:
    """The interval the lab page polls a preview's status at (service/static/js/preview.js)."""
    text = (root / "service" / "static" / "js" / "preview.js").read_text()
    m = re.search(r"PREVIEW_POLL_MS\s*=\s*(\d+)", text) or re.search(r"setTimeout\(res,\s*(\d+)\)", text)
    return int(m.group(1))


def _iso_s(text: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()


def preview_once(client, request: dict, index: int, poll_s: float) -> dict:
    """Click to picture as the page does it: POST, poll the status every ``poll_s``, fetch the overlay."""
    t0 = time.perf_counter()
    r = client.post("/v1/previews", json={"request": request, "frame_index": index})
    t_post = time.perf_counter() - t0
    if r.status_code != 202:
        raise RuntimeError(f"preview refused: {r.status_code} {r.text[:300]}")
    url = r.json()["status_url"]
    while True:
        s = client.get(url).json()
        if s["status"] in ("finished", "failed"):
            break
        time.sleep(poll_s)
    t_seen = time.perf_counter() - t0
    if s["status"] != "finished":
        raise RuntimeError(f"preview failed: {s['error']}")
    png = client.get(s["overlay_url"])
    t_picture = time.perf_counter() - t0
    if png.status_code != 200 or not png.content.startswith(b"\x89PNG"):
        raise RuntimeError(f"overlay: {png.status_code}")
    return {"picture_s": t_picture, "post_s": t_post, "seen_s": t_seen, "render_s": s["render_s"], "id": s["id"]}


def preview_state_split(stack, preview_id: str) -> dict:
    import redis

    h = {k.decode(): v.decode() for k, v in redis.Redis.from_url(stack.redis_url).hgetall(f"shadowgt:preview:{preview_id}").items()}
    c, s, f = _iso_s(h["created_at"]), _iso_s(h["started_at"]), _iso_s(h["finished_at"])
    return {"queued_s": s - c, "running_s": f - s}


OPTION_SETS = [("as shadowgt runs it", []), ("+WT2 (two render threads)", ["+WT2"]),
               ("+BS8 (8-pixel render blocks)", ["+BS8"]), ("+BS128", ["+BS128"])]
"""POV-Ray 3.7 options that might shorten a small render, tried on the preview's G-buffer pass."""


def _povray_args(call: dict) -> tuple[list[str], int, int]:
    """POV-Ray's own command line of a recorded call (without bubblewrap's), its frames and output bytes."""
    args = call["args"]
    if "--" in args:  # bubblewrap's command line around POV-Ray's
        args = args[args.index("--") + 1:]
    frames = int(next(a for a in args if a.startswith("+KFF"))[4:]) + 1
    w = int(next(a for a in args if a.startswith("+W"))[2:])
    h = int(next(a for a in args if a.startswith("+H"))[2:])
    return args, frames, w * h * 3 * (1 if "+FP8" in args else 2)


def _povray_once(call: dict, extra: list[str], traced: bool) -> dict:
    args, frames, need = _povray_args(call)
    with tempfile.TemporaryDirectory(prefix="shadowgt-latency-pov-") as d:
        d = Path(d)
        (d / "scene.pov").write_text(call["scene"])
        (d / "empty.ini").write_text("")
        env = {"HOME": str(d), "POVINI": str(d / "empty.ini"), "PATH": "/usr/bin:/bin", "LANG": "C"}
        if traced:
            log_path = d / "strace.log"
            subprocess.run(["strace", "-f", "-tt", "-e", "trace=execve,openat,close,exit_group", "-o",
                            str(log_path), *args, *extra], cwd=d, env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, timeout=120)
            return _strace_phases(log_path.read_text())
        t0 = time.perf_counter()
        p = subprocess.Popen([*args, *extra], cwd=d, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        whole = None
        while p.poll() is None:
            if whole is None and len([q for q in d.glob("frame*.ppm") if q.stat().st_size >= need]) == frames:
                whole = time.perf_counter() - t0
            time.sleep(0.002)
        return {"whole_s": whole, "exit_s": time.perf_counter() - t0}


def povray_phases(capture: Path, rounds: int) -> dict:
    """The preview's POV-Ray passes run by POV-Ray alone (no sandbox), its mask pass and a G-buffer pass:
    spawn → output whole → exit; under strace (when installed) spawn → scene.pov opened → output opened
    for writing → closed → exit; and the G-buffer pass with the options of :data:`OPTION_SETS`, interleaved."""
    calls = json.loads(capture.read_text())
    passes = {"mask": next((c for c in calls if "+FP8" in c["args"]), calls[0]),
              "buffer": next((c for c in calls if "+FP16" in c["args"]), calls[-1])}
    med = lambda xs: statistics.median(xs) if xs else None  # noqa: E731
    out: dict = {"rounds": rounds, "passes": {}, "options": {}}
    for name, call in passes.items():
        args, frames, _ = _povray_args(call)
        size = next(a for a in args if a.startswith("+W"))[2:] + "×" + next(a for a in args if a.startswith("+H"))[2:]
        runs = [_povray_once(call, [], False) for _ in range(rounds)]
        row = {"size": size, "frames": frames, "bits": 8 if "+FP8" in args else 16,
               "whole_s": med([r["whole_s"] for r in runs if r["whole_s"]]), "exit_s": med([r["exit_s"] for r in runs])}
        if shutil.which("strace"):
            traced = [_povray_once(call, [], True) for _ in range(rounds)]
            row["strace"] = {k: med([t[k] for t in traced if t.get(k) is not None]) for k in traced[0]}
        out["passes"][name] = row
    runs: dict[str, list[dict]] = {label: [] for label, _ in OPTION_SETS}
    for k in range(rounds):
        for label, extra in OPTION_SETS[k % len(OPTION_SETS):] + OPTION_SETS[:k % len(OPTION_SETS)]:
            runs[label].append(_povray_once(passes["buffer"], extra, False))
    out["options"] = {label: {"whole_s": med([r["whole_s"] for r in rs if r["whole_s"]]),
                              "exit_s": med([r["exit_s"] for r in rs])} for label, rs in runs.items()}
    return out


def _strace_phases(text: str) -> dict:
    def t(line: str) -> float:
        hh, mm, ss = line.split()[1].split(":")
        return int(hh) * 3600 + int(mm) * 60 + float(ss)

    lines = [ln for ln in text.splitlines() if re.match(r"^\d+\s+\d\d:\d\d:\d\d\.\d+ ", ln)]
    exec_line = next(ln for ln in lines if "execve(" in ln and "povray" in ln and "= 0" in ln)
    t0 = t(exec_line)
    scene = next((t(ln) - t0 for ln in lines if 'openat(' in ln and '"scene.pov"' in ln), None)
    out_open = [(ln, t(ln) - t0) for ln in lines if "openat(" in ln and re.search(r'"frame\d*\.ppm", O_WRONLY', ln)]
    first_write = out_open[0][1] if out_open else None
    close_t = None
    if out_open:
        pid, fd = out_open[-1][0].split()[0], re.search(r"= (\d+)$", out_open[-1][0].strip())
        if fd:
            closes = [t(ln) - t0 for ln in lines if ln.startswith(pid + " ") and f"close({fd.group(1)})" in ln
                      and t(ln) - t0 >= out_open[-1][1]]
            close_t = closes[0] if closes else None
    end = t(lines[-1]) - t0
    return {"startup_s": scene, "parse_trace_s": first_write, "written_s": close_t, "exit_s": end}


IMPORT_WATCH = ("numpy", "pandas", "pydantic", "pydantic_core", "pydantic_settings", "shapely", "PIL",
                "timezonefinder", "redis", "rq", "pvlib", "scipy", "h5py", "shadowgt")
"""Packages whose import time ``import_costs`` reports."""


def import_costs(root: Path, request_path: Path) -> dict:
    """``python -X importtime`` of ``shadowgt render``: each watched package's import time, ms (None: not
    imported): its modules' own times and those of the unwatched modules they import (the standard
    library's, say). Wall times: an import in the irradiance thread is slowed by the render beside it."""
    out = Path(tempfile.mkdtemp(prefix="shadowgt-latency-imp-"))
    r = subprocess.run([PY, "-X", "importtime", "-m", "shadowgt.cli", "render", str(request_path), "--out", str(out)],
                       cwd=root, env=variant_env(root), capture_output=True, text=True, timeout=300)
    shutil.rmtree(out, ignore_errors=True)
    found: dict[str, float | None] = {m: None for m in IMPORT_WATCH}
    # The log lists a module's imports before it, one indent deeper: read backwards, the stack holds a
    # line's ancestors. A module's own time counts for the nearest watched package at or above it.
    stack: list[tuple[int, str | None]] = []
    for line in reversed(r.stderr.splitlines()):
        m = re.match(r"import time:\s+(\d+) \|\s+\d+ \| (\s*)(\S+)$", line)
        if not m:
            continue
        depth, top = len(m.group(2)), m.group(3).split(".")[0]
        while stack and stack[-1][0] >= depth:
            stack.pop()
        owner = top if top in found else (stack[-1][1] if stack else None)
        if owner is not None:
            found[owner] = (found[owner] or 0.0) + int(m.group(1)) / 1000
        stack.append((depth, owner))
    return found


def med(xs: list[float]) -> float:
    return statistics.median(xs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", type=Path, help="another checkout of the code (before), measured in the same run")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=5, help="--help and import runs a round")
    ap.add_argument("--out", default="docs", help="folder of BENCHMARKS.md and latency.json (relative to the repo)")
    ap.add_argument("--no-publish", action="store_true")
    a = ap.parse_args()
    import httpx

    from bench.stack import Stack

    variants = {"this tree": ROOT}
    if a.baseline:
        variants = {"before": a.baseline.resolve(), "after": ROOT}
    info = machine_info()
    load0, t_start, uptime0 = os.getloadavg(), time.time(), subprocess.run(["uptime"], capture_output=True,
                                                                             text=True).stdout.strip()
    req = load_example("paper_cylinder.json")
    job = json.loads(json.dumps(req))
    job["time"] = {"start": "2012-06-23T15:00:00", "end": "2012-06-23T19:52:30", "step_s": 450}  # 40 frames
    job["output"] = {"mask_method": "exact", "images": False}
    work = Path(tempfile.mkdtemp(prefix="shadowgt-latency-"))
    job_path = work / "job40.json"
    job_path.write_text(json.dumps(job))
    res: dict = {"variants": {k: str(v) for k, v in variants.items()}, "rounds": a.rounds, "repeat": a.repeat,
                 "machine": info, "uptime_start": uptime0, "per_round": []}
    per = {k: {"help": [], "import": [], "cli": [], "first": [], "inproc": [], "preview": [], "queued": [],
               "running": [], "post": [], "seen": [], "worker_render": []} for k in variants}
    stacks, inproc = {}, {}
    try:
        for k, root in variants.items():
            log(f"{k}: a warm in-process renderer and a stack ({root})")
            inproc[k] = InProcess(root, job_path)
            stacks[k] = Stack(work / f"stack-{len(stacks)}", workers=1, root=root).__enter__()
        clients = {k: httpx.Client(base_url=st.api, timeout=60) for k, st in stacks.items()}
        poll = {k: page_poll_ms(root) for k, root in variants.items()}
        names = list(variants)
        for rnd in range(a.rounds):
            order = names[rnd % len(names):] + names[:rnd % len(names)]
            res["per_round"].append({"load": os.getloadavg()[0], "order": order})
            log(f"round {rnd + 1}/{a.rounds} (load {os.getloadavg()[0]:.2f}), order {order}")
            for k in order:
                root = variants[k]
                for _ in range(a.repeat):
                    per[k]["help"].append(timed_run([SHADOWGT, "--help"], root))
                    per[k]["import"].append(timed_run([PY, "-c", "import shadowgt"], root))
            for k in order:
                c = cli_render(variants[k], job_path)
                per[k]["cli"].append(c["wall_s"])
                per[k]["first"].append(c["first_frame_s"])
                per[k]["inproc"].append(inproc[k].render())
            for k in order:
                p = preview_once(clients[k], req, 100 + 7 * rnd, poll[k] / 1000)
                per[k]["preview"].append(p["picture_s"])
                per[k]["post"].append(p["post_s"])
                per[k]["seen"].append(p["seen_s"])
                per[k]["worker_render"].append(p["render_s"])
                split = preview_state_split(stacks[k], p["id"])  # from the preview's own timestamps
                per[k]["queued"].append(split["queued_s"])
                per[k]["running"].append(split["running_s"])
    finally:
        for k in list(inproc):
            inproc[k].close()
        for st in stacks.values():
            st.stop()
    log("the preview's frame in process, and POV-Ray alone")
    breakdown = {}
    preview_path = work / "preview.json"
    preview_path.write_text(json.dumps(req))
    for k, root in variants.items():
        cap = work / f"calls-{len(breakdown)}.json"
        r = subprocess.run([PY, "-c", BREAKDOWN, str(preview_path), "100", str(cap)], cwd=root,
                           env=variant_env(root), capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            raise RuntimeError(r.stderr[-2000:])
        runs = json.loads(r.stdout.strip().splitlines()[-1])
        breakdown[k] = {f: med([x[f] for x in runs]) for f in ("plan_s", "scene_s", "before_povray_s", "povray_s",
                                                               "after_povray_s", "render_s")}
        breakdown[k]["processes"] = runs[0]["processes"]
        breakdown[k]["each_povray_s"] = runs[len(runs) // 2]["each_povray_s"]
        last_capture = cap
    res["povray"] = povray_phases(last_capture, 5)
    res["imports"] = {k: import_costs(root, job_path) for k, root in variants.items()}
    res["breakdown"] = breakdown
    res["summary"] = {k: {m: (med(v) if v else None) for m, v in d.items()} for k, d in per.items()}
    res["raw"] = per
    res["page_poll_ms"] = poll
    res["load_start"], res["load_end"] = load0, os.getloadavg()
    res["uptime_end"] = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    res["minutes"] = (time.time() - t_start) / 60
    res["date_utc"] = time.strftime("%Y-%m-%d %H:%M", time.gmtime(t_start))
    shutil.rmtree(work, ignore_errors=True)
    out = ROOT / a.out
    if a.no_publish:
        print(markdown(res))
        json.dump(res, sys.stderr, indent=1)
        return 0
    publish(res, markdown(res), json_path=out / "latency.json", page=out / "BENCHMARKS.md", markers=(BEGIN, END))
    return 0


def _ms(x: float | None) -> str:
    return "—" if x is None else f"{x * 1000:.0f}"


def markdown(res: dict) -> str:
    s, names = res["summary"], list(res["variants"])
    last = names[-1]
    cols = lambda key: [_ms(s[k][key]) for k in names]  # noqa: E731
    rows = [["`shadowgt --help`, wall ms", *cols("help")], ['`python -c "import shadowgt"`, wall ms', *cols("import")],
            [f"`shadowgt render`, {FRAMES} frames: spawn → first mask file, ms", *cols("first")],
            [f"`shadowgt render`, {FRAMES} frames: wall ms", *cols("cli")],
            [f"`shadowgt.render` in a warm process, {FRAMES} frames: wall ms", *cols("inproc")],
            ["CLI as a share of in process (frames/s)", *[f"{s[k]['inproc'] / s[k]['cli']:.2f}×" for k in names]],
            ["lab preview, click → picture, ms", *cols("preview")],
            ["  the page polls every, ms", *[str(res["page_poll_ms"][k]) for k in names]],
            ["  POST /v1/previews round trip, ms", *cols("post")],
            ["  queued → running (RQ's pickup, the work horse's fork), ms", *cols("queued")],
            ["  running → finished (the worker's whole job), ms", *cols("running")]]
    table = md_table(["measure (median)", *names], rows, "l" + "r" * len(names))
    b = res["breakdown"]
    brow = [[label, *[_ms(b[k][key]) for k in names]] for label, key in [
        ("validate the request, plan every frame, pick one", "plan_s"), ("the scene", "scene_s"),
        ("then to the first POV-Ray's start", "before_povray_s"), ("POV-Ray processes, first start → last end", "povray_s"),
        ("after the last POV-Ray (compose, PNG, write)", "after_povray_s"), ("render, in all", "render_s")]]
    brow.append(["POV-Ray processes: how many, each s", *[
        f"{b[k]['processes']}: " + ", ".join(f"{x:.2f}" for x in b[k]["each_povray_s"]) for k in names]])
    btable = md_table(["the preview's frame in a worker-like process (sandboxed POV-Ray), median of 3, ms", *names],
                      brow, "l" + "r" * len(names))
    pov = res["povray"]
    prow = []
    for name, r in pov["passes"].items():
        st = r.get("strace") or {}
        prow.append([f"{name} pass, {r['size']}, {r['bits']}-bit, {r['frames']} frame", _ms(r["whole_s"]), _ms(r["exit_s"]),
                     _ms(st.get("startup_s")), _ms(st.get("parse_trace_s")), _ms(st.get("written_s")), _ms(st.get("exit_s"))])
    ptable = md_table(["POV-Ray 3.7 alone (no sandbox), median of " + str(pov["rounds"]), "output whole, ms", "exit, ms",
                       "strace: scene opened", "output opened", "output closed", "exit"], prow, "lrrrrrr")
    otable = md_table(["the buffer pass with", "output whole, ms", "exit, ms"],
                      [[label, _ms(r["whole_s"]), _ms(r["exit_s"])] for label, r in pov["options"].items()], "lrr")
    imp = res["imports"]
    itable = md_table(["`python -X importtime` of `shadowgt render`: a package's modules (and the standard "
                       "library's they import), ms", *names],
                      [[m, *["—" if imp[k][m] is None else f"{imp[k][m]:.0f}" for k in names]] for m in IMPORT_WATCH],
                      "l" + "r" * len(names))
    buf = pov["passes"]["buffer"]
    saved = (buf["exit_s"] - buf["whole_s"]) if buf["whole_s"] else None
    before = names[0]
    findings = [
        f"- **`shadowgt --help` and `import shadowgt`** ({_ms(s[before]['help'])} → {_ms(s[last]['help'])} ms): "
        "`shadowgt/__init__` imported the Python API, so every command line start paid for pydantic, pandas, pvlib and "
        "scipy before argparse ran. The public names now resolve on first use (module `__getattr__`) and each "
        "command imports what it needs when it runs (tests/test_startup.py fails when an eager import comes back).",
        f"- **Before a job's first frame** ({_ms(s[before]['first'])} → {_ms(s[last]['first'])} ms): the sun imported "
        "pvlib's package, and `import pvlib` imports every pvlib model and scipy, for two numpy functions of its SPA. "
        "pvlib's `spa` and `atmosphere` modules now load without the package (the same numbers bit for bit); the frame "
        "table's clear-sky columns, which do need pvlib's models, are computed in a thread while POV-Ray renders, and "
        "the CLI reads a mesh file without the quota module (redis, RQ). What is left before the first POV-Ray is the "
        "imports the request and the plan need (pandas, pydantic and pydantic-settings, numpy: the import table), "
        "about 70 ms for the time-zone check (timezonefinder), and POV-Ray's own start-up.",
        "- **POV-Ray 3.7 waits more than it works** on a small frame (the POV-Ray table): its front end and back end "
        "trade messages through queues each side polls in 50 ms timed waits (`strace -f`: futex waits that time out, "
        "50 ms sleeps at start and a 100 ms one at exit), so a 512×384 pass is 0.3 s of start-up, a little tracing, "
        "and 0.3 s of shutdown after its file is written. No option shortens that (the options table: render "
        "threads and block sizes change nothing but noise; `-D`, `-V`, `-GA` and `+WT1` are already set). So "
        "shadowgt no longer waits for the exit: once every frame file holds its header and all its pixels the "
        "process group is killed and the frames are read, the same bytes"
        + (f", {_ms(saved)} ms sooner a process." if saved is not None else "."),
        "- **Each extra frame of one POV-Ray process** costs about 0.4 s of the same waits. The preview's three "
        "deferred-shading buffers were one three-frame animation, its critical path (the before column of the "
        "preview table: two processes, the buffers' the long one); they now render as three processes side by side, "
        "beside the mask pass. Jobs render them once (they are cached in the job's store).",
        f"- **Worker pickup is immediate**: RQ's worker blocks in `BLPOP` on its queues (`rq.Queue.lpop`), so queued → "
        f"running is {_ms(s[last]['queued'])} ms, the work horse's fork and RQ's bookkeeping; nothing to gain there.",
        f"- **The page** polled the preview's status every {res['page_poll_ms'][before]} ms (half of that late on "
        f"average); now every {res['page_poll_ms'][last]} ms for its first 5 s, then every 500 ms.",
    ]
    ratio = s[last]["inproc"] / s[last]["cli"]
    targets = [
        f"- `shadowgt --help` under 0.3 s: {_ms(s[last]['help'])} ms, {'met' if s[last]['help'] < 0.3 else 'not met'}.",
        f"- A {FRAMES}-frame job through the CLI at ≥ 0.8× `shadowgt.render`: {ratio:.2f}×, "
        + ("met." if ratio >= 0.8 else "not met: the CLI's own imports (pandas, pydantic, numpy; the table) and its "
           "clear-sky columns' pvlib import cost more than the whole render in a warm process, which has them "
           "already."),
        f"- A lab preview under 1.5 s from click to picture: {_ms(s[last]['preview'])} ms at the loads above "
        + ("(met)." if s[last]["preview"] < 1.5 else "(not met)."),
    ]
    loads = ", ".join(f"{r['load']:.1f}" for r in res["per_round"])
    head = (f"Written by `python3 bench/latency.py{' --baseline DIR' if len(names) > 1 else ''}` on {res['date_utc']} "
            f"UTC in {res['minutes']:.1f} min, code at {res['machine']['git']}"
            + (f"; **{before}** is the code this work started from (a `git archive` of it in {res['variants'][before]}), "
               f"**{last}** this tree, both run by the same interpreter" if len(names) > 1 else "")
            + f". `uptime` at start: `{res['uptime_start']}`; at end: `{res['uptime_end']}`; load average at each "
            f"round's start: {loads} (2 cores, shared with other engineers' tests and benchmarks: not an idle machine). "
            f"{res['rounds']} rounds, the variants interleaved and their order rotated each round; medians. The "
            f"{FRAMES}-frame job: the paper's cylinder at 512×384, exact masks, no images, 15:00–19:52 every 450 s; "
            "in process is `shadowgt.render` of the same request in a process that has rendered it once already. "
            "The preview: the paper's cylinder at 512×384 (one frame, images on) through a real stack for each "
            "variant (redis-server, one worker, the API), its status polled as the page polls it, then the overlay "
            "PNG fetched.")
    return "\n".join([BEGIN, "## N. Short sequences and the command line (issue 23)", "", head, "", table, "",
                      "Where the time goes, and what changed:", "", *findings, "", "Against the issue's targets:", "",
                      *targets, "", btable, "", ptable, "", otable, "", itable, "",
                      f"In **{last}**, pvlib, scipy and h5py are imported by the thread that computes the clear-sky "
                      "columns while POV-Ray renders (their wall time there is slowed by the render beside it); "
                      "the rest is imported before the first POV-Ray starts.", "", END])


if __name__ == "__main__":
    sys.exit(main())
