"""Lens distortion (OpenCV's model) and resampling pinhole renders into distorted frames.

POV-Ray renders a pinhole. For ``output.distortion: "apply"`` every frame is
rendered undistorted, on a canvas padded so the distorted frame's edges have
data, and then resampled: for each distorted output pixel centre
``(i + ½, j + ½)`` the undistorted position is found by inverting OpenCV's
model (:func:`undistort_normalized`), and

* masks take the undistorted sample whose centre is nearest (no blending, so a
  mask stays 0/255 and an edge moves by at most half a sample spacing, in no
  preferred direction: no systematic shift). The pipeline renders the canvas
  supersampled (``shadowgt.pipeline.CANVAS_SUPERSAMPLE`` = 2), so that is a
  quarter of a pixel;
* images are sampled bilinearly in linear light (before sRGB encoding), from
  the same supersampled canvas.

Both methods take canvases sampled any whole number of times a pixel; the
supersampling is read from the canvas's shape.

Output pixels with no undistorted position (beyond the fold of a strongly
distorting model, or beyond the padding cap) are 0 in masks and black in images.

The model, on normalised coordinates ``x = (u − cx)/fx``, ``y = (v − cy)/fy``::

    r² = x² + y²,  R = 1 + k1 r² + k2 r⁴ + k3 r⁶
    x_d = x R + 2 p1 x y + p2 (r² + 2 x²)
    y_d = y R + p1 (r² + 2 y²) + 2 p2 x y

The warp depends only on the camera, so a job computes it once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shadowgt.request import Distortion
from shadowgt.camera import CameraFrame

MAX_PAD_FRACTION = 0.5
"""The undistorted canvas grows by at most this fraction of the image side on each side."""
PAD_MARGIN_PX = 2
"""Extra undistorted pixels beyond the furthest one needed (bilinear neighbours, rounding)."""
_R_SCAN_MAX = 20.0
"""Normalised radius up to which the radial map is scanned for its fold (≈ 87° off axis)."""
_NEWTON_STEPS = 12
_RESIDUAL_TOL = 1e-9
_ROW_CHUNK = 256


def _coeffs(d: Distortion | tuple | list) -> tuple[float, float, float, float, float]:
    if isinstance(d, Distortion):
        return d.k1, d.k2, d.p1, d.p2, d.k3
    k1, k2, p1, p2, k3 = (float(c) for c in d)
    return k1, k2, p1, p2, k3


def distort_normalized(x: np.ndarray, y: np.ndarray, distortion) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's forward model: undistorted normalised ``(x, y)`` → distorted ``(x_d, y_d)``."""
    k1, k2, p1, p2, k3 = _coeffs(distortion)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def radial_fold(distortion) -> float:
    """The normalised radius where the radial map ``ρ(r) = r (1 + k1 r² + k2 r⁴ + k3 r⁶)``
    stops increasing (``inf`` when it increases up to ``_R_SCAN_MAX``).

    Beyond it the model folds back: distorted points there have more than one
    (or no) undistorted pre-image, so only ``r`` below the fold is used.
    """
    k1, k2, _, _, k3 = _coeffs(distortion)
    r = np.linspace(0.0, _R_SCAN_MAX, 200_001)
    r2 = r * r
    # dρ/dr = 1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶
    slope = 1.0 + r2 * (3.0 * k1 + r2 * (5.0 * k2 + r2 * 7.0 * k3))
    bad = np.nonzero(slope <= 0.0)[0]
    return float(r[bad[0] - 1]) if len(bad) else math.inf


