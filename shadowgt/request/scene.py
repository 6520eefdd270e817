"""What stands in the view: ``scene`` (the ground, the objects, the lighting)."""

from __future__ import annotations

from pydantic import Field

from shadowgt import settings as limits
from shadowgt.request.base import _Strict
from shadowgt.request.ground import Ground
from shadowgt.request.lighting import Lighting
from shadowgt.request.objects import SceneObject


class Scene(_Strict):
    ground: Ground = Field(default_factory=Ground)
    objects: list[SceneObject] = Field(default_factory=list, max_length=limits.MAX_OBJECTS_PER_SCENE)
    lighting: Lighting = Field(default_factory=Lighting)
