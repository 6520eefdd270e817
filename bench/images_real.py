"""Images for real scenes (issue 23 item 6): deferred against direct on the campus example, and what
anti-aliased images cost, in one run.

Scenes: the campus example (examples/campus.json: 3 GeoJSON buildings in 4 polygons, one with a
courtyard; the 64-triangle pavilion mesh; a 13 × 13 terrain patch; 2 trees and a pole) at its own
480×360 over its 21 frames, and the paper's cylinder (examples/paper_cylinder.json) at 320×240 over
its first 40 frames. Settings, each ``FrameRenderer`` in-process with the worker's defaults:

* the exact mask alone (no images);
* images by deferred shading (what real scenes get now) and rendered directly (two POV-Ray passes a
  frame: what they got before);
* anti-aliased images by deferred shading (the buffers and each frame's exact-mask pass 3× finer a
  side, box-filtered) and rendered directly (POV-Ray's adaptive ``+A0.05 +AM2 +R2``: the old way).

Every setting runs once a round; rounds are interleaved (the order rotates each round); the tables
give medians and ratios against runs in the same rounds. CPU is the renderer's process and its
POV-Ray children (a cpuacct cgroup, ``bench.common.TreeCpu``). The first round's files are checked:
deferred images against direct ones (8-bit levels, every pixel of every frame), anti-aliased ones
against a fixed supersampled direct render (POV-Ray's image pass at 3× a side, one ray a sub-sample,
box-filtered in linear light), and every setting's masks byte for byte against the mask alone.

Writes section O of docs/BENCHMARKS.md (between its markers) and docs/images_real.json.

    python3 bench/images_real.py [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from bench.common import TreeCpu, log, machine_info, md_table, publish  # noqa: E402

BEGIN, END = "<!-- images_real:begin -->", "<!-- images_real:end -->"
TREE = TreeCpu()
SCENES = {"campus": ("campus.json", None, 21), "cylinder": ("paper_cylinder.json", (320, 240), 40)}
SETTINGS = [
    ("mask", "exact mask alone", {"images": False}, None),
    ("deferred", "images, deferred", {"images": True}, "deferred"),
    ("direct", "images, direct (2 passes a frame)", {"images": True}, "direct"),
    ("deferred_aa", "anti-aliased, deferred (3×3 box)", {"images": True, "antialias": True}, "deferred"),
    ("direct_aa", "anti-aliased, direct (POV-Ray +A adaptive)", {"images": True, "antialias": True}, "direct"),
]


def request(scene: str, output: dict):
    import json
    import re

    from shadowgt.api import as_request
    from shadowgt.plan import plan_frames

    name, size, frames = SCENES[scene]
    d = json.loads((ROOT / "examples" / name).read_text(encoding="utf-8"))
    for obj in d["scene"].get("objects", []):
        asset = obj.get("asset") if obj.get("type") == "mesh" else None
        if asset and not re.fullmatch(r"[0-9a-f]{64}", asset):
            obj["asset"] = str(ROOT / "examples" / asset)  # a dict's paths are read from the working directory
    if size is not None:
        d["camera"].update(width_px=size[0], height_px=size[1])
    d.setdefault("output", {}).update(mask_method="exact", **output)
    # Validated, not model_copy(update=...): that left plain strings where the request has enums
    # (mask_method "exact" is not MaskMethod.exact), and every setting silently rendered directly.
    req = as_request(d)
    plan = plan_frames(req)
    return req, plan, [i for i in range(len(plan)) if plan.sun_up[i]][:frames]


def run_once(scene: str, output: dict, method: str | None, keep: Path | None) -> dict:
    from shadowgt.pipeline import FrameRenderer, FrameStatus
    from shadowgt.store import FrameStore

    req, plan, day = request(scene, output)
    out = keep or Path(tempfile.mkdtemp(prefix="shadowgt-images-"))
    try:
        fr = FrameRenderer(req, plan, FrameStore(out), images_method=method)
        c0, t0, tree0 = os.times(), time.perf_counter(), TREE.seconds()
        res = fr.render(day)
        wall = time.perf_counter() - t0
        c1, tree1 = os.times(), TREE.seconds()
    finally:
        if keep is None:
            shutil.rmtree(out, ignore_errors=True)
    assert all(x.status is FrameStatus.done for x in res), [x.error for x in res if x.error][:3]
    py = (c1.user - c0.user) + (c1.system - c0.system)
    cpu = float("nan") if tree0 is None or tree1 is None else tree1 - tree0
    return {"frames": len(day), "wall_s": wall, "fps": len(day) / wall, "cpu_ms": 1000 * cpu / len(day),
            "py_cpu_ms": 1000 * py / len(day), "images_method": fr.images_method.value,
            "supersample": getattr(fr, "supersample", 1)}


def buffers_cost(scene: str) -> dict:
    """CPU and wall of the sequence's buffers alone, at one ray a pixel and 3×3 (rendered once a sequence)."""
    from shadowgt.pipeline import FrameRenderer
    from shadowgt.store import FrameStore
    from shadowgt.truth.images import GBUFFER_PASSES

    req, plan, _ = request(scene, {"images": True})
    out = {}
    with tempfile.TemporaryDirectory(prefix="shadowgt-images-") as d:
        for k in (1, 3):
            fr = FrameRenderer(req, plan, FrameStore(d))
            t0, tree0 = time.perf_counter(), TREE.seconds()
            fr.job.render_static(GBUFFER_PASSES, supersample=k)
            out[k] = {"wall_s": time.perf_counter() - t0,
                      "cpu_s": float("nan") if tree0 is None else TREE.seconds() - tree0}
    return out


