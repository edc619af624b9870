"""``python -m sitl``: the scenario's JSBSim vehicles speaking MAVLink 2, for any ground station.

    python -m sitl --scenario demo --speedup 1 --mavlink-out udp:127.0.0.1:14550

Every vehicle (sysid 1..N, scouts first, compid 1) sends from its own UDP socket on 127.0.0.1
(port ``sim.base_port + sysid``) to every ``--mavlink-out`` address and answers on that socket.
When all sockets are bound the process prints ``SITL ready ...`` on stdout (and writes the
``--ready-file`` as JSON), so a ground station can start it as a child process. SIGINT/SIGTERM
stop it cleanly; the link statistics are logged at exit. A bad scenario, URL or port gives one
message on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import signal
import sys
import threading

from contracts.pacing import speedup_arg
from contracts.stopsignals import stop_on_signals

__all__ = ["main", "build_parser"]

log = logging.getLogger("sitl")
_ZENOH_EP = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9a-fA-F:]+\]|[\w.-]+):\d{1,5}$")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sitl", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="demo", help="shipped scenario name or TOML path (default: demo)")
    ap.add_argument("--speedup", type=speedup_arg, default=None,
                    help="sim seconds per wall second; 'max' (or 0) = as fast as it goes "
                         "(default: the scenario's sim.speedup)")
    ap.add_argument("--mavlink-out", action="append", metavar="udp:HOST:PORT",
                    help="where every vehicle sends (repeatable; default udp:127.0.0.1:14550)")
    ap.add_argument("--base-port", type=int, default=None,
                    help="vehicle i binds base+i (default: the scenario's sim.base_port; 0 = OS-chosen)")
    ap.add_argument("--seed", type=int, default=None, help="run seed (default: the scenario's)")
    ap.add_argument("--max-sim-time", type=float, default=None, metavar="S", help="stop after S sim seconds")
    ap.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT",
                    help="Zenoh endpoint the referee connects to (repeatable; default tcp/127.0.0.1:7447)")
    ap.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT",
                    help="Zenoh endpoint the referee listens on (default tcp/127.0.0.1:0)")
    ap.add_argument("--no-zenoh", action="store_true", help="no referee channel")
    ap.add_argument("--ready-file", default=None, help="write vehicle ports as JSON here when ready")
    ap.add_argument("--fail", action="append", default=[], metavar="SYSID:KIND:T_S[:DURATION_S]",
                    help="inject a failure: KIND motor | link | battery at sim time T_S (link: for DURATION_S, "
                         "default for good); repeatable, added to the scenario's [[failures]] (docs/SITL.md)")
    ap.add_argument("--parent-pid", type=int, default=None, metavar="PID",
                    help="our parent's pid (the ground station that started us): exit when it is gone")
    ap.add_argument("--signing-key", default=None, metavar="FILE",
                    help="MAVLink 2 signing: FILE holds a passphrase (make one: python -m contracts.signing new "
                         "FILE); vehicles sign all they send and refuse unsigned, wrongly signed or replayed packets")
    ap.add_argument("--lockstep", action="store_true",
                    help="step only as far as the ground station has confirmed (LOCKSTEP messages, docs/SITL.md)")
    ap.add_argument("--lockstep-quantum", type=float, default=None, metavar="S",
                    help="sim seconds between lockstep markers (default 0.1; rounded to whole frames)")
    ap.add_argument("--lockstep-timeout", type=float, default=None, metavar="S",
                    help="wall seconds to wait for a confirmation before the run ends (default 60; 0 = forever)")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def _watch_parent(pid: int, stop: threading.Event) -> None:
    """Exit with the parent: Linux's PR_SET_PDEATHSIG (SIGTERM), and everywhere a thread that
    polls the parent (re-parented: ``os.getppid()`` changes; gone: ``os.kill(pid, 0)`` fails)."""
    import os

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass

    def gone() -> bool:
        if os.getppid() != pid:
            return True
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False

    def run():
        while not stop.wait(0.5):
            if gone():
                log.warning("parent %d is gone: stopping", pid)
                stop.set()
                killer = threading.Timer(10.0, os._exit, (3,))  # a wedged shutdown still ends
                killer.daemon = True
                killer.start()
                return

    if gone():
        stop.set()
    threading.Thread(target=run, daemon=True, name="parent-watch").start()


def _config(args, scenario):
    from contracts.links import parse_link_url

    from .referee import DEFAULT_ZENOH_CONNECT
    from .runner import RunnerConfig

    outs = tuple(parse_link_url(u, ("udp", "udpout")).address for u in (args.mavlink_out or ["udp:127.0.0.1:14550"]))
    if args.base_port is not None and args.base_port != 0 and not 1024 <= args.base_port <= 65000:
        raise ValueError(f"--base-port {args.base_port} must be 0 or in 1024..65000")
    if args.max_sim_time is not None and not args.max_sim_time > 0:
        raise ValueError(f"--max-sim-time must be > 0, got {args.max_sim_time}")
    for ep in (args.zenoh_connect or []) + (args.zenoh_listen or []):
        if not _ZENOH_EP.match(ep):
            raise ValueError(f"Zenoh endpoint {ep!r} must look like tcp/HOST:PORT")
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    lockstep = {}
    if args.lockstep_quantum is not None:
        if not 0 < args.lockstep_quantum <= 60:
            raise ValueError(f"--lockstep-quantum must be in (0, 60] s, got {args.lockstep_quantum}")
        lockstep["lockstep_quantum_s"] = args.lockstep_quantum
    if args.lockstep_timeout is not None:
        if not args.lockstep_timeout >= 0:
            raise ValueError(f"--lockstep-timeout must be >= 0 (0 = forever), got {args.lockstep_timeout}")
        lockstep["lockstep_timeout_s"] = args.lockstep_timeout
    return RunnerConfig(
        lockstep=args.lockstep, **lockstep,
        speedup=scenario.sim.speedup if args.speedup is None else args.speedup,
        max_sim_time_s=args.max_sim_time, out_addrs=outs, base_port=args.base_port, seed=args.seed,
        zenoh=not args.no_zenoh, zenoh_connect=tuple(args.zenoh_connect or [DEFAULT_ZENOH_CONNECT]),
        zenoh_listen=tuple(args.zenoh_listen or ["tcp/127.0.0.1:0"]),
    )


def _ready_line(runner) -> str:
    info = runner.ready_info()
    vs = ", ".join(f"{v['sysid']}:{v['kind']}@{v['port']}" for v in info["vehicles"])
    return (f"SITL ready: scenario {info['scenario']} seed {info['seed']} vehicles [{vs}] "
            f"-> {' '.join(info['mavlink_out'])}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    from contracts.scenario import ScenarioError, load_scenario, parse_failure
    from contracts.signing import load_key

    try:
        scenario = load_scenario(args.scenario)
        if args.fail:
            scenario = scenario.replace(failures=[*scenario.failures, *(parse_failure(f) for f in args.fail)])
        config = _config(args, scenario)
        signing_key = load_key(args.signing_key) if args.signing_key else None
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .runner import SitlRunner

    stop = threading.Event()  # signals before the loop starts (JSBSim loading) stop it too
    stop_on_signals(stop)  # never stop.set() in the handler itself: see contracts.stopsignals
    if args.parent_pid is not None:
        _watch_parent(args.parent_pid, stop)
    try:
        runner = SitlRunner(scenario, config)
    except OSError as exc:
        print(f"error: cannot bind the vehicles' UDP ports ({exc.strerror}); try --base-port 0", file=sys.stderr)
        return 2
    runner.stop_event = stop
    if signing_key is not None:
        for ep in runner.endpoints:
            ep.set_signing_key(signing_key)

    def _ready(r):
        if args.ready_file:
            r.write_ready_file(args.ready_file)
        print(_ready_line(r), flush=True)

    try:
        summary = runner.run(on_ready=_ready)
    finally:
        runner.close()
    for sysid, st in summary["links"].items():
        log.warning("link sysid %s: %s", sysid, ", ".join(f"{k}={v}" for k, v in st.items()))
    print("SITL done: " + json.dumps(summary, separators=(",", ":")), flush=True)
    if summary.get("lockstep", {}).get("timed_out"):
        print("error: no lockstep confirmation from the ground station in time; the run ended", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
