"""Labelled frames for a fit: a cast-shadow mask at an instant of the footage, and what not to score.

A label says where a person saw cast shadows in one real frame. Its mask is

* a binary PNG (or any image Pillow reads losslessly) of the camera's size, 255
  where there is cast shadow and 0 elsewhere (the contract's mask);
* COCO segmentation (``"polygons"``): a list of polygons ``[x1, y1, x2, y2, …]``
  in pixels, or run-length encoding ``{"size": [height, width], "counts": …}``
  (compressed text or a list), rasterised with pycocotools;
* a LabelMe document (``"labelme"``, the JSON LabelMe saves): shapes labelled
  ``shadow`` are cast shadow, shapes labelled ``ignore`` are not scored;
  polygons, rectangles and circles, rasterised with pycocotools like COCO.

Polygon coordinates are the contract's pixel coordinates: the image spans
``[0, width] × [0, height]``, row 0 at the top, a pixel is inside when its
centre ``(i + 0.5, j + 0.5)`` is (pycocotools' and LabelMe's convention alike).

An optional ``ignore`` mask (same forms; ``ignore_polygons`` for COCO) marks
pixels left out of every count: people, cars, whatever moved or cannot be told.

A label's instant is ``time`` (ISO 8601; without an offset, local time in
``location.timezone``) as the camera's clock shows it, before any
``clock_offset_s``; or ``footage_frame``, the index of a frame in the request's
frame table (its planned frames; a footage-timed request's footage frame).
"""

from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from shadowgt import settings as limits
from shadowgt.errors import FitError

LABELME_SHADOW = "shadow"
"""LabelMe shapes with this label (any case) are cast shadow."""
LABELME_IGNORE = "ignore"
"""LabelMe shapes with this label (any case) are left out of every count."""
MAX_POLYGON_POINTS = 100_000
"""Most vertices a label's polygons may have in all."""
CIRCLE_VERTICES = 64
"""A LabelMe circle is rasterised as a polygon of this many vertices."""


@dataclass
class Label:
    """One labelled frame.

    Attributes
    ----------
    mask : numpy.ndarray
        bool, shape ``(height_px, width_px)``: True where the label shows cast shadow.
    ignore : numpy.ndarray or None
        bool, the same shape: True where nothing is scored.
    time : datetime.datetime or None
        The frame's instant on the camera's clock (naive: local in ``location.timezone``).
    footage_frame : int or None
        Or the frame's index in the request's frame table.
    name : str
        How errors and the result name it (a file name, ``labels[3]``).
    """

    mask: np.ndarray
    ignore: np.ndarray | None = None
    time: datetime | None = None
    footage_frame: int | None = None
    name: str = ""
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def shadow_pixels(self) -> int:
        """Scored shadow pixels."""
        keep = self.mask if self.ignore is None else self.mask & ~self.ignore
        return int(np.count_nonzero(keep))


def decode_binary_mask(data: bytes | Path | str, width_px: int, height_px: int, loc: tuple) -> np.ndarray:
    """A mask image → bool ``(height_px, width_px)``; FitError naming ``loc`` when it is the wrong size or not binary.

    Binary means two levels only, 0 and 255 on the 8-bit scale (a 1-bit PNG is fine). A
    JPEG's ringing or an anti-aliased brush makes other levels: save the mask as PNG with
    0 and 255 only.
    """
    from shadowgt.evaluation import EvaluationError, decode_mask

    try:
        grey = decode_mask(data if not isinstance(data, str) else Path(data), str(loc[-1]),
                           expect_size=(width_px, height_px))
    except EvaluationError as e:
        msg = e.msg.replace("predicted mask", "the label")
        raise FitError(loc, msg + (f" (the camera is {width_px}×{height_px} px)" if "px" in msg else "")) from None
    other = np.count_nonzero((grey != 0) & (grey != 255))
    if other:
        raise FitError(loc, f"the mask is not binary: {other} of its {grey.size} pixels are neither 0 nor 255; "
                            "save it as a PNG with 0 (no cast shadow) and 255 (cast shadow) only")
    return grey == 255


def rasterize_coco(segmentation: Any, width_px: int, height_px: int, loc: tuple) -> np.ndarray:
    """COCO segmentation (polygons or RLE) → bool ``(height_px, width_px)`` (pycocotools).

    Polygons: a list of ``[x1, y1, x2, y2, …]`` (at least three points each), pixels.
    RLE: ``{"size": [height, width], "counts": list of int | str}``; its size must be the camera's.
    """
    import warnings

    with warnings.catch_warnings():
        # pycocotools 2.0's decode passes copy=False to numpy 2's __array__ (a DeprecationWarning, no harm).
        warnings.simplefilter("ignore", DeprecationWarning)
        return _rasterize_coco(segmentation, width_px, height_px, loc)


