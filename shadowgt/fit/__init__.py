"""Register the virtual scene to the footage: fit camera, clock and objects to a few labelled frames.

The truth is exact for the model, but the model is not the world: a camera a
degree off, a clock a minute fast, a building taller than its map. Given cast
shadows labelled in a few real frames (:mod:`shadowgt.fit.labels`) and the
request's numbers that may move (:mod:`shadowgt.fit.parameters`), :func:`fit`
searches for the values whose rendered shadows best match the labels
(:mod:`shadowgt.fit.objective`, :mod:`shadowgt.fit.search`) and answers the
fitted request with each value's uncertainty and the frames scored before and
after (:mod:`shadowgt.fit.result`).

Modules, one a part: ``labels`` (masks, COCO, LabelMe, folders), ``parameters``
(paths, bounds, the request at given values), ``render`` (a candidate's masks),
``objective`` (1 − mean IoU, levels, the render budget), ``search`` (CMA-ES or
differential evolution and Powell, the 1-D search, the probe and the profile),
``result`` (:class:`FitResult`, the plot).
"""

from __future__ import annotations

import math
import sys
import time
import types
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from shadowgt import settings as limits
from shadowgt.errors import FitError
from shadowgt.fit.labels import Label, folder_label_specs, load_labels
from shadowgt.fit.objective import Objective
from shadowgt.fit.parameters import CLOCK, ParameterSpace, nominal_clock_offset_s
from shadowgt.fit.render import MaskRenderer
from shadowgt.fit.result import FitResult, four, frame_counts
from shadowgt.fit.search import METHODS, SearchReport, default_levels, probe, profile, search_1d, search_cmaes, search_de_powell
from shadowgt.request import JobRequest

__all__ = ["fit", "FitResult", "Label", "FitError", "METHODS", "renders_reserved"]


