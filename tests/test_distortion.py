"""Calibrated cameras: intrinsics (fx ≠ fy, principal point anywhere), orientation by
rotation, OpenCV lens distortion, and distorted masks against a distorted analytic reference.

The references here are built independently of ``shadowgt.camera`` and
``shadowgt.distortion``: the pinhole from its textbook definition in numpy, the
inverse distortion with OpenCV's own ``cv2.undistortPointsIter``, and the
shadow by ``tests/analytic.py``'s ray casting on those rays.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from PIL import Image
from pydantic import ValidationError

from shadowgt.request import JobRequest, format_validation_errors
from tests import analytic
from tests.analytic import boundary_band, iou
from tests.conftest import make_request, render_known_suns
from shadowgt.camera import camera_frame
from shadowgt.pipeline import CANVAS_SUPERSAMPLE
from shadowgt.distortion import build_warp, distort_normalized, radial_fold, undistort_normalized
from shadowgt.scene import prepare_scene

CYLINDER = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0, "color": [0.9, 0.8, 0.2]}
BOX = {"type": "box", "center_m": [0.9, 0.6, 0.25], "size_m": [0.5, 0.3, 0.5], "yaw_deg": 30.0, "color": [0.3, 0.4, 0.8]}
SUNS = [(280.0, 20.0), (135.0, 45.0), (20.0, 70.0)]

# Non-square pixels and a principal point well off the centre.
INTRINSICS = {"fx_px": 150.0, "fy_px": 165.0, "cx_px": 91.0, "cy_px": 52.5}
POSE = {"position_m": [2.0, -3.0, 2.6], "look_at_m": [0.2, 0.1, 0.2]}
BARREL = {"k1": -0.3, "k2": 0.1, "p1": 0.002, "p2": -0.001, "k3": 0.0}
PINCUSHION = {"k1": 0.25, "k2": 0.0, "p1": 0.0, "p2": 0.0, "k3": 0.0}


def calibrated_camera(distortion=None, **extra) -> dict:
    cam = {**POSE, "intrinsics": dict(INTRINSICS), "width_px": 160, "height_px": 120, **extra}
    if distortion is not None:
        cam["distortion"] = dict(distortion)
    return cam


def calibrated_request(camera: dict, **output) -> dict:
    req = make_request(scene={"ground": {"color": [0.6, 0.6, 0.6]}, "objects": [CYLINDER, BOX]},
                       output={"mask_method": "exact", "images": True, **output})
    req["camera"] = camera
    return req


# --- independent references ---------------------------------------------------


def textbook_basis(position, look_at, up=(0.0, 0.0, 1.0)):
    """forward, right, up of a look-at camera (right = forward × up)."""
    f = np.subtract(look_at, position).astype(float)
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    return f, r, np.cross(r, f)


def normalised_to_rays(camera: dict, x: np.ndarray, y: np.ndarray):
    """Unit rays through normalised image coordinates (x right, y down)."""
    f, r, u = textbook_basis(camera["position_m"], camera["look_at_m"])
    d = f + x[..., None] * r - y[..., None] * u
    return np.asarray(camera["position_m"], float), d / np.linalg.norm(d, axis=-1, keepdims=True)


def opencv_matrix(intr: dict) -> np.ndarray:
    """OpenCV's K: its pixel centres are at integers, the contract's at i + 0.5."""
    return np.array([[intr["fx_px"], 0, intr["cx_px"] - 0.5], [0, intr["fy_px"], intr["cy_px"] - 0.5], [0, 0, 1.0]])


def pinhole_pixel_rays(camera: dict):
    k = camera["intrinsics"]
    u = np.arange(camera["width_px"]) + 0.5
    v = np.arange(camera["height_px"]) + 0.5
    x = np.broadcast_to(((u - k["cx_px"]) / k["fx_px"])[None, :], (len(v), len(u)))
    y = np.broadcast_to(((v - k["cy_px"]) / k["fy_px"])[:, None], (len(v), len(u)))
    return normalised_to_rays(camera, x, y)


def distorted_pixel_rays(camera: dict, snap: int | None = None):
    """Rays through the undistorted positions of the distorted pixel centres (OpenCV's inverse).

    With ``snap = s``, each position is first moved to the nearest centre of a
    pinhole grid sampled ``s`` times a pixel, ``(m + ½)/s``: where a
    nearest-neighbour resampling of an ``s``-times supersampled undistorted
    render takes its sample (any whole-pixel padding leaves that grid unchanged).
    """
    w, h = camera["width_px"], camera["height_px"]
    jj, ii = np.mgrid[0:h, 0:w]
    pts = np.stack([ii, jj], -1).reshape(-1, 1, 2).astype(np.float64)  # OpenCV pixel centres
    d = camera["distortion"]
    coeffs = np.array([d["k1"], d["k2"], d["p1"], d["p2"], d["k3"]])
    und = opencv_undistort(pts, opencv_matrix(camera["intrinsics"]), coeffs).reshape(h, w, 2)
    x, y = und[..., 0], und[..., 1]
    if snap:
        k = camera["intrinsics"]
        u = k["fx_px"] * x + k["cx_px"]
        v = k["fy_px"] * y + k["cy_px"]
        u = (np.floor(u * snap) + 0.5) / snap
        v = (np.floor(v * snap) + 0.5) / snap
        x, y = (u - k["cx_px"]) / k["fx_px"], (v - k["cy_px"]) / k["fy_px"]
    return normalised_to_rays(camera, x, y)


def opencv_undistort(pts: np.ndarray, k: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    """OpenCV's iterative inverse, run to convergence (OpenCV 4: undistortPointsIter; 5: undistortPoints)."""
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(pts, k, coeffs, None, None, crit)
    return cv2.undistortPoints(pts, k, coeffs, R=None, P=None, criteria=crit)


def reference_on_rays(camera: dict, objects, sun, rays):
    """tests/analytic.py's cast shadow and silhouette, cast along the given rays."""
    return analytic.reference_masks(camera, objects, *sun, rays=rays)


def assert_mask_matches(mask, ref, sil, *, min_iou=0.97, what=""):
    wrong = (mask != ref) & ~boundary_band(ref, sil)
    assert not wrong.any(), f"{what}: {int(wrong.sum())} wrong pixels off the boundary, e.g. {np.argwhere(wrong)[:5].tolist()}"
    assert ref.sum() > 40, what
    score = iou(mask, ref)
    assert score >= min_iou, f"{what}: IoU {score:.4f}"


def object_pixels(image_png) -> np.ndarray:
    """Pixels of the yellow cylinder or the blue box in an sRGB image (the ground is grey)."""
    img = np.asarray(Image.open(image_png).convert("RGB"), dtype=int)
    return np.abs(img[..., 0] - img[..., 2]) > 25


# --- the camera model, no rendering ------------------------------------------


def test_intrinsics_equal_to_the_hfov_camera_give_the_same_camera():
    hfov = {**POSE, "hfov_deg": 50.0, "width_px": 160, "height_px": 120}
    f = 80.0 / math.tan(math.radians(25.0))
    intr = {**POSE, "intrinsics": {"fx_px": f, "fy_px": f, "cx_px": 80.0, "cy_px": 60.0}, "width_px": 160, "height_px": 120}
    a = camera_frame(JobRequest.model_validate(make_request(camera=hfov)).camera)
    req = make_request()
    req["camera"] = intr
    b = camera_frame(JobRequest.model_validate(req).camera)
    np.testing.assert_allclose(a.pixel_rays(), b.pixel_rays(), atol=1e-12)
    for va, vb in zip(a.povray_vectors(), b.povray_vectors()):
        np.testing.assert_allclose(va, vb, atol=1e-12)


def test_projection_and_rays_follow_the_numpy_pinhole():
    req = make_request()
    req["camera"] = calibrated_camera()
    cam = camera_frame(JobRequest.model_validate(req).camera)
    # Textbook: x_cam = R (X − C), u = fx x/z + cx, v = fy y/z + cy with OpenCV's axes (x right, y down, z forward).
    f, r, u = textbook_basis(POSE["position_m"], POSE["look_at_m"])
    R = np.stack([r, -u, f])
    rng = np.random.default_rng(3)
    pts = rng.uniform([-2, -1, 0], [2, 3, 2], size=(200, 3))
    xc = (pts - POSE["position_m"]) @ R.T
    k = INTRINSICS
    u_ref = k["fx_px"] * xc[:, 0] / xc[:, 2] + k["cx_px"]
    v_ref = k["fy_px"] * xc[:, 1] / xc[:, 2] + k["cy_px"]
    col, row, depth = cam.project(pts)
    np.testing.assert_allclose(col, u_ref, atol=1e-9)
    np.testing.assert_allclose(row, v_ref, atol=1e-9)
    np.testing.assert_allclose(depth, xc[:, 2], atol=1e-12)
    # OpenCV agrees (its pixel centres at integers).
    rvec, _ = cv2.Rodrigues(R)
    tvec = -R @ np.asarray(POSE["position_m"], float)
    proj, _ = cv2.projectPoints(pts, rvec, tvec, opencv_matrix(k), np.zeros(5))
    np.testing.assert_allclose(proj.reshape(-1, 2), np.stack([col - 0.5, row - 0.5], -1), atol=1e-7)
    # The ray through each pixel centre projects back onto that centre.
    rays = cam.pixel_rays()
    col, row, _ = cam.project(cam.position + rays * 3.0)
    np.testing.assert_allclose(col, np.broadcast_to(np.arange(160) + 0.5, (120, 160)), atol=1e-9)
    np.testing.assert_allclose(row, np.broadcast_to((np.arange(120) + 0.5)[:, None], (120, 160)), atol=1e-9)


def test_povray_vectors_shoot_the_pixel_rays():
    """POV-Ray's ray for screen fractions (s, t) is direction + s·right + t·up: the pixel centre rays."""
    req = make_request()
    req["camera"] = calibrated_camera()
    cam = camera_frame(JobRequest.model_validate(req).camera)
    d, r, u = cam.povray_vectors()
    s = (np.arange(160) + 0.5) / 160 - 0.5
    t = 0.5 - (np.arange(120) + 0.5) / 120
    pov = d + s[None, :, None] * r + t[:, None, None] * u
    np.testing.assert_allclose(pov, cam.pixel_rays(), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r), 160 / INTRINSICS["fx_px"])
    np.testing.assert_allclose(np.linalg.norm(u), 120 / INTRINSICS["fy_px"])
    # The scene text carries exactly these vectors (in POV-Ray's <e, u, n> axes, normalised scene).
    scene = prepare_scene(JobRequest.model_validate(req))
    slots = scene.camera_slots
    np.testing.assert_allclose([slots["right_x"], slots["right_z"], slots["right_y"]], r, atol=1e-12)
    np.testing.assert_allclose([slots["dir_x"], slots["dir_z"], slots["dir_y"]], d, atol=1e-12)


