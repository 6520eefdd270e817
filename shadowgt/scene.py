"""The scene model → POV-Ray scene language, through ``povtemplates``.

Two things happen on the way:

* **Normalisation.** The whole world (camera, ground, objects) is translated
  and scaled uniformly so the scene spans about ``NORMALISED_RADIUS`` POV-Ray
  units. A pinhole camera under a parallel sun sees the same picture at any
  scale, and POV-Ray's fixed intersection tolerances then work the same for a
  5 cm model 30 cm from the camera and a 100 m tower a kilometre away.
* **Grounding.** An object standing on the ground gets its bottom extended
  below it, so no coplanar bottom face fights with the ground plane (speckle
  where they meet). The part below ground is never seen and never shadows
  anything above it, since the sun is above the horizon whenever we render.

The ENU point (e, n, u) is POV-Ray's ``<e, u, n>``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

import povtemplates
from shadowgt import settings as cfg
from shadowgt.request import Box, Buildings, Cone, CrownShape, Cylinder, Heightfield, JobRequest, Mesh, Prism, Sphere, Tree
from shadowgt.camera import CameraFrame, camera_frame
from shadowgt.texture import file_name as texture_file_name
from shadowgt.texture import load as load_texture
from shadowgt.texture import texture_indices

NORMALISED_RADIUS = 100.0
"""Size of the normalised scene, POV-Ray units."""
LIGHT_DISTANCE = 1.0e6
"""Where the parallel sun is placed, POV-Ray units from the origin."""
GROUND_TOUCH_TOLERANCE = 1.0e-6
"""An object whose bottom is this close to the ground (relative to the scene) stands on it."""
GROUND_SINK = 0.01
"""How far a grounded object is extended below the ground, relative to the scene."""
SKY_COLOR = (0.55, 0.70, 0.95)


class Pass(IntEnum):
    """What one POV-Ray frame of a batch renders."""

    mask = 0
    """Exact-mask pass: red = sun with shadows, green = shadowless sun, blue = any surface."""
    image = 1
    """The image with shadows."""
    shadowless = 2
    """The same image with a shadowless sun."""
    objects = 10
    """Instance ids: red = the 1-based instance id (:mod:`shadowgt.instances`) of what is seen, / 65535 (0: ground, sky)."""
    caster = 11
    """The exact-mask pass with only some instances casting shadows (``casters`` gives their ids a frame)."""
    normals_pos = 3
    """Deferred shading: max(0, n · +x), max(0, n · +y), max(0, n · +z) (POV-Ray axes), shadowless."""
    normals_neg = 4
    """Deferred shading: the same along −x, −y, −z."""
    albedo = 5
    """Deferred shading: the pigment alone; black where no surface is hit."""
    mask_packed = 12
    """Exact-mask passes of several suns in one frame (``packed_suns``): bit ``j`` of red and green is
    sun ``j``'s :attr:`mask` red and green; blue = any surface (:func:`shadowgt.mask.unpack_exact_mask_passes`)."""
    caster_packed = 13
    """:attr:`caster` passes of several suns in one frame, packed as :attr:`mask_packed`."""
    cast = 14
    """The cast shadows alone of several suns in one frame, three channels of them: bit ``j`` of the
    output is set where sun ``j`` casts a shadow, sun ``j``'s :attr:`mask` green and not its red
    (:func:`shadowgt.mask.unpack_cast_shadow_bits`). As a frame pass, the cast-shadow mask alone."""
    caster_cast = 15
    """:attr:`caster` passes' cast shadows alone, packed as :attr:`cast`."""
    depth = 20
    """The distance from the camera to the surface seen (:mod:`shadowgt.depth`), unlit; sun-independent."""
    occluder = 21
    """What one ray a query point meets first towards the sun (:mod:`shadowgt.occluder`): the :attr:`objects`
    colours, pixel ``n`` the ``n``-th ray's hit (``batch_scene_text``'s ``occluder_rays``)."""


class _Num(str):
    """Text made only of numbers by this module: the one kind a template slot takes."""


def _n(x: float) -> _Num:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError("a template slot got a non-finite number")
    return _Num(repr(0.0 if x == 0.0 else x))


def _vec(v) -> _Num:
    return _Num("<" + ", ".join(_n(c) for c in v) + ">")


def _numbers(a: np.ndarray, fmt: str) -> list[str]:
    """Rows of a finite numeric array as POV-Ray vectors ``<a, b, c>`` (bulk: meshes, terrain)."""
    a = np.asarray(a)
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise ValueError("a template slot got a non-finite number")
    row = "<" + ", ".join([fmt] * a.shape[1]) + ">"
    return [row % tuple(r) for r in a.tolist()]


