"""Cast-shadow masks from rendered frames, and image encoding.

Two methods (CONTRACT.md ``output.mask_method``):

* :func:`exact_cast_shadow_mask` reads one flat-shaded render whose red
  channel is the sun with shadows, green the same sun shadowless and blue any
  surface: a surface facing the sun (green) that the sun does not reach (no
  red) is in a cast shadow. A surface facing away (no green) is in its own,
  attached shadow, which is not a cast shadow. No threshold, no material, no
  sun brightness enters.
  :func:`unpack_exact_mask_passes` reads several suns' passes from one render,
  :func:`unpack_cast_shadow_bits` three times as many suns' cast shadows alone.
* :func:`difference_cast_shadow_mask` is the paper's method: the shadowless
  render minus the render with shadows, in linear light, thresholded.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image

QUANTUM_16BIT = 1.0 / 65535.0
"""One step of POV-Ray's 16-bit output."""
MIN_DIFFERENCE_THRESHOLD = 2.0 * QUANTUM_16BIT
"""The default threshold never drops below this, safely above 16-bit quantisation."""
DEFAULT_THRESHOLD_FRACTION = 0.5
"""The default threshold is this fraction of the weakest direct sun on a horizontal surface."""


def exact_cast_shadow_mask(mask_pass: np.ndarray) -> np.ndarray:
    """Cast-shadow mask from an exact-mask render.

    Parameters
    ----------
    mask_pass : ndarray, shape (H, W, 3)
        Linear values in [0, 1]: red = lit by the sun with shadows, green =
        faces the sun (shadowless light), blue = a surface was hit.

    Returns
    -------
    ndarray of bool, shape (H, W)
        True where a surface faces the sun but the sun does not reach it.

    Examples
    --------
    >>> px = np.array([[[1, 1, 1], [0, 1, 1], [0, 0, 1], [0, 0, 0]]], dtype=float)
    >>> exact_cast_shadow_mask(px)
    array([[False,  True, False, False]])
    """
    r, g, b = mask_pass[..., 0], mask_pass[..., 1], mask_pass[..., 2]
    return (g > 0.5) & (r < 0.5) & (b > 0.5)


def unpack_exact_mask_passes(packed: np.ndarray, count: int) -> np.ndarray:
    """Exact-mask passes of ``count`` suns from one packed render.

    A packed frame (:attr:`shadowgt.scene.Pass.mask_packed`) lights the scene
    with two parallel lights a sun, as the exact-mask pass does, but sun
    ``j``'s lights weigh ``2**j`` steps of the output. With brilliance 0 a light
    adds its whole colour or nothing, so the output's red and green are
    integers whose bit ``j`` is sun ``j``'s red and green: one camera ray a
    pixel serves ``count`` suns, each exactly as its own pass would.

    Parameters
    ----------
    packed : ndarray of uint8 or uint16, shape (H, W, 3)
        The render's output values, unscaled: red = the suns with shadows,
        green = the suns shadowless, blue = 0 (no surface) or the largest value.
    count : int
        Suns in the frame, 1 to the bits of ``packed``'s type.

    Returns
    -------
    ndarray of uint8, shape (count, H, W, 3)
        Each sun's exact-mask pass, every channel 0 or 1, as
        :func:`exact_cast_shadow_mask` and :func:`attached_shadow_mask` read it.

    Raises
    ------
    ValueError
        When a bit above ``count`` is set, or a sun's red is set where its
        green is not (lit without facing the sun): not a packed render of ``count`` suns.

    Examples
    --------
    Sun 0 faces the first pixel but is blocked; sun 1 lights it. Nothing is hit at the second.

    >>> px = np.array([[[0b10, 0b11, 255], [0, 0, 0]]], dtype=np.uint8)
    >>> passes = unpack_exact_mask_passes(px, 2)
    >>> exact_cast_shadow_mask(passes[0]), exact_cast_shadow_mask(passes[1])
    (array([[ True, False]]), array([[False, False]]))
    """
    packed = np.asarray(packed)
    bits = packed.dtype.itemsize * 8
    if packed.dtype.kind != "u" or packed.ndim != 3 or packed.shape[2] != 3:
        raise ValueError("packed must be an unsigned integer array of shape (H, W, 3)")
    if not 1 <= count <= bits:
        raise ValueError(f"a {bits}-bit packed render holds 1 to {bits} suns, not {count}")
    red, green = packed[..., 0], packed[..., 1]
    if count < bits and ((red | green) >> count).any():
        raise ValueError(f"bits above the {count} suns are set")
    if (red & ~green).any():
        raise ValueError("a sun lights a surface that does not face it")
    shifts = np.arange(count, dtype=packed.dtype)[:, None, None]
    out = np.empty((count, *packed.shape), dtype=np.uint8)
    out[..., 0] = (red[None] >> shifts) & 1
    out[..., 1] = (green[None] >> shifts) & 1
    out[..., 2] = packed[None, ..., 2] > 0
    return out


