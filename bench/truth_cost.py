"""What the richer truth costs (issue 13): instances, penumbra and clear-sky daylight against the
exact mask alone, in one run.

Scenes: the paper's cylinder (examples/paper_cylinder.json, one object) and the urban block
(examples/urban_block.json, 37 objects), each at 256×192 over its first daylight frames. Every
setting runs once a round; rounds are interleaved (the order rotates each round), the tables give
the median and the ratio of frames/s against the exact mask alone in the same run. CPU is what the
renderer's process and its POV-Ray children used a frame (a cpuacct cgroup: ``bench.common.TreeCpu``).

Writes a section between markers into docs/BENCHMARKS.md and its figures to docs/truth_cost.json.

    python3 bench/truth_cost.py [--rounds 2] [--frames 24] [--out docs]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import TreeCpu, load_example, log, machine_info, md_table, publish  # noqa: E402
from shadowgt.request import JobRequest  # noqa: E402
from shadowgt.pipeline import FrameRenderer, FrameStatus  # noqa: E402
from shadowgt.plan import plan_frames  # noqa: E402
from shadowgt.store import FrameStore  # noqa: E402

BEGIN, END = "<!-- truth:begin -->", "<!-- truth:end -->"
TREE = TreeCpu()
SCENES = {"cylinder": "paper_cylinder.json", "urban block": "urban_block.json"}
SETTINGS = [
    ("mask", "exact mask alone", {"mask_method": "exact", "images": False}, None),
    ("instances", "+ instances (objects/, shadows/)", {"mask_method": "exact", "images": False, "instances": True}, None),
    ("penumbra", "+ penumbra (96 disc samples)", {"mask_method": "exact", "images": False, "penumbra": True}, None),
    ("images", "+ images, default lighting (deferred)", {"mask_method": "exact", "images": True}, None),
    ("clear_sky", "+ images, clear-sky daylight (direct)", {"mask_method": "exact", "images": True},
     {"model": "clear_sky", "linke_turbidity": None}),
]


def request(scene: str, output: dict, lighting: dict | None, frames: int) -> tuple[JobRequest, list[int]]:
    req = load_example(SCENES[scene])
    req["camera"].update(width_px=256, height_px=192)
    req["output"] = dict(output)
    if lighting is not None:
        req["scene"]["lighting"] = dict(lighting)
    r = JobRequest.model_validate(req)
    plan = plan_frames(r)
    day = [i for i in range(len(plan)) if plan.sun_up[i]][:frames]
    return r, day


def run_once(scene: str, output: dict, lighting: dict | None, frames: int) -> dict:
    r, day = request(scene, output, lighting, frames)
    plan = plan_frames(r)
    out = Path(tempfile.mkdtemp(prefix="shadowgt-truth-"))
    try:
        fr = FrameRenderer(r, plan, FrameStore(out))
        c0, t0, tree0 = os.times(), time.perf_counter(), TREE.seconds()
        res = fr.render(day)
        wall = time.perf_counter() - t0
        c1, tree1 = os.times(), TREE.seconds()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    assert all(x.status is FrameStatus.done for x in res), [x.error for x in res if x.error][:3]
    py = (c1.user - c0.user) + (c1.system - c0.system)
    total = float("nan") if tree0 is None or tree1 is None else tree1 - tree0
    return {"frames": len(day), "wall_s": wall, "fps": len(day) / wall, "cpu_ms": 1000 * total / len(day),
            "py_cpu_ms": 1000 * py / len(day), "images_method": fr.images_method.value}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--frames", type=int, default=24)
    a = ap.parse_args()
    load0, t_start = os.getloadavg(), time.time()
    runs: dict[str, dict[str, list[dict]]] = {s: {k: [] for k, *_ in SETTINGS} for s in SCENES}
    for rnd in range(a.rounds):
        order = SETTINGS[rnd % len(SETTINGS):] + SETTINGS[: rnd % len(SETTINGS)]
        for scene in SCENES:
            for key, label, output, lighting in order:
                log(f"truth cost round {rnd + 1}/{a.rounds}: {scene}, {label}")
                runs[scene][key].append(run_once(scene, output, lighting, a.frames))
    summary = {s: {k: {"fps": statistics.median(x["fps"] for x in rs), "cpu_ms": statistics.median(x["cpu_ms"] for x in rs),
                       "py_cpu_ms": statistics.median(x["py_cpu_ms"] for x in rs), "frames": rs[0]["frames"],
                       "images_method": rs[0]["images_method"], "fps_all": [round(x["fps"], 2) for x in rs]}
                   for k, rs in per.items()} for s, per in runs.items()}
    res = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(t_start)), "git": machine_info()["git"],
           "load_start": load0, "load_end": os.getloadavg(), "minutes": (time.time() - t_start) / 60,
           "rounds": a.rounds, "summary": summary, "runs": runs}
    out = ROOT / a.out
    publish(res, markdown(res), json_path=out / "truth_cost.json", page=out / "BENCHMARKS.md", markers=(BEGIN, END))
    return 0


def markdown(res: dict) -> str:
    rows = []
    for scene, per in res["summary"].items():
        base = per["mask"]
        for key, label, *_ in SETTINGS:
            x = per[key]
            rows.append([scene, label, x["frames"], f"{x['fps']:.2f}", " / ".join(f"{v:.1f}" for v in x["fps_all"]),
                         f"{x['fps'] / base['fps']:.2f}×", f"{x['cpu_ms']:.0f}", f"{x['py_cpu_ms']:.0f}", x["images_method"]])
    table = md_table(["scene", "output", "frames", "frames/s (median)", "each round", "vs the mask alone",
                      "CPU ms/frame", "of it Python", "images"], rows, "llrrrrrrl")
    return "\n".join([
        BEGIN, "## K. What the richer truth costs (issue 13)", "",
        f"Written by `python3 bench/truth_cost.py` on {res['date_utc']} UTC in {res['minutes']:.1f} min, code at "
        f"{res['git']} (load average {res['load_start'][0]:.2f} at start, {res['load_end'][0]:.2f} at end). Each scene at "
        f"256×192 over its first daylight frames, in-process (`FrameRenderer`, the worker's defaults), {res['rounds']} "
        "interleaved rounds, medians; ratios against the exact mask alone in the same run. CPU: the renderer and its "
        "POV-Ray processes (a cpuacct cgroup).", "",
        table, "",
        "- Instances: one flat id pass and one depth pass a sequence, then per batch one exact-mask pass a group of "
        "instances whose shadow regions never meet in a frame, only they casting shadows, traced in their regions' "
        "box (the urban block's 37 instances in 11 such passes at 256×192, a single frame needing as many), and one "
        "nearest-occluder render where shadows overlap: the cost grows with the number of groups, not of instances.",
        "- Penumbra: 96 (`output.penumbra_samples`) a frame: 32 rim and 16 area samples in each frame's own shadow "
        "region, then 4 rim samples between two that disagree, in the penumbra band only (section K.1).",
        "- Clear-sky daylight changes only the images' lighting; such images render directly (deferred shading "
        "reproduces the flat sun and sky only), so compare it with the row above.", "", END])


if __name__ == "__main__":
    sys.exit(main())
