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
from enum import Enum

import numpy as np

from shadowgt import settings as cfg
from shadowgt.mask import linear_to_srgb8
from shadowgt.models import Box, Buildings, Cone, Cylinder, JobRequest, MaskMethod, Mesh, Prism, Sphere, Tree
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


def deferred_unsupported(request: JobRequest) -> str | None:
    """Why ``request``'s images must be rendered directly, or None when deferred shading reproduces them."""
    out = request.output
    if not out.images:
        return "no images"
    if out.mask_method is not MaskMethod.exact:
        return "the difference method renders the paper's image pair: its mask is their difference"
    if out.antialias:
        return "anti-aliased images average several rays a pixel; the buffers hold one"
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
    """What every frame of a sequence shares: per-pixel shading normal, albedo and coverage.

    Attributes
    ----------
    normal : ndarray, shape (H, W, 3), float32
        Shading normal in POV-Ray axes (x east, y up, z north), unit length
        where ``hit``, zero elsewhere.
    albedo : ndarray, shape (H, W, 3), float32
        Linear pigment colour, [0, 1].
    hit : ndarray, shape (H, W), bool
        A surface is seen at the pixel centre (else the sky).
    """

    normal: np.ndarray
    albedo: np.ndarray
    hit: np.ndarray

    @classmethod
    def from_passes(cls, normals_pos: np.ndarray, normals_neg: np.ndarray, albedo: np.ndarray) -> "GBuffer":
        """Build from the three renders (``Pass.normals_pos``, ``Pass.normals_neg``, ``Pass.albedo``),
        each shape ``(H, W, 3)``, linear [0, 1]."""
        if not (normals_pos.shape == normals_neg.shape == albedo.shape) or normals_pos.ndim != 3:
            raise ValueError("the three buffers must share one (H, W, 3) shape")
        normal = (np.asarray(normals_pos, np.float32) - np.asarray(normals_neg, np.float32))
        hit = np.abs(normal).sum(axis=-1) > HIT_MIN_NORMAL_L1
        return cls(normal=np.ascontiguousarray(normal), albedo=np.ascontiguousarray(albedo, dtype=np.float32),
                   hit=hit)

    @property
    def shape(self) -> tuple[int, int]:
        return self.hit.shape

    def compose(
        self,
        sun_dir_pov,
        cast_shadow: np.ndarray | None,
        *,
        sun_intensity: float = cfg.SUN_INTENSITY,
        sky_ambient: float = cfg.SKY_AMBIENT,
        sky_color=SKY_COLOR,
    ) -> np.ndarray:
        """One frame's beauty image, linear light, shape ``(H, W, 3)`` float32.

        Parameters
        ----------
        sun_dir_pov : array_like, shape (3,)
            Towards the sun, POV-Ray axes (``SceneTransform.direction`` of the ENU vector); any length.
        cast_shadow : ndarray of bool, shape (H, W), or None
            The frame's exact cast-shadow mask; None composes the shadowless image.
        sun_intensity : float
            Direct sun on a surface facing it (linear), as in the direct passes.
        sky_ambient : float
            Share of the albedo lit by the sky (linear).
        sky_color : sequence of 3 floats
            The background where no surface is hit (linear).
        """
        s = np.asarray(sun_dir_pov, dtype=np.float64)
        norm = float(np.linalg.norm(s))
        if not np.isfinite(norm) or norm == 0.0:
            raise ValueError("sun direction must be a finite non-zero vector")
        s = (s / norm).astype(np.float32)
        # Direct sun on each pixel: Lambert, and nothing where the surface faces away (attached shadow).
        light = self.normal @ s
        np.maximum(light, 0.0, out=light)
        light *= np.float32(sun_intensity)
        if cast_shadow is not None:
            if cast_shadow.shape != self.shape:
                raise ValueError(f"cast-shadow mask is {cast_shadow.shape}, buffers are {self.shape}")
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
        """The frame's image with shadows and its shadowless image as 8-bit sRGB, shape ``(H, W, 3)``
        uint8 each: :meth:`compose` then the sRGB table, sharing the work of the pair (the two differ
        only in the cast shadow, which is lit by the sky alone: ``albedo · sky_ambient``)."""
        free = linear_to_srgb8_fast(self.compose(sun_dir_pov, None, sun_intensity=sun_intensity,
                                                 sky_ambient=sky_ambient, sky_color=sky_color))
        if cast_shadow.shape != self.shape:
            raise ValueError(f"cast-shadow mask is {cast_shadow.shape}, buffers are {self.shape}")
        img = free.copy()
        if cast_shadow.any():
            img[cast_shadow] = linear_to_srgb8_fast(self.albedo[cast_shadow] * np.float32(sky_ambient))
        return img, free
