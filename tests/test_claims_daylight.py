"""Claim: one exposure for the whole clear-sky sequence (docs/scenes.md#daylight).

``scene.lighting: {"model": "clear_sky"}`` lights the images with the sun ∝ DNI and the sky ∝ DHI,
``k = 1 / max(DNI·sin h + DHI)`` over the whole sequence, so a white horizontal surface in full sun
is ``k·(DNI·sin h + DHI)`` in linear light at every frame and 1.0 at the brightest. These tests read
that off the images' pixels (8-bit sRGB, decoded here), with the DNI, DHI and apparent elevation of
the frame table: in process, and through the service with a job of several chunks, where a chunk
that exposed its own frames would make its brightest frame white.
"""

from __future__ import annotations

import csv
import io
import zipfile

import numpy as np
from PIL import Image

import shadowgt
from tests.conftest import make_request

# Straight down on white ground with nothing on it: every pixel is a horizontal surface in full sun.
CAMERA = {"position_m": [0.0, 0.0, 10.0], "look_at_m": [0.0, 0.0, 0.0], "up_m": [0.0, 1.0, 0.0], "hfov_deg": 40,
          "width_px": 24, "height_px": 16}


def clear_sky_request(time: dict) -> dict:
    return make_request(time=time, camera=CAMERA,
                        scene={"ground": {"color": [1.0, 1.0, 1.0]}, "objects": [], "lighting": {"model": "clear_sky"}},
                        output={"mask_method": "exact", "images": True})


def srgb8(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 encoding to 8 bits, written here from the standard."""
    x = np.clip(np.asarray(linear, float), 0.0, 1.0)
    return np.round(255.0 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055))


def expected_levels(dni, dhi, apparent_elevation_deg) -> np.ndarray:
    """The white ground's 8-bit level at each frame under one exposure for the sequence (0 with the sun down)."""
    dni, dhi, h = (np.asarray(v, float) for v in (dni, dhi, apparent_elevation_deg))
    horizontal = np.where(h > 0, dni * np.sin(np.radians(np.clip(h, 0, None))) + dhi, 0.0)
    return srgb8(horizontal / horizontal.max())


def assert_one_exposure(images: list[np.ndarray], dni, dhi, elevation) -> None:
    want = expected_levels(dni, dhi, elevation)
    got = []
    for i, img in enumerate(images):
        assert img.shape == (CAMERA["height_px"], CAMERA["width_px"], 3)
        # Flat ground in full sun, white: one grey level over the whole image.
        assert img.max() - img.min() <= 1, f"frame {i}: levels {img.min()}–{img.max()}"
        got.append(float(np.median(img)))
    got = np.array(got)
    off = np.abs(got - want)
    assert off.max() <= 1, ("white ground in full sun against k·(DNI·sin h + DHI), one k for the sequence: "
                            f"frames {np.flatnonzero(off > 1).tolist()}, levels {got.tolist()} against {want.tolist()}")
    # The sequence's brightest frame is white, and the others are clearly darker: one exposure shows the day.
    assert got.max() == 255 and got[want < 200].size and (got[want < 200] < 200).all()


def test_one_exposure_in_process(tmp_path):
    """07:00–19:00 hourly: the images brighten towards noon and darken after, as k·(DNI·sin h + DHI) says."""
    result = shadowgt.render(clear_sky_request({"start": "2012-06-23T07:00:00", "end": "2012-06-23T19:00:00",
                                                "step_s": 3600, "skip_night": True}), tmp_path / "sky")
    frames = result.frames
    assert len(frames) >= 12 and (frames["status"] == "done").all()
    images = [np.asarray(Image.open(tmp_path / "sky" / "images" / f"{i:06d}.png")) for i in frames.index]
    assert_one_exposure(images, frames["dni_w_m2"], frames["dhi_w_m2"], frames["sun_apparent_elevation_deg"])


def test_one_exposure_across_the_chunks_of_a_service_job(stack):
    """26 frames, 13:00–19:15 every 15 min: two chunks (24 frames a chunk at least), the brightest frame in the
    first, the last two (sun 18° and 14° up) in the second, rendered by a worker process."""
    from shadowgt.queue import chunk_frames_for
    from tests.stack import wait_for

    client, worker, _data, _tmp = stack
    body = clear_sky_request({"start": "2012-06-23T13:00:00", "end": "2012-06-23T19:15:00", "step_s": 900})
    job = client.post("/v1/jobs", json=body)
    assert job.status_code == 202, job.text
    base = job.json()["status_url"]
    assert chunk_frames_for(26) < 26, "the job must have several chunks"
    worker()
    wait_for(lambda: client.get(base).json()["status"] in ("finished", "failed"), 180, what="the job")
    assert client.get(base).json()["status"] == "finished", client.get(base).json()
    z = zipfile.ZipFile(io.BytesIO(client.get(f"{base}/archive.zip").content))
    rows = list(csv.DictReader(io.StringIO(z.read("frames.csv").decode())))
    assert len(rows) == 26
    images = [np.asarray(Image.open(io.BytesIO(z.read(f"images/{int(r['index']):06d}.png")))) for r in rows]
    assert_one_exposure(images, [float(r["dni_w_m2"]) for r in rows], [float(r["dhi_w_m2"]) for r in rows],
                        [float(r["sun_apparent_elevation_deg"]) for r in rows])
