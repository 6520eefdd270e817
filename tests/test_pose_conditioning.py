"""Warnings for a pose the points fix poorly (shadowgt/pose_conditioning.py), and the 422 of points
too close to a line to solve (plain words, never OpenCV's)."""

from __future__ import annotations

import numpy as np
import pytest

from shadowgt.camera import camera_frame
from shadowgt.request import Camera
from shadowgt.pose import PoseError, solve_pose
from shadowgt.pose_conditioning import pose_warnings

CAM = Camera(position_m=[2, -3, 1.6], look_at_m=[0, 0, 0.3], hfov_deg=50, width_px=640, height_px=480)
TRUE = np.array([2, -3, 1.6])


def points_on_a_line(spread_m: float, n: int = 7, noise_px: float = 0.5, seed: int = 1):
    f = camera_frame(CAM)
    rng = np.random.default_rng(seed)
    t = np.linspace(-1, 1, n)
    world = np.stack([t, 0.5 * t, np.zeros_like(t)], 1) + spread_m * rng.standard_normal((n, 3))
    u, v, _ = f.project(world)
    return f, np.stack([u, v], 1) + noise_px * rng.standard_normal((n, 2)), world


def solved_warnings(spread_m):
    f, img, world = points_on_a_line(spread_m)
    sol = solve_pose((f.fx, f.fy, f.cx, f.cy), img, world)
    return sol, pose_warnings(img, world, position_m=sol.position_m, position_sigma_m=sol.position_sigma_m,
                              width_px=640, height_px=480)


def test_points_spread_over_the_ground_and_up_warn_of_nothing():
    f = camera_frame(CAM)
    world = np.array([[0, 0, 0], [0.6, 0.3, 0], [-0.5, 0.4, 0], [0.2, -0.8, 0], [0, 0, 1.0], [0.4, 0.5, 0.6], [-0.3, -0.2, 0.4],
                      [1.0, 1.0, 0], [-1, 1.2, 0.0]])
    u, v, _ = f.project(world)
    img = np.stack([u, v], 1) + np.random.default_rng(2).normal(0, 0.5, (len(world), 2))
    sol = solve_pose((f.fx, f.fy, f.cx, f.cy), img, world)
    assert np.abs(sol.position_m - TRUE).max() < 0.2
    assert pose_warnings(img, world, position_m=sol.position_m, position_sigma_m=sol.position_sigma_m,
                         width_px=640, height_px=480) == []


def test_points_a_millimetre_off_a_line_warn_and_say_where_to_add():
    sol, warnings = solved_warnings(1e-3)
    assert np.linalg.norm(sol.position_m - TRUE) > 0.5  # the pose really is poor
    line = [w for w in warnings if "almost on one line" in w["msg"]]
    assert line and line[0]["loc"] == ["points"]
    msg = line[0]["msg"]
    assert "from point 0 to point 6" in msg and "Add points away from the line, e.g. near (" in msg
    # The point it suggests lies off the line, by a metre or more.
    x, y, z = map(float, msg.split("e.g. near (")[1].split(")")[0].split(","))
    along = np.array([1, 0.5, 0]) / np.linalg.norm([1, 0.5, 0])
    p = np.array([x, y, z])
    assert np.linalg.norm(p - (p @ along) * along) >= 1.0
    assert any(w["loc"] == ["position_m"] and "uncertain" in w["msg"] for w in warnings)


def test_points_1e_5_m_off_a_line_are_a_plain_refusal(stack):
    client, *_ = stack
    f, img, world = points_on_a_line(1e-5)
    with pytest.raises(PoseError) as e:
        solve_pose((f.fx, f.fy, f.cx, f.cy), img, world)
    assert "one line" in e.value.msg
    body = {"intrinsics": {"fx_px": f.fx, "fy_px": f.fy, "cx_px": f.cx, "cy_px": f.cy}, "width_px": 640, "height_px": 480,
            "points": [{"image_px": list(map(float, p)), "world_m": list(map(float, w))} for p, w in zip(img, world)]}
    r = client.post("/v1/camera-poses", json=body)
    assert r.status_code == 422
    [err] = r.json()["detail"]
    assert err["loc"] == ["body", "points"] and "one line" in err["msg"]
    assert not any(w in err["msg"] for w in ("cv2", "OpenCV", "(-215", "Assertion"))
    # A solvable line-ish set answers 200 with its warnings.
    f, img, world = points_on_a_line(1e-3)
    body["points"] = [{"image_px": list(map(float, p)), "world_m": list(map(float, w))} for p, w in zip(img, world)]
    r = client.post("/v1/camera-poses", json=body)
    assert r.status_code == 200 and any("one line" in w["msg"] for w in r.json()["warnings"])


def test_opencv_failing_is_a_plain_pose_error(monkeypatch):
    import cv2

    def boom(*a, **k):
        raise cv2.error("OpenCV(4.9.0) /io/opencv/modules/calib3d/src/solvepnp.cpp:1045: error: (-215:Assertion failed) ...")

    monkeypatch.setattr(cv2, "solvePnP", boom)
    f, img, world = points_on_a_line(0.5)
    with pytest.raises(PoseError) as e:
        solve_pose((f.fx, f.fy, f.cx, f.cy), img[:5], world[:5])
    assert "no pose can be solved" in e.value.msg
    assert not any(w in e.value.msg for w in ("OpenCV(", "(-215", "Assertion", ".cpp"))
