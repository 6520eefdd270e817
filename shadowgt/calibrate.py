"""Camera calibration from chessboard views (Zhang's method, through OpenCV).

:func:`calibrate_chessboard` finds the inner corners of a chessboard in every
image (``cv2.findChessboardCornersSB``, falling back to
``cv2.findChessboardCorners`` with ``cv2.cornerSubPix``), then estimates the
intrinsics and OpenCV's five distortion coefficients (k1, k2, p1, p2, k3) with
``cv2.calibrateCamera``. An image over ``DETECT_MAX_SIDE_PX`` a side is searched
in a downscaled copy, and the corners found there are refined at full resolution
(``cv2.cornerSubPix``): the finders' cost grows with the pixels, their accuracy
comes from the refinement. A calibration spends at most
``CALIBRATION_TIME_BUDGET_S`` finding chessboards. The result is a job's ``camera.intrinsics`` and
``camera.distortion``: OpenCV puts pixel centres at integers, the contract at
``i + 0.5``, so ``cx_px = cx_opencv + 0.5`` and ``cy_px = cy_opencv + 0.5``.

``pattern_cols`` × ``pattern_rows`` counts *inner* corners (a board of 10 × 7
squares has 9 × 6); ``square_size_m`` only scales the board (the intrinsics do
not depend on it).
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass, field

import numpy as np
from PIL import Image

from shadowgt import settings as limits

MAX_CALIBRATION_IMAGES = 40
"""Images one calibration request may carry (a queued task, run by a worker)."""
MAX_CALIBRATION_IMAGE_PIXELS = limits.MAX_IMAGE_PIXELS
"""Largest image accepted, pixels (checked from the header, before decoding)."""
MIN_VIEWS = 3
"""Views with a found chessboard needed for Zhang's method to fix fx, fy, cx, cy and the distortion."""
MIN_PATTERN_SIDE = 3
"""OpenCV's chessboard finders need at least 3 inner corners a side."""
MAX_PATTERN_SIDE = 60
MIN_SQUARE_SIZE_M = 1e-4
MAX_SQUARE_SIZE_M = 10.0
IMAGE_FORMATS = {"PNG", "JPEG", "TIFF", "BMP", "PPM", "WEBP"}
DETECT_MAX_SIDE_PX = 1024
"""Chessboards are looked for in a copy at most this many pixels a side (``cv2.INTER_AREA``), then refined
at full resolution. A blank 4096 × 3072 image took 64 s in ``findChessboardCornersSB`` (load 14), the same
image at 1024 × 768 1.8 s; the classic finder took 26 s on a 1024 × 768 image of noise without its fast check."""
CALIBRATION_TIME_BUDGET_S = 120.0
"""Longest a calibration may spend finding chessboards, all its images together (checked after each image;
one image at ``DETECT_MAX_SIDE_PX`` takes a few seconds at most): a worker is not held for minutes."""


class CalibrationInputError(ValueError):
    """Bad input to a calibration; ``field`` names the request field (``files``, ``pattern_cols``…)."""

    def __init__(self, field: str, msg: str, index: int | None = None):
        super().__init__(f"{field}{'' if index is None else f'.{index}'}: {msg}")
        self.field = field
        self.index = index
        self.msg = msg


@dataclass
class CalibrationResult:
    width_px: int
    height_px: int
    camera_matrix_opencv: np.ndarray
    dist_coeffs: np.ndarray
    """(k1, k2, p1, p2, k3)"""
    rms_px: float
    used: list[str]
    per_view_rms_px: list[float]
    without_chessboard: list[str] = field(default_factory=list)

    @property
    def intrinsics(self) -> dict:
        k = self.camera_matrix_opencv
        return {"fx_px": float(k[0, 0]), "fy_px": float(k[1, 1]),
                "cx_px": float(k[0, 2]) + 0.5, "cy_px": float(k[1, 2]) + 0.5}

    @property
    def distortion(self) -> dict:
        k1, k2, p1, p2, k3 = (float(c) for c in self.dist_coeffs)
        return {"k1": k1, "k2": k2, "p1": p1, "p2": p2, "k3": k3}

    def camera(self) -> dict:
        """What a job's ``camera`` takes (add ``position_m`` and an orientation)."""
        return {"intrinsics": self.intrinsics, "distortion": self.distortion,
                "width_px": self.width_px, "height_px": self.height_px}

    def public(self) -> dict:
        return {
            "camera": self.camera(),
            "reprojection_error_px": self.rms_px,
            "images_used": len(self.used),
            "image_size": [self.width_px, self.height_px],
            "views": [{"file": n, "reprojection_error_px": e} for n, e in zip(self.used, self.per_view_rms_px)],
            "images_without_chessboard": list(self.without_chessboard),
            "opencv": {"camera_matrix": self.camera_matrix_opencv.tolist(),
                       "dist_coeffs": [float(c) for c in self.dist_coeffs],
                       "note": "OpenCV's pixel convention (pixel centres at integers): cx = cx_px - 0.5"},
        }


