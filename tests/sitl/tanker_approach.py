"""The demo tanker flying back to its staging point: the geometry the start-pose tests share."""

from __future__ import annotations

import math

from models.aircraft import holding_radius_m, turn_radius_m
from policy.dispatch import staging_point

APPROACH_M = 2500.0  # how far out the tanker starts


def approach(sc, bearing_deg: float):
    """``(staging, loiter radius, "near" radius = 2 turn radii, start point, start heading deg)`` of
    tanker 0 of 2 starting ``APPROACH_M`` out on ``bearing_deg`` (from its staging point), heading home."""
    tk = sc.tankers
    staging = staging_point(sc, 0, 2)
    hold = holding_radius_m(tk.cruise_speed_m_s, tk.bank_max_deg)
    near = 2.0 * turn_radius_m(tk.cruise_speed_m_s, tk.bank_max_deg)
    b = math.radians(bearing_deg)
    start = (staging[0] + APPROACH_M * math.sin(b), staging[1] + APPROACH_M * math.cos(b))
    return staging, hold, near, start, (bearing_deg + 180.0) % 360.0
