"""The nearest occluder of given points: which instance a ray from each point towards the sun meets first.

Where the shadows of two or more instances overlap, the one-caster passes say
which instances block a pixel but not which is nearest. This pass asks POV-Ray
itself, one ray a pixel: the point the pixel sees (:mod:`shadowgt.depth`), moved
:data:`shadowgt.settings.OCCLUDER_RAY_OFFSET_UNITS` towards the sun, is the
centroid of one face of a mesh camera (:attr:`shadowgt.scene.Pass.occluder`)
whose normal points at the sun, and the first surface that face's ray meets is
painted with its instance id (the :attr:`~shadowgt.scene.Pass.objects`
colours). That is the nearest occluder by definition, for any solid: concave
prisms, courtyards, meshes hooked into each other; no ordering of hulls.

It costs one small POV-Ray render a frame that has overlapping shadows (one
pixel a ray, ``OCCLUDER_RAYS_PER_ROW`` a row) and the one depth pass of the job.
"""

from __future__ import annotations

import math

import numpy as np

from shadowgt import settings as cfg
from shadowgt.povray import PovrayRunner
from shadowgt.scene import Pass, PreparedScene, batch_scene_text, occluder_rays_text

__all__ = ["nearest_hits"]


def nearest_hits(runner: PovrayRunner, scene: PreparedScene, sun_enu: np.ndarray, points_pov: np.ndarray) -> np.ndarray:
    """The instance id a ray from each point towards the sun meets first (uint16; 0: none, or the ground).

    Parameters
    ----------
    sun_enu : numpy.ndarray, shape (3,)
        Unit vector towards the sun, ENU.
    points_pov : numpy.ndarray, shape (N, 3)
        The receiver points, POV-Ray axes and units (:func:`shadowgt.depth.seen_points_pov`), finite.

    Returns
    -------
    numpy.ndarray, shape (N,)
        Instance ids (:func:`shadowgt.instances.instance_table`), one a point.
    """
    pts = np.asarray(points_pov, dtype=float).reshape(-1, 3)
    n = len(pts)
    if n == 0:
        return np.zeros(0, np.uint16)
    s = scene.transform.direction(np.asarray(sun_enu, dtype=float).reshape(1, 3))[0]
    s = s / np.linalg.norm(s)
    rays = occluder_rays_text(pts + cfg.OCCLUDER_RAY_OFFSET_UNITS * s, np.broadcast_to(s, pts.shape))
    w = min(n, cfg.OCCLUDER_RAYS_PER_ROW)
    h = math.ceil(n / w)
    text = batch_scene_text(scene, np.asarray(sun_enu, float).reshape(1, 3), [Pass.occluder], occluder_rays=rays)
    [img] = runner.render_batch(text, 1, w, h, bits=16, antialias=False, extra_files=scene.files, raw=True)
    return np.asarray(img[..., 0]).reshape(-1)[:n].astype(np.uint16)
