"""policy.calibrate: the criteria of docs/results/CALIBRATION.md, recomputed here from their wording,
and the pre-registered candidates (every override a real scenario field, each round-three candidate
C6 plus exactly the change its pre-registration names)."""

import dataclasses
import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from policy.calibrate import CANDIDATES, criteria, service_share

_EPS = ("0", "0.2", "0.4", "0.6", "0.8", "1")


def _res(rng, trials=100):
    """A random evaluation result in `policy.evaluate.evaluate`'s shape."""
    pols = {}
    for name in ["myopic", "coop"] + [f"egreedy:{e}" for e in _EPS]:
        pols[name] = {
            "mean": {"discounted_reward": float(rng.uniform(40, 65)), "t_find_all_s": float(rng.uniform(8e3, 2e4)),
                     "t_extinguish_all_s": float(rng.uniform(1e4, 2.16e4))},
            "se": {"discounted_reward": float(rng.uniform(0.2, 1.5)), "t_find_all_s": 300.0,
                   "t_extinguish_all_s": 300.0},
            "censored": {"t_find_all_s": 0, "t_extinguish_all_s": int(rng.integers(0, trials + 1))},
        }
    return {"trials": trials, "policies": pols}


def _by_the_text(res, share):
    """CALIBRATION.md's criteria, written out again from the pre-registration's sentences."""
    P = res["policies"]
    R = {e: P[f"egreedy:{e}"]["mean"]["discounted_reward"] for e in _EPS}
    best = max(R, key=R.get)
    a = R["0.8"] >= R[best] - P[f"egreedy:{best}"]["se"]["discounted_reward"]
    my, e8 = P["myopic"]["mean"], P["egreedy:0.8"]["mean"]
    b = (e8["t_find_all_s"] < my["t_find_all_s"] and my["t_extinguish_all_s"] < e8["t_extinguish_all_s"]
         and abs(my["discounted_reward"] - e8["discounted_reward"]) <= 2.0)
    gate = (res["trials"] - P["myopic"]["censored"]["t_extinguish_all_s"]) >= 0.5 * res["trials"]
    return {"a": a, "b": b, "c": share >= 1 / 3, "gate": gate}


def test_criteria_match_their_wording_on_random_results():
    rng = np.random.default_rng(14)
    seen = {k: set() for k in ("a", "b", "c", "gate")}
    for _ in range(3000):
        res = _res(rng)
        P = res["policies"]
        if rng.random() < 0.5:  # put (b)'s parts near their boundaries often enough to exercise them
            e8, my = P["egreedy:0.8"]["mean"], P["myopic"]["mean"]
            e8["discounted_reward"] = my["discounted_reward"] + rng.uniform(-2.5, 2.5)
            e8["t_find_all_s"] = my["t_find_all_s"] + rng.uniform(-500, 500)
            e8["t_extinguish_all_s"] = my["t_extinguish_all_s"] + rng.uniform(-500, 500)
        share = float(rng.uniform(0, 1))
        got = criteria(res, {"share": share})
        want = _by_the_text(res, share)
        for k in want:
            assert got[k] == want[k], (k, got, want)
            seen[k].add(want[k])
        assert got["n_met"] == int(want["a"]) + int(want["b"]) + int(want["c"])
    assert all(v == {True, False} for v in seen.values())  # every criterion both passed and failed


def test_criteria_boundaries():
    res = _res(np.random.default_rng(1))
    P = res["policies"]
    for e in _EPS:
        P[f"egreedy:{e}"]["mean"]["discounted_reward"] = 40.0
    P["egreedy:1"]["mean"]["discounted_reward"], P["egreedy:1"]["se"]["discounted_reward"] = 55.0, 0.5
    P["egreedy:0.8"]["mean"]["discounted_reward"] = 54.5  # exactly 1 SE below the best: within
    assert criteria(res, {"share": 1 / 3})["a"] and criteria(res, {"share": 1 / 3})["c"]
    P["egreedy:0.8"]["mean"]["discounted_reward"] = 54.49
    assert not criteria(res, {"share": 0.3})["a"] and not criteria(res, {"share": 0.3})["c"]
    P["myopic"]["censored"]["t_extinguish_all_s"] = 50
    assert criteria(res, {"share": 0.5})["gate"]
    P["myopic"]["censored"]["t_extinguish_all_s"] = 51
    assert not criteria(res, {"share": 0.5})["gate"]


