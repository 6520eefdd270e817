"""Claim: the difference mask thresholds the drop in the *largest* channel (docs/outputs.md#masks,
``output.mask_method: "difference"``, ``output.threshold`` in linear light).

A cast shadow on flat ground of albedo ``a`` (per channel) removes the direct sun, ``a · 0.8 · sin h``
with the default lighting (sun 0.8, sky 0.2 in both renders): the largest channel's drop is
``max(a) · 0.8 · sin h``. On a strongly coloured ground that is far above the mean channel's (or any
other channel's) drop, so explicit thresholds between them tell the rule apart: the mask is the
analytic cast shadow (:func:`tests.analytic.reference_masks`) where ``max(a) · 0.8 · sin h`` exceeds the
threshold, and empty where it does not. The default threshold (half the darkest surface's drop) passes
with any of those rules, so every case here gives its threshold.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shadowgt import settings as cfg
from tests.analytic import assert_exact_mask, reference_masks
from tests.conftest import make_request, render_known_suns

CAMERA = {"position_m": [1.0, -7.0, 4.0], "look_at_m": [0.5, 0.0, 0.3], "hfov_deg": 55, "width_px": 128,
          "height_px": 96}
# Sun 30° up, then 25°: on albedo 0.9 the drop is 0.360, then 0.304; on 0.1 it is 0.040, then 0.034.
SUNS = [(260.0, 30.0), (100.0, 25.0)]
RED, GREEN, BLUE = [0.9, 0.1, 0.1], [0.1, 0.9, 0.1], [0.1, 0.1, 0.9]


def drop(color: list[float], elevation_deg: float) -> np.ndarray:
    """The direct sun a cast shadow removes from flat ground of this colour, per channel (linear)."""
    return np.asarray(color) * cfg.SUN_INTENSITY * math.sin(math.radians(elevation_deg))


def difference_masks(color: list[float], threshold: float, tmp_path) -> list[np.ndarray]:
    # The post is the ground's colour: shadows it casts on the ground are the only cast shadows in view.
    post = {"type": "cylinder", "base_m": [0.0, 0.0, 0.0], "radius_m": 0.3, "height_m": 1.5, "color": color}
    req = make_request(camera=CAMERA, scene={"ground": {"color": color}, "objects": [post]},
                       output={"mask_method": "difference", "threshold": threshold, "images": False})
    return render_known_suns(req, SUNS, tmp_path), post


@pytest.mark.parametrize("color, threshold", [
    (RED, 0.2), (GREEN, 0.2), (BLUE, 0.2),  # above the mean channel's drop (0.147, 0.124), below the largest's
    (RED, 0.33),                            # between the two suns' largest drops: the first sun's shadow only
    (RED, 0.38),                            # above both: no shadow at all
], ids=["red-0.2", "green-0.2", "blue-0.2", "red-0.33", "red-0.38"])
def test_explicit_thresholds_on_a_coloured_ground_take_the_largest_channel(color, threshold, tmp_path):
    masks, post = difference_masks(color, threshold, tmp_path)
    for sun, mask in zip(SUNS, masks):
        d = drop(color, sun[1])
        assert abs(d.max() - threshold) > 0.02 and abs(d.mean() - threshold) > 0.02, "no near-ties in this test"
        ref, sil = reference_masks(CAMERA, [post], *sun)
        assert ref.sum() > 100, sun
        if d.max() > threshold:
            assert_exact_mask(mask, ref, sil, f"colour {color}, threshold {threshold}, sun {sun}")
        else:
            assert not mask.any(), (f"colour {color}, threshold {threshold}, sun {sun}: the largest drop "
                                    f"{d.max():.3f} is under the threshold, yet {int(mask.sum())} shadow pixels")
    # The case the issue names: a channel average would find no shadow at all at 0.2 on these grounds.
    if threshold == 0.2:
        assert all(drop(color, el).mean() < threshold for _, el in SUNS)
