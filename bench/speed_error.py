"""B. Speed against error: every user-facing setting that changes speed or accuracy, against
the analytic reference (tests/analytic.py) over a sweep of suns; the per-frame cost split;
and how the cost grows with pixels and with objects.

    python3 bench/speed_error.py [--quick] [--out DIR]
"""

from __future__ import annotations

import itertools
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from bench.common import (f, known_sun_plan, load_example, log, md_table, reference_shadows, render_sequence, scratch)
from bench.metrics import Reference, pooled
from bench.scenes import SWEEP_ELEVATIONS, grid_request, sweep_request, sweep_suns

METHODS = ["exact", "difference"]


def config(quick: bool) -> dict:
    if quick:
        return {"resolutions": [(128, 96), (256, 192)], "suns": 6, "repeat_budget_s": 1.0, "max_repeats": 1,
                "object_counts": [1, 10, 100], "grid_res": (128, 96), "grid_suns": 4, "split_res": (128, 96), "split_cyl_end": "2012-06-23T15:47:00",
                "split_objects": 100}
    return {"resolutions": [(512, 384), (1024, 768), (2048, 1536)], "suns": 24, "repeat_budget_s": 5.0,
            "max_repeats": 3, "object_counts": [1, 10, 100, 1000], "grid_res": (512, 384), "grid_suns": 8,
            "split_res": (512, 384), "split_objects": 1000}


def setting_name(s: dict) -> str:
    return (f"{s['mask_method']}, AA {'on' if s['antialias'] else 'off'}, images {'on' if s['images'] else 'off'}, "
            f"{s['width']}×{s['height']}")


def timed_runs(request: dict, plan, budget_s: float, max_repeats: int, read_first: bool = True) -> dict:
    """Run the whole sequence until ``max_repeats`` runs or ``budget_s`` seconds; masks of the first run."""
    walls, masks = [], None
    while True:
        r = render_sequence(request, plan, read_masks=read_first and masks is None)
        if masks is None:
            masks = r["masks"]
        walls.append(r["wall_s"])
        if len(walls) >= max_repeats or sum(walls) >= budget_s:
            break
    n = len(plan)
    med = statistics.median(walls)
    return {"walls_s": walls, "runs": len(walls), "median_frame_s": med / n, "fps": n / med, "masks": masks,
            "processes": r["processes"]}


# ---------------------------------------------------------------------------
# the sweep


def sweep(cfgd: dict) -> dict:
    suns = sweep_suns(cfgd["suns"])
    plan = known_sun_plan(suns)
    settings = []
    for (w, h) in cfgd["resolutions"]:
        log(f"speed/error: analytic reference at {w}×{h} for {len(suns)} suns (untimed)")
        req0 = sweep_request(w, h, mask_method="exact", antialias=False, images=False)
        refs = [Reference(m) for m in reference_shadows(req0["camera"], req0["scene"]["objects"], suns)]
        for method, aa, images in itertools.product(METHODS, (False, True), (False, True)):
            s = {"mask_method": method, "antialias": aa, "images": images, "width": w, "height": h}
            req = sweep_request(w, h, mask_method=method, antialias=aa, images=images)
            t = timed_runs(req, plan, cfgd["repeat_budget_s"], cfgd["max_repeats"])
            per = [ref.error(m) for ref, m in zip(refs, t.pop("masks"))]
            s.update(t)
            s["error"] = pooled(per)
            s["per_sun"] = [{"az": a, "el": e, "iou": _iou(c), "boundary_px": c["boundary_px"],
                             "fp": c["fp"], "fn": c["fn"]} for (a, e), c in zip(suns, per)]
            log(f"speed/error: {setting_name(s)}: {s['fps']:.2f} frames/s, IoU {s['error']['iou']:.5f} "
                f"({s['runs']} runs)")
            settings.append(s)
        del refs
    _pareto(settings)
    return {"suns": suns, "settings": settings}


def _iou(c: dict) -> float:
    u = c["tp"] + c["fp"] + c["fn"]
    return 1.0 if u == 0 else c["tp"] / u


