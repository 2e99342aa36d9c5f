"""Local NED <-> geodetic conversion around the mission origin.

Flat-earth (tangent-plane) approximation with the WGS-84 meridian and prime-vertical
radii of curvature at the origin (Fossen, *Handbook of Marine Craft Hydrodynamics and
Motion Control*, 2011, sec. 2.4). Over the few kilometres of an AUV mission its error is
millimetres, far below anything the vehicles resolve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_A = 6378137.0  # WGS-84 semi-major axis, m
_E2 = 6.69437999014e-3  # WGS-84 first eccentricity squared


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the local NED frame. ``alt`` is metres above the sea surface."""

    lat: float
    lon: float
    alt: float = 0.0

    def _radii(self) -> tuple[float, float]:
        s = math.sin(math.radians(self.lat))
        d = 1.0 - _E2 * s * s
        r_n = _A / math.sqrt(d)  # prime vertical
        r_m = r_n * (1.0 - _E2) / d  # meridian
        return r_m, r_n

    def to_geodetic(self, north: float, east: float, down: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m; negative below the surface) of a local NED point."""
        r_m, r_n = self._radii()
        lat = self.lat + math.degrees(north / r_m)
        lon = self.lon + math.degrees(east / (r_n * math.cos(math.radians(self.lat))))
        return lat, lon, self.alt - down

    def to_ned(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """Local NED of a geodetic point; ``alt`` in metres, negative below the surface."""
        r_m, r_n = self._radii()
        north = math.radians(lat - self.lat) * r_m
        east = math.radians(lon - self.lon) * r_n * math.cos(math.radians(self.lat))
        return north, east, self.alt - alt
