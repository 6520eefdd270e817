"""Speed, round 2 (issue 15, items 1 and 2): images by deferred shading and what each knob is worth.

Scene: the paper's cylinder (examples/paper_cylinder.json), 301 frames at 512×384, exact masks.
Every setting runs once a round; rounds are interleaved (the order rotates each round) so that
the load of a shared machine hits all settings alike; the tables give the median of the rounds
and ratios against the baseline of the same run. CPU is what the renderer's process and its
POV-Ray children used a frame (``os.times``), which load beside the benchmark inflates less
than wall time.

Also checks item 1's promise on every frame it renders: deferred images against the direct
two-pass images of the same frames (the cylinder sequence of round 1, and every sun of the
speed/error sweep at two sizes), the largest difference in 8-bit sRGB levels.

Writes a section between markers into docs/BENCHMARKS.md and its figures to docs/speed2.json.

    python3 bench/speed2.py [--quick] [--rounds 3] [--out docs]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import TreeCpu, known_sun_plan, log, md_table, publish  # noqa: E402
from bench.scenes import sweep_request, sweep_suns  # noqa: E402
from shadowgt.request import JobRequest  # noqa: E402
from shadowgt.pipeline import FrameRenderer, FrameStatus  # noqa: E402
from shadowgt.plan import plan_frames  # noqa: E402
from shadowgt.store import FileKind, FrameStore  # noqa: E402

BEGIN, END = "<!-- speed2:begin -->", "<!-- speed2:end -->"
TARGET_IMAGES_RATIO = 3.0
TREE = TreeCpu()
TARGET_MASK_FPS = 40.0

# (key, label, images, renderer keyword arguments). The first of each group is its baseline: the code
# as it was before (the region traced as a cropped whole frame, images rendered directly, a frame a sun).
IMAGE_SETTINGS = [
    ("img_direct", "images rendered directly (2 more passes a frame), region by +SR/+ER — before", True,
     {"images_method": "direct", "region_as_window": False, "convex_region": False, "max_windows": 1, "suns_per_frame": 1}),
    ("img_deferred_crop", "deferred shading, region by +SR/+ER", True,
     {"images_method": "deferred", "region_as_window": False, "convex_region": False, "max_windows": 1,
      "suns_per_frame": 1}),
    ("img_deferred_1sun", "deferred shading, region as a window, a POV-Ray frame a sun", True,
     {"images_method": "deferred", "suns_per_frame": 1}),
    ("img_deferred", "the same, 16 suns a POV-Ray frame (the defaults)", True, {"images_method": "deferred"}),
]
MASK_SETTINGS = [
    ("mask_crop", "16 processes × 8 frames, region by +SR/+ER, whole shadow volumes — round 1", False,
     {"region_as_window": False, "processes": 16, "frames_per_process": 8, "convex_region": False, "max_windows": 1,
      "suns_per_frame": 1}),
    ("mask_window_24f", "16 processes × up to 24 frames, region as a window, whole volumes — last round's best", False,
     {"processes": 16, "frames_per_process": 24, "convex_region": False, "max_windows": 1, "suns_per_frame": 1}),
    ("mask_convex", "the same, convex casters' own pixels left out", False,
     {"processes": 16, "frames_per_process": 24, "max_windows": 1, "suns_per_frame": 1}),
    ("mask_windows", "the same, up to 4 windows", False, {"processes": 16, "frames_per_process": 24, "suns_per_frame": 1}),
    ("mask_default", "the same, 16 suns a POV-Ray frame (the defaults)", False, {}),
    ("mask_4p", "the defaults with 4 processes", False, {"processes": 4}),
    ("mask_32p", "the defaults with 32 processes", False, {"processes": 32}),
]


def cylinder(images: bool, quick: bool) -> dict:
    req = json.loads((ROOT / "examples" / "paper_cylinder.json").read_text())
    req["output"] = {"mask_method": "exact", "images": images}
    if quick:
        req["camera"].update(width_px=256, height_px=192)
        req["time"]["end"] = "2012-06-23T15:59:00"
    return req


def run_once(req: dict, keep: Path | None = None, **kw) -> dict:
    r = JobRequest.model_validate(req)
    plan = plan_frames(r)
    out = keep or Path(tempfile.mkdtemp(prefix="shadowgt-speed2-"))
    fr = FrameRenderer(r, plan, FrameStore(out), **kw)
    c0, t0, tree0 = os.times(), time.perf_counter(), TREE.seconds()
    res = fr.render(range(len(plan)))
    wall = time.perf_counter() - t0
    c1, tree1 = os.times(), TREE.seconds()
    assert all(x.status is FrameStatus.done for x in res), [x.error for x in res if x.error][:3]
    if keep is None:
        shutil.rmtree(out)
    n = len(plan)
    py = (c1.user - c0.user) + (c1.system - c0.system)
    # POV-Ray (with bubblewrap): what the cgroup counted beyond this process (see bench.common.TreeCpu).
    pov = float("nan") if tree0 is None or tree1 is None else (tree1 - tree0) - py
    return {"frames": n, "wall_s": wall, "fps": n / wall, "py_cpu_ms": 1000 * py / n, "pov_cpu_ms": 1000 * pov / n,
            "method": fr.images_method.value, "processes": fr.processes, "frames_per_process": fr.frames_per_process}


def image_levels(a_store: FrameStore, b_store: FrameStore, frames: int) -> dict:
    """Largest 8-bit difference between the images of two stores, over every pixel of every frame."""
    worst, off = 0, 0
    for i in range(frames):
        for kind in (FileKind.image, FileKind.shadowless):
            with Image.open(a_store.frame_path(kind, i)) as x, Image.open(b_store.frame_path(kind, i)) as y:
                d = np.abs(np.asarray(x).astype(int) - np.asarray(y).astype(int))
            worst = max(worst, int(d.max()))
            off += int((d.max(axis=-1) > 0).sum())
    return {"frames": frames, "max_levels": worst, "pixels_off": off}


def sweep_check(sizes: list[tuple[int, int]]) -> list[dict]:
    suns = sweep_suns()
    plan = known_sun_plan(suns)
    out = []
    for w, h in sizes:
        req = JobRequest.model_validate(sweep_request(w, h, mask_method="exact", antialias=False, images=True))
        d = Path(tempfile.mkdtemp(prefix="shadowgt-speed2-sweep-"))
        stores = {}
        for m in ("direct", "deferred"):
            stores[m] = FrameStore(d / m)
            res = FrameRenderer(req, plan, stores[m], images_method=m).render(range(len(plan)))
            assert all(x.status is FrameStatus.done for x in res)
        row = image_levels(stores["direct"], stores["deferred"], len(plan))
        row.update(size=f"{w}×{h}", suns=len(suns), pixels=len(plan) * w * h * 2)
        out.append(row)
        shutil.rmtree(d)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    rounds = 1 if a.quick else a.rounds
    load0 = os.getloadavg()
    t_start = time.time()
    settings = IMAGE_SETTINGS + MASK_SETTINGS
    runs: dict[str, list[dict]] = {k: [] for k, *_ in settings}
    equal_check = None
    for r in range(rounds):
        order = settings[r % len(settings):] + settings[: r % len(settings)]
        keep = {}
        for key, label, images, kw in order:
            if r == 0 and key in ("img_direct", "img_deferred"):
                keep[key] = Path(tempfile.mkdtemp(prefix=f"shadowgt-speed2-{key}-"))
            log(f"speed2 round {r + 1}/{rounds}: {label}")
            runs[key].append(run_once(cylinder(images, a.quick), keep.get(key), **kw))
        if r == 0:
            n = runs["img_direct"][0]["frames"]
            equal_check = image_levels(FrameStore(keep["img_direct"]), FrameStore(keep["img_deferred"]), n)
            for p in keep.values():
                shutil.rmtree(p)
    log("speed2: deferred against direct on every sun of the speed/error sweep")
    sweep = sweep_check([(128, 96)] if a.quick else [(512, 384), (1024, 768)])

    def summary(key: str) -> dict:
        rs = runs[key]
        return {"fps_median": statistics.median(x["fps"] for x in rs), "fps_all": [round(x["fps"], 2) for x in rs],
                "cpu_ms_median": statistics.median(x["py_cpu_ms"] + x["pov_cpu_ms"] for x in rs),
                "py_cpu_ms_median": statistics.median(x["py_cpu_ms"] for x in rs),
                "pov_cpu_ms_median": statistics.median(x["pov_cpu_ms"] for x in rs),
                "frames": rs[0]["frames"], "method": rs[0]["method"], "processes": rs[0]["processes"],
                "frames_per_process": rs[0]["frames_per_process"]}

    from bench.common import machine_info

    result = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "git": machine_info()["git"], "load_start": load0,
              "load_end": os.getloadavg(), "minutes": (time.time() - t_start) / 60, "rounds": rounds, "quick": a.quick,
              "summary": {k: summary(k) for k, *_ in settings}, "runs": runs, "equal_cylinder": equal_check,
              "equal_sweep": sweep}
    out_dir = ROOT / a.out
    publish(result, markdown(result), json_path=out_dir / "speed2.json", page=out_dir / "BENCHMARKS.md",
            markers=(BEGIN, END))
    return 0


def markdown(res: dict) -> str:
    s = res["summary"]
    labels = {k: lab for k, lab, *_ in IMAGE_SETTINGS + MASK_SETTINGS}

    def table(keys: list[str]) -> str:
        base = s[keys[0]]
        rows = []
        for k in keys:
            x = s[k]
            rows.append([labels[k], x["frames"], f"{x['fps_median']:.2f}", " / ".join(f"{v:.1f}" for v in x["fps_all"]),
                         f"{x['fps_median'] / base['fps_median']:.2f}×", f"{x['py_cpu_ms_median']:.1f}",
                         f"{x['pov_cpu_ms_median']:.1f}", f"{x['cpu_ms_median']:.1f}",
                         f"{base['cpu_ms_median'] / x['cpu_ms_median']:.2f}×", f"{2000.0 / x['cpu_ms_median']:.1f}"])
        return md_table(["setting", "frames", "frames/s (median)", "each round", "vs first row", "Python CPU ms/frame",
                         "POV-Ray CPU ms/frame", "CPU ms/frame", "CPU vs first row", "frames/s the CPU allows on 2 cores"],
                        rows, "lrrrrrrrrr")

    img_keys = [k for k, *_ in IMAGE_SETTINGS]
    mask_keys = [k for k, *_ in MASK_SETTINGS]
    img_ratio = s["img_deferred"]["fps_median"] / s["img_direct"]["fps_median"]
    best_mask = max(mask_keys, key=lambda k: s[k]["fps_median"])
    eq = res["equal_cylinder"]
    lines = [
        BEGIN, "## H. Speed, round 2: images by deferred shading, and the knobs", "",
        f"Written by `python3 bench/speed2.py` on {res['date_utc']} UTC in {res['minutes']:.1f} min (load average "
        f"{res['load_start'][0]:.2f} at start, {res['load_end'][0]:.2f} at end; code at {res.get('git', '?')}). The paper's cylinder, exact masks, 512×384" + (" (quick: smaller)" if res["quick"] else "") +
        f"; {res['rounds']} interleaved rounds (each setting once a round, the order rotated), medians, ratios against "
        "the first row of each table, measured in the same run. CPU = the renderer's process plus its POV-Ray "
        "children, per frame; the last column is what that CPU alone would allow on two idle cores (2000 ms ÷ CPU ms), "
        "not a measurement.", "",
        "**Exact masks with images**", "", table(img_keys), "",
        f"- Deferred shading against the images rendered directly, same run: **{img_ratio:.2f}×** frames/s (target ≥ "
        f"{TARGET_IMAGES_RATIO:g}×: **{'yes' if img_ratio >= TARGET_IMAGES_RATIO else 'NO'}**), "
        f"{s['img_direct']['cpu_ms_median'] / s['img_deferred']['cpu_ms_median']:.2f}× less CPU a frame.",
        f"- Deferred images against the direct ones of the same {eq['frames']} frames (round 1): largest difference "
        f"**{eq['max_levels']} level** of 8-bit sRGB, {eq['pixels_off']:,} pixels off by it, in "
        f"{eq['frames'] * 2} images.",
    ]
    for row in res["equal_sweep"]:
        lines.append(f"- The speed/error sweep ({row['suns']} suns, 1°–89°, every azimuth band), {row['size']}: largest "
                     f"difference **{row['max_levels']} level**, {row['pixels_off']:,} of {row['pixels']:,} pixels off "
                     "by one.")
    lines += ["", "**Exact masks alone**", "", table(mask_keys), "",
              f"- Fastest: {labels[best_mask]}, **{s[best_mask]['fps_median']:.1f} frames/s** (target ≥ "
              f"{TARGET_MASK_FPS:g}: **{'yes' if s[best_mask]['fps_median'] >= TARGET_MASK_FPS else 'NO'}** on the shared "
              f"machine; its CPU, {s[best_mask]['cpu_ms_median']:.1f} ms a frame, would allow "
              f"{2000.0 / s[best_mask]['cpu_ms_median']:.0f} on two idle cores).", "", END]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