class _CallableModule(types.ModuleType):
    """``shadowgt.fit`` is this package and the function alike: ``shadowgt.fit(request, labels, free=...)``."""

    def __call__(self, *args, **kwargs) -> "FitResult":
        return fit(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule

AT_BOUND = 1e-3
"""A fitted value within this fraction of the span of a bound is reported ``at_bound``."""


def renders_reserved(n_free: int) -> int:
    """Renders a fit spends besides its search: the probe (2 a parameter and the nominal), the profile
    (at most 12 a parameter and one), the nominal at the finest level, and the before and after."""
    return 2 * n_free + 1 + 12 * n_free + 1 + 1 + 2


def min_renders(n_free: int) -> int:
    """The fewest ``max_renders`` a fit of ``n_free`` parameters may be given."""
    return renders_reserved(n_free) + max(limits.MIN_FIT_RENDERS, 10 * n_free)


def fit(request: JobRequest | Mapping[str, Any] | str | Path, labels: Sequence[Mapping | Label] | str | Path, *,
        free: Mapping[str, Sequence[float]], holdout: Sequence[int] = (), max_renders: int | None = None,
        method: str = "cmaes", objective: str = "mismatch", levels: Sequence[float] | None = None,
        parallel: int | None = None,
        runner=None, progress: Callable[[dict], None] | None = None, should_stop: Callable[[], bool] | None = None,
        seed: int = 1, scratch_dir: str | Path | None = None, source=None, footage=None) -> FitResult:
    """Fit a request's free parameters to labelled frames.

    Parameters
    ----------
    request : JobRequest, dict, str or pathlib.Path
        The nominal scene, camera and time (see :func:`shadowgt.api.as_request`).
    labels : list of dict or Label, or a folder
        The labelled frames (:func:`shadowgt.fit.labels.label_from_spec`), or a folder of
        them (:func:`shadowgt.fit.labels.folder_label_specs`).
    free : mapping of str to (float, float)
        Each free parameter's path and bounds, in the field's unit
        (:mod:`shadowgt.fit.parameters`), e.g. ``{"camera.rotation_deg.yaw": [-5, 5],
        "time.clock_offset_s": [-600, 600]}``.
    holdout : sequence of int
        Label indices scored but not fitted.
    max_renders : int, optional
        Most candidate renders to spend (default ``SHADOWGT_MAX_FIT_RENDERS``).
    method : {"cmaes", "de-powell"}
        The search for two or more parameters (one is searched exactly).
    objective : {"mismatch", "iou"}
        What a frame costs (:mod:`shadowgt.fit.objective`): its mismatched pixels over its labelled
        shadow, or ``1 − IoU``; the objective is their mean over the fitted labels.
    levels : sequence of float, optional
        Resolution levels, fractions of the labels' size, coarse to fine (default
        :func:`shadowgt.fit.search.default_levels`).
    parallel : int, optional
        Candidates rendered at once (default ``min(8, SHADOWGT_RENDER_PROCESSES)``).
    runner : shadowgt.povray.PovrayRunner, optional
    progress : callable, optional
        Called with ``{"stage", "renders", "max_renders", "best_objective"}`` as the fit goes.
    should_stop : callable, optional
        Returns True to cancel (:class:`~shadowgt.errors.RenderCanceled` is raised).
    seed : int
        The search's random seed (the same inputs and seed give the same fit).
    source : callable, optional
        Resolves a label's ``mask`` text (an asset id) to image bytes or a path.
    footage : shadowgt.footage.FootageInfo, optional
        A footage-timed request's footage: its frames' times, for labels given by ``footage_frame``.

    Returns
    -------
    FitResult

    Raises
    ------
    FitError
        Naming the input at fault (``labels[3].mask``, ``free.<path>``, ``holdout``,
        ``max_renders``); also when no free parameter moves any labelled pixel.
    """
    t0 = time.monotonic()
    from shadowgt.settings import get_settings

    settings = get_settings()
    request, labels, fitted, space, instants, max_renders = _inputs(request, labels, free, holdout, max_renders,
                                                                    method, source, settings.max_fit_renders, footage)
    cam = request.camera
    renderer = MaskRenderer(runner, parallel=parallel or min(8, settings.render_processes), scratch_dir=scratch_dir)
    stage = {"stage": "probe"}

    def on_render(n: int, best: float) -> None:
        if progress is not None:
            progress({**stage, "renders": n, "max_renders": max_renders,
                      "best_objective": None if math.isnan(best) else round(best, 6)})

    obj = Objective(space, labels, instants, fitted, renderer, max_renders=max_renders - renders_reserved(len(space)),
                    should_stop=should_stop, on_render=on_render, kind=objective)
    levels = tuple(levels or default_levels(cam.width_px, cam.height_px))
    values, moves, sigmas, report = _search(obj, space, method, levels, seed, stage, max_renders)
    stage["stage"] = "score"
    everything = list(range(len(labels)))
    before = obj.masks(space.nominal, everything)
    after = obj.masks(values, everything)
    on_render(obj.renders, obj.best.get(levels[-1], (math.nan,))[0])
    return _result(space, labels, fitted, instants, values, moves, sigmas, before, after, obj, report, levels,
                   time.monotonic() - t0)


def _inputs(request, labels, free, holdout, max_renders, method, source, limit: int, footage=None) -> tuple:
    """Every input checked before a render: (request, labels, fitted indices, space, instants, max_renders)."""
    from shadowgt.api import as_request

    request = as_request(request)
    if method not in METHODS:
        raise FitError(("method",), f"must be one of {', '.join(METHODS)}")
    cam = request.camera
    if isinstance(labels, (str, Path)):
        labels, source = folder_label_specs(labels)
    labels = load_labels(labels, cam.width_px, cam.height_px, source=source)
    fitted = fitted_indices(labels, holdout)
    space = ParameterSpace(request, free, context=_context(request))
    instants = label_instants(request, labels, footage)
    check_daylight(request, labels, instants)
    return request, labels, fitted, space, instants, check_max_renders(max_renders, len(space), limit)


def _search(obj: Objective, space: ParameterSpace, method: str, levels: tuple, seed: int, stage: dict,
            max_renders: int) -> tuple:
    """The probe, the search and the profile: (values, which parameters move, uncertainties, report)."""
    moves = probe(obj, space, space.nominal)
    active = [i for i, m in enumerate(moves) if m]
    if not active:
        raise FitError(("free",), "no free parameter moves a rendered shadow across any scored labelled pixel "
                                  "within its bounds: free parameters of objects whose shadows the labels show")
    report = SearchReport(method="exact-1d" if len(active) == 1 else method)
    stage["stage"] = "search"
    obj.max_renders = max_renders - renders_reserved(len(space)) + obj.renders
    if len(active) == 1:
        values = search_1d(obj, space, active[0], space.nominal, levels, report)
    elif method == "cmaes":
        values = search_cmaes(obj, space, active, space.nominal, levels, report, seed=seed)
    else:
        values = search_de_powell(obj, space, active, space.nominal, levels, report, seed=seed)
    stage["stage"] = "profile"
    sigmas = profile(obj, space, values, active, levels[-1])
    values = list(obj.best[levels[-1]][1]) if levels[-1] in obj.best else values
    return values, moves, sigmas, report


def _context(request: JobRequest) -> dict:
    """The validation context a candidate needs: meshes loaded from files keep their geometry."""
    from shadowgt.request import ASSET_ID, Mesh

    files = {o.asset: o.attached_geometry for o in request.scene.objects
             if isinstance(o, Mesh) and not ASSET_ID.fullmatch(o.asset) and o.attached_geometry is not None}
    return {"mesh_loader": lambda path: files[path]} if files else {}


def fitted_indices(labels: list[Label], holdout: Sequence[int]) -> list[int]:
    """The labels fitted (all but ``holdout``); FitError naming ``holdout`` or ``labels``."""
    held = set()
    for j, k in enumerate(holdout):
        if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k < len(labels):
            raise FitError(("holdout", j), f"must be a label's index, from 0 to {len(labels) - 1}")
        held.add(k)
    fitted = [k for k in range(len(labels)) if k not in held]
    if not fitted:
        raise FitError(("holdout",), "holds every label: at least one label must be fitted")
    if not any(labels[k].shadow_pixels for k in fitted):
        raise FitError(("labels",), "no fitted label shows any cast shadow (outside its ignore mask): label the "
                                    "shadows in the frames to fit, or hold out fewer")
    return fitted


def label_instants(request: JobRequest, labels: list[Label], footage=None) -> pd.DatetimeIndex:
    """Each label's instant on the camera's clock (before any clock offset), UTC.

    A ``time`` without an offset is local in ``location.timezone``. A ``footage_frame`` of a
    footage-timed request is that frame of its footage (``footage``: its
    :class:`~shadowgt.footage.FootageInfo`), at the footage's own clock; of a range or a list of
    instants, that frame of the request's frame table, less the request's own clock offset.
    """
    from shadowgt.request.time import localize

    zone = request.location.zone
    clock = None
    out = []
    for k, lab in enumerate(labels):
        loc = ("labels", k, "time" if lab.time is not None else "footage_frame")
        if lab.time is not None:
            try:
                out.append(pd.Timestamp(localize(lab.time, zone)).tz_convert("UTC"))
            except ValueError as e:
                raise FitError(loc, str(e)) from None
            continue
        if clock is None:
            clock, what = _frame_clock(request, footage, loc)
        if not lab.footage_frame < len(clock):
            raise FitError(loc, f"{what} {len(clock)} frames (0 to {len(clock) - 1}); this label names frame "
                                f"{lab.footage_frame}")
        out.append(pd.Timestamp(int(clock[lab.footage_frame]), unit="ns", tz="UTC"))
    return pd.DatetimeIndex(out)


def _frame_clock(request: JobRequest, footage, loc: tuple):
    """Every frame's camera-clock instant (int64 ns) that a ``footage_frame`` indexes, and what it counts."""
    from shadowgt.request import TimeFootage

    if isinstance(request.time, TimeFootage):
        if footage is None:
            raise FitError(loc, "a footage-timed request's frames are its footage's: give its times (the fit's "
                                "footage), or label the frame by its time")
        return np.asarray(footage.time_utc_ns, dtype=np.int64), "the footage has"
    from shadowgt.plan import plan_frames, plan_times

    offset_ns = round(nominal_clock_offset_s(request) * 1e9)
    # The instants alone unless night frames are dropped (which takes the sun at every one).
    times = plan_frames(request).times_utc if request.time.skip_night else plan_times(request.location, request.time)[0]
    return times.asi8 - offset_ns, "the request plans"


def check_daylight(request: JobRequest, labels: list[Label], instants: pd.DatetimeIndex) -> None:
    """Each label's sun must be above the horizon (the request's own clock offset applied)."""
    from shadowgt.plan import plan_at_times

    plan = plan_at_times(request.location, instants + pd.Timedelta(seconds=nominal_clock_offset_s(request)))
    for k, el in enumerate(plan.sun_apparent_elevation_deg):
        if not el > 0.0:
            field = "time" if labels[k].time is not None else "footage_frame"
            raise FitError(("labels", k, field), f"the sun is below the horizon then ({el:.1f}° at "
                                                 f"{plan.times_local[k].isoformat()}, at the request's place): a label "
                                                 "is a daylight frame (check its date, time zone and offset)")


def check_max_renders(max_renders: int | None, n_free: int, limit: int) -> int:
    """``max_renders`` checked against what a fit needs and the service's limit; FitError naming it."""
    if max_renders is None:
        max_renders = limit
    if not isinstance(max_renders, int) or isinstance(max_renders, bool):
        raise FitError(("max_renders",), "must be an integer")
    if max_renders > limit:
        raise FitError(("max_renders",), f"is {max_renders}; a fit may spend at most {limit} renders "
                                         "(max_fit_renders, SHADOWGT_MAX_FIT_RENDERS)")
    need = min_renders(n_free)
    if max_renders < need:
        raise FitError(("max_renders",), f"is {max_renders}; a fit of {n_free} free parameter(s) needs at least "
                                         f"{need} renders")
    return max_renders


def _result(space, labels, fitted, instants, values, moves, sigmas, before, after, obj, report, levels,
            elapsed_s) -> FitResult:
    warnings = []
    params = []
    for i, p in enumerate(space.params):
        v = float(values[i])
        at_bound = bool(moves[i] and min(v - p.low, p.high - v) <= AT_BOUND * p.span)
        sigma = sigmas.get(i)
        ident = bool(moves[i] and sigma is not None)
        params.append({"name": p.name, "nominal": p.nominal, "fitted": v, "uncertainty": sigma, "low": p.low,
                       "high": p.high, "at_bound": at_bound, "identifiable": ident})
        if not moves[i]:
            warnings.append({"loc": ["free", p.name], "msg": "not identifiable: no value within its bounds moves a "
                             "rendered shadow across any scored labelled pixel (kept at its nominal value)"})
        elif sigma is None:
            warnings.append({"loc": ["free", p.name], "msg": "not identifiable: the objective is flat around the "
                             "fitted value (the labels hardly constrain it; no uncertainty is given)"})
        if at_bound:
            warnings.append({"loc": ["free", p.name], "msg": f"the fit ended at a bound ({v:g} in [{p.low:g}, "
                             f"{p.high:g}]): widen the bounds if the true value may lie beyond"})
    if report.budget_spent:
        warnings.append({"loc": ["max_renders"], "msg": "the search stopped on the render budget: the fit may not "
                         "have converged (give more max_renders)"})
    offset = space.clock_offset_s(values)
    frames, sums = [], {}
    for k, lab in enumerate(labels):
        cb, ca = frame_counts(lab, before[k]), frame_counts(lab, after[k])
        held = k not in fitted
        part = "holdout" if held else "fitted"
        b0, a0 = sums.get(part, (None, None))
        sums[part] = (cb if b0 is None else b0 + cb, ca if a0 is None else a0 + ca)
        t = instants[k] + pd.Timedelta(seconds=offset)
        frames.append({"label": k, "name": lab.name, "holdout": held,
                       "time_utc": t.isoformat().replace("+00:00", "Z"), "before": four(cb), "after": four(ca)})
    overall = {part: ({"before": four(sums[part][0]), "after": four(sums[part][1])} if part in sums else None)
               for part in ("fitted", "holdout")}
    final = levels[-1]
    objective = {"before": obj.evaluate([space.nominal], final, budget=False)[0],
                 "after": obj.evaluate([values], final, budget=False)[0], "scale": final}
    search = {"method": report.method, "objective": obj.kind, "levels": list(levels), "per_level": report.levels, "stops": report.stops,
              "failed_renders": obj.failures}
    return FitResult(request=space.fitted_request(values), parameters=params, frames=frames, overall=overall,
                     warnings=warnings, renders=obj.renders, elapsed_s=elapsed_s, search=search, objective=objective,
                     masks_before=before, masks_after=after)
