"""Camera pose from 2D–3D points (``shadowgt.pose``, ``POST /v1/camera-poses``).

The reference is OpenCV's own ``projectPoints`` (image points of a known pose,
shifted by +0.5 into the contract's pixel convention), and in the closed loop
POV-Ray itself: small spheres rendered at the world points with the solved
camera must land where they were clicked.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from shadowgt.camera import camera_frame, rotation_forward_right_up
from shadowgt.request import Camera, JobRequest
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.plan import FramePlan
from shadowgt.pose import PoseError, rotation_deg_from_matrix, solve_pose
from shadowgt.store import FileKind, FrameStore
from tests.conftest import make_request

FX, FY, CX, CY = 520.0, 540.0, 330.0, 236.0
W, H = 640, 480


def true_pose(yaw, pitch, roll):
    f, r, u = rotation_forward_right_up(yaw, pitch, roll)
    return np.array([r, -u, f])


def scene_points(rng, rot, centre, n, depth=(6.0, 40.0), planar=False):
    """n world points the camera sees: inside the frame, at depths ``depth`` (metres)."""
    x = rng.uniform(-0.9, 0.9, n) * (W / 2) / FX
    y = rng.uniform(-0.9, 0.9, n) * (H / 2) / FY
    z = rng.uniform(*depth, n)
    cam = np.c_[x * z, y * z, z]
    world = centre + cam @ rot
    if planar:
        # Push the points along their rays to the ground plane z = 0 (all must stay in front).
        d = world - centre
        world = centre + d * (-centre[2] / d[:, 2])[:, None]
    return world


def opencv_pixels(world, rot, centre, dist=None):
    k = np.array([[FX, 0, CX - 0.5], [0, FY, CY - 0.5], [0, 0, 1.0]])
    rvec, _ = cv2.Rodrigues(rot)
    px, _ = cv2.projectPoints(world, rvec, -rot @ centre, k, None if dist is None else np.array(dist))
    return px.reshape(-1, 2) + 0.5  # OpenCV's pixel centres are at integers


def rotation_error_deg(a, b):
    """The angle of the rotation between a and b: ||a − b||_F = 2√2 sin(θ/2) (acos of the trace loses 1e-8 rad)."""
    return math.degrees(2 * math.asin(min(1.0, np.linalg.norm(a - b) / (2 * math.sqrt(2)))))


VIEWS = [
    # (yaw, pitch, roll), position
    ((35.0, -20.0, 4.0), [3.0, -40.0, 12.0]),
    ((0.0, -90.0, 0.0), [10.0, 5.0, 60.0]),          # straight down
    ((250.0, -0.5, -2.0), [-100.0, 300.0, 1.6]),     # near the horizon
    ((-130.0, -89.7, 12.0), [1000.0, -2000.0, 30.0]),  # almost straight down, far from the origin
    ((10.0, 15.0, 0.0), [0.0, 0.0, 2.0]),            # looking up
]


@pytest.mark.parametrize("angles,position", VIEWS)
def test_exact_points_recover_the_pose(angles, position):
    rng = np.random.default_rng(abs(hash(angles)) % 2**32)
    rot, centre = true_pose(*angles), np.array(position)
    for n in (6, 12):  # below and above the RANSAC threshold
        world = scene_points(rng, rot, centre, n)
        sol = solve_pose((FX, FY, CX, CY), opencv_pixels(world, rot, centre), world)
        assert np.abs(sol.position_m - centre).max() < 1e-6
        assert rotation_error_deg(sol.rotation_matrix, rot) < 1e-6
        assert sol.reprojection_error_px < 1e-6
        assert sol.inlier.all() and sol.ransac == (n >= 8)
        # rotation_deg is the same orientation in the camera model's convention.
        frame = camera_frame(Camera(position_m=position, rotation_deg=sol.rotation_deg, width_px=W, height_px=H,
                                    intrinsics={"fx_px": FX, "fy_px": FY, "cx_px": CX, "cy_px": CY}))
        assert rotation_error_deg(np.array([frame.right, -frame.up, frame.forward]), rot) < 1e-6
        if abs(angles[1]) < 89:
            yaw, pitch, roll = sol.rotation_deg["yaw"], sol.rotation_deg["pitch"], sol.rotation_deg["roll"]
            assert abs((yaw - angles[0] + 180) % 360 - 180) < 1e-6
            assert abs(pitch - angles[1]) < 1e-6 and abs(roll - angles[2]) < 1e-6


def test_planar_points_and_a_lens():
    rng = np.random.default_rng(3)
    rot, centre = true_pose(20.0, -35.0, 3.0), np.array([2.0, -15.0, 8.0])
    dist = [-0.2, 0.05, 0.001, -0.001, 0.0]
    world = scene_points(rng, rot, centre, 10, planar=True)
    sol = solve_pose((FX, FY, CX, CY), opencv_pixels(world, rot, centre, dist), world, distortion=dist)
    assert np.abs(sol.position_m - centre).max() < 1e-6
    assert rotation_error_deg(sol.rotation_matrix, rot) < 1e-6


def test_noise_gives_a_reported_and_bounded_position_error():
    rng = np.random.default_rng(7)
    rot, centre = true_pose(60.0, -25.0, 0.0), np.array([5.0, -30.0, 10.0])
    errors, sigmas = [], []
    for _ in range(40):
        world = scene_points(rng, rot, centre, 12, depth=(8.0, 30.0))
        px = opencv_pixels(world, rot, centre) + rng.normal(0.0, 0.5, (12, 2))
        sol = solve_pose((FX, FY, CX, CY), px, world)
        assert sol.inlier.all()  # 0.5 px noise is no outlier
        assert 0.3 < sol.reprojection_error_px < 1.0  # E[r²] = 2σ² per point
        errors.append(sol.position_m - centre)
        sigmas.append(sol.position_sigma_m)
    errors, sigmas = np.array(errors), np.array(sigmas)
    # Bounded: a few centimetres at 8–30 m with 0.5 px noise...
    assert np.linalg.norm(errors, axis=1).max() < 0.5
    # ...and reported: the standard errors describe the actual errors (normalised spread ~ 1).
    z = errors / sigmas
    assert 0.5 < np.sqrt((z ** 2).mean()) < 2.0


def test_ransac_reports_outliers():
    rng = np.random.default_rng(11)
    rot, centre = true_pose(-45.0, -30.0, 0.0), np.array([0.0, -20.0, 9.0])
    world = scene_points(rng, rot, centre, 14)
    px = opencv_pixels(world, rot, centre)
    px[3] += [40.0, -25.0]   # a misclick
    px[9] += [-60.0, 10.0]   # a mistyped point
    sol = solve_pose((FX, FY, CX, CY), px, world)
    assert list(np.flatnonzero(~sol.inlier)) == [3, 9]
    assert np.abs(sol.position_m - centre).max() < 1e-6
    assert sol.residual_px[3] > 30 and sol.residual_px[9] > 30


@pytest.mark.parametrize("case", ["three", "collinear", "behind", "same_world"])
def test_degenerate_points_are_refused(case):
    rot, centre = true_pose(0.0, -30.0, 0.0), np.array([0.0, -10.0, 5.0])
    rng = np.random.default_rng(5)
    world = scene_points(rng, rot, centre, 6)
    px = opencv_pixels(world, rot, centre)
    if case == "three":
        world, px = world[:3], px[:3]
    elif case == "collinear":
        world = np.array([[0, 0, 0], [1, 1, 0], [2, 2, 0], [3, 3, 0], [5, 5, 0.0]])
        px = px[:5]
    elif case == "behind":
        # The points mirrored through the camera centre project to the same pixels, behind it.
        world = 2 * centre - world
    elif case == "same_world":
        world[4] = world[1]
    with pytest.raises(PoseError) as e:
        solve_pose((FX, FY, CX, CY), px, world)
    assert e.value.loc[0] == "points"


def test_rotation_deg_inverts_the_camera_model():
    for yaw, pitch, roll in [(0, 0, 0), (359, -89.99, 0), (-170, 60, 170), (90, -90, 0), (12, 90, 0)]:
        rot = true_pose(yaw, pitch, roll)
        back = rotation_deg_from_matrix(rot)
        assert rotation_error_deg(true_pose(back["yaw"], back["pitch"], back["roll"]), rot) < 1e-9


# --- the API ------------------------------------------------------------------------------

@pytest.fixture()
def client(redis_server, tmp_path):
    from service.app import create_app
    from shadowgt.settings import Settings

    return TestClient(create_app(Settings(REDIS_URL=redis_server.url, SHADOWGT_DATA_DIR=tmp_path / "data")))


def body_for(world, px, **extra):
    return {"intrinsics": {"fx_px": FX, "fy_px": FY, "cx_px": CX, "cy_px": CY}, "width_px": W, "height_px": H,
            "points": [{"image_px": list(map(float, p)), "world_m": list(map(float, w))} for p, w in zip(px, world)],
            **extra}


def test_api_answer_pastes_into_a_job(client):
    rng = np.random.default_rng(2)
    rot, centre = true_pose(200.0, -15.0, 2.0), np.array([4.0, 12.0, 3.0])
    world = scene_points(rng, rot, centre, 9)
    px = opencv_pixels(world, rot, centre)
    px[0] += [30, 30]
    r = client.post("/v1/camera-poses", json=body_for(world, px))
    assert r.status_code == 200, r.text
    a = r.json()
    assert np.abs(np.array(a["position_m"]) - centre).max() < 1e-6
    assert a["outliers"] == [0] and [p["inlier"] for p in a["points"]] == [False] + [True] * 8
    assert a["reprojection_error_px"] < 1e-6
    job = make_request()
    job["camera"] = a["camera"]
    JobRequest.model_validate(job)  # the camera block is a valid job camera as it is


@pytest.mark.parametrize("points,loc", [
    ([], ["body", "points"]),
    ([{"image_px": [1, 2], "world_m": [0, 0, 0]}] * 3, ["body", "points"]),
    ([{"image_px": [float(i), float(i)], "world_m": [float(i), 0, 0]} for i in range(5)], ["body", "points"]),
    ([{"image_px": [1e7, 2], "world_m": [0, 0, 0]}], ["body", "points", 0]),
    ([{"image_px": [1, 2, 3], "world_m": [0, 0, 0]}], ["body", "points", 0, "image_px"]),
    ([{"image_px": [1, 2], "world_m": [0, 0]}], ["body", "points", 0, "world_m"]),
    ([{"image_px": [1, 2], "world_m": [0, 0, 1e12]}], ["body", "points", 0]),
])
def test_api_bad_points_are_422_naming_points(client, points, loc):
    body = body_for([], [])
    body["points"] = points
    r = client.post("/v1/camera-poses", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"][: len(loc)] == loc, r.json()


def test_api_too_many_points(client):
    from shadowgt.settings import POSE_MAX_POINTS

    body = body_for([], [])
    body["points"] = [{"image_px": [float(i % 640), float(i // 640)], "world_m": [float(i), float(i % 7), 0.0]}
                      for i in range(POSE_MAX_POINTS + 1)]
    r = client.post("/v1/camera-poses", json=body)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "points"]


# --- the loop closed through POV-Ray -----------------------------------------------------

def sphere_centroids(image_rgb: np.ndarray) -> list[np.ndarray]:
    """Centroids (contract pixels, centres at +0.5) of the red blobs in a render."""
    from skimage.measure import label, regionprops

    rgb = image_rgb.astype(int)
    red = (rgb[..., 0] > 40) & (rgb[..., 0] > 2 * np.maximum(rgb[..., 1], rgb[..., 2]))
    return [np.array([p.centroid[1] + 0.5, p.centroid[0] + 0.5]) for p in regionprops(label(red))]


def test_solved_camera_renders_spheres_at_the_clicked_pixels(client, tmp_path):
    from PIL import Image

    w, h = 160, 120
    fx, fy, cx, cy = 150.0, 155.0, 82.0, 58.5
    rot, centre = true_pose(30.0, -35.0, 5.0), np.array([-3.0, -6.0, 5.0])
    # Seven points spread over the view, 6–10 m away, each in its own part of the frame.
    grid = [(-0.7, -0.6), (0.0, -0.65), (0.7, -0.55), (-0.65, 0.1), (0.65, 0.05), (-0.3, 0.6), (0.45, 0.6)]
    depths = [6.0, 8.0, 7.0, 9.0, 6.5, 10.0, 7.5]
    cam_pts = np.array([[gx * (w / 2) / fx * d, gy * (h / 2) / fy * d, d] for (gx, gy), d in zip(grid, depths)])
    world = centre + cam_pts @ rot
    k = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1.0]])
    rvec, _ = cv2.Rodrigues(rot)
    clicked = cv2.projectPoints(world, rvec, -rot @ centre, k, None)[0].reshape(-1, 2) + 0.5
    body = {"intrinsics": {"fx_px": fx, "fy_px": fy, "cx_px": cx, "cy_px": cy}, "width_px": w, "height_px": h,
            "points": [{"image_px": p.tolist(), "world_m": q.tolist()} for p, q in zip(clicked, world)]}
    r = client.post("/v1/camera-poses", json=body)
    assert r.status_code == 200, r.text
    camera = r.json()["camera"]
    # Small red spheres at the world points, a black ground far below them: nothing else is red.
    spheres = [{"type": "sphere", "center_m": q.tolist(), "radius_m": 0.035 * depths[i], "color": [1, 0, 0]}
               for i, q in enumerate(world)]
    req = make_request(scene={"ground": {"color": [0, 0, 0], "z_m": float(world[:, 2].min()) - 5},
                                             "objects": spheres},
                       output={"mask_method": "exact", "images": True})
    req["camera"] = camera
    store = FrameStore(tmp_path / "loop")
    [res] = FrameRenderer(JobRequest.model_validate(req), FramePlan.for_known_suns([(180.0, 60.0)]), store).render([0])
    assert res.status is FrameStatus.done, res.error
    with Image.open(store.frame_path(FileKind.image, 0)) as im:
        found = sphere_centroids(np.asarray(im.convert("RGB")))
    assert len(found) == len(world)
    for p in clicked:
        nearest = min(found, key=lambda c: np.linalg.norm(c - p))
        assert np.linalg.norm(nearest - p) < 0.5, (p, nearest)
