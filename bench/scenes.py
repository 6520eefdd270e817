"""Scenes of the benchmark: the sweep scene (a vertical cylinder and a yawed box, which the
analytic reference handles, shadows of one on the other included) and a grid of n objects."""

from __future__ import annotations

import copy
import math

from bench.common import load_example

SWEEP_ELEVATIONS = [1, 2, 3, 5, 10, 20, 35, 50, 65, 80, 89]

SWEEP_CAMERA = {"position_m": [3.6, -4.4, 2.3], "look_at_m": [0.6, 0.5, 0.8], "hfov_deg": 58}

SWEEP_OBJECTS = [
    {"type": "cylinder", "base_m": [0.0, 0.0, 0.0], "radius_m": 0.3, "height_m": 2.0, "color": [0.9, 0.8, 0.2]},
    {"type": "box", "center_m": [1.5, 1.1, 0.6], "size_m": [1.4, 0.7, 1.2], "yaw_deg": 37.0, "color": [0.35, 0.55, 0.8]},
]
GROUND_COLOR = [0.6, 0.6, 0.6]


def sweep_suns(n: int = 24) -> list[tuple[float, float]]:
    """n suns: azimuth k·360/n (every azimuth band), elevation cycling through SWEEP_ELEVATIONS."""
    return [(k * 360.0 / n, float(SWEEP_ELEVATIONS[k % len(SWEEP_ELEVATIONS)])) for k in range(n)]


def _base_request() -> dict:
    req = load_example("paper_cylinder.json")
    req["time"] = {"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:00:00", "step_s": 60}
    return req


def sweep_request(width: int, height: int, *, mask_method: str, antialias: bool, images: bool) -> dict:
    req = _base_request()
    req["camera"] = dict(copy.deepcopy(SWEEP_CAMERA), width_px=width, height_px=height)
    req["scene"] = {"ground": {"color": list(GROUND_COLOR)}, "objects": copy.deepcopy(SWEEP_OBJECTS)}
    req["output"] = {"mask_method": mask_method, "antialias": antialias, "images": images}
    return req


def grid_objects(n: int, extent_m: float = 20.0, size_m: float = 0.3, height_m: float = 1.0) -> list[dict]:
    """n small objects on a square grid over ``extent_m``: boxes and cylinders in turn."""
    k = math.ceil(math.sqrt(n))
    step = extent_m / k
    out = []
    for idx in range(n):
        i, j = divmod(idx, k)
        x = (j + 0.5) * step - extent_m / 2
        y = (i + 0.5) * step - extent_m / 2
        if idx % 2 == 0:
            out.append({"type": "box", "center_m": [x, y, height_m / 2], "size_m": [size_m, size_m, height_m],
                        "yaw_deg": float((idx * 37) % 90), "color": [0.7, 0.5, 0.4]})
        else:
            out.append({"type": "cylinder", "base_m": [x, y, 0.0], "radius_m": size_m / 2, "height_m": height_m,
                        "color": [0.4, 0.6, 0.7]})
    return out


GRID_CAMERA = {"position_m": [0.0, -22.0, 14.0], "look_at_m": [0.0, 0.0, 0.0], "hfov_deg": 64}


def grid_request(n: int, width: int, height: int, *, mask_method: str, images: bool) -> dict:
    req = _base_request()
    req["camera"] = dict(copy.deepcopy(GRID_CAMERA), width_px=width, height_px=height)
    req["scene"] = {"ground": {"color": list(GROUND_COLOR)}, "objects": grid_objects(n)}
    req["output"] = {"mask_method": mask_method, "images": images}
    return req