def _fill(name: str, **slots) -> _Num:
    values = {}
    for key, val in slots.items():
        if isinstance(val, _Num):
            values[key] = val
        elif isinstance(val, (int, float, np.integer, np.floating)) and not isinstance(val, bool):
            values[key] = _n(val) if not isinstance(val, (int, np.integer)) else _Num(str(int(val)))
        else:
            raise TypeError(f"template slot {key!r} takes numbers only, got {type(val).__name__}")
    return _Num(povtemplates.load(name).substitute(values))


@dataclass(frozen=True)
class SceneTransform:
    """World ENU metres → normalised POV-Ray units: ``pov = swap((p - offset) * scale)``."""

    offset: np.ndarray
    scale: float

    def point(self, p) -> np.ndarray:
        """ENU point(s), shape ``(..., 3)`` → POV-Ray ``<x, y, z>`` = ``<e, u, n>``."""
        q = (np.asarray(p, dtype=float) - self.offset) * self.scale
        return q[..., [0, 2, 1]]

    def direction(self, d) -> np.ndarray:
        """ENU direction(s) → POV-Ray axes (no translation or scaling)."""
        return np.asarray(d, dtype=float)[..., [0, 2, 1]]

    def length(self, x: float) -> float:
        return float(x) * self.scale


def mesh_geometry(obj: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """A mesh object's file geometry (vertices (N, 3) float64, triangles (M, 3) int32), loaded once.

    Attached at validation (a path given to ``shadowgt render``), else read from the asset
    store of ``SHADOWGT_DATA_DIR`` without an owner check (the API checked the owner).
    """
    if obj.attached_geometry is None:
        from shadowgt.assets import AssetStore
        from shadowgt.settings import get_settings

        obj.attach_geometry(*AssetStore.in_data_dir(get_settings().data_dir).mesh(obj.asset, owner=None))
    return obj.attached_geometry


def mesh_vertices(obj: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """(vertices in scene ENU metres (N, 3), triangles (M, 3)): the placed mesh.

    File point ``p`` (read as scene (x, −z, y) with ``up_axis: "y"``) lands at
    ``position_m + Rz(yaw_deg) · (scale · p)``, yaw counter-clockwise seen from above.
    """
    v, f = mesh_geometry(obj)
    p = np.asarray(v, dtype=float) * obj.scale
    if obj.up_axis == "y":
        p = np.column_stack([p[:, 0], -p[:, 2], p[:, 1]])
    yaw = math.radians(obj.yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return p @ rot.T + np.asarray(obj.position_m, dtype=float), f


def object_bounds(obj) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned ENU bounds (low, high) of a scene object, shape ``(3,)`` each."""
    if isinstance(obj, Box):
        c = np.asarray(obj.center_m)
        half = np.asarray(obj.size_m) / 2.0
        yaw = math.radians(obj.yaw_deg)
        ex = abs(math.cos(yaw)) * half[0] + abs(math.sin(yaw)) * half[1]
        ey = abs(math.sin(yaw)) * half[0] + abs(math.cos(yaw)) * half[1]
        h = np.array([ex, ey, half[2]])
        return c - h, c + h
    if isinstance(obj, (Cylinder, Cone)):
        b = np.asarray(obj.base_m)
        r = max(obj.radius_m, getattr(obj, "top_radius_m", 0.0))
        return b - [r, r, 0.0], b + [r, r, obj.height_m]
    if isinstance(obj, Sphere):
        c = np.asarray(obj.center_m)
        return c - obj.radius_m, c + obj.radius_m
    if isinstance(obj, Prism):
        fp = np.asarray(obj.footprint_m)
        lo = np.append(fp.min(axis=0), obj.base_z_m)
        hi = np.append(fp.max(axis=0), obj.base_z_m + obj.height_m)
        return lo, hi
    if isinstance(obj, Mesh):
        v, f = mesh_vertices(obj)
        used = v[np.unique(f)]
        return used.min(axis=0), used.max(axis=0)
    if isinstance(obj, Buildings):
        parts = building_bounds(obj)
        if not parts:
            z = np.array([0.0, 0.0, obj.base_z_m])
            return z, z
        return np.min([lo for lo, _ in parts], axis=0), np.max([hi for _, hi in parts], axis=0)
    if isinstance(obj, Tree):
        b = np.asarray(obj.base_m)
        r = max(obj.trunk_radius_m, obj.crown_radius_m)
        return b - [r, r, 0.0], b + [r, r, obj.trunk_height_m + obj.crown_height_m]
    raise TypeError(type(obj).__name__)


def building_bounds(obj: Buildings) -> list[tuple[np.ndarray, np.ndarray]]:
    """ENU bounds (low, high) of every polygon of a ``buildings`` object."""
    out = []
    for _, shell, _, height in obj.footprints():
        out.append((np.append(shell.min(axis=0), obj.base_z_m), np.append(shell.max(axis=0), obj.base_z_m + height)))
    return out


def terrain_bounds(hf: Heightfield) -> tuple[np.ndarray, np.ndarray]:
    """ENU bounds (low, high) of a heightfield's surface."""
    z = np.asarray(hf.elevations_m, dtype=float)
    rows, cols = z.shape
    x0, y0 = hf.origin_m
    return (np.array([x0, y0, z.min()]),
            np.array([x0 + (cols - 1) * hf.cell_m, y0 + (rows - 1) * hf.cell_m, z.max()]))


def shadow_casters(request: JobRequest) -> list[tuple[np.ndarray, np.ndarray]]:
    """Bounds of everything that can cast a shadow: each object (each building of a
    ``buildings`` object: their union would be far larger) and the terrain.

    The shadow region (:mod:`shadowgt.region`) and frame reuse use these boxes
    with ``request.scene.ground.z_m`` as the floor: terrain never lies below it
    (the request model checks), so every shadow on it lies between a caster and
    the floor.
    """
    out = []
    for obj in request.scene.objects:
        out += building_bounds(obj) if isinstance(obj, Buildings) else [object_bounds(obj)]
    if request.scene.ground.heightfield is not None:
        out.append(terrain_bounds(request.scene.ground.heightfield))
    return out


def _convex_polygon(shell: np.ndarray, holes) -> bool:
    """Whether a footprint (ENU metres, shape ``(n, 2)``) bounds a convex region: no holes and every
    turn the same way (collinear vertices allowed)."""
    if holes:
        return False
    p = np.asarray(shell, dtype=float)
    if len(p) > 1 and np.allclose(p[0], p[-1]):
        p = p[:-1]
    e = np.roll(p, -1, axis=0) - p
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    tol = 1e-12 * float(np.abs(e).max()) ** 2
    return bool(np.all(cross >= -tol) or np.all(cross <= tol))


def shadow_casters_convex(request: JobRequest) -> list[bool]:
    """For each of :func:`shadow_casters`'s boxes, whether its solid is convex (then it cannot shadow
    itself, and :func:`shadowgt.region.cast_shadow_region` leaves its own pixels out).

    Boxes, cylinders, spheres and cones are; a prism or a building polygon when its footprint is
    convex and has no holes; trees (a crown over a trunk), meshes and terrain are not.
    """
    out: list[bool] = []
    for obj in request.scene.objects:
        if isinstance(obj, Buildings):
            out += [_convex_polygon(shell, holes) for _, shell, holes, _ in obj.footprints()]
        elif isinstance(obj, Prism):
            out.append(_convex_polygon(np.asarray(obj.footprint_m, dtype=float), getattr(obj, "holes_m", None)))
        else:
            out.append(isinstance(obj, (Box, Cylinder, Sphere, Cone)))
    if request.scene.ground.heightfield is not None:
        out.append(False)
    return out


def scene_transform(request: JobRequest) -> SceneTransform:
    """Centre the scene over the ground and scale it to ``NORMALISED_RADIUS``."""
    pts = [np.asarray(request.camera.position_m, dtype=float)]
    for lo, hi in shadow_casters(request):
        pts += [lo, hi]
    if len(pts) == 1:
        # No objects: the camera and a point one unit along its axis (its target, with look_at_m).
        cam = camera_frame(request.camera)
        pts.append(np.asarray(request.camera.look_at_m, dtype=float) if request.camera.look_at_m is not None
                   else cam.position + cam.forward)
    pts = np.array(pts)
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
    centre[2] = request.scene.ground.z_m
    radius = float(np.max(np.linalg.norm(pts - centre, axis=1)))
    radius = max(radius, cfg.MIN_OBJECT_SIZE_M)
    return SceneTransform(offset=centre, scale=NORMALISED_RADIUS / radius)


def _grounded_bottom(bottom_z: float, ground_z: float, scene_span: float) -> float:
    """The bottom to model: extended below ground when the object stands on it."""
    if abs(bottom_z - ground_z) <= GROUND_TOUCH_TOLERANCE * scene_span:
        return ground_z - GROUND_SINK * scene_span
    return bottom_z


def _material(rgb) -> _Num:
    """A flat colour (linear RGB)."""
    return _fill("material", r=rgb[0], g=rgb[1], b=rgb[2])


def _plan_paint(index: int, size_m, tf: SceneTransform) -> _Num:
    """Texture ``index`` in plan view: the image's left-right along +east, bottom-up along +north, one tile
    ``size_m`` [east, north], the tile grid anchored at the scene's ENU origin (0, 0)."""
    o = tf.point([0.0, 0.0, 0.0])
    return _fill("plan_paint", index=int(index), sx=tf.length(size_m[0]), sz=tf.length(size_m[1]), tx=o[0], tz=o[2])


def _rgb(c) -> dict:
    return {"r": c[0], "g": c[1], "b": c[2]}


def _object_pov(obj, tf: SceneTransform, ground_z: float, span: float,
                textures: dict[str, int] | None = None) -> list[_Num]:
    """One scene object in POV-Ray units. A ``buildings`` object is not one: :func:`prepare_scene`
    writes its features itself, each with its own instance id."""
    texture = getattr(obj, "texture", None)
    if isinstance(obj, Box):
        return [_box_pov(obj, tf, ground_z, span, textures)]
    if isinstance(obj, Cylinder):
        b = np.asarray(obj.base_m, dtype=float)
        bottom = _grounded_bottom(b[2], ground_z, span)
        p0 = tf.point([b[0], b[1], bottom])
        y1 = tf.point([b[0], b[1], b[2] + obj.height_m])[1]
        return [_fill("cylinder", x=p0[0], z=p0[2], y0=p0[1], y1=y1, radius=tf.length(obj.radius_m), **_rgb(obj.color))]
    if isinstance(obj, Cone):
        b = np.asarray(obj.base_m, dtype=float)
        r0, r1, h = obj.radius_m, obj.top_radius_m, obj.height_m
        bottom = _grounded_bottom(b[2], ground_z, span)
        sink = b[2] - bottom
        if sink > 0 and r1 > r0:
            # Keep the extrapolated base radius positive for a cone widening upwards.
            sink = min(sink, 0.5 * r0 * h / (r1 - r0))
        r_bottom = r0 - (r1 - r0) * sink / h
        p0 = tf.point([b[0], b[1], b[2] - sink])
        y1 = tf.point([b[0], b[1], b[2] + h])[1]
        return [_fill("cone", x=p0[0], z=p0[2], y0=p0[1], y1=y1, radius0=tf.length(r_bottom),
                      radius1=tf.length(r1), **_rgb(obj.color))]
    if isinstance(obj, Sphere):
        p = tf.point(obj.center_m)
        return [_fill("sphere", x=p[0], y=p[1], z=p[2], radius=tf.length(obj.radius_m), **_rgb(obj.color))]
    if isinstance(obj, Prism):
        material = _material(obj.color) if texture is None else _prism_paint(obj, textures[texture.asset], tf)
        return [_prism_pov(obj.footprint_m, obj.holes_m, obj.base_z_m, obj.height_m, material, tf, ground_z, span)]
    if isinstance(obj, Mesh):
        # Not grounded like the primitives: a mesh's faces meeting the ground gave the analytic
        # box's masks exactly at suns of 0.5° to 5° (tests/test_mesh.py), so vertices stay as given.
        v, f = mesh_vertices(obj)
        return [_mesh_pov(tf.point(v), f, _material(obj.color))]
    if isinstance(obj, Tree):
        return _tree_pov(obj, tf, ground_z, span)
    raise TypeError(type(obj).__name__)


def _box_pov(obj: Box, tf: SceneTransform, ground_z: float, span: float, textures: dict[str, int] | None) -> _Num:
    half = np.asarray(obj.size_m, dtype=float) / 2.0
    c = np.asarray(obj.center_m, dtype=float)
    bottom = _grounded_bottom(c[2] - half[2], ground_z, span)
    lo = np.array([-half[0], -half[1], bottom - c[2]])
    hi = np.array([half[0], half[1], half[2]])
    lo_p, hi_p = lo[[0, 2, 1]] * tf.scale, hi[[0, 2, 1]] * tf.scale
    t = tf.point(c)
    # POV-Ray is left-handed: a positive turn about y goes from +x (east)
    # towards -z (south), clockwise seen from above; ENU yaw is counter-clockwise.
    texture = getattr(obj, "texture", None)
    if texture is None:
        material = _material(obj.color)
    else:
        # In the box's own axes (turned by yaw_deg with it): each wall's tiles start at its
        # bottom-left corner seen from outside (v from the box's base, not the grounded bottom),
        # the top's at its south-west corner in plan view.
        su, sv = tf.length(texture.size_m[0]), tf.length(texture.size_m[1])
        material = _fill("box_paint", index=textures[texture.asset], su=su, sv=sv, hx=hi_p[0], hz=hi_p[2],
                         yb=-half[2] * tf.scale, rot_y=-obj.yaw_deg, tx=t[0], ty=t[1], tz=t[2])
    return _fill("box", x0=lo_p[0], y0=lo_p[1], z0=lo_p[2], x1=hi_p[0], y1=hi_p[1], z1=hi_p[2],
                 rot_y=-obj.yaw_deg, tx=t[0], ty=t[1], tz=t[2], material=material)


def _tree_pov(obj: Tree, tf: SceneTransform, ground_z: float, span: float) -> list[_Num]:
    """A trunk (cylinder) under a crown (cone or ellipsoid)."""
    b = np.asarray(obj.base_m, dtype=float)
    trunk_top = b[2] + obj.trunk_height_m
    crown_mid = trunk_top + obj.crown_height_m / 2.0
    trunk = Cylinder(type="cylinder", base_m=list(b), radius_m=obj.trunk_radius_m,
                     # The trunk reaches into the crown so no gap shows between them.
                     height_m=obj.trunk_height_m + obj.crown_height_m / 2.0, color=obj.trunk_color)
    out = _object_pov(trunk, tf, ground_z, span)
    if obj.crown_shape is CrownShape.cone:
        crown = Cone(type="cone", base_m=[b[0], b[1], trunk_top], radius_m=obj.crown_radius_m,
                     height_m=obj.crown_height_m, color=obj.crown_color)
        out += _object_pov(crown, tf, ground_z, span)
    else:
        p = tf.point([b[0], b[1], crown_mid])
        rr, rh = tf.length(obj.crown_radius_m), tf.length(obj.crown_height_m / 2.0)
        out.append(_fill("ellipsoid", sx=rr, sy=rh, sz=rr, x=p[0], y=p[1], z=p[2], **_rgb(obj.crown_color)))
    return out


def _prism_pov(shell, holes, base_z: float, height: float, material: _Num, tf: SceneTransform, ground_z: float,
               span: float) -> _Num:
    """A prism with holes: POV-Ray's prism takes several closed sub-polygons and fills
    by the even-odd rule, so each hole (inside the shell, apart from the others) is cut out."""
    bottom = _grounded_bottom(base_z, ground_z, span)
    y0 = tf.point([0, 0, bottom])[1]
    y1 = tf.point([0, 0, base_z + height])[1]
    rings = []
    for ring in [shell, *holes]:
        r = np.asarray(ring, dtype=float)
        closed = np.vstack([r, r[:1]])
        rings.append(tf.point(np.column_stack([closed, np.full(len(closed), ground_z)]))[:, [0, 2]])
    q = np.vstack(rings)
    points = _Num(", ".join(_numbers(q, "%r")))
    return _fill("prism", y0=y0, y1=y1, point_count=len(q), points=points, material=material)


OCCLUDER_RAY_FACE = 4.0
"""Size of a query ray's triangle, POV-Ray units: POV-Ray keeps mesh vertices in single precision, so its
normal, the ray's direction, is good to about 1e-7 · NORMALISED_RADIUS / OCCLUDER_RAY_FACE rad."""


def occluder_rays_text(origins_pov: np.ndarray, directions_pov: np.ndarray) -> _Num:
    """The ``OccluderRays`` mesh of :attr:`Pass.occluder`: face ``n`` a triangle centred on ``origins_pov[n]``
    whose normal is ``directions_pov[n]`` (unit vectors), POV-Ray axes and units.

    POV-Ray's mesh camera shoots each face's ray from its centroid along ``-(v1 - v0) × (v2 - v0)`` (its
    left-handed axes), so the vertices go round the direction clockwise seen from its head.
    """
    o = np.asarray(origins_pov, dtype=float).reshape(-1, 3)
    d = np.asarray(directions_pov, dtype=float).reshape(-1, 3)
    helper = np.where(np.abs(d[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(d, u)
    a = OCCLUDER_RAY_FACE / 2.0
    corners = [o + a * u, o + a * (-0.5 * u + 0.75 ** 0.5 * v), o + a * (-0.5 * u - 0.75 ** 0.5 * v)]
    # (c1 - c0) × (c2 - c0) is along +d for u, v, d right-handed: swap c1 and c2 for POV-Ray's -d.
    verts = np.stack([corners[0], corners[2], corners[1]], axis=1).reshape(-1, 3)
    faces = np.arange(len(verts), dtype=np.int64).reshape(-1, 3)
    return _fill("occluder_rays", vertex_count=len(verts), vertices=_Num(", ".join(_numbers(verts, "%r"))),
                 face_count=len(faces), faces=_Num(", ".join(_numbers(faces, "%d"))))


def _mesh_pov(vertices_pov: np.ndarray, triangles: np.ndarray, material: _Num) -> _Num:
    """A ``mesh2`` from POV-Ray-unit vertices and integer triangles (numbers only)."""
    # 10 significant digits: 1e-8 of the ~100-unit normalised scene, far below a pixel.
    verts = _Num(", ".join(_numbers(vertices_pov, "%.10g")))
    faces = _Num(", ".join(_numbers(np.asarray(triangles, dtype=np.int64), "%d")))
    return _fill("mesh2", vertex_count=len(vertices_pov), vertices=verts, face_count=len(triangles), faces=faces,
                 material=material)


def terrain_mesh(hf: Heightfield, ground_z: float, sink_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A heightfield as (vertices (N, 3) ENU, triangles (M, 3)): two triangles a cell,
    split south-west to north-east, and vertical walls from the grid's edge down to
    ``ground_z − sink_m`` (below the ground plane) so no light passes under a raised edge."""
    z = np.asarray(hf.elevations_m, dtype=float)
    rows, cols = z.shape
    x0, y0 = hf.origin_m
    xs = x0 + hf.cell_m * np.arange(cols)
    ys = y0 + hf.cell_m * np.arange(rows)
    gx, gy = np.meshgrid(xs, ys)
    top = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    idx = np.arange(rows * cols).reshape(rows, cols)
    p00, p10, p01, p11 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tris = [np.column_stack([p00, p10, p11]), np.column_stack([p00, p11, p01])]
    # The edge loop, counter-clockwise from the south-west corner.
    loop = np.concatenate([idx[0, :], idx[1:, -1], idx[-1, -2::-1], idx[-2:0:-1, 0]])
    low = top[loop].copy()
    low[:, 2] = ground_z - sink_m
    base = len(top)
    a, b = loop, np.roll(loop, -1)
    la = base + np.arange(len(loop))
    lb = base + np.roll(np.arange(len(loop)), -1)
    tris += [np.column_stack([a, b, lb]), np.column_stack([a, lb, la])]
    return np.vstack([top, low]), np.vstack(tris)


@dataclass(frozen=True)
class PreparedScene:
    """What every frame of a job shares: the camera and the objects, in POV-Ray units."""

    transform: SceneTransform
    camera: CameraFrame
    objects_text: str
    camera_slots: dict
    ground_color: tuple[float, float, float]
    ground_material: str = ""
    """The ground plane's (and terrain's) material: its flat colour or its plan-view texture."""
    textures_text: str = ""
    """Declarations of the texture images (``povtemplates/texture.pov``), empty without textures."""
    files: dict[str, bytes] = field(default_factory=dict)
    """The texture files POV-Ray reads, by generated name (``tex0.png`` …): :meth:`PovrayRunner.render_batch`'s
    ``extra_files``."""


def prepare_scene(request: JobRequest, camera: CameraFrame | None = None) -> PreparedScene:
    """Normalise the scene and write its objects once for all frames.

    ``camera`` is the pinhole to render with: by default the request's own; a
    larger undistorted one when the output is distorted afterwards (``shadowgt.distortion``).
    """
    tf = scene_transform(request)
    cam = camera if camera is not None else camera_frame(request.camera)
    span = NORMALISED_RADIUS / tf.scale
    ground_z = request.scene.ground.z_m
    textures = texture_indices(request)
    files = {texture_file_name(i): load_texture(asset).png for asset, i in textures.items()}
    declarations = [_fill("textures", count=len(textures))] if textures else []
    declarations += [_fill("texture", index=i) for i in textures.values()]
    ground = request.scene.ground
    ground_material = (_material(ground.color) if ground.texture is None
                       else _plan_paint(textures[ground.texture.asset], ground.texture.size_m, tf))
    parts: list[_Num] = []
    k = 1
    for obj in request.scene.objects:
        # The object-id and one-caster passes read ObjId (the instance id, shadowgt.instances) while
        # the object is parsed: a buildings object's features one id each, others one id.
        if isinstance(obj, Buildings):
            for feature in obj.feature_footprints():
                parts.append(_Num(f"#declare ObjId = {int(k)};"))
                parts += [_prism_pov(shell, holes, obj.base_z_m, height, _material(obj.color), tf, ground_z, span)
                          for _, shell, holes, height in feature]
                k += 1
            continue
        parts.append(_Num(f"#declare ObjId = {int(k)};"))
        parts += _object_pov(obj, tf, ground_z, span, textures)
        k += 1
    # Terrain is ground: id 0 in the object-id pass.
    parts.append(_Num("#declare ObjId = 0;"))
    hf = request.scene.ground.heightfield
    if hf is not None:
        v, f = terrain_mesh(hf, ground_z, GROUND_SINK * span)
        parts.append(_mesh_pov(tf.point(v), f, ground_material))
    loc = tf.point(cam.position)
    # Explicit direction/right/up (no look_at): fx ≠ fy and an off-centre principal point
    # are exact (CameraFrame.povray_vectors derives them).
    d, r, u = (tf.direction(v) for v in cam.povray_vectors())
    slots = dict(
        cam_x=loc[0], cam_y=loc[1], cam_z=loc[2],
        dir_x=d[0], dir_y=d[1], dir_z=d[2],
        right_x=r[0], right_y=r[1], right_z=r[2],
        up_x=u[0], up_y=u[1], up_z=u[2],
    )
    return PreparedScene(
        transform=tf,
        camera=cam,
        objects_text=_Num("\n".join(parts)),
        camera_slots=slots,
        ground_color=tuple(request.scene.ground.color),
        ground_material=ground_material,
        textures_text=_Num("\n".join(declarations)),
        files=files,
    )


DEPTH_PERIODS = (2.0 ** 20, 2.0 ** 8, 2.0 ** -4)
"""Periods of the depth pass's three channels, POV-Ray units (the scene spans about ``NORMALISED_RADIUS``):
red holds distances up to 2^20 (10^4 scene radii) to 16 units, blue resolves 2^-4 / 65535, about 1e-6.
Each period is 4096 times the next, 8 times what its 16-bit quantum needs to tell the next one's turns."""

PACKED_BITS = (8, 16)
"""Output bits a channel a packed mask frame may be rendered at: it holds that many suns, a
:attr:`Pass.cast` frame three times as many."""
CAST_PASSES = frozenset({Pass.cast, Pass.caster_cast})
"""Packed passes that hold a sun's cast shadow alone, in any of the three channels."""


def batch_scene_text(scene: PreparedScene, sun_dirs_enu: np.ndarray, passes: list[Pass],
                     casters: list[int | tuple[int, ...]] | None = None, *, sun_intensities=None, sky_ambients=None,
                     packed_suns: list[np.ndarray] | None = None, packed_bits: int = 8,
                     occluder_rays: _Num | None = None) -> str:
    """A POV-Ray scene rendering ``len(passes)`` animation frames: frame ``k`` is
    ``passes[k]`` lit by the sun towards ``sun_dirs_enu[k]`` (ENU unit vector);
    ``casters[k]`` is the instance (its 1-based id), or the tuple of instances, casting shadows in a
    ``Pass.caster`` frame (every other object casts none);
    ``sun_intensities[k]`` and ``sky_ambients[k]`` light the images (default: ``SUN_INTENSITY``, ``SKY_AMBIENT``).

    A :attr:`Pass.mask_packed` or :attr:`Pass.caster_packed` frame ``k`` is lit by the suns
    ``packed_suns[k]`` (shape ``(m, 3)``, ENU unit vectors, ``1 <= m <= packed_bits``) instead, and
    must be rendered with ``packed_bits`` output bits a channel (``sun_dirs_enu[k]`` is not used);
    a :attr:`Pass.cast` or :attr:`Pass.caster_cast` frame likewise, with ``m <= 3 * packed_bits``.
    A :attr:`Pass.occluder` frame shoots the rays ``occluder_rays`` (:func:`occluder_rays_text`).
    """
    if len(passes) == 0 or len(passes) != len(sun_dirs_enu):
        raise ValueError("one sun direction per pass")
    if packed_bits not in PACKED_BITS:
        raise ValueError(f"packed_bits must be one of {PACKED_BITS}")
    packed = [np.asarray(p, dtype=float).reshape(-1, 3) for p in packed_suns] if packed_suns is not None else None
    if packed is not None and len(packed) != len(passes):
        raise ValueError("one set of packed suns per pass")
    if packed is not None and any(not 1 <= len(p) <= packed_bits * (3 if Pass(k) in CAST_PASSES else 1)
                                  for p, k in zip(packed, passes)):
        raise ValueError(f"a packed frame holds 1 to {packed_bits} suns, a cast-shadow frame 3 × {packed_bits}")
    casters = [(0,)] * len(passes) if casters is None else [
        tuple(int(x) for x in c) if isinstance(c, (tuple, list)) else (int(c),) for c in casters]
    if len(casters) != len(passes) or not all(casters):
        raise ValueError("one caster or a tuple of them per pass")
    # POV-Ray arrays are rectangular: -1, no instance's id, pads the shorter rows.
    caster_width = max(len(c) for c in casters)
    n = len(passes)
    sun_i = np.full(n, cfg.SUN_INTENSITY) if sun_intensities is None else np.asarray(sun_intensities, float)
    sky_a = np.full(n, cfg.SKY_AMBIENT) if sky_ambients is None else np.asarray(sky_ambients, float)
    if sun_i.shape != (n,) or sky_a.shape != (n,):
        raise ValueError("one sun intensity and one sky ambient per pass")
    sun = scene.transform.direction(np.asarray(sun_dirs_enu, dtype=float))
    # Frames that pack no suns keep a row of their own sun, never read (POV-Ray arrays are rectangular).
    rows = [scene.transform.direction(p) for p in packed] if packed is not None else [s[None] for s in sun]
    width = max(len(r) for r in rows)
    pack_rows = ", ".join("{" + ", ".join(_vec(r[min(j, len(r) - 1)]) for j in range(width)) + "}" for r in rows)
    # Only images trace more than one bounce; masks need camera rays and shadow rays.
    return _fill(
        "batch",
        frame_count=len(passes),
        sun_dirs=_Num(", ".join(_vec(s) for s in sun)),
        pack_width=width,
        pack_counts=_Num(", ".join(str(len(r)) for r in rows)),
        pack_suns=_Num(pack_rows),
        pack_bits=packed_bits,
        pack_max=(1 << packed_bits) - 1,
        passes=_Num(", ".join(str(int(Pass(p))) for p in passes)),
        caster_width=caster_width,
        casters=_Num(", ".join("{" + ", ".join(str(x) for x in c + (-1,) * (caster_width - len(c))) + "}"
                               for c in casters)),
        max_trace_level=1,
        light_distance=LIGHT_DISTANCE,
        sun_intensities=_Num(", ".join(_n(x) for x in sun_i)),
        sky_ambients=_Num(", ".join(_n(x) for x in sky_a)),
        sky_r=SKY_COLOR[0], sky_g=SKY_COLOR[1], sky_b=SKY_COLOR[2],
        depth_periods=_Num(", ".join(_n(p) for p in DEPTH_PERIODS)),
        occluder_rays=_Num("") if occluder_rays is None else occluder_rays,
        ground_material=_Num(scene.ground_material or _material(scene.ground_color)),
        textures=_Num(scene.textures_text),
        objects=_Num(scene.objects_text),
        **scene.camera_slots,
    )


WALL_AXIS_MERGE_RAD = 1.0e-6
"""Prism walls whose outward normals lie this close (chained) share one texture projection. POV-Ray's
slope pattern is linear in the angle and reads about 1.5e-8 rad off for a wall facing exactly along
its direction (acos near 1), so the walls of different projections must lie well apart from that."""


def _wall_axes(rings) -> list[tuple[float, float, float]]:
    """The outward wall normals of a polygon with holes, merged: (angle of the mean normal (rad,
    counter-clockwise from east), half-width of the merged group (rad), gap to the nearest other group (rad))."""
    angles = []
    for k, ring in enumerate(rings):
        r = np.asarray(ring, dtype=float)
        nxt = np.roll(r, -1, axis=0)
        area2 = float(np.sum(r[:, 0] * nxt[:, 1] - nxt[:, 0] * r[:, 1]))
        # The solid lies left of a counter-clockwise shell's edges and right of a counter-clockwise hole's.
        outward_right = (area2 > 0) == (k == 0)
        t = nxt - r
        normals = np.column_stack([t[:, 1], -t[:, 0]]) if outward_right else np.column_stack([-t[:, 1], t[:, 0]])
        angles += np.arctan2(normals[:, 1], normals[:, 0]).tolist()
    angles = np.sort(np.mod(angles, 2 * np.pi))
    groups: list[list[float]] = []
    for a in angles:
        if groups and a - groups[-1][-1] <= WALL_AXIS_MERGE_RAD:
            groups[-1].append(a)
        else:
            groups.append([a])
    if len(groups) > 1 and groups[0][0] + 2 * np.pi - groups[-1][-1] <= WALL_AXIS_MERGE_RAD:
        groups[0] = [a - 2 * np.pi for a in groups.pop()] + groups[0]
    out = []
    for g in groups:
        lo, hi = g[0], g[-1]
        mid = (lo + hi) / 2.0
        gap = min((abs((o - mid + np.pi) % (2 * np.pi) - np.pi) for h in groups if h is not g for o in h),
                  default=np.pi)
        out.append((mid, (hi - lo) / 2.0, gap))
    return out


def _prism_paint(obj: Prism, index: int, tf: SceneTransform) -> _Num:
    """A prism's texture: its top in plan view like the ground; on each wall u runs left to right seen
    from outside, ``u = p · right`` with ``right`` the outward normal turned 90° counter-clockwise (measured
    from the ENU origin, so walls facing the same way share one tile grid), v up from ``base_z_m``.

    One pigment paints the whole prism (its geometry is the colour prism's, for the masks): POV-Ray's
    slope pattern picks the top by its normal, then each wall direction in turn."""
    su, sv = tf.length(obj.texture.size_m[0]), tf.length(obj.texture.size_m[1])
    o = tf.point([0.0, 0.0, obj.base_z_m])
    walls = None
    for angle, half_width, gap in _wall_axes([obj.footprint_m, *obj.holes_m]):
        n = np.array([math.cos(angle), math.sin(angle)])  # ENU east, north
        right = np.array([-n[1], n[0]])
        paint = _fill("wall_paint", index=index, su=su, sv=sv, rx=right[0], rz=right[1], nx=n[0], nz=n[1],
                      tx=o[0], ty=o[1], tz=o[2])
        if walls is None:
            walls = paint
            continue
        # Slope along n is 1 − angle/π: this group's walls read at least 1 − half_width/π, every other
        # wall at most 1 − gap/π; the threshold lies halfway.
        threshold = 1.0 - ((half_width + gap) / 2.0) / math.pi
        walls = _fill("wall_choice", nx=n[0], nz=n[1], threshold=threshold, rest=walls, same=paint)
    return _fill("prism_paint", index=index, su=su, sv=sv, tx=o[0], tz=o[2], walls=walls)
