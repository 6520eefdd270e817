"""An independent analytic reference: cast shadows of vertical cylinders, boxes,
spheres, vertical (truncated) cones, trees (a trunk cylinder and an ellipsoid or
cone crown) and vertical prisms (any simple footprint, concave ones included)
on the ground plane, by ray casting in numpy.

Written from the contract alone (pinhole camera, pixel centres, ENU, sun
vector), not from shadowgt's renderer, so that rendered masks can be compared
pixel by pixel against it.
"""

from __future__ import annotations

import math

import numpy as np

INF = np.inf


def sun_vector(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])


def camera_rays(position, look_at, hfov_deg, width, height, up=(0.0, 0.0, 1.0)):
    """Ray origins (3,) and unit directions (H, W, 3) through pixel centres."""
    pos = np.asarray(position, float)
    f = np.asarray(look_at, float) - pos
    f /= np.linalg.norm(f)
    up = np.asarray(up, float)
    r = np.cross(f, up)
    if np.linalg.norm(r) < 1e-9:
        r = np.cross(f, [0.0, 1.0, 0.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    th = math.tan(math.radians(hfov_deg) / 2)
    tv = th * height / width
    x = ((np.arange(width) + 0.5) / width * 2 - 1) * th
    y = (1 - (np.arange(height) + 0.5) / height * 2) * tv
    d = f + x[None, :, None] * r + y[:, None, None] * u
    return pos, d / np.linalg.norm(d, axis=-1, keepdims=True)


def hit_cylinder(o, d, base, radius, height):
    """Nearest positive t where rays o + t d hit a closed vertical cylinder; inf if none."""
    o = np.broadcast_to(np.asarray(o, float), d.shape)
    ox, oy, oz = o[..., 0] - base[0], o[..., 1] - base[1], o[..., 2] - base[2]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    best = np.full(d.shape[:-1], INF)
    a = dx * dx + dy * dy
    b = 2 * (ox * dx + oy * dy)
    c = ox * ox + oy * oy - radius * radius
    disc = b * b - 4 * a * c
    ok = (a > 1e-15) & (disc >= 0)
    sq = np.sqrt(np.where(ok, disc, 0))
    for sign in (-1, 1):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-b + sign * sq) / (2 * a)
        z = oz + t * dz
        good = ok & (t > 1e-9) & (z >= 0) & (z <= height)
        best = np.where(good & (t < best), t, best)
    for zc in (0.0, height):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (zc - oz) / dz
        px, py = ox + t * dx, oy + t * dy
        good = (np.abs(dz) > 1e-15) & (t > 1e-9) & (px * px + py * py <= radius * radius)
        best = np.where(good & (t < best), t, best)
    return best


def hit_box(o, d, center, size, yaw_deg=0.0):
    """Nearest positive t where rays hit a box turned by yaw (counter-clockwise from above)."""
    yaw = math.radians(yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    # world -> box frame: rotate by -yaw about z
    rot = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    o = np.broadcast_to(np.asarray(o, float), d.shape) - np.asarray(center, float)
    ol = o @ rot.T
    dl = d @ rot.T
    half = np.asarray(size, float) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - ol) / dl
        t2 = (half - ol) / dl
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (tmax >= tmin) & (tmax > 1e-9)
    t = np.where(tmin > 1e-9, tmin, tmax)
    return np.where(hit, t, INF)


def hit_sphere(o, d, center, semi_axes):
    """Nearest positive t where rays hit an axis-aligned ellipsoid (a sphere when the
    three semi-axes are equal); inf if none."""
    s = np.asarray(semi_axes, float)
    q = (np.broadcast_to(np.asarray(o, float), d.shape) - np.asarray(center, float)) / s
    e = d / s
    a = np.sum(e * e, axis=-1)
    b = 2 * np.sum(q * e, axis=-1)
    c = np.sum(q * q, axis=-1) - 1.0
    disc = b * b - 4 * a * c
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0))
    best = np.full(d.shape[:-1], INF)
    for sign in (1, -1):  # far root first, so the near one wins where both are ahead
        t = (-b + sign * sq) / (2 * a)
        best = np.where(ok & (t > 1e-9), t, best)
    return best


