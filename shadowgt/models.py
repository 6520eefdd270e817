"""The contract's job request (``../shared/CONTRACT.md``) as pydantic v2 models.

One request model is shared by the CLI, the API and the workers. Every model
forbids unknown fields, so a typo such as ``heigth_m`` is an error that names
the field instead of being silently ignored. Units ride in field names
(``_m`` metres, ``_deg`` degrees, ``_s`` seconds, ``_px`` pixels).

World frame: ENU metres, x = East, y = North, z = Up.
"""

from __future__ import annotations

import math
import re
from datetime import datetime, time as dtime, timedelta, timezone
from enum import Enum
from functools import lru_cache
from typing import Annotated, Any, Literal, Union
from zoneinfo import ZoneInfo, available_timezones

import numpy as np
import shapely
from pydantic import (
    BeforeValidator,
    Strict,
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationInfo,
    field_validator,
    model_serializer,
    model_validator,
)

from shadowgt import settings as limits

Number = Annotated[float, Strict()]
"""A JSON number (an integer is fine): never a string such as ``"2_0"`` or ``" 2 "``, never true or false."""
Flag = Annotated[bool, Strict()]
"""true or false: never 0, 1, "yes" or "off" (lax pydantic reads them as booleans)."""
Count = Annotated[int, Strict()]
"""A JSON integer: never a string, a float or true (pydantic's lax mode reads ``true`` as 1)."""

# ---------------------------------------------------------------------------
# shared field types


def _finite_vector(n: int):
    def check(v: list[float]) -> list[float]:
        if len(v) != n:
            raise ValueError(f"must have exactly {n} numbers, got {len(v)}")
        for x in v:
            if not math.isfinite(x):
                raise ValueError("must be finite numbers")
            if abs(x) > limits.MAX_SCENE_EXTENT_M:
                raise ValueError(f"coordinates must lie within {limits.MAX_SCENE_EXTENT_M:g} m of the origin")
        return v

    return check


def _holds_bool(v) -> bool:
    # One level deep (a vector): deeper lists (footprints, rotation matrices) are left to the
    # strict Number type, which refuses booleans too, so 512,000 vertices cost no Python calls.
    return isinstance(v, bool) or (isinstance(v, list) and any(isinstance(x, bool) for x in v))


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _no_booleans_for_numbers(cls, data):
        # Lax pydantic reads true as 1.0: a typo'd boolean must not become a coordinate.
        if isinstance(data, dict):
            for name, field in cls.model_fields.items():
                if field.annotation is not bool and _holds_bool(data.get(name)):
                    raise RequestFieldError((name,), "must be a number, not true or false")
        return data


Vec3 = Annotated[
    list[Number],
    Field(min_length=3, max_length=3, description="ENU metres [east, north, up]"),
    AfterValidator(lambda v: _check_vec(v)),
]
Vec2 = Annotated[
    list[Annotated[Number, Field(ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M)]],
    Field(min_length=2, max_length=2, description="ENU metres [east, north]"),
]
"""Checked by pydantic-core alone (no Python call per vertex): a scene may hold 512,000 of them."""
Color = Annotated[
    list[Annotated[Number, Field(ge=0.0, le=1.0)]],
    Field(min_length=3, max_length=3, description="linear RGB, each channel in [0, 1]"),
]
PositiveLength = Annotated[Number, Field(gt=limits.MIN_OBJECT_SIZE_M, le=limits.MAX_SCENE_EXTENT_M)]


def _check_vec(v: list[float]) -> list[float]:
    return _finite_vector(len(v))(v)


# ---------------------------------------------------------------------------
# location


class NorthReference(str, Enum):
    true = "true"
    magnetic = "magnetic"


@lru_cache(maxsize=1)
def _iana_zones() -> frozenset[str]:
    return frozenset(available_timezones())


class Location(_Strict):
    """Where the scene stands on Earth."""

    latitude_deg: Number = Field(ge=-90.0, le=90.0, description="degrees, north-positive")
    longitude_deg: Number = Field(ge=-180.0, le=180.0, description="degrees, east-positive")
    elevation_m: Number = Field(default=0.0, ge=-1000.0, le=10000.0, description="metres above sea level")
    timezone: str = Field(description="IANA time zone name, e.g. America/Mexico_City")
    north_reference: NorthReference = NorthReference.true
    pressure_pa: Number | None = Field(
        default=None, gt=10000.0, lt=120000.0, description="air pressure (Pa); default from elevation"
    )
    temperature_c: Number | None = Field(
        default=None, ge=-90.0, le=60.0, description="air temperature (°C); default 12 °C"
    )

    @field_validator("timezone")
    @classmethod
    def _known_zone(cls, v: str) -> str:
        if v not in _iana_zones():
            raise ValueError(f"unknown IANA time zone {v[:64]!r}")
        return v

    @property
    def zone(self) -> ZoneInfo:
        return ZoneInfo(self.timezone)


# ---------------------------------------------------------------------------
# time


# ASCII digits only: Python's \d also matches Arabic-Indic and other Unicode digits, which int() reads.
_CLOCK = re.compile(r"([01][0-9]|2[0-3]):([0-5][0-9])(?::([0-5][0-9]))?")


def _parse_clock(v: str) -> dtime:
    m = _CLOCK.fullmatch(v) if isinstance(v, str) else None
    if m is None and isinstance(v, str) and re.fullmatch(r"[0-9:.]+(Z|[+-][0-9:]+)", v):
        raise ValueError("daily_window times are local times and take no offset")
    if m is None:
        raise ValueError(f"must be a local time of day HH:MM or HH:MM:SS, got {str(v)[:32]!r}")
    return dtime(int(m.group(1)), int(m.group(2)), int(m.group(3) or 0))


def localize(dt: datetime, zone: ZoneInfo) -> datetime:
    """An aware datetime for ``dt``: naive values are local wall time in ``zone``.

    Raises ValueError for wall times that a DST change skips or repeats, since
    either guess would silently shift the sun by an hour.
    """
    if dt.tzinfo is not None:
        return dt
    a = dt.replace(tzinfo=zone, fold=0)
    b = dt.replace(tzinfo=zone, fold=1)
    if a.utcoffset() != b.utcoffset():
        # Either ambiguous (repeated) or non-existent (skipped) wall time.
        back = a.astimezone(timezone.utc).astimezone(zone).replace(tzinfo=None)
        if back != dt:
            raise ValueError(f"{dt.isoformat()} does not exist in {zone.key} (skipped by a DST change); give a UTC offset")
        raise ValueError(f"{dt.isoformat()} happens twice in {zone.key} (DST change); give a UTC offset to say which")
    return a


