"""``shadowgt fit REQUEST.json LABELS/ --free PATH=LOW:HIGH ...``: fit a request to labelled frames.

Outside the ``shadowgt.fit`` package, whose import loads numpy, pydantic and cma: ``shadowgt --help``
builds this command's parser and must stay light (tests/test_startup.py).

Writes into ``--out`` (default ``fit/``): ``request.json`` (the fitted request,
ready for ``shadowgt render`` or ``POST /v1/jobs``), ``result.json`` (what
``GET /v1/fits/{id}`` answers as ``result``), ``plot.png`` (precision and recall
per label, before and after), and ``before/`` and ``after/`` with the nominal
and the fitted masks at each label. The summary goes to standard output.

Labels (``LABELS/``): see :func:`shadowgt.fit.labels.folder_label_specs`.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2
_BOUNDS = re.compile(r"(?P<path>[^=]+)=(?:(?P<low>[-+0-9.eE]+):(?P<high>[-+0-9.eE]+)|(?:±|\+-)(?P<half>[0-9.eE+]+))")


def parse_free(items: list[str], request) -> dict[str, list[float]]:
    """``PATH=LOW:HIGH`` (the field's values) or ``PATH=±D`` (the request's value ± D) → the free mapping."""
    from shadowgt.fit.parameters import base_json, nominal_value

    out: dict[str, list[float]] = {}
    for item in items:
        m = _BOUNDS.fullmatch(item.strip())
        if not m:
            raise ValueError(f"--free {item!r}: write PATH=LOW:HIGH (e.g. camera.rotation_deg.yaw=-5:5) or PATH=±D")
        path = m.group("path")
        if m.group("half") is not None:
            half = float(m.group("half"))
            nominal = nominal_value(base_json(request, [path])[0], path)
            out[path] = [nominal - half, nominal + half]
        else:
            out[path] = [float(m.group("low")), float(m.group("high"))]
    return out


def _load_request(path: str):
    """The request file validated (mesh paths relative to it), or None with the errors printed."""
    from pydantic import ValidationError

    from shadowgt.api import as_request
    from shadowgt.request import RequestFieldError, format_validation_errors

    try:
        return as_request(Path(path))
    except OSError as e:
        print(f"shadowgt: cannot read {path}: {e.strerror}", file=sys.stderr)
    except ValueError as e:
        lines = format_validation_errors(e) if isinstance(e, ValidationError) else [
            f"{'.'.join(map(str, e.loc))}: {e.msg}" if isinstance(e, RequestFieldError) else str(e)]
        print(f"shadowgt: {path}: the request is not valid:", *(f"  {ln}" for ln in lines), sep="\n", file=sys.stderr)
    return None


def fit_command(args: argparse.Namespace) -> int:
    import shadowgt
    from shadowgt.errors import FitError
    from shadowgt.fit.labels import encode_label_png
    from shadowgt.progress import Progress

    request = _load_request(args.request)
    if request is None:
        return EXIT_BAD_INPUT
    try:
        free = parse_free(args.free or [], request)
        holdout = [int(x) for x in args.holdout.split(",") if x.strip()] if args.holdout else []
    except FitError as e:
        print(f"shadowgt: fit: {'.'.join(map(str, e.loc))}: {e.msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ValueError as e:
        print(f"shadowgt: fit: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    bar = None

    def progress(p: dict) -> None:
        nonlocal bar
        if args.quiet:
            return
        if bar is None:
            bar = Progress(p["max_renders"])
        while bar.done < p["renders"]:
            bar.update(False)

    try:
        result = shadowgt.fit(request, args.labels, free=free, holdout=holdout, max_renders=args.max_renders,
                              method=args.method, progress=progress, seed=args.seed)
    except FitError as e:
        print(f"\nshadowgt: fit: {'.'.join(map(str, e.loc))}: {e.msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if bar is not None:
        print(file=sys.stderr)
    out = Path(args.out)
    try:
        for sub in ("before", "after"):
            (out / sub).mkdir(parents=True, exist_ok=True)
        (out / "request.json").write_text(json.dumps(result.request.model_dump(mode="json"), indent=2) + "\n",
                                          encoding="utf-8")
        (out / "result.json").write_text(json.dumps(result.as_dict(), indent=2, allow_nan=False) + "\n",
                                         encoding="utf-8")
        (out / "plot.png").write_bytes(result.plot_png())
        for k, f in enumerate(result.frames):
            name = f"{k:03d}.png"
            (out / "before" / name).write_bytes(encode_label_png(result.masks_before[k]))
            (out / "after" / name).write_bytes(encode_label_png(result.masks_after[k]))
    except OSError as e:
        print(f"shadowgt: fit: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(result.summary())
    print(f"the fitted request: {out / 'request.json'}", file=sys.stderr)
    return 0


def add_command(sub) -> None:
    """``shadowgt fit`` on the command line's subcommands."""
    f = sub.add_parser(
        "fit", help="fit camera, clock and objects to labelled frames (writes the fitted request)",
        description="Searches the free parameters' values whose rendered cast shadows best match the labelled "
                    "frames (1 - mean IoU; CMA-ES, coarse to fine; one parameter exactly). LABELS is a folder of "
                    "masks named by their instant (000123.png: frame 123 of the request; 2012-06-23T15:00:00.png: "
                    "ISO 8601, '-' for ':' where the file system wants it), LabelMe .json files, "
                    "<instant>.ignore.png masks of pixels not scored, or a labels.json.")
    f.add_argument("request", help="the nominal job request (JSON)")
    f.add_argument("labels", help="folder of labelled frames")
    f.add_argument("--free", action="append", metavar="PATH=LOW:HIGH",
                   help="a free parameter and its bounds in the field's unit, e.g. camera.rotation_deg.yaw=-5:5, "
                        "time.clock_offset_s=-600:600, scene.objects[0].height_m=±1 (the request's value ± 1); "
                        "repeat for each")
    f.add_argument("--holdout", metavar="I,J", help="label indices (in name order) scored but not fitted")
    f.add_argument("--out", default="fit", help="output folder (default fit/)")
    f.add_argument("--max-renders", type=int, default=None, help="most candidate renders to spend")
    f.add_argument("--method", default="cmaes", choices=["cmaes", "de-powell"], help="the search (default cmaes)")
    f.add_argument("--seed", type=int, default=1, help="the search's random seed")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.set_defaults(func=fit_command)