def _open_checked(data, name: str, index: int) -> Image.Image:
    try:
        im = Image.open(io.BytesIO(data) if isinstance(data, (bytes, bytearray)) else data)
    except Exception:
        raise CalibrationInputError("files", f"{name!r} is not an image (PNG, JPEG, TIFF, BMP, PPM or WebP)", index) from None
    try:
        if im.format not in IMAGE_FORMATS:
            raise CalibrationInputError("files", f"{name!r} is {im.format}; give PNG, JPEG, TIFF, BMP, PPM or WebP", index)
        w, h = im.size
        if w * h > MAX_CALIBRATION_IMAGE_PIXELS:
            raise CalibrationInputError("files", f"{name!r} is {w}×{h} px, over the {MAX_CALIBRATION_IMAGE_PIXELS} pixel limit", index)
    except BaseException:
        im.close()
        raise
    return im


def image_size(data, name: str, index: int) -> tuple[int, int]:
    """(width, height) of an image from its header alone (no pixel is decoded: the API calls this).

    ``data`` is bytes or a binary file. Raises CalibrationInputError naming ``files`` and the
    file's position when it is not an image of an accepted format or is too large.
    """
    with _open_checked(data, name, index) as im:
        return im.size


def check_same_size(sizes: list[tuple[str, tuple[int, int]]]) -> None:
    """Every image one size, like the first (one camera, one resolution); else CalibrationInputError."""
    if not sizes:
        return
    w, h = sizes[0][1]
    for k, (name, (wk, hk)) in enumerate(sizes):
        if (wk, hk) != (w, h):
            raise CalibrationInputError("files", f"{name!r} is {wk}×{hk} px; every image must be "
                                                 f"{w}×{h} px like the first (one camera, one resolution)", k)


def decode_gray(data, name: str, index: int) -> np.ndarray:
    """Image bytes (or a path) → 8-bit grey ``(H, W)``; refuses what is not an image or is too large."""
    with _open_checked(data, name, index) as im:
        try:
            if im.mode.startswith("I;16") or im.mode == "I":
                a = np.asarray(im, dtype=np.float64)
                return np.clip(a / max(a.max(), 1.0) * 255.0, 0, 255).astype(np.uint8)
            return np.asarray(im.convert("L"))
        except Exception as e:  # Pillow raises many types for corrupt pixel data
            raise CalibrationInputError("files", f"{name!r} cannot be decoded ({type(e).__name__}: {str(e)[:200]})",
                                        index) from None