@pytest.mark.parametrize("yaw, pitch, roll", [(0, 0, 0), (90, -30, 0), (215, -60, 0), (30, -89.9, 0), (300, 10, 0)])
def test_rotation_deg_is_the_look_at_camera(yaw, pitch, roll):
    pos = [1.0, -2.0, 3.0]
    a, e = math.radians(yaw), math.radians(pitch)
    target = np.add(pos, [math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])
    look = make_request(camera={"position_m": pos, "look_at_m": target.tolist()})
    rot = make_request()
    rot["camera"] = {"position_m": pos, "rotation_deg": {"yaw": yaw, "pitch": pitch, "roll": roll}, "hfov_deg": 50,
                     "width_px": 128, "height_px": 96}
    fa = camera_frame(JobRequest.model_validate(look).camera)
    fb = camera_frame(JobRequest.model_validate(rot).camera)
    for v in ("forward", "right", "up"):
        np.testing.assert_allclose(getattr(fa, v), getattr(fb, v), atol=1e-9)


def test_roll_turns_the_camera_clockwise_and_rotation_matrix_is_opencv_r():
    req = make_request()
    req["camera"] = {"position_m": [0, -5, 1], "rotation_deg": {"yaw": 0, "pitch": 0, "roll": 90}, "hfov_deg": 50,
                     "width_px": 64, "height_px": 64}
    cam = camera_frame(JobRequest.model_validate(req).camera)
    # Looking north, rolled 90° clockwise: the image top points east, its right edge down.
    np.testing.assert_allclose(cam.up, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cam.right, [0, 0, -1], atol=1e-12)
    # OpenCV's R, rows right, down, forward: the same camera.
    R = np.stack([cam.right, -cam.up, cam.forward])
    req["camera"] = {"position_m": [0, -5, 1], "rotation_matrix": R.tolist(), "hfov_deg": 50, "width_px": 64, "height_px": 64}
    cam2 = camera_frame(JobRequest.model_validate(req).camera)
    for v in ("forward", "right", "up"):
        np.testing.assert_allclose(getattr(cam2, v), getattr(cam, v), atol=1e-12)


