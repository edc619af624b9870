"""One process, one lockstep clock: world, vehicles, cameras, referee and MAVLink at fixed dt.

Each frame of ``dt = 1 / sim.autopilot_rate_hz`` sim seconds the runner

1. receives and handles every pending MAVLink datagram (one ``select`` over all vehicle sockets),
2. steps every vehicle to the frame time (JSBSim and its autopilot at their own rates inside),
3. lets every endpoint report its vehicle's events and send due telemetry; retardant drops among
   the events are applied to the world at their own sim time,
4. at ``sim.world_rate_hz`` advances the fire world, takes a camera frame per scout (detections go
   out as FIRE_DETECTION from that scout's socket) and lets the referee publish.

Nothing inside the loop reads the wall clock except the protocol timers of the endpoints;
``speedup`` paces the loop from outside (1 = real time, 0 = as fast as it goes), as
gym-pybullet-drones keeps its ``sync`` outside the simulator.
"""

from __future__ import annotations

import json
import logging
import os
import select
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from contracts.bus import Bus
from contracts.scenario import Scenario
from models.geo import LocalFrame
from models.world import FireWorld

from .camera import Camera
from .mavlink_vehicle import MavlinkVehicle
from .referee import DEFAULT_ZENOH_CONNECT, Referee, open_referee_bus

__all__ = ["RunnerConfig", "SitlRunner", "DEFAULT_MAVLINK_OUT"]

log = logging.getLogger(__name__)

DEFAULT_MAVLINK_OUT = ("127.0.0.1", 14550)
_STREAM_CAMERA = 101  # child stream of the run seed for the camera Generator
_MAX_LAG_S = 0.5  # wall seconds behind schedule before pacing gives up catching up


@dataclass(frozen=True)
class RunnerConfig:
    speedup: float = 0.0  # 0 = as fast as it goes
    max_sim_time_s: float | None = None
    out_addrs: tuple = (DEFAULT_MAVLINK_OUT,)
    bind_host: str = "127.0.0.1"
    base_port: int | None = None  # None: scenario.sim.base_port; 0: every socket on an OS-chosen port
    seed: int | None = None  # None: the scenario's seed
    zenoh: bool = True
    zenoh_connect: tuple = (DEFAULT_ZENOH_CONNECT,)
    zenoh_listen: tuple = ("tcp/127.0.0.1:0",)
    truth_period_s: float = 1.0
    extra: dict = field(default_factory=dict)