def _not_a_number(v):
    if isinstance(v, (int, float)):
        raise ValueError("must be an ISO 8601 date and time string, not a number")
    return v


def _plannable_year(v: datetime) -> datetime:
    # Frames are planned on pandas' nanosecond timestamps (1677-09-21 to 2262-04-11); years
    # 0001 or 9999 would also overflow datetime itself when moved to UTC.
    if not limits.MIN_TIME_YEAR <= v.year <= limits.MAX_TIME_YEAR:
        raise ValueError(f"the year must be from {limits.MIN_TIME_YEAR} to {limits.MAX_TIME_YEAR} "
                         f"(frames are planned in nanoseconds), got {v.year}")
    return v


IsoDatetime = Annotated[datetime, BeforeValidator(_not_a_number), AfterValidator(_plannable_year)]
"""An ISO 8601 string only: a bare number is not taken for seconds since 1970; a year that can be planned."""


class TimeRange(_Strict):
    """Frames are stepped in UTC from ``start`` to ``end`` inclusive."""

    start: IsoDatetime = Field(description="ISO 8601; without an offset, local time in location.timezone")
    end: IsoDatetime = Field(description="ISO 8601; without an offset, local time in location.timezone")
    step_s: Number = Field(ge=limits.MIN_TIME_STEP_S, le=366 * 86400.0,
                           description=f"seconds between frames (at least {limits.MIN_TIME_STEP_S:g})")
    daily_window: list[str] | None = Field(
        default=None,
        min_length=2,
        max_length=2,
        description='local times of day ["HH:MM", "HH:MM"]: start inclusive, end exclusive; may wrap past midnight',
    )
    skip_night: Flag = Field(default=False, description="drop frames whose sun is at or below the horizon")

    @field_validator("daily_window")
    @classmethod
    def _window(cls, v: list[str] | None) -> list[str] | None:
        if v is None:
            return v
        a, b = (_parse_clock(x) for x in v)
        if a == b:
            raise ValueError("daily_window start and end must differ")
        return v

    def window_clock(self) -> tuple[dtime, dtime] | None:
        if self.daily_window is None:
            return None
        return _parse_clock(self.daily_window[0]), _parse_clock(self.daily_window[1])


# ---------------------------------------------------------------------------
# camera


class Intrinsics(_Strict):
    """A calibrated pinhole in pixels (OpenCV's camera matrix, in the contract's pixel coordinates).

    The image spans ``[0, width_px] × [0, height_px]`` with row 0 at the top and
    pixel ``(i, j)`` centred at ``(i + 0.5, j + 0.5)``, so a centred principal
    point is ``(width_px / 2, height_px / 2)``. OpenCV puts pixel centres at
    integers: its ``cx`` is ``cx_px − 0.5`` (``POST /v1/calibrations`` converts).
    ``fx_px ≠ fy_px`` (non-square pixels) and a principal point anywhere, inside
    the image or not, are allowed.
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
    """

    model_config = ConfigDict(json_schema_extra={"examples": [{"k1": -0.25, "k2": 0.08, "p1": 0.001, "p2": -0.0015, "k3": 0.0}]})

    k1: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)
    k2: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)
    p1: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)
    p2: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)
    k3: Number = Field(default=0.0, ge=-_DISTORTION_LIMIT, le=_DISTORTION_LIMIT)

    @property
    def is_zero(self) -> bool:
        return not any((self.k1, self.k2, self.p1, self.p2, self.k3))

    def opencv(self) -> list[float]:
        """OpenCV's ``distCoeffs`` order: (k1, k2, p1, p2, k3)."""
        return [self.k1, self.k2, self.p1, self.p2, self.k3]


