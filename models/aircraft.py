"""Fixed-wing and drop geometry, written once: turn radius, holding radius, retardant throw, footprint.

The SITL's tanker autopilot flies with these, the planner bounds its routes with them and the
ground station places releases and estimates where retardant landed with them, so the three
cannot disagree (docs/FLIGHT.md derives each model; tests/models pins them).

Conventions: ENU metres, track/heading ``rad`` measured from north towards east, so a ground
velocity ``(ve, vn)`` has track ``atan2(ve, vn)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DropFootprint",
    "G_M_S2",
    "RETARDANT_DRAG_TAU_S",
    "turn_radius_m",
    "turn_rate_rad_s",
    "holding_radius_m",
    "retardant_throw_m",
    "release_point",
    "drop_footprint",
    "HOLDING_RADIUS_FLOOR_M",
    "MIN_TRACK_SPEED_M_S",
]

G_M_S2 = 9.80665

#: Horizontal retardant velocity decays with this time constant after release (aerodynamic
#: break-up of the liquid); see :func:`retardant_throw_m`.
RETARDANT_DRAG_TAU_S = 1.2

#: ArduPlane's default loiter radius floor as the SITL sets WP_LOITER_RAD (m).
HOLDING_RADIUS_FLOOR_M = 600.0


@dataclass(frozen=True)
class DropFootprint:
    """An oriented rectangle on the ground (retardant line along the tanker's track)."""

    center_e_m: float
    center_n_m: float
    heading_rad: float  # track direction, from north towards east
    length_m: float  # along track
    width_m: float  # across track

    def contains(self, xy: np.ndarray) -> np.ndarray:
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        d = xy - np.array([self.center_e_m, self.center_n_m])
        along = d[:, 0] * math.sin(self.heading_rad) + d[:, 1] * math.cos(self.heading_rad)
        across = d[:, 0] * math.cos(self.heading_rad) - d[:, 1] * math.sin(self.heading_rad)
        return (np.abs(along) <= self.length_m / 2) & (np.abs(across) <= self.width_m / 2)



def turn_radius_m(speed_m_s: float, bank_deg: float) -> float:
    """Coordinated level turn: ``R = v^2 / (g tan(bank))``."""
    return speed_m_s * speed_m_s / (G_M_S2 * math.tan(math.radians(bank_deg)))


def turn_rate_rad_s(speed_m_s: float, bank_deg: float) -> float:
    """Coordinated level turn: ``omega = g tan(bank) / v``."""
    return G_M_S2 * math.tan(math.radians(bank_deg)) / speed_m_s


def holding_radius_m(cruise_speed_m_s: float, bank_deg: float) -> float:
    """The loiter circle a tanker holds on (the SITL's WP_LOITER_RAD): 600 m, or 15 % above the
    minimum turn radius at cruise rounded up to 10 m, if that is larger (a loiter flown at the
    bank limit has no margin for wind)."""
    r_min = turn_radius_m(cruise_speed_m_s, bank_deg)
    return float(max(HOLDING_RADIUS_FLOOR_M, math.ceil(1.15 * r_min / 10.0) * 10.0))


def retardant_throw_m(groundspeed_m_s: float, height_m: float, tau_s: float = RETARDANT_DRAG_TAU_S) -> float:
    """How far ahead of the release point the retardant lands (centre of the line).

    Simple model, deliberately: vertical fall as in vacuum (``t = sqrt(2 h / g)``), horizontal
    velocity decaying as ``v exp(-t / tau)``, so the throw is ``v tau (1 - exp(-t / tau))``.
    At 60 m/s from 120 m this is ~66 m (vacuum would say ~300 m; real drops land far shorter
    because the load breaks up into droplets within a second or two).
    """
    t_fall = math.sqrt(2.0 * max(height_m, 0.0) / G_M_S2)
    return groundspeed_m_s * tau_s * (1.0 - math.exp(-t_fall / tau_s))


def release_point(target_e_m: float, target_n_m: float, track_rad: float, groundspeed_m_s: float,
                  height_m: float) -> tuple[float, float]:
    """Where to release so that the retardant line is centred on the target (for mission planners:
    put the DO_SET_SERVO right after a waypoint here, with a small acceptance radius)."""
    throw = retardant_throw_m(groundspeed_m_s, height_m)
    return target_e_m - throw * math.sin(track_rad), target_n_m - throw * math.cos(track_rad)


#: Below this ground speed the ground track is undefined (hover, a bad report).
MIN_TRACK_SPEED_M_S = 0.5


def drop_footprint(e_m, n_m, height_m, ve_m_s, vn_m_s, length_m, width_m,
                   fallback_track_rad: float = 0.0) -> DropFootprint:
    """The retardant line of a release at ``(e, n)``, ``height_m`` above ground, moving at ``v``.

    Below ``MIN_TRACK_SPEED_M_S`` the track is ``fallback_track_rad`` (the SITL has no better
    guess than north; the ground station passes the vehicle's reported heading)."""
    gs = math.hypot(ve_m_s, vn_m_s)
    track = math.atan2(ve_m_s, vn_m_s) if gs > MIN_TRACK_SPEED_M_S else float(fallback_track_rad)
    throw = retardant_throw_m(gs, height_m)
    return DropFootprint(
        center_e_m=e_m + throw * math.sin(track),
        center_n_m=n_m + throw * math.cos(track),
        heading_rad=track,
        length_m=length_m,
        width_m=width_m,
    )
