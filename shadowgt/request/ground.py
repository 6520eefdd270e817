"""The ground: ``scene.ground`` (a plane, its colour or texture, and terrain over part of it)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_serializer, model_validator

from shadowgt import settings as limits
from shadowgt.request.base import Color, Number, PositiveLength, RequestFieldError, Vec2, _Strict
from shadowgt.request.surface import Texture, _without_color_when_textured


Elevation = Annotated[Number, Field(ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M)]
"""A ground height in metres (ENU up, the scene's z, not above ``ground.z_m``)."""


class Heightfield(_Strict):
    """Terrain: ground heights on a regular grid, two triangles a cell.

    Row ``r``, column ``k`` of ``elevations_m`` is the height at
    ``(x0 + k·cell_m, y0 + r·cell_m)``: rows go north, columns east. Cell
    ``(r, k)`` is split along its south-west to north-east diagonal. Outside
    the grid the ground is the plane at ``ground.z_m``, which must not lie
    above any elevation (it would hide the terrain); the grid's edges are
    closed by vertical walls down to that plane.

    Attributes
    ----------
    origin_m : list of float
        ``[x0, y0]``: the grid's south-west sample, ENU metres.
    cell_m : float
        Distance between neighbouring samples in metres, east and north alike.
    elevations_m : list of list of float
        Ground heights in metres (ENU up): 2 to 1025 rows going north, each of
        2 to 1025 columns going east, every row as long as the first; at most
        262,144 samples. None may lie below ``ground.z_m``.

    Notes
    -----
    The camera must be above the terrain at its ``(x, y)``. Terrain casts and
    receives shadows like any object.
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
    """The ground: a horizontal plane at ``z_m``, with terrain over part of it.

    Attributes
    ----------
    color : list of float, default [0.6, 0.6, 0.6]
        Linear RGB, each channel in [0, 1] (images only: masks never depend on it).
    texture : Texture, optional
        An image in plan view instead of ``color`` (give one, not both); on the
        terrain too.
    z_m : float, default 0
        Height of the ground plane in metres (ENU up). The camera must be above
        it.
    heightfield : Heightfield, optional
        Terrain over part of the ground; the plane at ``z_m`` elsewhere.
    """

    _schema_summary = False  # the contract's schema has no description for it

    color: Color = Field(default_factory=lambda: [0.6, 0.6, 0.6])
    texture: Texture | None = Field(default=None, description="an image instead of color, in plan view (images only)")
    z_m: Number = Field(default=0.0, ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M, description="height of the ground plane")
    heightfield: Heightfield | None = Field(default=None, description="terrain over part of the ground; the plane at z_m elsewhere")

    @model_serializer(mode="wrap")
    def _serialize(self, handler):
        return _without_color_when_textured(self, handler)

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