def _errors(camera=None, output=None) -> list[str]:
    req = make_request(output=output or {})
    if camera is not None:
        req["camera"] = camera
    with pytest.raises(ValidationError) as info:
        JobRequest.model_validate(req)
    return format_validation_errors(info.value)


@pytest.mark.parametrize(
    "camera, words",
    [
        ({**calibrated_camera(), "hfov_deg": 50}, ["intrinsics", "hfov_deg", "not both"]),
        ({**calibrated_camera(), "sensor_width_mm": 36, "focal_length_mm": 20}, ["intrinsics", "not both"]),
        ({**calibrated_camera(), "intrinsics": {**INTRINSICS, "fx_px": 0}}, ["camera.intrinsics.fx_px", "greater than 0"]),
        ({**calibrated_camera(), "intrinsics": {**INTRINSICS, "fy_px": -3}}, ["camera.intrinsics.fy_px", "greater than 0"]),
        ({**calibrated_camera(), "intrinsics": {"fx_px": 100, "fy_px": 100, "cx_px": 50}}, ["camera.intrinsics.cy_px", "required"]),
        ({**calibrated_camera(), "intrinsics": {**INTRINSICS, "skew": 0}}, ["camera.intrinsics.skew", "not permitted"]),
        ({**calibrated_camera(), "distortion": {"k4": 0.1}}, ["camera.distortion.k4", "not permitted"]),
        ({**calibrated_camera(), "distortion": {"k1": float("nan")}}, ["camera.distortion.k1"]),
        ({**calibrated_camera(), "rotation_deg": {"yaw": 0, "pitch": 0}}, ["look_at_m", "rotation_deg", "exactly one"]),
        ({k: v for k, v in calibrated_camera().items() if k != "look_at_m"}, ["look_at_m", "rotation_deg", "rotation_matrix"]),
        ({**{k: v for k, v in calibrated_camera().items() if k != "look_at_m"}, "rotation_deg": {"yaw": 0, "pitch": -91}},
         ["camera.rotation_deg.pitch", "greater than or equal to -90"]),
        ({**{k: v for k, v in calibrated_camera().items() if k != "look_at_m"}, "rotation_deg": {"yaw": 0, "pitch": 0},
          "up_m": [0, 0, 1]}, ["up_m", "look_at_m"]),
        ({**{k: v for k, v in calibrated_camera().items() if k != "look_at_m"},
          "rotation_matrix": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, ["camera.rotation_matrix", "reflection"]),
        ({**{k: v for k, v in calibrated_camera().items() if k != "look_at_m"},
          "rotation_matrix": [[1, 0, 0], [0, 2, 0], [0, 0, 1]]}, ["camera.rotation_matrix", "orthonormal"]),
    ],
)
def test_calibrated_camera_validation_names_the_field(camera, words):
    lines = _errors(camera)
    assert any(all(w in line for w in words) for line in lines), lines


def test_output_options_validation():
    assert any("output.distortion" in line for line in _errors(output={"distortion": "remove"}))
    lines = _errors(output={"mask_method": "difference", "attached_shadow_mask": True})
    assert any(line.startswith("output.attached_shadow_mask") and "exact" in line for line in lines), lines


def test_distortion_apply_limits_the_image_size():
    from shadowgt.request import DISTORTED_MAX_IMAGE_PIXELS

    req = make_request(output={"distortion": "apply"})
    req["camera"] = calibrated_camera(BARREL, width_px=4096, height_px=3072)
    with pytest.raises(ValidationError) as info:
        JobRequest.model_validate(req)
    assert any(line.startswith("output.distortion") and str(DISTORTED_MAX_IMAGE_PIXELS) in line
               for line in format_validation_errors(info.value))
    req["camera"].update(width_px=2048, height_px=1536)
    JobRequest.model_validate(req)
    req["output"]["distortion"] = "none"
    req["camera"].update(width_px=4096, height_px=3072)
    JobRequest.model_validate(req)


def test_principal_point_anywhere_is_accepted():
    for cx, cy in ((-40.0, 10.0), (400.0, -300.0), (0.0, 0.0)):
        req = make_request()
        req["camera"] = calibrated_camera(intrinsics={**INTRINSICS, "cx_px": cx, "cy_px": cy})
        JobRequest.model_validate(req)


def test_distortion_model_and_its_inverse_agree_with_opencv():
    coeffs = [BARREL[k] for k in ("k1", "k2", "p1", "p2", "k3")]
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-0.7, 0.7, 2000), rng.uniform(-0.55, 0.55, 2000)
    xd, yd = distort_normalized(x, y, coeffs)
    proj, _ = cv2.projectPoints(np.stack([x, y, np.ones_like(x)], -1), np.zeros(3), np.zeros(3), np.eye(3), np.array(coeffs))
    np.testing.assert_allclose(np.stack([xd, yd], -1), proj.reshape(-1, 2), atol=1e-12)
    xu, yu, ok = undistort_normalized(xd, yd, coeffs)
    assert ok.all()
    np.testing.assert_allclose(xu, x, atol=1e-10)
    np.testing.assert_allclose(yu, y, atol=1e-10)
    cvu = opencv_undistort(np.stack([xd, yd], -1).reshape(-1, 1, 2), np.eye(3), np.array(coeffs))
    np.testing.assert_allclose(np.stack([xu, yu], -1), cvu.reshape(-1, 2), atol=1e-9)


