"""The ``shadowgt`` command line.

::

    shadowgt render REQUEST.json --out DIR   render the whole sequence into DIR (archive layout)
        [--footage VIDEO [--every-s S | --every-frames N]]   ... at a footage's own frames, overlays too
    shadowgt sun REQUEST.json                print the frame table's time and sun columns as CSV
    shadowgt evaluate TRUTH_DIR PREDICTED_DIR   score predicted masks against ground truth
    shadowgt footage probe FOOTAGE           print a video's or stills' frame table (frame, pts_s, time_utc) as CSV
    shadowgt fit REQUEST.json LABELS/ --free PATH=LOW:HIGH   fit camera, clock and objects to labelled frames
    shadowgt up [--workers N]                redis-server (when REDIS_URL is unset), workers and the API
    shadowgt api [--host H] [--port P]       the HTTP API and the lab form
    shadowgt worker [--burst]                one render worker on the job queue
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowgt.request import JobRequest

# Each command imports what it needs when it runs: `shadowgt --help` and the parser load no
# pydantic, numpy, pandas or pvlib (tests/test_startup.py), and `render` reaches its first
# frame without the modules only other commands use.

EXIT_BAD_REQUEST = 2
EXIT_FRAMES_FAILED = 3
EXIT_BAD_SETTINGS = 4
"""An unknown SHADOWGT_* environment variable: the process refuses to start."""


def footage_time(time: dict | None, footage: str, every_s: float | None, every_frames: int | None) -> dict:
    """``time`` replaced by ``{"footage": footage, ...}`` (``--footage``); a ``clock_offset_s``,
    ``daily_window`` or ``skip_night`` the request's time had is kept."""
    kept = {k: v for k, v in (time or {}).items() if k in ("clock_offset_s", "daily_window", "skip_night")}
    out = {"footage": str(Path(footage).expanduser().resolve()), **kept}
    if every_s is not None:
        out["every_s"] = every_s
    if every_frames is not None:
        out["every_frames"] = every_frames
    return out


def load_request(path: str, footage: tuple | None = None) -> JobRequest:
    """Read and validate a request file; print the errors and exit 2 when it is bad. ``footage``:
    ``(path, every_s, every_frames)`` times it by that footage (:func:`footage_time`)."""
    import json

    from pydantic import ValidationError

    from shadowgt.request import JobRequest, format_validation_errors

    try:
        text = sys.stdin.read() if path == "-" else Path(path).read_text(encoding="utf-8")
    except OSError as e:
        print(f"shadowgt: cannot read {path}: {e.strerror}", file=sys.stderr)
        sys.exit(EXIT_BAD_REQUEST)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        print(f"shadowgt: {path} is not JSON: {e}", file=sys.stderr)
        sys.exit(EXIT_BAD_REQUEST)
    if footage is not None and isinstance(data, dict):
        data["time"] = footage_time(data.get("time") if isinstance(data.get("time"), dict) else None, *footage)
    try:
        # A mesh object's asset may be a file path here, relative to the request file (never on the API).
        from shadowgt.assets import path_mesh_loader

        base = Path.cwd() if path == "-" else Path(path).resolve().parent
        return JobRequest.model_validate(data, context={"mesh_loader": path_mesh_loader(base)})
    except ValidationError as e:
        print(f"shadowgt: {path}: the request is not valid:", file=sys.stderr)
        for line in format_validation_errors(e):
            print(f"  {line}", file=sys.stderr)
        sys.exit(EXIT_BAD_REQUEST)


def print_warnings(request: JobRequest) -> None:
    """Print the request's warnings (a time zone that does not match the coordinates) on stderr."""
    from shadowgt.timezones import request_warnings

    for w in request_warnings(request):
        print(f"shadowgt: warning: {'.'.join(map(str, w['loc']))}: {w['msg']}", file=sys.stderr)