class CameraRotation(_Strict):
    """The camera's orientation as heading, tilt and roll (degrees)."""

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

    @property
    def pinhole_px(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels, whichever way the projection was given (pixel centres at i + 0.5)."""
        if self.intrinsics is not None:
            k = self.intrinsics
            return k.fx_px, k.fy_px, k.cx_px, k.cy_px
        f = self.width_px / 2.0 / math.tan(math.radians(self.horizontal_fov_deg) / 2.0)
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


# ---------------------------------------------------------------------------
# scene

ASSET_ID = re.compile(r"[0-9a-f]{64}")
"""An asset id: the SHA-256 of the file's bytes, lower-case hex (``shadowgt.assets``)."""
DEFAULT_OBJECT_COLOR = [0.7, 0.7, 0.7]


class _Object(_Strict):
    color: Color = Field(default_factory=lambda: list(DEFAULT_OBJECT_COLOR))


TileSide = Annotated[Number, Field(ge=limits.MIN_TEXTURE_TILE_M, le=limits.MAX_TEXTURE_TILE_M)]


class Texture(_Strict):
    """An image asset painted on a surface instead of a flat ``color`` (images only: masks never change).

    The image's 8-bit values are sRGB-encoded albedo: a texel of value v on a fully lit surface
    facing the sun shows as v, as ``color`` srgb_to_linear(v / 255) does. One tile covers
    ``size_m``, repeated; README's "Textures" section gives the mapping of each surface.
    """

    asset: str = Field(pattern=r"^[0-9a-f]{64}$",
                       description="image asset id (SHA-256 hex from POST /v1/assets, a PNG or JPEG)")
    size_m: Annotated[list[TileSide], Field(min_length=2, max_length=2,
                                            description="one tile's [width, height], metres")]


def _without_color_when_textured(model, handler):
    # The default colour is filled in when a texture is given; writing it out would make the stored
    # request (which workers validate again) hold both.
    data = handler(model)
    if getattr(model, "texture", None) is not None and isinstance(data, dict):
        data.pop("color", None)
    return data


class _Textured(_Object):
    texture: Texture | None = Field(default=None, description="an image instead of color (images only)")

    @model_serializer(mode="wrap")
    def _serialize(self, handler):
        return _without_color_when_textured(self, handler)

    @model_validator(mode="after")
    def _color_or_texture(self) -> "_Textured":
        if self.texture is not None and "color" in self.model_fields_set:
            raise RequestFieldError(("texture",), "give color or texture, not both")
        return self


class Box(_Textured):
    """An axis-aligned box turned by ``yaw_deg`` about the vertical through its centre."""

    type: Literal["box"]
    center_m: Vec3
    size_m: Annotated[list[PositiveLength], Field(min_length=3, max_length=3, description="[east, north, up] extents")]
    yaw_deg: Number = Field(default=0.0, ge=-360.0, le=360.0, description="counter-clockwise seen from above")



class Cylinder(_Object):
    """A vertical cylinder standing on ``base_m``."""

    type: Literal["cylinder"]
    base_m: Vec3
    radius_m: PositiveLength
    height_m: PositiveLength



class Sphere(_Object):
    type: Literal["sphere"]
    center_m: Vec3
    radius_m: PositiveLength



class Cone(_Object):
    """A vertical (truncated) cone: ``radius_m`` at the base, ``top_radius_m`` at the top."""

    type: Literal["cone"]
    base_m: Vec3
    radius_m: PositiveLength
    height_m: PositiveLength
    top_radius_m: Number = Field(default=0.0, ge=0.0, le=limits.MAX_SCENE_EXTENT_M)



def _geos_reason(polygon, x0: float, y0: float) -> str:
    """GEOS's reason, e.g. ``Self-intersection at [2.4, 0]``, in the request's own coordinates."""
    reason = shapely.is_valid_reason(polygon)
    m = re.fullmatch(r"([A-Za-z -]+)\[(\S+) (\S+)\]", reason)
    if m is None:
        return reason
    return f"{m.group(1).strip().lower()} at [{float(m.group(2)) + x0:g}, {float(m.group(3)) + y0:g}]"


class Prism(_Textured):
    """A footprint polygon (ENU east, north) extruded upwards: buildings."""

    type: Literal["prism"]
    footprint_m: Annotated[list[Vec2], Field(min_length=3, max_length=limits.MAX_PRISM_VERTICES)]
    base_z_m: Number = Field(default=0.0, ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M)
    height_m: PositiveLength

    @field_validator("footprint_m")
    @classmethod
    def _simple_polygon(cls, v: list[list[float]]) -> list[list[float]]:
        if v[0] == v[-1]:
            v = v[:-1]
        if len(v) < 3:
            raise ValueError("needs at least 3 distinct vertices")
        if len({(x, y) for x, y in v}) != len(v):
            raise ValueError("vertices must not repeat")
        pts = np.asarray(v, dtype=float)
        # Relative to the first vertex, so a small footprint far from the origin keeps its precision.
        x0, y0 = pts[0]
        rel = pts - pts[0]
        nxt = np.roll(rel, -1, axis=0)
        area2 = float(np.sum(rel[:, 0] * nxt[:, 1] - nxt[:, 0] * rel[:, 1]))
        size = float(np.abs(rel).max())
        if abs(area2) <= 1e-12 * size * size:
            raise ValueError("polygon has zero area")
        # GEOS (through shapely) checks the ring in O(n log n): a crossing, a touch at a vertex
        # and an edge running back over another all make it invalid.
        ring = shapely.Polygon(rel)
        if not shapely.is_valid(ring):
            raise ValueError(f"polygon edges cross or touch (the footprint must be a simple polygon): "
                             f"{_geos_reason(ring, x0, y0)}")
        return v

    holes_m: Annotated[
        list[Annotated[list[Vec2], Field(min_length=3, max_length=limits.MAX_PRISM_VERTICES)]],
        Field(default_factory=list, max_length=limits.MAX_POLYGON_HOLES,
              description="interior rings (courtyards) inside footprint_m: simple, not overlapping each other"),
    ]

    @model_validator(mode="after")
    def _holes_inside(self) -> "Prism":
        if self.holes_m:
            rings = [_open_ring(h) for h in self.holes_m]
            check_polygon_rings(self.footprint_m, rings, loc=("holes_m",))
            self.holes_m = [[list(p) for p in r] for r in rings]
        return self


def _open_ring(ring) -> list[tuple[float, float]]:
    """A ring's vertices without the repeated closing one (GeoJSON rings repeat it)."""
    pts = [(float(p[0]), float(p[1])) for p in ring]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    return pts


def check_polygon_rings(shell, holes, *, loc: tuple) -> None:
    """Check a polygon with holes with shapely; a RequestFieldError naming ``loc`` (+ the ring) when bad.

    ``shell`` must be a simple polygon with area; each hole a simple ring with
    area, inside the shell, sharing no area or edge with another hole (a
    single touching point, which OGC allows, is accepted).
    """
    from shapely import Polygon
    from shapely.validation import explain_validity

    shell = _open_ring(shell)
    outer = Polygon(shell)
    if len(set(shell)) < 3 or not outer.is_valid or outer.area <= 0.0:
        raise RequestFieldError(loc[:-1] + ("footprint_m",) if loc[-1] == "holes_m" else loc + (0,),
                                f"the outer ring is not a simple polygon with area ({explain_validity(outer)})")
    for k, hole in enumerate(holes):
        where = loc + (k,) if loc[-1] == "holes_m" else loc + (k + 1,)
        ring = _open_ring(hole)
        if len(ring) < 3 or len(set(ring)) != len(ring):
            raise RequestFieldError(where, "a hole needs at least 3 distinct vertices, none repeated")
        inner = Polygon(ring)
        if not inner.is_valid or inner.area <= 0.0:
            raise RequestFieldError(where, f"the hole is not a simple polygon with area ({explain_validity(inner)})")
        if not outer.contains(inner):
            raise RequestFieldError(where, "the hole must lie inside the outer ring")
        whole = Polygon(shell, [_open_ring(h) for h in holes[: k + 1]])
        if not whole.is_valid:
            raise RequestFieldError(where, f"the hole overlaps or touches another ring ({explain_validity(whole)})")


class Mesh(_Object):
    """A triangle mesh from an uploaded asset, placed, turned and scaled.

    File coordinates are metres in the scene's axes (x east, y north, z up);
    ``up_axis: "y"`` (glTF's convention) reads file (x, y, z) as scene
    (x, −z, y). A file point ``p`` lands at ``position_m + Rz(yaw_deg) · (scale · p)``,
    yaw counter-clockwise seen from above (as ``box``).
    """

    type: Literal["mesh"]
    asset: str = Field(min_length=1, max_length=4096,
                       description="asset id (SHA-256 hex from POST /v1/assets); shadowgt render and shadowgt.render "
                                   "also take a file path relative to the request file")
    position_m: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="where the file's origin goes")
    yaw_deg: Number = Field(default=0.0, ge=-360.0, le=360.0, description="counter-clockwise seen from above")
    scale: Number = Field(default=1.0, gt=0.0, le=limits.MAX_MESH_SCALE, description="file units → metres")
    up_axis: Literal["z", "y"] = Field(default="z", description='"z": file z is up; "y": file y is up (glTF)')

    _geometry: tuple | None = PrivateAttr(default=None)

    @field_validator("asset")
    @classmethod
    def _id_or_path(cls, v: str, info: ValidationInfo) -> str:
        if not ASSET_ID.fullmatch(v) and (info.context or {}).get("mesh_loader") is None:
            raise ValueError("must be an asset id: the 64 hex digits POST /v1/assets answers "
                             "(file paths are taken only by shadowgt render and shadowgt.render)")
        return v

    @model_validator(mode="after")
    def _load_path(self, info: ValidationInfo) -> "Mesh":
        # shadowgt render / shadowgt.render pass a loader for paths (shadowgt.assets.path_mesh_loader).
        loader = (info.context or {}).get("mesh_loader")
        if loader is not None and not ASSET_ID.fullmatch(self.asset):
            try:
                self._geometry = loader(self.asset)
            except ValueError as e:
                raise RequestFieldError(("asset",), getattr(e, "msg", str(e))) from None
        return self

    def attach_geometry(self, vertices, triangles) -> None:
        """Use these (N, 3) vertices and (M, 3) triangles (the file's axes) instead of loading the asset."""
        self._geometry = (vertices, triangles)

    @property
    def attached_geometry(self):
        """(vertices, triangles) when loaded or attached, else None (``shadowgt.scene`` loads the asset)."""
        return self._geometry


