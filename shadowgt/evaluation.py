"""Scoring shadow detections against ground-truth masks (pure numpy and Pillow).

Conventions follow the shadow-detection literature (Vicente et al. 2016 for
BER; the salient-object F-measure with β² = 0.3, as in the SBU/ISTD papers):

* Both the truth and the prediction are binarised at **127.5** on the 8-bit
  scale: a pixel is shadow when its value is > 127.5 (128…255). 16-bit PNGs are
  scaled to 8 bits first, colour PNGs are converted to grey (ITU-R 601 luma).
* Per frame: TP, FP, FN, TN pixel counts. **Overall** numbers come from the
  counts *summed over the set* (not from averaging per-frame scores).
* ``precision = TP / (TP + FP)``, ``recall = TP / (TP + FN)``,
  ``f_beta = (1 + β²) P R / (β² P + R)`` with β² = 0.3, ``iou = TP / (TP + FP + FN)``,
  ``accuracy = (TP + TN) / N``.
* ``ber = 100 · (1 − ½ (TP / (TP + FN) + TN / (TN + FP)))`` in **percent**, with
  its parts ``shadow_error = 100 · (1 − TP / (TP + FN))`` and
  ``non_shadow_error = 100 · (1 − TN / (TN + FP))`` (also percent);
  ``ber = ½ (shadow_error + non_shadow_error)``.
* A ratio whose denominator is zero (precision of a frame with no predicted
  shadow, recall and shadow error of a frame with no true shadow, …) is
  undefined and reported as ``None`` (JSON ``null``); it is never silently 0 or 1.
  ``f_beta`` is 0 when both precision and recall are 0, ``None`` when either is undefined.
"""

from __future__ import annotations

import io
import math
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
from PIL import Image

from shadowgt import archive
from shadowgt.archive import ArchiveError, ZipLimits

THRESHOLD = 127.5
"""A pixel is shadow when its 8-bit value is above this (truth and prediction alike)."""
BETA_SQUARED = 0.3
"""β² of the F-measure: precision weighs more than recall (the literature's choice)."""
MAX_MASK_PIXELS = 4096 * 3072 * 4
"""Largest mask decoded (a guard against decompression bombs; real masks are the frame's size)."""

CONVENTIONS = {
    "threshold": THRESHOLD,
    "beta_squared": BETA_SQUARED,
    "positive": "shadow: 8-bit value > 127.5, in truth and prediction",
    "overall": "from TP, FP, FN, TN summed over all frames",
    "ber_units": "percent",
    "ber": "100 * (1 - (TP/(TP+FN) + TN/(TN+FP)) / 2)",
    "shadow_error": "100 * (1 - TP/(TP+FN))",
    "non_shadow_error": "100 * (1 - TN/(TN+FP))",
    "undefined": "null where a denominator is zero",
}


class EvaluationError(ArchiveError):
    """A predicted set that cannot be scored: names the frame (or file) and the reason.

    ``field`` is the request field at fault: ``"predictions"`` (the upload), or
    ``"ignore_penumbra"`` when the truth has no usable penumbra to leave out.
    """

    def __init__(self, name: str, msg: str, *, field: str = "predictions"):
        super().__init__(name, msg)
        self.field = field

    def __reduce__(self):
        return _evaluation_error, (self.name, self.msg, self.field)


def _evaluation_error(name, msg, field):
    return EvaluationError(name, msg, field=field)


@dataclass(frozen=True)
class Counts:
    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0

    def __add__(self, other: "Counts") -> "Counts":
        return Counts(self.tp + other.tp, self.fp + other.fp, self.fn + other.fn, self.tn + other.tn)

    @property
    def pixels(self) -> int:
        return self.tp + self.fp + self.fn + self.tn


def _ratio(num: int, den: int) -> float | None:
    return None if den == 0 else num / den


