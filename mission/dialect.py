"""The MAVLink 2 dialect the ground station speaks: the SITL's firefight dialect when present.

``sitl/dialect/`` extends ardupilotmega with FIRE_DETECTION; a ground station talking to real
ArduPilot vehicles needs nothing else. Falling back to plain ardupilotmega keeps the link usable
(only the detection messages are then unknown and counted as bad data).
"""

from __future__ import annotations

__all__ = ["mavlink", "HAS_FIRE_DETECTION"]

try:  # the SITL's generated module (ardupilotmega + FIRE_DETECTION)
    from sitl.dialect import mavlink
except ImportError:  # pragma: no cover - depends on what sitl ships
    mavlink = None
if mavlink is None:  # pragma: no cover
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

HAS_FIRE_DETECTION = hasattr(mavlink, "MAVLINK_MSG_ID_FIRE_DETECTION")