class Buildings(_Object):
    """Building footprints from a map (GeoJSON, WGS84 lon/lat), each extruded to its height.

    Polygon and MultiPolygon features; interior rings are courtyards. A
    feature's height is ``properties[height_property]`` (a number, or a string
    such as ``"12.5"``), else ``default_height_m``. Footprints are converted to
    the scene's east/north metres around the request's ``location`` (see
    :mod:`shadowgt.geo`), every polygon a prism with holes from ``base_z_m``.
    """

    type: Literal["buildings"]
    geojson: dict[str, Any] = Field(description="a GeoJSON FeatureCollection or Feature (RFC 7946: WGS84 lon/lat)")
    height_property: str = Field(default="height", min_length=1, max_length=128,
                                 description="the feature property that holds the height in metres")
    default_height_m: Annotated[Number, Field(gt=limits.MIN_OBJECT_SIZE_M, le=limits.MAX_BUILDING_HEIGHT_M)] | None = Field(
        default=None, description="height of features without a usable height property; none: such a feature is an error")
    base_z_m: Number = Field(default=0.0, ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M)

    _polygons: list = PrivateAttr(default_factory=list)
    """(the polygon's GeoJSON loc, shell lon/lat (n, 2), holes [(k, 2)], height_m) of every polygon."""
    _polygon_feature: list = PrivateAttr(default_factory=list)
    """The feature index (in the GeoJSON's order) of every polygon; a feature's polygons are consecutive."""
    _feature_names: list = PrivateAttr(default_factory=list)
    """Every feature's GeoJSON ``id`` (else its ``properties.name``) as text, or None: data only."""
    _footprints: list | None = PrivateAttr(default=None)
    """The polygons in scene ENU: (loc, shell (n, 2), holes, height_m); set by the JobRequest."""

    @model_validator(mode="after")
    def _read_geojson(self) -> "Buildings":
        self._polygons, self._polygon_feature, self._feature_names = _geojson_polygons(
            self.geojson, self.height_property, self.default_height_m)
        return self

    @property
    def feature_count(self) -> int:
        """GeoJSON features (each with at least one polygon): one instance id each with ``output.instances``."""
        return len(self._feature_names)

    @property
    def feature_names(self) -> list:
        """Each feature's GeoJSON ``id`` (else ``properties.name``) as text, or None."""
        return list(self._feature_names)

    def feature_footprints(self) -> list[list]:
        """The polygons of each feature, in feature order: a list a feature of :meth:`footprints` entries."""
        out: list[list] = [[] for _ in self._feature_names]
        for f, fp in zip(self._polygon_feature, self.footprints()):
            out[f].append(fp)
        return out

    def place(self, location: "Location") -> None:
        """Convert the footprints to ENU metres around ``location`` (the JobRequest does it)."""
        import numpy as np
        from shadowgt.geo import lonlat_to_enu

        rings = [r for _, shell, holes, _ in self._polygons for r in [shell, *holes]]
        if not rings:
            self._footprints = []
            return
        flat = np.vstack(rings)
        enu = lonlat_to_enu(flat[:, 0], flat[:, 1], origin_latitude_deg=location.latitude_deg,
                            origin_longitude_deg=location.longitude_deg, origin_height_m=location.elevation_m)[:, :2]
        if not np.isfinite(enu).all() or np.abs(enu).max() > limits.MAX_SCENE_EXTENT_M:
            raise RequestFieldError(("geojson",), f"footprints must lie within {limits.MAX_SCENE_EXTENT_M:g} m of location")
        out, i = [], 0
        for loc, shell, holes, height in self._polygons:
            conv = []
            for r in [shell, *holes]:
                conv.append(enu[i:i + len(r)])
                i += len(r)
            # The map is smooth: a valid lon/lat polygon stays valid, but check what POV-Ray gets.
            check_polygon_rings([tuple(p) for p in conv[0]], [[tuple(p) for p in h] for h in conv[1:]], loc=loc)
            out.append((loc, conv[0], conv[1:], height))
        self._footprints = out

    def footprints(self) -> list:
        """Every polygon in scene ENU metres: (GeoJSON loc, shell (n, 2), holes [(k, 2)], height_m)."""
        if self._footprints is None:
            raise ValueError("buildings are placed by their JobRequest's location (Buildings.place)")
        return self._footprints