def scores(c: Counts, beta_squared: float = BETA_SQUARED) -> dict:
    """Precision, recall, F-β, IoU, BER and its parts, accuracy from counts (see the module's conventions)."""
    p = _ratio(c.tp, c.tp + c.fp)
    r = _ratio(c.tp, c.tp + c.fn)
    tnr = _ratio(c.tn, c.tn + c.fp)
    if p is None or r is None:
        f = None
    elif p == 0.0 and r == 0.0:
        f = 0.0
    else:
        f = (1.0 + beta_squared) * p * r / (beta_squared * p + r)
    shadow_error = None if r is None else 100.0 * (1.0 - r)
    non_shadow_error = None if tnr is None else 100.0 * (1.0 - tnr)
    ber = None if r is None or tnr is None else 100.0 * (1.0 - 0.5 * (r + tnr))
    return {
        "precision": p,
        "recall": r,
        "f_beta": f,
        "iou": _ratio(c.tp, c.tp + c.fp + c.fn),
        "ber": ber,
        "shadow_error": shadow_error,
        "non_shadow_error": non_shadow_error,
        "accuracy": _ratio(c.tp + c.tn, c.pixels),
    }


def binarize(mask: np.ndarray) -> np.ndarray:
    """8-bit-scale values → bool, shadow where > 127.5."""
    m = np.asarray(mask)
    if m.dtype == bool:
        return m
    return m > THRESHOLD


def confusion(truth: np.ndarray, predicted: np.ndarray, name: str = "", *, ignore: np.ndarray | None = None) -> Counts:
    """TP, FP, FN, TN of one frame; both masks on the 8-bit scale (or bool), the same shape.

    ``ignore`` (bool, the same shape) leaves those pixels out of every count.

    Examples
    --------
    >>> t = np.array([[255, 0], [255, 0]]); p = np.array([[255, 255], [0, 0]])
    >>> confusion(t, p)
    Counts(tp=1, fp=1, fn=1, tn=1)
    >>> confusion(t, p, ignore=np.array([[False, True], [True, False]]))
    Counts(tp=1, fp=0, fn=0, tn=1)
    """
    t = binarize(truth)
    p = binarize(predicted)
    if t.shape != p.shape:
        raise EvaluationError(name, f"predicted mask is {p.shape[1]}×{p.shape[0]} px, the truth is {t.shape[1]}×{t.shape[0]} px")
    keep = np.ones(t.shape, bool) if ignore is None else ~np.asarray(ignore, bool)
    tp = int(np.count_nonzero(t & p & keep))
    fp = int(np.count_nonzero(~t & p & keep))
    fn = int(np.count_nonzero(t & ~p & keep))
    return Counts(tp, fp, fn, int(np.count_nonzero(keep)) - tp - fp - fn)


def penumbra_ignore_mask(penumbra: np.ndarray) -> np.ndarray:
    """Pixels the sun half-lights: a penumbra PNG's values strictly between 0 (lit) and 255 (umbra).

    Examples
    --------
    >>> penumbra_ignore_mask(np.array([[0, 1, 254, 255]])).tolist()
    [[False, True, True, False]]
    """
    v = np.asarray(penumbra)
    return (v > 0) & (v < 255)


def decode_mask(data: bytes | Path | str, name: str = "", expect_size: tuple[int, int] | None = None) -> np.ndarray:
    """A mask image → ``(H, W)`` values on the 8-bit scale (uint8).

    ``expect_size`` (width, height) is checked from the header, before the
    pixels are decoded. Grey, palette, colour (→ luma) and 16-bit images are accepted.
    """
    try:
        im = Image.open(io.BytesIO(data) if isinstance(data, (bytes, bytearray)) else data)
    except FileNotFoundError:
        raise EvaluationError(name, "file not found") from None
    except Exception as e:  # Pillow raises several types for data that is not an image
        raise EvaluationError(name, f"not an image Pillow can read ({type(e).__name__})") from None
    with im:
        w, h = im.size
        if w * h > MAX_MASK_PIXELS:
            raise EvaluationError(name, f"{w}×{h} px is over the {MAX_MASK_PIXELS} pixel limit")
        if expect_size is not None and (w, h) != tuple(expect_size):
            raise EvaluationError(name, f"predicted mask is {w}×{h} px, the truth is {expect_size[0]}×{expect_size[1]} px")
        try:
            if im.mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
                a = np.asarray(im, dtype=np.float64)
                top = 65535.0 if im.mode.startswith("I;16") or a.max(initial=0) > 255 else 255.0
                return np.clip(np.round(a * (255.0 / top)), 0, 255).astype(np.uint8)
            if im.mode == "F":
                a = np.asarray(im, dtype=np.float64)
                scale = 255.0 if a.max(initial=0) <= 1.0 else 1.0
                return np.clip(np.round(a * scale), 0, 255).astype(np.uint8)
            if im.mode in ("RGBA", "LA", "PA"):
                im = im.convert("RGBA").convert("RGB")
            return np.asarray(im.convert("L"))
        except (OSError, ValueError) as e:
            raise EvaluationError(name, f"cannot decode the image ({e})") from None


