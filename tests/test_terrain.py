"""Terrain (``scene.ground.heightfield``): rendered against an analytic ray cast on the inclined plane."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from shadowgt import settings as limits
from shadowgt.request import JobRequest, format_validation_errors
from shadowgt.region import cast_shadow_region
from shadowgt.camera import camera_frame
from shadowgt.scene import shadow_casters, terrain_mesh
from tests.analytic import boundary_band, iou, reference_masks_inclined, sun_vector
from tests.conftest import make_request, render_known_suns

SLOPE = 0.1
CAMERA = {"position_m": [0.0, -8.0, 6.0], "look_at_m": [0.0, 0.0, 0.0], "hfov_deg": 50,
          "width_px": 160, "height_px": 120}
# Buried 0.2 m below the slope where it stands, so it comes out of the terrain.
CYLINDER = {"type": "cylinder", "base_m": [0.0, 0.0, -0.25], "radius_m": 0.5, "height_m": 2.25}
# High enough suns that the slope itself casts nothing onto the cylinder.
SUNS = [(200.0, 50.0), (90.0, 40.0), (300.0, 30.0), (160.0, 20.0), (30.0, 65.0)]


def plane_grid(slope=SLOPE, half=20.0, cell=2.0, z_plane=-5.0):
    n = int(round(2 * half / cell)) + 1
    xs = -half + cell * np.arange(n)
    rows = [[slope * x for x in xs] for _ in range(n)]
    return {"origin_m": [-half, -half], "cell_m": cell, "elevations_m": rows}, z_plane


def terrain_request(objects, grid, z_plane, **kw):
    return make_request(camera=CAMERA, scene={"ground": {"color": [0.6, 0.6, 0.6], "z_m": z_plane, "heightfield": grid},
                                              "objects": objects}, **kw)


def test_inclined_plane_against_analytic_shadow(tmp_path):
    """z = 0.1·x as a heightfield (ground plane 5 m under it): IoU ≥ 0.999 with the analytic
    shadow of a cylinder on the inclined plane, every frame; wrong pixels only on edges."""
    grid, z_plane = plane_grid()
    masks = render_known_suns(terrain_request([CYLINDER], grid, z_plane), SUNS, tmp_path)
    analytic_cyl = dict(CYLINDER)
    for sun, mask in zip(SUNS, masks):
        ref, sil = reference_masks_inclined(CAMERA, [analytic_cyl], *sun, slope=(SLOPE, 0.0))
        assert ref.sum() > 50, sun
        wrong = (mask != ref) & ~boundary_band(ref, sil)
        assert not wrong.any(), f"sun {sun}: {int(wrong.sum())} wrong pixels off the edges"
        assert iou(mask, ref) >= 0.999, f"sun {sun}: IoU {iou(mask, ref):.5f}"


def test_flat_terrain_on_the_plane_changes_nothing(tmp_path):
    """A flat heightfield lying on the ground plane (coplanar) gives the plane's masks exactly."""
    flat = {"origin_m": [-20, -20], "cell_m": 4.0, "elevations_m": [[0.0] * 11 for _ in range(11)]}
    with_terrain = render_known_suns(terrain_request([CYLINDER | {"base_m": [0, 0, 0], "height_m": 2.0}], flat, 0.0),
                                     SUNS[:3], tmp_path / "a")
    plain = render_known_suns(make_request(camera=CAMERA, scene={"objects": [CYLINDER | {"base_m": [0, 0, 0],
                                                                                           "height_m": 2.0}]}),
                              SUNS[:3], tmp_path / "b")
    for a, b in zip(with_terrain, plain):
        assert a.sum() > 50 and np.array_equal(a, b)


def test_a_hill_shadows_the_plane_beyond_it(tmp_path):
    """A raised plateau is a caster too: its shadow on the plane lies where height / tan(elevation) says."""
    n = 5
    plateau = {"origin_m": [-2.0, -2.0], "cell_m": 1.0, "elevations_m": [[1.0] * n for _ in range(n)]}
    # Low and from the south, so the plateau's south wall is in view (without walls one would
    # see the shadowed ground under the edge).
    cam = {"position_m": [1.0, -9.0, 2.5], "look_at_m": [0.0, 0.0, 0.5], "hfov_deg": 60, "width_px": 128,
           "height_px": 96}
    suns = [(45.0, 35.0), (315.0, 30.0)]
    req = make_request(camera=cam, scene={"ground": {"heightfield": plateau}, "objects": []})
    masks = render_known_suns(req, suns, tmp_path)
    # The same solid as a box: 4 × 4 m, 1 m high (the walls go down to the plane).
    box = make_request(camera=cam, scene={"objects": [{"type": "box", "center_m": [0, 0, 0.5], "size_m": [4, 4, 1]}]})
    refs = render_known_suns(box, suns, tmp_path / "box")
    for mask, ref in zip(masks, refs):
        assert ref.sum() > 100
        assert (mask != ref).sum() <= 0.01 * ref.sum()


