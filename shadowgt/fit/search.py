"""The fit's search: derivative-free, global then local, coarse to fine; one free parameter exactly.

The objective (:mod:`shadowgt.fit.objective`) is a sum of pixel counts: flat
between the steps where an edge crosses a pixel centre, with no gradient to
follow. So the search never asks for one:

* **several parameters**, ``method="cmaes"`` (the default, chosen by measurement:
  ``bench/fit.py``, docs/BENCHMARKS.md): CMA-ES (``cma``) at each resolution
  level in turn, from the coarsest, each level started at the best candidate of
  the one before with a step size it has shrunk to; a generation's candidates
  render at once. ``method="de-powell"``: SciPy's differential evolution at the
  coarsest level, then Powell's method at each finer one.
* **one parameter** (a clock offset, say): a grid over the bounds at the
  coarsest level, the bracket around its best narrowed on a 5-point grid at each
  finer level, then golden-section search on a fine grid (``span × 1e-4``) at
  the finest, ending with every grid point left in the bracket.

Parameters are searched in ``[0, 1]`` (their bounds mapped linearly), and
nowhere outside their bounds.

Uncertainty (:func:`profile`): at the fitted values each parameter is stepped
both ways, the step grown (×4 from 0.2 % of its bounds) until the step raises
the objective clearly: a step flips ``D`` rendered pixels and adds ``R`` more
mismatched ones than it removes, and it is significant by ``z = R / sqrt(D)``
(each frame weighted as the objective weighs it), the flipped pixels' chance
spread being the square root of their count. ``z`` grows as a power of the
step; the uncertainty is the step at which ``z = 1``, interpolated between the
last two steps tried (on a log scale), on the less significant side. A parameter
whose steps out to its bounds are never significant is not identifiable from
the labels: it has no uncertainty, and the fit warns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from shadowgt.fit.objective import BudgetSpent, Objective
from shadowgt.fit.parameters import ParameterSpace

METHODS = ("cmaes", "de-powell")
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
GRID_POINTS_1D = 13
"""Points of the 1-D search's first grid, over the bounds."""
FINE_GRID = 1.0e-4
"""The 1-D search's last grid step, a fraction of the bounds' span."""
CMA_SIGMA0 = 0.2
"""CMA-ES's first step size, a fraction of each parameter's bounds."""
CMA_TOLX = (2e-3, 1e-3, 2.5e-4)
"""CMA-ES's stopping step size at the first, second and later levels (fractions of the bounds)."""
CMA_MAX_ITERATIONS = (30, 25, 25)
"""CMA-ES's most generations at the first, second and later levels."""
LEVEL_SHARE = (0.5, 0.6, 1.0)
"""The share of the renders left that a level may spend (the first, second, later)."""
PROFILE_STEP0 = 0.002
"""The profile's first step, a fraction of the bounds (grown ×4 until the objective rises)."""
PROFILE_RISE = 3.0
"""A step counts once its rise is this significant (``z``, see the module): the step grows until then."""


@dataclass
class SearchReport:
    """What the search did: the method, its levels, its stops, the renders each level spent."""

    method: str
    levels: list = field(default_factory=list)
    stops: list = field(default_factory=list)
    budget_spent: bool = False


def default_levels(width_px: int, height_px: int, *, supersample: bool = False) -> tuple[float, ...]:
    """Resolution levels for labels of ``width_px`` × ``height_px``: quarter and half size while the
    coarse image keeps at least 40 px across, the labels' size, then (``supersample``) twice it."""
    levels = [s for s in (0.25, 0.5) if min(width_px, height_px) * s >= 30]
    levels.append(1.0)
    if supersample and width_px * height_px * 4 <= 2048 * 1536:
        levels.append(2.0)
    return tuple(levels)


def _values(space: ParameterSpace, active: Sequence[int], base: Sequence[float], z) -> list[float]:
    v = list(base)
    for i, zi in zip(active, z):
        v[i] = space.params[i].value(zi)
    return v


def _normalised(space: ParameterSpace, active: Sequence[int], values: Sequence[float]) -> np.ndarray:
    return np.array([space.params[i].normalise(values[i]) for i in active])


def _best(obj: Objective, scale: float, fallback: Sequence[float]) -> list[float]:
    return list(obj.best[scale][1]) if scale in obj.best else list(fallback)


def _middle_of_minimum(fs: Sequence[float]) -> int:
    """The index of the minimum; among equal minima, the middle of the longest run of them."""
    fs = np.asarray(fs)
    low = fs.min()
    runs, start = [], None
    for k, v in enumerate(np.append(fs, np.inf)):
        if v == low and start is None:
            start = k
        elif v != low and start is not None:
            runs.append((k - start, start, k - 1))
            start = None
    _, a, b = max(runs)
    return (a + b) // 2