@dataclass(frozen=True)
class FramePair:
    """One frame to score: its name (and job index), and how to read each mask."""

    name: str
    index: int | None
    truth: Callable[[], np.ndarray]
    predicted: Callable[[tuple[int, int]], np.ndarray]
    """Called with the truth's (width, height), so a wrong size fails before decoding."""
    ignore: Callable[[tuple[int, int]], np.ndarray] | None = None
    """Pixels left out of the counts (``ignore_penumbra``), read with the truth's (width, height)."""


def evaluate(pairs: Iterable[FramePair]) -> dict:
    """Score frame pairs; the report ``{"conventions", "overall", "frames"}``.

    ``overall`` holds the summed counts and the scores computed from them;
    each entry of ``frames`` holds ``name`` (and ``index`` when known), the
    frame's counts and its scores. Masks are read one pair at a time.
    """
    total = Counts()
    frames = []
    ignored_total = None
    for pair in pairs:
        t = pair.truth()
        p = pair.predicted((t.shape[1], t.shape[0]))
        ignore = None if pair.ignore is None else pair.ignore((t.shape[1], t.shape[0]))
        c = confusion(t, p, pair.name, ignore=ignore)
        total = total + c
        row = {"name": pair.name}
        if pair.index is not None:
            row["index"] = pair.index
        row.update(_counts_dict(c))
        row.update(scores(c))
        if ignore is not None:
            row["ignored_pixels"] = int(np.count_nonzero(ignore))
            ignored_total = (ignored_total or 0) + row["ignored_pixels"]
        frames.append(row)
    overall = {"frames": len(frames), **_counts_dict(total), **scores(total)}
    conventions = dict(CONVENTIONS)
    if ignored_total is not None:
        overall["ignored_pixels"] = ignored_total
        conventions["ignore_penumbra"] = "pixels with a penumbra value strictly between 0 and 255 are left out of every count"
    return {"conventions": conventions, "overall": overall, "frames": frames}


def _counts_dict(c: Counts) -> dict:
    return {"tp": c.tp, "fp": c.fp, "fn": c.fn, "tn": c.tn}


# --- a zip of predictions (the API and its worker) --------------------------------

MAX_MEMBER_BYTES = 64 * 1024 * 1024
"""Largest uncompressed zip member (a mask PNG is far smaller)."""
MAX_MEMBER_RATIO = 200
"""Largest uncompressed / compressed size of one member. A mask PNG is compressed already, so
zip shrinks it little: an all-zero 4096 × 3072 mask is about 35:1; a zip bomb is about 1000:1."""
MAX_PREDICTIONS_UNCOMPRESSED_BYTES = 256 * 1024 * 1024
"""Largest sum of the members' uncompressed sizes (what checking the zip inflates)."""
PREDICTION_LIMITS = ZipLimits(max_member_bytes=MAX_MEMBER_BYTES, max_ratio=MAX_MEMBER_RATIO,
                              max_total_bytes=MAX_PREDICTIONS_UNCOMPRESSED_BYTES, what="masks")
"""The rules of :mod:`shadowgt.archive` for a predictions zip."""
ZIP_METHODS = archive.ZIP_METHODS
_MEMBER_NAME = re.compile(r"(?:masks/)?([0-9]{6})\.png")  # ASCII digits: \d takes Arabic-Indic ones


def _as_evaluation_error(e: ArchiveError) -> EvaluationError:
    return EvaluationError(e.name, e.msg)


def open_predictions(source, label: str = "predictions") -> zipfile.ZipFile:
    """The zip in ``source`` (a path or a binary file); EvaluationError naming ``label`` when it is not one.

    A truncated upload loses the zip's central directory, which is at its end: that is caught here.
    """
    try:
        return archive.open_zip(source, label)
    except ArchiveError as e:
        raise _as_evaluation_error(e) from None


