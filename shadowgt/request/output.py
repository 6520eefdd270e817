"""What a job delivers: ``output`` (the mask method, images and the other kinds of truth)."""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from shadowgt import settings as limits
from shadowgt.request.base import Flag, Number, _field_error, _Strict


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
    """What a job delivers besides the cast-shadow masks (``masks/000000.png``, 255 = cast shadow).

    Attributes
    ----------
    mask_method : {"exact", "difference"}, default "exact"
        ``"exact"``: the mask comes from a pass that sees only whether the sun
        is blocked, with no threshold and no dependence on how bright the sun
        is. ``"difference"``: the paper's method, the render without shadows
        minus the render with them, thresholded.
    threshold : float, optional
        ``"difference"`` only: the linear-light drop (largest channel), in
        (0, 1], that marks a cast shadow; default half the weakest direct sun on
        a horizontal surface of the scene's darkest albedo at each frame.
    images : bool, default true
        Also store the image with shadows (``images/``) and the shadowless one
        (``shadowless/``).
    antialias : bool, default false
        Anti-alias the rendered images: each pixel the mean of 3 × 3 rays over
        its area in linear light (a box filter, shadow edges included; POV-Ray's
        adaptive anti-aliasing above 1365 × 1024 and with the difference method).
        The exact mask is always sampled at pixel centres, the same with or
        without it. Several times the CPU of aliased images.
    distortion : {"none", "apply"}, default "none"
        ``"none"``: masks and images are the undistorted pinhole of
        ``camera.intrinsics``. ``"apply"``: they carry ``camera.distortion``, to
        overlay the raw frames; the image may then have at most a quarter of the
        usual pixels (2048 × 1536).
    attached_shadow_mask : bool, default false
        Also store each frame's self (attached) shadow mask,
        ``attached/000000.png`` (``"exact"`` only).
    reuse_tolerance_px : float, optional
        Opt-in, in (0, 10] pixels: reuse the last rendered frame while no
        shadow tip (the ground shadow of a bounding-box corner) has moved that
        far in the image since it; the frame table's ``reused_from`` says so.
    instances : bool, default false
        Also store ``objects/`` and ``shadows/`` (16-bit PNGs of instance ids:
        the instance seen at the pixel, and the nearest one blocking the sun
        there; one id an object, a buildings object one a GeoJSON feature, at
        most 65535), ``instances.csv`` and COCO/SOBA-style ``annotations.json``
        (``"exact"`` only).
    penumbra : bool, default false
        Also store ``penumbra/000000.png``: 255 × the fraction of the solar disc
        a cast shadow hides at the pixel, 0 lit, 255 umbra (``"exact"`` only;
        not with ``reuse_tolerance_px``).
    penumbra_samples : int, default 96
        The solar disc's sampling for ``penumbra``, 8 to 1024: a first pass of
        a third of it on the rim, a quarter at 0.85 and a sixth at 0.5 of the
        disc's radius (they bound the umbra and the lit set), then 2 or 3
        samples between two neighbouring samples of a circle that disagree, in
        the penumbra band only (the fraction is the area the hidden rim arc and
        the edge's crossings of the circles bound).
    """

    _schema_summary = False  # the contract's schema has no description for it

    mask_method: MaskMethod = MaskMethod.exact
    threshold: Number | None = Field(
        default=None,
        gt=0.0,
        le=1.0,
        description="difference method: linear-light drop (largest channel) that marks a cast shadow; default from the sun",
    )
    images: Flag = Field(default=True, description="also store the image with shadows and the shadowless one")
    antialias: Flag = Field(
        default=False,
        description="anti-alias the rendered images: each pixel the mean of 3 × 3 rays in linear light "
                    "(the exact mask is always sampled at pixel centres)",
    )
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
        description="the solar disc's sampling for output.penumbra: a first pass of a third of it on the rim, a quarter at 0.85 and a sixth at 0.5 of the disc's radius (they bound the umbra and the lit set), then 2 or 3 samples between two neighbouring samples of a circle that disagree, in the penumbra band only",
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
