"""Orientation, object types and the scene text."""

from __future__ import annotations

import numpy as np
import pytest

from shadowgt.request import JobRequest
from tests.analytic import assert_exact_mask, reference_masks
from tests.conftest import make_request, render_known_suns
from shadowgt.camera import camera_frame
from shadowgt.scene import Pass, batch_scene_text, prepare_scene

NORTH_LOOKING = {"position_m": [0.0, -6.0, 1.5], "look_at_m": [0.0, 0.0, 0.5], "hfov_deg": 60,
                 "width_px": 128, "height_px": 96}


def test_object_east_of_axis_appears_on_the_right_and_shadow_points_away_from_sun(tmp_path):
    east_pole = {"type": "cylinder", "base_m": [1.5, 0, 0], "radius_m": 0.1, "height_m": 1.2, "color": [1.0, 0.0, 0.0]}
    req = make_request(camera=NORTH_LOOKING, scene={"objects": [east_pole]},
                       output={"mask_method": "exact", "images": True})
    # Sun in the west: the shadow runs east, further right in the picture.
    (mask,) = render_known_suns(req, [(270.0, 30.0)], tmp_path)
    from PIL import Image
    img = np.asarray(Image.open(tmp_path / "images" / "000000.png"), dtype=float)
    red = (img[..., 0] > 60) & (img[..., 1] < 0.3 * img[..., 0])
    pole_cols = np.where(red.any(axis=0))[0]
    assert pole_cols.size and pole_cols.min() > 64, "the pole east of the axis must be right of centre"
    shadow_cols = np.where(mask.any(axis=0))[0]
    assert shadow_cols.size and shadow_cols.mean() > pole_cols.mean(), "a west sun casts the shadow east (right)"
    # Sun in the east: the shadow runs west, back towards the image centre.
    (mask_e,) = render_known_suns(req, [(90.0, 30.0)], tmp_path / "east")
    assert np.where(mask_e.any(axis=0))[0].mean() < pole_cols.mean()
    # Sun in the south (behind the camera): the shadow runs north, away from the camera, up the image.
    (mask_s,) = render_known_suns(req, [(180.0, 30.0)], tmp_path / "south")
    rows_s = np.where(mask_s.any(axis=1))[0]
    base_row = reference_masks(NORTH_LOOKING, [east_pole], 180.0, 30.0)[1].nonzero()[0].max()
    assert rows_s.max() <= base_row + 1 and rows_s.min() < base_row - 2


