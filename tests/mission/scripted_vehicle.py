"""A small scripted MAVLink vehicle for link tests (the link is the subject, not the vehicle).

It speaks through pymavlink's own ``mavutil`` connection (a real, independent MAVLink client):
heartbeats, GLOBAL_POSITION_INT with ``time_boot_ms``, COMMAND_ACK, the vehicle side of the
mission upload protocol. ``drop_first`` lets a test lose requests to exercise retries.
"""

from __future__ import annotations

import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402


class ScriptedVehicle:
    def __init__(self, gcs_port: int, sysid: int, mav_type: int = mav.MAV_TYPE_QUADROTOR,
                 lat_deg: float = -35.0, lon_deg: float = 149.0, drop_first_commands: int = 0,
                 drop_first_mission_msgs: int = 0, refuse_command: int | None = None, rate_hz: float = 20.0):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=sysid,
                                               source_component=1, dialect="ardupilotmega")
        self.sysid, self.mav_type = sysid, mav_type
        self.lat_deg, self.lon_deg, self.rel_alt_m = lat_deg, lon_deg, 0.0
        self.custom_mode, self.armed = 0, False
        self.drop_commands = drop_first_commands
        self.drop_mission = drop_first_mission_msgs
        self.refuse_command = refuse_command
        self.rate_hz = rate_hz
        self.t0 = time.monotonic()
        self.received: list = []
        self.mission: list = []
        self.mission_expected = 0
        self.silent = False
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._tx, daemon=True), threading.Thread(target=self._rx, daemon=True)]
        for th in self._threads:
            th.start()

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self.t0) * 1000)

    def _tx(self):
        n = 0
        while not self._stop.wait(1.0 / self.rate_hz):
            if self.silent:
                continue
            m = self.conn.mav
            if n % int(self.rate_hz / 4 or 1) == 0:
                base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                m.heartbeat_send(self.mav_type, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.custom_mode,
                                 mav.MAV_STATE_ACTIVE)
            m.global_position_int_send(self._boot_ms(), int(self.lat_deg * 1e7), int(self.lon_deg * 1e7),
                                       int((584 + self.rel_alt_m) * 1000), int(self.rel_alt_m * 1000),
                                       100, 200, -50, 9000)
            m.sys_status_send(0, 0, 0, 500, 12000, 1000, 87, 0, 0, 0, 0, 0, 0)
            n += 1

    def _rx(self):
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.received.append(msg)
            tgt = getattr(msg, "target_system", self.sysid)
            if tgt not in (0, self.sysid):
                continue
            t = msg.get_type()
            if t == "COMMAND_LONG":
                self._on_command(msg)
            elif t == "MISSION_COUNT":
                if self._drop_mission():
                    continue
                self.mission, self.mission_expected = [], msg.count
                self._request(0, msg)
            elif t == "MISSION_ITEM_INT":
                if self._drop_mission():
                    continue
                if msg.seq == len(self.mission):
                    self.mission.append(msg)
                if len(self.mission) == self.mission_expected:
                    self.conn.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(),
                                                   mav.MAV_MISSION_ACCEPTED, 0)
                else:
                    self._request(len(self.mission), msg)

    def _drop_mission(self) -> bool:
        if self.drop_mission > 0:
            self.drop_mission -= 1
            return True
        return False

    def _request(self, seq, msg):
        self.conn.mav.mission_request_int_send(msg.get_srcSystem(), msg.get_srcComponent(), seq, 0)

    def _on_command(self, msg):
        if self.drop_commands > 0:
            self.drop_commands -= 1
            return
        result = mav.MAV_RESULT_ACCEPTED
        if msg.command == self.refuse_command:
            result = mav.MAV_RESULT_DENIED
        elif msg.command == mav.MAV_CMD_DO_SET_MODE:
            self.custom_mode = int(msg.param2)
        elif msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 > 0.5
        self.conn.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def close(self):
        self._stop.set()
        for th in self._threads:
            th.join(timeout=1.0)
        self.conn.close()
