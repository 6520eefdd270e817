"""Checks of the assets a request names (mesh objects, textures) against an asset store."""

from __future__ import annotations

from shadowgt import settings as limits
from shadowgt.request.base import RequestFieldError
from shadowgt.request.objects import Mesh
from shadowgt.request.surface import Texture


def check_mesh_assets(request, store, owner: str = "") -> None:
    """Every mesh object's asset exists for ``owner`` in ``store`` (a :class:`shadowgt.assets.AssetStore`)
    and is a mesh: the API checks before it queues a job or preview.

    Parameters
    ----------
    request : JobRequest
    store : shadowgt.assets.AssetStore
        Where the caller's assets are (``store.get(id, owner)``).
    owner : str
        The caller's key: another key's asset is "no such asset".

    Raises
    ------
    RequestFieldError
        Naming ``scene.objects.N.asset``.
    """
    from shadowgt.errors import JobNotFound

    for n, obj in enumerate(request.scene.objects):
        if not isinstance(obj, Mesh):
            continue
        loc = ("scene", "objects", n, "asset")
        try:
            info = store.get(obj.asset, owner)
        except JobNotFound:  # AssetNotFound
            raise RequestFieldError(loc, "no such asset (upload the mesh with POST /v1/assets and use its id)") from None
        if info.kind != "mesh":
            raise RequestFieldError(loc, f"asset {obj.asset} is an image, not a mesh")
        reach = obj.scale * max(abs(c) for corner in info.bounds_m for c in corner) + max(abs(c) for c in obj.position_m)
        if reach > limits.MAX_SCENE_EXTENT_M:
            raise RequestFieldError(("scene", "objects", n, "scale"),
                                    f"the placed mesh would reach {reach:.3g} m from the origin; at most "
                                    f"{limits.MAX_SCENE_EXTENT_M:g} m")


def textured_surfaces(request) -> list[tuple[tuple, "Texture"]]:
    """Every texture of the scene with the path of the field holding it: ``("scene", "ground", "texture")``,
    ``("scene", "objects", N, "texture")``; ground first, then objects in order."""
    out = []
    if request.scene.ground.texture is not None:
        out.append((("scene", "ground", "texture"), request.scene.ground.texture))
    for n, obj in enumerate(request.scene.objects):
        if getattr(obj, "texture", None) is not None:
            out.append((("scene", "objects", n, "texture"), obj.texture))
    return out


def check_texture_assets(request, store, owner: str = "") -> None:
    """Every texture's asset exists for ``owner`` in ``store`` and is an image (as :func:`check_mesh_assets`).

    Raises
    ------
    RequestFieldError
        Naming ``scene.ground.texture.asset`` or ``scene.objects.N.texture.asset``.
    """
    from shadowgt.errors import JobNotFound

    for loc, texture in textured_surfaces(request):
        try:
            info = store.get(texture.asset, owner)
        except JobNotFound:  # AssetNotFound
            raise RequestFieldError((*loc, "asset"), "no such asset (upload the image with POST /v1/assets "
                                                     "and use its id)") from None
        if info.kind != "image":
            raise RequestFieldError((*loc, "asset"), f"asset {texture.asset} is a {info.kind}, not an image")


def check_assets(request, store, owner: str = "") -> None:
    """Every asset ``request`` names (mesh objects, textures) exists for ``owner`` and is of the right kind.

    Parameters
    ----------
    request : JobRequest
    store : shadowgt.assets.AssetStore
        Where the caller's assets are (``store.get(id, owner)``).
    owner : str
        The caller's key: another key's asset is "no such asset".

    Raises
    ------
    RequestFieldError
        Naming the field (:func:`check_mesh_assets`, :func:`check_texture_assets`).
    """
    check_mesh_assets(request, store, owner)
    check_texture_assets(request, store, owner)