def _png(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im).astype(np.int16)


def supersampled_reference(scene: str, k: int = 3) -> dict[tuple[str, int], np.ndarray]:
    """POV-Ray's image and shadowless passes at k× a side, one ray a sub-sample, box-filtered, 8-bit sRGB."""
    from shadowgt.mask import linear_to_srgb8
    from shadowgt.pipeline import FrameRenderer
    from shadowgt.scene import Pass, batch_scene_text
    from shadowgt.store import FrameStore

    req, plan, day = request(scene, {"images": True, "antialias": True})
    with tempfile.TemporaryDirectory(prefix="shadowgt-images-") as d:
        job = FrameRenderer(req, plan, FrameStore(d)).job
        w, h = job.canvas_size
        sun_i, sky_a = job.lighting
        out = {}
        for a in range(0, len(day), 8):  # a few frames a process: their renders are large
            part = day[a : a + 8]
            n = len(part)
            text = batch_scene_text(job.scene, np.concatenate([plan.sun_direction_enu[part]] * 2),
                                    [Pass.image] * n + [Pass.shadowless] * n,
                                    sun_intensities=np.concatenate([sun_i[part]] * 2),
                                    sky_ambients=np.concatenate([sky_a[part]] * 2))
            for j, r in enumerate(job.runner.render_batch(text, 2 * n, w * k, h * k, bits=16, extra_files=job.scene.files)):
                img = linear_to_srgb8(r.reshape(h, k, w, k, 3).mean(axis=(1, 3))).astype(np.int16)
                out[("images" if j < n else "shadowless", part[j % n])] = img
    return out


def _levels(a: np.ndarray, b: np.ndarray) -> tuple[int, int]:
    d = np.abs(a - b).max(axis=-1)
    return int(d.max()), int((d > 1).sum())