def _dominated(s: dict, pool: list[dict]) -> bool:
    e, v = 1 - s["error"]["iou"], s["fps"]
    return any((1 - o["error"]["iou"] <= e and o["fps"] >= v) and (1 - o["error"]["iou"] < e or o["fps"] > v)
               for o in pool if o is not s)


def _pareto(settings: list[dict]) -> None:
    """``pareto``: on the front of all settings; ``pareto_images``: on the front of the settings
    that keep the images (what a user who needs the pictures chooses from)."""
    with_images = [s for s in settings if s["images"]]
    for s in settings:
        s["pareto"] = not _dominated(s, settings)
        s["pareto_images"] = bool(s["images"]) and not _dominated(s, with_images)


# ---------------------------------------------------------------------------
# cost split


def _median_time(fn, repeats: int = 5) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def cost_split(cfgd: dict, pipeline: dict | None = None, grid_rows: list | None = None) -> dict:
    """Where one frame's time goes, from one instrumented render a pass (POV-Ray statistics on)."""
    from shadowgt import settings as scfg
    from shadowgt.request import JobRequest
    from shadowgt.store import atomic_write
    from shadowgt.mask import (default_difference_threshold, difference_cast_shadow_mask, encode_png,
                             exact_cast_shadow_mask, linear_to_srgb8)
    from shadowgt.truth.cast import darkest_albedo
    from shadowgt.plan import plan_frames
    from shadowgt.region import cast_shadow_region
    from shadowgt.scene import Pass, batch_scene_text, object_bounds, prepare_scene

    from bench.povstats import instrumented_render

    w, h = cfgd["split_res"]
    cyl = load_example("paper_cylinder.json")
    cyl["camera"].update(width_px=w, height_px=h)
    if cfgd.get("split_cyl_end"):
        cyl["time"]["end"] = cfgd["split_cyl_end"]
    urban = load_example("urban_block.json")
    urban["camera"].update(width_px=w, height_px=h)
    # sun: the whole sequence's plan, per frame
    sun_cost = {}
    for name, rq in (("cylinder", cyl), ("urban", urban)):
        jr = JobRequest.model_validate(rq)
        t = _median_time(lambda: plan_frames(jr), 3)
        sun_cost[name] = {"frames": len(plan_frames(jr)), "plan_s": t}
    cyl_req = JobRequest.model_validate(cyl)
    cyl_plan = plan_frames(cyl_req)
    k = len(cyl_plan) // 2
    cyl_sun = (float(cyl_plan.sun_azimuth_scene_deg[k]), float(cyl_plan.sun_apparent_elevation_deg[k]))
    n_obj = cfgd["split_objects"]
    urban_plan = plan_frames(JobRequest.model_validate(urban))
    k = len(urban_plan) // 2
    urban_sun = (float(urban_plan.sun_azimuth_scene_deg[k]), float(urban_plan.sun_apparent_elevation_deg[k]))
    cases = [
        ("cylinder, difference + images", dict(cyl, output={"mask_method": "difference", "images": True}), cyl_sun),
        ("cylinder, exact mask only", dict(cyl, output={"mask_method": "exact", "images": False}), cyl_sun),
        (f"{n_obj} objects, exact mask only", grid_request(n_obj, w, h, mask_method="exact", images=False), (200.0, 35.0)),
        (f"urban block ({len(urban['scene']['objects'])} objects), difference + images", urban, urban_sun),
    ]
    rows = []
    for label, rq, (az, el) in cases:
        log(f"cost split: {label}")
        req = JobRequest.model_validate(rq)
        plan = known_sun_plan([(az, el)])
        sun = plan.sun_direction_enu
        t_prep = _median_time(lambda: prepare_scene(req), 3)
        scene = prepare_scene(req)
        exact = req.output.mask_method.value == "exact"
        passes = [Pass.mask] if exact else [Pass.image, Pass.shadowless]
        region = None
        if exact:
            bounds = [object_bounds(o) for o in req.scene.objects]
            t_region = _median_time(lambda: cast_shadow_region(scene.camera, bounds, sun[0], req.scene.ground.z_m), 3)
            region = cast_shadow_region(scene.camera, bounds, sun[0], req.scene.ground.z_m)
        else:
            t_region = 0.0
        texts = [batch_scene_text(scene, sun, [p]) for p in passes]
        t_text = sum(_median_time(lambda p=p: batch_scene_text(scene, sun, [p]), 5) for p in passes)
        pov = [instrumented_render(t, w, h, region=region) for t in texts]
        imgs = []
        for r in pov:
            img = r.pop("image")
            if region is not None:
                img = img * region.mask(h, w)[..., None]
            imgs.append(img)
        if exact:
            t_mask = _median_time(lambda: exact_cast_shadow_mask(imgs[0]))
            mask = exact_cast_shadow_mask(imgs[0])
        else:
            darkest = darkest_albedo(req)

            def diff():
                thr = default_difference_threshold(el, darkest, scfg.SUN_INTENSITY)
                return difference_cast_shadow_mask(imgs[0], imgs[1], threshold=thr)

            t_mask = _median_time(diff)
            mask = diff()
        with scratch() as d:
            def store():
                atomic_write(d / "masks" / "000000.png", encode_png(mask))
                if req.output.images:
                    atomic_write(d / "images" / "000000.png", encode_png(linear_to_srgb8(imgs[0])))
                    atomic_write(d / "shadowless" / "000000.png", encode_png(linear_to_srgb8(imgs[1])))

            t_store = _median_time(store)
        # what the pipeline takes a frame over a sequence of the same scene (measured elsewhere when given)
        key = "difference" if "difference" in label else "exact"
        if "cylinder" in label and pipeline and key in pipeline:
            pipe_frame = pipeline[key]
        elif "urban" in label and pipeline and "urban" in pipeline:
            pipe_frame = pipeline["urban"]
        elif "objects" in label and grid_rows:
            pipe_frame = next((g["exact_frame_s"] for g in grid_rows if g["objects"] == n_obj), None)
        else:
            pipe_frame = None
        if pipe_frame is None:
            if "urban" in label:
                idx = np.unique(np.linspace(0, len(urban_plan) - 1, 48).round().astype(int))
                pipe_frame = render_sequence(rq, urban_plan, idx)["wall_s"] / len(idx)
            else:
                seq = cyl_plan if "cylinder" in label else known_sun_plan(sweep_suns(8))
                pipe_frame = render_sequence(rq, seq)["wall_s"] / len(seq)
        rows.append({
            "label": label, "passes": len(passes), "region_px": region.pixels if region is not None else w * h,
            "sun_s": (sun_cost["urban"]["plan_s"] / sun_cost["urban"]["frames"] if "urban" in label
                      else sun_cost["cylinder"]["plan_s"] / sun_cost["cylinder"]["frames"]),
            "scene_s": t_text + t_prep / max(1, len(cyl_plan)), "prepare_scene_s": t_prep, "region_s": t_region,
            "startup_s": sum(r["startup_s"] for r in pov), "parse_s": sum(r["parse_s"] + r["bounding_s"] for r in pov),
            "trace_s": sum(r["trace_s"] for r in pov), "povray_wall_s": sum(r["wall_s"] for r in pov),
            "povray_cpu_s": sum(r["cpu_s"] for r in pov), "read_ppm_s": sum(r["read_ppm_s"] for r in pov),
            "mask_s": t_mask, "storage_s": t_store, "pipeline_frame_s": pipe_frame,
            "stats_found": all(r["stats_found"] for r in pov),
        })
    return {"rows": rows, "sun": sun_cost, "res": (w, h)}


