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
    """Where the scene stands on Earth."""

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
        return ZoneInfo(self.timezone)