def _rasterize_coco(segmentation: Any, width_px: int, height_px: int, loc: tuple) -> np.ndarray:
    from pycocotools import mask as mask_utils

    if isinstance(segmentation, Mapping):
        size, counts = segmentation.get("size"), segmentation.get("counts")
        if (not isinstance(size, (list, tuple)) or len(size) != 2
                or [int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None for v in size]
                != [height_px, width_px]):
            raise FitError(loc + ("size",), f"an RLE's size is [height, width]: it must be [{height_px}, {width_px}], "
                                            "the camera's")
        if isinstance(counts, list):
            if not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts) \
                    or sum(counts) != width_px * height_px:
                raise FitError(loc + ("counts",), "uncompressed RLE counts are non-negative integers that add up to "
                                                  f"height × width = {width_px * height_px}")
            rle = mask_utils.frPyObjects({"size": [height_px, width_px], "counts": counts}, height_px, width_px)
        elif isinstance(counts, str) and counts.isascii() and len(counts) <= 8 * width_px * height_px:
            rle = {"size": [height_px, width_px], "counts": counts.encode("ascii")}
        else:
            raise FitError(loc + ("counts",), "must be a list of run lengths or COCO's compressed RLE text")
        try:
            m = mask_utils.decode(rle)
        except Exception as e:  # pycocotools raises bare exceptions for malformed compressed RLE
            raise FitError(loc + ("counts",), f"cannot decode the RLE ({type(e).__name__})") from None
        if m.shape != (height_px, width_px):
            raise FitError(loc + ("counts",), "the RLE does not decode to the camera's size")
        return m.astype(bool)
    polygons = _coco_polygons(segmentation, loc)
    if not polygons:
        return np.zeros((height_px, width_px), dtype=bool)
    rles = mask_utils.frPyObjects(polygons, height_px, width_px)
    return mask_utils.decode(mask_utils.merge(rles)).astype(bool)


def _coco_polygons(segmentation: Any, loc: tuple) -> list[list[float]]:
    if not isinstance(segmentation, list):
        raise FitError(loc, "COCO segmentation is a list of polygons [x1, y1, x2, y2, ...] or an RLE object")
    out, points = [], 0
    for k, poly in enumerate(segmentation):
        if (not isinstance(poly, list) or len(poly) < 6 or len(poly) % 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in poly)):
            raise FitError(loc + (k,), "a polygon is a flat list [x1, y1, x2, y2, ...] of at least three points")
        vals = [float(v) for v in poly]
        if not all(math.isfinite(v) and abs(v) <= 1e6 for v in vals):
            raise FitError(loc + (k,), "polygon coordinates must be finite pixels within 1e6 of the image")
        points += len(vals) // 2
        if points > MAX_POLYGON_POINTS:
            raise FitError(loc, f"at most {MAX_POLYGON_POINTS} polygon vertices a label")
        out.append(vals)
    return out


def labelme_polygons(doc: Any, width_px: int, height_px: int, loc: tuple) -> tuple[list, list]:
    """A LabelMe document's (shadow polygons, ignore polygons), each a COCO polygon list.

    Polygons and rectangles as drawn; a circle (centre, a point on the rim) as a
    :data:`CIRCLE_VERTICES`-gon. ``imageWidth`` and ``imageHeight``, when given,
    must be the camera's.
    """
    if not isinstance(doc, Mapping) or not isinstance(doc.get("shapes"), list):
        raise FitError(loc, "a LabelMe document is an object with a list of shapes (the JSON LabelMe saves)")
    for key, want in (("imageWidth", width_px), ("imageHeight", height_px)):
        got = doc.get(key)
        if got is not None and got != want:
            raise FitError(loc + (key,), f"is {got}; the camera's is {want} (label frames of this camera)")
    shadow, ignore = [], []
    for k, shape in enumerate(doc["shapes"]):
        sloc = loc + ("shapes", k)
        if not isinstance(shape, Mapping):
            raise FitError(sloc, "a shape is an object with label, points and shape_type")
        name = str(shape.get("label", "")).strip().lower()
        if name not in (LABELME_SHADOW, LABELME_IGNORE):
            raise FitError(sloc + ("label",), f"is {str(shape.get('label'))[:40]!r}: label cast shadows "
                                              f"{LABELME_SHADOW!r} and what must not be scored {LABELME_IGNORE!r}")
        kind = shape.get("shape_type") or "polygon"
        pts = shape.get("points")
        if (not isinstance(pts, list) or not all(isinstance(p, list) and len(p) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in p) for p in pts)):
            raise FitError(sloc + ("points",), "points are [[x, y], ...] in pixels")
        if kind == "polygon" and len(pts) >= 3:
            poly = [float(v) for p in pts for v in p]
        elif kind == "rectangle" and len(pts) == 2:
            (x0, y0), (x1, y1) = pts
            poly = [x0, y0, x1, y0, x1, y1, x0, y1]
        elif kind == "circle" and len(pts) == 2:
            (cx, cy), (px, py) = pts
            r = math.hypot(px - cx, py - cy)
            a = np.linspace(0.0, 2.0 * math.pi, CIRCLE_VERTICES, endpoint=False)
            poly = np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]).ravel().tolist()
        else:
            raise FitError(sloc + ("shape_type",), f"{str(kind)[:20]!r} with {len(pts)} points is not an area: "
                                                   "use polygons (3 or more points), rectangles or circles")
        (shadow if name == LABELME_SHADOW else ignore).append(poly)
    return _coco_polygons(shadow, loc + ("shapes",)), _coco_polygons(ignore, loc + ("shapes",))


