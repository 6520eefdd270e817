"""An independent analytic reference: cast shadows of vertical cylinders and
boxes on the ground plane, by ray casting in numpy.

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


def _hit(ob, origin, dirs):
    if ob["type"] == "cylinder":
        return hit_cylinder(origin, dirs, np.asarray(ob["base_m"], float), ob["radius_m"], ob["height_m"])
    if ob["type"] == "box":
        return hit_box(origin, dirs, ob["center_m"], ob["size_m"], ob.get("yaw_deg", 0.0))
    raise ValueError(ob["type"])


def _normal(ob, p):
    """Outward unit normals of object ``ob`` at surface points ``p`` (..., 3)."""
    if ob["type"] == "cylinder":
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
    """(cast-shadow mask, object silhouette), shape (H, W), for cylinders and boxes on the ground.

    A pixel is in a cast shadow when the surface it sees (ground or object)
    faces the sun and the ray from it towards the sun meets an object. ``rays``
    (origin (3,), unit directions (H, W, 3)) replaces the pinhole's own rays,
    e.g. for a distorted camera.
    """
    if rays is not None:
        o, d = rays
    else:
        o, d = camera_rays(camera["position_m"], camera["look_at_m"], camera["hfov_deg"], camera["width_px"],
                           camera["height_px"], camera.get("up_m") or (0.0, 0.0, 1.0))
    sun = sun_vector(sun_az_deg, sun_el_deg)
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
