"""models.reward: the one reward, against hand computation and a brute-force recomputation.

The brute force below does not run the ledger: it reads the spotting tree of a whole history
and writes each spot's value in closed form, ``b(child j of p) = b(p) q^j (1 - q)`` and
``value at death = b(k) q^(children born before its death)`` with ``q = 1 / (1 + f)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from models.reward import (
    Impulse,
    RewardEvent,
    RewardLedger,
    RewardRule,
    discounted_reward,
    discounted_reward_curve,
    from_truth_event,
    from_world_event,
    reward_impulses,
    truth_history,
)
from models.world import DropFootprint, FireWorld


def ign(t, sid, i0=1.0, parent=-1):
    return RewardEvent(t, "ignite", sid, parent, i0)


def out(t, sid, cause="retardant"):
    return RewardEvent(t, "out", sid, cause=cause)


def drop(t, sid):
    return RewardEvent(t, "drop", sid)


def brute_force(hist, gamma, f) -> tuple[float, dict[int, float]]:
    """(discounted reward, undiscounted reward per spot) from the closed form."""
    q = 1.0 / (1.0 + f)
    born, death, children = {}, {}, {}
    drops = {(e.spot_id, e.t_s) for e in hist if e.kind == "drop"}
    for e in hist:
        if e.kind == "ignite" and e.spot_id not in born:
            born[e.spot_id] = e
            if e.parent >= 0:
                children.setdefault(e.parent, []).append(e)
        elif e.kind == "out" and e.spot_id not in death:
            cause = e.cause or ("retardant" if (e.spot_id, e.t_s) in drops else "decay")
            death[e.spot_id] = (e.t_s, cause)
    roots = [e for e in born.values() if e.parent < 0]
    total = sum(e.intensity_kw_m for e in roots)

    def t_death(k):
        return death.get(k, (math.inf, ""))[0]

    def birth_value(k) -> float:
        e = born[k]
        if e.parent < 0:
            return 100.0 * e.intensity_kw_m / total
        if e.parent not in born or e.t_s > t_death(e.parent):
            return 0.0  # spotted by a spot that is not there (out already, or never ignited)
        j = [c.spot_id for c in children[e.parent]].index(k)
        return birth_value(e.parent) * q**j * (1.0 - q)

    earned = {}
    for k, (t, cause) in death.items():
        if cause != "retardant" or k not in born:
            continue
        n_before = sum(1 for c in children.get(k, []) if c.t_s <= t)
        earned[k] = birth_value(k) * q**n_before
    disc = sum(r * gamma ** death[k][0] for k, r in earned.items())
    return disc, earned


def check(hist, gamma, f, want_earned: dict[int, float]):
    imps = reward_impulses(hist, f)
    got = {i.spot_id: i.reward for i in imps}
    assert got.keys() == {k for k, v in want_earned.items() if v > 0}
    for k, v in got.items():
        assert v == pytest.approx(want_earned[k], rel=1e-12)
    bf_disc, bf_earned = brute_force(hist, gamma, f)
    assert {k: v for k, v in bf_earned.items() if v > 0} == pytest.approx(got, rel=1e-12)
    rule = RewardRule(gamma, f)
    assert discounted_reward(hist, rule) == pytest.approx(bf_disc, rel=1e-12)
    curve = discounted_reward_curve(hist, rule)
    assert [t for t, _ in curve] == [i.t_s for i in imps]
    assert (curve[-1][1] if curve else 0.0) == discounted_reward(hist, rule)
    return imps


# ---------------------------------------------------------------- hand-made histories
def test_natural_burn_out_earns_nothing_and_its_share_is_gone():
    hist = [ign(0, 0, 100.0), ign(0, 1, 300.0), out(10, 0, "decay"), drop(20, 1), out(20, 1)]
    imps = check(hist, 0.9, 0.5, {1: 75.0})
    assert imps == [Impulse(20, 1, 75.0)]
    assert discounted_reward(hist, RewardRule(0.9, 0.5)) == pytest.approx(75.0 * 0.9**20, rel=1e-15)


def test_spotted_children_split_their_parents_share_and_the_total_stays_100():
    # f = 0.5: a child takes 1/3 of its parent's remaining share, the parent keeps 2/3
    hist = [ign(0, 0, 200.0), ign(0, 1, 200.0),
            ign(5, 2, 40.0, parent=0),   # 2: 50/3,   0: 100/3
            ign(8, 3, 30.0, parent=0),   # 3: 100/9,  0: 200/9
            ign(9, 4, 7.0, parent=2),    # 4: 50/9,   2: 100/9
            out(11, 1), out(12, 0), out(13, 2), out(14, 3), out(15, 4)]
    want = {0: 200 / 9, 1: 50.0, 2: 100 / 9, 3: 100 / 9, 4: 50 / 9}
    imps = check(hist, 0.99, 0.5, want)
    assert sum(i.reward for i in imps) == pytest.approx(100.0, abs=1e-12)
    # the child's own intensity does not enter: its value is a share of its parent's
    other = [RewardEvent(e.t_s, e.kind, e.spot_id, e.parent, 999.0, e.cause) if e.parent >= 0 else e for e in hist]
    assert reward_impulses(other, 0.5) == imps


def test_child_of_a_parent_that_burns_out_keeps_its_share():
    hist = [ign(0, 0), ign(0, 1), ign(2, 2, parent=0), out(4, 0, "decay"), out(6, 2), out(7, 1, "decay")]
    check(hist, 0.95, 0.5, {2: 50 / 3})


def test_re_ignition_and_repeated_outs_earn_once():
    hist = [ign(0, 0), ign(0, 1), out(5, 0), ign(6, 0), out(9, 0), out(9, 0), out(12, 1, "decay"), out(13, 1)]
    check(hist, 0.9, 0.5, {0: 50.0})
    with pytest.raises(ValueError, match="initial spot 7"):
        reward_impulses([ign(0, 0), out(3, 0), ign(4, 7)], 0.5)  # a new initial spot mid-episode


def test_multiple_drops_and_a_cause_read_from_the_drop_events():
    # cause "" (unknown): an out at the time of a drop on that spot is a retardant kill
    hist = [ign(0, 0, 1.0), ign(0, 1, 3.0), drop(3, 0), drop(4, 1), drop(7, 0), out(7, 0, ""), drop(9, 1),
            out(30, 1, "")]
    check(hist, 0.9, 0.5, {0: 25.0})


def test_empty_and_drop_only_histories():
    assert reward_impulses([], 0.5) == []
    assert discounted_reward([ign(0, 0), drop(1, 0)], RewardRule(0.9, 0.5)) == 0.0


# ---------------------------------------------------------------- event conversion
def test_truth_payloads_and_stand_ins_for_spots_only_snapshots_show():
    evs = [{"t": 0.0, "kind": "ignite", "spot_id": 0, "detail": "initial", "intensity_kw_m": 100.0},
           {"t": 2.0, "kind": "ignite", "spot_id": 2, "detail": "spotting:0", "intensity_kw_m": 9.0},
           {"t": 3.0, "kind": "all_found", "spot_id": None, "detail": "2 live spots seen", "intensity_kw_m": 0.0},
           {"t": 5.0, "kind": "drop", "spot_id": 1, "detail": "c=0.0100", "intensity_kw_m": 0.1},
           {"t": 5.0, "kind": "out", "spot_id": 1, "detail": "retardant", "intensity_kw_m": 0.1},
           {"t": 6.0, "kind": "out", "spot_id": 2, "detail": "retardant", "intensity_kw_m": 0.1},
           {"t": 7.0, "kind": "out", "spot_id": 0, "detail": "decay", "intensity_kw_m": 0.1},
           {"t": 7.0, "kind": "all_out", "spot_id": None, "detail": "", "intensity_kw_m": 0.0}]
    assert from_truth_event(evs[2]) is None and from_truth_event(evs[-1]) is None
    # spot 1 (initial, I0 300) ignited before the log started: only a snapshot shows it
    snaps = [(1.0, {"id": 1, "parent": -1, "initial_intensity_kw_m": 300.0}),
             (1.0, {"id": 0, "parent": -1, "initial_intensity_kw_m": 100.0})]
    hist = truth_history(evs, snaps)
    assert hist[0] == RewardEvent(-math.inf, "ignite", 1, -1, 300.0)
    assert [e.kind for e in hist[1:]] == ["ignite", "ignite", "drop", "out", "out", "out"]
    assert hist[2] == RewardEvent(2.0, "ignite", 2, 0, 9.0) and hist[5].cause == "retardant"
    # spot 1: 75; spot 2: 1/3 of spot 0's 25
    assert {i.spot_id: i.reward for i in reward_impulses(hist, 0.5)} == pytest.approx({1: 75.0, 2: 25 / 3})
    assert truth_history(evs) == [e for e in map(from_truth_event, evs) if e is not None]


# ---------------------------------------------------------------- real world histories
def _world_history(seed: int, n_drops: int = 40):
    """A FireWorld with heavy spotting, hit by drops on random live spots: burn-outs, children,
    grandchildren, survivals and kills."""
    sc = load_scenario("demo", **{"fire.spotting_rate_per_s": 3e-3, "fire.decay_lambda": 0.02})
    w = FireWorld(sc, seed=seed)
    rng = np.random.default_rng(seed)
    t = 0.0
    for _ in range(n_drops):
        t += float(rng.uniform(20.0, 120.0))
        w.advance_to(t)
        ids, xy = w.positions()
        if len(ids):
            k = int(rng.integers(len(ids)))
            w.apply_drop(DropFootprint(xy[k, 0], xy[k, 1], float(rng.uniform(0, 6.28)), 120.0, 40.0))
    w.advance_to(t + 3000.0)
    return sc, w


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_world_histories_against_the_brute_force(seed):
    sc, w = _world_history(seed)
    hist = [from_world_event(e) for e in w.events]
    causes = {e.cause for e in hist if e.kind == "out"}
    assert causes == {"retardant", "decay"} and any(e.parent >= 0 for e in hist if e.kind == "ignite")
    rule = RewardRule.from_scenario(sc)
    disc, earned = brute_force(hist, rule.gamma_per_s, rule.spotting_fraction)
    imps = reward_impulses(hist, rule.spotting_fraction)
    assert {i.spot_id: i.reward for i in imps} == pytest.approx({k: v for k, v in earned.items() if v > 0}, rel=1e-12)
    assert discounted_reward(hist, rule) == pytest.approx(disc, rel=1e-12)
    # the whole value is conserved: earned + burnt out + still alive = 100
    led = RewardLedger(rule.spotting_fraction)
    lost = 0.0
    for e in hist:
        if e.kind == "out" and e.cause == "decay":
            lost += led.share(e.spot_id)
        led.feed(e)
    assert sum(i.reward for i in imps) + lost + sum(led.value.values()) == pytest.approx(100.0, abs=1e-9)