def prediction_members(zf: zipfile.ZipFile, rendered: Iterable[int], archive_bytes: int | None = None
                       ) -> dict[int, zipfile.ZipInfo]:
    """Frame index → zip member, checked from the zip's directory alone (nothing is inflated).

    Names must be ``masks/000000.png`` or ``000000.png``, once each, one for every
    rendered frame and none for another; each member must pass
    :func:`shadowgt.archive.safe_members` with :data:`PREDICTION_LIMITS` (a method
    Python reads, within :data:`MAX_MEMBER_BYTES` and :data:`MAX_MEMBER_RATIO`,
    inside the archive (``archive_bytes``), all of them together within
    :data:`MAX_PREDICTIONS_UNCOMPRESSED_BYTES`).

    Raises
    ------
    EvaluationError
        Naming the member (or the frame) and the reason.
    """
    out: dict[int, zipfile.ZipInfo] = {}
    try:
        for info in archive.safe_members(zf, PREDICTION_LIMITS, archive_bytes):
            name = info.filename[:200]
            m = _MEMBER_NAME.fullmatch(info.filename)
            if m is None:
                raise EvaluationError(name, f"{name!r} is not a mask name: use masks/000000.png or 000000.png "
                                            "(six-digit frame index)")
            i = int(m.group(1))
            if i in out:
                raise EvaluationError(name, f"frame {i} is in the zip twice ({out[i].filename} and {name})")
            out[i] = info
    except ArchiveError as e:
        if isinstance(e, EvaluationError):
            raise
        raise _as_evaluation_error(e) from None
    done = sorted(rendered)
    missing = [i for i in done if i not in out]
    if missing:
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        first = f"{missing[0]:06d}.png"
        raise EvaluationError(first, f"no predicted mask for frame {missing[0]} ({first}); {len(missing)} rendered "
                                     f"frame(s) lack one: {', '.join(map(str, missing[:5]))}{more}")
    done_set = set(done)
    extra = sorted(i for i in out if i not in done_set)
    if extra:
        raise EvaluationError(out[extra[0]].filename, f"frame {extra[0]} ({out[extra[0]].filename}) has no rendered "
                                                      f"ground truth in this job ({len(done)} frames are done)")
    return out


def read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> bytes:
    """A member's bytes, inflated at most to :data:`MAX_MEMBER_BYTES` and checked against its CRC.

    Raises
    ------
    EvaluationError
        Naming the member when its data is corrupt (deflate, bzip2 or LZMA), truncated,
        fails its CRC, or inflates past its declared size.
    """
    try:
        return archive.read_bounded(zf, info, MAX_MEMBER_BYTES)
    except ArchiveError as e:
        raise _as_evaluation_error(e) from None


def check_predictions(zf: zipfile.ZipFile, members: dict[int, zipfile.ZipInfo]) -> None:
    """Inflate every member once and check its CRC (bounded by the directory checks), so a corrupt
    member is named before any mask is decoded. Raises EvaluationError naming the member."""
    try:
        for i in sorted(members):
            archive.check_bounded(zf, members[i], MAX_MEMBER_BYTES)
    except ArchiveError as e:
        raise _as_evaluation_error(e) from None


# --- folders (the CLI) -----------------------------------------------------

_PNG = re.compile(r"[^/\\]+\.png", re.IGNORECASE)


def mask_folder(path: Path | str) -> Path:
    """The folder holding the masks: ``path/masks`` when there is one (a job's output), else ``path``."""
    p = Path(path)
    return p / "masks" if (p / "masks").is_dir() else p


def penumbra_folder(truth_dir: Path | str) -> Path:
    """A render output's ``penumbra/`` folder, from the output folder or its ``masks/``."""
    p = Path(truth_dir)
    return p / "penumbra" if (p / "penumbra").is_dir() or p.name != "masks" else p.parent / "penumbra"


