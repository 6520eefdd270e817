"""The sun's penumbra against an analytic disc-integrated reference (real POV-Ray)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from shadowgt.request import JobRequest
from shadowgt.penumbra import disc_sample_directions, disc_samples, solar_disc_radius_deg
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.truth.penumbra import penumbra_path
from shadowgt.plan import FramePlan
from shadowgt.store import FileKind, FrameStore
from tests.analytic import boundary_band, reference_masks
from tests.conftest import make_request

# A 30 m mast, sun in the south at 20°: its shadow's tip lies 82.4 m north of the base.
MAST = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.4, "height_m": 30.0, "color": [0.7, 0.7, 0.7]}
SUN = (180.0, 20.0)
TIP_Y_M = 30.0 / math.tan(math.radians(20.0))
# Straight down over the last 5 m of the shadow: 4 cm a pixel on the ground.
CAMERA = {"position_m": [0.0, TIP_Y_M - 1.5, 20.0], "look_at_m": [0.0, TIP_Y_M - 1.5, 0.0], "up_m": [0.0, 1.0, 0.0],
          "hfov_deg": 2 * math.degrees(math.atan(3.2 / 20.0)), "width_px": 160, "height_px": 120}
SAMPLES = 96
# The Astronomical Almanac's solar semi-diameter on 2012 June 23 (the known-sun plans' date): 15' 44.2".
ALMANAC_RADIUS_DEG = (15 * 60 + 44.2) / 3600


def direction_to_az_el(d: np.ndarray) -> tuple[float, float]:
    return math.degrees(math.atan2(d[0], d[1])) % 360.0, math.degrees(math.asin(d[2]))


def reference_fraction(camera, objects, sun_enu, radius_deg, rings=12, rim=120):
    """Hidden fraction of a uniform disc by a polar quadrature (rings × equal-arc samples, area weights);
    and the umbra and lit sets from the rim (a convex occluder hides all or none of the disc when it
    hides all or none of its rim and centre)."""
    s = sun_enu / np.linalg.norm(sun_enu)
    u = np.cross([0.0, 0.0, 1.0], s)
    u /= np.linalg.norm(u)
    v = np.cross(s, u)
    total = 0.0
    acc = None
    for k in range(rings):
        rho = (k + 0.5) / rings
        m = max(6, int(round(2 * math.pi * rho * rings)))
        for j in range(m):
            phi = 2 * math.pi * (j + 0.5 * (k % 2)) / m
            a = math.radians(radius_deg) * rho
            d = math.cos(a) * s + math.sin(a) * (math.cos(phi) * u + math.sin(phi) * v)
            shadow, _ = reference_masks(camera, objects, *direction_to_az_el(d))
            weight = rho / m  # a ring's area ∝ its radius; its m samples share it
            acc = shadow * weight if acc is None else acc + shadow * weight
            total += weight
    centre, _ = reference_masks(camera, objects, *direction_to_az_el(s))
    all_rim, any_rim = centre.copy(), centre.copy()
    for j in range(rim):
        phi = 2 * math.pi * j / rim
        a = math.radians(radius_deg)
        d = math.cos(a) * s + math.sin(a) * (math.cos(phi) * u + math.sin(phi) * v)
        shadow, _ = reference_masks(camera, objects, *direction_to_az_el(d))
        all_rim &= shadow
        any_rim |= shadow
    return acc / total, all_rim, ~any_rim


def sun_enu(az_deg, el_deg):
    az, el = math.radians(az_deg), math.radians(el_deg)
    return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("penumbra")
    req = JobRequest.model_validate(make_request(
        camera=CAMERA, scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": [MAST]},
        output={"mask_method": "exact", "images": False, "penumbra": True, "penumbra_samples": SAMPLES}))
    plan = FramePlan.for_known_suns([SUN])
    store = FrameStore(out)
    renderer = FrameRenderer(req, plan, store)
    [result] = renderer.render([0])
    assert result.status is FrameStatus.done, result.error
    penumbra = np.asarray(Image.open(penumbra_path(store, 0)), dtype=float) / 255.0
    mask = np.asarray(Image.open(store.frame_path(FileKind.mask, 0))) > 127
    radius = float(renderer.disc_radius_deg[0])
    ref, umbra, lit = reference_fraction(CAMERA, [MAST], sun_enu(*SUN), ALMANAC_RADIUS_DEG)
    return penumbra, mask, (ref, umbra, lit), radius


def test_the_disc_radius_follows_the_earth_sun_distance():
    # The Astronomical Almanac's solar semi-diameter: 16' 15.8" at perihelion, 15' 43.8" at aphelion.
    r = solar_disc_radius_deg(pd.DatetimeIndex(["2012-01-05T00:00Z", "2012-07-05T00:00Z"]))
    assert abs(r[0] * 3600 - (16 * 60 + 15.8)) < 1.0
    assert abs(r[1] * 3600 - (15 * 60 + 43.8)) < 1.0


def test_disc_samples_cover_the_disc_evenly():
    off, w = disc_samples(4096)
    rho = np.hypot(off[:, 0], off[:, 1])
    # Equal area: the weight inside radius q is q²; a third of the samples lie on the rim.
    for q in (0.25, 0.5, 0.75, 0.9):
        assert abs(w[rho < q].sum() - q * q) < 1e-3
    assert abs(w.sum() - 1.0) < 1e-12 and (np.abs(rho - 1) < 1e-12).sum() == 4096 // 3
    s = sun_enu(123.0, 34.0)
    d = disc_sample_directions(s, 0.2666, 96)
    ang = np.degrees(np.arccos(np.clip(d @ s, -1, 1)))
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0) and abs(ang.max() - 0.2666) < 1e-9


def test_penumbra_matches_the_disc_integrated_reference(rendered):
    penumbra, mask, (ref, umbra, lit), _ = rendered
    partial = ~umbra & ~lit
    assert partial.sum() > 300, "the view must hold a real penumbra"
    err = np.abs(penumbra - ref)[partial].mean()
    assert err <= 0.03, f"mean absolute fraction error {err:.4f} over {int(partial.sum())} penumbra pixels"
    # The umbra and the fully lit set agree with the reference's within a pixel.
    for got, want in ((penumbra >= 1.0, umbra), (penumbra <= 0.0, lit)):
        wrong = (got != want) & ~boundary_band(want.astype(bool), width=1)
        assert not wrong.any(), f"{int(wrong.sum())} pixels more than 1 px off, e.g. {np.argwhere(wrong)[:4].tolist()}"


def test_the_renderer_samples_the_almanac_s_disc(rendered):
    *_, radius = rendered
    assert abs(radius - ALMANAC_RADIUS_DEG) * 3600 < 1.0, f"{radius * 3600:.1f} arcsec"


def test_the_binary_mask_is_the_disc_centre_s(rendered):
    _, mask, _, _ = rendered
    centre, _ = reference_masks(CAMERA, [MAST], *SUN)
    assert (mask != centre).sum() <= 3


def test_penumbra_width_grows_with_the_distance_from_the_caster(rendered):
    """At a cross-section y, the side edge's penumbra is L·2r wide, L the distance from the occluding rim."""
    penumbra, _, _, radius = rendered
    h, w = penumbra.shape
    half_width_m = 3.2
    m_per_px = 2 * half_width_m / w
    checked = 0
    for row in range(10, h - 40, 10):
        y = CAMERA["position_m"][1] + (h / 2 - (row + 0.5)) * m_per_px  # north is up in the image
        if y >= TIP_Y_M - 0.6:
            continue
        line = penumbra[row]
        east = line[w // 2:]  # the shadow's east edge
        partial_px = int(((east > 0) & (east < 1)).sum())
        slant_m = y / math.cos(math.radians(SUN[1]))
        expected_m = slant_m * 2 * math.radians(ALMANAC_RADIUS_DEG)
        assert abs(partial_px * m_per_px - expected_m) <= 0.10 * expected_m, (row, partial_px * m_per_px, expected_m)
        checked += 1
    assert checked >= 3


def test_penumbra_needs_the_exact_method_and_no_reuse():
    for output, field in (({"mask_method": "difference", "penumbra": True}, "penumbra"),
                          ({"penumbra": True, "reuse_tolerance_px": 1.0}, "penumbra")):
        with pytest.raises(ValueError, match=field):
            JobRequest.model_validate(make_request(output=output))
    with pytest.raises(ValueError, match="penumbra_samples"):
        JobRequest.model_validate(make_request(output={"penumbra": True, "penumbra_samples": 4}))


# A hand-made 4 × 4 frame: truth, prediction and penumbra (tests/test_evaluate.py sends it through HTTP too).
TRUTH_4X4 = np.array([[255, 255, 0, 0],
                      [255, 255, 0, 0],
                      [0, 0, 0, 0],
                      [0, 0, 0, 0]], np.uint8)
PRED_4X4 = np.array([[255, 0, 255, 0],
                     [255, 255, 255, 0],
                     [0, 0, 0, 0],
                     [255, 0, 0, 0]], np.uint8)
PENUMBRA_4X4 = np.array([[255, 128, 40, 0],
                         [255, 255, 1, 0],
                         [0, 0, 0, 0],
                         [0, 0, 0, 0]], np.uint8)


def test_ignore_penumbra_counts_on_a_hand_made_4x4(tmp_path):
    """Truth, prediction and penumbra by hand; each count worked out on paper."""
    import shadowgt

    for sub, arr in (("masks", TRUTH_4X4), ("pred", PRED_4X4), ("penumbra", PENUMBRA_4X4)):
        (tmp_path / "t" / sub).mkdir(parents=True)
        Image.fromarray(arr).save(tmp_path / "t" / sub / "000000.png")
    plain = shadowgt.evaluate(tmp_path / "t", tmp_path / "t" / "pred")
    assert (plain.overall["tp"], plain.overall["fp"], plain.overall["fn"], plain.overall["tn"]) == (3, 3, 1, 9)
    assert "ignored_pixels" not in plain.overall
    ev = shadowgt.evaluate(tmp_path / "t", tmp_path / "t" / "pred", ignore_penumbra=True)
    # Left out: (0,1) a false negative, (0,2) and (1,2) false positives.
    assert (ev.overall["tp"], ev.overall["fp"], ev.overall["fn"], ev.overall["tn"]) == (3, 1, 0, 9)
    assert ev.overall["ignored_pixels"] == 3 and int(ev.frames.loc["000000.png", "ignored_pixels"]) == 3
    assert ev.overall["iou"] == 0.75
    # The masks/ folder itself works as TRUTH_DIR too; a missing penumbra file is named.
    assert shadowgt.evaluate(tmp_path / "t" / "masks", tmp_path / "t" / "pred", ignore_penumbra=True).overall["fp"] == 1
    (tmp_path / "t" / "penumbra" / "000000.png").unlink()
    with pytest.raises(shadowgt.EvaluationError, match="penumbra/000000.png"):
        shadowgt.evaluate(tmp_path / "t", tmp_path / "t" / "pred", ignore_penumbra=True)


def test_cli_evaluate_ignores_the_penumbra(tmp_path):
    import json
    import subprocess
    import sys

    for sub, v in (("masks", 255), ("pred", 0), ("penumbra", 100)):
        (tmp_path / sub).mkdir()
        Image.fromarray(np.full((2, 2), v, np.uint8)).save(tmp_path / sub / "000000.png")
    r = subprocess.run([sys.executable, "-m", "shadowgt.cli", "evaluate", str(tmp_path), str(tmp_path / "pred"),
                        "--ignore-penumbra", "--json", "-"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["overall"]["ignored_pixels"] == 4 and report["overall"]["fn"] == 0


def test_penumbra_through_the_service(stack):
    """A job with output.penumbra: penumbra_url in the frame table, the PNG served, penumbra/ in the archive."""
    import io
    import zipfile

    from tests.stack import wait_for

    client, worker, _data, _tmp = stack
    # The mast's shadow tip in Querétaro on 2012-06-23 at 17:00 and 17:10 local time.
    req = make_request(time={"start": "2012-06-23T17:00:00", "end": "2012-06-23T17:10:00", "step_s": 600},
                       camera={"position_m": [24.0, -7.0, 40.0], "look_at_m": [30.5, -7.0, 0.0],
                               "hfov_deg": 12, "width_px": 64, "height_px": 48},
                       scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": [MAST]},
                       output={"mask_method": "exact", "images": False, "penumbra": True, "penumbra_samples": 12})
    job = client.post("/v1/jobs", json=req).json()
    worker()
    wait_for(lambda: client.get(job["status_url"]).json()["status"] == "finished", 120, what="the job")
    frames = client.get(f"{job['status_url']}/frames").json()
    assert [f["penumbra_url"] for f in frames] == [f"{job['status_url']}/frames/{i}/penumbra.png" for i in range(2)]
    pen = np.asarray(Image.open(io.BytesIO(client.get(frames[0]["penumbra_url"]).content)))
    mask = np.asarray(Image.open(io.BytesIO(client.get(frames[0]["mask_url"]).content))) > 127
    assert pen.shape == mask.shape and (pen == 255).any() and ((pen > 0) & (pen < 255)).any()
    assert not (mask & (pen == 0)).any(), "a pixel in the centre's shadow hides part of the disc"
    z = zipfile.ZipFile(io.BytesIO(client.get(f"{job['status_url']}/archive.zip").content))
    assert {"penumbra/000000.png", "penumbra/000001.png"} <= set(z.namelist())
    plain = client.post("/v1/jobs", json=make_request(time=req["time"], camera=req["camera"],
                                                      output={"mask_method": "exact", "images": False})).json()
    wait_for(lambda: client.get(plain["status_url"]).json()["status"] == "finished", 120, what="the plain job")
    assert client.get(f"{plain['status_url']}/frames").json()[0]["penumbra_url"] is None
    assert client.get(f"{plain['status_url']}/frames/0/penumbra.png").status_code == 404


# Against the exact disc integral (issue 23): a straight edge (closed form) and a cylinder (a fine quadrature of
# the analytic ray cast), at the default samples: mean |error| ≤ 0.005 and max ≤ 0.02 over the penumbra band.
WALL_H_M, WALL_NORTH_M = 20.0, 0.3
WALL = {"type": "box", "center_m": [0.0, WALL_NORTH_M / 2, WALL_H_M / 2], "size_m": [80.0, WALL_NORTH_M, WALL_H_M],
        "color": [0.7, 0.7, 0.7]}
EDGE_SUN = (180.0, 30.0)
EDGE_Y_M = WALL_NORTH_M + WALL_H_M / math.tan(math.radians(EDGE_SUN[1]))
EDGE_CAMERA = {"position_m": [0.0, EDGE_Y_M, 15.0], "look_at_m": [0.0, EDGE_Y_M, 0.0], "up_m": [0.0, 1.0, 0.0],
               "hfov_deg": 2 * math.degrees(math.atan(1.5 / 15.0)), "width_px": 96, "height_px": 72}
TANK = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 3.0, "height_m": 20.0, "color": [0.7, 0.7, 0.7]}
TANK_SUN = (180.0, 35.0)
TANK_TIP_Y_M = 3.0 + 20.0 / math.tan(math.radians(TANK_SUN[1]))


def tank_camera(x_m, y_m, half_width_m):
    return {"position_m": [x_m, y_m, 25.0], "look_at_m": [x_m, y_m, 0.0], "up_m": [0.0, 1.0, 0.0],
            "hfov_deg": 2 * math.degrees(math.atan(half_width_m / 25.0)), "width_px": 96, "height_px": 72}


# The shadow's east side, 7 m short of its tip: the edge of a generator line, straight.
TANK_SIDE_CAMERA = tank_camera(3.0, TANK_TIP_Y_M - 7.5, 1.0)
# Its rounded tip (the top's circle): the hidden set's edge is curved within the disc, a few disc radii
# round where the tip meets the side, so a chord between the rim's crossings leaves out a bulge of up to 0.04
# of the disc (the rim alone: mean 0.0088, max 0.041); held to the same targets as the straight edges.
TANK_TIP_CAMERA = tank_camera(1.5, TANK_TIP_Y_M - 1.5, 2.0)


def segment_fraction(d):
    """The share of the unit disc beyond a chord at signed distance ``d`` from its centre (exact)."""
    d = np.clip(d, -1.0, 1.0)
    return (np.arccos(d) - d * np.sqrt(1 - d * d)) / math.pi


def render_penumbra(camera, objects, sun, samples=None):
    out = {"mask_method": "exact", "images": False, "penumbra": True}
    if samples is not None:
        out["penumbra_samples"] = samples
    req = JobRequest.model_validate(make_request(camera=camera, scene={"ground": {"color": [0.5, 0.5, 0.5]},
                                                                     "objects": objects}, output=out))
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        store = FrameStore(tmp)
        renderer = FrameRenderer(req, FramePlan.for_known_suns([sun]), store)
        [result] = renderer.render([0])
        assert result.status is FrameStatus.done, result.error
        penumbra = np.asarray(Image.open(penumbra_path(store, 0)), dtype=float) / 255.0
    return penumbra, float(renderer.disc_radius_deg[0])


def ground_points(camera):
    from tests.analytic import camera_rays

    o, d = camera_rays(camera["position_m"], camera["look_at_m"], camera["hfov_deg"], camera["width_px"],
                       camera["height_px"], camera["up_m"])
    return o + (-o[2] / d[..., 2])[..., None] * d


def edge_fraction(camera, sun, radius_deg):
    """The wall's top edge: the disc's share below the plane through the edge and the ground point."""
    p = ground_points(camera)
    edge_to_p = np.stack([np.zeros_like(p[..., 0]), WALL_NORTH_M - p[..., 1], np.full_like(p[..., 0], WALL_H_M)], -1)
    n = np.cross([1.0, 0.0, 0.0], edge_to_p)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)  # towards the wall side of the plane: the hidden side
    a = np.arcsin(n @ sun_enu(*sun))
    return segment_fraction(-a / math.radians(radius_deg))


def fine_disc(rings=40, per_ring=160):
    """An equal-area polar grid of the unit disc: ``rings × per_ring`` points (equal weights)."""
    k = np.arange(rings)
    rho = np.sqrt((k + 0.5) / rings)
    phi = 2 * math.pi * (np.arange(per_ring)[None, :] + 0.5 * (k[:, None] % 2)) / per_ring
    return np.stack([(rho[:, None] * np.cos(phi)).ravel(), (rho[:, None] * np.sin(phi)).ravel()], -1)


def tank_fraction(camera, sun, radius_deg, pixels):
    """The tank's hidden share at ``pixels`` (rows, cols) by the fine grid, each direction an analytic ray cast."""
    from tests.analytic import hit_cylinder

    p = ground_points(camera)[pixels]
    s = sun_enu(*sun)
    u = np.cross([0.0, 0.0, 1.0], s)
    u /= np.linalg.norm(u)
    v = np.cross(s, u)
    off = fine_disc() * math.radians(radius_deg)
    d = s + off[:, :1] * u + off[:, 1:] * v
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    out = np.empty(len(p))
    for a in range(0, len(p), 64):
        hit = np.isfinite(hit_cylinder(p[a : a + 64, None, :], np.broadcast_to(d, (len(p[a : a + 64]),) + d.shape),
                                       np.asarray(TANK["base_m"], float), TANK["radius_m"], TANK["height_m"]))
        out[a : a + 64] = hit.mean(axis=1)
    return out


def test_the_fine_disc_reference_is_exact_enough():
    """The cylinder's reference quadrature, against the closed form on straight edges of every slope."""
    xy = fine_disc()
    rng = np.random.default_rng(0)
    th, d = rng.uniform(0, 2 * math.pi, 400), rng.uniform(-1, 1, 400)
    got = ((xy @ np.stack([np.cos(th), np.sin(th)])) > d).mean(axis=0)
    assert np.abs(got - segment_fraction(d)).max() < 0.003


def band_error(got, want, band):
    e = np.abs(got - want)[band]
    return float(e.mean()), float(e.max())


def test_a_straight_edge_s_penumbra_is_the_exact_disc_segment():
    penumbra, radius = render_penumbra(EDGE_CAMERA, [WALL], EDGE_SUN)
    ref = edge_fraction(EDGE_CAMERA, EDGE_SUN, radius)
    band = (ref > 0.002) & (ref < 0.998)
    assert band.sum() > 1000, "the view must hold a real penumbra"
    mean, worst = band_error(penumbra, ref, band)
    assert mean <= 0.005 and worst <= 0.02, f"mean {mean:.4f}, max {worst:.4f} over {int(band.sum())} pixels"
    # Umbra and lit set: exact but for the pixels within 1/255 of them (the PNG's rounding).
    assert not ((penumbra >= 1.0) & (ref < 0.996)).any() and not ((penumbra <= 0.0) & (ref > 0.004)).any()


@pytest.mark.parametrize("camera", [TANK_SIDE_CAMERA, TANK_TIP_CAMERA], ids=["side", "tip"])
def test_a_cylinder_s_penumbra_is_the_disc_integral(camera):
    penumbra, radius = render_penumbra(camera, [TANK], TANK_SUN)
    partial = (penumbra > 0) & (penumbra < 1)
    # The band and a pixel around it (the umbra and lit pixels next to it must be right too).
    from scipy.ndimage import binary_dilation

    pixels = np.nonzero(binary_dilation(partial, iterations=2))
    ref = tank_fraction(camera, TANK_SUN, radius, pixels)
    got = penumbra[pixels]
    band = (ref > 0.002) & (ref < 0.998)
    assert band.sum() > 500, "the view must hold a real penumbra"
    e = np.abs(got - ref)[band]
    assert e.mean() <= 0.005 and e.max() <= 0.02, f"mean {e.mean():.4f}, max {e.max():.4f} over {int(band.sum())} px"
    assert not ((got >= 1.0) & (ref < 0.996)).any() and not ((got <= 0.0) & (ref > 0.004)).any()


def test_windows_of_their_own_change_no_pixel(monkeypatch):
    """Two tanks' shadow tips far apart: the first pass and the refinement traced in windows of their own (cut
    whatever they save) give the same penumbra, pixel for pixel, as one box around everything."""
    from shadowgt import settings
    from shadowgt.region import PixelRegion
    from shadowgt.truth import penumbra as kind

    tanks = [dict(TANK, base_m=[x, 0, 0]) for x in (-10.0, 10.0)]
    camera = dict(tank_camera(0.0, TANK_TIP_Y_M - 3.0, 16.0), width_px=128, height_px=96)
    cuts, cut = [], kind.cover_rectangles

    def counted(mask, **kw):
        windows = cut(mask, **kw)
        cuts.append(len(windows))
        return windows

    def one_box(mask, **kw):
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        return [PixelRegion(int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1]))] if len(rows) else []

    monkeypatch.setattr(settings, "PENUMBRA_PROCESS_COST_SUN_PX", 1)
    monkeypatch.setattr(kind, "cover_rectangles", counted)
    windowed, _ = render_penumbra(camera, tanks, TANK_SUN)
    assert len(cuts) == 2 and min(cuts) >= 2, f"windows of the first pass and the refinement: {cuts}"
    monkeypatch.setattr(kind, "cover_rectangles", one_box)
    boxed, _ = render_penumbra(camera, tanks, TANK_SUN)
    assert ((boxed > 0) & (boxed < 1)).sum() > 300, "the view must hold a real penumbra"
    assert np.array_equal(windowed, boxed), f"{int((windowed != boxed).sum())} pixels differ"


