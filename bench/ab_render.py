"""Before and after: requests through ``shadowgt.render`` on two trees of the code, in the same run.

A refactor of the rendering core must leave it no slower and its files byte for byte
the same. This renders each case with the working tree and with a base commit
(extracted with ``git archive`` into a scratch folder, imported through ``PYTHONPATH``),
alternating which goes first each round, and reports, a case and tree, the median wall
seconds of ``shadowgt.render`` (the interpreter's start and imports not counted) and the
median CPU seconds of the Python process itself (the renderer's own work: planning, masks,
composing, PNG encoding; less swayed by a busy machine than wall time, and all a change
of the Python core can change when the POV-Ray work is the same), their ratios, and
whether the two wrote identical files (masks, images, the other kinds' files,
``frames.csv``, ``request.json``, the buffers' cache) and started the same POV-Ray
processes (frames, size, region of each).

    python3 bench/ab_render.py --base 1a7f42c                # the timed cases, 5 rounds
    python3 bench/ab_render.py --base 1a7f42c --check        # many small cases, bytes only, once
    python3 bench/ab_render.py --base 1a7f42c --json out.json

Timed cases: the paper's cylinder at 256×192, 61 frames with images (deferred shading,
the default), and a small scene of three objects with instances and the penumbra on.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"

_CHILD = r"""
import json, resource, sys, time
req = json.load(open(sys.argv[1]))
import shadowgt
import shadowgt.pipeline, shadowgt.plan, shadowgt.store, shadowgt.texture  # imported before the clock starts
from shadowgt.povray import PovrayRunner
calls = []
_render_batch = PovrayRunner.render_batch
def counted(self, text, frame_count, width_px, height_px, **kw):
    calls.append([frame_count, width_px, height_px, str(kw.get("region"))])
    return _render_batch(self, text, frame_count, width_px, height_px, **kw)
PovrayRunner.render_batch = counted
t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
res = shadowgt.render(req, sys.argv[2])
dt, c1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
kids = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"render_s": dt, "python_cpu_s": c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime,
                  "children_cpu_s": kids.ru_utime + kids.ru_stime, "povray_calls": sorted(calls),
                  "module": shadowgt.__file__, "failed": int((res.frames["status"] == "failed").sum())}))
