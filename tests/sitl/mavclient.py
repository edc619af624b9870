"""A small pymavlink ground-station client and a lossy UDP relay, for the SITL protocol tests.

The client is written against the MAVLink specification (mission/parameter/command protocols with
their retries), independently of ``sitl.mavlink_vehicle``, so that it checks the endpoint rather
than mirroring it.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np

from contracts.dialect import mavlink as mav
from contracts.dialect import mavutil_connection
from contracts.vehicle import MissionItem

__all__ = ["Client", "LossyRelay", "SitlThread", "free_port"]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port the OS says is free on 127.0.0.1 right now (tests/conftest.py's, importable by name)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """pymavlink ``udpin`` listener on ``port`` acting as a GCS with ``sysid``/``compid``."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190):
        self.conn = mavutil_connection(f"udpin:127.0.0.1:{port}", source_system=sysid, source_component=compid)
        self.sysid, self.compid = sysid, compid

    def close(self):
        self.conn.close()

    def recv(self, types, timeout: float = 2.0, cond=None, src: int | None = None):
        """Next message of ``types`` (from system ``src`` if given) satisfying ``cond``, or None."""
        t_end = time.monotonic() + timeout
        types = [types] if isinstance(types, str) else list(types)
        while time.monotonic() < t_end:
            m = self.conn.recv_match(type=types, blocking=True, timeout=max(t_end - time.monotonic(), 0.01))
            if m is None:
                continue
            if src is not None and m.get_srcSystem() != src:
                continue
            if cond is None or cond(m):
                return m
        return None

    def wait_heartbeat(self, sysid: int, timeout: float = 5.0):
        return self.recv("HEARTBEAT", timeout, src=sysid)

    def command(self, sysid: int, cmd: int, *params, timeout: float = 1.0, tries: int = 5):
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(tries):
            self.conn.mav.command_long_send(sysid, 1, cmd, 0, *p)
            ack = self.recv("COMMAND_ACK", timeout, cond=lambda m: m.command == cmd, src=sysid)
            if ack is not None:
                return ack
        return None

    def set_mode(self, sysid: int, custom_mode: int):
        return self.command(sysid, mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)

    def param_set(self, sysid: int, name: str, value: float, timeout: float = 1.0, tries: int = 5):
        for _ in range(tries):
            self.conn.mav.param_set_send(sysid, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32)
            m = self.recv("PARAM_VALUE", timeout, cond=lambda m: m.param_id == name, src=sysid)
            if m is not None:
                return m
        return None

    def param_list(self, sysid: int, timeout: float = 10.0) -> dict:
        """All parameters, re-requesting missing indices by index (as MAVProxy does)."""
        self.conn.mav.param_request_list_send(sysid, 1)
        got, count = {}, None
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            m = self.recv("PARAM_VALUE", 0.5, src=sysid)
            if m is not None:
                count = m.param_count
                got[m.param_index] = (m.param_id, m.param_value, m.param_type, m.param_count)
            elif count is not None:
                for idx in set(range(count)) - set(got):
                    self.conn.mav.param_request_read_send(sysid, 1, b"", idx)
            if count is not None and len(got) == count:
                break
        return got

    def upload_mission(self, sysid: int, items: list[MissionItem], timeout: float = 30.0, resend_s: float = 0.4):
        """Upload ``items`` (seq 0 = home); returns the final MISSION_ACK type (None on timeout)."""
        self.conn.mav.mission_count_send(sysid, 1, len(items), 0)
        t_end = time.monotonic() + timeout
        last_sent = None
        while time.monotonic() < t_end:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], resend_s, src=sysid)
            if m is None:  # lost in either direction: repeat what we last said
                if last_sent is None:
                    self.conn.mav.mission_count_send(sysid, 1, len(items), 0)
                else:
                    self._send_item(sysid, items[last_sent])
                continue
            if m.get_type() == "MISSION_ACK":
                if m.target_system == self.sysid:
                    return m.type
                continue
            if m.target_system != self.sysid or not 0 <= m.seq < len(items):
                continue
            last_sent = m.seq
            self._send_item(sysid, items[m.seq])
        return None

    def _send_item(self, sysid: int, it: MissionItem):
        self.conn.mav.mission_item_int_send(sysid, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                            it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0)

    def download_mission(self, sysid: int, timeout: float = 20.0, resend_s: float = 0.4):
        """List of MISSION_ITEM_INT messages (None on timeout)."""
        t_end = time.monotonic() + timeout
        count = None
        while count is None and time.monotonic() < t_end:
            self.conn.mav.mission_request_list_send(sysid, 1, 0)
            m = self.recv("MISSION_COUNT", resend_s, src=sysid)
            count = None if m is None else m.count
        items = {}
        while count is not None and len(items) < count and time.monotonic() < t_end:
            seq = min(set(range(count)) - set(items))
            self.conn.mav.mission_request_int_send(sysid, 1, seq, 0)
            m = self.recv("MISSION_ITEM_INT", resend_s, cond=lambda m, s=seq: m.seq == s, src=sysid)
            if m is not None:
                items[seq] = m
        if count is None or len(items) < count:
            return None
        self.conn.mav.mission_ack_send(sysid, 1, mav.MAV_MISSION_ACCEPTED, 0)
        return [items[i] for i in range(count)]


class LossyRelay:
    """Forwards UDP between vehicles and a client, dropping each datagram with ``p_drop``.

    Like a radio link to a whole team: the client's datagrams go to every vehicle heard so far
    (each copy dropped independently), and the vehicles ignore what is not addressed to them. (A
    single "last vehicle heard" address sent the client's packets to the wrong vehicle about half
    the time with two vehicles on the link, which made the lossy-upload test flaky.)
    """

    def __init__(self, client_port: int, p_drop: float = 0.2, seed: int = 0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.client = ("127.0.0.1", client_port)
        self.vehicles: list = []  # every vehicle address heard, in order
        self.p_drop = p_drop
        self.rng = np.random.default_rng(seed)
        self.n_forwarded = 0
        self.n_dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            if addr != self.client:
                if addr not in self.vehicles:
                    self.vehicles.append(addr)
                dsts = [self.client]
            else:
                dsts = list(self.vehicles)
            for dst in dsts:
                if self.rng.uniform() < self.p_drop:
                    self.n_dropped += 1
                    continue
                self.n_forwarded += 1
                try:
                    self.sock.sendto(data, dst)
                except OSError:
                    pass

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


class SitlThread:
    """Runs a :class:`sitl.runner.SitlRunner` in a background thread (tests only)."""

    def __init__(self, runner):
        self.runner = runner
        self.error = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        try:
            self.runner.run()
        except BaseException as exc:  # surfaced by stop()
            self.error = exc

    def __enter__(self):
        self._thread.start()
        return self.runner

    def __exit__(self, *exc):
        self.runner.stop_event.set()
        self._thread.join(10.0)
        self.runner.close()
        if self.error is not None:
            raise self.error
