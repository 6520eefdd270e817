"""The camera of a request: ``camera`` (pose, projection, lens, image size)."""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import ConfigDict, Field, field_validator, model_validator

from shadowgt import settings as limits
from shadowgt.request.base import Count, Number, Vec3, _field_error, _Strict


class Intrinsics(_Strict):
    """A calibrated pinhole in pixels (OpenCV's camera matrix, in the contract's pixel coordinates).

    The image spans ``[0, width_px] × [0, height_px]`` with row 0 at the top and
    pixel ``(i, j)`` centred at ``(i + 0.5, j + 0.5)``, so a centred principal
    point is ``(width_px / 2, height_px / 2)``. OpenCV puts pixel centres at
    integers: its ``cx`` is ``cx_px − 0.5`` (``POST /v1/calibrations`` converts).
    ``fx_px ≠ fy_px`` (non-square pixels) and a principal point anywhere, inside
    the image or not, are allowed.

    Attributes
    ----------
    fx_px : float
        Focal length in pixel widths, in (0, 1e7].
    fy_px : float
        Focal length in pixel heights, in (0, 1e7].
    cx_px : float
        Principal point's column in pixels from the image's left edge (pixel
        centres at ``i + 0.5``), in [-1e6, 1e6].
    cy_px : float
        Principal point's row in pixels from the image's top edge (pixel centres
        at ``j + 0.5``), in [-1e6, 1e6].

    Notes
    -----
    Every pixel's ray must lie within about 89.99994° of the optical axis
    (``|u − cx| / fx`` and ``|v − cy| / fy`` at most ``MAX_PINHOLE_SLOPE``) for
    POV-Ray to render it.
    """

    model_config = ConfigDict(json_schema_extra={"examples": [{"fx_px": 600.9, "fy_px": 630.9, "cx_px": 329.7, "cy_px": 249.1}]})

    fx_px: Number = Field(gt=0.0, le=1.0e7, description="focal length in pixel widths")
    fy_px: Number = Field(gt=0.0, le=1.0e7, description="focal length in pixel heights")
    cx_px: Number = Field(ge=-1.0e6, le=1.0e6, description="principal point column (pixel centres at i + 0.5)")
    cy_px: Number = Field(ge=-1.0e6, le=1.0e6, description="principal point row from the top (pixel centres at j + 0.5)")


_DISTORTION_LIMIT = 1.0e4


class Distortion(_Strict):
    """OpenCV's lens distortion (Brown–Conrady: radial k1, k2, k3, tangential p1, p2).

    On normalised image coordinates ``x = (u − cx)/fx``, ``y = (v − cy)/fy`` with
    ``r² = x² + y²``: ``x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)``,
    ``y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y``.

    Attributes
    ----------
    k1, k2, k3 : float, default 0
        Radial coefficients (dimensionless, on normalised coordinates), each in
        [-1e4, 1e4]; negative ``k1`` is barrel distortion, positive pincushion.
    p1, p2 : float, default 0
        Tangential (decentring) coefficients, each in [-1e4, 1e4].

    Notes
    -----
    The same numbers OpenCV's ``calibrateCamera`` answers as ``distCoeffs``
    ``(k1, k2, p1, p2, k3)``. ``output.distortion`` says whether the masks and
    images carry the lens (``"apply"``) or are the undistorted pinhole
    (``"none"``).
    """

    model_config = ConfigDict(json_schema_extra={"examples": [{"k1": -0.25, "k2": 0.08, "p1": 0.001, "p2": -0.0015, "k3": 0.0}]})

    k1: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)
    k2: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)
    p1: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)
    p2: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)
    k3: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)

    @property
    def is_zero(self) -> bool:
        """True when every coefficient is 0 (a pinhole)."""
        return not any((self.k1, self.k2, self.p1, self.p2, self.k3))

    def opencv(self) -> list[float]:
        """OpenCV's ``distCoeffs`` order: (k1, k2, p1, p2, k3)."""
        return [self.k1, self.k2, self.p1, self.p2, self.k3]


