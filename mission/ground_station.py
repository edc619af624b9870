"""``python -m mission.ground_station``: fly a whole wildfire mission and log it.

    python -m mission.ground_station --sitl [--scenario NAME|FILE]
        [--policy sartsa|myopic|myopic-masked|coop|gated|egreedy:EPS|FILE]
        [--speedup X|max] [--lockstep|--no-lockstep] [--seed N] [--log-dir DIR] [--zenoh-listen ENDPOINT]
        [--zenoh-connect ENDPOINT] [--zenoh-mode peer|client]
        [--max-sim-time S] [--forward udp:HOST:PORT] [--summary-json FILE] [--foxglove [HOST:]PORT]
        [--during-service explore|hold]
    python -m mission.ground_station --mavlink udpin:127.0.0.1:14550 --scenario demo   (vehicles already up)
    python -m mission.ground_station --sitl --scenario test --fail 1:motor:100         (a scout fails at 100 s)
    python -m mission.ground_station --mavlink udpin:127.0.0.1:14550 --resume logs/<run-id>/   (take over)

With ``--sitl`` the SITL runs as a child process (own session, so a terminal's Ctrl-C reaches
only us and we stop it cleanly: SIGINT, then SIGTERM, then SIGKILL). Its output goes to
``logs/<run-id>/sitl.log``. A bad scenario, URL, endpoint or checkpoint gets one line on stderr
and exit code 2; a mission that ends (every fire out, or the sim-time limit) exits 0; a mission
cut short (SITL died, link lost) exits 1; Ctrl-C exits 130 after writing the summary.

Lockstep (default with ``--sitl``; ``--lockstep`` for an outside ``python -m sitl --lockstep``;
``--no-lockstep`` for the free-running SITL of before): the SITL steps only as far as this
station has confirmed over MAVLink (``mission.lockstep``, docs/SITL.md), so the mission's
result does not depend on the pace and the SITL runs as fast as it goes by default.
"""

from __future__ import annotations

import argparse
import datetime as dt
import gc
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path


def _interrupted_while_starting() -> int:
    print("interrupted while starting", file=sys.stderr)
    return 130


try:  # the heavy imports (torch, scipy, zenoh: 2-4 s): a Ctrl-C meanwhile ends as quietly as one later
    from contracts import topics
    from contracts.bus import DEFAULT_LISTEN, Bus, BusError
    from contracts.links import LinkUrlError, parse_link_url
    from contracts.pacing import speedup_arg
    from contracts.scenario import ScenarioError, load_scenario, parse_failure, scenario_to_toml
    from contracts.signing import REJECT_KINDS, SigningKeyError, load_key
    from models.geo import LocalFrame
    from policy import PolicyError, load_policy
    from policy.dispatch import DEFAULT_DURING_SERVICE, DURING_SERVICE

    from .actuator import LinkActuator
    from .foxglove_live import DEFAULT_ADDRESS as DEFAULT_FOXGLOVE
    from .foxglove_live import FoxgloveError, FoxgloveLive, parse_address
    from .link import FleetLink, LinkError
    from .lockstep import LockstepGate
    from .logread import LogError
    from .map_layers import MapLayers
    from .mission_loop import LOOP_MESSAGE_TYPES, MissionLoop
    from .planning import PlannerBridge
    from .recorder import Recorder
    from .score import Scorer
except KeyboardInterrupt:
    if __name__ != "__main__":
        raise
    raise SystemExit(_interrupted_while_starting()) from None

__all__ = ["main", "GroundStation", "build_parser", "run_id_for"]


DEFAULT_SITL_SPEEDUP = 20.0  # free-running SITL (--no-lockstep) when the scenario says 0
LOCKSTEP_COMMAND_TIMEOUT_S = 5.0  # floor of the link's protocol timeouts in lockstep (mission.link)
LOCKSTEP_TRUTH_WAIT_S = 10.0  # wall s to wait for the referee's truth up to a quantum before going on without
LOCKSTEP_IDLE_WAIT_S = 30.0  # wall s to wait for a quantum's commands to be answered before confirming anyway