# ---------------------------------------------------------------------------
# cost growth with objects


def object_growth(cfgd: dict) -> dict:
    w, h = cfgd["grid_res"]
    els = [10, 20, 35, 50, 65, 80, 30, 45]
    suns = [(k * 45.0 % 360.0, float(els[k % len(els)])) for k in range(cfgd["grid_suns"])]
    plan = known_sun_plan(suns)
    one = known_sun_plan(suns[:1])
    rows = []
    for n in cfgd["object_counts"]:
        log(f"cost growth: {n} objects")
        row = {"objects": n}
        for key, method, images in (("exact", "exact", False), ("difference_images", "difference", True)):
            rq = grid_request(n, w, h, mask_method=method, images=images)
            r = render_sequence(rq, plan)
            row[key + "_frame_s"] = r["wall_s"] / len(plan)
        # latency: one exact mask alone (one POV-Ray process)
        rq = grid_request(n, w, h, mask_method="exact", images=False)
        lat = [render_sequence(rq, one)["wall_s"] for _ in range(3)]
        row["exact_single_frame_s"] = statistics.median(lat)
        rows.append(row)
    return {"rows": rows, "res": (w, h), "suns": len(suns)}


# ---------------------------------------------------------------------------
# plots


def plot_speed_error(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings = res["sweep"]["settings"]
    _pareto(settings)
    nonzero = [1 - s["error"]["iou"] for s in settings if s["error"]["iou"] < 1.0]
    floor = 10.0 ** (np.floor(np.log10(min(nonzero))) - 1) if nonzero else 1e-6
    resolutions = sorted({(s["width"], s["height"]) for s in settings})
    markers = dict(zip(resolutions, ["o", "s", "^", "D"]))
    colors = {"exact": "tab:blue", "difference": "tab:orange"}
    fig, ax = plt.subplots(figsize=(11.5, 6.5), dpi=110)

    def err_of(s):
        return max(1 - s["error"]["iou"], floor)

    for s in settings:
        err = err_of(s)
        c = colors[s["mask_method"]]
        mk = markers[(s["width"], s["height"])]
        if s["antialias"]:
            ax.scatter(err, s["fps"], marker=mk, s=230, facecolors="none", edgecolors="black", linewidths=1.0, zorder=3)
        ax.scatter(err, s["fps"], marker=mk, s=60, facecolors=c if s["images"] else "none", edgecolors=c,
                   linewidths=1.6, zorder=4)
    for key, color, ls, label in (("pareto", "crimson", "-", "Pareto front, all settings"),
                                  ("pareto_images", "purple", "--", "Pareto front, images on")):
        front = sorted((s for s in settings if s[key]), key=lambda s: (1 - s["error"]["iou"], -s["fps"]))
        if not front:
            continue
        xs = [err_of(s) for s in front]
        ys = [s["fps"] for s in front]
        ax.plot(xs, ys, ls, color=color, lw=1.4, zorder=2, marker="*", ms=13, mfc=color, mec=color)
        for s, x, y in zip(front, xs, ys):
            ax.annotate(f"{s['mask_method']} {s['width']}×{s['height']}{' AA' if s['antialias'] else ''}"
                        f"{' +images' if s['images'] else ', mask only'}", (x, y), textcoords="offset points",
                        xytext=(9, -3 if key == "pareto" else -13), fontsize=7.5, color=color)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.axvline(floor, color="grey", lw=0.6, ls=":")
    ax.set_xlim(floor / 3, None)
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("error against the analytic reference: 1 − IoU, pooled over the sun sweep "
                  f"(log; on the dotted line at {floor:g}: no wrong pixel at all)")
    ax.set_ylabel("frames/s (median of runs, log)")
    ax.set_title(f"shadowgt: speed against error ({len(res['sweep']['suns'])} suns, elevations 1°–89°)")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], marker="o", ls="", color=colors[m], label=f"mask {m}") for m in METHODS]
    handles += [Line2D([], [], marker=markers[r], ls="", color="grey", mfc="none", label=f"{r[0]}×{r[1]}")
                for r in resolutions]
    handles += [Line2D([], [], marker="o", ls="", color="grey", label="images on (filled)"),
                Line2D([], [], marker="o", ls="", color="grey", mfc="none", label="images off (hollow)"),
                Line2D([], [], marker="o", ls="", color="none", mec="black", mew=1.0, ms=14, label="anti-aliasing on (ring)"),
                Line2D([], [], color="crimson", marker="*", ms=10, label="Pareto front, all settings"),
                Line2D([], [], color="purple", ls="--", marker="*", ms=10, label="Pareto front, images on")]
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.9)
    ax.grid(True, which="both", alpha=0.25)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_cost_growth(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.6), dpi=110)
    settings = res["sweep"]["settings"]
    for (method, images, aa), style in {("exact", False, False): ("tab:blue", "o-"),
                                        ("exact", True, False): ("tab:blue", "s--"),
                                        ("difference", False, False): ("tab:orange", "o-"),
                                        ("difference", True, False): ("tab:orange", "s--"),
                                        ("difference", True, True): ("tab:red", "^:")}.items():
        pts = sorted((s["width"] * s["height"], s["median_frame_s"]) for s in settings
                     if s["mask_method"] == method and s["images"] == images and s["antialias"] == aa)
        if pts:
            a1.plot([p[0] / 1e6 for p in pts], [p[1] for p in pts], style[1], color=style[0],
                    label=f"{method}{', images' if images else ', mask only'}{', AA' if aa else ''}")
    a1.set_xscale("log")
    a1.set_yscale("log")
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator

    sizes = sorted({(s["width"], s["height"]) for s in settings})
    a1.xaxis.set_major_locator(FixedLocator([w * h / 1e6 for w, h in sizes]))
    a1.xaxis.set_major_formatter(FuncFormatter(
        lambda v, _: next((f"{w}×{h}\n{w * h / 1e6:.2f} MP" for w, h in sizes if abs(w * h / 1e6 - v) < 1e-9), "")))
    a1.xaxis.set_minor_locator(NullLocator())
    a1.xaxis.set_minor_formatter(NullFormatter())
    a1.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    a1.set_xlabel("pixels a frame (log)")
    a1.set_ylabel("wall seconds a frame (log)")
    a1.set_title("cost against image size (sweep scene)")
    a1.grid(True, which="both", alpha=0.25)
    a1.legend(fontsize=8)
    rows = res["objects"]["rows"]
    ns = [r["objects"] for r in rows]
    a2.plot(ns, [r["exact_frame_s"] for r in rows], "o-", color="tab:blue", label="exact mask, per frame in a sequence")
    a2.plot(ns, [r["difference_images_frame_s"] for r in rows], "s--", color="tab:orange",
            label="difference + images, per frame in a sequence")
    a2.plot(ns, [r["exact_single_frame_s"] for r in rows], "^:", color="tab:green",
            label="exact mask, one frame alone (latency)")
    a2.axhline(1.0, color="grey", lw=0.8, ls=":")
    a2.text(ns[0], 1.03, "1 s", fontsize=8, color="grey")
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    w, h = res["objects"]["res"]
    a2.set_xlabel("objects in the scene (log)")
    a2.set_ylabel("wall seconds a frame (log)")
    a2.set_title(f"cost against object count ({w}×{h})")
    a2.grid(True, which="both", alpha=0.25)
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# ---------------------------------------------------------------------------


