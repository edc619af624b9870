"""Flight benchmark: real-time factor of the demo team (3 F450 scouts + 2 C130 tankers) flying
with our autopilots, next to JSBSim stepping the same five aircraft alone (the ceiling).

No MAVLink and no world here (that is ``bench_sitl``'s job): this isolates what the vehicles
and their autopilots cost on top of JSBSim itself.
"""

from __future__ import annotations

import statistics
import time

__all__ = ["run"]

_CMD = "python -m benchmarks flight"


def _bare_fdms(scenario):
    """The five aircraft as bare JSBSim instances with fixed inputs (hover / trimmed cruise)."""
    from sitl.vehicles import ScoutVehicle, TankerVehicle, make_team

    team = make_team(scenario)
    fdms = []
    for v in team:
        fdm = v.fdm
        if isinstance(v, ScoutVehicle):  # airborne hover on the F450's own rate loops
            fdm["ic/h-agl-ft"] = 100.0
            fdm.run_ic()
            fdm["fcs/ScasEngage"] = 1.0
            fdm["fcs/throttle-cmd-norm"] = v.ap.params["MOT_THST_HOVER"]
        else:
            assert isinstance(v, TankerVehicle)
        fdms.append(fdm)
    return fdms


def _time_bare(scenario, sim_s: float) -> tuple[float, float]:
    """(wall-clock, CPU-time) real-time factors of JSBSim alone."""
    fdms = _bare_fdms(scenario)
    n = int(sim_s * scenario.sim.jsbsim_rate_hz)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        for fdm in fdms:
            fdm.run()
    return sim_s / (time.perf_counter() - t0), sim_s / (time.process_time() - c0)


def _team_flying(scenario):
    """The demo team in its working state: scouts airborne on GUIDED legs, tankers holding."""
    from contracts.vehicle import CopterMode
    from sitl.vehicles import make_team

    team = make_team(scenario)
    scouts = [v for v in team if v.kind == "scout"]
    for v in scouts:
        v.set_mode(CopterMode.GUIDED)
        v.arm(True)
        v.takeoff(scenario.scouts.altitude_m)
    t = 0.0
    while t < 20.0:  # climb out (not timed)
        t += 0.5
        for v in team:
            v.step_to(t)
    for i, v in enumerate(scouts):
        v.goto(100.0 + 150.0 * i, 500.0, scenario.scouts.altitude_m)
    return team, t


def _time_team(scenario, sim_s: float, step_s: float = 0.05) -> tuple[float, float, int]:
    """(wall-clock, CPU-time) real-time factors of the team, and how many crashed."""
    team, t = _team_flying(scenario)
    t_end = t + sim_s
    t0, c0 = time.perf_counter(), time.process_time()
    while t < t_end - 1e-9:
        t += step_s
        for v in team:
            v.step_to(t)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    crashed = sum(getattr(v, "crashed", False) for v in team)
    return sim_s / wall, sim_s / cpu, crashed


def run(quick: bool = False) -> str:
    from contracts.scenario import load_scenario
    from sitl.jsbsim_props import quiet_stdio  # noqa: F401 - JSBSim import check

    sc = load_scenario("demo")
    reps = 1 if quick else 5
    sim_s = 20.0 if quick else 120.0
    bare, ours, crashed = [], [], 0
    for _ in range(reps):  # interleaved, so both see the same machine load
        bare.append(_time_bare(sc, sim_s))
        *rtf, c = _time_team(sc, sim_s)
        ours.append(rtf)
        crashed += c
    mb, mo = statistics.median(b[0] for b in bare), statistics.median(o[0] for o in ours)
    cb, co = statistics.median(b[1] for b in bare), statistics.median(o[1] for o in ours)
    n_s, n_t = sc.scouts.count, sc.tankers.count
    rate, ap = sc.sim.jsbsim_rate_hz, sc.sim.autopilot_rate_hz
    lines = [
        "## Flight: JSBSim vehicles + onboard autopilots",
        "",
        f"`{_CMD}` — scenario `demo` ({n_s} F450 scouts + {n_t} C130 tankers), JSBSim at {rate:g} Hz,",
        f"autopilots at {ap:g} Hz, {sim_s:g} s of flight per repetition, median of {reps}; scouts on",
        "GUIDED legs at search altitude, tankers in their holding pattern. No MAVLink, no world.",
        "",
        "| configuration | real-time factor, wall clock | ratio | per CPU second | ratio |",
        "|---|---:|---:|---:|---:|",
        f"| JSBSim alone, same five aircraft, fixed inputs (ceiling) | {mb:.0f}x | 1.00 | {cb:.0f}x | 1.00 |",
        f"| our vehicles + autopilots (`sitl.vehicles.make_team`) | {mo:.0f}x | {mo / mb:.2f} | {co:.0f}x | "
        f"{co / cb:.2f} |",
        "",
        "Wall clock is what a run sees on this shared 2-core machine; \"per CPU second\" (simulated",
        "seconds per second of this process's CPU time) is what the code costs, whatever the load.",
        "",
        f"Goal for the whole SITL with MAVLink: >= 30x. Crashed vehicles over all runs: {crashed}.",
    ]
    return "\n".join(lines)
