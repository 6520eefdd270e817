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

It costs one small POV-Ray render a batch whose shadows overlap (an image of one
row, a pixel a ray, the rays of all its frames) and the one depth pass of the job.
"""

from __future__ import annotations

import numpy as np

from shadowgt import settings as cfg
from shadowgt.povray import PovrayRunner
from shadowgt.scene import Pass, PreparedScene, batch_scene_text, occluder_rays_text

__all__ = ["nearest_hits"]


def nearest_hits(runner: PovrayRunner, scene: PreparedScene, suns_enu: np.ndarray, points_pov: np.ndarray) -> np.ndarray:
    """The instance id a ray from each point towards its sun meets first (uint16; 0: none, or the ground).

    Parameters
    ----------
    suns_enu : numpy.ndarray, shape (3,) or (N, 3)
        Unit vector(s) towards the sun, ENU: one for all points or one a point (the frames of a batch
        share a render).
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
    s = scene.transform.direction(np.broadcast_to(np.asarray(suns_enu, dtype=float), pts.shape))
    s = s / np.linalg.norm(s, axis=1, keepdims=True)
    origins = pts + cfg.OCCLUDER_RAY_OFFSET_UNITS * s
    out = np.zeros(n, np.uint16)
    for a in range(0, n, cfg.OCCLUDER_RAYS_PER_RENDER):
        part = slice(a, a + cfg.OCCLUDER_RAYS_PER_RENDER)
        rays = occluder_rays_text(origins[part], s[part])
        # The pass lights nothing: any sun fills the template's slot.
        text = batch_scene_text(scene, np.array([[0.0, 0.0, 1.0]]), [Pass.occluder], occluder_rays=rays)
        # One row: pixel n is face n (a second row would be numbered one short, see the setting).
        [img] = runner.render_batch(text, 1, len(origins[part]), 1, bits=16, antialias=False,
                                    extra_files=scene.files, raw=True)
        out[part] = img[0, :, 0]
    return out
