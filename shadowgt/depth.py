"""Where each pixel's camera ray meets the scene: the depth pass, decoded into points.

The depth pass (:attr:`shadowgt.scene.Pass.depth`) is unlit: every surface is
painted with the distance ``t`` from the camera to the point seen, POV-Ray
units, spread over three 16-bit channels by POV-Ray's ``onion`` pattern centred
on the camera: red ``t / T0``, green and blue the fractional parts of ``t / T1``
and ``t / T2`` (``T = DEPTH_PERIODS``, each 4096 times the next). Red gives ``t``
to 16 units; green tells which turn of its period that is and gives ``t`` to
0.004; blue the same again, to about 1e-6 units (1e-8 of the normalised scene).
The point seen is then ``camera + t · ray`` with the pixel's own ray, the one
POV-Ray traced (pixel centres, :meth:`shadowgt.camera.CameraFrame.povray_vectors`).

The camera and the scene do not move, so one depth pass serves a whole sequence.
"""

from __future__ import annotations

import numpy as np

from shadowgt.scene import DEPTH_PERIODS, PreparedScene

__all__ = ["distances", "pixel_rays", "seen_points_enu", "seen_points_pov"]


def distances(raw: np.ndarray) -> np.ndarray:
    """The distance from the camera to the surface seen at each pixel, POV-Ray units (NaN: nothing seen).

    Parameters
    ----------
    raw : numpy.ndarray, shape (H, W, 3)
        The depth pass as POV-Ray wrote it, 16-bit values (integers 0 … 65535).

    Examples
    --------
    >>> t = 123.456789
    >>> v = [(t / p) % 1.0 for p in DEPTH_PERIODS]
    >>> raw = np.rint(np.array(v) * 65535).reshape(1, 1, 3)
    >>> abs(float(distances(raw)[0, 0]) - t) < 2e-6
    True
    """
    v = np.asarray(raw, dtype=np.float64) / 65535.0
    t = v[..., 0] * DEPTH_PERIODS[0]
    for c in (1, 2):
        period = DEPTH_PERIODS[c]
        # The coarser estimate picks the turn; this channel gives the place within it.
        turns = np.rint(t / period - v[..., c])
        t = (turns + v[..., c]) * period
    return np.where(np.all(raw == 0, axis=-1), np.nan, t)


def pixel_rays(scene: PreparedScene, width_px: int, height_px: int) -> tuple[np.ndarray, np.ndarray]:
    """The camera's position and each pixel's unit ray, POV-Ray axes: ``(3,)`` and ``(H, W, 3)``.

    POV-Ray shoots ``direction + s·right + t·up`` through pixel ``(r, c)`` with
    ``s = (c + ½)/W − ½`` and ``t = ½ − (r + ½)/H``, normalised.
    """
    c = scene.camera_slots
    origin = np.array([c["cam_x"], c["cam_y"], c["cam_z"]], dtype=float)
    d = np.array([c["dir_x"], c["dir_y"], c["dir_z"]], dtype=float)
    right = np.array([c["right_x"], c["right_y"], c["right_z"]], dtype=float)
    up = np.array([c["up_x"], c["up_y"], c["up_z"]], dtype=float)
    s = (np.arange(width_px) + 0.5) / width_px - 0.5
    t = 0.5 - (np.arange(height_px) + 0.5) / height_px
    rays = d + s[None, :, None] * right + t[:, None, None] * up
    return origin, rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def seen_points_pov(scene: PreparedScene, raw: np.ndarray) -> np.ndarray:
    """The point each pixel sees, POV-Ray axes and units, shape ``(H, W, 3)``; NaN where it sees nothing."""
    h, w = raw.shape[:2]
    origin, rays = pixel_rays(scene, w, h)
    return origin + distances(raw)[..., None] * rays


def seen_points_enu(scene: PreparedScene, raw: np.ndarray) -> np.ndarray:
    """The ENU point (metres) each pixel sees, shape ``(H, W, 3)``; NaN where it sees nothing."""
    pov = seen_points_pov(scene, raw)
    tf = scene.transform
    return pov[..., [0, 2, 1]] / tf.scale + tf.offset
