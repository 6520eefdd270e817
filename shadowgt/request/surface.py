"""How a surface looks: a flat linear-RGB ``color``, or an image ``texture`` instead."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_serializer, model_validator

from shadowgt import settings as limits
from shadowgt.request.base import Color, Number, RequestFieldError, _Strict


DEFAULT_OBJECT_COLOR = [0.7, 0.7, 0.7]
"""An object's linear RGB when it gives neither ``color`` nor ``texture``."""


class _Object(_Strict):
    """The base of every scene object but the tree: one flat ``color`` (linear RGB, default 0.7 grey)."""

    color: Color = Field(default_factory=lambda: list(DEFAULT_OBJECT_COLOR))


TileSide = Annotated[Number, Field(ge=limits.MIN_TEXTURE_TILE_M, le=limits.MAX_TEXTURE_TILE_M)]
"""One side of a texture tile in metres, 1 mm to 10 km."""


class Texture(_Strict):
    """An image asset painted on a surface instead of a flat ``color`` (images only: masks never change).

    The image's 8-bit values are sRGB-encoded albedo: a texel of value v on a fully lit surface
    facing the sun shows as v, as ``color`` srgb_to_linear(v / 255) does. One tile covers
    ``size_m``, repeated; README's "Textures" section gives the mapping of each surface.

    Attributes
    ----------
    asset : str
        An image asset's id: the 64 lower-case hex digits (SHA-256 of the file)
        that ``POST /v1/assets`` answers for a PNG or JPEG of the caller's key.
        At most 16 distinct images a scene.
    size_m : list of float
        One tile's ``[width, height]`` in metres, each 1 mm to 10 km; the image
        repeats without end.

    Notes
    -----
    Texture coordinates: u runs along the image left to right, v bottom to top.

    - ground (and terrain): plan view, u east, v north, tiles anchored at the
      scene's origin: tile ``(i, j)`` covers east ``[i·w, (i+1)·w)``, north
      ``[j·h, (j+1)·h)``;
    - box: in the box's own axes (``yaw_deg`` turns the texture with it); each
      wall left to right as seen from outside, from its bottom-left corner, v up
      from the box's base; the top in plan view from its south-west corner;
    - prism: the top in plan view like the ground; a wall with outward normal
      n has u = p · r (r = n turned 90° counter-clockwise) in metres from the
      origin, so walls facing the same way share one tile grid; v up from
      ``base_z_m``.

    Alpha is dropped (textures are opaque); EXIF orientation and ICC profiles
    are ignored. Masks, object ids and normals never see a texture.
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
    """A scene object that takes a ``texture`` instead of its ``color`` (not both)."""

    texture: Texture | None = Field(default=None, description="an image instead of color (images only)")

    @model_serializer(mode="wrap")
    def _serialize(self, handler):
        return _without_color_when_textured(self, handler)

    @model_validator(mode="after")
    def _color_or_texture(self) -> "_Textured":
        if self.texture is not None and "color" in self.model_fields_set:
            raise RequestFieldError(("texture",), "give color or texture, not both")
        return self