def check(scene: str, dirs: dict[str, Path]) -> dict:
    """Accuracy of the first round's files (see the module docstring)."""
    _, _, day = request(scene, {"images": False})
    masks_equal = all((dirs[key] / "masks" / f"{i:06d}.png").read_bytes()
                      == (dirs["mask"] / "masks" / f"{i:06d}.png").read_bytes() for key in dirs for i in day)
    out = {"masks_byte_identical": masks_equal, "pixels_per_image": None}
    worst = {"deferred_vs_direct": [0, 0], "deferred_aa_vs_box": [0, 0], "direct_aa_vs_box": [0, 0],
             "aliased_vs_box": [0, 0]}
    ref = supersampled_reference(scene)
    for folder in ("images", "shadowless"):
        for i in day:
            f = f"{i:06d}.png"
            pair = {key: _png(dirs[key] / folder / f) for key in ("deferred", "direct", "deferred_aa", "direct_aa")}
            out["pixels_per_image"] = int(pair["deferred"].shape[0] * pair["deferred"].shape[1])
            box = ref[(folder, i)]
            for name, (a, b) in {"deferred_vs_direct": (pair["deferred"], pair["direct"]),
                                 "deferred_aa_vs_box": (pair["deferred_aa"], box),
                                 "direct_aa_vs_box": (pair["direct_aa"], box),
                                 "aliased_vs_box": (pair["deferred"], box)}.items():
                m, n = _levels(a, b)
                worst[name] = [max(worst[name][0], m), worst[name][1] + n]
    out.update({k: {"max_levels": v[0], "pixels_over_1": v[1], "images": 2 * len(day)} for k, v in worst.items()})
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default="docs")
    a = ap.parse_args()
    uptime0 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    load0, t_start = os.getloadavg(), time.time()
    runs = {s: {k: [] for k, *_ in SETTINGS} for s in SCENES}
    buffers = {s: [] for s in SCENES}
    keep = Path(tempfile.mkdtemp(prefix="shadowgt-images-keep-"))
    checks = {}
    try:
        for rnd in range(a.rounds):
            order = SETTINGS[rnd % len(SETTINGS):] + SETTINGS[: rnd % len(SETTINGS)]
            for scene in SCENES:
                for key, label, output, method in order:
                    log(f"images round {rnd + 1}/{a.rounds}: {scene}, {label}")
                    dest = keep / scene / key if rnd == 0 else None
                    runs[scene][key].append(run_once(scene, output, method, dest))
                log(f"images round {rnd + 1}/{a.rounds}: {scene}, the buffers alone")
                buffers[scene].append(buffers_cost(scene))
        for scene in SCENES:
            log(f"checking {scene}'s files against direct and supersampled renders")
            checks[scene] = check(scene, {key: keep / scene / key for key, *_ in SETTINGS})
    finally:
        shutil.rmtree(keep, ignore_errors=True)
    med = statistics.median
    summary = {s: {k: {"fps": med(x["fps"] for x in rs), "cpu_ms": med(x["cpu_ms"] for x in rs),
                       "py_cpu_ms": med(x["py_cpu_ms"] for x in rs), "wall_s": med(x["wall_s"] for x in rs),
                       "frames": rs[0]["frames"], "images_method": rs[0]["images_method"],
                       "supersample": rs[0]["supersample"], "fps_all": [round(x["fps"], 2) for x in rs]}
                   for k, rs in per.items()} for s, per in runs.items()}
    buf = {s: {str(k): {m: med(b[k][m] for b in bs) for m in ("wall_s", "cpu_s")} for k in (1, 3)}
           for s, bs in buffers.items()}
    res = {"machine": machine_info(), "uptime_start": uptime0,
           "uptime_end": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(),
           "load_start": load0, "load_end": os.getloadavg(), "minutes": (time.time() - t_start) / 60,
           "rounds": a.rounds, "summary": summary, "buffers": buf, "checks": checks, "runs": runs}
    out = ROOT / a.out
    publish(res, markdown(res), json_path=out / "images_real.json", page=out / "BENCHMARKS.md", markers=(BEGIN, END),
            newline=True)
    return 0