def pair_folders(truth_dir: Path | str, predicted_dir: Path | str, *, ignore_penumbra: bool = False) -> list[FramePair]:
    """Pairs of same-named PNGs in two folders (``masks/`` inside each is used when present).

    With ``ignore_penumbra`` each frame's ``penumbra/NAME`` (a render with
    ``output.penumbra``) marks the pixels the sun half-lights, left out of the counts.

    Raises
    ------
    EvaluationError
        When a folder is missing or empty, or when a truth frame has no
        prediction or a prediction no truth frame.
    """
    tdir, pdir = mask_folder(truth_dir), mask_folder(predicted_dir)
    for label, d in (("TRUTH_DIR", tdir), ("PREDICTED_DIR", pdir)):
        if not d.is_dir():
            raise EvaluationError(label, f"{d} is not a folder")
    truth = {p.name: p for p in tdir.iterdir() if p.is_file() and _PNG.fullmatch(p.name)}
    pred = {p.name: p for p in pdir.iterdir() if p.is_file() and _PNG.fullmatch(p.name)}
    if not truth:
        raise EvaluationError("TRUTH_DIR", f"no PNG masks in {tdir}")
    missing = sorted(set(truth) - set(pred))
    extra = sorted(set(pred) - set(truth))
    if missing:
        raise EvaluationError(missing[0], f"no predicted mask for {len(missing)} truth frame(s): {_few(missing)} (in {pdir})")
    if extra:
        raise EvaluationError(extra[0], f"{len(extra)} predicted mask(s) with no truth frame: {_few(extra)} (in {tdir})")
    pen_dir = penumbra_folder(truth_dir) if ignore_penumbra else None
    if pen_dir is not None:
        check_penumbra_files([pen_dir / n for n in sorted(truth)])
    out = []
    for name in sorted(truth):
        m = re.fullmatch(r"([0-9]+)\.png", name, re.IGNORECASE)
        out.append(FramePair(
            name=name,
            index=int(m.group(1)) if m else None,
            truth=lambda p=truth[name], n=name: decode_mask(p, n),
            predicted=lambda size, p=pred[name], n=name: decode_mask(p, n, size),
            ignore=None if pen_dir is None else (lambda size, p=pen_dir / name: penumbra_ignore(p, size)),
        ))
    return out


def check_penumbra_files(paths: list[Path]) -> None:
    """Every truth frame has its ``penumbra/NAME`` (``ignore_penumbra``), checked before any mask is decoded.

    Raises
    ------
    EvaluationError
        On field ``ignore_penumbra``, naming the first frame that lacks it.
    """
    lacking = [Path(p) for p in paths if not Path(p).is_file()]
    if lacking:
        name = f"penumbra/{lacking[0].name}"
        raise EvaluationError(name, f"ignore_penumbra needs {name} beside the truth (render with output.penumbra); "
                                    f"{len(lacking)} frame(s) lack it", field="ignore_penumbra")


def penumbra_ignore(path: Path, size: tuple[int, int]) -> np.ndarray:
    """The pixels a truth frame's ``penumbra/NAME`` marks as half-lit (:func:`penumbra_ignore_mask`).

    ``size`` is the truth's (width, height). Raises EvaluationError on field
    ``ignore_penumbra`` when the file is missing, unreadable or another size.
    """
    name = f"penumbra/{Path(path).name}"
    try:
        return penumbra_ignore_mask(_decode_levels(Path(path), name, size))
    except FileNotFoundError:
        raise EvaluationError(name, f"ignore_penumbra needs {name} beside the truth (render with output.penumbra)",
                              field="ignore_penumbra") from None
    except EvaluationError as e:
        raise EvaluationError(name, e.msg, field="ignore_penumbra") from None


def _decode_levels(path: Path, name: str, size: tuple[int, int]) -> np.ndarray:
    """An 8-bit grey PNG's values as they are (no thresholding)."""
    try:
        with Image.open(path) as im:
            if im.size != size:
                raise EvaluationError(name, f"is {im.size[0]}×{im.size[1]} px, the truth is {size[0]}×{size[1]} px")
            return np.asarray(im.convert("L"))
    except EvaluationError:
        raise
    except (OSError, ValueError) as e:
        raise EvaluationError(name, f"cannot decode the image ({e})") from None


def _few(names: list[str], n: int = 5) -> str:
    return ", ".join(names[:n]) + (f" and {len(names) - n} more" if len(names) > n else "")


# --- the plot --------------------------------------------------------------

PLOT_SIZE = (900, 420)
PRECISION_COLOR = (31, 119, 180)
RECALL_COLOR = (255, 127, 14)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType sizes
        return ImageFont.load_default()