def hit_cone(o, d, base, radius, top_radius, height):
    """Nearest positive t where rays hit a closed vertical truncated cone: ``radius`` at
    ``base``, ``top_radius`` at ``height`` above it (equal radii: a cylinder); inf if none."""
    o = np.broadcast_to(np.asarray(o, float), d.shape)
    ox, oy, oz = o[..., 0] - base[0], o[..., 1] - base[1], o[..., 2] - base[2]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    k = (top_radius - radius) / height  # radius gained per metre up
    r_o = radius + k * oz  # the side's radius at the ray origin's height
    # (ox + t dx)^2 + (oy + t dy)^2 = (r_o + k t dz)^2
    a = dx * dx + dy * dy - k * k * dz * dz
    b = 2 * (ox * dx + oy * dy - k * dz * r_o)
    c = ox * ox + oy * oy - r_o * r_o
    best = np.full(d.shape[:-1], INF)
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = np.abs(a) > 1e-12
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.where(quad & (disc >= 0), disc, 0))
        roots = [np.where(quad & (disc >= 0), (-b + sign * sq) / (2 * a), np.nan) for sign in (-1, 1)]
        roots.append(np.where(~quad & (np.abs(b) > 1e-15), -c / b, np.nan))  # a ray parallel to the slant
        for t in roots:
            z = oz + t * dz
            # 0 <= z <= height keeps the real nappe: the radius there lies between the two, >= 0.
            good = (t > 1e-9) & (z >= 0) & (z <= height)
            best = np.where(good & (t < best), t, best)
        for zc, rc in ((0.0, radius), (height, top_radius)):
            t = (zc - oz) / dz
            px, py = ox + t * dx, oy + t * dy
            good = (np.abs(dz) > 1e-15) & (t > 1e-9) & (px * px + py * py <= rc * rc)
            best = np.where(good & (t < best), t, best)
    return best


def _ring(footprint) -> np.ndarray:
    """The footprint as an anticlockwise ring (n, 2), seen from above."""
    fp = np.asarray(footprint, float)
    if np.allclose(fp[0], fp[-1]):
        fp = fp[:-1]
    x, y = fp[:, 0], fp[:, 1]
    area2 = np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return fp if area2 > 0 else fp[::-1]


