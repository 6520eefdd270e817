"""The pinhole camera: orientation, field of view, pixel rays, the POV-Ray camera.

Conventions (CONTRACT.md): square pixels, row 0 at the top, pixel column ``i``
sampled at ``i + 0.5``; the image top points along ``up_m`` (default Up), or
north when the view is parallel to it (a camera looking straight down or up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.models import Camera

UP_ENU = np.array([0.0, 0.0, 1.0])
NORTH_ENU = np.array([0.0, 1.0, 0.0])
_PARALLEL_SIN = 1e-9
"""Below this sine of the angle between view and up they count as parallel."""


@dataclass(frozen=True)
class CameraFrame:
    """A camera's orthonormal basis in ENU and its image-plane extents.

    ``forward``, ``right`` and ``up`` have shape ``(3,)``; a pixel ray is
    ``forward + (x - 0.5) * half_width * 2 * right + (0.5 - y) * half_height * 2 * up``
    for image fractions ``x, y`` in [0, 1].
    """

    position: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    up: np.ndarray
    tan_half_hfov: float
    width_px: int
    height_px: int

    @property
    def tan_half_vfov(self) -> float:
        return self.tan_half_hfov * self.height_px / self.width_px

    def pixel_rays(self) -> np.ndarray:
        """Unnormalised ray directions through every pixel centre, shape ``(H, W, 3)``."""
        xs = (np.arange(self.width_px) + 0.5) / self.width_px * 2.0 - 1.0
        ys = 1.0 - (np.arange(self.height_px) + 0.5) / self.height_px * 2.0
        return (
            self.forward[None, None, :]
            + xs[None, :, None] * self.tan_half_hfov * self.right[None, None, :]
            + ys[:, None, None] * self.tan_half_vfov * self.up[None, None, :]
        )

    def project(self, points_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates (column, row, depth) of points, shape ``(..., 3)`` in.

        Columns and rows are continuous (a pixel centre at ``i + 0.5``); depth
        is the distance along ``forward`` and is ≤ 0 behind the camera.
        """
        d = np.asarray(points_enu, dtype=float) - self.position
        depth = d @ self.forward
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (d @ self.right) / (depth * self.tan_half_hfov)
            v = (d @ self.up) / (depth * self.tan_half_vfov)
        col = (u + 1.0) * 0.5 * self.width_px
        row = (1.0 - v) * 0.5 * self.height_px
        return col, row, depth


def camera_frame(camera: Camera) -> CameraFrame:
    """Orient ``camera``: forward to the target, right = forward × up, up = right × forward."""
    position = np.asarray(camera.position_m, dtype=float)
    forward = np.asarray(camera.look_at_m, dtype=float) - position
    forward /= np.linalg.norm(forward)
    up_hint = UP_ENU if camera.up_m is None else np.asarray(camera.up_m, dtype=float) / np.linalg.norm(camera.up_m)
    right = np.cross(forward, up_hint)
    if np.linalg.norm(right) < _PARALLEL_SIN:
        # Looking along up (e.g. straight down): the image top points north.
        right = np.cross(forward, NORTH_ENU)
        if np.linalg.norm(right) < _PARALLEL_SIN:
            # Looking along north with up = north: fall back to Up.
            right = np.cross(forward, UP_ENU)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return CameraFrame(
        position=position,
        forward=forward,
        right=right,
        up=up,
        tan_half_hfov=math.tan(math.radians(camera.horizontal_fov_deg) / 2.0),
        width_px=camera.width_px,
        height_px=camera.height_px,
    )