class CameraRotation(_Strict):
    """The camera's orientation as heading, tilt and roll (degrees).

    Attributes
    ----------
    yaw : float
        Heading of the optical axis in degrees, clockwise from the scene's +y
        (north) seen from above, as the sun's azimuth: 0 looks north, 90 east.
        In [-360, 360].
    pitch : float
        Angle of the optical axis above the horizontal in degrees, in [-90, 90]:
        negative looks down, −90 straight down.
    roll : float, default 0
        Turn about the optical axis in degrees, clockwise seen from behind the
        camera (the picture turns counter-clockwise), in [-360, 360]. With roll
        0 the image's right edge is level.

    Notes
    -----
    Looking straight down or up, yaw and roll turn about the same axis.
    :func:`shadowgt.camera.rotation_forward_right_up` gives the camera's axes.
    """

    model_config = ConfigDict(json_schema_extra={"examples": [{"yaw": 30.0, "pitch": -20.0, "roll": 0.0}]})

    yaw: Number = Field(ge=-360.0, le=360.0, description="heading of the optical axis, clockwise from the scene's +y (north) seen from above")
    pitch: Number = Field(ge=-90.0, le=90.0, description="optical axis above the horizontal; −90 looks straight down")
    roll: Number = Field(default=0.0, ge=-360.0, le=360.0,
                        description="turn about the optical axis, clockwise seen from behind the camera (the picture turns counter-clockwise)")


RotationMatrix = Annotated[
    list[Annotated[list[Number], Field(min_length=3, max_length=3)]],
    Field(min_length=3, max_length=3,
          description="OpenCV's R (world ENU → camera): rows are the camera's x (right), y (down) and z (forward) axes in ENU"),
]


