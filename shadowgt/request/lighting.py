"""How the images are lit: ``scene.lighting`` (masks never depend on it)."""

from __future__ import annotations

from enum import Enum

from pydantic import Field

from shadowgt.request.base import Number, _Strict


class LightingModel(str, Enum):
    default = "default"
    clear_sky = "clear_sky"


class Lighting(_Strict):
    """How the images are lit (masks never depend on it).

    Attributes
    ----------
    model : {"default", "clear_sky"}, default "default"
        ``"default"``: sun 0.8 and sky 0.2 at every frame. ``"clear_sky"``: the
        sun in proportion to the direct normal irradiance (DNI) and the sky to
        the diffuse horizontal irradiance (DHI) of pvlib's Ineichen clear sky
        at each frame's time and place, with one exposure for the whole
        sequence (a frame at dusk is darker than one at noon).
    linke_turbidity : float, optional
        With ``"clear_sky"``: the Linke turbidity, in (0, 10]; null takes
        pvlib's monthly climatology at the place.
    """

    model: LightingModel = Field(
        default=LightingModel.default,
        description='"default": sun 0.8 and sky 0.2 at every frame; "clear_sky": the sun ∝ DNI and the sky ∝ DHI of '
                    "pvlib's Ineichen clear sky at each frame's time and place, one exposure for the sequence")
    linke_turbidity: Number | None = Field(
        default=None, gt=0.0, le=10.0,
        description="clear_sky: Linke turbidity; null takes pvlib's monthly climatology at the place")