class SitlRunner:
    """Builds the team (unless ``vehicles`` are given), their endpoints, the world and the referee."""

    def __init__(self, scenario: Scenario, config: RunnerConfig = RunnerConfig(), vehicles=None):
        self.scenario = scenario
        self.config = config
        self.seed = int(scenario.seed if config.seed is None else config.seed)
        self.frame = LocalFrame.from_site(scenario.site)
        if vehicles is None:
            from .vehicles import make_team  # imports JSBSim: only when flying real aircraft

            vehicles = make_team(scenario)
        self.vehicles = list(vehicles)
        base = scenario.sim.base_port if config.base_port is None else config.base_port
        self.endpoints: list[MavlinkVehicle] = []
        try:
            for v in self.vehicles:
                self.endpoints.append(MavlinkVehicle(v, self.frame, config.out_addrs, config.bind_host,
                                                     base + v.sysid if base else 0))
        except OSError:
            self.close()
            raise
        self.world = FireWorld(scenario, seed=self.seed)
        self.camera = Camera(scenario, np.random.default_rng([self.seed, _STREAM_CAMERA]))
        self.bus = self._open_bus() if config.zenoh else None
        self.referee = Referee(self.world, self.bus, config.truth_period_s)
        self.dt_s = 1.0 / scenario.sim.autopilot_rate_hz
        self.world_dt_s = 1.0 / scenario.sim.world_rate_hz
        self.n_frames = 0
        self.n_world_ticks = 0
        self.t_s = 0.0
        self.drops_applied = 0
        self.drop_results: list = []  # (tanker sysid, world.DropResult), for the summary and tests
        self.wall_s = 0.0
        self._socks = {ep.fileno(): ep for ep in self.endpoints}
        self.stop_event = threading.Event()

    def _open_bus(self) -> Bus | None:
        try:
            return open_referee_bus(list(self.config.zenoh_connect), list(self.config.zenoh_listen))
        except Exception as exc:  # no Zenoh: fly without a referee channel
            log.warning("referee: Zenoh unavailable (%s); truth is not published", exc)
            return None

    # ------------------------------------------------------------------ one frame
    def step(self) -> None:
        self.n_frames += 1
        t = self.n_frames * self.dt_s
        self._poll()
        for v in self.vehicles:
            v.step_to(t)
        for ep in self.endpoints:
            for ev in ep.update(t):
                if ev.kind == "drop" and ev.footprint is not None:
                    self.world.advance_to(max(ev.t_s, self.world.t_s))
                    self.drop_results.append((ep.sysid, self.world.apply_drop(ev.footprint)))
                    self.drops_applied += 1
        if t + 1e-9 >= (self.n_world_ticks + 1) * self.world_dt_s:
            self.n_world_ticks += 1
            self._world_tick(t)
        self.t_s = t

    def _poll(self) -> None:
        try:
            ready, _, _ = select.select(list(self._socks), [], [], 0.0)
        except (OSError, ValueError):  # a closed socket: poll them all
            ready = list(self._socks)
        for fd in ready:
            self._socks[fd].poll()

    def _world_tick(self, t: float) -> None:
        self.world.advance_to(t)
        snap = self.world.snapshot()
        frames = []
        for ep in self.endpoints:
            v = ep.vehicle
            if v.kind != "scout":
                continue
            fr = self.camera.frame(t, v.sysid, v.position_enu_m, self.world_dt_s, snap)
            frames.append(fr)
            for det in fr.detections:
                ep.send_detection(det)
        self.referee.observe_frames(frames)
        self.referee.update(t)

    # ------------------------------------------------------------------ the loop
    def run(self, on_ready=None) -> dict:
        """Run until ``max_sim_time_s`` or ``stop_event``; return :meth:`summary`."""
        speedup = float(self.config.speedup)
        t_end = self.config.max_sim_time_s
        wall0 = time.perf_counter()
        t_sim0 = self.t_s
        if on_ready is not None:
            on_ready(self)
        while not self.stop_event.is_set() and (t_end is None or self.t_s < t_end - 1e-9):
            self.step()
            if speedup > 0:
                lag = time.perf_counter() - (wall0 + (self.t_s - t_sim0) / speedup)
                if lag < 0:
                    self.stop_event.wait(-lag)
                elif lag > _MAX_LAG_S:  # cannot keep up: do not sprint to catch up later
                    wall0 += lag
        self.wall_s += time.perf_counter() - wall0
        return self.summary()

    def summary(self) -> dict:
        r = self.referee
        return {
            "scenario": self.scenario.name, "seed": self.seed, "sim_time_s": round(self.t_s, 3),
            "wall_time_s": round(self.wall_s, 3),
            "real_time_factor": round(self.t_s / self.wall_s, 2) if self.wall_s > 0 else None,
            "drops": self.drops_applied, "fires_born": self.world.n_born, "fires_out": self.world.n_out,
            "time_to_find_all_s": r.time_to_find_all_s, "time_to_extinguish_all_s": r.time_to_extinguish_all_s,
            "detections": self.camera.n_detections,
            "links": {ep.sysid: vars(ep.stats) for ep in self.endpoints},
        }

    def ready_info(self) -> dict:
        return {
            "pid": os.getpid(), "scenario": self.scenario.name, "seed": self.seed,
            "vehicles": [{"sysid": ep.sysid, "kind": ep.vehicle.kind, "port": ep.port} for ep in self.endpoints],
            "mavlink_out": [f"udp:{h}:{p}" for h, p in self.config.out_addrs],
        }

    def write_ready_file(self, path) -> None:
        tmp = f"{path}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(self.ready_info(), fh)
        os.replace(tmp, path)  # atomic: a reader never sees half a file

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
        if getattr(self, "bus", None) is not None:
            self.bus.close()
