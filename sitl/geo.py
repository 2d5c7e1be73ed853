"""Local NED position <-> latitude/longitude: the azimuthal-equidistant projection of PX4's geo
library (`map_projection_project` / `map_projection_reproject`, radius of the Earth 6,371,000 m).

x is north and y east in metres from the reference (home); latitudes and longitudes in degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6371000.0


@dataclass(frozen=True)
class MapProjection:
    lat0_deg: float
    lon0_deg: float

    def __post_init__(self):
        lat0 = math.radians(self.lat0_deg)
        object.__setattr__(self, "_lat0", lat0)
        object.__setattr__(self, "_lon0", math.radians(self.lon0_deg))
        object.__setattr__(self, "_sin0", math.sin(lat0))
        object.__setattr__(self, "_cos0", math.cos(lat0))

    def reproject(self, x_north_m: float, y_east_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of the point x north, y east of the reference."""
        xr = x_north_m / EARTH_RADIUS_M
        yr = y_east_m / EARTH_RADIUS_M
        c = math.sqrt(xr * xr + yr * yr)
        if c == 0.0:
            return self.lat0_deg, self.lon0_deg
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(max(-1.0, min(1.0, cos_c * self._sin0 + xr * sin_c * self._cos0 / c)))
        lon = self._lon0 + math.atan2(yr * sin_c, c * self._cos0 * cos_c - xr * self._sin0 * sin_c)
        return math.degrees(lat), math.degrees(lon)

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(x_north_m, y_east_m) of a latitude and longitude."""
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_dlon = math.cos(lon - self._lon0)
        arg = max(-1.0, min(1.0, self._sin0 * sin_lat + self._cos0 * cos_lat * cos_dlon))
        c = math.acos(arg)
        k = c / math.sin(c) if c > 0.0 else 1.0
        x = k * (self._cos0 * sin_lat - self._sin0 * cos_lat * cos_dlon) * EARTH_RADIUS_M
        y = k * cos_lat * math.sin(lon - self._lon0) * EARTH_RADIUS_M
        return x, y


@dataclass(frozen=True)
class Home:
    """The home position: latitude, longitude (deg) and altitude above mean sea level (m)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    @property
    def projection(self) -> MapProjection:
        return MapProjection(self.lat_deg, self.lon_deg)
