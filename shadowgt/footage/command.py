"""``shadowgt footage probe``: the frame table as CSV on stdout, the summary and warnings on stderr."""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from shadowgt.errors import FootageError
from shadowgt.footage.info import iso_utc
from shadowgt.footage.probe import probe

EXIT_BAD_FOOTAGE = 2


def probe_command(args: argparse.Namespace) -> int:
    """Run the probe; exit 2 with the field and the reason when the footage or an option is bad."""
    try:
        info = probe(args.footage, start=args.start, speedup=args.speedup, interval_s=args.interval_s,
                     timezone=args.timezone)
    except FootageError as e:
        name = {"interval_s": "--interval-s"}.get(e.field, "FOOTAGE" if e.field == "file" else f"--{e.field}")
        print(f"shadowgt: footage probe: {name}: {e.msg}", file=sys.stderr)
        return EXIT_BAD_FOOTAGE
    for w in info.warnings:
        print(f"shadowgt: warning: {'.'.join(map(str, w['loc']))}: {w['msg']}", file=sys.stderr)
    fps = f", {info.fps:.6g} frames/s" if info.fps else ""
    print(f"shadowgt: {info.kind.value}, {info.frames} frames of {info.width_px}×{info.height_px}{fps}, "
          f"{iso_utc(info.start_utc)} to {iso_utc(info.end_utc)} (times: {info.time_source.value})", file=sys.stderr)
    times = np.datetime_as_string(np.asarray(info.time_utc_ns, dtype=np.int64).astype("datetime64[ns]"), unit="ns")
    try:
        out = sys.stdout
        out.write("frame,pts_s,time_utc\n")
        for start in range(0, info.frames, 10_000):
            stop = min(start + 10_000, info.frames)
            out.write("".join(f"{k},{p:.9f},{t}Z\n" for k, p, t in
                              zip(range(start, stop), info.pts_s[start:stop].tolist(), times[start:stop])))
        out.flush()
    except BrokenPipeError:
        # `| head`: the reader left; say nothing more (and let Python's exit flush go nowhere).
        sys.stdout = open(os.devnull, "w")
    return 0
