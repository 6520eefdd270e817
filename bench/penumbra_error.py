"""The penumbra's error against its cost (issue 23): today's plain sampling against the adaptive one, in one run.

Error: against the exact share of a uniform disc, through the real renderer (``FrameRenderer``, POV-Ray) at
96×72: a wall's straight top edge (the closed-form circular segment), a 3 m tank's straight side and its
rounded tip (a 6,400-point quadrature of the analytic ray cast, tests/test_penumbra.py); mean and max |error|
over the band (reference strictly between 0.002 and 0.998), the PNG's 1/255 rounding included.

Cost: seconds a frame on bench/truth_cost.py's scenes (the paper's cylinder, the urban block, 256×192, their
first daylight frames), the exact mask alone and with each penumbra, rounds interleaved, medians. "Plain" is
the sampling before issue 23 (two thirds of N over the area, one third on the rim, all traced in the union of
the batch's shadow regions), run here from a copy of its code.

    python3 bench/penumbra_error.py [--rounds 2] [--frames 16] [--out docs]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import load_example, log, machine_info, md_table, publish  # noqa: E402
from shadowgt.request import JobRequest  # noqa: E402
from shadowgt.passes import SunPasses, SunSet  # noqa: E402
from shadowgt.penumbra import disc_sample_directions, disc_samples, penumbra_png_values  # noqa: E402
from shadowgt.pipeline import FrameRenderer, FrameStatus  # noqa: E402
from shadowgt.plan import plan_frames  # noqa: E402
from shadowgt.store import FrameStore  # noqa: E402
from shadowgt.truth import penumbra as kind  # noqa: E402

BEGIN, END = "<!-- penumbra:begin -->", "<!-- penumbra:end -->"
SCENES = {"cylinder": "paper_cylinder.json", "urban block": "urban_block.json"}
ERROR_RUNS = [("plain", 96), ("plain", 192), ("plain", 384), ("adaptive", 48), ("adaptive", 96), ("adaptive", 192)]


def _plain_sun_passes(self, indices):
    job = self.job
    n = job.request.output.penumbra_samples
    sun = job.plan.sun_direction_enu
    dirs = {i: disc_sample_directions(sun[i], float(self.disc_radius_deg[i]), n) for i in indices}
    region, todo = None, list(indices)
    if job.trace_only_shadow_region:
        todo = []
        for i in indices:
            rs = [r for r in (job.shadow_region(d) for d in dirs[i]) if r is not None]
            if rs:
                todo.append(i)
                for r in rs:
                    region = r.union(region)
        if region is not None:
            region = region.scaled(job.canvas_scale)
    if not todo:
        return SunPasses()
    labels = [(i, k) for i in todo for k in range(n)]
    per = job.suns_per_frame * kind.PENUMBRA_PACKED_FRAMES_PER_PROCESS
    return SunPasses([SunSet(np.array([dirs[i][k] for i, k in labels]), labels, region, suns_per_process=per)])


def _plain_collect(self, indices, passes, masks):
    w, h = self.job.canvas_size
    _, weights = disc_samples(self.job.request.output.penumbra_samples)
    counts = {i: (np.zeros((h, w)), np.zeros((h, w), dtype=np.uint16)) for i in indices}
    for s, hits in zip(passes.sets, masks):
        for (i, k), hit in zip(s.labels, hits):
            counts[i][0][hit] += weights[k]
            counts[i][1][hit] += 1
    return counts


def _plain_finish(self, frame):
    fraction, samples = frame.extras[self.name]
    if self.job.warp is not None:
        fraction, samples = self.job.warp.mask(fraction), self.job.warp.mask(samples)
    from shadowgt.mask import encode_png

    png = penumbra_png_values(fraction, samples, self.job.request.output.penumbra_samples)
    return [(kind.PENUMBRA_FILE, encode_png(png))]


@contextmanager
def method(name: str):
    """The penumbra kind as it is (``adaptive``) or as it was before issue 23 (``plain``)."""
    saved = {k: getattr(kind.Penumbra, k) for k in ("sun_passes", "collect", "finish")}
    if name == "plain":
        kind.Penumbra.sun_passes, kind.Penumbra.collect, kind.Penumbra.finish = (
            _plain_sun_passes, _plain_collect, _plain_finish)
    try:
        yield
    finally:
        for k, v in saved.items():
            setattr(kind.Penumbra, k, v)


def errors(samples: int) -> dict[str, tuple[float, float, int]]:
    from scipy.ndimage import binary_dilation

    from tests import test_penumbra as t

    pen, radius = t.render_penumbra(t.EDGE_CAMERA, [t.WALL], t.EDGE_SUN, samples)
    ref = t.edge_fraction(t.EDGE_CAMERA, t.EDGE_SUN, radius)
    band = (ref > 0.002) & (ref < 0.998)
    e = np.abs(pen - ref)[band]
    out = {"straight edge": (float(e.mean()), float(e.max()), int(band.sum()))}
    for view, cam in (("cylinder side", t.TANK_SIDE_CAMERA), ("cylinder tip", t.TANK_TIP_CAMERA)):
        pen, radius = t.render_penumbra(cam, [t.TANK], t.TANK_SUN, samples)
        px = np.nonzero(binary_dilation((pen > 0) & (pen < 1), iterations=2))
        ref = t.tank_fraction(cam, t.TANK_SUN, radius, px)
        band = (ref > 0.002) & (ref < 0.998)
        e = np.abs(pen[px] - ref)[band]
        out[view] = (float(e.mean()), float(e.max()), int(band.sum()))
    return out


def run_once(scene: str, penumbra: bool, frames: int) -> float:
    req = load_example(SCENES[scene])
    req["camera"].update(width_px=256, height_px=192)
    req["output"] = {"mask_method": "exact", "images": False, "penumbra": penumbra}
    r = JobRequest.model_validate(req)
    plan = plan_frames(r)
    day = [i for i in range(len(plan)) if plan.sun_up[i]][:frames]
    out = Path(tempfile.mkdtemp(prefix="shadowgt-penumbra-"))
    try:
        t0 = time.perf_counter()
        res = FrameRenderer(r, plan, FrameStore(out)).render(day)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    assert all(x.status is FrameStatus.done for x in res), [x.error for x in res if x.error][:3]
    return wall / len(day)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--frames", type=int, default=16)
    a = ap.parse_args()
    load0, t_start = os.getloadavg(), time.time()
    err = {}
    for name, n in ERROR_RUNS:
        log(f"penumbra error: {name}, N = {n}")
        with method(name):
            err[f"{name} {n}"] = errors(n)
    settings = [("mask", False, None), ("plain", True, "plain"), ("adaptive", True, "adaptive")]
    cost: dict[str, dict[str, list[float]]] = {s: {k: [] for k, *_ in settings} for s in SCENES}
    for rnd in range(a.rounds):
        order = settings[rnd % 3:] + settings[: rnd % 3]
        for scene in SCENES:
            for key, pen, name in order:
                log(f"penumbra cost round {rnd + 1}/{a.rounds}: {scene}, {key}")
                with method(name or "adaptive"):
                    cost[scene][key].append(run_once(scene, pen, a.frames))
    res = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(t_start)), "git": machine_info()["git"],
           "load_start": load0, "load_end": os.getloadavg(), "minutes": (time.time() - t_start) / 60,
           "rounds": a.rounds, "frames": a.frames, "errors": err,
           "s_per_frame": {s: {k: statistics.median(v) for k, v in per.items()} for s, per in cost.items()},
           "runs": cost}
    out = ROOT / a.out
    publish(res, markdown(res), json_path=out / "penumbra_error.json", page=out / "BENCHMARKS.md",
            markers=(BEGIN, END))
    return 0


def markdown(res: dict) -> str:
    views = ["straight edge", "cylinder side", "cylinder tip"]
    rows = [[k] + [f"{res['errors'][k][v][0]:.4f} / {res['errors'][k][v][1]:.4f}" for v in views]
            for k in res["errors"]]
    err_table = md_table(["method, N", *[f"{v}: mean / max"for v in views]], rows, "lrrr")
    rows = []
    for scene, per in res["s_per_frame"].items():
        for key in ("mask", "plain", "adaptive"):
            pen = per[key] - per["mask"]
            rows.append([scene, {"mask": "exact mask alone", "plain": "+ penumbra, plain 96",
                                 "adaptive": "+ penumbra, adaptive 96"}[key], f"{per[key]:.3f}",
                         " / ".join(f"{x:.3f}" for x in res["runs"][scene][key]),
                         "" if key == "mask" else f"{pen:.3f}",
                         f"{(per['adaptive'] - per['mask']) / (per['plain'] - per['mask']):.2f}×" if key == "adaptive" else ""])
    cost_table = md_table(["scene", "output", "s/frame (median)", "each round", "penumbra's share, s/frame",
                           "adaptive / plain"], rows, "llrrrr")
    return "\n".join([
        BEGIN, "## K.1 Penumbra: error against cost (issue 23)", "",
        f"Written by `python3 bench/penumbra_error.py` on {res['date_utc']} UTC in {res['minutes']:.1f} min, code at "
        f"{res['git']} (load average {res['load_start'][0]:.2f} at start, {res['load_end'][0]:.2f} at end: a shared "
        "2-core machine, other engineers' jobs running). Errors against the exact disc integral through the real "
        "renderer at 96×72 (a wall's straight top edge: the closed-form segment; a 3 m tank's straight side and "
        "rounded tip: a 6,400-point quadrature of the analytic ray cast), mean / max |error| over the band, the "
        "PNG's 1/255 rounding included. Plain: the sampling before issue 23 (two thirds of N over the area, one "
        "third on the rim). Adaptive: N/3 samples on the rim, N/4 at 0.85 and N/6 at 0.5 of the disc's radius, then "
        "2 (on the 0.5 circle 3) between each pair of neighbouring samples of a circle that disagree, in the band "
        "only, traced in windows of their own; the fraction from the polyline through the edge's crossings of the "
        "circles (docs/design-truth.md).", "",
        err_table, "",
        f"Cost on bench/truth_cost.py's scenes at 256×192, {res['frames']} daylight frames, {res['rounds']} "
        "interleaved rounds, medians, the same run:", "",
        cost_table, "", END])


if __name__ == "__main__":
    sys.exit(main())
