"""The scene's objects: ``box``, ``cylinder``, ``sphere``, ``cone``, ``prism``, ``tree``, ``mesh``
(and ``buildings``, :mod:`shadowgt.request.buildings`), one ``type`` each."""

from __future__ import annotations

import re
from enum import Enum
from typing import Annotated, Literal, Union

import numpy as np
import shapely
from pydantic import Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from shadowgt import settings as limits
from shadowgt.request.base import Color, Number, PositiveLength, RequestFieldError, Vec2, Vec3, _Strict
from shadowgt.request.buildings import Buildings
from shadowgt.request.polygons import _geos_reason, _open_ring, check_polygon_rings
from shadowgt.request.surface import _Object, _Textured


ASSET_ID = re.compile(r"[0-9a-f]{64}")
"""An asset id: the SHA-256 of the file's bytes, lower-case hex (``shadowgt.assets``)."""


class Box(_Textured):
    """An axis-aligned box turned by ``yaw_deg`` about the vertical through its centre.

    Attributes
    ----------
    type : "box"
    center_m : list of float
        The box's centre (half its height above its base), ENU metres.
    size_m : list of float
        Extents ``[east, north, up]`` in metres before the turn, each more than
        1 µm.
    yaw_deg : float, default 0
        Turn about the vertical through ``center_m`` in degrees,
        counter-clockwise seen from above (east towards north; the opposite
        sense of the camera's yaw), in [-360, 360].
    color : list of float, default [0.7, 0.7, 0.7]
        Linear RGB, each channel in [0, 1] (images only).
    texture : Texture, optional
        An image painted on the faces instead of ``color`` (give one, not both).
    """

    type: Literal["box"]
    center_m: Vec3
    size_m: Annotated[list[PositiveLength], Field(min_length=3, max_length=3, description="[east, north, up] extents")]
    yaw_deg: Number = Field(default=0.0, ge=-360.0, le=360.0, description="counter-clockwise seen from above")


class Cylinder(_Object):
    """A vertical cylinder standing on ``base_m``.

    Attributes
    ----------
    type : "cylinder"
    base_m : list of float
        The centre of its bottom disc, ENU metres.
    radius_m : float
        Radius in metres.
    height_m : float
        Height in metres, up from ``base_m``.
    color : list of float, default [0.7, 0.7, 0.7]
        Linear RGB, each channel in [0, 1] (images only: masks never depend on it).
    """

    type: Literal["cylinder"]
    base_m: Vec3
    radius_m: PositiveLength
    height_m: PositiveLength


class Sphere(_Object):
    """A sphere.

    Attributes
    ----------
    type : "sphere"
    center_m : list of float
        Its centre, ENU metres.
    radius_m : float
        Radius in metres.
    color : list of float, default [0.7, 0.7, 0.7]
        Linear RGB, each channel in [0, 1] (images only: masks never depend on it).
    """

    _schema_summary = False  # the contract's schema has no description for it

    type: Literal["sphere"]
    center_m: Vec3
    radius_m: PositiveLength


class Cone(_Object):
    """A vertical (truncated) cone: ``radius_m`` at the base, ``top_radius_m`` at the top.

    Attributes
    ----------
    type : "cone"
    base_m : list of float
        The centre of its bottom disc, ENU metres.
    radius_m : float
        Radius of the bottom disc in metres.
    height_m : float
        Height in metres, up from ``base_m``.
    top_radius_m : float, default 0
        Radius of the top disc in metres; 0 is a pointed cone.
    color : list of float, default [0.7, 0.7, 0.7]
        Linear RGB, each channel in [0, 1] (images only: masks never depend on it).
    """

    type: Literal["cone"]
    base_m: Vec3
    radius_m: PositiveLength
    height_m: PositiveLength
    top_radius_m: Number = Field(default=0.0, ge=0.0, le=limits.MAX_SCENE_EXTENT_M)


class Prism(_Textured):
    """A footprint polygon (ENU east, north) extruded upwards: buildings.

    Attributes
    ----------
    type : "prism"
    footprint_m : list of list of float
        The outline's vertices ``[east, north]`` in metres, 3 to 256, in either
        turning sense; a repeated closing vertex is dropped. A simple polygon
        with area: no repeated vertex, no edges crossing or touching.
    base_z_m : float, default 0
        Height of the bottom face in metres (ENU up).
    height_m : float
        Height in metres, up from ``base_z_m``.
    holes_m : list of list of list of float, default []
        Interior rings (courtyards), each like ``footprint_m``, at most 64:
        inside the outline, sharing no area or edge with another ring (a single
        touching point is allowed).
    color : list of float, default [0.7, 0.7, 0.7]
        Linear RGB, each channel in [0, 1] (images only).
    texture : Texture, optional
        An image painted on the faces instead of ``color`` (give one, not both).
    """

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


class Mesh(_Object):
    """A triangle mesh from an uploaded asset, placed, turned and scaled.

    File coordinates are metres in the scene's axes (x east, y north, z up);
    ``up_axis: "y"`` (glTF's convention) reads file (x, y, z) as scene
    (x, −z, y). A file point ``p`` lands at ``position_m + Rz(yaw_deg) · (scale · p)``,
    yaw counter-clockwise seen from above (as ``box``).

    Attributes
    ----------
    type : "mesh"
    asset : str
        A mesh asset's id (the 64 hex digits ``POST /v1/assets`` answers for an
        OBJ, PLY, STL, OFF or GLB file of the caller's key). ``shadowgt render``
        and :func:`shadowgt.render` also take a file path, relative to the
        request file.
    position_m : list of float, default [0, 0, 0]
        Where the file's origin goes, ENU metres.
    yaw_deg : float, default 0
        Turn about the vertical through ``position_m`` in degrees,
        counter-clockwise seen from above, in [-360, 360].
    scale : float, default 1
        File units → metres, in (0, 1e6]; the placed mesh must stay within
        ``MAX_SCENE_EXTENT_M`` of the origin.
    up_axis : {"z", "y"}, default "z"
        Which file axis is up: ``"y"`` is glTF's convention.
    color : list of float, default [0.7, 0.7, 0.7]
        Linear RGB, each channel in [0, 1] (images only: masks never depend on it).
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


class CrownShape(str, Enum):
    ellipsoid = "ellipsoid"
    cone = "cone"


class Tree(_Strict):
    """A trunk (vertical cylinder) and a crown (ellipsoid or cone) above it.

    Attributes
    ----------
    type : "tree"
    base_m : list of float
        The centre of the trunk's foot, ENU metres.
    trunk_radius_m, trunk_height_m : float
        The trunk's radius and height in metres; the crown starts at the
        trunk's top.
    crown_radius_m : float
        The crown's horizontal radius in metres.
    crown_height_m : float
        The crown's height in metres, up from the trunk's top.
    crown_shape : {"ellipsoid", "cone"}, default "ellipsoid"
        An ellipsoid (horizontal semi-axes ``crown_radius_m``, vertical
        ``crown_height_m / 2``) or a pointed cone standing on the trunk.
    trunk_color : list of float, default [0.35, 0.25, 0.15]
        Linear RGB of the trunk, each channel in [0, 1].
    crown_color : list of float, default [0.2, 0.45, 0.15]
        Linear RGB of the crown.
    """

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
"""One entry of ``scene.objects``: its ``type`` says which model reads it."""