class Camera(_Strict):
    """A calibrated pinhole camera (row 0 at the top, pixels sampled at their centres).

    Orientation: ``look_at_m`` (with optional ``up_m``), or ``rotation_deg``
    (yaw, pitch, roll), or ``rotation_matrix`` (OpenCV's world → camera R);
    exactly one. Projection: ``hfov_deg``, or ``sensor_width_mm`` with
    ``focal_length_mm`` (square pixels, centred principal point), or
    ``intrinsics`` (fx, fy, cx, cy in pixels); exactly one. ``distortion``
    (OpenCV's k1, k2, p1, p2, k3) describes the lens; whether the delivered
    masks and images carry it is ``output.distortion``.

    Attributes
    ----------
    position_m : list of float
        The camera centre, ENU metres ``[east, north, up]``; it must be above
        the ground plane and above the terrain under it.
    look_at_m : list of float, optional
        A point the optical axis goes through, ENU metres; not ``position_m``.
    up_m : list of float, optional
        With ``look_at_m`` only: the image's top points along it (projected
        perpendicular to the view); default Up ``[0, 0, 1]``. When the view is
        parallel to it (looking straight down or up) the image's top points
        north (+y). Not the zero vector.
    rotation_deg : CameraRotation, optional
        Orientation as yaw, pitch and roll in degrees instead of ``look_at_m``.
    rotation_matrix : list of list of float, optional
        Orientation as OpenCV's 3 × 3 world (ENU) → camera rotation ``R``
        instead of ``look_at_m``: its rows are the camera's x (right), y (down)
        and z (forward) axes in ENU. Orthonormal within 1e-6 and determinant +1
        (a rotation, not a reflection). The pose solver
        (``POST /v1/camera-poses``) answers it.
    hfov_deg : float, optional
        Horizontal field of view in degrees, in (0, 180): square pixels and a
        centred principal point.
    sensor_width_mm, focal_length_mm : float, optional
        Together instead of ``hfov_deg``: ``hfov = 2·atan(d / 2f)`` (the paper's
        eq. 1); the sensor width in (0, 1000] mm and the focal length in
        (0, 10000] mm.
    intrinsics : Intrinsics, optional
        A calibrated pinhole (fx, fy, cx, cy in pixels) instead of a field of
        view.
    distortion : Distortion, optional
        OpenCV's lens distortion; default none (a pinhole).
    width_px, height_px : int
        Image size in pixels, each 1 to 4096, at most 4096 × 3072 pixels in all
        (a quarter of that with ``output.distortion: "apply"``).
    """

    position_m: Vec3
    look_at_m: Vec3 | None = Field(default=None, description="the point the optical axis goes through")
    up_m: Vec3 | None = Field(default=None, description="image top points along it; default Up [0, 0, 1] (only with look_at_m)")
    rotation_deg: CameraRotation | None = Field(default=None, description="orientation as yaw, pitch and roll instead of look_at_m")
    rotation_matrix: RotationMatrix | None = Field(default=None, description="orientation as OpenCV's world → camera rotation instead of look_at_m")
    hfov_deg: Number | None = Field(default=None, gt=0.0, lt=180.0, description="horizontal field of view")
    sensor_width_mm: Number | None = Field(default=None, gt=0.0, le=1000.0)
    focal_length_mm: Number | None = Field(default=None, gt=0.0, le=10000.0)
    intrinsics: Intrinsics | None = Field(default=None, description="calibrated fx, fy, cx, cy in pixels instead of a field of view")
    distortion: Distortion | None = Field(default=None, description="OpenCV lens distortion; default none")
    width_px: Count = Field(ge=1, le=limits.MAX_IMAGE_SIDE_PX)
    height_px: Count = Field(ge=1, le=limits.MAX_IMAGE_SIDE_PX)

    @field_validator("up_m")
    @classmethod
    def _up_nonzero(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and math.hypot(*v) < 1e-12:
            raise ValueError("must not be the zero vector")
        return v

    @field_validator("rotation_matrix")
    @classmethod
    def _rotation(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is None:
            return v
        for row in v:
            if not all(math.isfinite(x) for x in row):
                raise ValueError("must be finite numbers")
        for i in range(3):
            for j in range(3):
                dot = sum(v[i][k] * v[j][k] for k in range(3))
                if abs(dot - (1.0 if i == j else 0.0)) > 1e-6:
                    raise ValueError("must be a rotation: orthonormal rows (R Rᵀ = I within 1e-6)")
        a, b, c = v
        det = (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
               + a[2] * (b[0] * c[1] - b[1] * c[0]))
        if det < 0:
            raise ValueError("must be a rotation (determinant +1), not a reflection")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "Camera":
        has_fov = self.hfov_deg is not None
        has_lens = self.sensor_width_mm is not None or self.focal_length_mm is not None
        has_k = self.intrinsics is not None
        if has_k and (has_fov or has_lens):
            raise ValueError("give intrinsics or a field of view (hfov_deg, sensor_width_mm, focal_length_mm), not both")
        if has_fov and has_lens:
            raise ValueError("give either hfov_deg or sensor_width_mm with focal_length_mm, not both")
        if not has_fov and not has_k:
            if self.sensor_width_mm is None or self.focal_length_mm is None:
                raise ValueError("give hfov_deg, or both sensor_width_mm and focal_length_mm, or intrinsics")
        orientations = [n for n in ("look_at_m", "rotation_deg", "rotation_matrix") if getattr(self, n) is not None]
        if len(orientations) != 1:
            raise ValueError("give exactly one of look_at_m, rotation_deg and rotation_matrix"
                             + (f" (got {', '.join(orientations)})" if orientations else ""))
        if self.up_m is not None and self.look_at_m is None:
            raise ValueError("up_m goes with look_at_m; rotation_deg and rotation_matrix fix the roll themselves")
        if self.look_at_m is not None:
            d = [b - a for a, b in zip(self.position_m, self.look_at_m)]
            if math.hypot(*d) < 1e-9 * max(1.0, math.hypot(*self.position_m)):
                raise ValueError("look_at_m must differ from position_m (the camera cannot look at itself)")
        if self.width_px * self.height_px > limits.MAX_IMAGE_PIXELS:
            raise ValueError(f"width_px × height_px must be at most {limits.MAX_IMAGE_PIXELS} pixels")
        self._renderable_pinhole()
        return self

    def _renderable_pinhole(self) -> None:
        # POV-Ray gets right = (W/fx)·r̂ and a direction shifted by (W/2 − cx)/fx: fx = 5e-324 px makes
        # them infinite. Bounding how far from the optical axis the image's edges lie keeps them finite,
        # and the bound does not change when a preview scales fx, cx and the width together.
        fx, fy, cx, cy = self.pinhole_px
        slope_x = max(abs(cx), abs(self.width_px - cx)) / fx
        slope_y = max(abs(cy), abs(self.height_px - cy)) / fy
        # A relative 1e-9 of slack: a preview's scaled copy of a camera at the bound rounds a few ulps over.
        bound = limits.MAX_PINHOLE_SLOPE * (1.0 + 1e-9)
        if not (slope_x <= bound and slope_y <= bound):
            bad = "fx_px" if not slope_x <= bound else "fy_px"
            if self.intrinsics is not None:
                loc = ("intrinsics", bad)
            else:
                loc = ("hfov_deg",) if self.hfov_deg is not None else ("focal_length_mm",)
            angle = math.degrees(math.atan(limits.MAX_PINHOLE_SLOPE))
            raise _field_error(loc, f"the image's edges lie too far from the optical axis to render: every pixel's "
                                    f"ray must be within {angle:.5f}° of it (|u − cx| / fx and |v − cy| / fy at most "
                                    f"{limits.MAX_PINHOLE_SLOPE:g})")
        low = limits.MIN_PINHOLE_SLOPE * (1.0 - 1e-9)
        if not (slope_x >= low and slope_y >= low):
            bad = "fx_px" if not slope_x >= low else "fy_px"
            if self.intrinsics is not None:
                loc = ("intrinsics", bad)
            else:
                loc = ("hfov_deg",) if self.hfov_deg is not None else ("focal_length_mm",)
            raise _field_error(loc, f"the field of view is too narrow to render: the image's edges must lie at "
                                    f"least {limits.MIN_PINHOLE_SLOPE:g} focal lengths from the optical axis "
                                    f"(an hfov of at least {2 * math.degrees(math.atan(limits.MIN_PINHOLE_SLOPE)):.2g}°)")

    @property
    def pinhole_px(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels, whichever way the projection was given (pixel centres at i + 0.5)."""
        if self.intrinsics is not None:
            k = self.intrinsics
            return k.fx_px, k.fy_px, k.cx_px, k.cy_px
        t = math.tan(math.radians(self.horizontal_fov_deg) / 2.0)
        # An hfov of 5e-324° makes the tangent 0: an infinite focal length, which the renderable check refuses.
        f = self.width_px / 2.0 / t if t > 0.0 else math.inf
        return f, f, self.width_px / 2.0, self.height_px / 2.0

    @property
    def horizontal_fov_deg(self) -> float:
        """hfov, or 2·atan(d / 2f) from the sensor width and focal length (the paper's eq. 1);
        with intrinsics, the angle between the rays through the left and right image edges
        at the principal point's row."""
        if self.hfov_deg is not None:
            return self.hfov_deg
        if self.intrinsics is not None:
            k = self.intrinsics
            return math.degrees(math.atan2(k.cx_px, k.fx_px) + math.atan2(self.width_px - k.cx_px, k.fx_px))
        return math.degrees(2.0 * math.atan(self.sensor_width_mm / (2.0 * self.focal_length_mm)))