MaskSource = Callable[[str, tuple], "bytes | Path"]
"""How a label's ``mask`` text (an asset id, a file name) becomes image bytes or a path; raises FitError."""


def label_from_spec(spec: Mapping, width_px: int, height_px: int, loc: tuple, *,
                    source: MaskSource | None = None) -> Label:
    """A :class:`Label` from the body's form (see the module): ``time`` or ``footage_frame``; ``mask``,
    ``polygons`` or ``labelme``; optional ``ignore`` or ``ignore_polygons``.

    ``mask`` and ``ignore`` may be arrays (bool, or the 8-bit scale), image bytes or paths, or text
    that ``source`` resolves (the service: an image asset id; the CLI: a file name).
    """
    if not isinstance(spec, Mapping):
        raise FitError(loc, "a label is an object: time or footage_frame, and mask, polygons or labelme")
    known = {"time", "footage_frame", "mask", "polygons", "labelme", "ignore", "ignore_polygons", "name"}
    for key in spec:
        if key not in known:
            raise FitError(loc + (key,), f"unknown field; a label has {', '.join(sorted(known))}")
    when = [k for k in ("time", "footage_frame") if spec.get(k) is not None]
    if len(when) != 1:
        raise FitError(loc, "give exactly one of time and footage_frame")
    forms = [k for k in ("mask", "polygons", "labelme") if spec.get(k) is not None]
    if len(forms) != 1:
        raise FitError(loc, "give exactly one of mask, polygons and labelme")
    if spec.get("ignore") is not None and spec.get("ignore_polygons") is not None:
        raise FitError(loc, "give ignore or ignore_polygons, not both")
    time = footage_frame = None
    if when[0] == "time":
        time = _label_time(spec["time"], loc + ("time",))
    else:
        n = spec["footage_frame"]
        if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n < limits.MAX_FRAMES_PER_JOB:
            raise FitError(loc + ("footage_frame",), "must be a frame index: an integer from 0")
        footage_frame = n
    ignore = None
    form = forms[0]
    if form == "mask":
        mask = _image_mask(spec["mask"], width_px, height_px, loc + ("mask",), source)
    elif form == "polygons":
        mask = rasterize_coco(spec["polygons"], width_px, height_px, loc + ("polygons",))
    else:
        doc = spec["labelme"]
        if isinstance(doc, (str, Path)) and source is not None:
            doc = _read_json(source(str(doc), loc + ("labelme",)), loc + ("labelme",))
        shadow, ign = labelme_polygons(doc, width_px, height_px, loc + ("labelme",))
        mask = rasterize_coco(shadow, width_px, height_px, loc + ("labelme",))
        if ign:
            ignore = rasterize_coco(ign, width_px, height_px, loc + ("labelme",))
    if spec.get("ignore") is not None:
        more = _image_mask(spec["ignore"], width_px, height_px, loc + ("ignore",), source)
        ignore = more if ignore is None else ignore | more
    elif spec.get("ignore_polygons") is not None:
        more = rasterize_coco(spec["ignore_polygons"], width_px, height_px, loc + ("ignore_polygons",))
        ignore = more if ignore is None else ignore | more
    name = str(spec.get("name") or ".".join(map(str, loc)))
    return Label(mask=mask, ignore=ignore, time=time, footage_frame=footage_frame, name=name)