def test_every_candidate_is_a_valid_scenario():
    for name, ov in CANDIDATES.items():
        sc = load_scenario("paper_v1", **ov)
        for key, value in ov.items():
            table, field = key.split(".")
            assert getattr(getattr(sc, table), field) == value, (name, key)


@pytest.mark.parametrize("name, change", [
    ("D1", {"tankers.capacity_drops": 2}),
    ("D2", {"tankers.reload_time_s": 600.0}),
    ("D3", {"tankers.cruise_speed_m_s": 25.0, "tankers.v_min_m_s": 18.0, "tankers.v_max_m_s": 32.0}),
    ("D4", {"tankers.cruise_speed_m_s": 20.0, "tankers.v_min_m_s": 15.0, "tankers.v_max_m_s": 25.0}),
    ("D5", {"scouts.cruise_speed_m_s": 30.0, "scouts.max_speed_m_s": 36.0}),
    ("D6", {"tankers.run_in_m": 1200.0}),
    ("D7", {"tankers.capacity_drops": 2, "tankers.reload_time_s": 300.0}),
    ("D8", {"tankers.capacity_drops": 1}),
])
def test_round_three_candidates_are_c6_plus_their_change(name, change):
    """docs/results/issue14/calibration3/PREREGISTRATION.md's table, field by field."""
    c6, d = load_scenario("paper_v1", **CANDIDATES["C6"]), load_scenario("paper_v1", **CANDIDATES[name])
    assert c6.tankers.cruise_speed_m_s == 30.0 and c6.scouts.cruise_speed_m_s == 20.0 and c6.tankers.run_in_m == 600.0
    diff = {}
    for table in ("map", "fire", "scouts", "tankers", "mission"):
        a, b = dataclasses.asdict(getattr(c6, table)), dataclasses.asdict(getattr(d, table))
        diff.update({f"{table}.{k}": b[k] for k in a if a[k] != b[k]})
    assert diff == change


def test_service_share_is_the_median_of_the_plan_logs_ratio():
    from policy.api import load_policy
    from policy.discrete_event import FirefightCore
    from policy.evaluate import EVAL_SEED_BASE
    from policy.rollout import run_policy_episode

    sc = load_scenario("test")
    got = service_share(sc, 2, 5)
    core, pol, ratios = FirefightCore(sc), load_policy("myopic", sc), []
    for k in range(2):
        run_policy_episode(core, EVAL_SEED_BASE + 5000 + k, pol, np.random.default_rng([5, k, 99]))
        for p in core.plan_log:
            if p.get("t_ub_s") is not None:
                part = p["wait_s"] + p["t_ub_s"]
                ratios.append(part / (p["travel_s"] + p["observe_s"] + part))
    assert ratios, "the test scenario dispatched nothing"
    assert got["n"] == len(ratios)
    assert math.isclose(got["share"], float(np.median(ratios)), rel_tol=1e-12)
    assert 0.0 < got["share"] <= 1.0


@pytest.mark.parametrize("argv, message", [
    (["--candidates", "C3,X9"], "unknown candidate(s) X9"),
    (["--candidates", ","], "(none given)"),
    (["--candidates", "C3", "--trials", "1"], "--trials must be at least 2"),
])
def test_bad_arguments_are_clear_errors_before_any_run(tmp_path, capsys, argv, message):
    from policy.calibrate import main

    with pytest.raises(SystemExit) as e:
        main([*argv, "--json", str(tmp_path / "out.json")])
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()