def inside_polygon(px, py, ring) -> np.ndarray:
    """Even-odd point-in-polygon test of points (px, py) against ring (n, 2)."""
    inside = np.zeros(np.shape(px), bool)
    for (x0, y0), (x1, y1) in zip(ring, np.roll(ring, -1, axis=0)):
        crosses = (y0 > py) != (y1 > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (px < xc)
    return inside


def hit_prism(o, d, footprint, z0, z1):
    """Nearest positive t where rays hit a vertical prism: the footprint polygon (ENU
    east, north) extruded from z0 to z1; inf if none."""
    ring = _ring(footprint)
    o = np.broadcast_to(np.asarray(o, float), d.shape)
    ox, oy, oz = o[..., 0], o[..., 1], o[..., 2]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    best = np.full(d.shape[:-1], INF)
    for (x0, y0), (x1, y1) in zip(ring, np.roll(ring, -1, axis=0)):
        ex, ey = x1 - x0, y1 - y0
        # o + t d = (x0, y0) + u (ex, ey) in the plane: Cramer's rule.
        den = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((x0 - ox) * ey - (y0 - oy) * ex) / den
            u = ((x0 - ox) * dy - (y0 - oy) * dx) / den
        z = oz + t * dz
        good = (np.abs(den) > 1e-15) & (t > 1e-9) & (u >= 0) & (u <= 1) & (z >= z0) & (z <= z1)
        best = np.where(good & (t < best), t, best)
    for zc in (z0, z1):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (zc - oz) / dz
        good = (np.abs(dz) > 1e-15) & (t > 1e-9)
        good &= inside_polygon(ox + np.where(good, t, 0) * dx, oy + np.where(good, t, 0) * dy, ring)
        best = np.where(good & (t < best), t, best)
    return best


def primitives(objects: list[dict]) -> list[dict]:
    """The scene's objects as the solids they are made of: a tree is its trunk (a cylinder
    reaching half-way into the crown, as the contract's trunk-and-crown is modelled) and
    its crown (an ellipsoid filling the crown height, or a cone on the trunk's top)."""
    out = []
    for ob in objects:
        if ob["type"] != "tree":
            out.append(ob)
            continue
        b = np.asarray(ob["base_m"], float)
        top = b[2] + ob["trunk_height_m"]
        out.append({"type": "cylinder", "base_m": b.tolist(), "radius_m": ob["trunk_radius_m"],
                    "height_m": ob["trunk_height_m"] + ob["crown_height_m"] / 2})
        if ob.get("crown_shape", "ellipsoid") == "cone":
            out.append({"type": "cone", "base_m": [b[0], b[1], top], "radius_m": ob["crown_radius_m"],
                        "top_radius_m": 0.0, "height_m": ob["crown_height_m"]})
        else:
            r, h = ob["crown_radius_m"], ob["crown_height_m"] / 2
            out.append({"type": "ellipsoid", "center_m": [b[0], b[1], top + h], "semi_axes_m": [r, r, h]})
    return out


def _hit(ob, origin, dirs):
    t = ob["type"]
    if t == "cylinder":
        return hit_cylinder(origin, dirs, np.asarray(ob["base_m"], float), ob["radius_m"], ob["height_m"])
    if t == "box":
        return hit_box(origin, dirs, ob["center_m"], ob["size_m"], ob.get("yaw_deg", 0.0))
    if t == "sphere":
        return hit_sphere(origin, dirs, ob["center_m"], [ob["radius_m"]] * 3)
    if t == "ellipsoid":
        return hit_sphere(origin, dirs, ob["center_m"], ob["semi_axes_m"])
    if t == "cone":
        return hit_cone(origin, dirs, np.asarray(ob["base_m"], float), ob["radius_m"], ob.get("top_radius_m", 0.0),
                        ob["height_m"])
    if t == "prism":
        z0 = ob.get("base_z_m", 0.0)
        return hit_prism(origin, dirs, ob["footprint_m"], z0, z0 + ob["height_m"])
    raise ValueError(t)


def _size(ob) -> float:
    """A length of the object, metres: scales the offsets that keep a ray off its own start."""
    t = ob["type"]
    if t == "box":
        return float(max(ob["size_m"]))
    if t == "sphere":
        return float(ob["radius_m"])
    if t == "ellipsoid":
        return float(max(ob["semi_axes_m"]))
    if t == "prism":
        return float(max(ob["height_m"], np.ptp(np.asarray(ob["footprint_m"], float), axis=0).max()))
    return float(max(ob["height_m"], ob["radius_m"]))


def _normal(ob, p):
    """Outward unit normals of object ``ob`` at surface points ``p`` (..., 3)."""
    t = ob["type"]
    if t == "cylinder":
        b = np.asarray(ob["base_m"], float)
        q = p - b
        n = np.zeros_like(p)
        side = np.stack([q[..., 0], q[..., 1], np.zeros(q.shape[:-1])], -1) / ob["radius_m"]
        eps = 1e-7 * max(ob["height_m"], ob["radius_m"])
        top = np.abs(q[..., 2] - ob["height_m"]) < eps
        bottom = np.abs(q[..., 2]) < eps
        n[:] = side
        n[top] = [0, 0, 1]
        n[bottom] = [0, 0, -1]
        return n
    if t in ("sphere", "ellipsoid"):
        s = np.asarray(ob["semi_axes_m"] if t == "ellipsoid" else [ob["radius_m"]] * 3, float)
        n = (p - np.asarray(ob["center_m"], float)) / (s * s)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)
    if t == "cone":
        q = p - np.asarray(ob["base_m"], float)
        r0, r1, h = ob["radius_m"], ob.get("top_radius_m", 0.0), ob["height_m"]
        k = (r1 - r0) / h
        # The gradient of x^2 + y^2 - r(z)^2, halved.
        n = np.stack([q[..., 0], q[..., 1], -k * (r0 + k * q[..., 2])], -1)
        n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
        eps = 1e-7 * max(h, r0, r1)
        n[np.abs(q[..., 2] - h) < eps] = [0, 0, 1]
        n[np.abs(q[..., 2]) < eps] = [0, 0, -1]
        return n
    if t == "prism":
        ring = _ring(ob["footprint_m"])
        z0 = ob.get("base_z_m", 0.0)
        z1 = z0 + ob["height_m"]
        # A wall point lies on its edge: take the nearest edge's outward normal.
        best = np.full(p.shape[:-1], INF)
        n = np.zeros_like(p)
        for (x0, y0), (x1, y1) in zip(ring, np.roll(ring, -1, axis=0)):
            ex, ey = x1 - x0, y1 - y0
            u = np.clip(((p[..., 0] - x0) * ex + (p[..., 1] - y0) * ey) / (ex * ex + ey * ey), 0, 1)
            dist = np.hypot(p[..., 0] - (x0 + u * ex), p[..., 1] - (y0 + u * ey))
            closer = dist < best
            best = np.where(closer, dist, best)
            length = math.hypot(ex, ey)
            n[closer] = [ey / length, -ex / length, 0.0]  # right of an anticlockwise edge: outward
        eps = 1e-7 * _size(ob)
        n[np.abs(p[..., 2] - z1) < eps] = [0, 0, 1]
        n[np.abs(p[..., 2] - z0) < eps] = [0, 0, -1]
        return n
    yaw = math.radians(ob.get("yaw_deg", 0.0))
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    ql = (p - np.asarray(ob["center_m"], float)) @ rot.T
    half = np.asarray(ob["size_m"], float) / 2
    k = np.argmax(np.abs(ql) / half, axis=-1)
    nl = np.zeros_like(p)
    np.put_along_axis(nl, k[..., None], np.sign(np.take_along_axis(ql, k[..., None], -1)), axis=-1)
    return nl @ rot