def _plan_or_exit(request: JobRequest, path: str, camera: bool = True, probe_options: dict | None = None):
    """The request's plan and its footage (a footage-timed request's file, probed here; else None)."""
    from shadowgt.footage.reference import local_footage
    from shadowgt.plan import plan_frames
    from shadowgt.request import RequestFieldError

    try:
        footage = local_footage(request, camera=camera, probe_options=probe_options)
        return plan_frames(request, footage=footage and footage.info), footage
    except (RequestFieldError, ValueError) as e:
        print(f"shadowgt: {path}: the request is not valid:\n  {e}", file=sys.stderr)
        sys.exit(EXIT_BAD_REQUEST)


def cmd_render(args: argparse.Namespace) -> int:
    from shadowgt.api import render_plan
    from shadowgt.pipeline import FrameStatus
    from shadowgt.progress import Progress

    if (args.every_s is not None or args.every_frames is not None) and not args.footage:
        print("shadowgt: --every-s and --every-frames sample a footage: give --footage too", file=sys.stderr)
        return EXIT_BAD_REQUEST
    if args.every_s is not None and args.every_frames is not None:
        print("shadowgt: give --every-s or --every-frames, not both", file=sys.stderr)
        return EXIT_BAD_REQUEST
    footage = (args.footage, args.every_s, args.every_frames) if args.footage else None
    request = load_request(args.request, footage)
    print_warnings(request)
    options = {k: v for k, v in {"start": args.footage_start, "speedup": args.speedup, "interval_s": args.interval_s,
                                 "timezone": args.footage_timezone}.items() if v is not None}
    plan, ref = _plan_or_exit(request, args.request, probe_options=options)
    progress = Progress(len(plan))
    if len(plan) == 0:
        print("shadowgt: no frames to render (the range, window or night leave none)", file=sys.stderr)
    result = render_plan(request, plan, args.out, processes=args.processes, footage=ref,
                         on_result=lambda r: progress.update(r.status is FrameStatus.failed))
    failed = result.failed
    for index, row in failed.head(5).iterrows():
        print(f"shadowgt: frame {index} failed: {row['error']}", file=sys.stderr)
    print(f"shadowgt: {len(plan) - len(failed)} of {len(plan)} frames in {Path(args.out).resolve()}", file=sys.stderr)
    return EXIT_FRAMES_FAILED if len(failed) else 0