def find_corners(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """The ``cols × rows`` inner corners, ``(N, 1, 2)`` float32 in OpenCV pixel coordinates, or None.

    An image over ``DETECT_MAX_SIDE_PX`` a side is searched in a downscaled copy; the corners found
    there are mapped back (OpenCV puts pixel centres at integers: ``x = (x' + 0.5) / s - 0.5``) and
    refined on the full image.
    """
    import cv2

    h, w = gray.shape[:2]
    scale = DETECT_MAX_SIDE_PX / max(h, w)
    if scale >= 1.0:
        found = _detect(gray, cols, rows)
        if found is None:
            return None
        corners, refined = found
        return corners if refined else refine_corners(gray, corners, cols, rows)
    small = cv2.resize(gray, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    found = _detect(small, cols, rows)
    if found is None:
        return None
    pts = found[0].astype(np.float64)
    pts[..., 0] = (pts[..., 0] + 0.5) * (w / small.shape[1]) - 0.5
    pts[..., 1] = (pts[..., 1] + 0.5) * (h / small.shape[0]) - 0.5
    return refine_corners(gray, pts.astype(np.float32), cols, rows)


def _detect(gray: np.ndarray, cols: int, rows: int) -> tuple[np.ndarray, bool] | None:
    """(corners, already refined) from OpenCV's finders, sector-based first; None when neither finds the board."""
    import cv2

    size = (cols, rows)
    ok, corners = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY)
    if ok and corners is not None and len(corners) == cols * rows:
        return corners.reshape(-1, 1, 2).astype(np.float32), True
    # The fast check gives up at once on an image with no chessboard-like corners (26 s → 0.6 s on noise).
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    ok, corners = cv2.findChessboardCorners(gray, size, flags=flags)
    if not ok or corners is None or len(corners) != cols * rows:
        return None
    return corners.reshape(-1, 1, 2).astype(np.float32), False


def refine_corners(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """``cv2.cornerSubPix`` with a window well inside one square: a quarter of the smallest corner spacing."""
    import cv2

    pts = corners.reshape(rows, cols, 2)
    spacing = min(np.linalg.norm(np.diff(pts, axis=1), axis=-1).min(initial=1e9),
                  np.linalg.norm(np.diff(pts, axis=0), axis=-1).min(initial=1e9))
    half = int(max(2, min(11, spacing / 4)))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    return cv2.cornerSubPix(gray, corners.reshape(-1, 1, 2).copy(), (half, half), (-1, -1), criteria)


def board_points(cols: int, rows: int, square_size_m: float) -> np.ndarray:
    """The inner corners on the board plane (z = 0), row by row, ``(N, 3)`` float32, metres."""
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    return np.hstack([grid * square_size_m, np.zeros((len(grid), 1))]).astype(np.float32)


def find_all_corners(images: list[tuple[str, np.ndarray]], cols: int, rows: int,
                     time_budget_s: float = CALIBRATION_TIME_BUDGET_S) -> tuple[list[np.ndarray], list[str], list[str]]:
    """(corners of each image with a chessboard, their names, names of those without one).

    Raises
    ------
    CalibrationInputError
        When the images are not all searched within ``time_budget_s`` (s).
    """
    import cv2

    t0 = time.monotonic()
    image_points, used, missing = [], [], []
    for k, (name, g) in enumerate(images):
        try:
            corners = find_corners(g, cols, rows)
        except cv2.error:  # OpenCV refuses some degenerate images outright: no chessboard there
            corners = None
        if corners is None:
            missing.append(name)
        else:
            image_points.append(corners)
            used.append(name)
        spent_s = time.monotonic() - t0
        if spent_s > time_budget_s and k + 1 < len(images):
            raise CalibrationInputError(
                "files", f"looking for the chessboard took {spent_s:.0f} s for {k + 1} of the {len(images)} images, "
                         f"over the {time_budget_s:.0f} s a calibration may take: give fewer images, or smaller ones")
    return image_points, used, missing


def calibrate_chessboard(images: list[tuple[str, np.ndarray]], pattern_cols: int, pattern_rows: int,
                         square_size_m: float, time_budget_s: float = CALIBRATION_TIME_BUDGET_S) -> CalibrationResult:
    """Zhang's calibration from named grey images of one chessboard.

    ``time_budget_s`` bounds the time spent finding chessboards (s, all images together).

    Raises
    ------
    CalibrationInputError
        Too many or too few images, images of different sizes, no chessboard
        in any image, too few views with one, or the images not searched within
        ``time_budget_s``.
    """
    import cv2

    if not images:
        raise CalibrationInputError("files", "give at least one image")
    if len(images) > MAX_CALIBRATION_IMAGES:
        raise CalibrationInputError("files", f"{len(images)} images; at most {MAX_CALIBRATION_IMAGES} a calibration")
    for name, v in (("pattern_cols", pattern_cols), ("pattern_rows", pattern_rows)):
        if not MIN_PATTERN_SIDE <= v <= MAX_PATTERN_SIDE:
            raise CalibrationInputError(name, f"must count {MIN_PATTERN_SIDE} to {MAX_PATTERN_SIDE} inner corners, got {v}")
    if not MIN_SQUARE_SIZE_M <= square_size_m <= MAX_SQUARE_SIZE_M:
        raise CalibrationInputError("square_size_m", f"must be {MIN_SQUARE_SIZE_M:g} to {MAX_SQUARE_SIZE_M:g} m")
    h, w = images[0][1].shape[:2]
    for k, (name, g) in enumerate(images):
        if g.shape[:2] != (h, w):
            raise CalibrationInputError("files", f"{name!r} is {g.shape[1]}×{g.shape[0]} px; every image must be "
                                                 f"{w}×{h} px like the first (one camera, one resolution)", k)
    obj = board_points(pattern_cols, pattern_rows, square_size_m)
    image_points, used, missing = find_all_corners(images, pattern_cols, pattern_rows, time_budget_s)
    object_points = [obj] * len(used)
    if not used:
        raise CalibrationInputError(
            "files", f"no chessboard of {pattern_cols}×{pattern_rows} inner corners found in any of the "
                     f"{len(images)} images (pattern_cols and pattern_rows count inner corners: a board of "
                     f"{pattern_cols + 1}×{pattern_rows + 1} squares)")
    if len(used) < MIN_VIEWS:
        raise CalibrationInputError(
            "files", f"the chessboard was found in {len(used)} image(s) ({', '.join(used)}); at least {MIN_VIEWS} "
                     f"views from different angles are needed" + (f" (not found in: {', '.join(missing)})" if missing else ""))
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(object_points, image_points, (w, h), None, None,
                                                         criteria=criteria)
    except cv2.error as e:
        reason = str(e).strip().splitlines()[-1][:300] if str(e).strip() else type(e).__name__
        raise CalibrationInputError("files", f"OpenCV cannot calibrate from these {len(used)} views (too alike, or "
                                             f"degenerate): {reason}") from None
    if not (np.all(np.isfinite(k)) and np.all(np.isfinite(dist)) and k[0, 0] > 0 and k[1, 1] > 0):
        raise CalibrationInputError("files", f"the calibration from these {len(used)} views is degenerate "
                                             "(views from more varied angles are needed)")
    per_view = []
    for o, ip, rv, tv in zip(object_points, image_points, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, rv, tv, k, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - ip.reshape(-1, 2)) ** 2, axis=1)))))
    dist = np.asarray(dist, dtype=float).reshape(-1)
    coeffs = np.zeros(5)
    coeffs[: min(5, len(dist))] = dist[:5]
    return CalibrationResult(width_px=w, height_px=h, camera_matrix_opencv=np.asarray(k, dtype=float),
                             dist_coeffs=coeffs, rms_px=float(rms), used=used, per_view_rms_px=per_view,
                             without_chessboard=missing)
