"""Register a scene to synthetic "real" footage (issue 22): recover a perturbation the fit is not told.

The footage is the nominal scene with a perturbation (yaw +2.0°, pitch −1.0°,
clock +90 s, building A 8 % taller), its exact masks on 8 frames over 3 hours at
320 × 240 with label noise (every edge moved in or out by up to 1 px, a smooth
random amount along it; then 1 % of the image's pixels flipped). The fit starts from the nominal scene with 4 free parameters, 6
labels fitted and 2 held out. The fitted request is then rendered as a job
(:func:`shadowgt.render`, its own planned frames) and scored against the clean
truth (before the noise) on all 8 frames.

    python3 bench/fit.py                    # the default method, published to docs/BENCHMARKS.md
    python3 bench/fit.py --method both      # CMA-ES and DE + Powell side by side (how the default was chosen)
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bench.common import ROOT, TreeCpu, log, md_table, publish, scratch  # noqa: E402

BEGIN, END = "<!-- fit:begin -->", "<!-- fit:end -->"
PLOT = ROOT / "docs" / "img" / "fit-before-after.png"
NOMINAL = {
    "location": {"latitude_deg": 20.57, "longitude_deg": -100.37, "elevation_m": 1857,
                 "timezone": "America/Mexico_City"},
    "time": {"start": "2012-06-23T16:00:00", "end": "2012-06-23T19:00:01", "step_s": 1543},
    "camera": {"position_m": [-1.0, -14.0, 14.0], "rotation_deg": {"yaw": 12.0, "pitch": -40.0}, "hfov_deg": 75,
               "width_px": 320, "height_px": 240},
    "scene": {"objects": [
        {"type": "prism", "footprint_m": [[-12, 8], [-4, 8], [-4, 16], [-12, 16]], "height_m": 9.0},
        {"type": "prism", "footprint_m": [[5, 14], [13, 14], [13, 20], [5, 20]], "height_m": 6.0},
        {"type": "cylinder", "base_m": [0, 2, 0], "radius_m": 0.25, "height_m": 4.0},
        {"type": "box", "center_m": [-4, -3, 1.25], "size_m": [2.5, 2.0, 2.5], "yaw_deg": 15},
        {"type": "tree", "base_m": [5, 3, 0], "trunk_radius_m": 0.2, "trunk_height_m": 2.0, "crown_radius_m": 1.5,
         "crown_height_m": 3.0}]},
    "output": {"mask_method": "exact", "images": False},
}
"""The nominal scene: two buildings, a pole, a kiosk and a tree; 8 frames, 16:00 to 19:00, every 1543 s."""
TRUE = {"camera.rotation_deg.yaw": 12.0 + 2.0, "camera.rotation_deg.pitch": -40.0 - 1.0,
        "time.clock_offset_s": 90.0, "scene.objects[0].height_m": 9.0 * 1.08}
"""What the footage has (the fit is not told)."""
FREE = {"camera.rotation_deg.yaw": [7.0, 17.0], "camera.rotation_deg.pitch": [-45.0, -35.0],
        "time.clock_offset_s": [-600.0, 600.0], "scene.objects[0].height_m": [7.2, 10.8]}
"""The free parameters and their bounds (±5°, ±10 min, ±20 %)."""
TOLERANCE = {"camera.rotation_deg.yaw": 0.1, "camera.rotation_deg.pitch": 0.1, "time.clock_offset_s": 5.0,
             "scene.objects[0].height_m": 0.01 * 9.72}
"""The issue's targets: clock within 5 s, yaw and pitch within 0.1°, the height within 1 %."""
HOLDOUT = [2, 5]
EDGE_BLOCK_PX = 16
FLIP_FRACTION = 0.01


def true_request() -> dict:
    r = copy.deepcopy(NOMINAL)
    r["camera"]["rotation_deg"].update(yaw=TRUE["camera.rotation_deg.yaw"], pitch=TRUE["camera.rotation_deg.pitch"])
    r["scene"]["objects"][0]["height_m"] = TRUE["scene.objects[0].height_m"]
    return r


