"""C. The paper's Table 1 (Isaza, Salas & Raducanu 2013) on this machine: the tree, the cylinder
and the urban scene, time per image and per sequence beside the paper's figures.

    python3 bench/table1.py [--quick]
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from bench.common import f, hms, load_example, log, md_table, render_sequence, with_camera

# The paper's Table 1: seconds per image and hours per sequence.
PAPER = {
    "tree": {"s_per_image": 7.23, "sequence_h": 4.02},
    "cylinder": {"s_per_image": 5.23, "sequence_h": 3.05},
    "urban": {"s_per_image": 68.23, "sequence_h": 342.0},
}


def config(quick: bool) -> dict:
    tree, cyl, urban = (load_example(n) for n in ("paper_tree.json", "paper_cylinder.json", "urban_block.json"))
    if quick:
        tree, cyl, urban = (with_camera(r, width_px=128, height_px=96) for r in (tree, cyl, urban))
        cyl["time"]["end"] = "2012-06-23T15:47:00"
        return {"sets": [("tree", tree, None), ("cylinder", cyl, None), ("urban", urban, 24)], "quick": True}
    return {"sets": [("tree", tree, None), ("cylinder", cyl, None), ("urban", urban, 200)], "quick": False}


def run(quick: bool = False) -> dict:
    from shadowgt.request import JobRequest
    from shadowgt.plan import plan_frames

    rows = []
    for name, req, sample in config(quick)["sets"]:
        jr = JobRequest.model_validate(req)
        plan = plan_frames(jr)
        n = len(plan)
        if sample is not None and sample < n:
            idx = np.unique(np.linspace(0, n - 1, sample).round().astype(int))
        else:
            idx = np.arange(n)
        log(f"table 1: {name}, {len(idx)} of {n} frames")
        r = render_sequence(req, plan, idx)
        per_image = r["wall_s"] / len(idx)
        # one frame alone: the latency of a single image (median of 3, a mid-sequence frame)
        mid = [int(idx[len(idx) // 2])]
        alone = statistics.median(render_sequence(req, plan, mid)["wall_s"] for _ in range(3))
        rows.append({
            "name": name, "frames": n, "rendered": int(len(idx)), "sampled": len(idx) < n,
            "width": jr.camera.width_px, "height": jr.camera.height_px, "objects": len(jr.scene.objects),
            "mask_method": jr.output.mask_method.value, "images": jr.output.images, "processes": r["processes"],
            "wall_s": r["wall_s"], "s_per_image": per_image, "sequence_s": per_image * n, "single_frame_s": alone,
        })
    return {"rows": rows, "quick": quick}


def markdown(res: dict) -> str:
    rows = []
    notes = []
    for r in res["rows"]:
        p = PAPER[r["name"]]
        implied = p["sequence_h"] * 3600 / p["s_per_image"]
        seq = f"{hms(r['sequence_s'])}" + (" (extrapolated)" if r["sampled"] else "")
        rows.append([
            f"{r['name']} ({r['objects']} object{'s' if r['objects'] != 1 else ''}, {r['mask_method']}"
            f"{', images' if r['images'] else ''})",
            f"{r['frames']:,}" + (f" ({r['rendered']} rendered)" if r["sampled"] else ""),
            f"{r['width']}×{r['height']}", f(r["s_per_image"], 3), f(r["single_frame_s"], 2), f(p["s_per_image"], 2),
            f"{p['s_per_image'] / r['s_per_image']:,.0f}×", seq, f"{p['sequence_h']:g} h", f"{implied:,.0f}",
            hms(r["s_per_image"] * implied),
        ])
        if r["sampled"]:
            notes.append(
                f"- **{r['name']}: timed on {r['rendered']} frames** spread evenly over its {r['frames']:,} "
                f"(`np.linspace`), rendered in one FrameRenderer call with the default {r['processes']} processes "
                f"({r['wall_s']:.1f} s), **and extrapolated** as s/image × {r['frames']:,}.")
    out = [
        md_table(["data set", "frames", "size", "s/image (sequence)", "s/image (one frame alone)", "paper s/image",
                  "speed-up per image", "this machine, sequence", "paper, sequence", "paper's frames (h ÷ s/image)",
                  "this machine at the paper's frame count"], rows, "lrlrrrrrrrr"),
        "",
        "- s/image (sequence) = wall for the rendered frames ÷ frames, FrameRenderer in-process (what `shadowgt "
        "render` runs) with the default processes, all files stored; s/image (one frame alone) = a single frame "
        "rendered by itself (median of 3), which is mostly POV-Ray 3.7's start-up.",
        "- The paper's sequence times imply more frames than the examples hold for the tree and the cylinder "
        "(hours ÷ s/image); the column “at the paper's frame count” scales this machine's s/image to that count. "
        "The urban row is the example's own week (7 days × 10:00–17:00 every 10 s).",
    ] + notes
    urban = next((r for r in res["rows"] if r["name"] == "urban"), None)
    if urban:
        p = PAPER["urban"]["sequence_h"] * 3600
        out.append(f"- **The urban week: {hms(urban['sequence_s'])} on this machine (extrapolated) against the paper's "
                   f"{PAPER['urban']['sequence_h']:g} h, {p / urban['sequence_s']:,.0f}× less.**")
    return "\n".join(out)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    print(markdown(run(a.quick)))
