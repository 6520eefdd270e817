"""The ``shadowgt`` command line.

::

    shadowgt render REQUEST.json --out DIR   render the whole sequence into DIR (archive layout)
    shadowgt sun REQUEST.json                print the frame table's time and sun columns as CSV
    shadowgt evaluate TRUTH_DIR PREDICTED_DIR   score predicted masks against ground truth
    shadowgt up [--workers N]                redis-server (when REDIS_URL is unset), workers and the API
    shadowgt api [--host H] [--port P]       the HTTP API and the lab form
    shadowgt worker [--burst]                one render worker on the job queue
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

from pydantic import ValidationError

from service.models import JobRequest, RequestFieldError, format_validation_errors

EXIT_BAD_REQUEST = 2
EXIT_FRAMES_FAILED = 3


def load_request(path: str) -> JobRequest:
    """Read and validate a request file; print the errors and exit 2 when it is bad."""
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
    try:
        return JobRequest.model_validate(data)
    except ValidationError as e:
        print(f"shadowgt: {path}: the request is not valid:", file=sys.stderr)
        for line in format_validation_errors(e):
            print(f"  {line}", file=sys.stderr)
        sys.exit(EXIT_BAD_REQUEST)


def _plan_or_exit(request: JobRequest, path: str):
    from worker.plan import plan_frames

    try:
        return plan_frames(request)
    except (RequestFieldError, ValueError) as e:
        print(f"shadowgt: {path}: the request is not valid:\n  {e}", file=sys.stderr)
        sys.exit(EXIT_BAD_REQUEST)


class Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, total: int, stream=sys.stderr, width: int = 30):
        self.total, self.stream, self.width = total, stream, width
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self._last = 0.0

    def update(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        now = time.monotonic()
        if now - self._last > 0.2 or self.done == self.total:
            self._last = now
            self.draw()

    def draw(self) -> None:
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(frac * self.width)
        el = time.monotonic() - self.t0
        rate = self.done / el if el > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else 0.0
        fail = f", {self.failed} failed" if self.failed else ""
        self.stream.write(
            f"\r[{bar:<{self.width}}] {self.done}/{self.total} frames{fail}  {rate:5.1f} frames/s  {left:5.0f} s left "
        )
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def cmd_render(args: argparse.Namespace) -> int:
    from service.settings import get_settings
    from service.store import FrameStore
    from worker.pipeline import FRAME_TABLE_COLUMNS, FrameRenderer, FrameStatus, frame_table_rows
    from worker.render import PovrayRunner

    request = load_request(args.request)
    plan = _plan_or_exit(request, args.request)
    settings = get_settings()
    store = FrameStore(args.out)
    store.write_request(request.model_dump(mode="json"))
    runner = PovrayRunner(povray=settings.povray, timeout_s=settings.povray_timeout_s)
    renderer = FrameRenderer(request, plan, store, runner=runner, processes=args.processes or settings.render_processes)
    progress = Progress(len(plan))
    if len(plan) == 0:
        print("shadowgt: no frames to render (the range, window or night leave none)", file=sys.stderr)
    results = renderer.render(range(len(plan)), on_result=lambda r: progress.update(r.status is FrameStatus.failed))
    store.write_frames_csv(FRAME_TABLE_COLUMNS, frame_table_rows(plan, {r.index: r for r in results}))
    failed = [r for r in results if r.status is FrameStatus.failed]
    for r in failed[:5]:
        print(f"shadowgt: frame {r.index} failed: {r.error}", file=sys.stderr)
    print(f"shadowgt: {len(results) - len(failed)} of {len(plan)} frames in {Path(args.out).resolve()}", file=sys.stderr)
    return EXIT_FRAMES_FAILED if failed else 0


def cmd_sun(args: argparse.Namespace) -> int:
    from worker.plan import SUN_COLUMNS

    request = load_request(args.request)
    plan = _plan_or_exit(request, args.request)
    w = csv.DictWriter(sys.stdout, fieldnames=SUN_COLUMNS, lineterminator="\n")
    w.writeheader()
    for i in range(len(plan)):
        w.writerow(plan.row(i))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from worker.evaluate import EvaluationError, evaluate, format_summary, pair_folders, precision_recall_plot_png

    try:
        report = evaluate(pair_folders(args.truth_dir, args.predicted_dir))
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="shadowgt", description="Ground truth of shadows cast by static objects outdoors.")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a request's whole sequence into a folder")
    r.add_argument("request", help="job request JSON file, or - for standard input")
    r.add_argument("--out", required=True, help="output folder (masks/, images/, shadowless/, frames.csv, request.json)")
    r.add_argument("--processes", type=int, default=None, help="POV-Ray processes at once")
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
    e.set_defaults(func=cmd_evaluate)

    from service.runner import add_commands

    add_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args) or 0


if __name__ == "__main__":
    sys.exit(main())