def _label_time(value: Any, loc: tuple) -> datetime:
    if isinstance(value, datetime):
        return value
    if not isinstance(value, str):
        raise FitError(loc, "must be an ISO 8601 date and time string")
    try:
        t = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        raise FitError(loc, f"is not an ISO 8601 date and time: {value[:40]!r}") from None
    if not limits.MIN_TIME_YEAR <= t.year <= limits.MAX_TIME_YEAR:
        raise FitError(loc, f"the year must be from {limits.MIN_TIME_YEAR} to {limits.MAX_TIME_YEAR}")
    return t


def _image_mask(value: Any, width_px: int, height_px: int, loc: tuple, source: MaskSource | None) -> np.ndarray:
    if isinstance(value, np.ndarray):
        a = np.asarray(value)
        if a.shape != (height_px, width_px):
            raise FitError(loc, f"the mask is {a.shape[1] if a.ndim > 1 else a.size}×{a.shape[0]} px; "
                                f"the camera is {width_px}×{height_px} px")
        if a.dtype == bool:
            return a.copy()
        if np.count_nonzero((a != 0) & (a != 255)):
            raise FitError(loc, "the mask is not binary: give bool, or 0 and 255 only")
        return a == 255
    if isinstance(value, (bytes, bytearray)):
        return decode_binary_mask(bytes(value), width_px, height_px, loc)
    if isinstance(value, Path):
        return decode_binary_mask(value, width_px, height_px, loc)
    if isinstance(value, str) and source is not None:
        return decode_binary_mask(source(value, loc), width_px, height_px, loc)
    if isinstance(value, str):
        return decode_binary_mask(Path(value), width_px, height_px, loc)
    raise FitError(loc, "must be an image (an asset id, a file) of the camera's size")


def _read_json(data: bytes | Path, loc: tuple):
    import json

    try:
        raw = data.read_bytes() if isinstance(data, Path) else data
        return json.loads(raw)
    except (OSError, ValueError) as e:
        raise FitError(loc, f"cannot read the LabelMe JSON ({type(e).__name__})") from None


def load_labels(specs: Sequence[Mapping | Label], width_px: int, height_px: int, *,
                source: MaskSource | None = None) -> list[Label]:
    """Every label of a fit, checked (see :func:`label_from_spec`); FitError naming ``labels[k]...``.

    Raises
    ------
    FitError
        For a label of the wrong size, not binary, unreadable, with no instant, or when no
        label shows any cast shadow (``labels``: a fit needs some shadow to match).
    """
    if not specs:
        raise FitError(("labels",), "give at least one labelled frame")
    if len(specs) > limits.MAX_FIT_LABELS:
        raise FitError(("labels",), f"at most {limits.MAX_FIT_LABELS} labelled frames a fit")
    out = []
    for k, spec in enumerate(specs):
        if isinstance(spec, Label):
            if spec.mask.shape != (height_px, width_px):
                raise FitError(("labels", k, "mask"), f"the mask is {spec.mask.shape[1]}×{spec.mask.shape[0]} px; "
                                                      f"the camera is {width_px}×{height_px} px")
            out.append(spec)
        else:
            out.append(label_from_spec(spec, width_px, height_px, ("labels", k), source=source))
    if not any(lab.shadow_pixels for lab in out):
        raise FitError(("labels",), "no label shows any cast shadow (outside its ignore mask): a fit matches "
                                    "rendered shadows to labelled ones, so label the shadows in some frames")
    return out


def check_label_pixels(specs: list[dict], holdout: Sequence[int], paths: dict, width_px: int, height_px: int) -> None:
    """The labels' pixels: each mask binary and of the camera's size, some cast shadow in a fitted label.

    ``paths`` maps each ``(label index, "mask" | "ignore")`` whose value is text (an asset id) to its
    file. Raises FitError naming the field (:func:`load_labels`, :func:`shadowgt.fit.fitted_indices`).
    """
    from shadowgt.fit import fitted_indices

    def source(text: str, loc: tuple):
        return paths[(loc[1], loc[2])]

    fitted_indices(load_labels(specs, width_px, height_px, source=source), holdout)


