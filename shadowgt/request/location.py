"""Where the scene stands on Earth: ``location`` (coordinates, time zone, north, air)."""

from __future__ import annotations

from enum import Enum
from functools import lru_cache
from zoneinfo import ZoneInfo, available_timezones

from pydantic import Field, field_validator

from shadowgt.request.base import Number, _Strict


class NorthReference(str, Enum):
    true = "true"
    magnetic = "magnetic"


@lru_cache(maxsize=1)
def _iana_zones() -> frozenset[str]:
    return frozenset(available_timezones())


class Location(_Strict):
    """Where the scene stands on Earth.

    Attributes
    ----------
    latitude_deg : float
        Geodetic latitude in degrees, north-positive (south is negative), in [-90, 90].
    longitude_deg : float
        Longitude in degrees, east-positive (west is negative), in [-180, 180].
    elevation_m : float, default 0
        Height above sea level in metres, in [-1000, 10000]; sets the default air pressure.
    timezone : str
        IANA time zone name, e.g. ``"America/Mexico_City"``: the zone of the
        request's times without a UTC offset and of each frame's local time.
        A zone that does not match the coordinates is a warning, not an error.
    north_reference : {"true", "magnetic"}, default "true"
        Where the scene's +y axis points. ``"magnetic"``: to magnetic north, so
        the sun's azimuth is turned by the magnetic declination at the place and
        date (World Magnetic Model; the dates must lie in the years it covers).
    pressure_pa : float, optional
        Air pressure in pascals, in (10000, 120000), for the refraction of the
        sun's apparent elevation; default from ``elevation_m``
        (``pvlib.atmosphere.alt2pres``).
    temperature_c : float, optional
        Air temperature in degrees Celsius, in [-90, 60], for the refraction;
        default 12 °C.

    Notes
    -----
    The scene's origin (ENU ``[0, 0, 0]``) is this point; the sun is located
    there at every frame (NREL's SPA through pvlib) and ``buildings`` footprints
    are converted to metres around it.
    """

    latitude_deg: Number = Field(ge=-90.0, le=90.0, description="degrees, north-positive")
    longitude_deg: Number = Field(ge=-180.0, le=180.0, description="degrees, east-positive")
    elevation_m: Number = Field(default=0.0, ge=-1000.0, le=10000.0, description="metres above sea level")
    timezone: str = Field(description="IANA time zone name, e.g. America/Mexico_City")
    north_reference: NorthReference = NorthReference.true
    pressure_pa: Number | None = Field(
        default=None, gt=10000.0, lt=120000.0, description="air pressure (Pa); default from elevation"
    )
    temperature_c: Number | None = Field(
        default=None, ge=-90.0, le=60.0, description="air temperature (°C); default 12 °C"
    )

    @field_validator("timezone")
    @classmethod
    def _known_zone(cls, v: str) -> str:
        if v not in _iana_zones():
            raise ValueError(f"unknown IANA time zone {v[:64]!r}")
        return v

    @property
    def zone(self) -> ZoneInfo:
        """``timezone`` as a :class:`zoneinfo.ZoneInfo`."""
        return ZoneInfo(self.timezone)