def reference_masks(camera: dict, objects: list[dict], sun_az_deg: float, sun_el_deg: float, ground_z: float = 0.0,
                    *, rays: tuple[np.ndarray, np.ndarray] | None = None):
    """(cast-shadow mask, object silhouette), shape (H, W), for the objects on the ground.

    A pixel is in a cast shadow when the surface it sees (ground or object)
    faces the sun and the ray from it towards the sun meets an object (another
    one, or another part of a concave prism; a tree's trunk and crown are two). ``rays``
    (origin (3,), unit directions (H, W, 3)) replaces the pinhole's own rays,
    e.g. for a distorted camera.
    """
    if rays is not None:
        o, d = rays
    else:
        o, d = camera_rays(camera["position_m"], camera["look_at_m"], camera["hfov_deg"], camera["width_px"],
                           camera["height_px"], camera.get("up_m") or (0.0, 0.0, 1.0))
    sun = sun_vector(sun_az_deg, sun_el_deg)
    objects = primitives(objects)
    hits = np.stack([_hit(ob, o, d) for ob in objects]) if objects else np.full((1,) + d.shape[:-1], INF)
    which = np.argmin(hits, axis=0)
    t_obj = np.min(hits, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[..., 2] < 0, (ground_z - o[2]) / d[..., 2], INF)
    sees_ground = np.isfinite(t_ground) & (t_ground < t_obj)
    silhouette = np.isfinite(t_obj) & ~sees_ground
    shadow = np.zeros(d.shape[:-1], bool)
    # Ground receivers: every object may shadow them.
    p = o + np.where(sees_ground, t_ground, 0.0)[..., None] * d
    p[..., 2] = ground_z
    s = np.broadcast_to(sun, p.shape)
    blocked = np.zeros(d.shape[:-1], bool)
    for ob in objects:
        blocked |= np.isfinite(_hit(ob, p, s))
    shadow |= sees_ground & blocked
    # Object receivers: lit-facing surfaces shadowed by another object.
    for k, ob in enumerate(objects):
        on = silhouette & (which == k)
        if not on.any():
            continue
        q = o + np.where(on, t_obj, 0.0)[..., None] * d
        faces = (_normal(ob, q) @ sun) > 0
        blocked = np.zeros(d.shape[:-1], bool)
        for m, other in enumerate(objects):
            if m != k:
                blocked |= np.isfinite(_hit(other, q, s))
            elif other["type"] == "prism":
                # A concave footprint shadows its own walls; start the ray just off the wall.
                blocked |= np.isfinite(_hit(other, q + 1e-6 * _size(other) * s, s))
        shadow |= on & faces & blocked
    return shadow, silhouette