class Terminated(BaseException):  # noqa: N818 - a signal, like KeyboardInterrupt, not an error
    """SIGTERM (``kill``, ``systemctl stop``, ``docker stop``): the same clean stop as a Ctrl-C."""


def _on_sigterm(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: a repeated SIGTERM must not cut the cleanup short
    raise Terminated


class StartError(RuntimeError):
    """The SITL child or the vehicles did not come up."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m mission.ground_station",
                                 description="Fly a composite UAV team through a wildfire mission.")
    ap.add_argument("--sitl", action="store_true", help="start `python -m sitl` for the scenario as a child")
    ap.add_argument("--mavlink", default=None, help="without --sitl: link URL (default udpin:127.0.0.1:14550)")
    ap.add_argument("--scenario", default="demo", help="shipped scenario name or TOML path")
    ap.add_argument("--policy", default="sartsa",
                    help="sartsa | myopic | myopic-masked | coop | gated | gated:CHECKPOINT[:DELTA] | egreedy:EPS | "
                         "checkpoint file (docs/POLICY.md)")
    ap.add_argument("--speedup", type=speedup_arg, default=None,
                    help="SITL pacing, sim s per wall s ('max' or 0 = as fast as it goes; default the scenario's; "
                         f"without lockstep {DEFAULT_SITL_SPEEDUP:g} when that is 0)")
    ap.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=None,
                    help="SITL in lockstep with this station (default: on with --sitl, off otherwise; "
                         "an outside SITL needs `python -m sitl --lockstep`)")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--log-dir", default="logs")
    ap.add_argument("--zenoh-listen", action="append", default=None, help=f"default {DEFAULT_LISTEN}")
    ap.add_argument("--zenoh-connect", action="append", default=[])
    ap.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer",
                    help="client: join a Zenoh router (--zenoh-connect) and listen nowhere by default")
    ap.add_argument("--max-sim-time", type=float, default=None, help="stop at this sim time (s)")
    ap.add_argument("--forward", action="append", default=[], help="mirror vehicle traffic to udp:HOST:PORT")
    ap.add_argument("--summary-json", default=None)
    ap.add_argument("--during-service", choices=DURING_SERVICE, default=DEFAULT_DURING_SERVICE,
                    help="the scout after its hand-over: free to explore (paper Sec. V-B, as policy.train) "
                         "or held over the fire until the sortie is over")
    ap.add_argument("--start-timeout", type=float, default=90.0, help="wall s to wait for every vehicle")
    ap.add_argument("--resume", default=None, metavar="logs/RUN-ID/",
                    help="take over the mission of a ground station that died, from its log, with the vehicles "
                         "still flying (needs --mavlink; docs/GROUND_STATION.md says what is restored)")
    ap.add_argument("--fail", action="append", default=[], metavar="SYSID:KIND:T_S[:DURATION_S]",
                    help="with --sitl: passed to the SITL child's --fail (motor | link | battery; docs/SITL.md)")
    ap.add_argument("--signing-key", default=None, metavar="FILE",
                    help="MAVLink 2 signing with the passphrase in FILE (python -m contracts.signing new FILE); "
                         "with --sitl the vehicles get it too. Unsigned or badly signed vehicle packets are dropped")
    ap.add_argument("--foxglove", nargs="?", const=DEFAULT_FOXGLOVE, default=None, metavar="[HOST:]PORT",
                    help=f"serve the log's channels live to Foxglove (WebSocket; {DEFAULT_FOXGLOVE} when no value)")
    return ap


def _child_preexec(parent_pid: int):
    """The SITL child's start: lower priority, and on Linux a SIGTERM when its parent dies
    (PR_SET_PDEATHSIG; if the parent is already gone, exit at once). The child also watches
    ``--parent-pid`` itself (every platform)."""
    def run():
        os.nice(5)
        if sys.platform.startswith("linux"):
            try:
                import ctypes

                ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
            except (OSError, AttributeError):
                pass  # no prctl: the child's --parent-pid watch still ends it
            if os.getppid() != parent_pid:
                os._exit(3)
    return run


def run_id_for(scenario: str, policy: str, seed: int, when: dt.datetime | None = None) -> str:
    when = when or dt.datetime.now(dt.UTC)
    safe_policy = "".join(c if c.isalnum() or c in "-_." else "-" for c in Path(policy).name)
    return f"{scenario}-{safe_policy}-s{seed}-{when:%Y%m%dT%H%M%SZ}"


def _resolve_port0(endpoint: str) -> str:
    """``tcp/HOST:0`` -> ``tcp/HOST:<a free port>``. Zenoh would pick a port itself, but its
    Python API does not tell which, and the SITL child must be told where to connect for truth.
    (The port is free when chosen; a clash in the moment before Zenoh binds it is a clear
    "cannot open Zenoh session" error.)"""
    proto, _, addr = endpoint.partition("/")
    host, sep, port = addr.rpartition(":")
    if proto not in ("tcp", "udp") or not sep or port != "0":
        return endpoint
    kind = socket.SOCK_STREAM if proto == "tcp" else socket.SOCK_DGRAM
    try:
        with socket.socket(socket.AF_INET6 if host.startswith("[") else socket.AF_INET, kind) as s:
            s.bind((host.strip("[]"), 0))
            return f"{proto}/{host}:{s.getsockname()[1]}"
    except OSError as exc:
        raise BusError(f"bad Zenoh endpoint {endpoint!r}: {exc}") from None


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _silence_stdout() -> None:
    """stdout's reader is gone (``| head``): from now on stdout goes to /dev/null (also Python's
    own flush at exit), so the mission runs on to its end and still writes its log and summary."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    except (OSError, ValueError):
        pass


