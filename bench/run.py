"""Run the whole benchmark and write ``docs/BENCHMARKS.md`` with its plots.

    python3 bench/run.py [--quick] [--out docs]

``--quick`` shrinks every size (about a minute, for development); the full run takes
at most about 20 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import re
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench import speed_error, table1, throughput  # noqa: E402
from bench.common import ROOT, hms, log, machine_info, md_table, publish  # noqa: E402


def _load(l) -> str:
    return " / ".join(f"{x:.2f}" for x in l)


def headline(res: dict) -> list[str]:
    tp, se, t1 = res["throughput"], res["speed_error"], res["table1"]
    ex = tp["inproc_exact"]
    out = [
        f"- **Throughput, {tp['label']}, difference + images:** the stack (redis-server, 2 workers, API) "
        f"{tp['stack']['fps']:.2f} frames/s against the paper's way {tp['baseline']['fps']:.3f} frames/s "
        f"(sampled and extrapolated): **{tp['ratio_stack']:.1f}×** (target ≥ {throughput.TARGET_STACK_RATIO:g}×).",
        f"- **Exact mask only, FrameRenderer in-process:** **{ex['fps']:.1f} frames/s** (target ≥ "
        f"{throughput.TARGET_EXACT_FPS:g}), {tp['ratio_exact']:.1f}× the paper's way (target ≥ "
        f"{throughput.TARGET_EXACT_RATIO:g}×), pooled IoU against the analytic reference **{ex['error']['iou']:.6f}** "
        f"({ex['error']['frames_iou_1']} of {tp['frames']} frames exactly 1.0).",
    ]
    urban = next((r for r in t1["rows"] if r["name"] == "urban"), None)
    if urban:
        out.append(f"- **The paper's urban week ({urban['frames']:,} frames, {urban['width']}×{urban['height']}, images):** "
                   f"{hms(urban['sequence_s'])} here, extrapolated from {urban['rendered']} frames, against the paper's "
                   f"342 h ({342 * 3600 / urban['sequence_s']:,.0f}× less); {urban['s_per_image']:.3f} s an image "
                   f"against 68.23 s.")
    st = se["sweep"]["settings"]
    speed_error._pareto(st)
    exact = [s for s in st if s["mask_method"] == "exact"]
    diff = [s for s in st if s["mask_method"] == "difference"]
    if exact and diff:
        n_frames = len(se["sweep"]["suns"]) * len(exact)
        ex_wrong = sum(s["error"]["wrong_px"] for s in exact)
        ex_off = sum(s["error"]["wrong_off_band_px"] for s in exact)
        out.append(
            f"- **Speed against error ({len(se['sweep']['suns'])} suns, 1°–89°, {len(st)} settings):** exact masks "
            f"pooled IoU {_span([s['error']['iou'] for s in exact], 6)} at every size and setting, {ex_wrong} wrong "
            f"pixels in {n_frames} frames ({ex_off} off a reference edge); the difference method pooled IoU "
            f"{_span([s['error']['iou'] for s in diff], 4)}, BER up to {max(s['error']['ber'] for s in diff):.1e}, "
            f"worst single sun {min(s['error']['min_frame_iou'] for s in diff):.4f} (see B for where).")
        fastest = max(st, key=lambda s: s["fps"])
        front = [s for s in st if s.get("pareto")]
        front_img = sorted((s for s in st if s.get("pareto_images")), key=lambda s: -s["fps"])
        out.append(
            f"- **Fastest setting:** {speed_error.setting_name(fastest)}, {fastest['fps']:.1f} frames/s, "
            + ("error-free" if fastest["error"]["wrong_px"] == 0 else f"IoU {fastest['error']['iou']:.5f}")
            + ("; it alone is the Pareto front of all settings" if front == [fastest] else "")
            + ". With images kept, the front is " + "; ".join(
                f"{speed_error.setting_name(s)} ({s['fps']:.2f} frames/s, IoU {s['error']['iou']:.5f})" for s in front_img)
            + ".")
    return out


def _pipeline(res: dict) -> dict | None:
    tp = res.get("throughput")
    if not tp:
        return None
    out = {"difference": tp["inproc_difference"]["wall_s"] / tp["frames"], "exact": tp["inproc_exact"]["wall_s"] / tp["frames"]}
    urban = next((r for r in res.get("table1", {}).get("rows", []) if r["name"] == "urban"), None)
    if urban:
        out["urban"] = urban["s_per_image"]
    return out


def _span(vals, digits: int) -> str:
    lo, hi = min(vals), max(vals)
    return f"{lo:.{digits}f}" if f"{lo:.{digits}f}" == f"{hi:.{digits}f}" else f"{lo:.{digits}f}–{hi:.{digits}f}"


def write_docs(res: dict, out: Path, rerendered: str | None = None) -> None:
    """BENCHMARKS.md and the two plots from a run's results."""
    speed_error.plot_speed_error(res["speed_error"], out / "speed_vs_error.png")
    speed_error.plot_cost_growth(res["speed_error"], out / "cost_growth.png")
    m = res["machine"]
    durations = res["durations_s"]
    cmd = res["command"]
    lines = [
        "# Benchmarks",
        "",
        f"Written by `{cmd}` on {m['date_utc']}; the run took {hms(res['total_s'])} "
        f"(throughput {hms(durations['throughput'])}, Table 1 {hms(durations['table1'])}, "
        f"speed/error {hms(durations['speed_error'])}). Every ratio is against a baseline measured in the same run."
        + (f" Tables and plots re-rendered from that run's `benchmarks.json` by `{rerendered}` (nothing re-measured)."
           if rerendered else "")
        + (" **This is a `--quick` run: tiny sizes, for development only; the figures below are not the benchmark.**"
           if res["quick"] else ""),
        "",
        "## Machine",
        "",
        md_table(["", ""], [
            ["code (git)", m.get("git", "not recorded")],
            ["CPU (/proc/cpuinfo)", f"{m['cpu_model']}, {m['cpuinfo_processors']} processors, {m['cpu_mhz']} MHz"],
            ["nproc", m["nproc"]],
            ["memory (free -g)", "<br>".join(f"`{ln}`" for ln in m["free_g"].splitlines())],
            ["POV-Ray", m["povray"]],
            ["Python", m["python"]],
            ["Redis", m["redis"]],
            ["OS", m["platform"]],
            ["load average (1/5/15 min) at start", _load(res["load_start"])],
            ["load average (1/5/15 min) at end", _load(res["load_end"])],
        ], "ll"),
        "",
        "The machine is shared and noisy: other work may have run beside the benchmark. The load average at the "
        "end counts the benchmark's own processes too (it keeps up to 16 POV-Ray processes in flight, most of them "
        "waiting, not computing). Wall times are what a user would have seen; each is one run unless a table says "
        "otherwise.",
        "",
        "## Headline",
        "",
        *headline(res),
        "",
        "## A. Throughput: the paper's way against shadowgt",
        "",
        throughput.markdown(res["throughput"]),
        "",
        "## B. Speed against error",
        "",
        speed_error.markdown(res["speed_error"]),
        "",
        "## C. The paper's Table 1 on this machine",
        "",
        "Paper: Isaza, Salas & Raducanu (2013), Table 1 (time per image and per sequence on their machine).",
        "",
        table1.markdown(res["table1"]),
        "",
        "## Reproducing",
        "",
        "```sh",
        "python3 bench/run.py                            # everything, 15–20 minutes on 2 cores; writes docs/",
        "python3 bench/run.py --quick --out /tmp/bench   # tiny sizes, about a minute (development)",
        "python3 bench/run.py --from-json docs/benchmarks.json   # re-render this page and the plots, no measuring",
        "python3 bench/throughput.py [--quick]           # one part alone: Markdown on stdout",
        "python3 bench/speed_error.py [--quick] --out DIR   # (also writes the two plots into DIR)",
        "python3 bench/table1.py [--quick]",
        "```",
        "",
        "The code is in `bench/`; the raw figures of this run are in `benchmarks.json` beside this file.",
        "",
    ]
    page = out / "BENCHMARKS.md"
    # The sections the other benchmarks write between their own markers (savings, speed2, peers, …)
    # follow this part: keep them as they are.
    kept = ""
    if page.is_file():
        old = page.read_text(encoding="utf-8")
        at = re.search(r"^<!-- ?[a-z_0-9]+: ?begin -->", old, flags=re.M)
        kept = old[at.start():] if at else ""
    page.write_text("\n".join(lines) + kept, encoding="utf-8")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny sizes, about a minute (development)")
    ap.add_argument("--out", default="docs", help="folder for BENCHMARKS.md and the plots (default docs)")
    ap.add_argument("--from-json", default=None, metavar="PATH",
                    help="re-render BENCHMARKS.md and the plots from a saved benchmarks.json; measures nothing")
    a = ap.parse_args()
    out = Path(a.out)
    if not out.is_absolute():
        out = Path.cwd() / out
    out.mkdir(parents=True, exist_ok=True)
    if a.from_json:
        res = json.loads(Path(a.from_json).read_text(encoding="utf-8"))
        write_docs(res, out, rerendered=" ".join(["python3", "bench/run.py"] + sys.argv[1:]))
        log(f"re-rendered {out / 'BENCHMARKS.md'} from {a.from_json}")
        return 0
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    machine = machine_info()
    res: dict = {"quick": a.quick, "machine": machine, "load_start": load0}
    durations = {}
    for name, fn in (("throughput", lambda: throughput.run(a.quick)),
                     ("table1", lambda: table1.run(a.quick)),
                     ("speed_error", lambda: speed_error.run(a.quick, None, _pipeline(res)))):
        t = time.perf_counter()
        res[name] = fn()
        durations[name] = time.perf_counter() - t
        log(f"{name} done in {hms(durations[name])}")
    res["load_end"] = os.getloadavg()
    res["durations_s"] = durations
    res["total_s"] = time.perf_counter() - t0
    res["command"] = "python3 bench/run.py" + (" --quick" if a.quick else "") + ("" if a.out == "docs" else f" --out {a.out}")
    # JSON first: the page and the plots are rendered from exactly what is saved.
    publish(res, json_path=out / "benchmarks.json", indent=1, default=_jsonable, printed="")
    res = json.loads((out / "benchmarks.json").read_text(encoding="utf-8"))
    write_docs(res, out)
    log(f"wrote {out / 'BENCHMARKS.md'} ({hms(res['total_s'])}; load {_load(load0)} → {_load(res['load_end'])})")
    return 0


def _jsonable(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


if __name__ == "__main__":
    sys.exit(main())