def test_camera_straight_down_has_north_up_and_east_right():
    req = JobRequest.model_validate(make_request(camera={"position_m": [0, 0, 10], "look_at_m": [0, 0, 0],
                                                         "hfov_deg": 40, "width_px": 64, "height_px": 64}))
    cam = camera_frame(req.camera)
    np.testing.assert_allclose(cam.up, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(cam.right, [1, 0, 0], atol=1e-12)
    col, row, depth = cam.project(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    assert col[0] > 32 and abs(row[0] - 32) < 1e-9  # east: right of centre
    assert row[1] < 32 and abs(col[1] - 32) < 1e-9  # north: above centre


def test_sensor_and_focal_length_give_the_same_picture_as_hfov(tmp_path):
    import math
    hfov = math.degrees(2 * math.atan(36 / (2 * 24)))
    a = make_request(camera={**NORTH_LOOKING, "hfov_deg": hfov})
    cam_b = {k: v for k, v in NORTH_LOOKING.items() if k != "hfov_deg"}
    b = make_request(camera={**cam_b, "hfov_deg": None, "sensor_width_mm": 36, "focal_length_mm": 24})
    b["camera"].pop("hfov_deg")
    ma = render_known_suns(a, [(250.0, 40.0)], tmp_path / "a")[0]
    mb = render_known_suns(b, [(250.0, 40.0)], tmp_path / "b")[0]
    assert (ma == mb).all() and ma.sum() > 0


def test_prism_matches_the_box_with_its_footprint(tmp_path):
    """A rectangular footprint turned by 30 deg is the box of that yaw: the box's analytic shadow."""
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    half = np.array([[-0.25, -0.15], [0.25, -0.15], [0.25, 0.15], [-0.25, 0.15]])
    fp = (half @ np.array([[c, s], [-s, c]])) + [0.2, 0.1]
    prism = {"type": "prism", "footprint_m": fp.tolist(), "height_m": 0.5}
    box = {"type": "box", "center_m": [0.2, 0.1, 0.25], "size_m": [0.5, 0.3, 0.5], "yaw_deg": 30.0}
    cam = {"position_m": [2.0, -3.0, 1.6], "look_at_m": [0.0, 0.0, 0.3], "hfov_deg": 50, "width_px": 128, "height_px": 96}
    suns = [(300.0, 20.0), (30.0, 35.0)]
    masks = render_known_suns(make_request(camera=cam, scene={"objects": [prism]}), suns, tmp_path)
    for sun, m in zip(suns, masks):
        ref, sil = reference_masks(cam, [box], *sun)
        assert ref.sum() > 100
        assert_exact_mask(m, ref, sil, f"prism as box, sun {sun}")


def test_cone_with_equal_radii_is_the_cylinder(tmp_path):
    cone = {"type": "cone", "base_m": [0, 0, 0], "radius_m": 0.15, "top_radius_m": 0.15, "height_m": 1.0}
    cyl = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 0.15, "height_m": 1.0}
    cam = make_request()["camera"]
    suns = [(280.0, 15.0), (60.0, 40.0)]
    masks = render_known_suns(make_request(scene={"objects": [cone]}), suns, tmp_path)
    for sun, m in zip(suns, masks):
        ref, sil = reference_masks(cam, [cyl], *sun)  # the cylinder's own ray cast, not the cone's
        assert ref.sum() > 100
        assert_exact_mask(m, ref, sil, f"cone as cylinder, sun {sun}")


SHAPES_CAMERA = {"position_m": [0.0, -3.0, 2.5], "look_at_m": [0.3, 1.5, 0.3], "hfov_deg": 70,
                 "width_px": 128, "height_px": 96}
SHAPES = {
    "sphere_floating": {"type": "sphere", "center_m": [-0.2, 1.0, 0.5], "radius_m": 0.3},
    "sphere_on_ground": {"type": "sphere", "center_m": [0.2, 1.0, 0.3], "radius_m": 0.3},
    "cone": {"type": "cone", "base_m": [0.5, 1.0, 0], "radius_m": 0.3, "height_m": 0.8},
    "cone_truncated": {"type": "cone", "base_m": [0.5, 1.0, 0], "radius_m": 0.3, "top_radius_m": 0.1, "height_m": 0.8},
    "cone_widening": {"type": "cone", "base_m": [0.5, 1.0, 0.2], "radius_m": 0.1, "top_radius_m": 0.3, "height_m": 0.6},
    "tree_ellipsoid": {"type": "tree", "base_m": [0, 1.0, 0], "trunk_radius_m": 0.06, "trunk_height_m": 0.6,
                       "crown_radius_m": 0.35, "crown_height_m": 0.6},
    "tree_cone": {"type": "tree", "base_m": [0.2, 1.0, 0], "trunk_radius_m": 0.05, "trunk_height_m": 0.4,
                  "crown_radius_m": 0.3, "crown_height_m": 0.8, "crown_shape": "cone"},
    # A U open to the camera: the sunward wing's shadow falls on the other wing's inner wall.
    "prism_concave": {"type": "prism", "footprint_m": [[-0.6, 0.5], [-0.2, 0.5], [-0.2, 1.1], [0.2, 1.1], [0.2, 0.5],
                                                       [0.6, 0.5], [0.6, 1.5], [-0.6, 1.5]], "height_m": 1.0},
    "prism_notched": {"type": "prism", "footprint_m": [[-0.5, 0.5], [0.5, 0.5], [0.5, 1.5], [0.0, 1.0], [-0.5, 1.5]],
                      "height_m": 1.0},
}


@pytest.mark.parametrize("name", list(SHAPES))
def test_every_object_type_casts_its_analytic_shadow(tmp_path, name):
    """Each shape against its own numpy ray cast (tests/analytic.py), pixel for pixel."""
    obj = SHAPES[name]
    suns = [(120.0, 20.0), (300.0, 6.0)]
    masks = render_known_suns(make_request(camera=SHAPES_CAMERA, scene={"objects": [obj]}), suns, tmp_path)
    for sun, m in zip(suns, masks):
        ref, sil = reference_masks(SHAPES_CAMERA, [obj], *sun)
        assert ref.sum() > 30, f"{name} casts almost no shadow under {sun}: a weak test"
        assert_exact_mask(m, ref, sil, f"{name}, sun {sun}")


def test_concave_prism_shadows_its_own_wall(tmp_path):
    """The reference's wall shadow is there (the test above would pass a renderer that only
    shadowed the ground if it were not): cast shadow on the U's inner wall."""
    obj = SHAPES["prism_concave"]
    ref, sil = reference_masks(SHAPES_CAMERA, [obj], 120.0, 20.0)
    (m,) = render_known_suns(make_request(camera=SHAPES_CAMERA, scene={"objects": [obj]}), [(120.0, 20.0)], tmp_path)
    assert (ref & sil).sum() > 100 and (m & sil).sum() >= (ref & sil).sum() - 3


def test_scene_text_holds_numbers_only():
    req = JobRequest.model_validate(make_request())
    text = batch_scene_text(prepare_scene(req), np.array([[0.0, 0.6, 0.8]]), [Pass.mask])
    # The only identifiers are POV-Ray keywords and the template's own names.
    assert "America" not in text and "Mexico" not in text
    with pytest.raises(TypeError):
        from shadowgt.scene import _fill
        _fill("sphere", x="1; #system", y=0, z=0, radius=1, r=1, g=1, b=1)
