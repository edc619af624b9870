"""Mission-item helper shared by the flight tests (ENU metres -> MISSION_ITEM_INT fields)."""

from __future__ import annotations

from contracts.vehicle import MissionItem


def wp(frame, seq, cmd, e=0.0, n=0.0, alt=0.0, **kw) -> MissionItem:
    """A mission item at ENU ``(e, n)``; ``(0, 0)`` leaves lat/lon zero (item 0 = home style)."""
    if e == 0.0 and n == 0.0:
        x = y = 0
    else:
        lat, lon, _ = frame.to_latlon(e, n)
        x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
    return MissionItem(seq=seq, command=cmd, x=x, y=y, z=alt, **kw)