def test_frames_sharing_processes_change_no_pixel(monkeypatch):
    """Two frames of the tank's tip, their small windows merged into shared POV-Ray processes (as on a small
    scene), give the same penumbra, pixel for pixel, as each frame's windows alone."""
    import tempfile

    from shadowgt.truth import penumbra as kind

    merges, merge = [], kind.merge_small_sets

    def counted(sets, per):
        out = merge(sets, per)
        merges.append((len(sets), len(out)))
        return out

    def render():
        req = JobRequest.model_validate(make_request(
            camera=TANK_TIP_CAMERA, scene={"ground": {"color": [0.5, 0.5, 0.5]}, "objects": [TANK]},
            output={"mask_method": "exact", "images": False, "penumbra": True}))
        with tempfile.TemporaryDirectory() as tmp:
            store = FrameStore(tmp)
            results = FrameRenderer(req, FramePlan.for_known_suns([TANK_SUN, (182.0, 35.5)]), store).render([0, 1])
            assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
            return [np.asarray(Image.open(penumbra_path(store, i))) for i in (0, 1)]

    monkeypatch.setattr(kind, "merge_small_sets", counted)
    merged = render()
    assert merges and merges[0] == (2, 1), f"the first pass's sets before and after merging: {merges}"
    monkeypatch.setattr(kind, "merge_small_sets", lambda sets, per: sets)
    apart = render()
    for a, b in zip(merged, apart):
        assert ((a > 0) & (a < 255)).sum() > 300 and np.array_equal(a, b), f"{int((a != b).sum())} pixels differ"