def noisy(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Label noise: every edge moved in or out by up to 1 px (a smooth random amount along it), then 1 % of the
    image's pixels flipped.

    The edge moves with a random field, uniform in [−1, 1] px on a 16-px grid and bilinear between, added to
    the mask's signed distance to its edge (pixel centres; positive inside): what a hand tracing the edge a
    pixel either side of it would draw.
    """
    import cv2

    m = mask.astype(np.uint8)
    inside = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5)
    # Distances to the nearest pixel of the other side, less half a pixel: to the edge between them.
    sdf = np.where(m > 0, inside - 0.5, -(outside - 0.5))
    h, w = mask.shape
    grid = rng.uniform(-1.0, 1.0, size=(-(-h // EDGE_BLOCK_PX) + 1, -(-w // EDGE_BLOCK_PX) + 1)).astype(np.float32)
    field = cv2.resize(grid, ((grid.shape[1] - 1) * EDGE_BLOCK_PX, (grid.shape[0] - 1) * EDGE_BLOCK_PX),
                       interpolation=cv2.INTER_LINEAR)[:h, :w]
    out = sdf + field > 0
    flip = np.zeros(mask.size, bool)
    flip[rng.choice(mask.size, int(round(FLIP_FRACTION * mask.size)), replace=False)] = True
    return out ^ flip.reshape(mask.shape)


def render_masks(request: dict, folder: Path) -> list[np.ndarray]:
    """A request rendered as a job would be (its planned frames): its masks."""
    import shadowgt
    from shadowgt.mask import read_mask_png

    res = shadowgt.render(request, folder)
    assert (res.frames["status"] == "done").all(), res.failed
    return [read_mask_png(res.mask_path(i)) for i in range(len(res.frames))]


def scores_against(truth: list[np.ndarray], masks: list[np.ndarray]) -> dict:
    from shadowgt.evaluation import Counts, confusion, scores

    total, per = Counts(), []
    for t, m in zip(truth, masks):
        c = confusion(t, m)
        total = total + c
        per.append(scores(c)["iou"])
    s = scores(total)
    return {"iou": s["iou"], "precision": s["precision"], "recall": s["recall"], "iou_per_frame": per}


def clock_request(request: dict, offset_s: float) -> dict:
    """``request`` with its instants moved by the clock (``time.clock_offset_s`` where the request has it)."""
    from shadowgt.fit.parameters import ParameterSpace
    from shadowgt.request import JobRequest

    space = ParameterSpace(JobRequest.model_validate(request), {"time.clock_offset_s": [-3600.0, 3600.0]})
    return space.fitted_request([offset_s]).model_dump(mode="json")


def run_one(method: str, labels: list[dict], truth: list[np.ndarray], before: dict, work: Path, seed: int,
            objective: str = "mismatch") -> dict:
    import shadowgt

    cpu = TreeCpu()
    c0, t0 = cpu.seconds(), time.perf_counter()
    load0 = os.getloadavg()
    result = shadowgt.fit(NOMINAL, labels, free=FREE, holdout=HOLDOUT, method=method, seed=seed, objective=objective)
    wall = time.perf_counter() - t0
    c1 = cpu.seconds()
    after_masks = render_masks(result.request.model_dump(mode="json"), work / f"after-{method}")
    after = scores_against(truth, after_masks)
    fitted = {p["name"]: p for p in result.parameters}
    errors = {k: fitted[k]["fitted"] - v for k, v in TRUE.items()}
    return {"method": method, "objective": objective, "wall_s": wall, "cpu_s": None if c0 is None or c1 is None else c1 - c0,
            "load_start": load0, "load_end": os.getloadavg(), "renders": result.renders, "result": result.as_dict(),
            "errors": errors, "within": {k: abs(errors[k]) <= TOLERANCE[k] for k in TRUE},
            "truth_before": before, "truth_after": after, "plot_png": result.plot_png()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--method", default="cmaes", choices=["cmaes", "de-powell", "both"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--objective", default="mismatch", choices=["mismatch", "iou", "both"])
    ap.add_argument("--out", default="docs", help="where BENCHMARKS.md and fit_bench.json go (default docs/)")
    ap.add_argument("--no-publish", action="store_true", help="write the figures to --json only")
    ap.add_argument("--json", default=None, help="with --no-publish: where the figures go (default /tmp/fit_bench.json)")
    ap.add_argument("--republish", action="store_true", help="rewrite the section from OUT/fit_bench.json (no fit)")
    a = ap.parse_args(argv)
    if a.republish:
        res = json.loads((ROOT / a.out / "fit_bench.json").read_text())
        publish(res, markdown(res), page=ROOT / a.out / "BENCHMARKS.md", markers=(BEGIN, END), printed="")
        return 0
    import subprocess

    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    log(f"start: {uptime}")
    rng = np.random.default_rng(20120623)
    with scratch() as work:
        truth = render_masks(clock_request(true_request(), TRUE["time.clock_offset_s"]), work / "truth")
        nominal = render_masks(NOMINAL, work / "nominal")
        before = scores_against(truth, nominal)
        from shadowgt.plan import plan_frames
        from shadowgt.request import JobRequest

        times = plan_frames(JobRequest.model_validate(NOMINAL)).times_local
        labels = [{"time": t.isoformat(), "mask": noisy(m, rng)} for t, m in zip(times, truth)]
        label_vs_truth = scores_against(truth, [lab["mask"] for lab in labels])
        methods = ["cmaes", "de-powell"] if a.method == "both" else [a.method]
        objectives = ["mismatch", "iou"] if a.objective == "both" else [a.objective]
        runs = []
        for m, o in [(m, o) for o in objectives for m in methods]:
            log(f"fitting with {m}, objective {o}")
            runs.append(run_one(m, labels, truth, before, work, a.seed, o))
            r = runs[-1]
            log(f"{m}: {r['wall_s']:.1f} s, {r['renders']} renders, errors {r['errors']}, IoU {r['truth_after']['iou']:.4f}")
    res = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "uptime_start": uptime,
           "git": _git(), "labels_vs_truth": label_vs_truth, "runs": [{k: v for k, v in r.items() if k != "plot_png"}
                                                                    for r in runs]}
    if a.no_publish:
        Path("/tmp/fit_bench.json" if a.json is None else a.json).write_text(json.dumps(res, indent=2, default=str))
        return 0
    out = ROOT / a.out
    PLOT.parent.mkdir(parents=True, exist_ok=True)
    PLOT.write_bytes(runs[0]["plot_png"])
    publish(res, markdown(res), json_path=out / "fit_bench.json", page=out / "BENCHMARKS.md", markers=(BEGIN, END),
            newline=True, default=str)
    return 0


def _git() -> str:
    import subprocess

    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain"], capture_output=True,
                           text=True).stdout.strip()
    return head + (f" + {len(dirty.splitlines())} uncommitted paths" if dirty else "")


def _f(v, digits=4) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def markdown(res: dict) -> str:
    rows = []
    for r in res["runs"]:
        fitted = {p["name"]: p for p in r["result"]["parameters"]}
        for name, true in TRUE.items():
            p = fitted[name]
            rows.append([r["method"], f"`{name}`", f"{p['nominal']:g}", f"{true:g}", f"{p['fitted']:.4f}",
                         "—" if p["uncertainty"] is None else f"{p['uncertainty']:.3g}", f"{r['errors'][name]:+.4f}",
                         f"{TOLERANCE[name]:g}", "yes" if r["within"][name] else "**no**"])
    table = md_table(["method", "parameter", "nominal", "true", "fitted", "± (fit's)", "error", "target", "met"],
                     rows, "llrrrrrrl")
    score_rows = [["paper (Fig. 10), real footage, nominal model", "—", "0.83", "0.95", "—", "—"]]
    b = res["runs"][0]["truth_before"]
    score_rows.append(["nominal request (before the fit)", _f(b["iou"]), _f(b["precision"]), _f(b["recall"]), "—", "—"])
    lv = res["labels_vs_truth"]
    score_rows.append(["the noisy labels themselves", _f(lv["iou"]), _f(lv["precision"]), _f(lv["recall"]), "—", "—"])
    for r in res["runs"]:
        a = r["truth_after"]
        cpu = "—" if r["cpu_s"] is None else f"{r['cpu_s']:.0f}"
        score_rows.append([f"fitted request, {r['method']}", _f(a["iou"]), _f(a["precision"]), _f(a["recall"]),
                           f"{r['wall_s']:.0f} s ({r['renders']} renders)", cpu])
    scores_table = md_table(["masks against the clean truth, all 8 frames", "IoU", "precision", "recall",
                             "fit wall time", "CPU s"], score_rows, "lrrrrr")
    r0 = res["runs"][0]
    worst = min(r0["truth_after"]["iou_per_frame"])
    comparison = methods_table()
    return "\n".join([
        BEGIN, "## M. Fitting the scene to labelled frames (issue 22)", "",
        f"Written by `python3 bench/fit.py` on {res['date_utc']} UTC, code at {res['git']}; load average "
        f"{r0['load_start'][0]:.2f} at the fit's start, {r0['load_end'][0]:.2f} at its end (`uptime` before: "
        f"{res['uptime_start']}; the fit's CPU time, POV-Ray's included, is in the second table). Synthetic \"real\" footage: the nominal scene (two buildings, a pole, a kiosk, "
        "a tree; Querétaro, 23 June 2012, 8 frames 16:00 to 19:00 local) with a perturbation the fit is not told "
        "(yaw +2.0°, pitch −1.0°, clock +90 s, building A 8 % taller), its exact masks at 320 × 240 with label "
        "noise (every edge moved in or out by up to 1 px, a smooth random amount along it, then 1 % of the "
        "image's pixels flipped). Fitted from the nominal scene with 4 free parameters (±5°, ±5°, ±600 s, ±20 %), 6 labels "
        "fitted and labels 2 and 5 held out; the fitted request is then rendered as a job and scored against "
        "the clean truth on all 8 frames (summed counts, the evaluation's conventions).", "",
        table, "", scores_table, "",
        f"Worst frame after the fit ({r0['method']}): IoU {worst:.4f}. The paper's 0.83 / 0.95 (precision / "
        "recall, Fig. 10) is rendered truth against hand-labelled **real** footage with the nominal model; these "
        "figures are on **synthetic** footage whose truth is known, so they measure how well the fit recovers a "
        "perturbation through label noise, not how well a model matches the world.", "",
        "The fit's own plot (against the noisy labels it was given, as a user sees it: the flipped pixels keep "
        "recall below 1):", "",
        "![Precision and recall per labelled frame, before (faded, dashed) and after (solid) the fit; held-out "
        "frames shaded](img/fit-before-after.png)", "", *comparison, END])


METHODS_JSON = ROOT / "docs" / "fit_methods.json"
"""The comparison that chose the default search and objective (``--method both --objective both --no-publish``,
kept by hand): its table goes into the section."""


def methods_table() -> list[str]:
    if not METHODS_JSON.is_file():
        return []
    m = json.loads(METHODS_JSON.read_text())
    rows = []
    for r in m["runs"]:
        e = r["errors"]
        rows.append([r["method"], r["objective"], f"{r['wall_s']:.0f}", r["renders"],
                     f"{e['camera.rotation_deg.yaw']:+.4f}", f"{e['camera.rotation_deg.pitch']:+.4f}",
                     f"{e['time.clock_offset_s']:+.1f}", f"{100 * e['scene.objects[0].height_m'] / 9.72:+.2f} %",
                     f"{r['truth_after']['iou']:.4f}", "yes" if all(r["within"].values()) else "**no**",
                     f"{r['load_start']:.1f} / {r['load_end']:.1f}"])
    return ["How the default was chosen (the same footage and labels, one run each, "
            f"{m['date_utc']} UTC at {m['git']}; {m['note']}):", "",
            md_table(["search", "objective", "wall s", "renders", "yaw error °", "pitch error °", "clock error s",
                      "height error", "IoU vs truth", "all targets", "load start / end"], rows, "llrrrrrrrll"), "",
            "CMA-ES renders each generation's candidates at once (8 POV-Ray processes, their start-up waits "
            "overlapping); Powell's line searches render one candidate at a time, so DE + Powell took about three "
            "times the wall time for the same accuracy. Both objectives recover the geometry; the clock is the "
            "least constrained parameter here (five seconds move the shadows' tips by about a tenth of a pixel) "
            "and single runs scatter by several seconds either way. The mismatch objective (mismatched pixels over "
            "the labelled shadow) is the default over 1 − IoU for a reason of principle (docs/fit.md): maximising "
            "IoU against imperfect labels favours larger shadows (a pixel raises the expected IoU once it is "
            "shadow with a chance above IoU / (1 + IoU), below one half), while a mismatch counts a pixel for "
            "whichever it more likely is; here CMA-ES with it met every target and with 1 − IoU missed the clock.",
            ""]


if __name__ == "__main__":
    sys.exit(main())
