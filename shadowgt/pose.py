"""A camera's pose from points clicked in its footage (2D–3D correspondences).

Given the calibrated intrinsics (and lens), a few image points ``(u, v)`` in the
contract's pixel coordinates (pixel centres at ``i + 0.5``) and the world
points ``(x, y, z)`` (ENU metres) they show, OpenCV finds the camera's world →
camera rotation ``R`` and translation ``t``: ``solvePnP`` with SQPnP (globally
optimal, no initial guess, planar or not), then ``solvePnPRefineLM``
(Levenberg–Marquardt on the reprojection error). With
:data:`~shadowgt.settings.POSE_RANSAC_MIN_POINTS` points or more,
``solvePnPRansac`` first separates mistyped or misclicked points (outliers),
which are reported and left out of the fit.

OpenCV puts pixel centres at integers, so its pixel is the contract's pixel
− 0.5 (and its ``cx`` is ``cx_px − 0.5``). OpenCV's camera axes are right,
down, forward, exactly the rows of the camera model's ``rotation_matrix``
(:mod:`shadowgt.camera`), and the camera sits at ``position_m = −Rᵀ t``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from shadowgt import settings as limits


class PoseError(ValueError):
    """The points cannot fix a pose; ``loc`` names the field (``("points",)``)."""

    def __init__(self, msg: str, loc: tuple = ("points",)):
        super().__init__(msg)
        self.msg, self.loc = msg, loc


@dataclass
class PoseSolution:
    """A solved camera pose.

    ``rotation_matrix`` is OpenCV's world → camera R (rows: the camera's right,
    down and forward axes in ENU); ``position_m`` the camera centre in ENU
    metres; ``rotation_deg`` the same orientation as yaw, pitch and roll
    (:func:`shadowgt.camera.rotation_forward_right_up`); ``residual_px`` each
    point's reprojection distance in pixels; ``inlier`` whether RANSAC kept it
    (all True below :data:`~shadowgt.settings.POSE_RANSAC_MIN_POINTS` points);
    ``reprojection_error_px`` the RMS residual over the inliers;
    ``position_sigma_m`` the position's standard error per axis.
    """

    position_m: np.ndarray
    rotation_matrix: np.ndarray
    rotation_deg: dict
    residual_px: np.ndarray
    inlier: np.ndarray
    reprojection_error_px: float
    ransac: bool
    position_sigma_m: np.ndarray
    """Standard error of ``position_m`` per axis (metres), from the residuals' spread and the fit's Jacobian."""


def opencv_camera_matrix(fx_px: float, fy_px: float, cx_px: float, cy_px: float) -> np.ndarray:
    """OpenCV's K from intrinsics in the contract's pixels (OpenCV's ``cx`` is ``cx_px − 0.5``)."""
    return np.array([[fx_px, 0.0, cx_px - 0.5], [0.0, fy_px, cy_px - 0.5], [0.0, 0.0, 1.0]])


def rotation_deg_from_matrix(rotation_matrix: np.ndarray) -> dict:
    """Yaw, pitch and roll (degrees) of a world → camera R, the inverse of
    :func:`shadowgt.camera.rotation_forward_right_up`.

    Pitch is ``atan2`` of the forward axis's height over its horizontal length
    (well conditioned even straight down). Looking straight down or up, yaw and
    roll turn about the same axis: roll is then 0 and yaw carries the turn.
    """
    r = np.asarray(rotation_matrix, dtype=float)
    right, up, forward = r[0], -r[1], r[2]
    horiz = math.hypot(forward[0], forward[1])
    pitch = math.atan2(forward[2], horiz)
    if horiz < 1e-12:
        # right = right0 = (cos ψ, −sin ψ, 0) with roll 0.
        return {"yaw": math.degrees(math.atan2(-right[1], right[0])), "pitch": math.degrees(pitch), "roll": 0.0}
    yaw = math.atan2(forward[0], forward[1])
    right0 = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
    up0 = np.cross(right0, forward / np.linalg.norm(forward))
    roll = math.atan2(-float(right @ up0), float(right @ right0))
    return {"yaw": math.degrees(yaw), "pitch": math.degrees(pitch), "roll": math.degrees(roll)}


def _check_points(image_px: np.ndarray, world_m: np.ndarray, max_points: int) -> None:
    n = len(world_m)
    if image_px.shape != (n, 2) or world_m.shape != (n, 3):
        raise PoseError("each point needs image_px [u, v] and world_m [x, y, z]")
    if n < limits.POSE_MIN_POINTS:
        raise PoseError(f"needs at least {limits.POSE_MIN_POINTS} points, got {n}")
    if n > max_points:
        raise PoseError(f"at most {max_points} points (pose_max_points), got {n}")
    if not (np.isfinite(image_px).all() and np.isfinite(world_m).all()):
        raise PoseError("coordinates must be finite numbers")
    # World points on one line (or one point) leave the rotation about that line free.
    centred = world_m - world_m.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    scale = max(float(s[0]), 1e-300)
    if s[0] <= 1e-12 * max(1.0, float(np.abs(world_m).max())) or s[1] / scale < limits.POSE_COLLINEAR_RATIO:
        raise PoseError("the world points lie on one line (or coincide): a pose needs points spread over a plane or a volume")
    cu = image_px - image_px.mean(axis=0)
    si = np.linalg.svd(cu, compute_uv=False)
    if si[0] < 1e-9 or si[1] / si[0] < limits.POSE_COLLINEAR_RATIO:
        raise PoseError("the image points lie on one line (or coincide): click points spread over the picture")
    seen = {}
    for i, w in enumerate(map(tuple, world_m)):
        if w in seen:
            raise PoseError(f"points {seen[w]} and {i} have the same world_m", loc=("points", i, "world_m"))
        seen[w] = i


def solve_pose(intrinsics: tuple[float, float, float, float], image_px, world_m, *,
               distortion: list[float] | None = None, max_points: int = limits.POSE_MAX_POINTS,
               ransac_threshold_px: float = limits.POSE_RANSAC_THRESHOLD_PX) -> PoseSolution:
    """Solve a camera's pose from 2D–3D correspondences.

    Parameters
    ----------
    intrinsics : tuple of float
        ``(fx_px, fy_px, cx_px, cy_px)`` in pixels, principal point in the
        contract's coordinates (pixel centres at ``i + 0.5``).
    image_px : array_like, shape (N, 2)
        Where each point is seen, pixels ``[u, v]`` (column, row from the top;
        pixel centres at ``i + 0.5``), in the raw (distorted) frame when
        ``distortion`` is given.
    world_m : array_like, shape (N, 3)
        The same points in the world, ENU metres.
    distortion : list of float, optional
        OpenCV's ``(k1, k2, p1, p2, k3)``; None for a pinhole.
    max_points : int
        At most this many points (bounds the work).
    ransac_threshold_px : float
        With at least :data:`~shadowgt.settings.POSE_RANSAC_MIN_POINTS` points,
        a point whose reprojection is further than this (pixels) is an outlier.

    Returns
    -------
    PoseSolution

    Raises
    ------
    PoseError
        Fewer than 4 points, collinear points, no pose OpenCV can find, a pose
        that puts a point (an inlier) behind the camera, or a best pose still
        :data:`~shadowgt.settings.POSE_MAX_RMS_PX` px off.
    """
    image_px = np.asarray(image_px, dtype=float).reshape(-1, 2) if np.size(image_px) else np.zeros((0, 2))
    world_m = np.asarray(world_m, dtype=float).reshape(-1, 3) if np.size(world_m) else np.zeros((0, 3))
    _check_points(image_px, world_m, max_points)
    k = opencv_camera_matrix(*intrinsics)
    dist = np.asarray(distortion if distortion is not None else [0.0] * 5, dtype=float)
    # Solve around the points' centroid: a scene 1 km from the origin keeps its precision.
    origin = world_m.mean(axis=0)
    obj = np.ascontiguousarray(world_m - origin)
    img = np.ascontiguousarray(image_px - 0.5)  # OpenCV's pixel centres are at integers
    use_ransac = len(world_m) >= limits.POSE_RANSAC_MIN_POINTS
    rvec, tvec, inlier = _fit_pnp(obj, img, k, dist, use_ransac=use_ransac, ransac_threshold_px=ransac_threshold_px)
    r, _ = cv2.Rodrigues(rvec)
    t = tvec.ravel()
    residual, rms = _checked_residuals(obj, img, k, dist, rvec, tvec, r, inlier)
    position = origin - r.T @ t
    if not (np.isfinite(position).all() and np.isfinite(r).all()):
        raise PoseError("OpenCV found no finite pose for these points")
    sigma = _position_sigma(obj[inlier], img[inlier], k, dist, rvec, tvec)
    return PoseSolution(position_m=position, rotation_matrix=r, rotation_deg=rotation_deg_from_matrix(r),
                        residual_px=residual, inlier=inlier, reprojection_error_px=rms, ransac=use_ransac,
                        position_sigma_m=sigma)


def _fit_pnp(obj: np.ndarray, img: np.ndarray, k: np.ndarray, dist: np.ndarray, *, use_ransac: bool,
             ransac_threshold_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """OpenCV's (rvec, tvec) for centred world points ``obj`` seen at OpenCV pixels ``img``, and the inlier mask.

    RANSAC (when ``use_ransac``) picks the inliers; SQPnP solves on them and
    Levenberg–Marquardt refines.
    """
    inlier = np.ones(len(obj), dtype=bool)
    try:
        if use_ransac:
            ok, rvec, tvec, idx = cv2.solvePnPRansac(obj, img, k, dist, flags=cv2.SOLVEPNP_SQPNP,
                                                     reprojectionError=ransac_threshold_px, confidence=0.9999,
                                                     iterationsCount=limits.POSE_RANSAC_ITERATIONS)
            if not ok or idx is None or len(idx) < limits.POSE_MIN_POINTS:
                raise PoseError(f"no pose fits {limits.POSE_MIN_POINTS} or more of the points within "
                                f"{ransac_threshold_px:g} px: check the clicks and the world coordinates")
            inlier[:] = False
            inlier[np.asarray(idx).ravel()] = True
        ok, rvec, tvec = cv2.solvePnP(obj[inlier], img[inlier], k, dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            raise PoseError("OpenCV found no pose for these points")
        rvec, tvec = cv2.solvePnPRefineLM(obj[inlier], img[inlier], k, dist, rvec, tvec,
                                          criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-15))
    except cv2.error as e:
        # OpenCV's own words (an assertion in its source) mean nothing to the caller: say what to do.
        raise PoseError("no pose can be solved from these points: spread them over the picture and over the world "
                        f"(not on one line), and check their coordinates ({type(e).__name__})") from None
    return rvec, tvec, inlier


def _checked_residuals(obj, img, k, dist, rvec, tvec, r, inlier) -> tuple[np.ndarray, float]:
    """Each point's reprojection distance (pixels) and the inliers' RMS, once the pose is known to be usable.

    Raises
    ------
    PoseError
        An inlier behind the camera, or an RMS over :data:`~shadowgt.settings.POSE_MAX_RMS_PX`.
    """
    depth = obj @ r[2] + tvec.ravel()[2]
    behind = np.flatnonzero(inlier & (depth <= 0))
    if len(behind):
        raise PoseError(f"the best pose puts point {int(behind[0])} behind the camera: check its world_m and image_px")
    projected, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
    residual = np.linalg.norm(projected.reshape(-1, 2) - img, axis=1)
    rms = float(math.sqrt(np.mean(residual[inlier] ** 2)))
    if not rms <= limits.POSE_MAX_RMS_PX:
        worst = int(np.argmax(np.where(inlier, residual, -1.0)))
        raise PoseError(f"no camera in front of the points sees them where they were clicked (RMS reprojection "
                        f"error {rms:.1f} px, point {worst} off by {residual[worst]:.1f} px): are the points behind "
                        f"the camera, a world_m mistyped, or the intrinsics wrong?")
    return residual, rms


def _camera_centre(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    r, _ = cv2.Rodrigues(rvec)
    return -r.T @ tvec.ravel()


def _position_sigma(obj, img, k, dist, rvec, tvec) -> np.ndarray:
    """Per-axis standard error of the camera centre (metres).

    The pose's covariance is ``s² (JᵀJ)⁻¹`` (Gauss–Newton at the optimum) with
    ``J`` the reprojection's Jacobian in (rvec, tvec) from ``projectPoints`` and
    ``s²`` the residual variance (``2N − 6`` degrees of freedom); it is carried
    to the centre ``−Rᵀ t`` through that map's (numerical) Jacobian.
    """
    n = len(obj)
    projected, jac = cv2.projectPoints(obj, rvec, tvec, k, dist)
    res = projected.reshape(-1, 2) - img
    dof = 2 * n - 6
    if dof <= 0:
        return np.full(3, np.nan)
    s2 = float((res ** 2).sum()) / dof
    j = jac[:, :6]
    try:
        cov = s2 * np.linalg.inv(j.T @ j)
    except np.linalg.LinAlgError:
        return np.full(3, np.inf)
    x0 = np.concatenate([rvec.ravel(), tvec.ravel()])
    c0 = _camera_centre(x0[:3], x0[3:])
    jc = np.zeros((3, 6))
    for i in range(6):
        h = 1e-7 * max(1.0, abs(x0[i]))
        x = x0.copy()
        x[i] += h
        jc[:, i] = (_camera_centre(x[:3], x[3:]) - c0) / h
    return np.sqrt(np.clip(np.diag(jc @ cov @ jc.T), 0.0, None))