def _height_of(props, name: str) -> float | None:
    """A usable height in metres from a feature's properties, else None."""
    if not isinstance(props, dict):
        return None
    v = props.get(name)
    if isinstance(v, str):
        m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*(?:m)?\s*", v)
        v = float(m.group(1)) if m else None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        v = float(v)
    except OverflowError:
        return None
    if not math.isfinite(v) or not limits.MIN_OBJECT_SIZE_M < v <= limits.MAX_BUILDING_HEIGHT_M:
        return None
    return v


def _ring_lonlat(ring, loc: tuple):
    import numpy as np

    if not isinstance(ring, list) or len(ring) < 4:
        raise RequestFieldError(loc, "a linear ring needs at least 4 positions (the first repeated last)")
    if len(ring) > limits.MAX_BUILDING_VERTICES:
        raise RequestFieldError(loc, f"the buildings have more than {limits.MAX_BUILDING_VERTICES} positions")
    pts = []
    for j, pos in enumerate(ring):
        if (not isinstance(pos, list) or not 2 <= len(pos) <= 3
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in pos)):
            raise RequestFieldError(loc + (j,), "a position is [longitude, latitude] or [longitude, latitude, height]")
        try:
            lon, lat = float(pos[0]), float(pos[1])
        except OverflowError:  # a JSON integer of 400 digits
            lon = lat = math.inf
        if not (math.isfinite(lon) and math.isfinite(lat) and -180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            raise RequestFieldError(loc + (j,), "longitude must be in [-180, 180] and latitude in [-90, 90] degrees")
        pts.append((lon, lat))
    pts = _open_ring(pts)
    if len(set(pts)) != len(pts):
        raise RequestFieldError(loc, "a ring's positions must not repeat (but for the closing one)")
    return np.array(pts, dtype=float)


def _feature_name(feat: dict) -> str | None:
    """A feature's GeoJSON ``id`` (RFC 7946 §3.2: a string or a number), else a text ``properties.name``."""
    fid = feat.get("id")
    if isinstance(fid, str) or (isinstance(fid, (int, float)) and not isinstance(fid, bool)
                                and (not isinstance(fid, float) or math.isfinite(fid))):
        return str(fid)
    props = feat.get("properties")
    name = props.get("name") if isinstance(props, dict) else None
    return name if isinstance(name, str) else None


def _geojson_polygons(gj, height_property: str, default_height_m: float | None) -> tuple[list, list, list]:
    """Every polygon of a GeoJSON FeatureCollection or Feature, checked; see :class:`Buildings`.

    Returns the polygons, each polygon's feature index, and each feature's name (:func:`_feature_name`).
    """
    if not isinstance(gj, dict) or gj.get("type") not in ("FeatureCollection", "Feature"):
        raise RequestFieldError(("geojson", "type"), 'must be "FeatureCollection" or "Feature"')
    if gj["type"] == "Feature":
        features = [(("geojson",), gj)]
    else:
        feats = gj.get("features")
        if not isinstance(feats, list):
            raise RequestFieldError(("geojson", "features"), "must be a list of features")
        if len(feats) > limits.MAX_BUILDING_FEATURES:
            raise RequestFieldError(("geojson", "features"), f"at most {limits.MAX_BUILDING_FEATURES} features")
        features = [(("geojson", "features", k), f) for k, f in enumerate(feats)]
    out, feature_of, names, vertices = [], [], [], 0
    for loc, feat in features:
        if not isinstance(feat, dict) or feat.get("type") != "Feature":
            raise RequestFieldError(loc + ("type",), 'must be "Feature"')
        geom = feat.get("geometry")
        if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "MultiPolygon"):
            raise RequestFieldError(loc + ("geometry", "type"), 'building footprints must be "Polygon" or "MultiPolygon"')
        height = _height_of(feat.get("properties"), height_property)
        if height is None:
            height = default_height_m
        if height is None:
            raise RequestFieldError(
                loc + ("properties", height_property),
                f"needs a height in metres (a number in ({limits.MIN_OBJECT_SIZE_M:g}, {limits.MAX_BUILDING_HEIGHT_M:g}]), "
                "or give default_height_m")
        coords = geom.get("coordinates")
        cloc = loc + ("geometry", "coordinates")
        polys = [(cloc, coords)] if geom["type"] == "Polygon" else (
            [(cloc + (i,), p) for i, p in enumerate(coords)] if isinstance(coords, list) else None)
        if not polys:
            raise RequestFieldError(cloc, "must be a list of polygons" if polys is None else "has no polygon")
        for ploc, rings in polys:
            if not isinstance(rings, list) or not rings:
                raise RequestFieldError(ploc, "a polygon is a list of linear rings: the outline, then its holes")
            if len(rings) - 1 > limits.MAX_POLYGON_HOLES:
                raise RequestFieldError(ploc, f"at most {limits.MAX_POLYGON_HOLES} holes a polygon")
            arrays = [_ring_lonlat(r, ploc + (i,)) for i, r in enumerate(rings)]
            vertices += sum(len(a) for a in arrays)
            if vertices > limits.MAX_BUILDING_VERTICES:
                raise RequestFieldError(ploc, f"the buildings have more than {limits.MAX_BUILDING_VERTICES} positions")
            check_polygon_rings([tuple(p) for p in arrays[0]], [[tuple(p) for p in a] for a in arrays[1:]], loc=ploc)
            out.append((ploc, arrays[0], arrays[1:], height))
            feature_of.append(len(names))
            if len(out) > limits.MAX_BUILDING_POLYGONS:
                raise RequestFieldError(ploc, f"at most {limits.MAX_BUILDING_POLYGONS} polygons")
        names.append(_feature_name(feat))
    return out, feature_of, names


class CrownShape(str, Enum):
    ellipsoid = "ellipsoid"
    cone = "cone"