def say(text: str = "", stream=None) -> bool:
    """One line to stdout (flushed); False if its pipe is closed (then stdout is silenced)."""
    stream = sys.stdout if stream is None else stream
    try:
        stream.write(text + "\n")
        stream.flush()
        return True
    except (BrokenPipeError, ValueError, OSError):  # ValueError: stdout closed already
        _silence_stdout()
        return False


class _Progress:
    """One status line: rewritten in place on a TTY, a plain line every few seconds otherwise."""

    def __init__(self, stream=sys.stdout):
        self.stream = stream
        self.tty = stream.isatty()
        self.period_s = 0.5 if self.tty else 5.0
        self._last = 0.0

    def show(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.period_s:
            return
        self._last = now
        if self.tty:
            try:
                self.stream.write("\r\x1b[2K" + text)
                self.stream.flush()
            except (BrokenPipeError, ValueError, OSError):
                _silence_stdout()
        else:
            say(text, self.stream)

    def end(self) -> None:
        if self.tty:
            say("", self.stream)


class GroundStation:
    """One mission: bus, recorder, link, (SITL child), mission loop; ``run()`` returns the exit code."""

    def __init__(self, args, scenario, policy, seed: int, resume=None, signing_key: bytes | None = None):
        self.args, self.sc, self.policy, self.seed = args, scenario, policy, seed
        self.resume = resume  # mission.resume.ResumeState with --resume
        self.max_sim_s = args.max_sim_time or scenario.mission.max_sim_time_s
        self.run_id = run_id_for(scenario.name, policy.name, seed)
        self.dir = Path(args.log_dir) / self.run_id
        self.frame = LocalFrame.from_site(scenario.site)
        self.signing_key = signing_key  # contracts.signing.load_key(--signing-key), read once by main()
        self.during_service = getattr(args, "during_service", None) or DEFAULT_DURING_SERVICE
        self.scorer = Scorer(scenario)
        self.bus = self.rec = self.link = self.child = self.actuator = self.mission = self.live = None
        self.summary: dict | None = None
        self._q: queue.Queue = queue.Queue()
        self.lockstep = self.lockstep_wanted(args)
        self.gate = LockstepGate(keep=lambda m: m.get_type() in LOOP_MESSAGE_TYPES,
                                 reconfirm=self._reconfirm) if self.lockstep else None
        self.lockstep_stats = {"batches": 0, "truth_late": 0, "commands_late": 0}
        # wait for the referee's truth of each quantum: with our own SITL child always; with an
        # outside one once its truth has been heard (it may have no referee channel at all)
        self._truth_wait: bool | None = (True if args.sitl else None) if self.lockstep else False
        self._last_state_pub: dict[int, tuple[float, float]] = {}

    @staticmethod
    def lockstep_wanted(args) -> bool:
        """``--lockstep``/``--no-lockstep`` if given, else on exactly with ``--sitl``."""
        flag = getattr(args, "lockstep", None)
        return bool(args.sitl) if flag is None else bool(flag)

    # ---------------------------------------------------------------- wiring
    def _sink(self, key: str, payload: dict) -> None:
        self.bus.publish(key, payload)
        self.rec.write(topics.zenoh_key_to_topic(key), payload)

    def _on_truth(self, key: str, obj: dict) -> None:
        """Truth goes to the recorder and the scorer; never to the mission loop."""
        try:
            self.rec.write(topics.zenoh_key_to_topic(key), obj)
        except ValueError:
            return
        self.scorer.on_truth(key, obj)

    def _enqueue(self, client, msg) -> None:
        if self.gate is not None:
            self.gate.add(client.sysid, msg, time.perf_counter())
        elif msg.get_type() in LOOP_MESSAGE_TYPES:
            self._q.put((client.sysid, msg, time.perf_counter()))

    def _tap(self, direction: str, sysid: int, msg, raw: bytes, t_s: float) -> None:
        self.rec.write_mavlink(direction, sysid, msg, raw, t_s)

    def _open(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "scenario.toml").write_text(scenario_to_toml(self.sc), encoding="utf-8")
        client = self.args.zenoh_mode == "client"  # through a router: no listen port of our own
        listen = self.args.zenoh_listen if self.args.zenoh_listen is not None else [] if client else [DEFAULT_LISTEN]
        listen = [_resolve_port0(ep) for ep in listen]  # port 0: the SITL child needs the real one
        self.bus = Bus(listen=listen, connect=self.args.zenoh_connect, background=True, mode=self.args.zenoh_mode)
        meta = {"run_id": self.run_id, "scenario": self.sc.name, "policy": self.policy.name, "seed": self.seed,
                "started_utc": dt.datetime.now(dt.UTC).isoformat(), "during_service": self.during_service}
        if self.resume is not None:
            meta["resumed_from"] = self.resume.run_dir.name
        if self.args.foxglove is not None:
            self.live = FoxgloveLive(*parse_address(self.args.foxglove))
        self.rec = Recorder(self.dir / f"{self.run_id}.mcap", metadata=meta, layers=MapLayers(self.sc), live=self.live)
        self.bus.subscribe(topics.KEY_TRUTH_ALL, self._on_truth)
        if self.args.sitl:
            port = _free_udp_port()
            url = f"udpin:127.0.0.1:{port}"
        else:
            url = self.args.mavlink or "udpin:127.0.0.1:14550"
        self.link = FleetLink(url, self.frame, tap=self._tap, signing_key=self.signing_key)
        if self.lockstep:
            self.link.min_timeout_s = LOCKSTEP_COMMAND_TIMEOUT_S
        for fwd in self.args.forward:
            self.link.add_forward(fwd)
        self.link.on_message(self._enqueue)
        if self.args.sitl:
            self._start_sitl(self.link.local_port, listen or self.args.zenoh_connect)  # (client: the router)
        self.actuator = LinkActuator(self.link)
        self.mission = MissionLoop(self.sc, self.policy, self.actuator, self._sink, seed=self.seed,
                                   planner=PlannerBridge(self.sc), during_service=self.during_service)
        if self.resume is not None:
            self.resume.restore_tracks(self.mission.tracker)
            self.mission.resume = self.resume  # loads and open tasks' fires once the team is started
            for key, obj in self.resume.truth:
                self.scorer.on_truth(key, obj)  # the fires out before the crash still count
            say(self.resume.summary())

    def _start_sitl(self, port: int, zenoh_listen: list[str]) -> None:
        cmd = [sys.executable, "-m", "sitl", "--scenario", str(self.dir / "scenario.toml"),
               "--mavlink-out", f"udp:127.0.0.1:{port}", "--seed", str(self.seed), "--base-port", "0"]
        cmd += ["--speedup", repr(self.sitl_speedup())]
        if self.lockstep:
            cmd += ["--lockstep"]
        if zenoh_listen:
            cmd += ["--zenoh-connect", zenoh_listen[0].replace("0.0.0.0", "127.0.0.1")]
        cmd += ["--max-sim-time", repr(self.max_sim_s + 60.0)]
        for fail in self.args.fail:
            cmd += ["--fail", fail]
        cmd += ["--parent-pid", str(os.getpid())]  # the child never outlives us (see _child_preexec)
        if self.signing_key is not None:
            cmd += ["--signing-key", str(Path(self.args.signing_key).resolve())]
        self._sitl_log = open(self.dir / "sitl.log", "wb")  # noqa: SIM115 - closed in _stop_sitl
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # The SITL runs as fast as it can; at a lower CPU priority it cannot starve the mission loop
        # (on a real system the vehicles' autopilots do not share the ground station's CPU).
        self.child = subprocess.Popen(cmd, stdout=self._sitl_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True, env=env, preexec_fn=_child_preexec(os.getpid()))

    def sitl_speedup(self) -> float:
        """``--speedup``, else the scenario's. In lockstep that may be "as fast as it goes" (the
        shipped scenarios' 0): the SITL waits for this station, so its speed cannot outrun the
        mission loop and the result is the same at any pace (docs/GROUND_STATION.md). Without
        lockstep never by default: every packet costs the ground station CPU, so the SITL's speed
        is the ground station's load. At 70x (what the demo reaches alone) the decision latency's
        p99 was ~100 ms; at 20x ~9 ms, and the mission reacted later in sim time."""
        if self.args.speedup is not None:
            return self.args.speedup
        if self.lockstep:
            return self.sc.sim.speedup
        return self.sc.sim.speedup if self.sc.sim.speedup > 0 else DEFAULT_SITL_SPEEDUP

    def _stop_sitl(self) -> None:
        if self.child is None:
            return
        for sig, wait_s in ((signal.SIGINT, 8.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if self.child.poll() is not None:
                break
            try:
                self.child.send_signal(sig)
                self.child.wait(wait_s)
            except subprocess.TimeoutExpired:
                continue
            except ProcessLookupError:
                break
        self._sitl_log.close()

    # ---------------------------------------------------------------- loop
    def _wait_fleet(self) -> None:
        n = self.sc.scouts.count + self.sc.tankers.count
        deadline = time.monotonic() + self.args.start_timeout
        free_since = None
        while time.monotonic() < deadline:
            if self.child is not None and self.child.poll() is not None:
                raise StartError(f"the SITL exited with code {self.child.returncode} before the vehicles came up "
                                 f"(see {self.dir / 'sitl.log'})")
            if self.gate is not None and self.gate.engaged:
                return  # lockstep: the SITL waits at t = 0 for us; the loop sees the team come up
            ready = [p for p in list(self.link.vehicles.values()) if p.has_position]
            if len(ready) >= n and self.gate is None:
                return
            if ready and self.gate is not None:  # a lockstep SITL sends no position before our first confirmation
                free_since = free_since or time.monotonic()
                if time.monotonic() - free_since > 2.0:
                    raise StartError("the vehicles send telemetry but no LOCKSTEP markers: start the SITL with "
                                     "--lockstep, or fly without --lockstep")
            time.sleep(0.05)
        raise StartError(f"only {len(self.link.vehicles)} of {n} vehicles heard within {self.args.start_timeout:.0f} s")

    def _publish_state(self, sysid: int) -> None:
        view = self.mission.fleet.views.get(sysid)
        if view is None or not view.has_position:
            return
        last_sim, last_wall = self._last_state_pub.get(sysid, (-1e9, -1e9))
        now = time.monotonic()
        if view.t_s - last_sim < 0.5 and (self.lockstep or now - last_wall < 0.2):  # lockstep: sim time only
            return
        self._last_state_pub[sysid] = (view.t_s, now)
        state = view.state_dict()
        if not self.lockstep:  # the link's wall-clock heartbeat loss; lockstep keeps the fleet's (sim time)
            state["link_ok"] = self.link.vehicles[sysid].link_ok if sysid in self.link.vehicles else False
        self._sink(topics.key_vehicle_state(sysid), state)
        self.rec.write_location(state)

    def _progress_text(self) -> str:
        mission = self.mission
        known = len(mission.tracker.confirmed_tracks())
        out = sum(1 for e in self.scorer.events if e.get("kind") == "out")
        modes = " ".join(f"{s}:{m}" for s, m in mission.mode_names().items())
        return (f"t={mission.t_s:7.1f} s  fires known {known} out {out}  sorties {mission.stats.sorties} "
                f"drops {mission.stats.drops}  {modes}")

    def _end_reason(self) -> tuple[bool, str] | None:
        mission = self.mission
        if self.scorer.all_out and mission.started:
            return True, "all fires out (referee)"
        if mission.believed_done():
            return True, "all fires out (team's belief)"
        if mission.t_s >= self.max_sim_s:
            return True, "max sim time"
        if self.child is not None and self.child.poll() is not None:
            return False, f"SITL exited (code {self.child.returncode})"
        views = self.mission.fleet.views.values() if self.lockstep else self.link.vehicles.values()
        if mission.started and views and not any(p.link_ok for p in views):
            return False, "link lost to every vehicle"
        return None

    def _loop(self, progress: _Progress) -> tuple[bool, str]:
        next_check = 0.0
        while True:
            try:
                sysid, msg, wall = self._q.get(timeout=0.2)
            except queue.Empty:
                sysid = None
            if sysid is not None:
                self.mission.feed(sysid, msg, wall)
                if msg.get_type() == "GLOBAL_POSITION_INT":
                    self._publish_state(sysid)
            now = time.monotonic()
            if now < next_check:  # end conditions and the status line: 50 times a second is plenty
                continue
            next_check = now + 0.02
            end = self._end_reason()
            if end is not None:
                return end
            progress.show(self._progress_text())

    # ---------------------------------------------------------------- lockstep loop
    def _reconfirm(self, sysid: int, t_us: int) -> None:
        """A re-sent marker of a quantum already confirmed (receiver thread): confirm again."""
        try:
            self.link.confirm_lockstep(sysid, t_us)
        except LinkError:
            pass

    def _await_truth(self, t_s: float) -> None:
        """Wait until the referee's truth up to the last world tick at or before ``t_s`` has come
        (in lockstep it publishes at every tick), so the scorer and the "all out" end are the same
        at any pace. A referee that stays silent costs one wait, then the run goes on without."""
        if self._truth_wait is None and self.scorer.n_truth > 0:
            self._truth_wait = True
        if not self._truth_wait:
            return
        wdt = 1.0 / self.sc.sim.world_rate_hz
        need = int(t_s / wdt + 1e-6) * wdt - 1e-6
        deadline = time.monotonic() + LOCKSTEP_TRUTH_WAIT_S
        while self.scorer.t_last < need:
            if time.monotonic() > deadline:
                self.lockstep_stats["truth_late"] += 1
                self._truth_wait = False
                print(f"warning: no referee truth up to t={need:.1f} s within {LOCKSTEP_TRUTH_WAIT_S:.0f} s; "
                      "scoring goes on with what comes (pace-dependent)", file=sys.stderr, flush=True)
                return
            time.sleep(0.0005)

    def _loop_lockstep(self, progress: _Progress) -> tuple[bool, str]:
        """One quantum at a time: its messages in the gate's order, the commands they cause
        answered, the end test, then the confirmation that lets the SITL step on."""
        gate, t_up = self.gate, time.monotonic()
        while True:
            if not self.mission.started and time.monotonic() - t_up > self.args.start_timeout:
                n = self.sc.scouts.count + self.sc.tankers.count
                ready = sum(1 for v in self.mission.fleet.views.values() if v.has_position)
                raise StartError(f"only {ready} of {n} vehicles heard within {self.args.start_timeout:.0f} s")
            batch = gate.take(timeout_s=0.2)
            if batch is None:  # between quanta only the SITL's death ends the run: truth that came
                # since the last quantum must not end it earlier than at its own quantum
                if self.child is not None and self.child.poll() is not None:
                    return False, f"SITL exited (code {self.child.returncode})"
                progress.show(self._progress_text())
                continue
            self._await_truth(batch.t_s)
            released = time.perf_counter()  # wall clock for the latency figures only
            for sysid, msg, wall in batch.items:
                self.mission.feed(sysid, msg, max(wall, released))
                if msg.get_type() == "GLOBAL_POSITION_INT":
                    self._publish_state(sysid)
            if not self.actuator.wait_idle(LOCKSTEP_IDLE_WAIT_S):
                self.lockstep_stats["commands_late"] += 1
            self.lockstep_stats["batches"] += 1
            end = self._end_reason()
            if end is not None:
                return end  # not confirmed: the SITL stays at this quantum until it is stopped
            for sysid in batch.sysids:
                try:
                    self.link.confirm_lockstep(sysid, batch.t_us)
                except LinkError:
                    continue
                gate.confirmed(sysid, batch.t_us)
            progress.show(self._progress_text())

    def run(self) -> int:
        # The receiver thread (parse + record every packet) and the mission loop share the GIL;
        # a 1 ms switch interval instead of 5 ms keeps a decision from waiting on a busy receiver.
        sys.setswitchinterval(0.001)
        progress = _Progress()
        finished, reason, code = False, "error", 1
        main_thread = threading.current_thread() is threading.main_thread()  # where signal handlers live
        old_sigterm = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
        try:
            self._open()
            say(f"run {self.run_id}: logging to {self.dir}")
            if self.live is not None:
                say(f"foxglove: {self.live.url} (in Foxglove: Open connection -> Foxglove WebSocket)")
            self._wait_fleet()
            # Long-lived objects (torch, numpy, the policy, pymavlink's tables) go to the permanent
            # generation, so the collector's full passes during the mission scan only what is new.
            gc.collect()
            gc.freeze()
            finished, reason = self._loop_lockstep(progress) if self.lockstep else self._loop(progress)
            code = 0 if finished else 1
        except KeyboardInterrupt:
            finished, reason, code = False, "interrupted", 130
        except Terminated:
            finished, reason, code = False, "terminated (SIGTERM)", 143
        except (StartError, LinkError, BusError, FoxgloveError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            finished, reason, code = False, str(exc), 2 if isinstance(exc, (LinkError, BusError, FoxgloveError)) else 1
        finally:
            progress.end()
            try:
                self._finish(finished, reason)
            finally:
                if main_thread:  # an in-process caller gets its own handler back
                    signal.signal(signal.SIGTERM, old_sigterm)
        return code

    def _finish(self, finished: bool, reason: str) -> None:
        try:
            self._report(finished, reason)
        finally:  # whatever went wrong above: the SITL child is stopped and the log closed
            self._close()

    def _report(self, finished: bool, reason: str) -> None:
        if self.mission is not None:
            self.summary = self.scorer.summary(self.mission, self.policy.name, self.seed, finished, reason)
            if self.link is not None:  # what the link dropped and counted (garbage, signing, strangers)
                self.summary["link"] = {k: int(v) for k, v in sorted(self.link.counters.items())}
            if self.lockstep:
                self.summary["lockstep"] = dict(self.lockstep_stats)
            self.summary["during_service"] = self.during_service
            try:
                self._sink(topics.KEY_SUMMARY, self.summary)
            except Exception:  # noqa: BLE001 - the summary still reaches stdout and the file
                pass
            if self.args.summary_json:
                Path(self.args.summary_json).write_text(json.dumps(self.summary, indent=2, allow_nan=False) + "\n")
            say(format_summary(self.summary, self.run_id))

    def _close(self) -> None:
        if self.link is not None:
            self.link.quiesce()  # nothing goes out after this: sent counts are final before the SITL stops
        if self.actuator is not None:
            self.actuator.close()
        time.sleep(0.2)
        self._stop_sitl()
        if self.link is not None:
            self.link.close()
        if self.rec is not None:
            self.rec.close()
        if self.live is not None:
            self.live.close()
        if self.bus is not None:
            self.bus.close()


def format_summary(s: dict, run_id: str) -> str:
    def f(v, unit="", digits=1):
        if v is None:
            return "n/a"
        if isinstance(v, float):
            return f"{v:.{digits}f}{unit}"
        return f"{v}{unit}"

    rows = [
        ("scenario / policy / seed", f"{s['scenario']} / {s['policy']} / {s['seed']}"),
        ("ended", f"{s['reason']} at t = {s['t']:.1f} s ({'finished' if s['finished'] else 'cut short'})"),
        ("fires out / total", f"{s['fires_out']} / {f(s['fires_total'])}"),
        ("time to find all", f(s["time_to_find_all_s"], " s")),
        ("time to extinguish all", f(s["time_to_extinguish_all_s"], " s")),
        ("discounted reward", f(s["discounted_reward"], "", 2)),
        ("sorties / drops", f"{s['sorties']} / {s['drops']}"),
        ("T_UB coverage", f(s["t_ub_coverage"], "", 2)),
        ("drop accuracy", f(s["drop_accuracy"], "", 2)),
        ("decision latency p50 / p99", f"{f(s['decision_latency_p50_ms'], ' ms', 2)} / "
                                       f"{f(s['decision_latency_p99_ms'], ' ms', 2)}"),
    ]
    if "link" in s:  # dropped and counted by the link (contracts/signing.py, mission/link.py)
        ln = s["link"]
        rows.append(("link: refused (signing) / bad", f"{sum(ln.get(k, 0) for k in REJECT_KINDS)} / "
                                                      f"{ln.get('bad_packet', 0) + ln.get('bad_message', 0)}"))
    width = max(len(k) for k, _ in rows)
    return "\n".join([f"== mission summary ({run_id}) =="] + [f"  {k:<{width}}  {v}" for k, v in rows])


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        sc = load_scenario(args.scenario)
        if args.max_sim_time is not None and args.max_sim_time <= 0:
            raise ScenarioError(f"--max-sim-time {args.max_sim_time} must be > 0")
        if args.zenoh_mode == "client" and not args.zenoh_connect:
            raise ScenarioError("--zenoh-mode client needs --zenoh-connect tcp/ROUTER:PORT (a Zenoh router)")
        if args.mavlink and args.sitl:
            raise ScenarioError("give either --sitl or --mavlink URL, not both")
        if args.mavlink:
            parse_link_url(args.mavlink, ("udpin", "udpout", "udp"))
        if args.fail and not args.sitl:
            raise ScenarioError("--fail needs --sitl (for a SITL of your own: python -m sitl --fail ...)")
        for fail in args.fail:
            parse_failure(fail)
        for fwd in args.forward:
            parse_link_url(fwd, ("udp", "udpout"))
        resume = None
        if args.resume:
            if args.sitl:
                raise ScenarioError("--resume takes over vehicles that are still flying: use --mavlink URL, not --sitl")
            from .resume import read_resume

            resume = read_resume(args.resume)
            sc = load_scenario(resume.scenario_path)
        if args.foxglove is not None:
            parse_address(args.foxglove)
        seed = sc.seed if args.seed is None else args.seed
        if resume is not None and args.seed is None and resume.seed is not None:
            seed = resume.seed
        signing_key = load_key(args.signing_key) if args.signing_key else None
        policy = load_policy(args.policy, sc)
    except (ScenarioError, PolicyError, LinkError, LinkUrlError, LogError, SigningKeyError, FoxgloveError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return GroundStation(args, sc, policy, seed, resume=resume, signing_key=signing_key).run()


if __name__ == "__main__":
    try:
        code = main()
    except KeyboardInterrupt:  # before the mission's own handler (reading the scenario, loading the policy)
        code = _interrupted_while_starting()
    raise SystemExit(code)
