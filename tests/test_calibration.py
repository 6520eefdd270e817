"""POST /v1/calibrations: Zhang's calibration recovers the intrinsics (and the lens) of
chessboard views that shadowgt itself rendered with a known camera.

The chessboard is thin dark boxes (0.1 mm high) on a white ground, 10 × 7 squares
of 10 cm (9 × 6 inner corners), seen from ten poses. The camera has non-square
pixels and an off-centre principal point; the second set also carries OpenCV
lens distortion (``output.distortion: "apply"``).
"""

from __future__ import annotations

import io
import math
import time
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from shadowgt.calibrate import DETECT_MAX_SIDE_PX, CalibrationInputError, calibrate_chessboard
from shadowgt.request import JobRequest
from tests.conftest import make_request, render_known_suns
from tests.stack import wait_for

COLS, ROWS, SQUARE_M = 9, 6, 0.1
WIDTH, HEIGHT = 480, 360
TRUE_INTRINSICS = {"fx_px": 450.0, "fy_px": 470.0, "cx_px": 250.0, "cy_px": 185.0}
TRUE_DISTORTION = {"k1": -0.25, "k2": 0.08, "p1": 0.001, "p2": -0.0015, "k3": 0.0}


def board() -> list[dict]:
    half = 1e-4  # half the boxes' height: flat, but above the ground plane
    x0, y0 = -(COLS + 1) * SQUARE_M / 2, -(ROWS + 1) * SQUARE_M / 2
    return [{"type": "box", "center_m": [x0 + (i + 0.5) * SQUARE_M, y0 + (j + 0.5) * SQUARE_M, 0.0],
             "size_m": [SQUARE_M, SQUARE_M, 2 * half], "color": [0.03, 0.03, 0.03]}
            for i in range(COLS + 1) for j in range(ROWS + 1) if (i + j) % 2 == 0]


def pose(k: int) -> dict:
    """View k: around the board, tilted 40° or 52° from straight down, aimed off its centre, rolled a little."""
    az = math.radians(36 * k + 10)
    el = math.radians(90 - (38 if k % 2 else 50))
    pos = [1.75 * math.sin(az) * math.cos(el), 1.75 * math.cos(az) * math.cos(el), 1.75 * math.sin(el)]
    look = [0.22 * math.cos(math.radians(80 * k)), 0.15 * math.sin(math.radians(80 * k)), 0.0]
    fwd = np.subtract(look, pos) / np.linalg.norm(np.subtract(look, pos))
    right = np.cross(fwd, [0, 0, 1])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    roll = 0.2 * math.sin(k)
    return {"position_m": pos, "look_at_m": look, "up_m": (up * math.cos(roll) + right * math.sin(roll)).tolist()}


def render_views(out_dir, distortion: dict | None, scale: float = 1.0, count: int = 10) -> list[bytes]:
    """``count`` views, rendered ``scale`` times the size (the intrinsics scaled with it)."""
    def one(k):
        cam = {**pose(k), "intrinsics": {key: v * scale for key, v in TRUE_INTRINSICS.items()},
               "width_px": round(WIDTH * scale), "height_px": round(HEIGHT * scale)}
        if distortion:
            cam["distortion"] = distortion
        req = make_request(scene={"ground": {"color": [0.9, 0.9, 0.9]}, "objects": board()},
                           output={"mask_method": "exact", "images": True, "antialias": True,
                                   "distortion": "apply" if distortion else "none"})
        req["camera"] = cam
        # POV-Ray's adaptive anti-aliasing: the calibration needs realistic images, not deferred shading's
        # supersampled buffers, which took about 5x as long here (1.8 s against 8.7 s for 4 views).
        render_known_suns(req, [(200.0, 70.0)], out_dir / f"v{k}", images_method="direct")
        return (out_dir / f"v{k}" / "images" / "000000.png").read_bytes()

    with ThreadPoolExecutor(max_workers=4) as pool:
        return list(pool.map(one, range(count)))


@pytest.fixture(scope="module")
def views(tmp_path_factory) -> dict[str, list[bytes]]:
    root = tmp_path_factory.mktemp("chessboards")
    return {"pinhole": render_views(root / "pinhole", None), "distorted": render_views(root / "distorted", TRUE_DISTORTION)}