"""

def _example(name: str) -> dict:
    return json.loads((EXAMPLES / name).read_text(encoding="utf-8"))


def cylinder(width_px=256, height_px=192, frames=61, **output) -> dict:
    r = _example("paper_cylinder.json")
    r["camera"].update(width_px=width_px, height_px=height_px)
    r["time"] = {"start": "2012-06-23T12:00:00", "end": "2012-06-23T17:00:00", "step_s": 300 * 60 // (frames - 1)}
    r["output"] = {"mask_method": "exact", "images": True, **output}
    return r


def small_scene(width_px=160, height_px=120, **output) -> dict:
    r = cylinder(width_px, height_px)
    r["camera"].update(position_m=[3.0, -4.0, 2.2], look_at_m=[0.2, 0.3, 0.3])
    r["time"] = {"start": "2012-06-23T09:00:00", "end": "2012-06-23T17:00:00", "step_s": 3600}
    r["scene"]["objects"] = [
        {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0, "color": [0.9, 0.8, 0.2]},
        {"type": "box", "center_m": [0.9, 0.6, 0.25], "size_m": [0.5, 0.4, 0.5], "yaw_deg": 20,
         "color": [0.3, 0.5, 0.8]},
        {"type": "tree", "base_m": [-0.8, 0.9, 0], "trunk_radius_m": 0.05, "trunk_height_m": 0.6,
         "crown_radius_m": 0.3, "crown_height_m": 0.6},
    ]
    r["output"] = {"mask_method": "exact", "images": True, **output}
    return r


def night_scene(**output) -> dict:
    """Frames through sunset (kept with skip_night false): night frames as well."""
    r = small_scene(96, 72, **output)
    r["time"] = {"start": "2012-06-23T18:30:00", "end": "2012-06-23T20:30:00", "step_s": 1800, "skip_night": False}
    return r


def campus(**output) -> dict:
    r = _example("campus.json")
    r["camera"].update(width_px=160, height_px=120)
    r["time"] = {"start": "2012-06-23T08:00:00", "end": "2012-06-23T18:00:00", "step_s": 3 * 3600}
    for obj in r["scene"]["objects"]:
        if obj["type"] == "mesh":
            obj["asset"] = str(EXAMPLES / obj["asset"])
    r["output"] = {"mask_method": "exact", "images": True, **output}
    return r


def distorted(**output) -> dict:
    r = small_scene(**output)
    r["camera"] = {"position_m": [3.0, -4.0, 2.2], "look_at_m": [0.2, 0.3, 0.3],
                   "intrinsics": {"fx_px": 110.0, "fy_px": 112.0, "cx_px": 82.0, "cy_px": 58.0},
                   "distortion": {"k1": -0.25, "k2": 0.05, "p1": 0.001, "p2": 0.0, "k3": 0.0},
                   "width_px": 160, "height_px": 120}
    r["output"]["distortion"] = "apply"
    return r


TIMED = {
    "cylinder 256×192, 61 frames, images": (cylinder(), {}),
    "3 objects 160×120, 9 frames, instances + penumbra": (small_scene(instances=True, penumbra=True), {}),
}
DIRECT = {"SHADOWGT_IMAGES_METHOD": "direct"}
CHECKED = {
    "exact, deferred images": (small_scene(), {}),
    "exact, direct images": (small_scene(), DIRECT),
    "exact, no images": (small_scene(images=False), {}),
    "exact, attached, deferred": (small_scene(attached_shadow_mask=True), {}),
    "exact, attached, direct": (small_scene(attached_shadow_mask=True), DIRECT),
    "exact, antialiased images": (small_scene(antialias=True), {}),
    "difference with images": (small_scene(mask_method="difference"), {}),
    "difference, no images": (small_scene(mask_method="difference", images=False), {}),
    "difference, threshold, antialiased": (small_scene(mask_method="difference", threshold=0.05, antialias=True), {}),
    "instances": (small_scene(instances=True), {}),
    "penumbra (24 samples)": (small_scene(penumbra=True, penumbra_samples=24), {}),
    "reuse 2 px, attached, instances": (
        {**small_scene(reuse_tolerance_px=2.0, attached_shadow_mask=True, instances=True),
         "time": {"start": "2012-06-23T12:00:00", "end": "2012-06-23T12:20:00", "step_s": 120}}, {}),
    "night frames, every kind": (night_scene(attached_shadow_mask=True, instances=True, penumbra=True,
                                             penumbra_samples=8), {}),
    "distortion applied, every kind": (distorted(attached_shadow_mask=True, instances=True, penumbra=True,
                                                 penumbra_samples=8), {}),
    "distortion applied, direct images": (distorted(), DIRECT),
    "clear-sky lighting": ({**small_scene(), "scene": {**small_scene()["scene"], "lighting": {"model": "clear_sky"}}},
                           {}),
    "campus: buildings, mesh, terrain, instances": (campus(instances=True, attached_shadow_mask=True), {}),
}


def base_tree(rev: str, into: Path) -> Path:
    """The tracked files of ``rev``, extracted under ``into``."""
    into.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def run(tree: Path, request: dict, env_extra: dict, out: Path, scratch: Path) -> dict:
    req_path = scratch / "request.json"
    req_path.write_text(json.dumps(request))
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1",
               SHADOWGT_DATA_DIR=str(scratch / "data"), **env_extra)
    p = subprocess.run([sys.executable, "-c", _CHILD, str(req_path), str(out)], cwd=scratch, env=env,
                       capture_output=True, text=True, timeout=1800)
    if p.returncode != 0:
        raise RuntimeError(f"{tree}: {p.stderr[-2000:]}")
    got = json.loads(p.stdout.strip().splitlines()[-1])
    if not got["module"].startswith(str(tree)):
        raise RuntimeError(f"imported {got['module']}, not from {tree}")
    return got


def digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def compare(a: Path, b: Path) -> list[str]:
    da, db = digests(a), digests(b)
    return sorted({k for k in da.keys() | db.keys() if da.get(k) != db.get(k)})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", default="1a7f42c", help="the commit to compare with")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--check", action="store_true", help="many small cases, once each, bytes only")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("-k", action="append", default=[], help="only cases whose name contains this (repeatable)")
    a = ap.parse_args()
    cases = {c: v for c, v in (CHECKED if a.check else TIMED).items() if not a.k or any(k in c for k in a.k)}
    rounds = 1 if a.check else a.rounds
    with tempfile.TemporaryDirectory(prefix="shadowgt-ab-") as tmp:
        tmp = Path(tmp)
        trees = {"base": base_tree(a.base, tmp / "base"), "new": ROOT}
        for tree in trees.values():
            # Byte-compiled alike: a module first imported inside shadowgt.render is not compiled there.
            subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree / "shadowgt"), str(tree / "povtemplates")],
                           check=True)
        times = {c: {t: [] for t in trees} for c in cases}
        cpu = {c: {t: [] for t in trees} for c in cases}
        calls = {c: {} for c in cases}
        differ: dict[str, list[str]] = {}
        for r in range(rounds):
            order = list(trees) if r % 2 == 0 else list(trees)[::-1]
            for c, (request, env) in cases.items():
                outs = {}
                for t in order:
                    scratch = tmp / f"s-{t}"
                    scratch.mkdir(exist_ok=True)
                    outs[t] = tmp / f"out-{t}-{r}-{abs(hash(c))}"
                    got = run(trees[t], copy.deepcopy(request), env, outs[t], scratch)
                    if got["failed"]:
                        raise RuntimeError(f"{c} on {t}: {got['failed']} frames failed")
                    times[c][t].append(got["render_s"])
                    cpu[c][t].append(got["python_cpu_s"])
                    calls[c][t] = got["povray_calls"]
                if r == 0:
                    differ[c] = compare(outs["base"], outs["new"])
                    # Distinct processes: the base commit could render the object-id pass twice (a race).
                    if {tuple(x) for x in calls[c]["base"]} != {tuple(x) for x in calls[c]["new"]}:
                        differ[c].append("(POV-Ray processes)")
                    files = len(digests(outs["new"]))
                    print(f"{c}: {files} files, {len(calls[c]['new'])} POV-Ray processes, "
                          f"{'identical' if not differ[c] else 'DIFFER: ' + ', '.join(differ[c][:8])}", flush=True)
    rows = []
    for c in cases:
        base, new = statistics.median(times[c]["base"]), statistics.median(times[c]["new"])
        base_cpu, new_cpu = statistics.median(cpu[c]["base"]), statistics.median(cpu[c]["new"])
        rows.append({"case": c, "base_s": base, "new_s": new, "ratio": new / base, "rounds": rounds,
                     "base_python_cpu_s": base_cpu, "new_python_cpu_s": new_cpu, "cpu_ratio": new_cpu / base_cpu,
                     "base_all_s": times[c]["base"], "new_all_s": times[c]["new"],
                     "base_all_python_cpu_s": cpu[c]["base"], "new_all_python_cpu_s": cpu[c]["new"],
                     "povray_processes": len(calls[c]["new"]), "identical": not differ[c]})
        if not a.check:
            print(f"{c}: wall base {base:.2f} s, new {new:.2f} s, new/base {new / base:.3f}; "
                  f"Python CPU base {base_cpu:.2f} s, new {new_cpu:.2f} s, new/base {new_cpu / base_cpu:.3f} "
                  f"(medians of {rounds}); wall base {['%.2f' % x for x in times[c]['base']]}, "
                  f"new {['%.2f' % x for x in times[c]['new']]}")
    if a.json:
        Path(a.json).write_text(json.dumps({"base": a.base, "rows": rows}, indent=2) + "\n")
    return 0 if all(r["identical"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
