"""The referee: ground truth and score events of a SITL run, on Zenoh only.

The referee reads the :class:`~models.world.FireWorld` (truth) and the cameras' footprints and
publishes, as JSON objects with sim time ``t`` (``allow_nan=False``):

* ``firefight/truth/fires`` (TRUTH_FIRES, contracts/topics.py) every ``truth_period_s`` sim seconds;
* ``firefight/truth/events`` (TRUTH_EVENT) for each ``ignite``, ``out``, ``drop`` of the world, and
  once each ``all_found`` (every live spot has been inside some scout's camera footprint at a
  frame -- whether or not the detection succeeded: what the camera *could* see is truth the
  referee knows, the ground station does not) and ``all_out`` (no live spot left).

Truth never goes out over MAVLink: this is the only channel, and the ground station may use it
for scoring and recording only.

Zenoh runs in peer mode; it must not take the ground station's listen port
(tcp/127.0.0.1:7447), so the SITL *connects* to it (retrying in the background, so the order in
which the two processes start does not matter) and listens on an OS-chosen port of 127.0.0.1.
If Zenoh cannot start at all, the run goes on without a referee channel (logged once).
"""

from __future__ import annotations

import logging

from contracts.bus import GROUND_STATION_ENDPOINT, Bus
from contracts.topics import KEY_TRUTH_EVENTS, KEY_TRUTH_FIRES
from models.world import FireEvent, FireWorld

__all__ = ["Referee", "open_referee_bus", "DEFAULT_ZENOH_CONNECT", "truth_fires_payload"]

log = logging.getLogger(__name__)

DEFAULT_ZENOH_CONNECT = GROUND_STATION_ENDPOINT


def open_referee_bus(connect: list[str] | None = None, listen: list[str] | None = None) -> Bus:
    """The referee's Zenoh peer: connects to the ground station (retrying), listens on an
    OS-chosen port, refuses (and counts) a truth sample with a NaN."""
    return Bus(listen=list(listen or ["tcp/127.0.0.1:0"]), connect=list(connect or []),
               retry_connect=True, nan_to_null=False)


def truth_fires_payload(world: FireWorld) -> dict:
    snap = world.snapshot()
    return {
        "t": snap.t_s, "n_alive": len(snap.spots), "n_born": snap.n_born, "n_out": snap.n_out,
        "fires": [
            {"id": s.id, "e_m": s.x_m, "n_m": s.y_m, "ve_m_s": s.vx_m_s, "vn_m_s": s.vy_m_s,
             "intensity_kw_m": s.intensity_kw_m, "initial_intensity_kw_m": s.initial_intensity_kw_m,
             "r": s.r, "u": s.u, "theta_rad": s.theta_rad, "parent": s.parent}
            for s in snap.spots
        ],
    }


class Referee:
    """Scores a run from truth; ``bus`` may be None (then it only keeps the score)."""

    def __init__(self, world: FireWorld, bus: Bus | None = None, truth_period_s: float = 1.0):
        self.world = world
        self.bus = bus
        self.truth_period_s = float(truth_period_s)
        self._t_next_truth = 0.0
        self._n_events = 0  # world events already reported
        self.seen_ids: set[int] = set()
        self.time_to_find_all_s: float | None = None
        self.time_to_extinguish_all_s: float | None = None
        self.events_published: list[dict] = []

    def _event(self, t_s: float, kind: str, spot_id, detail: str = "", intensity_kw_m: float = 0.0) -> None:
        ev = {"t": float(t_s), "kind": kind, "spot_id": spot_id, "detail": detail,
              "intensity_kw_m": float(intensity_kw_m)}
        self.events_published.append(ev)
        if self.bus is not None:
            self.bus.publish(KEY_TRUTH_EVENTS, ev)

    def observe_frames(self, frames) -> None:
        """Remember which spots have been inside a camera footprint."""
        for fr in frames:
            self.seen_ids.update(fr.seen_ids)

    def update(self, t_s: float) -> None:
        """Report new world events, the score events, and (periodically) the truth."""
        new: list[FireEvent] = self.world.events[self._n_events:]
        self._n_events = len(self.world.events)
        for e in new:
            self._event(e.t_s, e.kind, e.spot_id, e.detail, e.intensity_kw_m)
        alive = self.world.alive_ids()
        if self.time_to_find_all_s is None and alive and all(i in self.seen_ids for i in alive):
            self.time_to_find_all_s = float(t_s)
            self._event(t_s, "all_found", None, f"{len(alive)} live spots seen")
        if self.time_to_extinguish_all_s is None and not alive and self.world.n_born > 0:
            self.time_to_extinguish_all_s = float(t_s)
            self._event(t_s, "all_out", None, f"{self.world.n_out} spots out")
        if self.bus is not None and t_s >= self._t_next_truth:
            self._t_next_truth = t_s + self.truth_period_s
            self.bus.publish(KEY_TRUTH_FIRES, truth_fires_payload(self.world))
