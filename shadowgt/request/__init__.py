"""The contract's job request (``../shared/CONTRACT.md``) as pydantic v2 models, one module a part.

One request model, :class:`JobRequest`, is shared by the CLI, the API and the
workers. Every model forbids unknown fields, so a typo such as ``heigth_m`` is
an error that names the field instead of being silently ignored. Units ride in
field names (``_m`` metres, ``_deg`` degrees, ``_s`` seconds, ``_px`` pixels).

World frame: ENU metres, x = East, y = North, z = Up.

================================  ==========================================================
module                            what it holds
================================  ==========================================================
:mod:`~shadowgt.request.base`     the strict base model, number and vector types, field errors
:mod:`~shadowgt.request.location` ``location``: :class:`Location`
:mod:`~shadowgt.request.time`     ``time``: :class:`TimeRange`, local wall times, the checks at a place
:mod:`~shadowgt.request.camera`   ``camera``: :class:`Camera`, :class:`Intrinsics`, :class:`Distortion`
:mod:`~shadowgt.request.surface`  a surface's ``color`` or :class:`Texture`
:mod:`~shadowgt.request.objects`  ``scene.objects``: :class:`Box` … :class:`Mesh`, the :data:`SceneObject` union
:mod:`~shadowgt.request.buildings` ``type: "buildings"``: :class:`Buildings` from GeoJSON
:mod:`~shadowgt.request.polygons` footprint polygon checks (prisms, buildings)
:mod:`~shadowgt.request.ground`   ``scene.ground``: :class:`Ground`, :class:`Heightfield`
:mod:`~shadowgt.request.lighting` ``scene.lighting``: :class:`Lighting`
:mod:`~shadowgt.request.scene`    ``scene``: :class:`Scene`
:mod:`~shadowgt.request.output`   ``output``: :class:`Output`
:mod:`~shadowgt.request.job`      the whole request: :class:`JobRequest`
:mod:`~shadowgt.request.assets`   checks of the assets a request names against an asset store
================================  ==========================================================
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
from shadowgt.request.time import IsoDatetime, TimeRange, check_time_range, localize

__all__ = [
    "JobRequest", "EXAMPLE_REQUEST",
    "Location", "NorthReference",
    "TimeRange", "IsoDatetime", "localize", "check_time_range",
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