def search_1d(obj: Objective, space: ParameterSpace, i: int, base: Sequence[float], levels: Sequence[float],
              report: SearchReport) -> list[float]:
    """One free parameter (see the module): grid, bracket, golden section on a fine grid."""
    p = space.params[i]

    def at(x: float) -> list[float]:
        v = list(base)
        v[i] = float(min(p.high, max(p.low, x)))
        return v

    lo, hi = p.low, p.high
    try:
        # A grid over the bounds at the coarsest level (the finest too when there is one level), then
        # the bracket round its best on a 5-point grid at each level between.
        for n, scale in enumerate(levels[:-1] or levels[:1]):
            xs = np.linspace(lo, hi, GRID_POINTS_1D if n == 0 else 5)
            fs = obj.evaluate([at(x) for x in xs], scale)
            k = _middle_of_minimum(fs)
            lo, hi = xs[max(k - 1, 0)], xs[min(k + 1, len(xs) - 1)]
            report.levels.append({"scale": scale, "renders": obj.renders, "objective": float(min(fs))})
        scale = levels[-1]
        step = p.span * FINE_GRID
        n = max(1, int(math.ceil((hi - lo) / step)))
        grid = lo + step * np.arange(n + 1)
        grid[-1] = hi

        def f(k: int) -> float:
            return obj.evaluate([at(grid[k])], scale)[0]

        a, b = 0, n
        c, d = b - int(round(GOLDEN * (b - a))), a + int(round(GOLDEN * (b - a)))
        fc, fd = f(c), f(d)
        while b - a > 3:
            if fc <= fd:
                b, d, fd = d, c, fc
                c = b - int(round(GOLDEN * (b - a)))
                if c == d:
                    c -= 1
                fc = f(c)
            else:
                a, c, fc = c, d, fd
                d = a + int(round(GOLDEN * (b - a)))
                if d == c:
                    d += 1
                fd = f(d)
        fs = obj.evaluate([at(grid[k]) for k in range(a, b + 1)], scale)
        report.levels.append({"scale": scale, "renders": obj.renders, "objective": float(min(fs))})
    except BudgetSpent:
        report.budget_spent = True
    for scale in reversed(levels):
        if scale in obj.best:
            return list(obj.best[scale][1])
    return list(base)


def search_cmaes(obj: Objective, space: ParameterSpace, active: Sequence[int], base: Sequence[float],
                 levels: Sequence[float], report: SearchReport, *, seed: int = 1,
                 popsize: int | None = None) -> list[float]:
    """CMA-ES at each level in turn (see the module)."""
    import cma

    current = list(base)
    sigma = CMA_SIGMA0
    for n, scale in enumerate(levels):
        start = obj.renders
        share = LEVEL_SHARE[min(n, len(LEVEL_SHARE) - 1)]
        level_budget = max(1, int(share * (obj.max_renders - start)))
        opts = {"bounds": [0.0, 1.0], "seed": seed + n, "verbose": -9,
                "tolx": CMA_TOLX[min(n, len(CMA_TOLX) - 1)], "tolfun": 1e-6, "tolflatfitness": 4,
                "maxiter": CMA_MAX_ITERATIONS[min(n, len(CMA_MAX_ITERATIONS) - 1)]}
        if popsize:
            opts["popsize"] = popsize
        es = cma.CMAEvolutionStrategy(_normalised(space, active, current).tolist(), sigma, opts)
        stop = {}
        try:
            while not es.stop():
                if obj.renders - start >= level_budget:
                    stop = {"level_budget": level_budget}
                    break
                zs = es.ask()
                fs = obj.evaluate([_values(space, active, current, z) for z in zs], scale)
                es.tell(zs, fs)
            stop = stop or dict(es.stop())
        except BudgetSpent:
            report.budget_spent = True
            stop = {"max_renders": obj.max_renders}
        current = _best(obj, scale, current)
        report.levels.append({"scale": scale, "renders": obj.renders - start, "generations": es.countiter,
                              "objective": obj.best.get(scale, (math.nan,))[0], "sigma": float(es.sigma)})
        report.stops.append({k: str(v) for k, v in stop.items()})
        if report.budget_spent:
            break
        # The next level starts where this one ended, a little wider than it ended.
        sigma = float(min(0.1, max(5 * CMA_TOLX[min(n + 1, len(CMA_TOLX) - 1)], 3.0 * es.sigma)))
    return current


