"""Deferred shading: a sequence's beauty images composed in numpy from buffers rendered once.

With a static camera and scene only the sun moves, so everything a beauty pixel
needs besides the sun is rendered once a sequence, by POV-Ray, into a
:class:`GBuffer`:

* **normals**: two flat passes lit by shadowless parallel lights along +x, +y,
  +z and along −x, −y, −z (one light a colour channel, Lambert with
  ``brilliance 1``, no ambient). A channel is ``max(0, n · axis)``, so the
  first pass minus the second is the shading normal POV-Ray itself lights
  with (interpolated on curved surfaces, turned towards the camera), exact to
  one 16-bit step, about 1.5e-5;
* **albedo**: the pigment alone (``ambient 1``, no light), black where no
  surface is hit; a pixel is a surface where its normal is not zero.

Each frame then takes the frame's sun vector and its exact-mask pass (which
POV-Ray traces anyway, only where a cast shadow can fall), and composes what
the direct image passes render (``povtemplates/batch.pov``, passes 1 and 2)::

    image      = albedo · (sky_ambient + sun · max(0, n · sun_dir) · lit)
    shadowless = albedo · (sky_ambient + sun · max(0, n · sun_dir))
    lit        = not in a cast shadow (the exact mask); the sky colour where no surface is hit

which equals a direct render to within one 8-bit sRGB level on every pixel
(``tests/test_deferred.py``; the benchmark checks every frame of its sweep).

The model is the whole of what the direct passes render, for every object type
and lighting a request can ask for: every surface has one finish (``diffuse 1``,
``brilliance 1``, no specular, ``ambient`` the frame's sky), so only the normal and
the pigment vary over the picture, and the buffers hold POV-Ray's own. Meshes,
buildings and terrain are triangles and prisms whose normals POV-Ray computes as for
any primitive (and turns towards the camera when a face is seen from behind, the same
in every pass); textures are in the pigment the albedo buffer renders; clear-sky
lighting (``scene.lighting``) is a sun intensity and a sky ambient a frame
(:attr:`shadowgt.passes.RenderJob.lighting`), which :meth:`GBuffer.compose` takes.
:func:`deferred_unsupported` says when a request needs more (the difference method,
whose image pair *is* its mask; an object type added later and not checked here) and
those keep rendering their images directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from enum import Enum

import numpy as np

from shadowgt import settings as cfg
from shadowgt.mask import linear_to_srgb8
from shadowgt.request import (Box, Buildings, Cone, Cylinder, DistortionOutput, JobRequest, MaskMethod, Mesh, Prism,
                             Sphere, Tree)
from shadowgt.scene import SKY_COLOR

DEFERRED_OBJECT_TYPES = (Box, Cylinder, Cone, Sphere, Prism, Tree, Mesh, Buildings)
"""Object types whose images deferred shading is checked to reproduce (``tests/test_deferred.py``): each
is painted by ``Surface`` with one finish and lit with POV-Ray's own normals. A type added later renders
its images directly until it is checked here and there."""
SRGB_LUT_STEPS = 65535
"""Linear light is looked up in a table of this many steps to 8-bit sRGB (POV-Ray's 16-bit output
has the same step): half a step is 7.6e-6, under a tenth of an 8-bit level where sRGB is steepest."""
HIT_MIN_NORMAL_L1 = 0.5
"""A pixel is a surface where |n_x| + |n_y| + |n_z| exceeds this (a unit normal has at least 1,
the background exactly 0)."""


class ImagesMethod(str, Enum):
    """How beauty images are made (``SHADOWGT_IMAGES_METHOD``)."""

    deferred = "deferred"
    """Composed in numpy from the sequence's :class:`GBuffer` and each frame's exact mask (the default)."""
    direct = "direct"
    """Two more POV-Ray passes a frame, with and without shadows (the old way; always used where
    :func:`deferred_unsupported` gives a reason)."""


def images_supersample(request: JobRequest) -> int:
    """Sub-samples a pixel side of ``request``'s deferred images: ``IMAGES_SUPERSAMPLE`` when they are
    anti-aliased (``output.antialias``), else 1 (pixel centres, like the mask)."""
    return cfg.IMAGES_SUPERSAMPLE if request.output.antialias else 1


def supersampled_samples(request: JobRequest) -> int:
    """Sub-samples a frame of anti-aliased deferred images: the canvas's pixels × ``IMAGES_SUPERSAMPLE``²
    (a distorted frame's canvas counted as the image at ``CANVAS_SUPERSAMPLE``, without its padding)."""
    from shadowgt.passes import CANVAS_SUPERSAMPLE

    cam, out = request.camera, request.output
    scale = cfg.IMAGES_SUPERSAMPLE * (CANVAS_SUPERSAMPLE if out.distortion is DistortionOutput.apply else 1)
    return int(cam.width_px) * int(cam.height_px) * scale * scale


def deferred_unsupported(request: JobRequest) -> str | None:
    """Why ``request``'s images must be rendered directly, or None when deferred shading reproduces them."""
    out = request.output
    if not out.images:
        return "no images"
    if out.mask_method != MaskMethod.exact:
        return "the difference method renders the paper's image pair: its mask is their difference"
    if out.antialias:
        samples = supersampled_samples(request)
        if samples > cfg.IMAGES_SUPERSAMPLED_MAX_SAMPLES:
            return (f"anti-aliased images would take {samples:,} sub-samples a frame; deferred shading keeps "
                    f"at most {cfg.IMAGES_SUPERSAMPLED_MAX_SAMPLES:,}")
    # Lighting (default or clear sky) is a sun intensity and a sky ambient a frame, which compose takes;
    # terrain is a mesh painted like the ground.
    for obj in request.scene.objects:
        if not isinstance(obj, DEFERRED_OBJECT_TYPES):
            return f"object type {getattr(obj, 'type', type(obj).__name__)!s} is not checked for deferred shading"
        # A texture (box, prism) is in the pigment the albedo buffer renders: nothing else changes
        # (tests/test_textures.py checks deferred against direct with textures).
    return None


_SRGB_LUT = linear_to_srgb8(np.arange(SRGB_LUT_STEPS + 1, dtype=np.float64) / SRGB_LUT_STEPS)


def linear_to_srgb8_fast(linear: np.ndarray) -> np.ndarray:
    """:func:`shadowgt.mask.linear_to_srgb8` through a table of ``SRGB_LUT_STEPS`` steps, a few times
    faster; it differs from the exact conversion only where a value lies within half a step of an 8-bit
    rounding boundary, and then by one level."""
    idx = np.clip(linear, 0.0, 1.0) * np.float32(SRGB_LUT_STEPS) + np.float32(0.5)
    return _SRGB_LUT[idx.astype(np.uint16)]


@dataclass(frozen=True)
class GBuffer:
    """What every frame of a sequence shares: per-sample shading normal, albedo and coverage.

    Attributes
    ----------
    normal : ndarray, shape (H·k, W·k, 3), float32
        Shading normal in POV-Ray axes (x east, y up, z north), unit length
        where ``hit``, zero elsewhere.
    albedo : ndarray, shape (H·k, W·k, 3), float32
        Linear pigment colour, [0, 1]; zero where nothing is hit.
    hit : ndarray, shape (H·k, W·k), bool
        A surface is seen at the sample (else the sky).
    supersample : int
        ``k``, samples an image pixel side, odd: 1 samples pixel centres; k > 1 composes each
        sub-sample and averages the k × k of a pixel in linear light (a box filter), the centre
        one being the pixel centre's ray.
    """

    normal: np.ndarray
    albedo: np.ndarray
    hit: np.ndarray
    supersample: int = 1

    @classmethod
    def from_passes(cls, normals_pos: np.ndarray, normals_neg: np.ndarray, albedo: np.ndarray, *,
                    supersample: int = 1) -> "GBuffer":
        """Build from the three renders (``Pass.normals_pos``, ``Pass.normals_neg``, ``Pass.albedo``),
        each shape ``(H·k, W·k, 3)``, linear [0, 1], rendered ``k = supersample`` times finer a side."""
        if not (normals_pos.shape == normals_neg.shape == albedo.shape) or normals_pos.ndim != 3:
            raise ValueError("the three buffers must share one (H, W, 3) shape")
        k = int(supersample)
        if k < 1 or k % 2 == 0 or normals_pos.shape[0] % k or normals_pos.shape[1] % k:
            raise ValueError(f"supersample must be odd and divide the buffers' sides, not {supersample}")
        normal = (np.asarray(normals_pos, np.float32) - np.asarray(normals_neg, np.float32))
        hit = np.abs(normal).sum(axis=-1) > HIT_MIN_NORMAL_L1
        return cls(normal=np.ascontiguousarray(normal), albedo=np.ascontiguousarray(albedo, dtype=np.float32),
                   hit=hit, supersample=k)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the buffers: of the sub-samples, and of a frame's cast-shadow mask."""
        return self.hit.shape

    @property
    def image_shape(self) -> tuple[int, int]:
        """(rows, columns) of the composed images."""
        k = self.supersample
        return self.hit.shape[0] // k, self.hit.shape[1] // k

    @cached_property
    def _blocks(self) -> "_PixelBlocks":
        return _PixelBlocks(self)

    def compose(
        self,
        sun_dir_pov,
        cast_shadow: np.ndarray | None,
        *,
        sun_intensity: float = cfg.SUN_INTENSITY,
        sky_ambient: float = cfg.SKY_AMBIENT,
        sky_color=SKY_COLOR,
    ) -> np.ndarray:
        """One frame's beauty image, linear light, shape ``image_shape + (3,)`` float32.

        Parameters
        ----------
        sun_dir_pov : array_like, shape (3,)
            Towards the sun, POV-Ray axes (``SceneTransform.direction`` of the ENU vector); any length.
        cast_shadow : ndarray of bool, shape ``shape``, or None
            The frame's exact cast-shadow mask at the buffers' samples; None composes the shadowless image.
        sun_intensity : float
            Direct sun on a surface facing it (linear), as in the direct passes.
        sky_ambient : float
            Share of the albedo lit by the sky (linear).
        sky_color : sequence of 3 floats
            The background where no surface is hit (linear).
        """
        s = _unit(sun_dir_pov)
        if cast_shadow is not None and cast_shadow.shape != self.shape:
            raise ValueError(f"cast-shadow mask is {cast_shadow.shape}, buffers are {self.shape}")
        if self.supersample > 1:
            img, free = self._blocks.compose(s, cast_shadow, sun_intensity, sky_ambient, sky_color)
            return free if cast_shadow is None else img
        # Direct sun on each pixel: Lambert, and nothing where the surface faces away (attached shadow).
        light = self.normal @ s
        np.maximum(light, 0.0, out=light)
        light *= np.float32(sun_intensity)
        if cast_shadow is not None:
            light[cast_shadow] = 0.0
        light += np.float32(sky_ambient)
        img = self.albedo * light[..., None]
        img[~self.hit] = np.asarray(sky_color, dtype=np.float32)
        return img

    def compose_srgb8(
        self,
        sun_dir_pov,
        cast_shadow: np.ndarray,
        *,
        sun_intensity: float = cfg.SUN_INTENSITY,
        sky_ambient: float = cfg.SKY_AMBIENT,
        sky_color=SKY_COLOR,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The frame's image with shadows and its shadowless image as 8-bit sRGB, shape ``image_shape + (3,)``
        uint8 each: :meth:`compose` then the sRGB table, sharing the work of the pair (the two differ
        only in the cast shadow, which is lit by the sky alone: ``albedo · sky_ambient``)."""
        if cast_shadow.shape != self.shape:
            raise ValueError(f"cast-shadow mask is {cast_shadow.shape}, buffers are {self.shape}")
        if self.supersample > 1:
            img, free = self._blocks.compose(_unit(sun_dir_pov), cast_shadow, sun_intensity, sky_ambient, sky_color)
            return linear_to_srgb8_fast(img), linear_to_srgb8_fast(free)
        free = linear_to_srgb8_fast(self.compose(sun_dir_pov, None, sun_intensity=sun_intensity,
                                                 sky_ambient=sky_ambient, sky_color=sky_color))
        img = free.copy()
        if cast_shadow.any():
            img[cast_shadow] = linear_to_srgb8_fast(self.albedo[cast_shadow] * np.float32(sky_ambient))
        return img, free


def _unit(v) -> np.ndarray:
    s = np.asarray(v, dtype=np.float64)
    norm = float(np.linalg.norm(s))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError("sun direction must be a finite non-zero vector")
    return (s / norm).astype(np.float32)


class _PixelBlocks:
    """A supersampled :class:`GBuffer` pixel by pixel: sums over each image pixel's k × k sub-samples that
    let most pixels be composed at image resolution.

    A pixel's sun term is ``mean_i albedo_i · max(0, n_i · s)`` over its sub-samples. Where every hit
    sub-sample faces the sun it is ``M · s`` with ``M = mean_i albedo_i ⊗ n_i`` (3 × 3, summed once);
    the sub-samples' normals lie within ``spread`` of their mean ``n̄``, so ``n̄ · s ≥ spread`` proves it
    (a flat surface: ``spread`` ≈ 0), and ``n̄ · s ≤ −spread`` proves them all turned away (no sun). Only
    the other pixels (a terminator or an edge crossing them) and those a cast shadow covers in part are
    composed sub-sample by sub-sample; a pixel the shadow covers whole keeps the sky's light alone.
    """

    SPREAD_MARGIN = 1e-5
    """Added to each pixel's normal spread: the float32 sums' rounding stays far below it."""

    def __init__(self, gb: GBuffer):
        self.gb, self.k = gb, gb.supersample
        self.k2 = self.k * self.k
        rows, cols = self.shape = gb.image_shape
        k = self.k
        normal = gb.normal.reshape(rows, k, cols, k, 3)
        albedo = gb.albedo.reshape(rows, k, cols, k, 3)  # black where nothing is hit
        hits = gb.hit.reshape(rows, k, cols, k).sum(axis=(1, 3))
        inv = np.float32(1.0 / self.k2)
        self.mean_albedo = albedo.sum(axis=(1, 3), dtype=np.float32) * inv
        self.sky_share = (np.float32(1.0) - hits.astype(np.float32) * inv)[..., None]
        self.moment = np.einsum("akbli,akblj->abij", albedo, normal, optimize=True) * inv
        self.mean_normal = normal.sum(axis=(1, 3), dtype=np.float32) / np.maximum(hits, 1)[..., None].astype(np.float32)
        off = np.linalg.norm(normal - self.mean_normal[:, None, :, None, :], axis=-1)
        off *= gb.hit.reshape(rows, k, cols, k)
        self.spread = off.max(axis=(1, 3)) + np.float32(self.SPREAD_MARGIN)

    def _sub(self, a: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """The k × k sub-samples of pixels (rows, cols) of a sample-resolution array: shape (n, k², ...)."""
        k = np.arange(self.k)
        r = (rows[:, None, None] * self.k + k[None, :, None])
        c = (cols[:, None, None] * self.k + k[None, None, :])
        out = a[r, c]
        return out.reshape(len(rows), self.k2, *a.shape[2:])

    def _sun(self, s: np.ndarray, rows, cols, lit: np.ndarray | None = None) -> np.ndarray:
        """The sun term of pixels (rows, cols) sub-sample by sub-sample (``lit``: which the sun reaches)."""
        facing = np.maximum(self._sub(self.gb.normal, rows, cols) @ s, 0.0)
        if lit is not None:
            facing *= lit
        return np.einsum("pki,pk->pi", self._sub(self.gb.albedo, rows, cols), facing) * np.float32(1.0 / self.k2)

    def compose(self, s, cast_shadow, sun_intensity, sky_ambient, sky_color) -> tuple[np.ndarray, np.ndarray]:
        """(image with shadows, shadowless image), linear, shape (rows, cols, 3) float32 each."""
        along = self.mean_normal @ s
        sun = self.moment @ s
        sun *= (along >= self.spread)[..., None]
        rows, cols = np.nonzero(np.abs(along) < self.spread)
        if rows.size:
            sun[rows, cols] = self._sun(s, rows, cols)
        base = self.mean_albedo * np.float32(sky_ambient) + self.sky_share * np.asarray(sky_color, dtype=np.float32)
        sun_intensity = np.float32(sun_intensity)
        free = base + sun_intensity * sun
        if cast_shadow is None:
            return free, free
        k = self.k
        covered = cast_shadow.view(np.uint8).reshape(self.shape[0], k, self.shape[1], k).sum(axis=(1, 3), dtype=np.uint16)
        if not covered.any():
            return free, free
        whole = covered == self.k2
        img = np.where(whole[..., None], base, free)
        rows, cols = np.nonzero((covered > 0) & ~whole)
        if rows.size:
            lit = ~self._sub(cast_shadow, rows, cols)
            img[rows, cols] = base[rows, cols] + sun_intensity * self._sun(s, rows, cols, lit)
        return img, free