def test_cells_split_south_west_to_north_east():
    """One cell with its north-east corner raised: the diagonal decides the surface."""
    from shadowgt.request import Heightfield

    hf = Heightfield.model_validate({"origin_m": [0.0, 0.0], "cell_m": 1.0, "elevations_m": [[0.0, 0.0], [0.0, 1.0]]})
    _, f = terrain_mesh(hf, 0.0, 0.1)
    surface = {frozenset(e) for t in f[:2] for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    assert frozenset((0, 3)) in surface and frozenset((1, 2)) not in surface  # p00–p11, not p10–p01
    # On (p00, p10, p11) z = y; on (p00, p11, p01) z = x; along the diagonal z = x = y.
    assert hf.height_at(0.75, 0.25) == pytest.approx(0.25)
    assert hf.height_at(0.25, 0.75) == pytest.approx(0.25)
    assert hf.height_at(0.5, 0.5) == pytest.approx(0.5)
    assert hf.height_at(1.5, 0.5) is None


def test_shadow_region_covers_terrain_casters():
    """The traced region includes the terrain's own shadows (its bounds are a caster)."""
    n = 5
    plateau = {"origin_m": [-2.0, -2.0], "cell_m": 1.0, "elevations_m": [[1.0] * n for _ in range(n)]}
    req = JobRequest.model_validate(make_request(scene={"ground": {"heightfield": plateau}, "objects": []}))
    casters = shadow_casters(req)
    assert len(casters) == 1
    np.testing.assert_allclose(casters[0][0], [-2, -2, 1.0])
    np.testing.assert_allclose(casters[0][1], [2, 2, 1.0])
    assert cast_shadow_region(camera_frame(req.camera), casters, sun_vector(90, 45), 0.0) is not None


def test_terrain_mesh_two_triangles_a_cell_and_closed_walls():
    grid, z_plane = plane_grid(half=2.0, cell=1.0)
    from shadowgt.request import Heightfield

    v, f = terrain_mesh(Heightfield.model_validate(grid), z_plane, 0.5)
    cells = 4 * 4
    loop = 4 * 4  # edge samples of a 5 × 5 grid
    assert len(f) == 2 * cells + 2 * loop
    assert len(v) == 25 + loop
    # Every top vertex lies on z = 0.1·x; the walls reach under the plane.
    np.testing.assert_allclose(v[:25, 2], SLOPE * v[:25, 0])
    assert np.all(v[25:, 2] == z_plane - 0.5)
    # Each grid edge on the boundary is used by exactly one surface triangle and one wall triangle.
    edges = {}
    for t in f:
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            edges[frozenset((a, b))] = edges.get(frozenset((a, b)), 0) + 1
    top_edges = [e for e in edges if max(e) < 25]
    assert all(edges[e] == 2 for e in top_edges)


def _errors(req) -> list[str]:
    with pytest.raises(ValidationError) as e:
        JobRequest.model_validate(req)
    return format_validation_errors(e.value)


HF = "scene.ground.heightfield"


@pytest.mark.parametrize("change, loc, reason", [
    (lambda g: g["elevations_m"][1].__setitem__(2, float("nan")), f"{HF}.elevations_m.1.2", "finite"),
    (lambda g: g["elevations_m"][0].__setitem__(0, float("inf")), f"{HF}.elevations_m.0.0", "finite"),
    (lambda g: g["elevations_m"][2].__setitem__(1, 1e309), f"{HF}.elevations_m.2.1", "finite"),
    (lambda g: g["elevations_m"][2].__setitem__(1, True), f"{HF}.elevations_m.2.1", "valid number"),
    (lambda g: g["elevations_m"][2].__setitem__(1, -1.0), f"{HF}.elevations_m.2.1", "below ground.z_m"),
    (lambda g: g["elevations_m"][1].pop(), f"{HF}.elevations_m.1", "columns"),
    (lambda g: g.__setitem__("elevations_m", [[0.0, 0.0]]), f"{HF}.elevations_m", "at least 2"),
    (lambda g: g.__setitem__("cell_m", 0.0), f"{HF}.cell_m", "greater than"),
    (lambda g: g.__setitem__("cell_m", 1e6), f"{HF}.cell_m", "within"),
    (lambda g: g.__setitem__("origin_m", [0.0, float("nan")]), f"{HF}.origin_m.1", "finite"),
])
def test_bad_heightfields_name_the_field(change, loc, reason):
    grid = {"origin_m": [-2.0, -2.0], "cell_m": 1.0, "elevations_m": [[0.0] * 4 for _ in range(4)]}
    change(grid)
    lines = _errors(make_request(scene={"ground": {"heightfield": grid}}))
    assert any(line.startswith(loc + ":") and reason in line for line in lines), lines


def test_heightfield_size_bounded():
    side = int(limits.MAX_HEIGHTFIELD_SAMPLES ** 0.5) + 1
    grid = {"origin_m": [0.0, 0.0], "cell_m": 1.0, "elevations_m": [[0.0] * side for _ in range(side)]}
    lines = _errors(make_request(scene={"ground": {"heightfield": grid}}))
    assert any(line.startswith(f"{HF}.elevations_m:") and "samples" in line for line in lines), lines


def test_camera_must_be_above_the_terrain():
    grid = {"origin_m": [-10.0, -10.0], "cell_m": 1.0, "elevations_m": [[3.0] * 21 for _ in range(21)]}
    lines = _errors(make_request(scene={"ground": {"heightfield": grid}}))  # the camera is 1.6 m up
    assert any(line.startswith("camera.position_m:") and "terrain" in line for line in lines), lines