BIG = 2.5
"""Big views: 1200 × 900, over DETECT_MAX_SIDE_PX, so the chessboards are found in a downscaled copy."""


@pytest.fixture(scope="module")
def big_views(tmp_path_factory) -> list[np.ndarray]:
    raw = render_views(tmp_path_factory.mktemp("big-chessboards"), None, scale=BIG, count=6)
    return [np.asarray(Image.open(io.BytesIO(b)).convert("L")) for b in raw]


@pytest.fixture()
def client(stack) -> TestClient:
    """The API on a real Redis, with one real worker that runs the calibrations."""
    client, worker, data, tmp = stack
    worker()
    return client


def post(client, images: list[bytes], names=None, **form):
    fields = {"pattern_cols": str(COLS), "pattern_rows": str(ROWS), "square_size_m": str(SQUARE_M)}
    fields.update({k: str(v) for k, v in form.items()})
    names = names or [f"view{k}.png" for k in range(len(images))]
    files = [("files", (n, data, "image/png")) for n, data in zip(names, images)]
    return client.post("/v1/calibrations", data=fields, files=files)


def calibrate(client, images: list[bytes], names=None, timeout_s: float = 180, **form) -> dict:
    """POST, expect 202 with a status URL, and wait for the worker: the calibration's final state."""
    r = post(client, images, names, **form)
    assert r.status_code == 202, r.text
    url = r.json()["status_url"]
    assert r.headers["location"] == url == f"/v1/calibrations/{r.json()['id']}"
    return wait_for(lambda: (lambda st: st if st["status"] in ("finished", "failed") else None)(client.get(url).json()),
                    timeout_s, what="the calibration")


def finished(client, images, **kw) -> dict:
    st = calibrate(client, images, **kw)
    assert st["status"] == "finished", st
    return st["result"]


def lens_displacement(k: np.ndarray, dist, radius: float) -> np.ndarray:
    """Pixel displacement the lens gives points within ``radius`` (normalised) of the axis."""
    g = np.mgrid[-0.6:0.6:0.02, -0.45:0.45:0.02].reshape(2, -1).T
    g = g[np.hypot(g[:, 0], g[:, 1]) <= radius]
    p = np.c_[g, np.ones(len(g))]
    a, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), k, np.asarray(dist, float))
    b, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), k, np.zeros(5))
    return (a - b).reshape(-1, 2)


def opencv_matrix(intr: dict) -> np.ndarray:
    return np.array([[intr["fx_px"], 0, intr["cx_px"] - 0.5], [0, intr["fy_px"], intr["cy_px"] - 0.5], [0, 0, 1.0]])


def assert_intrinsics_close(got: dict, fraction: float) -> None:
    """Focal lengths within ``fraction`` of their value; the principal point within ``fraction`` of
    the image side (the usual way to state it: a centre is not "1 % off" by being near 0)."""
    for key, scale in (("fx_px", TRUE_INTRINSICS["fx_px"]), ("fy_px", TRUE_INTRINSICS["fy_px"]),
                       ("cx_px", WIDTH), ("cy_px", HEIGHT)):
        assert abs(got[key] - TRUE_INTRINSICS[key]) <= fraction * scale, (key, got[key], TRUE_INTRINSICS[key])


def test_recovers_non_square_off_centre_intrinsics(client, views):
    out = finished(client, views["pinhole"])
    assert out["images_used"] == 10 and out["images_without_chessboard"] == []
    assert out["image_size"] == [WIDTH, HEIGHT]
    assert out["reprojection_error_px"] < 0.3
    got = out["camera"]["intrinsics"]
    assert_intrinsics_close(got, 0.015)
    assert got["fy_px"] / got["fx_px"] == pytest.approx(470 / 450, rel=0.005)  # the pixel aspect, tighter
    # No lens: the estimated distortion moves no point of the central field by more than half a pixel.
    d = out["camera"]["distortion"]
    disp = lens_displacement(opencv_matrix(got), [d[k] for k in ("k1", "k2", "p1", "p2", "k3")], 0.4)
    assert np.abs(disp).max() < 0.5
    # OpenCV's own convention comes along: cx half a pixel less.
    assert out["opencv"]["camera_matrix"][0][2] == pytest.approx(got["cx_px"] - 0.5)
    assert len(out["views"]) == 10 and all(v["reprojection_error_px"] < 0.5 for v in out["views"])


