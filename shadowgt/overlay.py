"""Rendered cast shadows laid over real footage: arrays in, arrays out, and where the files go.

An overlay is the real frame with the rendered cast shadows tinted
(:data:`~shadowgt.settings.FOOTAGE_TINT_RGB` at
:data:`~shadowgt.settings.FOOTAGE_TINT_ALPHA`), the shadows' outline in the
tint's full colour and the objects' outlines in
:data:`~shadowgt.settings.FOOTAGE_OUTLINE_RGB`; outlines are the inner
boundaries (scikit-image ``find_boundaries``, ``mode="inner"``), so they lie on
shadow or object pixels. Everywhere else an overlay pixel *is* the footage
pixel, bit for bit: what is wrong with a camera or a sun is then visible
against the real picture alone.

Where the objects are comes from one extra render of the job's scene with the
ground black and every object pure red (beauty image, flat colours, sky light
keeps shadowed faces red): a pixel is an object's where red dominates. The
camera is static, so one render (any sun above the horizon) serves every frame.

A job's footage folder::

    footage/000000.png|.jpg     the uploaded real frame, as uploaded
    overlays/000000.png         footage with the frame's shadows and the objects' outlines
    objects.png                 255 where an object is seen (the red render's silhouette)
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from skimage.segmentation import find_boundaries

from shadowgt import settings as cfg

FOOTAGE_DIR = "footage"
OVERLAYS_DIR = "overlays"
OBJECTS_FILE = "objects.png"
FOOTAGE_NAME = re.compile(r"(?:(?:footage|frames)/)?([0-9]{6})\.(png|jpe?g)", re.IGNORECASE)  # ASCII digits only
"""Names a footage zip may hold: ``000000.png`` or ``.jpg``/``.jpeg``, optionally under ``footage/`` or ``frames/``."""
OBJECT_RED = [1.0, 0.0, 0.0]


def footage_key(job_id: str) -> str:
    """The Redis hash of a job's footage state (status, frames, overlays_done, errors)."""
    return f"shadowgt:job:{job_id}:footage"


def footage_path(job_root: Path | str, index: int, ext: str) -> Path:
    """Where frame ``index``'s uploaded footage is kept (``ext``: png or jpg)."""
    return Path(job_root) / FOOTAGE_DIR / f"{int(index):06d}.{ext}"


def find_footage(job_root: Path | str, index: int) -> Path | None:
    """The stored footage of frame ``index``, whichever its format; None when there is none."""
    for ext in ("png", "jpg"):
        p = footage_path(job_root, index, ext)
        if p.is_file():
            return p
    return None


def overlay_path(job_root: Path | str, index: int) -> Path:
    return Path(job_root) / OVERLAYS_DIR / f"{int(index):06d}.png"


def objects_request(request_json: dict) -> dict:
    """The request that renders where the objects are: ground black, every colour of every object red.

    Any field named ``color`` or ``*_color`` inside an object becomes pure red,
    so object types added later (meshes, buildings) are covered without a list;
    the request is validated first, so colours left at their defaults are there to change.
    """
    from shadowgt.request import JobRequest

    req = JobRequest.model_validate(request_json).model_dump(mode="json")

    def redden(node):
        if isinstance(node, dict):
            for k, v in list(node.items()):
                if k == "color" or k.endswith("_color"):
                    node[k] = list(OBJECT_RED)
                else:
                    redden(v)
        elif isinstance(node, list):
            for x in node:
                redden(x)

    scene = req.setdefault("scene", {})
    redden(scene.get("objects", []))
    scene.setdefault("ground", {})["color"] = [0.0, 0.0, 0.0]
    out = req.setdefault("output", {})
    out.update(images=True, mask_method="exact", attached_shadow_mask=False)
    for k in ("threshold", "reuse_tolerance_px", "instances", "penumbra"):
        out.pop(k, None)
    scene.pop("lighting", None)
    return req


def objects_silhouette(red_render_rgb: np.ndarray) -> np.ndarray:
    """Where the objects are in a render of :func:`objects_request`: ``(H, W)`` bool.

    Objects are red (lit or in shade: the sky light alone gives 0.2 linear,
    about 124 in sRGB); the ground is black and the sky blue-grey. Resampled
    edges (a lens applied) blend red with sky or ground: red must dominate.
    """
    rgb = np.asarray(red_render_rgb)[..., :3].astype(np.int32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (r >= 32) & (r > 2 * np.maximum(g, b))


def as_rgb8(image: np.ndarray) -> np.ndarray:
    """Grey ``(H, W)``, grey-alpha or RGBA images as ``(H, W, 3)`` uint8 (alpha is dropped, not blended)."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise ValueError("footage must be 8-bit")
    if a.ndim == 2:
        return np.repeat(a[..., None], 3, axis=2)
    if a.shape[2] == 2:
        return np.repeat(a[..., :1], 3, axis=2)
    return a[..., :3]


def footage_overlay(footage_rgb: np.ndarray, shadow_mask: np.ndarray, objects_mask: np.ndarray | None = None, *,
                    tint_rgb=cfg.FOOTAGE_TINT_RGB, tint_alpha: float = cfg.FOOTAGE_TINT_ALPHA,
                    outline_rgb=cfg.FOOTAGE_OUTLINE_RGB) -> np.ndarray:
    """The real frame with the cast shadows tinted and outlined and the objects outlined.

    Parameters
    ----------
    footage_rgb : numpy.ndarray
        The real frame, ``(H, W, 3)`` uint8 (grey or RGBA are converted).
    shadow_mask : numpy.ndarray
        ``(H, W)``: the rendered cast-shadow mask (bool, or 0/255).
    objects_mask : numpy.ndarray, optional
        ``(H, W)`` bool: where the objects are (:func:`objects_silhouette`).
    tint_rgb, outline_rgb : tuple of int
        Colours, 8-bit sRGB.
    tint_alpha : float
        Share of the tint in a shadowed pixel, in [0, 1].

    Returns
    -------
    numpy.ndarray
        ``(H, W, 3)`` uint8; equal to ``footage_rgb`` outside the shadows and the outlines.
    """
    frame = as_rgb8(footage_rgb)
    shadow = np.asarray(shadow_mask) > (127 if np.asarray(shadow_mask).dtype != bool else 0)
    if shadow.shape != frame.shape[:2]:
        raise ValueError(f"the mask is {shadow.shape[1]}×{shadow.shape[0]} px, the frame {frame.shape[1]}×{frame.shape[0]} px")
    out = frame.copy()
    tinted = frame[shadow].astype(np.float64) * (1.0 - tint_alpha) + np.asarray(tint_rgb, np.float64) * tint_alpha
    out[shadow] = np.clip(np.round(tinted), 0, 255).astype(np.uint8)
    out[find_boundaries(shadow, mode="inner")] = np.asarray(tint_rgb, np.uint8)
    if objects_mask is not None:
        objects = np.asarray(objects_mask, dtype=bool)
        if objects.shape != frame.shape[:2]:
            raise ValueError("the objects mask and the frame differ in size")
        out[find_boundaries(objects, mode="inner")] = np.asarray(outline_rgb, np.uint8)
    return out
