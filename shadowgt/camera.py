"""The pinhole camera: orientation, intrinsics, pixel rays, projection.

Conventions (CONTRACT.md): row 0 at the top, pixel column ``i`` sampled at
``i + 0.5`` (continuous pixel coordinates: the image spans ``[0, W] × [0, H]``).
The camera's intrinsics are ``fx, fy, cx, cy`` in pixels; with ``hfov_deg`` (or
sensor and focal length) they are ``fx = fy = (W/2) / tan(hfov/2)`` and the
principal point is the image centre, the contract's square-pixel pinhole.

A point at camera coordinates ``(X, Y, Z)`` (right, up, forward) lands at
``u = cx + fx X / Z``, ``v = cy − fy Y / Z``; the ray through ``(u, v)`` is
``forward + ((u − cx)/fx) right − ((v − cy)/fy) up``. Lens distortion is not
part of this pinhole: ``shadowgt.distortion`` resamples pinhole renders.

Orientation: ``look_at_m`` with ``up_m`` (the image top points along ``up_m``,
default Up, or north when the view is parallel to it), or ``rotation_deg``
(yaw clockwise from north, pitch above the horizontal, roll clockwise seen from
behind), or ``rotation_matrix`` (OpenCV's world → camera R, rows right, down,
forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from shadowgt.request import Camera

UP_ENU = np.array([0.0, 0.0, 1.0])
NORTH_ENU = np.array([0.0, 1.0, 0.0])
_PARALLEL_SIN = 1e-9
"""Below this sine of the angle between view and up they count as parallel."""


@dataclass(frozen=True)
class CameraFrame:
    """A camera's orthonormal basis in ENU and its pinhole intrinsics.

    ``forward``, ``right`` and ``up`` are unit vectors, shape ``(3,)``; ``fx``,
    ``fy``, ``cx``, ``cy`` are in pixels with pixel centres at ``i + 0.5``.
    """

    position: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    up: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    width_px: int
    height_px: int

    @property
    def tan_half_hfov(self) -> float:
        """``(W/2) / fx``: the tangent of half the field of view of a centred camera."""
        return self.width_px / 2.0 / self.fx

    @property
    def tan_half_vfov(self) -> float:
        return self.height_px / 2.0 / self.fy

    def rays_at(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unnormalised ray directions through continuous pixel positions ``(u, v)``, shape ``u.shape + (3,)``."""
        x = (np.asarray(u, dtype=float) - self.cx) / self.fx
        y = (np.asarray(v, dtype=float) - self.cy) / self.fy
        return self.forward + x[..., None] * self.right - y[..., None] * self.up

    def pixel_rays(self) -> np.ndarray:
        """Unnormalised ray directions through every pixel centre, shape ``(H, W, 3)``."""
        u = np.arange(self.width_px) + 0.5
        v = np.arange(self.height_px) + 0.5
        return self.rays_at(u[None, :], v[:, None])

    def project(self, points_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates (column, row, depth) of points, shape ``(..., 3)`` in.

        Columns and rows are continuous (a pixel centre at ``i + 0.5``); depth
        is the distance along ``forward`` and is ≤ 0 behind the camera.
        """
        d = np.asarray(points_enu, dtype=float) - self.position
        depth = d @ self.forward
        with np.errstate(divide="ignore", invalid="ignore"):
            col = self.cx + self.fx * (d @ self.right) / depth
            row = self.cy - self.fy * (d @ self.up) / depth
        return col, row, depth

    def padded(self, left_px: int, top_px: int, width_px: int, height_px: int) -> "CameraFrame":
        """The same pinhole seeing a larger (or shifted) image: pixel ``(i, j)`` here is
        ``(i − left_px, j − top_px)`` of this camera."""
        return replace(self, cx=self.cx + left_px, cy=self.cy + top_px, width_px=int(width_px), height_px=int(height_px))

    def povray_vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ENU ``direction``, ``right`` and ``up`` for POV-Ray's perspective camera.

        POV-Ray shoots ``direction + s·right + t·up`` for screen fractions
        ``s, t`` in ``[−½, ½]``, ``s`` growing to the right and ``t`` upwards;
        pixel column ``i`` has ``s = (i + ½)/W − ½``, row ``j`` has
        ``t = ½ − (j + ½)/H``. The ray through ``u = i + ½`` is
        ``forward + ((u − cx)/fx)·r̂ = forward + s·(W/fx)·r̂ + ((W/2 − cx)/fx)·r̂``,
        and through ``v = j + ½`` it is ``−((v − cy)/fy)·û = t·(H/fy)·û + ((cy − H/2)/fy)·û``:
        so ``right = (W/fx)·r̂``, ``up = (H/fy)·û`` and ``direction`` is ``forward``
        shifted by the principal point's offset from the image centre.
        """
        w, h = self.width_px, self.height_px
        direction = self.forward + (w / 2.0 - self.cx) / self.fx * self.right + (self.cy - h / 2.0) / self.fy * self.up
        return direction, self.right * (w / self.fx), self.up * (h / self.fy)


def _orientation_from_look_at(camera: Camera, position: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    return forward, right, up


def rotation_forward_right_up(yaw_deg: float, pitch_deg: float, roll_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up) in ENU for a heading, tilt and roll in degrees.

    ``yaw`` turns the optical axis clockwise from north seen from above (the
    sun's azimuth convention), ``pitch`` lifts it above the horizontal, and
    ``roll`` turns the camera clockwise about the optical axis seen from behind
    (its top towards its right). With roll 0 the image's right edge is level.
    """
    psi, theta, phi = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    forward = np.array([math.sin(psi) * math.cos(theta), math.cos(psi) * math.cos(theta), math.sin(theta)])
    right0 = np.array([math.cos(psi), -math.sin(psi), 0.0])
    up0 = np.cross(right0, forward)
    right = math.cos(phi) * right0 - math.sin(phi) * up0
    up = math.sin(phi) * right0 + math.cos(phi) * up0
    return forward, right, up


def camera_frame(camera: Camera) -> CameraFrame:
    """The camera's basis and intrinsics.

    With ``look_at_m``: forward to the target, right = forward × up, up = right × forward.
    """
    position = np.asarray(camera.position_m, dtype=float)
    if camera.rotation_matrix is not None:
        r = np.asarray(camera.rotation_matrix, dtype=float)
        # Rows of OpenCV's world → camera R: the camera's x (right), y (down), z (forward) in ENU.
        # Re-orthonormalise the few 1e-6 the validation lets through.
        u_, _, vt = np.linalg.svd(r)
        r = u_ @ vt
        right, up, forward = r[0], -r[1], r[2]
    elif camera.rotation_deg is not None:
        rot = camera.rotation_deg
        forward, right, up = rotation_forward_right_up(rot.yaw, rot.pitch, rot.roll)
    else:
        forward, right, up = _orientation_from_look_at(camera, position)
    fx, fy, cx, cy = camera.pinhole_px
    return CameraFrame(
        position=position,
        forward=np.asarray(forward, dtype=float),
        right=np.asarray(right, dtype=float),
        up=np.asarray(up, dtype=float),
        fx=float(fx),
        fy=float(fy),
        cx=float(cx),
        cy=float(cy),
        width_px=camera.width_px,
        height_px=camera.height_px,
    )
