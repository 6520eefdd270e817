"""The sun's penumbra: how much of the solar disc a cast shadow hides at each pixel.

The sun is a disc of angular radius ``r = asin(R_sun / d)`` (about 0.2666° at
1 AU), with ``d`` the frame's Earth–Sun distance from NREL's SPA
(:func:`pvlib.solarposition.nrel_earthsun_distance`). The disc is taken as
uniformly bright (no limb darkening). Each sample is an exact cast-shadow mask
pass with a parallel sun along one direction of the disc; the binary mask stays
the disc centre's.

The renderer samples the disc adaptively (:func:`coarse_disc_offsets`,
:func:`circle_refinement_offsets`, :func:`disc_fraction`): a first pass on
three circles (:data:`DISC_CIRCLES`: ``N // 3`` points on the rim, ``N // 4``
at 0.85 and ``N // 6`` at 0.5 disc radii) everywhere a shadow can fall; then,
only at the pixels where two neighbouring points of a circle disagree, a few
more between them, which find where the shadow's edge crosses that circle.
Where one edge crosses the disc the hidden fraction is the area the hidden rim
arc and the polyline through the edge's crossings of every circle bound
(:func:`crossing_polygon_fraction`): exact for a straight edge, and a curved
one (the rounded end of a tank's shadow) is followed inside the disc instead
of cut by the chord between its rim crossings. With two edges or more (a pole
across the disc) the hidden rim arcs and their chords bound it, the inner
circles' points choosing how the chords close (:func:`rim_hull_fraction`). A
pixel is 0 only when no first-pass sample is hidden and 255 only when all are,
so the lit set and the umbra stay as exact as the samples.
:func:`disc_samples` is the plain sampling (two thirds over the area, one third
on the rim weighing nothing) kept for comparison (``bench/penumbra_error.py``).

References
----------
.. [1] Vogel, H. (1979). A better way to construct the sunflower head.
   Mathematical Biosciences 44(3-4), 179-189.
.. [2] Reda, I. and Andreas, A. (2004). Solar position algorithm for solar
   radiation applications. Solar Energy 76(5), 577-589.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

SUN_RADIUS_KM = 695_700.0
"""Nominal solar radius (IAU 2015 Resolution B3)."""
ASTRONOMICAL_UNIT_KM = 149_597_870.7
"""IAU 2012 Resolution B2."""
DEFAULT_SAMPLES = 96
"""The first pass's budget a frame (``output.penumbra_samples``): with :data:`DISC_CIRCLES` 32 rim samples and 24
and 16 on two inner circles, then at most 160 more in the penumbra band (``bench/penumbra_error.py`` measures
the error)."""
DISC_CIRCLES = ((1.0, 3, 2), (0.85, 4, 2), (0.5, 6, 3))
"""The circles the disc is sampled on: radius (disc radii), the budget's share (``N // divisor`` points, at
least 4) and how many points are added between two neighbouring points that disagree (``refine``). The rim
bounds the umbra and the lit set; the inner circles find where a curved edge runs inside the disc (the rounded
end of a tank's shadow bulges up to 0.04 of the disc past the chord between its rim crossings); 0.85 leaves
edges beyond it chords of at most 1.05 disc radii, 0.5 splits those through the centre. Chosen on the
tests' tank tip, side and wall against the exact disc integral among one and two inner circles of 8 to 24
points refined 2 to 4 times (docs/design-truth.md)."""
GOLDEN_ANGLE_RAD = math.pi * (3.0 - math.sqrt(5.0))

__all__ = ["solar_disc_radius_deg", "sunflower_disc_offsets", "disc_samples", "disc_sample_directions",
           "disc_directions", "disc_circles", "circle_phase", "coarse_disc_offsets", "circle_points", "circle_refinement_offsets",
           "inner_area_weights", "refined_rim_states", "rim_hull_fraction", "crossing_polygon_fraction",
           "disc_fraction", "penumbra_png_values", "DISC_CIRCLES", "SUN_RADIUS_KM", "DEFAULT_SAMPLES"]


def solar_disc_radius_deg(times_utc) -> np.ndarray:
    """Angular radius of the solar disc seen from the Earth at each time.

    Parameters
    ----------
    times_utc : pandas.DatetimeIndex or array-like of datetimes
        The frames' times (tz-aware UTC, or naive UTC).

    Returns
    -------
    numpy.ndarray
        Angular radius, degrees: ``asin(SUN_RADIUS_KM / d)`` with ``d`` the
        Earth–Sun distance from SPA, in km.

    Examples
    --------
    >>> r = solar_disc_radius_deg(pd.DatetimeIndex(["2024-01-03T00:00Z", "2024-07-05T00:00Z"]))
    >>> [round(float(x), 4) for x in r]   # perihelion, aphelion
    [0.271, 0.2621]
    """
    import pvlib

    idx = pd.DatetimeIndex(times_utc)
    if idx.tz is None:
        idx = idx.tz_localize("UTC")
    d_au = np.asarray(pvlib.solarposition.nrel_earthsun_distance(idx), dtype=float)
    return np.degrees(np.arcsin(SUN_RADIUS_KM / (d_au * ASTRONOMICAL_UNIT_KM)))


def sunflower_disc_offsets(n: int) -> np.ndarray:
    """``n`` points spread evenly over the unit disc (equal area each), shape ``(n, 2)``.

    Point k lies at radius ``sqrt((k + 0.5) / n)`` and angle ``k`` golden angles.

    Examples
    --------
    >>> p = sunflower_disc_offsets(4)
    >>> np.round(np.hypot(p[:, 0], p[:, 1]) ** 2, 6).tolist()
    [0.125, 0.375, 0.625, 0.875]
    """
    if n < 1:
        raise ValueError("n must be at least 1")
    k = np.arange(n, dtype=float)
    rho = np.sqrt((k + 0.5) / n)
    theta = k * GOLDEN_ANGLE_RAD
    return np.stack([rho * np.cos(theta), rho * np.sin(theta)], axis=-1)


def disc_samples(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` sample points on the unit disc and their weights in the hidden fraction.

    ``n // 3`` (at least 4) points lie evenly on the rim with weight 0; the
    others are a sunflower (:func:`sunflower_disc_offsets`) sharing weight 1.

    Returns
    -------
    offsets : numpy.ndarray, shape (n, 2)
    weights : numpy.ndarray, shape (n,)

    Examples
    --------
    >>> off, w = disc_samples(12)
    >>> int((np.hypot(off[:, 0], off[:, 1]) > 1 - 1e-12).sum()), float(w.sum()), float(w[-1])
    (4, 1.0, 0.0)
    """
    rim = max(4, n // 3)
    inner = n - rim
    if inner < 1:
        raise ValueError("n must be at least 5")
    phi = 2 * math.pi * np.arange(rim) / rim
    offsets = np.concatenate([sunflower_disc_offsets(inner), np.stack([np.cos(phi), np.sin(phi)], axis=-1)])
    weights = np.concatenate([np.full(inner, 1.0 / inner), np.zeros(rim)])
    return offsets, weights


def disc_sample_directions(sun_enu: np.ndarray, radius_deg: float, n: int) -> np.ndarray:
    """Unit directions to ``n`` points of the solar disc around the centre ``sun_enu``.

    Parameters
    ----------
    sun_enu : numpy.ndarray, shape (3,)
        Unit vector to the disc centre, east-north-up.
    radius_deg : float
        The disc's angular radius, degrees.
    n : int
        Samples.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Unit vectors at angular distance ``radius · rho_k`` from the centre
        (the points of :func:`disc_samples`), exactly.
    """
    off, _ = disc_samples(n)
    return disc_directions(sun_enu, radius_deg, off)


def disc_directions(sun_enu: np.ndarray, radius_deg: float, offsets: np.ndarray) -> np.ndarray:
    """Unit directions to the points ``offsets`` (shape ``(k, 2)``, unit disc) of the solar disc.

    A point at radius ``rho`` and angle ``phi`` of the unit disc is the direction at angular distance
    ``radius_deg · rho`` from ``sun_enu``, turned ``phi`` from the disc's first axis (horizontal, the
    cross product of up and the sun) towards its second.
    """
    s = np.asarray(sun_enu, dtype=float)
    s = s / np.linalg.norm(s)
    # Any unit vector not parallel to s spans the disc's plane with it.
    helper = np.array([0.0, 0.0, 1.0]) if abs(s[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, s)
    u /= np.linalg.norm(u)
    v = np.cross(s, u)
    off = np.asarray(offsets, dtype=float).reshape(-1, 2)
    ang = math.radians(radius_deg) * np.hypot(off[:, 0], off[:, 1])
    phi = np.arctan2(off[:, 1], off[:, 0])
    d = (np.cos(ang)[:, None] * s + np.sin(ang)[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def disc_circles(n: int) -> list[tuple[float, int, int]]:
    """The first pass's circles for a budget of ``n``: ``(radius, points, refine)`` each, the rim first.

    :data:`DISC_CIRCLES` with ``max(4, n // divisor)`` points each: at ``n = 96`` 32 on the rim, 24 at 0.85
    and 16 at 0.5 disc radii (72 samples, two packed POV-Ray frames).

    Examples
    --------
    >>> disc_circles(96)
    [(1.0, 32, 2), (0.85, 24, 2), (0.5, 16, 3)]
    """
    return [(radius, max(4, n // divisor), refine) for radius, divisor, refine in DISC_CIRCLES]


def circle_phase(refine: int) -> float:
    """Where a circle's point 0 lies, in its first-pass steps from the disc's first (horizontal) axis: a quarter
    of its refined step, so that no edge parallel or square to the horizon is a mirror axis of its points
    (whose crossings would both be off the same way)."""
    return 1.0 / (4 * (refine + 1))


def coarse_disc_offsets(n: int) -> tuple[list[tuple[float, int, int]], np.ndarray]:
    """The first pass of the adaptive sampling for a budget of ``n``: the circles (:func:`disc_circles`) and their
    points, circle after circle, the rim first.

    Returns
    -------
    circles : list of (float, int, int)
        Radius (disc radii), points and refinement of each circle; point ``j`` of a circle of ``m`` points lies at
        angle ``2π (j + circle_phase(refine)) / m``.
    offsets : numpy.ndarray, shape (Σ points, 2)
        The points on the unit disc.

    Examples
    --------
    >>> circles, off = coarse_disc_offsets(96)
    >>> len(off), float(np.hypot(*off[0])), float(np.hypot(*off[-1]))
    (72, 1.0, 0.5)
    """
    circles = disc_circles(n)
    return circles, circle_points(circles)


def circle_points(circles: list[tuple[float, int, int]]) -> np.ndarray:
    """The first-pass points of ``circles`` (:func:`disc_circles`), circle after circle; shape ``(Σ points, 2)``."""
    parts = []
    for radius, m, refine in circles:
        phi = 2 * math.pi * (np.arange(m) + circle_phase(refine)) / m
        parts.append(radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1))
    return np.concatenate(parts)


def circle_refinement_offsets(radius: float, m: int, refine: int, intervals) -> np.ndarray:
    """The points added on a circle of ``m`` first-pass points in its intervals ``intervals`` (interval ``j``
    runs from point ``j`` to ``j + 1``): ``refine`` an interval, evenly between its ends, interval by interval;
    shape ``(len(intervals) · refine, 2)``."""
    j = np.repeat(np.asarray(list(intervals), dtype=float), refine)
    q = np.tile(np.arange(1, refine + 1, dtype=float), len(j) // refine if refine else 0)
    phi = 2 * math.pi * (j + circle_phase(refine) + q / (refine + 1)) / m
    return radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1).reshape(-1, 2)


def inner_area_weights(circles: list[tuple[float, int, int]]) -> np.ndarray:
    """Each inner circle's points' share of the disc, as area samples (the rim's weigh nothing): a circle stands
    for the annulus from half-way to the next circle inwards (or the centre) to half-way to the next outwards
    (or the rim, for the outermost inner circle)."""
    radii = [r for r, _, _ in circles[1:]]
    outer = [1.0] + [(a + b) / 2 for a, b in zip(radii, radii[1:])]
    inner = outer[1:] + [0.0]
    return np.concatenate([np.full(m, (o * o - i * i) / m) for (_, m, _), o, i in zip(circles[1:], outer, inner)])


def refined_rim_states(rim_hidden: np.ndarray, added: dict[int, np.ndarray], refine: int) -> np.ndarray:
    """A circle (the rim or an inner one) at ``refine + 1`` times the first pass's resolution, shape
    ``(P, m · (refine + 1))``.

    Parameters
    ----------
    rim_hidden : numpy.ndarray of bool, shape (P, m)
        The first pass's samples on the circle at ``P`` pixels.
    added : dict
        Interval ``j`` → its ``refine`` added samples at those pixels, shape ``(P, refine)``; read only where
        points ``j`` and ``j + 1`` disagree (elsewhere they may not have been traced).

    Where the ends of an interval agree its added points take their state: an edge is taken to cross the
    circle only between first-pass samples that disagree.
    """
    p, rim = rim_hidden.shape
    fine = np.repeat(rim_hidden, refine + 1, axis=1)
    nxt = np.roll(rim_hidden, -1, axis=1)
    for j, states in added.items():
        differ = rim_hidden[:, j] != nxt[:, j]
        a = j * (refine + 1) + 1
        fine[:, a : a + refine] = np.where(differ[:, None], states, fine[:, a : a + refine])
    return fine


def rim_hull_fraction(rim_hidden: np.ndarray, area_hidden: np.ndarray, area_offsets: np.ndarray,
                      area_weights: np.ndarray, start_rad: float = 0.0) -> np.ndarray:
    """The hidden share of the disc from its rim (shape ``(P, F)``, ``F`` evenly spaced points from the
    angle ``start_rad``) and its area samples (shape ``(P, m)`` at ``area_offsets``, weights
    ``area_weights``), at ``P`` pixels.

    Where the rim changes state the edge is taken to cross it half-way between the two points, and the
    hidden set to be the disc bounded by the hidden arcs and the chords from each to the next: its area
    is ``½ (Σ hidden arcs α + Σ lit arcs sin β)``, exact for a straight edge. The other way to close
    four crossings or more (chords across the hidden arcs: two occluders each cutting a segment) is
    taken where fewer area samples contradict it. A pixel whose rim does not change state gets the area
    samples' weighted share.

    Examples
    --------
    >>> rim = np.array([[True] * 8 + [False] * 8])   # a straight edge through the centre
    >>> float(rim_hull_fraction(rim, np.zeros((1, 1), bool), np.zeros((1, 2)), np.ones(1))[0])
    0.5
    """
    rim_hidden = np.asarray(rim_hidden, dtype=bool)
    area_hidden = np.asarray(area_hidden, dtype=bool)
    p, f = rim_hidden.shape
    out = area_hidden.astype(float) @ np.asarray(area_weights, dtype=float)
    change = rim_hidden != np.roll(rim_hidden, -1, axis=1)
    rows = np.flatnonzero(change.any(axis=1))
    if not len(rows):
        return out
    pix, k = np.nonzero(change[rows])
    _, first, count = np.unique(pix, return_index=True, return_counts=True)
    nxt = np.arange(len(k)) + 1
    last = first + count - 1
    nxt[last] = first
    step = 2 * math.pi / f
    length = ((k[nxt] - k) % f) * step
    hidden = rim_hidden[rows[pix], (k + 1) % f]
    mid = start_rad + (k + 0.5) * step + length / 2
    hull_hidden = 0.5 * np.add.reduceat(np.where(hidden, length, np.sin(length)), first)
    hull_lit = math.pi - 0.5 * np.add.reduceat(np.where(hidden, np.sin(length), length), first)
    # Which area samples each arc's cap (the disc beyond its chord) surely holds, and which it may: the
    # chords are known to about half a rim step, so samples closer to one than that count for neither way.
    xy = np.asarray(area_offsets, dtype=float)
    proj = np.cos(mid)[:, None] * xy[:, 0] + np.sin(mid)[:, None] * xy[:, 1] - np.cos(length / 2)[:, None]
    margin = 2 * math.sin(step / 2)
    inside, maybe = proj > margin, proj >= -margin

    def any_of(cap, arcs):
        return np.add.reduceat((cap & arcs[:, None]).astype(np.int32), first, axis=0) > 0

    seen = area_hidden[rows]
    # Chords closing the lit arcs (one convex occluder): hidden outside every lit cap ...
    hull = (hull_hidden, ~any_of(maybe, ~hidden), any_of(inside, ~hidden))
    # ... or closing the hidden arcs (occluders each cutting a segment): hidden inside a hidden cap.
    caps = (hull_lit, any_of(inside, hidden), ~any_of(maybe, hidden))
    wrong = [((sure_hidden & ~seen) | (sure_lit & seen)).sum(axis=1) for _, sure_hidden, sure_lit in (hull, caps)]
    use_caps = (count >= 4) & (wrong[1] < wrong[0])
    frac = np.where(use_caps, hull_lit, hull_hidden) / math.pi
    # Where three area samples or more contradict the closing (an edge curved within the disc: the rounded
    # end of a thin pole's shadow; an occluder thinner than the rim's spacing), each moves the fraction by
    # its weight. One or two are within the closing's error at a gently curved edge, where following them
    # doubled the worst error (1/16 a sample at N = 96).
    w = np.asarray(area_weights, dtype=float)
    sure_hidden, sure_lit = (np.where(use_caps[:, None], c, h) for h, c in zip(hull[1:], caps[1:]))
    against_hidden, against_lit = ~seen & sure_hidden, seen & sure_lit
    moved = (against_hidden | against_lit).sum(axis=1) >= 3
    frac = np.where(moved, frac + against_lit @ w - against_hidden @ w, frac)
    out[rows] = np.clip(frac, 0.0, 1.0)
    return out


def _crossings(fine: np.ndarray, start_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel of a refined circle (shape ``(P, F)``): how many times its state changes, and the angles
    (radians) half-way between the points where it first turns hidden and where it first turns lit, going
    counter-clockwise."""
    nxt = np.roll(fine, -1, axis=1)
    change = fine != nxt
    step = 2 * math.pi / fine.shape[1]
    into, out_of = np.argmax(change & nxt, axis=1), np.argmax(change & ~nxt, axis=1)
    return change.sum(axis=1), start_rad + (into + 0.5) * step, start_rad + (out_of + 0.5) * step


def crossing_polygon_fraction(fines: list[np.ndarray], radii: list[float],
                              starts_rad: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """The hidden share of the disc where one edge crosses it: the region the hidden rim arc and the polyline
    through the edge's crossings of every circle bound.

    Parameters
    ----------
    fines : list of numpy.ndarray of bool, shape (P, F_c) each
        The refined circles (:func:`refined_rim_states`), the rim first, then inwards.
    radii, starts_rad : list of float
        Each circle's radius (disc radii) and the angle of its point 0 (radians).

    Returns
    -------
    fraction : numpy.ndarray, shape (P,)
    one_edge : numpy.ndarray of bool, shape (P,)
        Where the rim changes state twice and each inner circle twice or, from some circle inwards, never:
        one edge, crossing the circles down to the innermost it reaches; ``fraction`` holds only there.

    Going counter-clockwise the rim turns hidden at A and lit at D; the edge runs back from D to A through
    each circle's crossings, inwards through the points where they turn lit and outwards through those
    where they turn hidden. By Green's theorem the area is ``½ (α + Σ p_k × p_(k+1))``, α the arc from A to D
    and the sum over the polyline: exact for a straight edge, and the chords of a curved one are the circles'
    spacing long, not the rim's.
    """
    p = fines[0].shape[0]
    count, into, out_of = _crossings(fines[0], starts_rad[0])
    one_edge = count == 2
    reached = np.ones(p, dtype=bool)
    turn_lit, turn_hidden = [], []
    for fine, radius, start in zip(fines[1:], radii[1:], starts_rad[1:]):
        c, a_in, a_out = _crossings(fine, start)
        one_edge &= (c == 0) | ((c == 2) & reached)
        reached &= c == 2
        turn_lit.append((reached.copy(), radius * np.cos(a_out), radius * np.sin(a_out)))
        turn_hidden.append((reached.copy(), radius * np.cos(a_in), radius * np.sin(a_in)))
    always = np.ones(p, dtype=bool)
    path = [(always, np.cos(out_of), np.sin(out_of))] + turn_lit + turn_hidden[::-1] + [(always, np.cos(into), np.sin(into))]
    area = 0.5 * ((out_of - into) % (2 * math.pi))
    x, y = path[0][1].copy(), path[0][2].copy()
    for has, px, py in path[1:]:
        area += np.where(has, 0.5 * (x * py - y * px), 0.0)
        x, y = np.where(has, px, x), np.where(has, py, y)
    return np.clip(area / math.pi, 0.0, 1.0), one_edge


def disc_fraction(fines: list[np.ndarray], first_inner: np.ndarray, circles: list[tuple[float, int, int]]) -> np.ndarray:
    """The hidden share of the disc at ``P`` pixels of the penumbra band from its refined circles.

    Parameters
    ----------
    fines : list of numpy.ndarray of bool, shape (P, F_c) each
        The refined circles, as :func:`coarse_disc_offsets` orders them.
    first_inner : numpy.ndarray of bool, shape (P, m)
        The inner circles' first-pass samples, circle after circle.
    circles : list of (float, int, int)
        :func:`disc_circles`.

    Where one edge crosses the disc, :func:`crossing_polygon_fraction`; elsewhere (two edges or more: a pole
    crossing the disc, two occluders) :func:`rim_hull_fraction` of the refined rim with the inner circles'
    first-pass points as area samples (:func:`inner_area_weights`).
    """
    radii = [r for r, _, _ in circles]
    starts = [2 * math.pi * circle_phase(refine) / m for _, m, refine in circles]
    frac, one_edge = crossing_polygon_fraction(fines, radii, starts)
    rest = ~one_edge  # rim_hull_fraction is pixel by pixel: only where the polygon does not hold
    if rest.any():
        inner = circle_points(circles)[circles[0][1]:]
        frac[rest] = rim_hull_fraction(fines[0][rest], first_inner[rest], inner, inner_area_weights(circles),
                                       starts[0])
    return frac


def penumbra_png_values(hidden_fraction: np.ndarray, hidden_samples: np.ndarray, n: int) -> np.ndarray:
    """``255 ×`` the hidden fraction, rounded: 0 fully lit, 255 umbra; uint8.

    Parameters
    ----------
    hidden_fraction : numpy.ndarray
        The weighted share of the disc hidden, in [0, 1].
    hidden_samples : numpy.ndarray
        How many of the ``n`` samples (rim ones included) are hidden.
    n : int
        Samples a frame.

    Only a pixel where no sample is hidden is 0, and only one where every
    sample is hidden is 255, so the PNG's 0 and 255 are the fully lit set and
    the umbra, whatever the rounding.

    Examples
    --------
    >>> penumbra_png_values(np.array([[0.0, 0.001], [0.5, 1.0]]), np.array([[1, 1], [5, 9]]), 10).tolist()
    [[1, 1], [128, 254]]
    """
    f = np.clip(np.asarray(hidden_fraction, dtype=float), 0.0, 1.0)
    k = np.asarray(hidden_samples)
    v = np.rint(255.0 * f)
    v = np.where(k > 0, np.maximum(v, 1), 0)
    v = np.where(k >= n, 255, np.minimum(v, 254))
    return v.astype(np.uint8)
