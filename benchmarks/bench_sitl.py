"""SITL benchmark: real-time factor of the whole lockstep SITL for the ``demo`` team (3 F450
scouts + 2 C130 tankers) -- JSBSim, autopilots, MAVLink endpoints (telemetry at the default
rates to a UDP address), fire world, cameras and referee -- next to JSBSim stepping the same
five aircraft alone (the ceiling) and the vehicles without MAVLink, measured in the same run.
"""

from __future__ import annotations

import socket
import statistics
import time

from benchmarks.bench_flight import _time_bare  # JSBSim alone: the ceiling, measured one way

__all__ = ["run"]

_CMD = "python -m benchmarks sitl"



def _sink_port() -> tuple[socket.socket, int]:
    """A bound UDP socket nobody reads: sendto costs what it costs with a real GCS listening."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, s.getsockname()[1]


def _fly(team, scenario) -> None:
    """Scouts armed and climbing to a GUIDED target over the map; tankers in their holding pattern."""
    from contracts.vehicle import CopterMode

    for i, v in enumerate(x for x in team if x.kind == "scout"):
        v.set_mode(CopterMode.GUIDED)
        v.arm(True)
        v.takeoff(scenario.scouts.altitude_m)
        v._bench_target = (100.0 + 150.0 * i, 500.0)


def _send_targets(team, scenario) -> None:
    for v in team:
        tgt = getattr(v, "_bench_target", None)
        if tgt is not None:
            v.goto(tgt[0], tgt[1], scenario.scouts.altitude_m)


def _time_vehicles(scenario, sim_s: float, warm_s: float) -> float:
    from sitl.vehicles import make_team

    team = make_team(scenario)
    _fly(team, scenario)
    dt = 1.0 / scenario.sim.autopilot_rate_hz
    n_warm, n = int(warm_s / dt), int(sim_s / dt)
    for k in range(1, n_warm + 1):
        for v in team:
            v.step_to(k * dt)
    _send_targets(team, scenario)
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(n_warm + 1, n_warm + n + 1):
        for v in team:
            v.step_to(k * dt)
    return sim_s / (time.perf_counter() - t0), sim_s / (time.process_time() - c0)


def _time_sitl(scenario, sim_s: float, warm_s: float) -> tuple[float, float, int]:
    from sitl.runner import RunnerConfig, SitlRunner

    sink, port = _sink_port()
    runner = SitlRunner(scenario, RunnerConfig(speedup=0.0, out_addrs=(("127.0.0.1", port),), base_port=0,
                                               zenoh=False))
    try:
        _fly(runner.vehicles, scenario)
        n_warm, n = int(warm_s / runner.dt_s), int(sim_s / runner.dt_s)
        for _ in range(n_warm):
            runner.step()
        _send_targets(runner.vehicles, scenario)
        tx0 = sum(ep.stats.tx_messages for ep in runner.endpoints)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            runner.step()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        tx = sum(ep.stats.tx_messages for ep in runner.endpoints) - tx0
        return sim_s / wall, sim_s / cpu, tx
    finally:
        runner.close()
        sink.close()


def run(quick: bool = False) -> str:
    from contracts.scenario import load_scenario

    sc = load_scenario("demo")
    reps = 1 if quick else 5
    sim_s, warm_s = (15.0, 10.0) if quick else (120.0, 20.0)
    rows = {"bare": [], "veh": [], "full": []}
    msgs = []
    for _ in range(reps):  # interleaved, so all three see the same machine load
        rows["bare"].append(_time_bare(sc, sim_s))
        rows["veh"].append(_time_vehicles(sc, sim_s, warm_s))
        wall_rtf, cpu_rtf, tx = _time_sitl(sc, sim_s, warm_s)
        rows["full"].append((wall_rtf, cpu_rtf))
        msgs.append(tx / sim_s)
    med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for k, v in rows.items()}
    (mb, cb), (mv, cv), (mf, cf) = med["bare"], med["veh"], med["full"]
    verdict = "met" if mf >= 30 else "NOT met"
    lines = [
        "## SITL: lockstep runner with MAVLink (demo team)",
        "",
        f"`{_CMD}` — scenario `demo` ({sc.scouts.count} F450 scouts + {sc.tankers.count} C130 tankers), "
        f"JSBSim {sc.sim.jsbsim_rate_hz:g} Hz, autopilots and lockstep frame {sc.sim.autopilot_rate_hz:g} Hz, "
        f"world/cameras {sc.sim.world_rate_hz:g} Hz; {sim_s:g} sim-s timed after {warm_s:g} s of climb-out, "
        f"median of {reps}. Scouts on GUIDED legs at search altitude, tankers in their holding pattern; "
        f"every vehicle streams its default telemetry ({statistics.median(msgs):.0f} messages per sim-s in "
        "all) to a UDP socket. Zenoh off (the referee publishes about once per sim-s).",
        "",
        "| configuration | real-time factor, wall (median) | ratio to ceiling | per CPU second (median) | ratio |",
        "|---|---:|---:|---:|---:|",
        f"| JSBSim alone, same five aircraft, fixed inputs (ceiling) | {mb:.0f}x | 1.00 | {cb:.0f}x | 1.00 |",
        f"| vehicles + autopilots, no MAVLink, no world | {mv:.0f}x | {mv / mb:.2f} | {cv:.0f}x | {cv / cb:.2f} |",
        f"| whole SITL: + MAVLink endpoints, world, cameras, referee (`sitl.runner`) | {mf:.0f}x | {mf / mb:.2f} "
        f"| {cf:.0f}x | {cf / cb:.2f} |",
        "",
        "The machine is shared by several jobs: the CPU-time column (sim seconds per CPU second of this",
        "process) is the steadier comparison; the wall column is what a user sees.",
        "",
        f"Goal: >= 30x real time for the demo team on this 2-core machine: {verdict}.",
    ]
    return "\n".join(lines)