class Tree(_Strict):
    """A trunk (vertical cylinder) and a crown (ellipsoid or cone) above it."""

    type: Literal["tree"]
    base_m: Vec3
    trunk_radius_m: PositiveLength
    trunk_height_m: PositiveLength
    crown_radius_m: PositiveLength
    crown_height_m: PositiveLength
    crown_shape: CrownShape = CrownShape.ellipsoid
    trunk_color: Color = Field(default_factory=lambda: [0.35, 0.25, 0.15])
    crown_color: Color = Field(default_factory=lambda: [0.2, 0.45, 0.15])



SceneObject = Annotated[Union[Box, Cylinder, Sphere, Cone, Prism, Tree, Mesh, Buildings], Field(discriminator="type")]

Elevation = Annotated[Number, Field(ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M)]


class Heightfield(_Strict):
    """Terrain: ground heights on a regular grid, two triangles a cell.

    Row ``r``, column ``k`` of ``elevations_m`` is the height at
    ``(x0 + k·cell_m, y0 + r·cell_m)``: rows go north, columns east. Cell
    ``(r, k)`` is split along its south-west to north-east diagonal. Outside
    the grid the ground is the plane at ``ground.z_m``, which must not lie
    above any elevation (it would hide the terrain); the grid's edges are
    closed by vertical walls down to that plane.
    """

    origin_m: Vec2 = Field(description="[x0, y0]: the grid's south-west sample, ENU metres")
    cell_m: PositiveLength = Field(description="distance between neighbouring samples, metres")
    elevations_m: Annotated[
        list[Annotated[list[Elevation], Field(min_length=2, max_length=limits.MAX_HEIGHTFIELD_SIDE)]],
        Field(min_length=2, max_length=limits.MAX_HEIGHTFIELD_SIDE,
              description="ground heights (m): rows going north, columns going east"),
    ]

    @model_validator(mode="after")
    def _grid(self) -> "Heightfield":
        cols = len(self.elevations_m[0])
        for r, row in enumerate(self.elevations_m):
            if len(row) != cols:
                raise RequestFieldError(("elevations_m", r), f"every row must have {cols} columns like row 0, got {len(row)}")
        if cols * len(self.elevations_m) > limits.MAX_HEIGHTFIELD_SAMPLES:
            raise RequestFieldError(("elevations_m",), f"at most {limits.MAX_HEIGHTFIELD_SAMPLES} samples (rows × columns)")
        for i, n in enumerate((cols, len(self.elevations_m))):
            far = self.origin_m[i] + (n - 1) * self.cell_m
            if abs(far) > limits.MAX_SCENE_EXTENT_M:
                raise RequestFieldError(("cell_m",), f"the grid must lie within {limits.MAX_SCENE_EXTENT_M:g} m of the origin")
        return self

    def height_at(self, x: float, y: float) -> float | None:
        """The terrain height at (x, y) on its triangles, or None outside the grid."""
        fx = (x - self.origin_m[0]) / self.cell_m
        fy = (y - self.origin_m[1]) / self.cell_m
        rows, cols = len(self.elevations_m), len(self.elevations_m[0])
        if not (0.0 <= fx <= cols - 1 and 0.0 <= fy <= rows - 1):
            return None
        k, r = min(int(fx), cols - 2), min(int(fy), rows - 2)
        u, v = fx - k, fy - r
        z = self.elevations_m
        z00, z10, z01, z11 = z[r][k], z[r][k + 1], z[r + 1][k], z[r + 1][k + 1]
        if u >= v:  # the south-east triangle (p00, p10, p11)
            return z00 + u * (z10 - z00) + v * (z11 - z10)
        return z00 + v * (z01 - z00) + u * (z11 - z01)  # the north-west one (p00, p11, p01)


class Ground(_Strict):
    color: Color = Field(default_factory=lambda: [0.6, 0.6, 0.6])
    texture: Texture | None = Field(default=None, description="an image instead of color, in plan view (images only)")

    @model_serializer(mode="wrap")
    def _serialize(self, handler):
        return _without_color_when_textured(self, handler)
    z_m: Number = Field(default=0.0, ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M, description="height of the ground plane")
    heightfield: Heightfield | None = Field(default=None, description="terrain over part of the ground; the plane at z_m elsewhere")

    @model_validator(mode="after")
    def _color_or_texture(self) -> "Ground":
        if self.texture is not None and "color" in self.model_fields_set:
            raise RequestFieldError(("texture",), "give color or texture, not both")
        return self

    @model_validator(mode="after")
    def _terrain_above_plane(self) -> "Ground":
        if self.heightfield is not None:
            for r, row in enumerate(self.heightfield.elevations_m):
                for k, z in enumerate(row):
                    if z < self.z_m:
                        raise RequestFieldError(
                            ("heightfield", "elevations_m", r, k),
                            f"{z:g} m is below ground.z_m ({self.z_m:g} m), whose plane would hide it: "
                            "lower z_m to the lowest elevation")
        return self


class LightingModel(str, Enum):
    default = "default"
    clear_sky = "clear_sky"


class Lighting(_Strict):
    """How the images are lit (masks never depend on it)."""

    model: LightingModel = Field(
        default=LightingModel.default,
        description='"default": sun 0.8 and sky 0.2 at every frame; "clear_sky": the sun ∝ DNI and the sky ∝ DHI of '
                    "pvlib's Ineichen clear sky at each frame's time and place, one exposure for the sequence")
    linke_turbidity: Number | None = Field(
        default=None, gt=0.0, le=10.0,
        description="clear_sky: Linke turbidity; null takes pvlib's monthly climatology at the place")


class Scene(_Strict):
    ground: Ground = Field(default_factory=Ground)
    objects: list[SceneObject] = Field(default_factory=list, max_length=limits.MAX_OBJECTS_PER_SCENE)
    lighting: Lighting = Field(default_factory=Lighting)


# ---------------------------------------------------------------------------
# output


class MaskMethod(str, Enum):
    exact = "exact"
    difference = "difference"


class DistortionOutput(str, Enum):
    none = "none"
    apply = "apply"


DISTORTED_MAX_IMAGE_PIXELS = limits.MAX_IMAGE_PIXELS // 4
"""``output.distortion: "apply"`` renders an undistorted canvas sampled twice a pixel side
(``shadowgt.pipeline.CANVAS_SUPERSAMPLE``): the frame may have a quarter of the usual pixels."""