def boundary_band(*masks: np.ndarray, width: int = 1) -> np.ndarray:
    """Pixels within ``width`` of an edge of any mask: where a pixel-centre sample may differ."""
    band = np.zeros(masks[0].shape, bool)
    for m in masks:
        m = m.astype(bool)
        pad = np.pad(m, width, mode="edge")
        h, w = m.shape
        lo = np.ones_like(m)
        hi = np.zeros_like(m)
        for dy in range(-width, width + 1):
            for dx in range(-width, width + 1):
                win = pad[width + dy : width + dy + h, width + dx : width + dx + w]
                lo &= win
                hi |= win
        band |= lo != hi
    return band


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


EDGE_TIES = 3
"""Wrong pixels allowed in a frame, each on an edge of the reference or the silhouette:
a pixel centre that lies on an edge to within POV-Ray's float precision may go either way."""


def assert_exact_mask(mask: np.ndarray, ref: np.ndarray, silhouette: np.ndarray, what: str = "",
                      max_edge_ties: int = EDGE_TIES) -> None:
    """``mask`` is the reference but for at most ``max_edge_ties`` pixels, all on an edge."""
    wrong = mask != ref
    off_edge = wrong & ~boundary_band(ref, silhouette)
    assert not off_edge.any(), (f"{what}: {int(off_edge.sum())} wrong pixels away from any edge, "
                                f"e.g. (row, col) {np.argwhere(off_edge)[:5].tolist()}")
    assert wrong.sum() <= max_edge_ties, (f"{what}: {int(wrong.sum())} wrong pixels on edges "
                                          f"(> {max_edge_ties}; {int(ref.sum())} in the reference), "
                                          f"e.g. {np.argwhere(wrong)[:5].tolist()}")