def run(quick: bool = False, out: Path | None = None, pipeline: dict | None = None) -> dict:
    """``pipeline``: s/frame of the cylinder sequence already measured at the split's size
    ({"difference": …, "exact": …}, from bench/throughput.py), so it is not rendered again."""
    cfgd = config(quick)
    res = {"config": {k: v for k, v in cfgd.items()}}
    res["sweep"] = sweep(cfgd)
    res["objects"] = object_growth(cfgd)
    res["split"] = cost_split(cfgd, pipeline, res["objects"]["rows"])
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        plot_speed_error(res, out / "speed_vs_error.png")
        plot_cost_growth(res, out / "cost_growth.png")
    return res


def markdown(res: dict) -> str:
    sw = res["sweep"]
    settings = sw["settings"]
    _pareto(settings)
    els = sorted({e for _, e in sw["suns"]})
    lines = [
        f"Scene: a vertical cylinder (r 0.3 m, 2 m) and a box (1.4 × 0.7 × 1.2 m, yawed 37° so that no swept sun azimuth grazes a face exactly) on a grey ground, one "
        f"fixed oblique camera (bench/scenes.py). {len(sw['suns'])} suns: azimuth every {360 / len(sw['suns']):g}°, "
        f"elevations cycling through {', '.join(f'{e:g}' for e in els)}°. Reference: tests/analytic.py ray cast "
        "(shadows on the ground and of one object on the other). Each setting renders the whole sun sweep as one "
        "sequence through FrameRenderer (default processes), masks and files stored as in a job; it is repeated "
        f"while it takes under {res['config']['repeat_budget_s']:g} s in all (at most {res['config']['max_repeats']} run{'s' if res['config']['max_repeats'] > 1 else ''}), "
        "and the median run gives s/frame and frames/s. Error figures pool the confusion counts of all suns; "
        "“worst IoU” is the worst single sun; “boundary px” is the largest distance from a wrong pixel to the "
        "one-pixel band along a reference edge (0: every wrong pixel touches a reference edge).",
        "",
    ]
    rows = []
    for s in sorted(settings, key=lambda s: (s["width"], s["mask_method"] != "exact", s["antialias"], s["images"])):
        e = s["error"]
        rows.append([f"{s['width']}×{s['height']}", s["mask_method"], "on" if s["antialias"] else "off",
                     "on" if s["images"] else "off", f(s["median_frame_s"], 3), f(s["fps"], 2), s["runs"],
                     f"{e['iou']:.5f}", f"{e['min_frame_iou']:.4f}", f"{e['precision']:.5f}", f"{e['recall']:.5f}",
                     f"{e['ber']:.2e}" if e["ber"] else "0", f(e["max_boundary_px"], 1), f"{e['wrong_px']:,}",
                     " ".join(x for x, k in (("★", "pareto"), ("◆", "pareto_images")) if s.get(k))])
    lines.append(md_table(["size", "mask", "AA", "images", "s/frame", "frames/s", "runs", "IoU", "worst IoU",
                           "precision", "recall", "BER", "boundary px", "wrong px", "Pareto"], rows,
                          "lllrrrrrrrrrrrl"))
    lines += ["", "Reading it: the exact mask is sampled at pixel centres like the reference, so where it differs at "
              "all it is on pixels along an edge (floating-point ties), and anti-aliasing never touches it (it smooths the images "
              "only). The difference method thresholds a drop in light: it misses cast shadow on surfaces lit at "
              "grazing incidence (the drop falls under a threshold set for the darkest horizontal surface), and "
              "with anti-aliasing it thresholds pixel averages, so a partly shadowed pixel flips at a coverage that "
              "depends on its albedo and incidence; thin slivers (a shadow on a surface seen edge-on) then show up "
              "away from any reference edge. With images on, the exact mask needs three passes (mask + both "
              "images) in two POV-Ray processes a batch, run one after the other, so it is slower than the "
              "difference method, whose two images are its mask.", "",
              "Pareto: ★ on the front of all settings (no other setting is both at least as fast and at least as "
              "accurate), ◆ on the front of the settings that keep the images.", "",
              "![frames/s against 1 − IoU](speed_vs_error.png)", ""]
    # where the difference method goes wrong
    diff = [s for s in settings if s["mask_method"] == "difference"]
    if diff:
        worst = {}
        for s in diff:
            for p in s["per_sun"]:
                iou = p["iou"]
                # reference pixels = tp + fn, tp from IoU = tp / (tp + fp + fn)
                tp = iou * (p["fp"] + p["fn"]) / (1 - iou) if iou < 1 else None
                ref = None if tp is None else round(tp + p["fn"])
                if p["el"] not in worst or iou < worst[p["el"]][0]:
                    worst[p["el"]] = (iou, ref, s)
        lines.append("Difference method, IoU by sun elevation (worst over its settings and azimuths; reference "
                     "shadow pixels of that frame): " + ", ".join(
                         f"{e:g}° {v[0]:.4f}" + (f" ({v[1]:,} px)" if v[1] is not None else "")
                         for e, v in sorted(worst.items())) + ".")
        exact = [s for s in settings if s["mask_method"] == "exact"]
        if exact:
            ex_iou = min(s["error"]["iou"] for s in exact)
            ex_wrong = sum(s["error"]["wrong_px"] for s in exact)
            lines.append(f"Exact method: lowest pooled IoU over its {len(exact)} settings {ex_iou:.6f}, "
                         f"{ex_wrong:,} wrong pixels in all, largest boundary error "
                         f"{f(max(s['error']['max_boundary_px'] for s in exact), 1)} px.")
        lines.append("")
    # cost split
    sp = res["split"]
    w, h = sp["res"]
    lines += [f"### Per-frame cost split ({w}×{h})", "",
              "One frame rendered the paper's way for the split: one POV-Ray process a pass, statistics on (`+GS`); "
              "POV-Ray's own Parse (+ Bounding) and Trace Time lines, start-up = the process's wall − parse − trace. "
              "Sun = planning the whole sequence (SPA, vectorised) ÷ frames; scene = `batch_scene_text` for the "
              "frame's passes and `prepare_scene` once a sequence, shared out; region = `cast_shadow_region` (exact mask "
              "only: where a cast shadow can fall); traced px = the pixels POV-Ray traces (the exact mask traces only where a cast shadow can fall); mask = numpy; storage = sRGB "
              "conversion, PNG encode and atomic write of every file of the frame. The last columns are what the "
              "pipeline actually takes a frame over a whole sequence (the cylinder's, the urban sample of Table 1, the object grid's), where up to 8 frames share a POV-Ray process and "
              "16 processes run at once.", ""]
    srows = []
    for r in sp["rows"]:
        total = r["sun_s"] + r["scene_s"] + r["region_s"] + r["povray_wall_s"] + r["read_ppm_s"] + r["mask_s"] + r["storage_s"]
        srows.append([r["label"], r["passes"], f"{r['region_px']:,}", f"{r['sun_s'] * 1e3:.3f}", f"{r['scene_s'] * 1e3:.2f}", f"{r['region_s'] * 1e3:.2f}",
                      f"{r['startup_s'] * 1e3:.0f}", f"{r['parse_s'] * 1e3:.0f}", f"{r['trace_s'] * 1e3:.0f}",
                      f"{r['read_ppm_s'] * 1e3:.1f}", f"{r['mask_s'] * 1e3:.2f}", f"{r['storage_s'] * 1e3:.1f}",
                      f"{total * 1e3:.0f}", f"{r['povray_cpu_s'] * 1e3:.0f}", f"{r['pipeline_frame_s'] * 1e3:.0f}"])
    lines.append(md_table(["frame", "passes", "traced px", "sun ms", "scene ms", "region ms", "POV-Ray start-up ms", "parse ms", "trace ms",
                           "read PPM ms", "mask ms", "storage ms", "sum ms", "POV-Ray CPU ms",
                           "pipeline ms/frame"], srows, "lrrrrrrrrrrrrrr"))
    su = sp["sun"]
    lines += ["", f"Sun planning: cylinder {su['cylinder']['frames']} frames in {su['cylinder']['plan_s'] * 1e3:.1f} ms; "
              f"urban week {su['urban']['frames']:,} frames in {su['urban']['plan_s'] * 1e3:.0f} ms "
              f"({su['urban']['plan_s'] / su['urban']['frames'] * 1e6:.1f} µs a frame).", ""]
    # growth
    og = res["objects"]
    w, h = og["res"]
    lines += [f"### Cost growth", "", "Against image size: the sweep table above (also the left plot). "
              f"Against object count: a grid of small boxes and cylinders in turn over 20 m × 20 m, {w}×{h}, "
              f"{og['suns']} suns a sequence; per frame = sequence wall ÷ frames (FrameRenderer, default processes); "
              "latency = one exact mask rendered alone (median of 3).", ""]
    orows = [[r["objects"], f(r["exact_frame_s"], 3), f(r["difference_images_frame_s"], 3),
              f(r["exact_single_frame_s"], 3)] for r in og["rows"]]
    lines.append(md_table(["objects", "exact mask s/frame", "difference + images s/frame",
                           "exact mask, one frame alone s"], orows))
    big = og["rows"][-1]
    lines += ["", f"{big['objects']:,} objects at {w}×{h}: an exact mask takes {big['exact_frame_s']:.3f} s a frame in a "
              f"sequence and {big['exact_single_frame_s']:.3f} s alone: "
              f"{'under' if big['exact_single_frame_s'] < 1.0 else 'NOT under'} 1 s.", "",
              "![cost growth](cost_growth.png)"]
    return "\n".join(lines)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    r = run(a.quick, Path(a.out) if a.out else None)
    print(markdown(r))
