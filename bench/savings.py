"""What each saving is worth: the renderer with and without it, in one run.

Scene: the paper's cylinder (examples/paper_cylinder.json), exact masks, 512×384.

- **Region**: tracing only where a cast shadow can fall, against every pixel.
- **Batching and processes**: one POV-Ray process a frame one after another, against several
  frames a process and many processes at once.
- **Images**: a mask-only job against one that also keeps both images.
- **Reuse** (opt-in): at the paper's 10 s step, frames reused while no shadow tip moved the
  tolerance, against rendering every frame: speed, and the error it introduces.

Writes a section between markers into docs/BENCHMARKS.md (kept by bench/run.py? no: run.py
rewrites the page, so run this after it) and its figures to docs/savings.json.

    python3 bench/savings.py [--out docs] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import publish  # noqa: E402
from shadowgt.request import JobRequest  # noqa: E402
from shadowgt.store import FileKind, FrameStore  # noqa: E402
from shadowgt.mask import read_mask_png  # noqa: E402
from shadowgt.pipeline import FrameRenderer, FrameStatus  # noqa: E402
from shadowgt.plan import plan_frames  # noqa: E402

BEGIN, END = "<!-- savings:begin -->", "<!-- savings:end -->"


def cylinder(**output) -> dict:
    req = json.loads((ROOT / "examples" / "paper_cylinder.json").read_text())
    req["output"] = {"mask_method": "exact", "images": False, **output}
    return req


def timed(req: dict, frames: int | None = None, **renderer) -> tuple[float, int, Path]:
    r = JobRequest.model_validate(req)
    plan = plan_frames(r)
    idx = list(range(len(plan) if frames is None else min(frames, len(plan))))
    out = Path(tempfile.mkdtemp(prefix="shadowgt-savings-"))
    t0 = time.perf_counter()
    res = FrameRenderer(r, plan, FrameStore(out), **renderer).render(idx)
    dt = time.perf_counter() - t0
    assert all(x.status is FrameStatus.done for x in res), [x.error for x in res if x.error][:3]
    return dt, len(idx), out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    n = 40 if a.quick else None
    load0 = os.getloadavg()
    rows = []

    def row(name, dt, frames, base=None, note=""):
        fps = frames / dt
        rows.append({"setting": name, "frames": frames, "wall_s": round(dt, 2), "frames_per_s": round(fps, 2),
                     "speedup": None if base is None else round(base / (dt / frames), 2), "note": note})
        return dt / frames

    # One process a frame, one after another, whole frame: the slowest honest way to use POV-Ray.
    seq_n = 20 if a.quick else 40
    dt, k, d = timed(cylinder(), frames=seq_n, processes=1, frames_per_process=1, trace_only_shadow_region=False)
    base = row("1 process, 1 frame a process, whole frame", dt, k, note=f"first {k} frames")
    shutil.rmtree(d)
    dt, k, d = timed(cylinder(), frames=seq_n, processes=1, frames_per_process=8, trace_only_shadow_region=False)
    row("1 process, 8 frames a process (animation), whole frame", dt, k, base, note=f"first {k} frames")
    shutil.rmtree(d)
    dt, k, d_full = timed(cylinder(), frames=n, trace_only_shadow_region=False)
    row("16 processes at once, 8 frames a process, whole frame", dt, k, base)
    dt, k, d_crop = timed(cylinder(), frames=n)
    row("… and only the shadow region traced (the default)", dt, k, base)
    same = all((read_mask_png(FrameStore(d_full).frame_path(FileKind.mask, i))
                == read_mask_png(FrameStore(d_crop).frame_path(FileKind.mask, i))).all() for i in range(k))
    rows[-1]["note"] = f"masks identical to the whole-frame run: {'yes' if same else 'NO'}"
    shutil.rmtree(d_full)
    shutil.rmtree(d_crop)
    dt, k, d = timed(cylinder(images=True), frames=n)
    row("… with both images kept too (images on)", dt, k, base)
    shutil.rmtree(d)

    # Reuse, at the paper's 10 s step: half an hour of the cylinder's afternoon.
    reuse_rows = []
    seq = cylinder()
    seq["time"] = {"start": "2012-06-23T16:00:00", "end": "2012-06-23T16:29:50" if not a.quick else "2012-06-23T16:09:50",
                   "step_s": 10}
    dt_full, k, d_full = timed(seq)
    reuse_rows.append({"tolerance_px": None, "frames": k, "rendered": k, "wall_s": round(dt_full, 2),
                       "frames_per_s": round(k / dt_full, 2), "speedup": 1.0, "mean_iou": 1.0, "worst_iou": 1.0,
                       "max_wrong_px": 0})
    for tol in (0.25, 0.5, 1.0, 2.0):
        s = json.loads(json.dumps(seq))
        s["output"]["reuse_tolerance_px"] = tol
        r = JobRequest.model_validate(s)
        plan = plan_frames(r)
        out = Path(tempfile.mkdtemp(prefix="shadowgt-savings-"))
        t0 = time.perf_counter()
        res = FrameRenderer(r, plan, FrameStore(out)).render(range(len(plan)))
        dt = time.perf_counter() - t0
        ious, wrong = [], []
        for i in range(len(plan)):
            a_ = read_mask_png(FrameStore(d_full).frame_path(FileKind.mask, i))
            b_ = read_mask_png(FrameStore(out).frame_path(FileKind.mask, i))
            union = (a_ | b_).sum()
            ious.append(1.0 if union == 0 else float((a_ & b_).sum() / union))
            wrong.append(int((a_ != b_).sum()))
        reuse_rows.append({"tolerance_px": tol, "frames": len(plan),
                           "rendered": sum(x.reused_from is None for x in res), "wall_s": round(dt, 2),
                           "frames_per_s": round(len(plan) / dt, 2), "speedup": round(dt_full / dt, 2),
                           "mean_iou": round(float(np.mean(ious)), 5), "worst_iou": round(float(min(ious)), 5),
                           "max_wrong_px": max(wrong)})
        shutil.rmtree(out)
    shutil.rmtree(d_full)

    load1 = os.getloadavg()
    result = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "load_start": load0, "load_end": load1,
              "savings": rows, "reuse": reuse_rows, "quick": a.quick}
    out_dir = ROOT / a.out

    md = [BEGIN, "## E. What each saving is worth", "",
          f"Written by `python3 bench/savings.py` on {result['date_utc']} UTC (load average "
          f"{load0[0]:.2f} at start, {load1[0]:.2f} at end). The paper's cylinder, exact masks, 512×384; "
          "one run each; speed-ups against the first row, measured in the same run.", "",
          "| setting | frames | wall s | frames/s | speed-up | note |", "| :--- | ---: | ---: | ---: | ---: | :--- |"]
    for r_ in rows:
        md.append(f"| {r_['setting']} | {r_['frames']} | {r_['wall_s']} | {r_['frames_per_s']} | "
                  f"{'1.00×' if r_['speedup'] is None else str(r_['speedup']) + '×'} | {r_['note']} |")
    md += ["", "**Reuse** (opt-in `output.reuse_tolerance_px`), at the paper's 10 s step "
           f"({reuse_rows[0]['frames']} frames, 16:00 onwards), against rendering every frame:", "",
           "| tolerance px | frames rendered | wall s | frames/s | speed-up | mean IoU vs full | worst IoU | most wrong px in a frame |",
           "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r_ in reuse_rows:
        md.append(f"| {'off' if r_['tolerance_px'] is None else r_['tolerance_px']} | {r_['rendered']} of {r_['frames']} | "
                  f"{r_['wall_s']} | {r_['frames_per_s']} | {r_['speedup']}× | {r_['mean_iou']} | {r_['worst_iou']} | "
                  f"{r_['max_wrong_px']} |")
    md += ["", END]
    publish(result, "\n".join(md), json_path=out_dir / "savings.json", page=out_dir / "BENCHMARKS.md",
            markers=(BEGIN, END))
    return 0


if __name__ == "__main__":
    sys.exit(main())
