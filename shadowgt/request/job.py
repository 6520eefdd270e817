"""The whole job request: where, when, seen from where, what, and what to deliver."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone

from pydantic import ConfigDict, Field, ValidationInfo, model_validator

from shadowgt import settings as limits
from shadowgt.request.assets import check_assets, textured_surfaces
from shadowgt.request.base import RequestFieldError, _field_error, _Strict
from shadowgt.request.buildings import Buildings
from shadowgt.request.camera import Camera
from shadowgt.request.location import Location
from shadowgt.request.output import DISTORTED_MAX_IMAGE_PIXELS, DistortionOutput, Output
from shadowgt.request.scene import Scene
from shadowgt.request.time import TimeForm, TimeFootage, TimeInstants, check_time, instants_utc_ns, localize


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
"""The contract's example request (the JSON schema's and OpenAPI's example): the paper's cylinder."""


class JobRequest(_Strict):
    """A whole job: where, when, seen from where, what, and what to deliver.

    Attributes
    ----------
    location : Location
        Where the scene stands on Earth (its ENU origin).
    time : TimeRange or TimeInstants or TimeFootage
        The frames' instants: a range stepped in UTC, a list, or a footage's own
        clock, chosen by the keys (:data:`~shadowgt.request.time.TimeForm`); each
        with ``clock_offset_s``.
    camera : Camera
        The camera's pose, projection, lens and image size.
    scene : Scene, default an empty grey ground
        The ground, the objects and the lighting.
    output : Output, default exact masks with images
        What to deliver besides the masks.

    Notes
    -----
    Checks across the parts: the time at the place
    (:func:`~shadowgt.request.time.check_time`); at most 65535 instances
    with ``output.instances``; the image size with ``output.distortion:
    "apply"``; the camera above the ground plane and the terrain; ``buildings``
    placed around ``location``; at most 16 distinct texture images.

    The validation context may hold ``assets`` (an
    :class:`~shadowgt.assets.AssetStore`) and ``owner`` (the API checks every
    asset the request names, :func:`~shadowgt.request.assets.check_assets`),
    or ``mesh_loader`` (``shadowgt render`` and :func:`shadowgt.render`: mesh
    file paths are loaded).

    Examples
    --------
    >>> import shadowgt
    >>> req = shadowgt.JobRequest.model_validate(EXAMPLE_REQUEST)
    >>> req.start_utc.isoformat()
    '2012-06-23T20:00:00+00:00'
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra={"examples": [EXAMPLE_REQUEST]})

    location: Location
    time: TimeForm = Field(description="when the frames are: {start, end, step_s} (a range), {instants} (a list) "
                                       "or {footage} (a footage's own clock), each with clock_offset_s")
    camera: Camera
    scene: Scene = Field(default_factory=Scene)
    output: Output = Field(default_factory=Output)

    @model_validator(mode="after")
    def _cross_checks(self) -> "JobRequest":
        check_time(self.location, self.time)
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
        """The first instant as the sun sees it, aware UTC: ``time.start`` (or the earliest of
        ``time.instants``) + ``clock_offset_s``; a naive time is local in ``location.timezone``.

        Raises
        ------
        ValueError
            For a footage-timed request: its instants come from the footage (plan it).
        """
        return self._bound(0)

    @property
    def end_utc(self) -> datetime:
        """The last instant as the sun sees it, aware UTC (see :attr:`start_utc`)."""
        return self._bound(-1)

    def _bound(self, k: int) -> datetime:
        import pandas as pd

        if isinstance(self.time, TimeFootage):
            raise ValueError("a footage-timed request's instants come from its footage: plan it "
                             "(shadowgt.sun_table) to see them")
        if isinstance(self.time, TimeInstants):
            t = pd.Timestamp(int(instants_utc_ns(self.location, self.time)[k]), unit="ns", tz="UTC").to_pydatetime()
        else:
            t = localize(self.time.end if k else self.time.start, self.location.zone)
        return t.astimezone(timezone.utc) + timedelta(seconds=self.time.clock_offset_s)