def test_a_folding_model_marks_what_has_no_preimage():
    coeffs = [-0.5, 0.0, 0.0, 0.0, 0.0]  # ρ(r) = r − 0.5 r³ peaks at r = √(2/3)
    fold = radial_fold(coeffs)
    assert fold == pytest.approx(math.sqrt(2 / 3), abs=1e-3)
    peak = fold - 0.5 * fold**3
    xu, yu, ok = undistort_normalized(np.array([0.3, peak * 0.99, peak * 1.01, 2.0]), np.zeros(4), coeffs)
    assert ok.tolist() == [True, True, False, False]
    assert np.all(np.hypot(xu[ok], yu[ok]) <= fold + 1e-9)


def test_warp_canvas_is_padded_for_barrel_and_not_for_pincushion():
    req = make_request()
    req["camera"] = calibrated_camera(BARREL)
    barrel = JobRequest.model_validate(req).camera
    warp = build_warp(camera_frame(barrel), barrel.distortion)
    canvas = warp.render_camera
    assert canvas.width_px > 160 and canvas.height_px > 120 and warp.valid.all()
    # The canvas is the same pinhole: the same rays, shifted indices.
    cam = camera_frame(barrel)
    np.testing.assert_allclose(canvas.rays_at(np.array([10.0 + canvas.cx - cam.cx]), np.array([7.0 + canvas.cy - cam.cy])),
                               cam.rays_at(np.array([10.0]), np.array([7.0])), atol=1e-12)
    req["camera"] = calibrated_camera(PINCUSHION)
    pin = JobRequest.model_validate(req).camera
    warp = build_warp(camera_frame(pin), pin.distortion)
    assert (warp.render_camera.width_px, warp.render_camera.height_px) == (160, 120) and warp.valid.all()