def unpack_cast_shadow_bits(packed: np.ndarray, count: int) -> np.ndarray:
    """Cast-shadow masks of ``count`` suns from one render of their cast shadows alone.

    A cast-shadow frame (:attr:`shadowgt.scene.Pass.cast`) gives sun ``j`` a
    shadowless light of weight ``2**(j mod B)`` steps of the output (B bits a
    channel) in channel ``j div B`` (red, green, blue) and the same light with
    shadows at minus that weight. A light adds its whole colour or nothing, and
    a light casting shadows reaches only surfaces its shadowless twin reaches
    (both need the surface to face the sun), so bit ``j`` is set exactly where
    a surface faces sun ``j`` and sun ``j`` does not reach it: where
    :func:`exact_cast_shadow_mask` of sun ``j``'s exact-mask pass is True. One
    camera ray a pixel serves up to ``3 B`` suns.

    Parameters
    ----------
    packed : ndarray of uint8 or uint16, shape (H, W, 3)
        The render's output values, unscaled.
    count : int
        Suns in the frame, 1 to three times the bits of ``packed``'s type.

    Returns
    -------
    ndarray of bool, shape (count, H, W)
        Each sun's cast-shadow mask.

    Raises
    ------
    ValueError
        When a bit of no sun is set: not a cast-shadow render of ``count`` suns.

    Examples
    --------
    Twenty suns at 8 bits a channel: suns 1 (red's bit 1) and 17 (blue's bit 1) cast a shadow on
    the first pixel; nothing is in a cast shadow at the second.

    >>> px = np.array([[[0b10, 0, 0b10], [0, 0, 0]]], dtype=np.uint8)
    >>> np.flatnonzero(unpack_cast_shadow_bits(px, 20)[:, 0, 0])
    array([ 1, 17])
    """
    packed = np.asarray(packed)
    if packed.dtype.kind != "u" or packed.ndim != 3 or packed.shape[2] != 3:
        raise ValueError("packed must be an unsigned integer array of shape (H, W, 3)")
    bits = packed.dtype.itemsize * 8
    if not 1 <= count <= 3 * bits:
        raise ValueError(f"a {bits}-bit cast-shadow render holds 1 to {3 * bits} suns, not {count}")
    out = np.empty((count, *packed.shape[:2]), dtype=bool)
    for c in range(3):
        first, n = c * bits, min(bits, count - c * bits)
        channel = packed[..., c]
        if n <= 0:
            if channel.any():
                raise ValueError(f"bits above the {count} suns are set")
            continue
        if n < bits and (channel >> n).any():
            raise ValueError(f"bits above the {count} suns are set")
        shifts = np.arange(n, dtype=packed.dtype)[:, None, None]
        np.not_equal((channel[None] >> shifts) & 1, 0, out=out[first : first + n])
    return out


def attached_shadow_mask(mask_pass: np.ndarray) -> np.ndarray:
    """Self (attached) shadow: surfaces facing away from the sun, shape ``(H, W)``."""
    return (mask_pass[..., 2] > 0.5) & (mask_pass[..., 1] < 0.5)


def default_difference_threshold(sun_apparent_elevation_deg: float, darkest_albedo: float, sun_intensity: float) -> float:
    """The difference method's default threshold for one frame (linear light).

    A cast shadow removes the direct sun, which on a horizontal surface of
    albedo ``a`` is ``a · I · sin(elevation)``: half of that for the darkest
    colour in the scene separates shadow from light at any sun height, where a
    fixed 8-bit threshold finds nothing once the sun is low and the ground dark.
    Outside shadows the two renders are identical, so any positive threshold
    above quantisation keeps them out.
    """
    direct = darkest_albedo * sun_intensity * np.sin(np.radians(max(sun_apparent_elevation_deg, 0.0)))
    return float(max(DEFAULT_THRESHOLD_FRACTION * direct, MIN_DIFFERENCE_THRESHOLD))


def difference_cast_shadow_mask(with_shadows: np.ndarray, shadowless: np.ndarray, *, threshold: float) -> np.ndarray:
    """The paper's mask: ``shadowless − with_shadows`` > ``threshold`` in any channel.

    Parameters
    ----------
    with_shadows, shadowless : ndarray, shape (H, W, 3)
        Linear light in [0, 1].
    threshold : float
        Linear-light drop that marks a cast shadow.

    Returns
    -------
    ndarray of bool, shape (H, W)

    Examples
    --------
    >>> lit = np.full((1, 2, 3), 0.5); shade = lit.copy(); shade[0, 1] = 0.1
    >>> difference_cast_shadow_mask(shade, lit, threshold=0.01)
    array([[False,  True]])
    """
    drop = (shadowless - with_shadows).max(axis=-1)
    return drop > threshold


def linear_to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear RGB in [0, 1] → 8-bit sRGB (IEC 61966-2-1), same shape."""
    x = np.clip(linear, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def encode_png(array: np.ndarray, *, compress_level: int = 1) -> bytes:
    """``(H, W)`` uint8/bool → 8-bit grey PNG; ``(H, W, 3)`` uint8 → RGB PNG."""
    if array.dtype == bool:
        array = array.astype(np.uint8) * 255
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(array)).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


def read_mask_png(path: Path | str) -> np.ndarray:
    """A stored mask PNG as bool, shape ``(H, W)``."""
    with Image.open(path) as im:
        return np.asarray(im.convert("L")) > 127