def undistort_normalized(xd: np.ndarray, yd: np.ndarray, distortion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Invert OpenCV's model: distorted normalised ``(x_d, y_d)`` → undistorted ``(x, y)`` and ``ok``.

    The radial part is inverted by bisection on the increasing branch of
    ``ρ(r)`` (below :func:`radial_fold`), which gives a start on the right
    branch; Newton's method on the full model (tangential terms included)
    then converges to ``_RESIDUAL_TOL``. ``ok`` is False where no pre-image
    exists below the fold or Newton did not converge.
    """
    k1, k2, p1, p2, k3 = _coeffs(distortion)
    xd = np.asarray(xd, dtype=float)
    yd = np.asarray(yd, dtype=float)
    rd = np.hypot(xd, yd)
    fold = radial_fold(distortion)
    r_hi = min(fold, _R_SCAN_MAX)

    def rho(r):
        r2 = r * r
        return r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))

    reachable = rd <= rho(r_hi)
    lo = np.zeros_like(rd)
    hi = np.full_like(rd, r_hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = rho(mid) < rd
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    r0 = 0.5 * (lo + hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(rd > 0, r0 / rd, 1.0)
    x = xd * scale
    y = yd * scale
    for _ in range(_NEWTON_STEPS):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dr = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3)
        fx_ = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xd
        fy_ = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - yd
        a = radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x
        b = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y
        d = radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x
        det = a * d - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            sx = (d * fx_ - b * fy_) / det
            sy = (a * fy_ - b * fx_) / det
        good = np.isfinite(sx) & np.isfinite(sy)
        x = np.where(good, x - sx, x)
        y = np.where(good, y - sy, y)
    ex, ey = distort_normalized(x, y, (k1, k2, p1, p2, k3))
    residual = np.hypot(ex - xd, ey - yd)
    ok = reachable & np.isfinite(x) & np.isfinite(y) & (residual <= _RESIDUAL_TOL * (1.0 + rd))
    ok &= np.hypot(x, y) <= r_hi * (1.0 + 1e-9)
    return x, y, ok


def undistorted_pixel_positions(frame: CameraFrame, distortion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every pixel centre of the distorted frame, the pinhole (undistorted) pixel
    position ``(u, v)`` of the same ray, shape ``(H, W)`` each, and ``ok``."""
    w, h = frame.width_px, frame.height_px
    us = np.empty((h, w))
    vs = np.empty((h, w))
    oks = np.empty((h, w), bool)
    cols = np.arange(w) + 0.5
    for r0 in range(0, h, _ROW_CHUNK):
        rows = np.arange(r0, min(h, r0 + _ROW_CHUNK)) + 0.5
        xd = np.broadcast_to((cols[None, :] - frame.cx) / frame.fx, (len(rows), w))
        yd = np.broadcast_to((rows[:, None] - frame.cy) / frame.fy, (len(rows), w))
        x, y, ok = undistort_normalized(xd, yd, distortion)
        us[r0 : r0 + len(rows)] = frame.cx + frame.fx * x
        vs[r0 : r0 + len(rows)] = frame.cy + frame.fy * y
        oks[r0 : r0 + len(rows)] = ok
    return us, vs, oks


@dataclass(frozen=True)
class DistortionWarp:
    """Resamples renders of ``render_camera`` (an undistorted, padded pinhole) into the distorted frame."""

    render_camera: CameraFrame
    width_px: int
    height_px: int
    valid: np.ndarray
    """(H, W) bool: output pixels with an undistorted position on the canvas."""
    u: np.ndarray
    v: np.ndarray
    """(H, W) float64: each output pixel centre's undistorted position on the canvas (continuous pixels)."""
    i0: np.ndarray
    j0: np.ndarray
    """(H, W) int32: top-left canvas pixel of the bilinear neighbourhood."""
    wx: np.ndarray
    wy: np.ndarray
    """(H, W) float32: bilinear weights of the right and lower neighbours."""
    _nearest: dict = field(default_factory=dict, repr=False, compare=False)

    def nearest(self, scale: int = 1) -> np.ndarray:
        """(H, W) flat index, into a canvas sampled ``scale`` times finer, of the sample nearest to
        each output pixel's undistorted position (0 where not valid)."""
        idx = self._nearest.get(scale)
        if idx is None:
            wr, hr = self.render_camera.width_px * scale, self.render_camera.height_px * scale
            # The nearest sample centre (k + ½)/scale to a position p is sample floor(p · scale).
            ni = np.clip(np.floor(self.u * scale), 0, wr - 1).astype(np.int64)
            nj = np.clip(np.floor(self.v * scale), 0, hr - 1).astype(np.int64)
            idx = nj * wr + ni
            idx = idx.astype(np.int32) if wr * hr < 2**31 else idx
            self._nearest[scale] = idx
        return idx

    def mask(self, canvas: np.ndarray) -> np.ndarray:
        """A canvas mask ``(s·H_r, s·W_r)`` (any integer supersampling s) → the distorted frame's ``(H, W)``,
        nearest neighbour."""
        canvas = np.asarray(canvas)
        scale = canvas.shape[0] // self.render_camera.height_px
        if scale < 1 or canvas.shape[:2] != (self.render_camera.height_px * scale, self.render_camera.width_px * scale):
            raise ValueError(f"canvas of shape {canvas.shape[:2]} is not a multiple of the warp's canvas")
        out = canvas.reshape(-1)[self.nearest(scale)]
        return np.where(self.valid, out, np.zeros((), dtype=out.dtype))

    def image(self, canvas: np.ndarray) -> np.ndarray:
        """A canvas image ``(s·H_r, s·W_r, C)`` (linear light, any integer supersampling s) →
        ``(H, W, C)``, bilinear; black where not valid."""
        img = np.asarray(canvas)
        hr, wr = img.shape[:2]
        scale = hr // self.render_camera.height_px
        if scale < 1 or (hr, wr) != (self.render_camera.height_px * scale, self.render_camera.width_px * scale):
            raise ValueError(f"canvas of shape {img.shape[:2]} is not a multiple of the warp's canvas")
        if scale == 1:
            i0, j0, wx, wy = self.i0, self.j0, self.wx, self.wy
        else:
            bx = np.clip(self.u * scale - 0.5, 0.0, wr - 1.0)
            by = np.clip(self.v * scale - 0.5, 0.0, hr - 1.0)
            i0, j0 = np.floor(bx).astype(np.int32), np.floor(by).astype(np.int32)
            wx, wy = (bx - i0).astype(np.float32), (by - j0).astype(np.float32)
        i1 = np.minimum(i0 + 1, wr - 1)
        j1 = np.minimum(j0 + 1, hr - 1)
        wx = wx[..., None]
        wy = wy[..., None]
        top = img[j0, i0] * (1.0 - wx) + img[j0, i1] * wx
        bottom = img[j1, i0] * (1.0 - wx) + img[j1, i1] * wx
        out = top * (1.0 - wy) + bottom * wy
        return np.where(self.valid[..., None], out, 0.0).astype(img.dtype, copy=False)


def build_warp(frame: CameraFrame, distortion, *, max_pad_fraction: float = MAX_PAD_FRACTION) -> DistortionWarp:
    """The undistorted canvas and the per-pixel lookups that turn its renders into ``frame``'s distorted ones."""
    w, h = frame.width_px, frame.height_px
    u, v, ok = undistorted_pixel_positions(frame, distortion)
    cap_x = int(math.ceil(max_pad_fraction * w))
    cap_y = int(math.ceil(max_pad_fraction * h))
    if ok.any():
        umin, umax = float(u[ok].min()), float(u[ok].max())
        vmin, vmax = float(v[ok].min()), float(v[ok].max())
    else:
        umin, umax, vmin, vmax = 0.0, float(w), 0.0, float(h)

    def pad(need: float, cap: int) -> int:
        return 0 if need <= 0 else min(cap, int(math.ceil(need)) + PAD_MARGIN_PX)

    left, right = pad(-umin, cap_x), pad(umax - w, cap_x)
    top, bottom = pad(-vmin, cap_y), pad(vmax - h, cap_y)
    wr, hr = w + left + right, h + top + bottom
    canvas = frame.padded(left, top, wr, hr)
    ur = u + left
    vr = v + top
    valid = ok & (ur >= 0) & (ur < wr) & (vr >= 0) & (vr < hr)
    ur = np.where(valid, ur, 0.5)
    vr = np.where(valid, vr, 0.5)
    # Bilinear between the four pixel centres around the position; clamped at the canvas edge.
    bx = np.clip(ur - 0.5, 0.0, wr - 1.0)
    by = np.clip(vr - 0.5, 0.0, hr - 1.0)
    i0 = np.floor(bx).astype(np.int32)
    j0 = np.floor(by).astype(np.int32)
    return DistortionWarp(
        render_camera=canvas,
        width_px=w,
        height_px=h,
        valid=valid,
        u=ur,
        v=vr,
        i0=i0,
        j0=j0,
        wx=(bx - i0).astype(np.float32),
        wy=(by - j0).astype(np.float32),
    )
