"""The contract's job request (``../shared/CONTRACT.md``) as pydantic v2 models, one module a part.

One request model, :class:`JobRequest`, is shared by the CLI, the API and the
workers. Every model forbids unknown fields, so a typo such as ``heigth_m`` is
an error that names the field instead of being silently ignored. Units ride in
field names (``_m`` metres, ``_deg`` degrees, ``_s`` seconds, ``_px`` pixels).

World frame: ENU metres, x = East, y = North, z = Up.

One module a part, each named after what it holds:

- ``base``: the strict base model, number and vector types, :class:`RequestFieldError`;
- ``location``: :class:`Location`;
- ``time``: the forms of ``time`` (:class:`TimeRange`, :class:`TimeInstants`, :class:`TimeFootage`:
  :data:`TimeForm`), local wall times, :func:`check_time`;
- ``camera``: :class:`Camera`, :class:`CameraRotation`, :class:`Intrinsics`, :class:`Distortion`;
- ``surface``: a surface's ``color`` or :class:`Texture`;
- ``objects``: ``scene.objects`` (:class:`Box` … :class:`Mesh`) and the :data:`SceneObject` union;
- ``buildings``: :class:`Buildings` (footprints from GeoJSON);
- ``polygons``: the footprint polygon checks (prisms, buildings);
- ``ground``: :class:`Ground`, :class:`Heightfield`;
- ``lighting``: :class:`Lighting`;
- ``scene``: :class:`Scene`;
- ``output``: :class:`Output`;
- ``job``: the whole request, :class:`JobRequest`;
- ``assets``: the checks of the assets a request names against an asset store;
- ``error_text``: validation errors in the contract's terms (field paths, plain words).
"""

from shadowgt.request.assets import check_assets, check_mesh_assets, check_texture_assets, textured_surfaces
from shadowgt.request.base import (
    Color,
    Count,
    Flag,
    Number,
    PositiveLength,
    RequestFieldError,
    Vec2,
    Vec3,
    format_validation_errors,
)
from shadowgt.request.buildings import Buildings
from shadowgt.request.camera import Camera, CameraRotation, Distortion, Intrinsics, RotationMatrix
from shadowgt.request.ground import Elevation, Ground, Heightfield
from shadowgt.request.job import EXAMPLE_REQUEST, JobRequest
from shadowgt.request.lighting import Lighting, LightingModel
from shadowgt.request.location import Location, NorthReference
from shadowgt.request.objects import ASSET_ID, Box, Cone, CrownShape, Cylinder, Mesh, Prism, SceneObject, Sphere, Tree
from shadowgt.request.output import DISTORTED_MAX_IMAGE_PIXELS, DistortionOutput, MaskMethod, Output
from shadowgt.request.polygons import check_polygon_rings
from shadowgt.request.scene import Scene
from shadowgt.request.surface import DEFAULT_OBJECT_COLOR, Texture, TileSide
from shadowgt.request.time import (IsoDatetime, TimeFootage, TimeForm, TimeInstants, TimeRange, check_time,
                                   check_time_range, first_instant, footage_bounds, instants_utc_ns, localize,
                                   time_warnings)

__all__ = [
    "JobRequest", "EXAMPLE_REQUEST",
    "Location", "NorthReference",
    "TimeRange", "TimeInstants", "TimeFootage", "TimeForm", "IsoDatetime", "localize", "check_time",
    "check_time_range", "instants_utc_ns", "footage_bounds", "first_instant", "time_warnings",
    "Camera", "CameraRotation", "RotationMatrix", "Intrinsics", "Distortion",
    "Scene", "SceneObject", "Box", "Cylinder", "Sphere", "Cone", "Prism", "Tree", "CrownShape", "Mesh", "Buildings",
    "ASSET_ID", "DEFAULT_OBJECT_COLOR", "Texture", "TileSide", "check_polygon_rings",
    "Ground", "Heightfield", "Elevation",
    "Lighting", "LightingModel",
    "Output", "MaskMethod", "DistortionOutput", "DISTORTED_MAX_IMAGE_PIXELS",
    "check_assets", "check_mesh_assets", "check_texture_assets", "textured_surfaces",
    "RequestFieldError", "format_validation_errors",
    "Number", "Flag", "Count", "Vec2", "Vec3", "Color", "PositiveLength",
]
