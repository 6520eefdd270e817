"""What stands in the view: ``scene`` (the ground, the objects, the lighting)."""

from __future__ import annotations

from pydantic import Field

from shadowgt import settings as limits
from shadowgt.request.base import _Strict
from shadowgt.request.ground import Ground
from shadowgt.request.lighting import Lighting
from shadowgt.request.objects import SceneObject


class Scene(_Strict):
    """What stands in the view.

    Attributes
    ----------
    ground : Ground, default a grey plane at z = 0
        The ground plane, its look, and terrain.
    objects : list of SceneObject, default []
        The objects, at most 5,000, each with a ``type``: ``"box"``,
        ``"cylinder"``, ``"sphere"``, ``"cone"``, ``"prism"``, ``"tree"``,
        ``"mesh"`` or ``"buildings"``. With ``output.instances`` each is one
        instance id in this order (a buildings object one a feature).
    lighting : Lighting, default the fixed sun and sky
        How the images are lit.
    """

    _schema_summary = False  # the contract's schema has no description for it

    ground: Ground = Field(default_factory=Ground)
    objects: list[SceneObject] = Field(default_factory=list, max_length=limits.MAX_OBJECTS_PER_SCENE)
    lighting: Lighting = Field(default_factory=Lighting)
