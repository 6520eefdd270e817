"""What a fit answers: the fitted request, each parameter, each frame before and after, and the plot.

Scores follow :mod:`shadowgt.evaluation`: binary masks at the labels' size,
TP, FP, FN counted a frame (pixels a label's ignore mask covers left out), and
an overall figure from the counts summed over a set of frames; ``iou`` is
``TP / (TP + FP + FN)``, ``f_beta`` has β² = 0.3, an undefined ratio is None.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shadowgt.evaluation import Counts, confusion, scores
from shadowgt.request import JobRequest

SCORE_KEYS = ("iou", "precision", "recall", "f_beta")
"""The four scores a frame and a set of frames report, before and after."""


def frame_counts(label, rendered: np.ndarray) -> Counts:
    """TP, FP, FN, TN of a render against a label (its ignore mask left out)."""
    return confusion(label.mask, rendered, label.name, ignore=label.ignore)


def four(c: Counts) -> dict:
    s = scores(c)
    return {k: s[k] for k in SCORE_KEYS}


@dataclass
class FitResult:
    """A fit's result (:func:`shadowgt.fit`).

    Attributes
    ----------
    request : JobRequest
        The fitted request, ready for ``POST /v1/jobs`` or :func:`shadowgt.render`.
    parameters : list of dict
        One a free parameter: ``name`` (its path), ``nominal``, ``fitted``,
        ``uncertainty`` (the field's unit; None when not identifiable),
        ``low``, ``high``, ``at_bound`` (within 0.1 % of the span of a bound),
        ``identifiable``.
    frames : list of dict
        One a label: ``label`` (its index), ``holdout``, ``time_utc`` (the sun's
        instant, fitted clock), ``before`` and ``after``, each ``{iou,
        precision, recall, f_beta}``.
    overall : dict
        ``{"fitted": {"before", "after"}, "holdout": {"before", "after"}}``, from
        the counts summed over those labels (``holdout`` None without held-out labels).
    warnings : list of dict
        ``{"loc", "msg"}``: parameters not identifiable, fits that ended at a bound or
        on the render budget.
    renders : int
        Candidate renders (each: all fitted labels of one candidate scene).
    elapsed_s : float
        Wall-clock seconds the fit took.
    search : dict
        The method, its resolution levels and what each spent.
    masks_before, masks_after : list of ndarray
        The nominal and the fitted request's masks at each label (bool), not in :meth:`as_dict`.
    """

    request: JobRequest
    parameters: list[dict]
    frames: list[dict]
    overall: dict
    warnings: list[dict] = field(default_factory=list)
    renders: int = 0
    elapsed_s: float = 0.0
    search: dict = field(default_factory=dict)
    objective: dict = field(default_factory=dict)
    masks_before: list = field(default_factory=list, repr=False)
    masks_after: list = field(default_factory=list, repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The JSON the API answers as the fit's ``result`` (and ``shadowgt fit`` writes as result.json)."""
        return {
            "request": self.request.model_dump(mode="json"),
            "parameters": [dict(p) for p in self.parameters],
            "frames": [dict(f) for f in self.frames],
            "overall": self.overall,
            "objective": self.objective,
            "warnings": list(self.warnings),
            "renders": self.renders,
            "elapsed_s": round(self.elapsed_s, 3),
            "search": self.search,
        }

    def plot_png(self, title: str = "Per-frame precision and recall, before and after the fit") -> bytes:
        """A plot like the paper's Fig. 10 (:func:`before_after_plot_png`)."""
        return before_after_plot_png(self.frames, title=title)

    def summary(self) -> str:
        """A few lines of text: each parameter, and IoU before and after."""
        lines = []
        for p in self.parameters:
            u = "not identifiable" if p["uncertainty"] is None else f"± {p['uncertainty']:.4g}"
            lines.append(f"{p['name']:<36} {p['nominal']:>12.6g} → {p['fitted']:<12.6g} {u}"
                         + ("  (at a bound)" if p["at_bound"] else ""))
        for part in ("fitted", "holdout"):
            o = self.overall.get(part)
            if o:
                b, a = o["before"], o["after"]
                lines.append(f"{part + ' labels':<16} IoU {_fmt(b['iou'])} → {_fmt(a['iou'])}   precision "
                             f"{_fmt(b['precision'])} → {_fmt(a['precision'])}   recall {_fmt(b['recall'])} → "
                             f"{_fmt(a['recall'])}")
        lines.append(f"{self.renders} renders in {self.elapsed_s:.1f} s")
        lines += [f"warning: {'.'.join(map(str, w['loc']))}: {w['msg']}" for w in self.warnings]
        return "\n".join(lines)


def _fmt(v) -> str:
    return "undefined" if v is None else f"{v:.4f}"


# --- the plot ------------------------------------------------------------------

PLOT_SIZE = (900, 440)
PRECISION_COLOR = (31, 119, 180)
RECALL_COLOR = (255, 127, 14)
BEFORE_FADE = 0.55
"""How far the before series are faded towards white."""


def _fade(color, k: float = BEFORE_FADE):
    return tuple(int(round(c + (255 - c) * k)) for c in color)


def before_after_plot_png(frames: list[dict], title: str = "Per-frame precision and recall") -> bytes:
    """Precision and recall per labelled frame, before (faded, dashed) and after (solid) the fit, as PNG.

    Like the paper's Fig. 10, with both states: the x axis is the label's index,
    held-out labels are shaded. Undefined values leave a gap.
    """
    from PIL import Image, ImageDraw

    from shadowgt.evaluation import _font

    w, h = PLOT_SIZE
    left, right, top, bottom = 70, 20, 64, 56
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    font, small = _font(15), _font(12)
    xs = [f.get("label", k) for k, f in enumerate(frames)]
    x0, x1 = (min(xs), max(xs)) if xs else (0, 1)
    x0, x1 = x0 - 0.5, x1 + 0.5
    pw, ph = w - left - right, h - top - bottom

    def px(x: float) -> float:
        return left + (x - x0) / (x1 - x0) * pw

    def py(y: float) -> float:
        return top + (1.0 - y) * ph

    for x, f in zip(xs, frames):
        if f.get("holdout"):
            d.rectangle([px(x - 0.5), top, px(x + 0.5), top + ph], fill=(238, 238, 238))
    for k in range(6):
        y = k / 5
        d.line([(left, py(y)), (left + pw, py(y))], fill=(220, 220, 220))
        d.text((left - 8, py(y)), f"{y:.1f}", fill="black", font=small, anchor="rm")
    every = max(1, math.ceil(len(xs) / 20))
    for j, x in enumerate(xs):
        if j % every == 0:
            d.line([(px(x), top + ph), (px(x), top + ph + 5)], fill="black")
            d.text((px(x), top + ph + 8), str(x), fill="black", font=small, anchor="mt")
    d.rectangle([left, top, left + pw, top + ph], outline="black")
    d.text((left + pw / 2, h - 8), "labelled frame (shaded: held out)", fill="black", font=font, anchor="md")
    d.text((left, 8), title, fill="black", font=font, anchor="lt")

    def series(state: str, key: str, color, dashed: bool) -> None:
        pts = [(px(x), py(f[state][key])) if f.get(state) and f[state].get(key) is not None else None
               for x, f in zip(xs, frames)]
        for a, b in zip(pts, pts[1:]):
            if a is not None and b is not None:
                _line(d, a, b, color, dashed)
        for p in pts:
            if p is not None:
                r = 3 if not dashed else 2.5
                d.ellipse([p[0] - r, p[1] - r, p[0] + r, p[1] + r], fill=color)

    for key, color in (("precision", PRECISION_COLOR), ("recall", RECALL_COLOR)):
        series("before", key, _fade(color), True)
    for key, color in (("precision", PRECISION_COLOR), ("recall", RECALL_COLOR)):
        series("after", key, color, False)
    legend = [("precision after", PRECISION_COLOR, False), ("recall after", RECALL_COLOR, False),
              ("precision before", _fade(PRECISION_COLOR), True), ("recall before", _fade(RECALL_COLOR), True)]
    lx, ly = left, top - 20
    for k, (label, color, dashed) in enumerate(legend):
        xx = lx + 200 * k
        _line(d, (xx, ly), (xx + 26, ly), color, dashed, width=3)
        d.text((xx + 32, ly), label, fill="black", font=small, anchor="lm")
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def _line(d, a, b, color, dashed: bool, width: int = 2) -> None:
    if not dashed:
        d.line([a, b], fill=color, width=width)
        return
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    n = max(1, int(length // 6))
    for k in range(0, n, 2):
        t0, t1 = k / n, min(1.0, (k + 1) / n)
        d.line([(a[0] + (b[0] - a[0]) * t0, a[1] + (b[1] - a[1]) * t0),
                (a[0] + (b[0] - a[0]) * t1, a[1] + (b[1] - a[1]) * t1)], fill=color, width=width)