def check_label_pixels_bounded(specs: list[dict], holdout: Sequence[int], paths: dict, width_px: int,
                               height_px: int) -> None:
    """:func:`check_label_pixels` in a bounded child process (:func:`shadowgt.bounded.run_bounded`): the API
    decodes no image itself. A bound reached is a FitError naming ``labels``."""
    from shadowgt.bounded import run_bounded
    from shadowgt.errors import BoundedProcessError

    try:
        run_bounded(check_label_pixels, specs, list(holdout), paths, width_px, height_px,
                    cpu_s=limits.ASSET_PARSE_CPU_S, memory_bytes=limits.ASSET_PARSE_MEMORY_BYTES,
                    timeout_s=limits.ASSET_PARSE_TIMEOUT_S, file_bytes=0, preload=("numpy", "PIL.Image"),
                    what="reading the labels")
    except BoundedProcessError as e:
        raise FitError(("labels",), f"{e}: the labels cost more to read than a fit may (fewer labels, or simpler "
                                    "polygons)") from None


def encode_label_png(mask: np.ndarray) -> bytes:
    """A bool mask as the contract's PNG (255 = cast shadow)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.where(mask, 255, 0).astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


# --- a folder of labels (shadowgt fit) -----------------------------------------------

LABELS_JSON = "labels.json"
"""In a labels folder: the labels as the API's list, with file names where the API has asset ids."""
_FRAME_STEM = re.compile(r"[0-9]{6}")
_TIME_STEM = re.compile(r"([0-9]{4}-[0-9]{2}-[0-9]{2})T([0-9]{2})[-:]?([0-9]{2})[-:]?([0-9]{2}(?:\.[0-9]+)?)"
                        r"(Z|[+-][0-9]{2}(?:[-:]?[0-9]{2})?)?")


def stem_instant(stem: str) -> dict | None:
    """A label file's stem as its instant: ``{"footage_frame": n}`` for six digits (a job's frame file
    name, ``000123``), ``{"time": ...}`` for an ISO 8601 time whose clock may use ``-`` for ``:``
    (``2012-06-23T15-00-00-05-00``, for file systems without colons); None otherwise."""
    if _FRAME_STEM.fullmatch(stem):
        return {"footage_frame": int(stem)}
    m = _TIME_STEM.fullmatch(stem)
    if not m:
        return None
    date, hh, mm, ss, tz = m.groups()
    if tz and tz != "Z":
        digits = tz[1:].replace(":", "").replace("-", "")
        tz = f"{tz[0]}{digits[:2]}:{digits[2:4] or '00'}"
    return {"time": f"{date}T{hh}:{mm}:{ss}{tz or ''}"}


def folder_label_specs(folder: Path | str) -> tuple[list[dict], Callable[[str, tuple], Path]]:
    """The label specs of a folder, and the source that resolves their file names (see ``docs/fit.md``).

    Either ``labels.json`` (a list of labels as the API takes them, ``mask``, ``labelme`` and
    ``ignore`` naming files in the folder), or one file a label named by its instant:
    ``<instant>.png`` a mask, ``<instant>.json`` a LabelMe document, and ``<instant>.ignore.png``
    its ignore mask, where ``<instant>`` is six digits (a frame of the request's frame table) or
    an ISO 8601 time (:func:`stem_instant`).
    """
    import json

    root = Path(folder)
    if not root.is_dir():
        raise FitError(("labels",), f"{root} is not a folder of labels")

    def source(name: str, loc: tuple) -> Path:
        p = (root / name).resolve()
        if root.resolve() not in p.parents or not p.is_file():
            raise FitError(loc, f"no file {name!r} in {root}")
        return p

    if (root / LABELS_JSON).is_file():
        try:
            specs = json.loads((root / LABELS_JSON).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise FitError(("labels",), f"{root / LABELS_JSON} is not JSON ({e})") from None
        if not isinstance(specs, list):
            raise FitError(("labels",), f"{root / LABELS_JSON} must hold a list of labels")
        return specs, source
    specs = []
    for p in sorted(root.iterdir()):
        if p.name.endswith(".ignore.png") or p.suffix.lower() not in (".png", ".json"):
            continue
        when = stem_instant(p.stem)
        if when is None:
            raise FitError(("labels", p.name), "name a label file by its instant: 000123.png (frame 123 of the "
                                               "request) or 2012-06-23T15:00:00.png (ISO 8601, '-' may stand for ':')")
        spec = {**when, "name": p.name, ("mask" if p.suffix.lower() == ".png" else "labelme"): p.name}
        ignore = p.with_name(p.stem + ".ignore.png")
        if ignore.is_file():
            spec["ignore"] = ignore.name
        specs.append(spec)
    if not specs:
        raise FitError(("labels",), f"{root} holds no label (000123.png, 2012-06-23T15:00:00.png, labels.json)")
    return specs, source
