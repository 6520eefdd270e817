"""Texture images as POV-Ray reads them: each asset normalised once into a plain 8-bit RGB PNG.

An uploaded PNG may be palette, grey, 16-bit, carry alpha (which POV-Ray's
``image_map`` turns into transparency) or a ``gAMA``/``iCCP`` chunk (which it
honours); a JPEG is decoded by whatever libjpeg POV-Ray links. So the worker
decodes the asset with Pillow and hands POV-Ray an 8-bit RGB PNG with no
colour chunks, which the scene reads with ``gamma srgb``: a texel's 8-bit
value v is the sRGB encoding of its albedo, whatever the upload was.
Alpha is dropped (textures are opaque), EXIF orientation is not applied (the
stored pixel order is the image).

The file POV-Ray reads is named by index (``tex0.png``, ``tex1.png`` …, in the
order :func:`shadowgt.request.textured_surfaces` first meets each asset),
never from the request.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from shadowgt.request import JobRequest, textured_surfaces
from shadowgt.settings import MAX_TEXTURES_PER_SCENE

FILE_NAME = re.compile(r"tex(\d+)\.png")
"""The only names a texture file POV-Ray reads may have (``povtemplates.foreign_words`` accepts them)."""


def file_name(index: int) -> str:
    return f"tex{int(index)}.png"


@dataclass(frozen=True)
class TextureImage:
    """One normalised texture: the PNG POV-Ray reads and its darkest texel."""

    png: bytes
    darkest_albedo: float
    """The smallest largest-channel linear albedo of any texel (the difference method's threshold)."""


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] → linear light (IEC 61966-2-1)."""
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def normalise(data: bytes) -> TextureImage:
    """An image asset's bytes (PNG or JPEG, already checked by :func:`shadowgt.assets.parse_asset`)
    as an 8-bit RGB PNG without colour chunks, and its darkest texel."""
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        if im.mode in ("I;16", "I;16B", "I;16L", "I"):
            # 16-bit grey: keep the top 8 bits (Pillow's convert("RGB") clips them instead).
            grey = (np.asarray(im, dtype=np.uint32) >> 8).astype(np.uint8)
            rgb = np.repeat(grey[..., None], 3, axis=2)
        else:
            rgb = np.asarray(im.convert("RGBA" if "A" in im.getbands() or im.mode == "P" else "RGB"))[..., :3]
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb), "RGB").save(buf, "PNG", compress_level=1)
    darkest = float(srgb_to_linear(rgb.max(axis=2).min() / 255.0))
    return TextureImage(buf.getvalue(), darkest)


@lru_cache(maxsize=MAX_TEXTURES_PER_SCENE)
def load(asset_id: str) -> TextureImage:
    """The normalised texture of an image asset in ``SHADOWGT_DATA_DIR``'s store, read without an owner
    check (the API checked the owner). Assets are content-addressed, so an id always means the same bytes;
    one scene's images are decoded once in a process (its scene and the difference threshold both ask)."""
    from shadowgt.assets import AssetError, AssetStore
    from shadowgt.settings import get_settings

    store = AssetStore.in_data_dir(get_settings().data_dir)
    info = store.get(asset_id, owner=None)
    if info.kind != "image":
        raise AssetError(f"asset {asset_id} is a {info.kind}, not an image", loc=("texture", "asset"))
    return normalise(store.data_path(asset_id).read_bytes())


def texture_indices(request: JobRequest) -> dict[str, int]:
    """Each distinct texture asset of the scene → its index (file ``tex<index>.png``)."""
    out: dict[str, int] = {}
    for _, t in textured_surfaces(request):
        out.setdefault(t.asset, len(out))
    return out