def search_de_powell(obj: Objective, space: ParameterSpace, active: Sequence[int], base: Sequence[float],
                     levels: Sequence[float], report: SearchReport, *, seed: int = 1) -> list[float]:
    """Differential evolution at the coarsest level, then Powell's method at each finer one."""
    from scipy.optimize import differential_evolution, minimize

    current = list(base)
    bounds = [(0.0, 1.0)] * len(active)
    try:
        scale = levels[0]
        start = obj.renders

        def batch(zs: np.ndarray) -> np.ndarray:
            return np.array(obj.evaluate([_values(space, active, current, z) for z in np.atleast_2d(zs.T)], scale))

        res = differential_evolution(batch, bounds, x0=_normalised(space, active, current), seed=seed,
                                     popsize=max(4, 16 // len(active)), maxiter=40, tol=1e-3, polish=False,
                                     vectorized=True, updating="deferred", init="sobol")
        current = _best(obj, scale, current)
        report.levels.append({"scale": scale, "renders": obj.renders - start, "objective": float(res.fun)})
        for n, scale in enumerate(levels[1:], start=1):
            start = obj.renders
            tol = CMA_TOLX[min(n, len(CMA_TOLX) - 1)]
            z0 = _normalised(space, active, current)
            minimize(lambda z: obj.evaluate([_values(space, active, current, z)], scale)[0], z0, method="Powell",
                     bounds=bounds, options={"xtol": tol, "ftol": 1e-6, "maxfev": 60 * len(active)})
            current = _best(obj, scale, current)
            report.levels.append({"scale": scale, "renders": obj.renders - start,
                                  "objective": obj.best.get(scale, (math.nan,))[0]})
    except BudgetSpent:
        report.budget_spent = True
        for scale in reversed(levels):
            if scale in obj.best:
                current = list(obj.best[scale][1])
                break
    return current


def probe(obj: Objective, space: ParameterSpace, nominal: Sequence[float], scale: float = 1.0) -> list[bool]:
    """Which parameters move the objective at all: each at its low and its high bound, the others
    nominal, at the labels' size. One whose renders score exactly as the nominal's at both bounds
    moves no labelled pixel (an object whose shadow is in no label): not identifiable."""
    pts = [list(nominal)]
    for i, p in enumerate(space.params):
        for b in (p.low, p.high):
            v = list(nominal)
            v[i] = b
            pts.append(v)
    fs = obj.evaluate(pts, scale, budget=False)
    f0 = fs[0]
    return [not (fs[1 + 2 * i] == f0 and fs[2 + 2 * i] == f0) for i in range(len(space.params))]


def profile(obj: Objective, space: ParameterSpace, values: Sequence[float], active: Sequence[int],
            scale: float) -> dict[int, float | None]:
    """Each active parameter's uncertainty at ``values`` (see the module); None where not identifiable."""
    obj.evaluate([values], scale, budget=False, keep=True)
    base = obj.rendered(values, scale)
    steps = {i: PROFILE_STEP0 for i in active}
    seen: dict[int, list] = {i: [] for i in active}
    out: dict[int, float | None] = {}
    while steps:
        pts, where = [], []
        for i, h in steps.items():
            p = space.params[i]
            for sign in (-1.0, 1.0):
                v = list(values)
                v[i] = min(p.high, max(p.low, values[i] + sign * h * p.span))
                pts.append(v)
            where.append(i)
        obj.evaluate(pts, scale, budget=False, keep=True)
        grow = {}
        for k, i in enumerate(where):
            p = space.params[i]
            zs = [_significance(obj, base, values, pts[2 * k + j], scale) for j in (0, 1)]
            seen[i].append((steps[i], zs))
            if min(z for z in zs if z is not None) < PROFILE_RISE and steps[i] < 1.0:
                grow[i] = steps[i] * 4.0
                continue
            out[i] = _sigma_from_steps(seen[i], p.span)
        steps = grow
    return out


def _significance(obj: Objective, base: list, values: Sequence[float], point: Sequence[float],
                  scale: float) -> float | None:
    """How clearly the step from ``values`` to ``point`` raises the objective: the rise of each frame's
    mismatch (pixels, weighted as the objective weighs frames) over the chance spread of the pixels the
    step flips (their count's square root). None when the step is clipped to nothing (at a bound)."""
    if list(point) == list(values):
        return None
    other = obj.rendered(point, scale)
    if other is None:
        return 0.0  # not renderable there: no evidence either way
    rise = spread = 0.0
    for (i0, u0, a), (i1, u1, _), m0, m1, w in zip(obj.pairs(values, scale), obj.pairs(point, scale), base, other,
                                                     obj.weights(scale)):
        norm = max(u0 if obj.kind == "iou" else a, 1.0)
        flipped = float(np.sum(w * (m0 != m1)))
        rise += ((u1 - i1) - (u0 - i0)) / norm
        spread += flipped / norm ** 2
    return rise / math.sqrt(spread) if spread > 0 else 0.0


def _sigma_from_steps(seen: list, span: float) -> float | None:
    """The step at which the rise's significance is 1, from the steps tried (significance grows as a
    power of the step: interpolated between the last two on a log scale); None when never significant."""
    pairs = [(h, min(z for z in zs if z is not None)) for h, zs in seen if any(z is not None for z in zs)]
    if not pairs or pairs[-1][1] < 1.0:
        return None
    (h1, z1) = pairs[-1]
    if len(pairs) > 1 and pairs[-2][1] > 0:
        h0, z0 = pairs[-2]
        gamma = max(0.25, math.log(z1 / z0) / math.log(h1 / h0)) if z1 > z0 else 0.5
    else:
        gamma = 0.5
    return h1 * span * (1.0 / z1) ** (1.0 / gamma)
