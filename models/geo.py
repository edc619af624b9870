"""ENU metres <-> WGS84 lat/lon around the scenario home: the only place coordinates change.

A local tangent plane on the WGS84 ellipsoid (meridian and prime-vertical radii at the home
latitude). Over the few kilometres a mission spans the error is well below a metre, far
smaller than GPS noise; inside the project everything is ENU and only the MAVLink and
Foxglove edges call these functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["LocalFrame"]

_A = 6378137.0  # WGS84 semi-major axis, m
_E2 = 6.69437999014e-3  # WGS84 first eccentricity squared


@dataclass(frozen=True)
class LocalFrame:
    """ENU frame with origin at ``(lat0_deg, lon0_deg, alt0_m)`` (altitude AMSL)."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float = 0.0

    @classmethod
    def from_site(cls, site) -> LocalFrame:
        return cls(site.home_lat_deg, site.home_lon_deg, site.home_alt_m)

    @property
    def _radii(self) -> tuple[float, float]:
        s = math.sin(math.radians(self.lat0_deg))
        w = math.sqrt(1.0 - _E2 * s * s)
        r_n = _A * (1.0 - _E2) / w**3  # meridian radius of curvature
        r_e = _A / w  # prime vertical radius
        return r_n, r_e * math.cos(math.radians(self.lat0_deg))

    def to_latlon(self, e_m: float, n_m: float, u_m: float = 0.0) -> tuple[float, float, float]:
        """ENU metres -> (lat_deg, lon_deg, alt_amsl_m)."""
        r_n, r_e = self._radii
        return (
            self.lat0_deg + math.degrees(n_m / r_n),
            self.lon0_deg + math.degrees(e_m / r_e),
            self.alt0_m + u_m,
        )

    def to_enu(self, lat_deg: float, lon_deg: float, alt_amsl_m: float | None = None) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) -> ENU metres (u = 0 when no altitude is given)."""
        r_n, r_e = self._radii
        e = math.radians(lon_deg - self.lon0_deg) * r_e
        n = math.radians(lat_deg - self.lat0_deg) * r_n
        u = 0.0 if alt_amsl_m is None else alt_amsl_m - self.alt0_m
        return e, n, u