def markdown(res: dict) -> str:
    rows = []
    for scene, per in res["summary"].items():
        base, img = per["mask"], per["deferred"]
        for key, label, *_ in SETTINGS:
            x = per[key]
            rows.append([scene, label, x["frames"], f"{x['fps']:.2f}", " / ".join(f"{v:.1f}" for v in x["fps_all"]),
                         f"{x['cpu_ms']:.0f}", f"{x['py_cpu_ms']:.0f}", f"{x['fps'] / base['fps']:.2f}×",
                         f"{x['cpu_ms'] / img['cpu_ms']:.2f}×", f"{x['images_method']}"
                         + (f" {x['supersample']}×{x['supersample']}" if x["supersample"] > 1 else "")])
    table = md_table(["scene", "output", "frames", "frames/s (median)", "each round", "CPU ms/frame", "of it Python",
                      "frames/s vs the mask alone", "CPU vs deferred images", "images"], rows, "llrrrrrrrl")
    acc = []
    for scene, c in res["checks"].items():
        for key, what in (("deferred_vs_direct", "deferred against direct"),
                          ("deferred_aa_vs_box", "anti-aliased deferred against the 3×3 box render"),
                          ("direct_aa_vs_box", "POV-Ray's adaptive +A against the 3×3 box render"),
                          ("aliased_vs_box", "aliased deferred against the 3×3 box render")):
            x = c[key]
            acc.append([scene, what, x["images"], x["max_levels"], f"{x['pixels_over_1']:,}",
                        f"{x['pixels_over_1'] / (x['images'] * c['pixels_per_image']):.3%}"])
    buf_rows = [[scene, f"{b['1']['cpu_s']:.2f}", f"{b['1']['wall_s']:.2f}", f"{b['3']['cpu_s']:.2f}",
                 f"{b['3']['wall_s']:.2f}"] for scene, b in res["buffers"].items()]
    s, m = res["summary"], res["machine"]
    masks = all(c["masks_byte_identical"] for c in res["checks"].values())
    camp = s["campus"]
    cyl = s["cylinder"]
    return "\n".join([
        BEGIN, "## O. Images for real scenes, and anti-aliased (issue 23 item 6)", "",
        f"Written by `python3 bench/images_real.py` on {m['date_utc']} in {res['minutes']:.1f} min, code at {m['git']}; "
        f"{m['nproc']} CPUs, {m['povray']}; load average {res['load_start'][0]:.2f} at start, {res['load_end'][0]:.2f} "
        f"at end (`uptime` at start: {res['uptime_start']}). `FrameRenderer` in-process with the worker's defaults, "
        f"{res['rounds']} interleaved rounds (the order rotates), medians. CPU: the renderer and its POV-Ray processes "
        "(a cpuacct cgroup). The campus at its own 480×360 over its 21 frames; the paper's cylinder at 320×240 over "
        "its first 40.", "",
        table, "",
        f"- **Real scenes are deferred now**: the campus's images take {camp['deferred']['cpu_ms']:.0f} ms of CPU a "
        f"frame against {camp['direct']['cpu_ms']:.0f} ms rendered directly (the fallback they had before), "
        f"**{camp['deferred']['fps'] / camp['direct']['fps']:.2f}×** the frames/s; images cost "
        f"{camp['deferred']['cpu_ms'] / camp['mask']['cpu_ms']:.2f}× the mask alone's CPU.",
        f"- **Anti-aliased by deferred shading** costs {camp['deferred_aa']['cpu_ms'] / camp['deferred']['cpu_ms']:.1f}× "
        f"the CPU of aliased deferred images on the campus and "
        f"{cyl['deferred_aa']['cpu_ms'] / cyl['deferred']['cpu_ms']:.1f}× on the cylinder: every sub-sample of the "
        "exact-mask pass traces its own shadow rays (9 a pixel where a cast shadow can fall: all of the campus, whose "
        "terrain casts), and the buffers are 9× the pixels once a sequence (table below). Against POV-Ray's own "
        f"adaptive anti-aliasing (direct) it is {cyl['direct_aa']['cpu_ms'] / cyl['deferred_aa']['cpu_ms']:.2f}× less "
        f"CPU on the cylinder and {camp['direct_aa']['cpu_ms'] / camp['deferred_aa']['cpu_ms']:.2f}× on the campus. "
        "That is not small, so anti-aliasing stays opt-in (`output.antialias`, default false); when asked for it is "
        "deferred.",
        f"- Masks: every setting's masks are byte for byte those of the mask alone: **{'yes' if masks else 'NO'}**.", "",
        "Accuracy of the first round's files, 8-bit sRGB levels over every pixel of every frame's image and shadowless "
        "image (the 3×3 box render: POV-Ray's image passes 3× finer a side, one ray a sub-sample, each 3×3 averaged in "
        "linear light; POV-Ray's `+A` is adaptive, not a box filter, and is shown for what it is):", "",
        md_table(["scene", "compared", "images", "max levels off", "pixels > 1 level", "share"], acc, "llrrrr"), "",
        "The sequence's buffers alone (normals ±, albedo; rendered once a sequence and cached), medians:", "",
        md_table(["scene", "1 ray a pixel: CPU s", "wall s", "3×3: CPU s", "wall s (a process a pass)"], buf_rows,
                 "lrrrr"), "",
        END])


if __name__ == "__main__":
    sys.exit(main())
