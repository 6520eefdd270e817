"""The fit's objective: 1 − mean IoU of a candidate's rendered cast shadows against the labels.

At a resolution level a candidate is rendered at ``scale`` × the labels' size.
Below 1 the labels are area-averaged to the render's size, so each of their
pixels holds the fraction of it that is shadow (and of it that is scored, the
ignore masks averaged alike); at 2 a render's 2 × 2 blocks are averaged into
the labels' pixels. IoU is then the fuzzy-set one, ``Σ w·min(p, y) / Σ w·max(p, y)``,
which for binary masks at the labels' size is the evaluation's
``TP / (TP + FP + FN)`` (:mod:`shadowgt.evaluation`). A frame whose label and
render both hold no shadow has IoU 1.

The objective is the mean over the fitted labels of ``1 − IoU`` (each frame
counts alike, whatever its shadow's area). A candidate the request cannot take
(a camera under the ground) or POV-Ray cannot render scores
:data:`INFEASIBLE`, worse than any render.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from shadowgt.errors import FitError, RenderCanceled, RenderError
from shadowgt.fit.labels import Label
from shadowgt.fit.parameters import ParameterSpace
from shadowgt.fit.render import MaskRenderer, level_size, masks_only_json, scaled_json

log = logging.getLogger("shadowgt.fit")

INFEASIBLE = 1.0e6
"""The objective of a candidate that cannot be rendered (worse than any render)."""
OBJECTIVES = ("mismatch", "iou")


class BudgetSpent(Exception):
    """The fit has spent its renders (``max_renders``): the search ends with the best so far."""


class FitStopped(RenderCanceled):
    """The fit was canceled."""


def area_resize(a: np.ndarray, width_px: int, height_px: int) -> np.ndarray:
    """``a`` (float) resampled by pixel area to ``width_px`` × ``height_px`` (OpenCV's INTER_AREA)."""
    import cv2

    if a.shape == (height_px, width_px):
        return a.astype(np.float32)
    return cv2.resize(a.astype(np.float32), (width_px, height_px), interpolation=cv2.INTER_AREA)


def block_mean(a: np.ndarray, k: int) -> np.ndarray:
    """Means of ``k`` × ``k`` blocks (the shape divisible by ``k``)."""
    h, w = a.shape
    return a.reshape(h // k, k, w // k, k).mean(axis=(1, 3), dtype=np.float32)


@dataclass(frozen=True)
class Level:
    """One resolution: the render size, and the labels as seen at it."""

    scale: float
    width_px: int
    height_px: int
    supersample: int
    """Render pixels a label pixel side (1 below or at the labels' size)."""
    targets: tuple
    """Per label (all of them): (shadow fraction y, scored weight w), float32 at the compared size."""

    @classmethod
    def of(cls, labels: Sequence[Label], scale: float) -> "Level":
        h0, w0 = labels[0].mask.shape
        if scale > 1:
            k = int(round(scale))
            w, h = w0 * k, h0 * k
            targets = tuple((lab.mask.astype(np.float32),
                             np.ones((h0, w0), np.float32) if lab.ignore is None else (~lab.ignore).astype(np.float32))
                            for lab in labels)
            return cls(scale, w, h, k, targets)
        w, h = level_size(w0, h0, scale)
        targets = tuple((area_resize(lab.mask, w, h),
                         np.ones((h, w), np.float32) if lab.ignore is None else area_resize(~lab.ignore, w, h))
                        for lab in labels)
        return cls(scale, w, h, 1, targets)

    def compare(self, k: int, rendered: np.ndarray) -> tuple[float, float, float]:
        """(intersection, union, label's shadow) of label ``k`` and a render at this level (weighted pixels)."""
        p = rendered.astype(np.float32)
        if self.supersample > 1:
            p = block_mean(p, self.supersample)
        y, w = self.targets[k]
        return float(np.sum(w * np.minimum(p, y))), float(np.sum(w * np.maximum(p, y))), float(np.sum(w * y))


def iou_of(inter: float, union: float) -> float:
    return 1.0 if union <= 0.0 else inter / union


def frame_cost(kind: str, inter: float, union: float, shadow: float) -> float:
    """One frame's term of the objective: ``1 − IoU`` (``"iou"``), or the mismatched pixels over the label's
    shadow, ``(FP + FN) / (TP + FN)`` (``"mismatch"``); a frame with no shadow in label nor render costs 0."""
    if kind == "iou":
        return 1.0 - iou_of(inter, union)
    return (union - inter) / max(shadow, 1.0)


class Objective:
    """The objective of a fit, with its renders counted, cached and bounded.

    Parameters
    ----------
    space : ParameterSpace
    labels : list of Label
    instants_utc : pandas.DatetimeIndex
        Each label's instant on the camera's clock (UTC), before any clock offset.
    fitted : list of int
        The labels the objective scores (the others are held out).
    renderer : MaskRenderer
    max_renders : int
        Renders the search may spend; :class:`BudgetSpent` beyond.
    should_stop : callable, optional
        True: the fit was canceled (:class:`FitStopped`).
    on_render : callable, optional
        Called with the render count after each batch.
    """

    def __init__(self, space: ParameterSpace, labels: list[Label], instants_utc: pd.DatetimeIndex, fitted: list[int],
                 renderer: MaskRenderer, *, max_renders: int, should_stop: Callable[[], bool] | None = None,
                 on_render: Callable[[int, float], None] | None = None, kind: str = "mismatch"):
        if kind not in OBJECTIVES:
            raise FitError(("objective",), f"must be one of {', '.join(OBJECTIVES)}")
        self.kind = kind
        self.space = space
        self.labels = labels
        self.instants_utc = instants_utc
        self.fitted = list(fitted)
        self.renderer = renderer
        self.max_renders = int(max_renders)
        self.should_stop = should_stop
        self.on_render = on_render
        self._levels: dict[float, Level] = {}
        self._cache: dict[tuple, tuple[float, list]] = {}
        self._kept: dict[tuple, list] = {}
        self.failures = 0
        self.best: dict[float, tuple[float, tuple]] = {}
        """Per level scale: (objective, values) of the best candidate so far."""

    @property
    def renders(self) -> int:
        return self.renderer.renders

    def level(self, scale: float) -> Level:
        if scale not in self._levels:
            self._levels[scale] = Level.of(self.labels, scale)
        return self._levels[scale]

    def instants(self, values: Sequence[float], which: Sequence[int]) -> pd.DatetimeIndex:
        offset = pd.Timedelta(seconds=self.space.clock_offset_s(values))
        return self.instants_utc[list(which)] + offset

    def candidate(self, values: Sequence[float], level: Level):
        """The request rendered for ``values`` at ``level``; FitError when the request cannot take them."""
        req = self.space.request_at(values)
        d = masks_only_json(req.model_dump(mode="json"))
        return self.space.validate(scaled_json(d, req, level.width_px, level.height_px))

    def evaluate(self, points: Sequence[Sequence[float]], scale: float, which: Sequence[int] | None = None,
                 *, budget: bool = True, keep: bool = False) -> list[float]:
        """The objective at each of ``points`` (values in the fields' units) at level ``scale``, the
        candidates rendered at once. ``which`` labels are scored (default the fitted ones); ``keep``
        keeps their renders (:meth:`rendered`)."""
        which = list(self.fitted if which is None else which)
        level = self.level(scale)
        keys = [(scale, tuple(which), tuple(round(float(v), 12) for v in p)) for p in points]
        todo, jobs = [], []
        for key, p in zip(keys, points):
            if (key in self._cache and (not keep or key in self._kept or self._cache[key][0] == INFEASIBLE)) \
                    or key in todo:
                continue
            try:
                jobs.append((self.candidate(p, level), self.instants(p, which)))
                todo.append(key)
            except FitError as e:
                log.debug("candidate %s is not a valid request: %s", p, e)
                self._cache[key] = (INFEASIBLE, [])
        if todo:
            if self.should_stop is not None and self.should_stop():
                raise FitStopped("the fit was canceled")
            if budget and self.renders + len(todo) > self.max_renders:
                raise BudgetSpent()
            try:
                rendered = self.renderer.render_many(jobs)
            except RenderCanceled as e:
                raise FitStopped("the fit was canceled") from e
            for key, masks in zip(todo, rendered):
                if isinstance(masks, RenderError):
                    self.failures += 1
                    log.warning("a fit candidate failed to render: %s", masks)
                    self._cache[key] = (INFEASIBLE, [])
                    continue
                pairs = [level.compare(k, m) for k, m in zip(which, masks)]
                f = float(np.mean([frame_cost(self.kind, *c) for c in pairs])) if pairs else 0.0
                self._cache[key] = (f, pairs)
                if keep:
                    self._kept[key] = masks
        out = [self._cache[k][0] for k in keys]
        if which == self.fitted:
            for f, p in zip(out, points):
                if f < self.best.get(scale, (math.inf,))[0]:
                    self.best[scale] = (f, tuple(float(v) for v in p))
        if todo and self.on_render is not None:
            self.on_render(self.renders, min((b[0] for b in self.best.values()), default=math.nan))
        return out

    def pairs(self, values: Sequence[float], scale: float) -> list[tuple[float, float, float]]:
        """The (intersection, union, label's shadow) per fitted label of a candidate (rendered when it was not)."""
        key = (scale, tuple(self.fitted), tuple(round(float(v), 12) for v in values))
        if key not in self._cache:
            self.evaluate([values], scale, budget=False)
        return self._cache[key][1]

    def rendered(self, values: Sequence[float], scale: float) -> list | None:
        """The fitted labels' renders of a candidate evaluated with ``keep`` (None if none were kept)."""
        return self._kept.get((scale, tuple(self.fitted), tuple(round(float(v), 12) for v in values)))

    def weights(self, scale: float) -> list[np.ndarray]:
        """Each fitted label's scored-pixel weights at ``scale`` (1 where scored)."""
        level = self.level(scale)
        return [level.targets[k][1] for k in self.fitted]

    def noise(self, values: Sequence[float], scale: float) -> float:
        """How much the objective moves by chance near ``values``: as if each frame's mismatched
        pixels (at least one) were counts, their square root (see :mod:`shadowgt.fit.search`)."""
        pairs = self.pairs(values, scale)
        if not pairs:
            return math.nan
        terms = [max(u - i, 1.0) / max(u if self.kind == "iou" else a, 1.0) ** 2 for i, u, a in pairs]
        return math.sqrt(sum(terms)) / len(pairs)

    def masks(self, values: Sequence[float], which: Sequence[int]) -> list[np.ndarray]:
        """Binary masks at the labels' size of the candidate at ``values`` (not counted to the budget)."""
        level = self.level(1.0)
        req = self.candidate(values, level)
        [masks] = self.renderer.render_many([(req, self.instants(values, which))])
        if isinstance(masks, Exception):
            raise masks
        return masks
