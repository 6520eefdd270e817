"""Claim: heightfield rows run north, columns east (docs/scenes.md, CONTRACT.md ``scene.ground.heightfield``).

Row ``r``, column ``k`` of ``elevations_m`` is the height at ``(x0 + k·cell, y0 + r·cell)``.
``tests/test_terrain.py`` only renders grids that are constant along y, where rows running
south (or rows and columns swapped on a square grid that slopes east) render the same. Here the
grid is a plane tilted north, and tilted north-east, rendered by POV-Ray under known suns and
compared pixel by pixel with the analytic ray cast over the tilted plane
(:func:`tests.analytic.reference_masks_inclined`); the same plane with its rows read the other
way is a clearly different mask, so the test can tell the two apart.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from shadowgt import JobRequest
from tests.analytic import assert_exact_mask, iou, reference_masks_inclined
from tests.conftest import make_request, render_known_suns

CAMERA = {"position_m": [0.0, -8.0, 6.0], "look_at_m": [0.0, 0.0, 0.0], "hfov_deg": 50,
          "width_px": 160, "height_px": 120}
# Both buried below the plane where they stand (the slopes lift the ground by at most 0.25 m under them).
OBJECTS = [
    {"type": "cylinder", "base_m": [0.0, 0.0, -0.4], "radius_m": 0.5, "height_m": 2.4},
    {"type": "box", "center_m": [1.6, 1.2, 0.35], "size_m": [0.8, 0.6, 1.5], "yaw_deg": 20.0},
]
# High enough suns that the plane never shades itself or the objects; from every quarter.
SUNS = [(200.0, 45.0), (100.0, 35.0), (300.0, 40.0), (20.0, 60.0)]
HALF, CELL, Z_PLANE = 20.0, 2.0, -6.0


def tilted_grid(sx: float, sy: float) -> dict:
    """The plane ``z = sx·x + sy·y`` sampled as the docs say: row r at y0 + r·cell (north), column k at x0 + k·cell."""
    n = int(round(2 * HALF / CELL)) + 1
    xs = -HALF + CELL * np.arange(n)
    ys = -HALF + CELL * np.arange(n)
    return {"origin_m": [-HALF, -HALF], "cell_m": CELL,
            "elevations_m": [[float(sx * x + sy * y) for x in xs] for y in ys]}


def request_on(grid: dict) -> dict:
    return make_request(camera=CAMERA, scene={"ground": {"color": [0.6, 0.6, 0.6], "z_m": Z_PLANE, "heightfield": grid},
                                              "objects": OBJECTS})


@pytest.mark.parametrize("slope", [(0.0, 0.12), (0.08, 0.1), (0.12, 0.0)],
                         ids=["north", "north-east", "east"])
def test_a_tilted_heightfield_casts_the_analytic_shadow(slope, tmp_path):
    """A plane tilted north (and north-east, and east) as a heightfield: every frame's mask is the analytic
    ray cast over that plane but for a few pixel-centre ties on edges."""
    sx, sy = slope
    masks = render_known_suns(request_on(tilted_grid(sx, sy)), SUNS, tmp_path)
    other_way = []
    for sun, mask in zip(SUNS, masks):
        ref, sil = reference_masks_inclined(CAMERA, OBJECTS, *sun, slope=(sx, sy))
        assert ref.sum() > 100, sun
        # The grid read with its rows running south is the plane tilted the other way; with rows and
        # columns swapped, tilted north instead of east: masks that differ clearly from these.
        wrong_way = (sx, -sy) if sy else (0.0, sx)
        other_way.append(iou(reference_masks_inclined(CAMERA, OBJECTS, *sun, slope=wrong_way)[0], ref))
        assert iou(mask, ref) >= 0.995, f"sun {sun}: IoU {iou(mask, ref):.5f} with the analytic shadow"
        assert_exact_mask(mask, ref, sil, f"slope {slope}, sun {sun}")
    assert min(other_way) < 0.7, f"the test cannot tell the rows' direction apart: IoU {other_way}"


def test_the_camera_check_reads_rows_northwards():
    """The camera must be above the terrain: a grid rising 1 m a metre to the north (0 m on its south edge,
    y = -20) is 35 m high at y = 15, so a camera 10 m up there is under it (422); at y = -15 it is 5 m high."""
    grid = {"origin_m": [-20.0, -20.0], "cell_m": 10.0,
            "elevations_m": [[float(20 + y)] * 5 for y in (-20, -10, 0, 10, 20)]}
    scene = {"ground": {"heightfield": grid}, "objects": []}
    JobRequest.model_validate(make_request(camera={"position_m": [0.0, -15.0, 10.0], "look_at_m": [0.0, 0.0, 0.0]},
                                           scene=scene))
    with pytest.raises(ValidationError, match="above the terrain"):
        JobRequest.model_validate(make_request(camera={"position_m": [0.0, 15.0, 10.0], "look_at_m": [0.0, 0.0, 0.0]},
                                               scene=scene))