def _nice_step(span: float, target: int = 8) -> float:
    raw = max(span, 1.0) / target
    mag = 10 ** math.floor(math.log10(raw))
    for m in (1, 2, 5, 10):
        if raw <= m * mag:
            return max(1.0, m * mag)
    return max(1.0, 10 * mag)


def precision_recall_plot_png(frames: list[dict], title: str = "Per-frame precision and recall") -> bytes:
    """A line plot of each frame's precision and recall against its frame index, as PNG bytes.

    Like the paper's Fig. 10. Frames with an undefined value leave a gap; the
    x axis is the frame index (the job's index when known, else the order).
    """
    from PIL import ImageDraw

    w, h = PLOT_SIZE
    left, right, top, bottom = 70, 20, 46, 56
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    font, small = _font(15), _font(12)
    xs = [f.get("index", k) for k, f in enumerate(frames)]
    x0 = min(xs) if xs else 0
    x1 = max(xs) if xs else 1
    if x1 == x0:
        x0, x1 = x0 - 0.5, x1 + 0.5
    pw, ph = w - left - right, h - top - bottom

    def px(x: float) -> float:
        return left + (x - x0) / (x1 - x0) * pw

    def py(y: float) -> float:
        return top + (1.0 - y) * ph

    # Grid and axes.
    for k in range(6):
        y = k / 5
        d.line([(left, py(y)), (left + pw, py(y))], fill=(225, 225, 225))
        d.text((left - 8, py(y)), f"{y:.1f}", fill="black", font=small, anchor="rm")
    step = _nice_step(x1 - x0)
    t = math.ceil(x0 / step) * step
    while t <= x1 + 1e-9:
        d.line([(px(t), top + ph), (px(t), top + ph + 5)], fill="black")
        d.text((px(t), top + ph + 8), f"{t:g}", fill="black", font=small, anchor="mt")
        t += step
    d.rectangle([left, top, left + pw, top + ph], outline="black")
    d.text((left + pw / 2, h - 8), "frame", fill="black", font=font, anchor="md")
    d.text((left, 8), title, fill="black", font=font, anchor="lt")

    def series(key: str, color) -> None:
        run: list[tuple[float, float]] = []
        for x, f in zip(xs, frames):
            v = f.get(key)
            if v is None:
                if len(run) > 1:
                    d.line(run, fill=color, width=2)
                run = []
                continue
            run.append((px(x), py(v)))
        if len(run) > 1:
            d.line(run, fill=color, width=2)
        if len(frames) <= 60:
            for x, f in zip(xs, frames):
                if f.get(key) is not None:
                    cx, cy = px(x), py(f[key])
                    d.ellipse([cx - 3, cy - 3, cx + 3, cy + 3], fill=color)

    series("precision", PRECISION_COLOR)
    series("recall", RECALL_COLOR)
    # Legend, in the top margin beside the title, so it never hides a curve.
    lx, ly = left + pw - 230, top - 14
    for k, (label, color) in enumerate((("precision", PRECISION_COLOR), ("recall", RECALL_COLOR))):
        xx = lx + 125 * k
        d.line([(xx, ly), (xx + 26, ly)], fill=color, width=3)
        d.text((xx + 32, ly), label, fill="black", font=small, anchor="lm")
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def format_summary(report: dict) -> str:
    """A few lines of text: the overall scores (for the CLI)."""
    o = report["overall"]

    def fmt(v, pct=False):
        if v is None:
            return "undefined"
        return f"{v:.2f} %" if pct else f"{v:.4f}"

    lines = [
        f"frames            {o['frames']}",
        f"TP FP FN TN       {o['tp']} {o['fp']} {o['fn']} {o['tn']}",
        f"precision         {fmt(o['precision'])}",
        f"recall            {fmt(o['recall'])}",
        f"F-beta (b2=0.3)   {fmt(o['f_beta'])}",
        f"IoU               {fmt(o['iou'])}",
        f"BER               {fmt(o['ber'], True)}  (shadow {fmt(o['shadow_error'], True)}, "
        f"non-shadow {fmt(o['non_shadow_error'], True)})",
    ]
    if "ignored_pixels" in o:
        lines.append(f"ignored (penumbra) {o['ignored_pixels']} pixels")
    return "\n".join(lines)