def reference_instances(camera: dict, objects: list[dict], sun_az_deg: float, sun_el_deg: float,
                        ground_z: float = 0.0, ids: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(object seen, nearest occluder) ids, shape (H, W), 1-based (0: none), for cylinders, boxes and
    convex-footprint prisms.

    The nearest occluder of a cast-shadowed pixel is the object with the
    smallest ray parameter along the ray from its surface point towards the sun.
    ``ids`` gives each object's instance id (default 1, 2, …): several solids
    with one id are one instance (a courtyard building as its four walls), and
    one shadows another of the same instance as it shadows any other.
    """
    ids = np.arange(1, len(objects) + 1) if ids is None else np.asarray(ids)
    o, d = camera_rays(camera["position_m"], camera["look_at_m"], camera["hfov_deg"], camera["width_px"],
                       camera["height_px"], camera.get("up_m") or (0.0, 0.0, 1.0))
    sun = sun_vector(sun_az_deg, sun_el_deg)
    hits = np.stack([_hit(ob, o, d) for ob in objects])
    which = np.argmin(hits, axis=0)
    t_obj = np.min(hits, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[..., 2] < 0, (ground_z - o[2]) / d[..., 2], INF)
    sees_ground = np.isfinite(t_ground) & (t_ground < t_obj)
    silhouette = np.isfinite(t_obj) & ~sees_ground
    seen = np.where(silhouette, ids[which], 0).astype(np.uint16)
    t = np.where(sees_ground, t_ground, np.where(silhouette, t_obj, 0.0))
    p = o + t[..., None] * d
    p[sees_ground] = p[sees_ground] * [1, 1, 0] + [0, 0, ground_z]
    s = np.broadcast_to(sun, p.shape)
    facing = sees_ground.copy()
    for k, ob in enumerate(objects):
        on = silhouette & (which == k)
        if on.any():
            facing[on] = (_normal(ob, p[on]) @ sun) > 0
    along = np.stack([np.where(silhouette & (which == k), INF, _hit(ob, p, s)) for k, ob in enumerate(objects)])
    nearest = np.argmin(along, axis=0)
    blocked = np.isfinite(np.min(along, axis=0))
    shadow = np.where((sees_ground | silhouette) & facing & blocked, ids[nearest], 0).astype(np.uint16)
    return seen, shadow


def reference_masks_inclined(camera: dict, objects: list[dict], sun_az_deg: float, sun_el_deg: float,
                             slope: tuple[float, float] = (0.0, 0.0), z0: float = 0.0):
    """(cast-shadow mask, object silhouette) over inclined ground ``z = z0 + sx·x + sy·y``.

    The same rule as :func:`reference_masks` with the plane for the ground: a
    seen surface (the plane, or an object) facing the sun is in a cast shadow
    when the ray from it towards the sun meets an object (or, for an object's
    surface, the plane). Objects may reach below the plane; those parts are hidden.
    """
    o, d = camera_rays(camera["position_m"], camera["look_at_m"], camera["hfov_deg"], camera["width_px"],
                       camera["height_px"], camera.get("up_m") or (0.0, 0.0, 1.0))
    sun = sun_vector(sun_az_deg, sun_el_deg)
    sx, sy = slope
    n_plane = np.array([-sx, -sy, 1.0]) / math.sqrt(sx * sx + sy * sy + 1.0)

    def hit_plane(orig, dirs):
        orig = np.broadcast_to(np.asarray(orig, float), dirs.shape)
        num = z0 + sx * orig[..., 0] + sy * orig[..., 1] - orig[..., 2]
        den = dirs[..., 2] - sx * dirs[..., 0] - sy * dirs[..., 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        return np.where(np.isfinite(t) & (t > 1e-9), t, INF)

    hits = np.stack([_hit(ob, o, d) for ob in objects]) if objects else np.full((1,) + d.shape[:-1], INF)
    t_ground = hit_plane(o, d)
    # An object's hit counts only above the plane (below it is buried).
    above = []
    for k in range(len(hits)):
        q = o + np.where(np.isfinite(hits[k]), hits[k], 0.0)[..., None] * d
        buried = q[..., 2] < z0 + sx * q[..., 0] + sy * q[..., 1]
        above.append(np.where(buried, INF, hits[k]))
    hits = np.stack(above)
    which = np.argmin(hits, axis=0)
    t_obj = np.min(hits, axis=0)
    sees_ground = np.isfinite(t_ground) & (t_ground < t_obj)
    silhouette = np.isfinite(t_obj) & ~sees_ground
    s = np.broadcast_to(sun, d.shape)
    p = o + np.where(sees_ground, t_ground, 0.0)[..., None] * d
    blocked = np.zeros(d.shape[:-1], bool)
    for ob in objects:
        blocked |= np.isfinite(_hit(ob, p, s))
    shadow = sees_ground & blocked & (float(n_plane @ sun) > 0)
    for k, ob in enumerate(objects):
        on = silhouette & (which == k)
        if not on.any():
            continue
        q = o + np.where(on, t_obj, 0.0)[..., None] * d
        faces = (_normal(ob, q) @ sun) > 0
        blocked = np.isfinite(hit_plane(q, s))
        for m, other in enumerate(objects):
            if m != k:
                blocked |= np.isfinite(_hit(other, q, s))
        shadow |= on & faces & blocked
    return shadow, silhouette
