"""The planner's start pose of a free tanker against a JSBSim tanker flown back to its staging
point (the demo's C130 and autopilot in GUIDED: the straight in, the loiter entry, the circle).

Wherever the ground station counts the tanker as free (``mission.planning.start_track``: on
its loiter circle, or on the straight in far enough out), ``start_pose`` must be where the
vehicle is once the mission would take over: on the circle after the planner's lead (hand-over
+ roll reversal), inbound after the hand-over + ``AUTO_MARGIN_S`` (then AUTO turns it). The
states it excludes - joining the circle, where the flown demo's three T_UB overruns were
dispatched (issue 14) - are shown to be ones the circle model (``pose_along_turn`` about the
staging point, the only model before) gets badly wrong.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from tanker_approach import approach

from contracts.scenario import load_scenario
from contracts.vehicle import MavResult, PlaneMode
from mission.planning import AUTO_MARGIN_S, ROLL_REVERSAL_S, pose_along_turn, start_pose, start_track
from sitl.vehicles import TankerVehicle

pytest.importorskip("jsbsim")

HANDOVER_S = 2.0  # the ground station's estimate before its first sortie (TankerMachine)
DT_S = 0.25


def _flight(sc, start_en, heading_deg, staging, t_end_s):
    v = TankerVehicle(4, sc, (*start_en, sc.tankers.altitude_m), heading_deg=heading_deg)
    assert v.set_mode(PlaneMode.GUIDED) == MavResult.ACCEPTED
    assert v.goto(*staging, sc.tankers.altitude_m) == MavResult.ACCEPTED
    rows = []
    t = 0.0
    while t < t_end_s:
        t += DT_S
        v.step_to(t)
        p, vel = v.position_enu_m, v.velocity_enu_m_s
        rows.append((v.t_s, p[0], p[1], vel[0], vel[1]))
    return np.array(rows)


def _check(tr, staging, hold_m, near_m):
    """(samples judged, worst position / heading errors by track, worst circle-model heading
    error over the excluded samples)."""
    worst = {"circle": [0.0, 0.0], "inbound": [0.0, 0.0]}
    n = {"circle": 0, "inbound": 0}
    excluded_hdg = 0.0
    for i, (_t, e, nn, ve, vn) in enumerate(tr):
        if math.hypot(e - staging[0], nn - staging[1]) > near_m:
            continue
        track = start_track(e, nn, ve, vn, staging, hold_m, HANDOVER_S)
        dt = HANDOVER_S + (ROLL_REVERSAL_S if track == "circle" else AUTO_MARGIN_S)
        j = i + int(round(dt / DT_S))
        if j >= len(tr):
            break
        _, e2, n2, ve2, vn2 = tr[j]
        h2 = math.atan2(ve2, vn2)
        if track is None:
            ce, cn, ch = pose_along_turn(e, nn, ve, vn, staging, HANDOVER_S + ROLL_REVERSAL_S)
            k = i + int(round((HANDOVER_S + ROLL_REVERSAL_S) / DT_S))
            if k < len(tr):
                hk = math.atan2(tr[k, 3], tr[k, 4])
                excluded_hdg = max(excluded_hdg, abs(math.degrees((ch - hk + math.pi) % (2 * math.pi) - math.pi)))
            continue
        pe, pn, ph = start_pose(track, e, nn, ve, vn, staging, dt)
        n[track] += 1
        w = worst[track]
        w[0] = max(w[0], math.hypot(pe - e2, pn - n2))
        w[1] = max(w[1], abs(math.degrees((ph - h2 + math.pi) % (2 * math.pi) - math.pi)))
    return n, worst, excluded_hdg


def _run(bearing_deg: float, t_end_s: float):
    """Fly back from 2.5 km out on ``bearing_deg`` (from the staging point) and judge the samples."""
    sc = load_scenario("demo")
    staging, hold, near, start, heading_deg = approach(sc, bearing_deg)
    tr = _flight(sc, start, heading_deg, staging, t_end_s)
    return _check(tr, staging, hold, near)


def _assert_ok(n, worst, excluded_hdg):
    # at 0.25 s steps: the straight in between the loiter circle + 3 s of flight and two turn radii
    assert n["inbound"] >= 5 and n["circle"] >= 400, n
    assert worst["inbound"][0] < 5.0 and worst["inbound"][1] < 1.0, worst
    assert worst["circle"][0] < 80.0 and worst["circle"][1] < 8.0, worst
    # what the rule leaves out is what the circle model cannot predict (the overruns' states)
    assert excluded_hdg > 60.0


def test_start_pose_matches_the_flown_tanker_in_and_on_its_loiter_circle():
    """From the map side (east-north-east), 260 s sim: the straight in, the loiter entry, ~2 laps."""
    _assert_ok(*_run(66.0, 260.0))


@pytest.mark.slow
@pytest.mark.parametrize("bearing_deg", [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0])
def test_start_pose_from_every_side(bearing_deg):
    _assert_ok(*_run(bearing_deg, 400.0))