def test_recovers_the_lens_of_distorted_renders(client, views):
    out = finished(client, views["distorted"])
    got = out["camera"]["intrinsics"]
    assert_intrinsics_close(got, 0.02)
    d = out["camera"]["distortion"]
    est = lens_displacement(opencv_matrix(got), [d[k] for k in ("k1", "k2", "p1", "p2", "k3")], 0.4)
    true = lens_displacement(opencv_matrix(TRUE_INTRINSICS), [TRUE_DISTORTION[k] for k in ("k1", "k2", "p1", "p2", "k3")], 0.4)
    assert np.abs(true).max() > 5  # the lens moves points by pixels here
    assert np.abs(est - true).max() < 0.6, np.abs(est - true).max()


def test_the_result_is_a_job_camera(client, views):
    out = finished(client, views["pinhole"][:5])
    req = make_request()
    req["camera"] = {**out["camera"], "position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3]}
    cam = JobRequest.model_validate(req).camera
    assert cam.intrinsics.fx_px == out["camera"]["intrinsics"]["fx_px"] and cam.width_px == WIDTH


def png_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def test_errors_name_the_field(client, views):
    blank = png_bytes(np.full((HEIGHT, WIDTH), 200, np.uint8))

    def detail(r):
        assert r.status_code == 422, r.text
        return r.json()["detail"][0]

    def failed(st):
        assert st["status"] == "failed" and st["result"] is None, st
        return st["errors"][0]

    # Found by the worker (it decodes the images): the calibration fails, naming the field.
    d = failed(calibrate(client, [blank, blank, blank]))
    assert d["loc"] == ["body", "files"] and "no chessboard" in d["msg"] and "inner corners" in d["msg"]
    d = failed(calibrate(client, views["pinhole"][:2] + [blank], names=["a.png", "b.png", "c.png"]))
    assert d["loc"] == ["body", "files"] and "at least 3" in d["msg"] and "c.png" in d["msg"]
    # Found from the headers at once: a 422.
    small = png_bytes(np.full((100, 120), 200, np.uint8))
    d = detail(post(client, [views["pinhole"][0], small], names=["a.png", "small.png"]))
    assert d["loc"] == ["body", "files", 1] and "small.png" in d["msg"] and "120×100" in d["msg"]
    d = detail(post(client, [b"GIF89a not really"], names=["x.gif"]))
    assert d["loc"] == ["body", "files", 0] and "not an image" in d["msg"]
    d = detail(post(client, [blank] * 41))
    assert d["loc"] == ["body", "files"] and "at most 40" in d["msg"]
    # The form fields, FastAPI's way.
    for field, value in (("pattern_cols", 1), ("pattern_cols", 2), ("pattern_rows", 100), ("square_size_m", 0),
                         ("square_size_m", "nan")):
        d = detail(post(client, [blank], **{field: value}))
        assert d["loc"] == ["body", field], d
    r = client.post("/v1/calibrations", data={"pattern_cols": "9", "pattern_rows": "6"},
                    files=[("files", ("a.png", blank, "image/png"))])
    assert detail(r)["loc"] == ["body", "square_size_m"]
    r = client.post("/v1/calibrations", data={"pattern_cols": "9", "pattern_rows": "6", "square_size_m": "0.1"})
    assert detail(r)["loc"] == ["body", "files"]


def test_pixels_that_do_not_decode_fail_in_the_worker_naming_the_file(client):
    good = png_bytes(np.full((HEIGHT, WIDTH), 200, np.uint8))
    broken = good[: len(good) // 2]  # a valid header, the pixel data cut short
    d = calibrate(client, [good, broken, good], names=["a.png", "cut.png", "c.png"])["errors"][0]
    assert d["loc"] == ["body", "files", 1] and "cut.png" in d["msg"] and "cannot be decoded" in d["msg"]


@pytest.mark.timeout(600)  # two calibrations of up to 180 s each, after the chessboard renders
def test_the_api_only_queues_and_each_key_is_bounded(stack, views):
    """No worker: the API answers 202 and never calibrates itself; over the key's limit it answers 429
    naming the setting; a worker then runs what was queued, and the key may queue again."""
    client, worker, data, tmp = stack
    limit = client.app.state.settings.max_active_calibrations_per_key
    assert limit == 2
    urls = []
    for _ in range(limit):
        r = post(client, views["pinhole"][:4])
        assert r.status_code == 202, r.text
        urls.append(r.json()["status_url"])
    r = post(client, views["pinhole"][:4])
    assert r.status_code == 429 and r.json()["detail"][0]["loc"] == ["settings", "max_active_calibrations_per_key"]
    assert "at most 2" in r.json()["detail"][0]["msg"] and r.headers["retry-after"]
    time.sleep(1)
    assert [client.get(u).json()["status"] for u in urls] == ["queued", "queued"]
    # Stored where a worker on another host finds them.
    assert len(list((data / "calibrations").glob("*/input/*.png"))) == 2 * 4
    worker()
    for u in urls:
        wait_for(lambda: client.get(u).json()["status"] == "finished", 180, what="the queued calibration")
        assert client.get(u).json()["result"]["images_used"] == 4
    assert post(client, views["pinhole"][:4]).status_code == 202
    # Another key's calibration, or an unknown id, is a 404.
    assert client.get("/v1/calibrations/" + "0" * 32).status_code == 404
    assert client.get("/v1/calibrations/not-an-id").status_code == 404


def test_big_images_are_searched_downscaled_and_refined_at_full_resolution(big_views, monkeypatch):
    """Issue 26.7: OpenCV's finders cost grows with the pixels (a blank 4096 × 3072 image held a worker
    for a minute); the board is found on a copy at most DETECT_MAX_SIDE_PX a side and its corners
    refined on the full image, as accurate as the small views' calibration above."""
    assert max(big_views[0].shape) > DETECT_MAX_SIDE_PX
    searched = []
    real = cv2.findChessboardCornersSB
    monkeypatch.setattr(cv2, "findChessboardCornersSB", lambda img, *a, **k: searched.append(img.shape) or real(img, *a, **k))
    res = calibrate_chessboard([(f"v{k}", g) for k, g in enumerate(big_views)], COLS, ROWS, SQUARE_M)
    assert searched and max(max(shape) for shape in searched) <= DETECT_MAX_SIDE_PX, searched
    assert len(res.used) == 6
    assert (res.width_px, res.height_px) == (round(WIDTH * BIG), round(HEIGHT * BIG))
    # Refined at full resolution: sub-pixel corners (0.09 px measured; 0.24 px without the refinement).
    assert res.rms_px < 0.15 and max(res.per_view_rms_px) < 0.25, (res.rms_px, res.per_view_rms_px)
    got = res.intrinsics
    for key, side in (("fx_px", TRUE_INTRINSICS["fx_px"]), ("fy_px", TRUE_INTRINSICS["fy_px"]), ("cx_px", WIDTH),
                      ("cy_px", HEIGHT)):
        # Within 0.5 % (of the value, or of the side for the centre): 0.2 % measured, 1.5 % unrefined.
        assert abs(got[key] - BIG * TRUE_INTRINSICS[key]) <= 0.005 * BIG * side, (key, got[key])


def test_a_calibration_stops_at_its_time_budget(views):
    images = [(f"v{k}", np.asarray(Image.open(io.BytesIO(b)).convert("L"))) for k, b in enumerate(views["pinhole"][:3])]
    with pytest.raises(CalibrationInputError) as e:
        calibrate_chessboard(images, COLS, ROWS, SQUARE_M, time_budget_s=0.0)
    assert e.value.field == "files" and "for 1 of the 3 images" in e.value.msg and "over the 0 s" in e.value.msg
    assert len(calibrate_chessboard(images, COLS, ROWS, SQUARE_M).used) == 3  # the default budget is ample
