"""Claim: a pose's reprojection error includes the lens (``POST /v1/camera-poses`` with ``distortion``;
``image_px`` are then raw-frame pixels, and residuals are measured there).

The points are made by OpenCV's own ``projectPoints`` with distortion coefficients from a known pose
(shifted by +0.5 into the contract's pixel centres), so the fit is perfect: every residual and the RMS
must be zero to float precision, through the library and the API. Reprojecting without the lens
reports several pixels for the same perfect fit.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from shadowgt.pose import solve_pose

FX, FY, CX, CY = 610.0, 600.0, 322.0, 241.0
W, H = 640, 480
# A strong barrel lens with some decentring: (k1, k2, p1, p2, k3), OpenCV's order.
LENS = {"k1": -0.32, "k2": 0.11, "p1": 0.0012, "p2": -0.0009, "k3": -0.015}
DIST = [LENS[k] for k in ("k1", "k2", "p1", "p2", "k3")]
PERFECT_PX = 1e-6
"""Residuals of exact points: OpenCV's LM stops at 1e-15 in the parameters; what is left is rounding."""


def pose(yaw_deg: float, pitch_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(world → camera rotation, centre): the camera 30 m south-west of the origin, 10 m up."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    forward = np.array([math.sin(y) * math.cos(p), math.cos(y) * math.cos(p), math.sin(p)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.array([right, down, forward]), np.array([-12.0, -28.0, 10.0])


def lens_points(rot: np.ndarray, centre: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(world points (n, 3), raw-frame pixels (n, 2)): points seen all over the frame, out to its corners
    where the lens moves them most, projected by OpenCV with the lens."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.55, 0.55, n)  # normalised undistorted coordinates: up to ~0.9 of the half-frame
    y = rng.uniform(-0.4, 0.4, n)
    z = rng.uniform(8.0, 40.0, n)
    world = centre + np.c_[x * z, y * z, z] @ rot
    k = np.array([[FX, 0.0, CX - 0.5], [0.0, FY, CY - 0.5], [0.0, 0.0, 1.0]])
    rvec, _ = cv2.Rodrigues(rot)
    px, _ = cv2.projectPoints(world, rvec, -rot @ centre, k, np.array(DIST))
    px = px.reshape(-1, 2) + 0.5
    assert (px > 0).all() and (px[:, 0] < W).all() and (px[:, 1] < H).all()
    # The lens matters here: the same points without it land pixels away.
    pinhole, _ = cv2.projectPoints(world, rvec, -rot @ centre, k, None)
    assert np.linalg.norm(pinhole.reshape(-1, 2) + 0.5 - px, axis=1).max() > 20.0
    return world, px


@pytest.mark.parametrize("n", [6, 12], ids=["pnp", "ransac"])
def test_a_perfect_fit_through_a_lens_has_zero_residuals(n):
    rot, centre = pose(35.0, -15.0)
    world, px = lens_points(rot, centre, n, seed=n)
    sol = solve_pose((FX, FY, CX, CY), px, world, distortion=DIST)
    assert sol.inlier.all() and sol.ransac == (n >= 8)
    assert np.abs(sol.position_m - centre).max() < 1e-6
    assert sol.residual_px.max() < PERFECT_PX, f"residuals {sol.residual_px.max():.3g} px for exact points"
    assert sol.reprojection_error_px < PERFECT_PX, f"RMS {sol.reprojection_error_px:.3g} px for exact points"


@pytest.fixture()
def client(redis_server, tmp_path):
    from service.app import create_app
    from shadowgt.settings import Settings

    return TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data")))


def test_the_api_reports_zero_residuals_for_a_perfect_fit_through_a_lens(client):
    rot, centre = pose(-60.0, -20.0)
    world, px = lens_points(rot, centre, 10, seed=5)
    body = {"intrinsics": {"fx_px": FX, "fy_px": FY, "cx_px": CX, "cy_px": CY}, "distortion": LENS,
            "width_px": W, "height_px": H,
            "points": [{"image_px": p.tolist(), "world_m": w.tolist()} for p, w in zip(px, world)]}
    r = client.post("/v1/camera-poses", json=body)
    assert r.status_code == 200, r.text
    a = r.json()
    assert np.abs(np.array(a["position_m"]) - centre).max() < 1e-6
    assert a["outliers"] == [] and all(p["inlier"] for p in a["points"])
    assert max(p["residual_px"] for p in a["points"]) < PERFECT_PX
    assert a["reprojection_error_px"] < PERFECT_PX
    # The camera block carries the lens, so a job rendered with it is distorted like the footage.
    assert a["camera"]["distortion"] == LENS
