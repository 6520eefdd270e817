"""A. Throughput: the paper's way (one POV-Ray process per image, frame after frame)
against shadowgt's stack (Redis, two workers, the API) and FrameRenderer in-process.

    python3 bench/throughput.py [--quick]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from bench.common import (Timer, f, load_example, log, md_table, reference_shadows, render_sequence, scratch,
                          with_camera, with_output)
from bench.metrics import frame_error, pooled

TARGET_STACK_RATIO = 4.0
TARGET_EXACT_FPS = 20.0
TARGET_EXACT_RATIO = 10.0


def config(quick: bool) -> dict:
    req = load_example("paper_cylinder.json")
    if quick:
        req = with_camera(req, width_px=128, height_px=96)
        req["time"]["end"] = "2012-06-23T15:47:00"  # 48 frames
        return {"request": req, "sample_step": 8, "label": "quick: 48 frames at 128×96"}
    return {"request": req, "sample_step": 10, "label": "examples/paper_cylinder.json: 301 frames at 512×384"}


def paper_way(request_dict: dict, plan, indices: list[int]) -> dict:
    """The paper's way: per frame, one POV-Ray process for the image with shadows, then one
    for the shadowless image, then the difference mask in numpy; images and mask stored as PNG."""
    from shadowgt import settings as cfg
    from shadowgt.request import JobRequest
    from shadowgt.store import FileKind, FrameStore
    from shadowgt.mask import default_difference_threshold, difference_cast_shadow_mask, encode_png, linear_to_srgb8
    from shadowgt.truth.cast import darkest_albedo
    from shadowgt.povray import PovrayRunner
    from shadowgt.scene import Pass, batch_scene_text, prepare_scene

    req = JobRequest.model_validate(request_dict)
    w, h = req.camera.width_px, req.camera.height_px
    scene = prepare_scene(req)
    runner = PovrayRunner()
    darkest = darkest_albedo(req)
    suns = plan.sun_direction_enu
    per_frame, masks = [], []
    with scratch() as d:
        store = FrameStore(d)
        for i in indices:
            t0 = time.perf_counter()
            sun = suns[i : i + 1]
            img = runner.render_batch(batch_scene_text(scene, sun, [Pass.image]), 1, w, h)[0]
            sl = runner.render_batch(batch_scene_text(scene, sun, [Pass.shadowless]), 1, w, h)[0]
            thr = default_difference_threshold(float(plan.sun_apparent_elevation_deg[i]), darkest, cfg.SUN_INTENSITY)
            mask = difference_cast_shadow_mask(img, sl, threshold=thr)
            store.write_frame_file(FileKind.image, i, encode_png(linear_to_srgb8(img)))
            store.write_frame_file(FileKind.shadowless, i, encode_png(linear_to_srgb8(sl)))
            store.write_frame_file(FileKind.mask, i, encode_png(mask))
            per_frame.append(time.perf_counter() - t0)
            masks.append(mask)
    return {"per_frame_s": per_frame, "masks": masks}


def run(quick: bool = False) -> dict:
    from shadowgt.request import JobRequest
    from shadowgt.store import FileKind
    from shadowgt.mask import read_mask_png
    from shadowgt.plan import plan_frames

    from bench.stack import Stack, run_job

    cfgd = config(quick)
    req = with_output(cfgd["request"], mask_method="difference", images=True)
    plan = plan_frames(JobRequest.model_validate(req))
    n = len(plan)
    up = np.flatnonzero(plan.sun_up)
    sample = [int(i) for i in up[:: cfgd["sample_step"]]]
    res: dict = {"label": cfgd["label"], "frames": n, "daylight_frames": int(len(up)),
                 "width": req["camera"]["width_px"], "height": req["camera"]["height_px"], "sample": sample}

    log(f"throughput: the paper's way on {len(sample)} of {n} frames")
    base = paper_way(req, plan, sample)
    pf = np.array(base["per_frame_s"])
    res["baseline"] = {"sample_frames": len(sample), "sample_wall_s": float(pf.sum()),
                       "median_frame_s": float(np.median(pf)), "mean_frame_s": float(pf.mean()),
                       "extrapolated_wall_s": float(pf.mean() * len(up))}
    res["baseline"]["fps"] = len(up) / res["baseline"]["extrapolated_wall_s"]

    log("throughput: the stack (redis-server, 2 workers, API), difference + images")
    with scratch() as d:
        with Timer() as t_up, Stack(d, workers=2) as st:
            startup = time.perf_counter() - t_up.t0
            job = run_job(st.api, req)
            store_root = st.data_dir / "jobs" / job["id"]
            stack_masks = [read_mask_png(store_root / FileKind.mask.value / f"{i:06d}.png") for i in sample]
            files = sum(1 for _ in store_root.rglob("*.png"))
    job["stack_start_s"] = startup
    job["png_files"] = files
    job["fps"] = n / job["wall_s"]
    job["masks_equal_baseline"] = all(np.array_equal(a, b) for a, b in zip(stack_masks, base["masks"]))
    res["stack"] = job
    if job["status"] != "finished" or job["frames_failed"]:
        log(f"throughput: the stack job ended {job['status']} with {job['frames_failed']} failed frames")

    log("throughput: FrameRenderer in-process, difference + images")
    r = render_sequence(req, plan)
    res["inproc_difference"] = {"wall_s": r["wall_s"], "fps": n / r["wall_s"], "processes": r["processes"]}

    log("throughput: FrameRenderer in-process, exact mask only")
    req_exact = with_output(cfgd["request"], mask_method="exact", images=False)
    r = render_sequence(req_exact, plan, read_masks=True)
    res["inproc_exact"] = {"wall_s": r["wall_s"], "fps": n / r["wall_s"], "processes": r["processes"]}

    log("throughput: the analytic reference for every frame (untimed)")
    cam, objs = req["camera"], req["scene"]["objects"]
    suns = [(float(plan.sun_azimuth_scene_deg[i]), float(plan.sun_apparent_elevation_deg[i])) for i in range(n)]
    refs = reference_shadows(cam, objs, suns)
    errs = [frame_error(m, ref) for m, ref in zip(r["masks"], refs)]
    res["inproc_exact"]["error"] = pooled(errs)
    res["inproc_exact"]["ref_shadow_px_mean"] = float(np.mean([x.sum() for x in refs]))
    res["baseline"]["error"] = pooled([frame_error(m, refs[i]) for m, i in zip(base["masks"], sample)])

    b = res["baseline"]["fps"]
    res["ratio_stack"] = res["stack"]["fps"] / b
    res["ratio_inproc_difference"] = res["inproc_difference"]["fps"] / b
    res["ratio_exact"] = res["inproc_exact"]["fps"] / b
    return res


def _ok(v: bool) -> str:
    return "**yes**" if v else "**NO**"


def markdown(res: dict) -> str:
    b, st, di, ex = res["baseline"], res["stack"], res["inproc_difference"], res["inproc_exact"]
    n = res["frames"]
    rows = [
        ["the paper's way: 2 POV-Ray processes a frame, one after another (difference + images)",
         f"{hms_or(b['extrapolated_wall_s'])} (extrapolated)", f(b["fps"]), f(b["extrapolated_wall_s"] / res["daylight_frames"], 3), "1.00×"],
        ["**shadowgt stack**: redis-server, 2 workers, API; submit → finished (difference + images)",
         hms_or(st["wall_s"]), f(st["fps"]), f(st["wall_s"] / n, 3), f"**{res['ratio_stack']:.2f}×**"],
        [f"FrameRenderer in-process, {di['processes']} processes (difference + images)",
         hms_or(di["wall_s"]), f(di["fps"]), f(di["wall_s"] / n, 3), f"{res['ratio_inproc_difference']:.2f}×"],
        [f"FrameRenderer in-process, {ex['processes']} processes (**exact mask only**, no images)",
         hms_or(ex["wall_s"]), f(ex["fps"]), f(ex["wall_s"] / n, 3), f"**{res['ratio_exact']:.2f}×**"],
    ]
    e = ex["error"]
    out = [
        f"Sequence: {res['label']} ({res['daylight_frames']} with the sun up).",
        "",
        md_table(["how", f"wall for {n} frames", "frames/s", "s/frame", "vs the paper's way"], rows, "lrrrr"),
        "",
        f"- **The paper's way was timed on {b['sample_frames']} frames** (every {_step(res)}th daylight frame, "
        f"{b['sample_wall_s']:.1f} s in all; median {b['median_frame_s']:.3f} s, mean {b['mean_frame_s']:.3f} s a frame) "
        f"**and extrapolated** to {res['daylight_frames']} frames as mean × frames. It renders, thresholds and stores the "
        "same files as the stack (image, shadowless, mask PNGs); its masks equal the stack's on the sampled frames: "
        f"{_ok(st['masks_equal_baseline'])}.",
        f"- The stack's wall time runs from the POST of the job until its status reads `finished` (polled every 0.1 s), "
        f"with the workers already up and idle (starting redis-server, 2 workers and the API took {st['stack_start_s']:.1f} s, "
        f"not counted). The POST answered in {st['accepted_s']:.2f} s; the first frame was done after "
        f"{f(st['first_frame_s'])} s. Job status {st['status']}, {st['frames_done']} done, {st['frames_failed']} failed, "
        f"{st['png_files']} PNG files.",
        f"- Target stack ≥ {TARGET_STACK_RATIO:g}× the paper's way: {_ok(res['ratio_stack'] >= TARGET_STACK_RATIO)} "
        f"({res['ratio_stack']:.2f}×).",
        f"- Exact mask only: {ex['fps']:.1f} frames/s (target ≥ {TARGET_EXACT_FPS:g}: "
        f"{_ok(ex['fps'] >= TARGET_EXACT_FPS)}), {res['ratio_exact']:.1f}× the paper's way (target ≥ {TARGET_EXACT_RATIO:g}×: "
        f"{_ok(res['ratio_exact'] >= TARGET_EXACT_RATIO)}; note the paper's way also renders and stores two images a "
        "frame, which the exact mask does not need). Against the analytic reference (tests/analytic.py) over all "
        f"{n} frames: pooled IoU {e['iou']:.6f}, {e['frames_iou_1']} of {n} frames with IoU exactly 1.0 "
        f"(target IoU 1.0: {_ok(e['iou'] == 1.0)}), worst frame {e['min_frame_iou']:.6f}, {e['wrong_px']} wrong pixels in "
        f"all ({e['wrong_off_band_px']} off the one-pixel band along reference edges), largest boundary error "
        f"{f(e['max_boundary_px'], 1)} px; the reference shadow averages {ex['ref_shadow_px_mean']:.0f} px a frame.",
        f"- The paper's way (difference method, sampled frames) against the same reference: pooled IoU "
        f"{b['error']['iou']:.4f}, precision {b['error']['precision']:.4f}, recall {b['error']['recall']:.4f}.",
    ]
    return "\n".join(out)


def _step(res):
    s = res["sample"]
    return s[1] - s[0] if len(s) > 1 else 1


def hms_or(seconds: float) -> str:
    from bench.common import hms

    return hms(seconds)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    print(markdown(run(a.quick)))
