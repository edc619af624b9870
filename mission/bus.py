"""The Zenoh bus: JSON samples under ``firefight/**`` (keys in :mod:`mission.topics`).

Peer mode, listening on ``tcp/127.0.0.1:7447`` by default so an outside tool can connect
straight to the ground station without a router; ``connect`` joins an existing router or peer.
Multicast scouting stays off: every endpoint is explicit, which keeps test runs on their own
ports from discovering each other.
"""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Callable

import zenoh

from .jsonenc import dumps

__all__ = ["Bus", "BusError", "DEFAULT_LISTEN", "zenoh_config"]

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


class BusError(RuntimeError):
    """The Zenoh session could not be opened (bad or busy endpoint)."""


def zenoh_config(listen: list[str] | None = None, connect: list[str] | None = None) -> zenoh.Config:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen or [])))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
    return cfg


class Bus:
    """One Zenoh session; ``publish`` JSON objects, ``subscribe`` to decoded ones.

    ``background=True``: ``publish`` only queues; a publisher thread encodes and puts. A Zenoh put
    from the mission loop took up to 175 ms on a loaded machine (the GIL handed back late), which
    the decision latency must not pay.
    """

    def __init__(self, listen: list[str] | None = None, connect: list[str] | None = None,
                 background: bool = False):
        listen = [DEFAULT_LISTEN] if listen is None else listen
        for ep in list(listen) + list(connect or []):
            if not isinstance(ep, str) or "/" not in ep:
                raise BusError(f"bad Zenoh endpoint {ep!r} (expected e.g. tcp/127.0.0.1:7447)")
        try:
            self.session = zenoh.open(zenoh_config(listen, connect))
        except Exception as exc:  # noqa: BLE001 - zenoh raises ZError with the reason
            raise BusError(f"cannot open Zenoh session (listen {listen}, connect {connect or []}): {exc}") from None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subs: list = []
        self.n_published = 0
        self.n_bad_samples = 0
        self._q: queue.SimpleQueue | None = None
        if background:
            self._q = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._run, daemon=True, name="zenoh-pub")
            self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            try:
                self._put(*item)
            except Exception:  # noqa: BLE001 - a failed put is a lost sample, not a dead publisher
                self.n_bad_samples += 1

    def publish(self, key: str, payload: dict) -> None:
        """Put one JSON sample (NaN -> null), now or (``background``) soon."""
        if self._q is not None:
            self._q.put((key, payload))
        else:
            self._put(key, payload)

    def _put(self, key: str, payload) -> None:
        if key == "__flush__":
            payload.set()
            return
        text = dumps(payload)
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key)
        pub.put(text)
        self.n_published += 1

    def subscribe(self, keyexpr: str, fn: Callable[[str, dict], None]) -> None:
        """``fn(key, obj)`` for every JSON object sample; other payloads are counted and dropped."""

        def on_sample(sample):
            try:
                obj = json.loads(sample.payload.to_bytes())
            except (ValueError, UnicodeDecodeError):
                self.n_bad_samples += 1
                return
            if not isinstance(obj, dict):
                self.n_bad_samples += 1
                return
            fn(str(sample.key_expr), obj)

        self._subs.append(self.session.declare_subscriber(keyexpr, on_sample))

    def flush(self) -> None:
        """Wait until everything queued so far has been put."""
        if self._q is not None:
            done = threading.Event()
            self._q.put(("__flush__", done))
            done.wait(5.0)

    def close(self) -> None:
        if self._q is not None:
            self._q.put(None)
            self._thread.join(5.0)
        for s in self._subs:
            s.undeclare()
        for p in self._publishers.values():
            p.undeclare()
        self.session.close()