class Output(_Strict):
    mask_method: MaskMethod = MaskMethod.exact
    threshold: Number | None = Field(
        default=None,
        gt=0.0,
        le=1.0,
        description="difference method: linear-light drop (largest channel) that marks a cast shadow; default from the sun",
    )
    images: Flag = Field(default=True, description="also store the image with shadows and the shadowless one")
    antialias: Flag = Field(default=False, description="anti-alias the rendered images (the exact mask is always sampled at pixel centres)")
    distortion: DistortionOutput = Field(
        default=DistortionOutput.none,
        description='"none": masks and images are undistorted (the pinhole of camera.intrinsics); '
                    '"apply": they carry camera.distortion, to overlay the raw frames',
    )
    attached_shadow_mask: Flag = Field(
        default=False,
        description="also store the self (attached) shadow mask of each frame, attached/000000.png (exact method only)",
    )
    reuse_tolerance_px: Number | None = Field(
        default=None,
        gt=0.0,
        le=10.0,
        description="opt-in: reuse the last rendered frame while no shadow tip has moved by this many pixels since it",
    )
    instances: Flag = Field(
        default=False,
        description="also store objects/ and shadows/ (16-bit instance ids: the instance seen, and the nearest "
                    "one blocking the sun; one id an object, a buildings object one a GeoJSON feature, at most "
                    "65535), instances.csv and COCO/SOBA-style annotations.json (exact method only)",
    )
    penumbra: Flag = Field(
        default=False,
        description="also store penumbra/000000.png: 255 × the fraction of the solar disc a cast shadow hides "
                    "at the pixel (0 lit, 255 umbra; exact method only)",
    )
    penumbra_samples: int = Field(
        default=96,
        ge=8,
        le=1024,
        strict=True,
        description="directions sampled on the solar disc for output.penumbra: two thirds evenly over its area (they give the fraction), one third on its rim (they bound the umbra and the lit set)",
    )

    @model_validator(mode="after")
    def _threshold_only_for_difference(self) -> "Output":
        if self.threshold is not None and self.mask_method is not MaskMethod.difference:
            raise ValueError('threshold applies only to mask_method "difference"')
        if self.attached_shadow_mask and self.mask_method is not MaskMethod.exact:
            raise _field_error(("attached_shadow_mask",), 'needs mask_method "exact" (the attached shadow comes from its mask pass)')
        if self.instances and self.mask_method is not MaskMethod.exact:
            raise _field_error(("instances",), 'needs mask_method "exact" (the shadow ids come from mask passes)')
        if self.penumbra and self.mask_method is not MaskMethod.exact:
            raise _field_error(("penumbra",), 'needs mask_method "exact" (each disc sample is an exact mask pass)')
        if self.penumbra and self.reuse_tolerance_px is not None:
            raise _field_error(("penumbra",), "cannot be combined with reuse_tolerance_px (a reused frame would "
                                              "copy another sun's penumbra)")
        return self


# ---------------------------------------------------------------------------
# the job request


EXAMPLE_REQUEST = {
    "location": {"latitude_deg": 20.57, "longitude_deg": -100.37, "elevation_m": 1857,
                 "timezone": "America/Mexico_City", "north_reference": "true"},
    "time": {"start": "2012-06-23T15:00:00", "end": "2012-06-23T20:00:00", "step_s": 60},
    "camera": {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50,
               "width_px": 512, "height_px": 384},
    "scene": {"ground": {"color": [0.6, 0.6, 0.6]},
              "objects": [{"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0,
                           "color": [0.9, 0.8, 0.2]}]},
    "output": {"mask_method": "exact", "images": True},
}