def test_shadow_region_holds_every_shadow_pixel_of_calibrated_cameras():
    """shadowgt/region.py bounds the traced pixels with CameraFrame.project: right for fx ≠ fy and any principal point."""
    from shadowgt.region import cast_shadow_region
    from shadowgt.scene import object_bounds

    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(40):
        intr = {"fx_px": float(rng.uniform(60, 200)), "fy_px": float(rng.uniform(60, 200)),
                "cx_px": float(rng.uniform(-20, 116)), "cy_px": float(rng.uniform(-20, 92))}
        cam = {"position_m": [float(rng.uniform(-4, 4)), float(rng.uniform(-6, -2)), float(rng.uniform(0.5, 5))],
               "look_at_m": [float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), 0.0],
               "intrinsics": intr, "width_px": 96, "height_px": 72}
        objs = [CYLINDER, BOX]
        az, el = float(rng.uniform(0, 360)), float(rng.uniform(1, 89))
        req = make_request(scene={"objects": objs})
        req["camera"] = cam
        jr = JobRequest.model_validate(req)
        region = cast_shadow_region(camera_frame(jr.camera), [object_bounds(o) for o in jr.scene.objects],
                                    analytic.sun_vector(az, el), 0.0)
        ref, _ = reference_on_rays(cam, objs, (az, el), pinhole_pixel_rays(cam))
        if region is None:
            assert not ref.any()
            continue
        assert not (ref & ~region.mask(72, 96)).any(), (cam, az, el, region)
        checked += int(ref.any())
    assert checked > 10


# --- rendered with POV-Ray ------------------------------------------------------