def cmd_sun(args: argparse.Namespace) -> int:
    import csv

    from shadowgt.plan import SUN_COLUMNS

    request = load_request(args.request)
    print_warnings(request)
    plan, _ = _plan_or_exit(request, args.request, camera=False)
    w = csv.DictWriter(sys.stdout, fieldnames=SUN_COLUMNS, lineterminator="\n")
    w.writeheader()
    for i in range(len(plan)):
        w.writerow(plan.row(i))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    import json

    from shadowgt.evaluation import EvaluationError, evaluate, format_summary, pair_folders, precision_recall_plot_png

    try:
        report = evaluate(pair_folders(args.truth_dir, args.predicted_dir, ignore_penumbra=args.ignore_penumbra))
    except EvaluationError as e:
        print(f"shadowgt: evaluate: {e}", file=sys.stderr)
        return EXIT_BAD_REQUEST
    # The summary goes to stdout, or to stderr when the JSON report does.
    print(format_summary(report), file=sys.stderr if args.json == "-" else sys.stdout)
    try:
        if args.json:
            text = json.dumps(report, indent=2) + "\n"
            if args.json == "-":
                sys.stdout.write(text)
            else:
                Path(args.json).write_text(text, encoding="utf-8")
        if args.plot:
            Path(args.plot).write_bytes(precision_recall_plot_png(report["frames"]))
    except OSError as e:
        print(f"shadowgt: evaluate: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return EXIT_BAD_REQUEST
    return 0


def cmd_footage_probe(args: argparse.Namespace) -> int:
    from shadowgt.footage.command import probe_command

    return probe_command(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="shadowgt", description="Ground truth of shadows cast by static objects outdoors.")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a request's whole sequence into a folder")
    r.add_argument("request", help="job request JSON file, or - for standard input")
    r.add_argument("--out", required=True, help="output folder (masks/, images/, shadowless/, frames.csv, request.json)")
    r.add_argument("--processes", type=int, default=None, help="POV-Ray processes at once")
    r.add_argument("--footage", metavar="VIDEO", help="time the frames by a footage (a video, a zip or folder of "
                                                      "stills): replaces the request's time (its clock_offset_s, "
                                                      "daily_window and skip_night are kept); writes overlays too")
    r.add_argument("--every-s", type=float, help="with --footage: one frame every S seconds of the footage's clock")
    r.add_argument("--every-frames", type=int, help="with --footage: every N-th frame")
    r.add_argument("--speedup", type=float, help="with --footage: real seconds a second of video (a time-lapse)")
    r.add_argument("--footage-start", help="with --footage: its first frame's instant (ISO 8601 with an offset)")
    r.add_argument("--interval-s", type=float, help="with --footage of stills without EXIF: seconds between them")
    r.add_argument("--footage-timezone", help="with --footage: the IANA zone of EXIF times without an offset")
    r.set_defaults(func=cmd_render)

    s = sub.add_parser("sun", help="print the frame table (time and sun) as CSV, no rendering")
    s.add_argument("request")
    s.set_defaults(func=cmd_sun)

    e = sub.add_parser(
        "evaluate",
        help="score predicted masks against ground truth (precision, recall, F-beta, IoU, BER)",
        description="Pairs same-named PNG masks of the two folders (their masks/ subfolder when they have one, "
                    "as a shadowgt render output does), binarises both at 127.5, sums TP/FP/FN/TN over the set and "
                    "prints precision, recall, F-beta (beta^2 = 0.3), IoU and BER (percent). A missing or extra "
                    "mask, or a size mismatch, is an error (exit 2).")
    e.add_argument("truth_dir", metavar="TRUTH_DIR", help="ground-truth masks (a shadowgt output or hand-labelled PNGs)")
    e.add_argument("predicted_dir", metavar="PREDICTED_DIR", help="predicted masks with the same file names")
    e.add_argument("--json", metavar="OUT", help="write the full report (per-frame and overall) as JSON; - for stdout")
    e.add_argument("--plot", metavar="OUT.png", help="write the per-frame precision and recall plot")
    e.add_argument("--ignore-penumbra", action="store_true",
                   help="leave out pixels the sun half-lights (TRUTH_DIR/penumbra/, from output.penumbra)")
    e.set_defaults(func=cmd_evaluate)

    f = sub.add_parser("footage", help="footage (a video, a zip or folder of stills): probe its frames' times")
    fp = f.add_subparsers(dest="footage_command", required=True).add_parser(
        "probe", help="print the frame table (frame, pts_s, time_utc) as CSV; the summary and warnings on stderr")
    fp.add_argument("footage", help="video (MP4, MOV, MKV, AVI, WebM), zip of stills or folder of stills")
    fp.add_argument("--start", help="the first frame's instant, ISO 8601 with an offset (overrides the metadata)")
    fp.add_argument("--speedup", type=float, default=1.0, help="video: real seconds a second of video (default 1)")
    fp.add_argument("--interval-s", type=float, help="stills: seconds between stills, in name order from --start")
    fp.add_argument("--timezone", help="IANA zone of EXIF times without an offset (e.g. Europe/Paris)")
    fp.set_defaults(func=cmd_footage_probe)

    from shadowgt.fit_command import add_command as add_fit_command

    add_fit_command(sub)

    from shadowgt.stack import add_commands

    add_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from shadowgt.errors import SettingsError

    try:
        return args.func(args) or 0
    except SettingsError as e:
        # A misspelled SHADOWGT_* variable stops the API, a worker or the stack before it starts.
        print(f"shadowgt: {e}", file=sys.stderr)
        return EXIT_BAD_SETTINGS


if __name__ == "__main__":
    sys.exit(main())