class JobRequest(_Strict):
    """A whole job: where, when, seen from where, what, and what to deliver."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra={"examples": [EXAMPLE_REQUEST]})

    location: Location
    time: TimeRange
    camera: Camera
    scene: Scene = Field(default_factory=Scene)
    output: Output = Field(default_factory=Output)

    @model_validator(mode="after")
    def _cross_checks(self) -> "JobRequest":
        check_time_range(self.location, self.time)
        if self.output.instances:
            # Before the buildings are placed: a scene over the limit costs no map conversion.
            ids = sum(o.feature_count if isinstance(o, Buildings) else 1 for o in self.scene.objects)
            if ids > limits.MAX_INSTANCE_IDS:
                raise _field_error(("output", "instances"),
                                   f"the scene has {ids} instances (one an object, one a feature of a buildings "
                                   f"object); the 16-bit id PNGs hold at most {limits.MAX_INSTANCE_IDS}")
        if (self.output.distortion is DistortionOutput.apply
                and self.camera.width_px * self.camera.height_px > DISTORTED_MAX_IMAGE_PIXELS):
            raise _field_error(("output", "distortion"),
                               f'"apply" renders an undistorted canvas sampled twice a pixel side: width_px × height_px '
                               f'must then be at most {DISTORTED_MAX_IMAGE_PIXELS} pixels (2048 × 1536)')
        if self.camera.position_m[2] <= self.scene.ground.z_m:
            raise _field_error(("camera", "position_m"), "the camera must be above the ground plane")
        hf = self.scene.ground.heightfield
        if hf is not None:
            under = hf.height_at(*self.camera.position_m[:2])
            if under is not None and self.camera.position_m[2] <= under:
                raise _field_error(("camera", "position_m"), f"the camera must be above the terrain ({under:g} m there)")
        return self

    @model_validator(mode="after")
    def _real_scene(self, info: ValidationInfo) -> "JobRequest":
        # Buildings are placed around the location; mesh assets are checked for the caller
        # when the validation context holds the asset store (the API).
        for n, obj in enumerate(self.scene.objects):
            if isinstance(obj, Buildings):
                try:
                    obj.place(self.location)
                except RequestFieldError as e:
                    raise _field_error(("scene", "objects", n, *e.loc), e.msg) from None
        textures = textured_surfaces(self)
        distinct = list(dict.fromkeys(t.asset for _, t in textures))
        if len(distinct) > limits.MAX_TEXTURES_PER_SCENE:
            loc = next(loc for loc, t in textures if t.asset == distinct[limits.MAX_TEXTURES_PER_SCENE])
            raise _field_error((*loc, "asset"), f"a scene may use at most {limits.MAX_TEXTURES_PER_SCENE} "
                                                "distinct texture images")
        ctx = info.context or {}
        if ctx.get("assets") is not None:
            check_assets(self, ctx["assets"], ctx.get("owner", ""))
        return self

    @property
    def start_utc(self) -> datetime:
        return localize(self.time.start, self.location.zone).astimezone(timezone.utc)

    @property
    def end_utc(self) -> datetime:
        return localize(self.time.end, self.location.zone).astimezone(timezone.utc)


def check_mesh_assets(request: "JobRequest", store, owner: str = "") -> None:
    """Every mesh object's asset exists for ``owner`` in ``store`` (a :class:`shadowgt.assets.AssetStore`)
    and is a mesh: the API checks before it queues a job or preview.

    Raises
    ------
    RequestFieldError
        Naming ``scene.objects.N.asset``.
    """
    from shadowgt.errors import JobNotFound

    for n, obj in enumerate(request.scene.objects):
        if not isinstance(obj, Mesh):
            continue
        loc = ("scene", "objects", n, "asset")
        try:
            info = store.get(obj.asset, owner)
        except JobNotFound:  # AssetNotFound
            raise RequestFieldError(loc, "no such asset (upload the mesh with POST /v1/assets and use its id)") from None
        if info.kind != "mesh":
            raise RequestFieldError(loc, f"asset {obj.asset} is an image, not a mesh")
        reach = obj.scale * max(abs(c) for corner in info.bounds_m for c in corner) + max(abs(c) for c in obj.position_m)
        if reach > limits.MAX_SCENE_EXTENT_M:
            raise RequestFieldError(("scene", "objects", n, "scale"),
                                    f"the placed mesh would reach {reach:.3g} m from the origin; at most "
                                    f"{limits.MAX_SCENE_EXTENT_M:g} m")


def textured_surfaces(request: "JobRequest") -> list[tuple[tuple, "Texture"]]:
    """Every texture of the scene with the path of the field holding it: ``("scene", "ground", "texture")``,
    ``("scene", "objects", N, "texture")``; ground first, then objects in order."""
    out = []
    if request.scene.ground.texture is not None:
        out.append((("scene", "ground", "texture"), request.scene.ground.texture))
    for n, obj in enumerate(request.scene.objects):
        if getattr(obj, "texture", None) is not None:
            out.append((("scene", "objects", n, "texture"), obj.texture))
    return out


def check_texture_assets(request: "JobRequest", store, owner: str = "") -> None:
    """Every texture's asset exists for ``owner`` in ``store`` and is an image (as :func:`check_mesh_assets`).

    Raises
    ------
    RequestFieldError
        Naming ``scene.ground.texture.asset`` or ``scene.objects.N.texture.asset``.
    """
    from shadowgt.errors import JobNotFound

    for loc, texture in textured_surfaces(request):
        try:
            info = store.get(texture.asset, owner)
        except JobNotFound:  # AssetNotFound
            raise RequestFieldError((*loc, "asset"), "no such asset (upload the image with POST /v1/assets "
                                                     "and use its id)") from None
        if info.kind != "image":
            raise RequestFieldError((*loc, "asset"), f"asset {texture.asset} is a {info.kind}, not an image")


def check_assets(request: "JobRequest", store, owner: str = "") -> None:
    """Every asset ``request`` names (mesh objects, textures) exists for ``owner`` and is of the right kind."""
    check_mesh_assets(request, store, owner)
    check_texture_assets(request, store, owner)


def check_time_range(location: Location, time_range: TimeRange) -> tuple[datetime, datetime]:
    """Cross-checks of a time range at a place; the aware (start, end)."""
    zone = location.zone
    try:
        start = localize(time_range.start, zone)
    except ValueError as e:
        raise _field_error(("time", "start"), str(e)) from None
    try:
        end = localize(time_range.end, zone)
    except ValueError as e:
        raise _field_error(("time", "end"), str(e)) from None
    if end < start:
        raise _field_error(("time", "end"), "must not be before time.start")
    # A float quotient: a step of 5e-324 s makes it infinite, which math.floor cannot take.
    ratio = (end - start).total_seconds() / time_range.step_s
    if not ratio < limits.MAX_TIME_STEPS:
        steps = "more than " + str(limits.MAX_TIME_STEPS) if not math.isfinite(ratio) else str(math.floor(ratio) + 1)
        raise _field_error(
            ("time", "step_s"), f"start to end makes {steps} steps; at most {limits.MAX_TIME_STEPS} are allowed"
        )
    steps = math.floor(ratio) + 1
    if steps > limits.MAX_TIME_STEPS:
        raise _field_error(
            ("time", "step_s"), f"start to end makes {steps} steps; at most {limits.MAX_TIME_STEPS} are allowed"
        )
    if location.north_reference is NorthReference.magnetic:
        from shadowgt.sun import magnetic_model_years

        lo, hi = magnetic_model_years()
        for name, t in (("start", start), ("end", end)):
            y = t.year + (t.timetuple().tm_yday - 1) / 365.25
            if not lo <= y < hi:
                raise _field_error(
                    ("time", name),
                    f"north_reference magnetic needs a date the World Magnetic Model covers ({lo:.0f}–{hi:.0f})",
                )
    return start, end


class RequestFieldError(ValueError):
    """A cross-field check that names the field it is about."""

    def __init__(self, loc: tuple[str, ...], msg: str):
        super().__init__(f"{'.'.join(map(str, loc))}: {msg}")
        self.loc = loc
        self.msg = msg


def _field_error(loc: tuple[str, ...], msg: str) -> ValueError:
    # pydantic reports a ValueError raised in a model validator at the model's
    # own location; prefixing the field path keeps the error naming the field.
    return RequestFieldError(loc, msg)


def format_validation_errors(exc) -> list[str]:
    """``pydantic.ValidationError`` → lines ``field.path: reason``."""
    from shadowgt.request_errors import plain_errors

    return [f"{'.'.join(map(str, e['loc'])) or '(body)'}: {e['msg']}" for e in plain_errors(exc.errors())]