def test_non_square_pixels_and_off_centre_principal_point_render_the_numpy_pinhole(tmp_path):
    cam = calibrated_camera()
    req = calibrated_request(cam)
    masks = render_known_suns(req, SUNS, tmp_path)
    rays = pinhole_pixel_rays(cam)
    for k, (sun, mask) in enumerate(zip(SUNS, masks)):
        ref, sil = reference_on_rays(cam, [CYLINDER, BOX], sun, rays)
        assert_mask_matches(mask, ref, sil, what=f"sun {sun}")
        seen = object_pixels(tmp_path / "images" / f"{k:06d}.png")
        assert not ((seen != sil) & ~boundary_band(sil)).any(), f"sun {sun}: the image's objects are misplaced"


@pytest.mark.parametrize("lens", [BARREL, PINCUSHION], ids=["barrel", "pincushion"])
def test_distorted_mask_lines_up_with_the_distorted_reference(tmp_path, lens):
    # Aimed so the objects and shadows sit towards the image edge, where the lens bends most.
    cam = calibrated_camera(lens, look_at_m=[0.8, 1.5, 0.0])
    req = calibrated_request(cam, distortion="apply", attached_shadow_mask=True)
    masks = render_known_suns(req, SUNS, tmp_path)
    rays = distorted_pixel_rays(cam)
    snapped = distorted_pixel_rays(cam, snap=CANVAS_SUPERSAMPLE)
    undistorted = pinhole_pixel_rays(cam)
    lens_matters = 0
    for k, (sun, mask) in enumerate(zip(SUNS, masks)):
        assert mask.shape == (120, 160)
        # Against the shadow along the exact rays of the distorted pixel centres: only edge pixels differ.
        ref, sil = reference_on_rays(cam, [CYLINDER, BOX], sun, rays)
        # Nearest-neighbour sampling moves an edge by up to ¼ px: a small shadow loses more IoU.
        assert_mask_matches(mask, ref, sil, min_iou=0.95 if ref.sum() > 1000 else 0.85, what=f"{lens} sun {sun}")
        # Along the rays of the nearest supersampled canvas samples: the same mask, pixel for pixel.
        ref_s, sil_s = reference_on_rays(cam, [CYLINDER, BOX], sun, snapped)
        assert_mask_matches(mask, ref_s, sil_s, min_iou=0.995, what=f"{lens} sun {sun} (snapped)")
        # The undistorted reference is measurably different: the lens matters at this size.
        und, und_sil = reference_on_rays(cam, [CYLINDER, BOX], sun, undistorted)
        lens_matters += int(((mask != und) & ~boundary_band(und, und_sil)).sum())
        # The image carries the same distortion (bilinear resampling), and every corner has data.
        png = tmp_path / "images" / f"{k:06d}.png"
        seen = object_pixels(png)
        assert not ((seen != sil) & ~boundary_band(sil)).any(), f"sun {sun}: the image's objects are misplaced"
        img = np.asarray(Image.open(png).convert("RGB"))
        assert img[[0, 0, -1, -1], [0, -1, 0, -1]].min() > 40, "distorted corners must not be black"
        attached = np.asarray(Image.open(tmp_path / "attached" / f"{k:06d}.png")) > 127
        assert attached.shape == (120, 160) and attached.sum() > 20 and not (attached & mask).any()
        assert not (attached & ~sil & ~boundary_band(sil)).any()
    # The undistorted shadow fails the same check: the comparison is sharp enough to see the lens.
    assert lens_matters > 40, "the undistorted shadow must differ measurably, or the test proves nothing"


def test_difference_method_is_distorted_the_same_way(tmp_path):
    """The paper's method computes its mask on the supersampled canvas too, then resamples it."""
    cam = calibrated_camera(BARREL, look_at_m=[0.8, 1.5, 0.0])
    req = calibrated_request(cam, distortion="apply", mask_method="difference")
    masks = render_known_suns(req, SUNS[:2], tmp_path)
    rays = distorted_pixel_rays(cam)
    for sun, mask in zip(SUNS[:2], masks):
        ref, sil = reference_on_rays(cam, [CYLINDER, BOX], sun, rays)
        assert_mask_matches(mask, ref, sil, min_iou=0.95 if ref.sum() > 1000 else 0.85, what=f"difference, sun {sun}")


def test_apply_with_zero_distortion_is_the_pinhole(tmp_path):
    cam = calibrated_camera({"k1": 0.0})
    a = render_known_suns(calibrated_request(cam, distortion="apply"), SUNS[:1], tmp_path / "a")[0]
    b = render_known_suns(calibrated_request(cam, distortion="none"), SUNS[:1], tmp_path / "b")[0]
    assert (a == b).all() and a.sum() > 40
