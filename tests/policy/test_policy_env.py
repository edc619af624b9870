"""The MA-POSMDP environment: PettingZoo conformance, determinism, rewards, detection, timing."""

import math

import numpy as np
import pytest
from pettingzoo.test import api_test

from contracts.scenario import load_scenario
from policy.baselines import CoopGreedy, EpsilonGreedy
from policy.discrete_event import FirefightCore
from policy.durations import TeamModel
from policy.env import make_env


@pytest.fixture(scope="module")
def test_sc():
    return load_scenario("test")


def test_pettingzoo_api_test_passes_on_test_and_paper_scenarios(test_sc):
    api_test(make_env(test_sc), num_cycles=300, verbose_progress=False)
    api_test(make_env(load_scenario("paper")), num_cycles=40, verbose_progress=False)


def _trace(sc, seed, eps=0.6, n_max=400):
    core = FirefightCore(sc)
    core.reset(seed)
    pol, rng, out = EpsilonGreedy(eps), np.random.default_rng(3), []
    while not core.done and len(out) < n_max:
        inp = core.observation_input()
        a = pol.act(inp, rng)
        out.append((core.current, round(core.t, 9), a, len(inp.fires)))
        core.step(a)
    return out, list(core.reward_log)


def test_same_seed_same_episode_other_seed_other_episode():
    sc = load_scenario("paper")
    a, ra = _trace(sc, 11)
    b, rb = _trace(sc, 11)
    c, _ = _trace(sc, 12)
    assert a == b and ra == rb and len(a) > 50
    assert a != c


def test_aec_selection_is_the_agent_whose_event_fired(test_sc):
    env = make_env(load_scenario("paper"))
    env.reset(seed=4)
    times = []
    for _ in range(60):
        agent = env.agent_selection
        assert env.possible_agents.index(agent) == env.core.current
        times.append(env.infos[agent]["t_s"])
        mask = env.observe(agent)["action_mask"]
        assert mask[0] == 1 and mask.sum() == 1 + len(env.core.tracks)
        env.step(0)
    assert all(t1 >= t0 for t0, t1 in zip(times, times[1:]))  # continuous time only moves forward


def test_total_reward_is_100_when_the_team_puts_every_spot_out(test_sc):
    core, team, n_all_out = FirefightCore(test_sc), TeamModel.from_scenario(test_sc), 0
    for seed in range(6):
        core.reset(seed)
        pol, rng = CoopGreedy(team), np.random.default_rng(seed)
        while not core.done:
            core.step(pol.act(core.observation_input(), rng))
        outs = [ev for ev in core.world.events if ev.kind == "out"]
        m = core.metrics()
        disc = sum(r * core.gamma ** t for t, r in core.reward_log)
        assert m.discounted_reward == pytest.approx(disc)
        if m.extinguished_all and all(ev.detail == "retardant" for ev in outs):
            n_all_out += 1
            assert m.total_reward == pytest.approx(100.0, abs=1e-9)
            assert m.t_extinguish_all_s == pytest.approx(max(ev.t_s for ev in outs))
    assert n_all_out >= 3


def test_explore_stops_where_the_fov_sees_a_new_fire():
    """A fire found by an explore was inside the FOV box (3x3 cells) of the cell where the scout stopped,
    at the time the sweep step was taken (the spot has moved on since, in a straight line)."""
    sc = load_scenario("paper", **{"scouts.fov_cells": 3})
    core = FirefightCore(sc)
    core.reset(21)
    decided_at, checked = {}, 0
    while not core.done and checked < 15:
        before = set(core.tracks)
        decided_at[core.current] = core.t
        core.step(0)
        if core.done:
            break
        j = core.current
        here = core.scout_pos[j]
        for tid in set(core.tracks) - before:
            tr = core.tracks[tid]
            if tr.found_by != j:
                continue
            s = core.world.spot(tr.spot_id)
            back = core.t - decided_at[j]
            x0, y0 = s.x_m - s.vx_m_s * back, s.y_m - s.vy_m_s * back
            assert abs(math.floor(x0 / 10) - math.floor(here[0] / 10)) <= 1
            assert abs(math.floor(y0 / 10) - math.floor(here[1] / 10)) <= 1
            checked += 1
    assert checked >= 5


def test_scout_becomes_idle_only_after_its_drop_and_t_ub_covers_it(test_sc):
    core = FirefightCore(test_sc)
    core.reset(2)
    n = 0
    while not core.done and n < 10:
        if core.tracks:
            t0 = core.t
            n_drops = core.n_drops
            core.step(1)
            if core.done:
                break
            assert core.n_drops == n_drops + 1 or not core.tracks or core.t > t0
            drops = [ev for ev in core.world.events if ev.kind == "drop"]
            if core.n_drops > n_drops:
                assert max(ev.t_s for ev in drops) <= core.t + 1e-9
                n += 1
        else:
            core.step(0)
    assert n >= 2


@pytest.mark.parametrize("name,overrides", [
    ("paper", {}),
    ("demo", {"fire.spotting_rate_per_s": 3e-3, "fire.decay_lambda": 0.02}),  # children and burn-outs
])
def test_episode_reward_is_models_reward_of_the_worlds_own_events(name, overrides):
    """The env earns exactly what models.reward gives for its world's event list (no copy of the rule)."""
    from models.reward import RewardRule, discounted_reward, from_world_event, reward_impulses

    sc = load_scenario(name, **overrides)
    rule = RewardRule.from_scenario(sc)
    core, seen = FirefightCore(sc), set()
    for seed in range(3):
        core.reset(seed)
        pol, rng = EpsilonGreedy(0.3), np.random.default_rng(seed)
        while not core.done:
            core.step(pol.act(core.observation_input(), rng))
        hist = [from_world_event(e) for e in core.world.events]
        assert core.metrics().discounted_reward == discounted_reward(hist, rule)
        assert core.reward_log == [(i.t_s, i.reward) for i in reward_impulses(hist, rule.spotting_fraction)]
        seen |= {(e.kind, e.detail.split(":")[0]) for e in core.world.events if e.kind != "drop"}
    if name == "demo":
        assert {("out", "decay"), ("out", "retardant"), ("ignite", "spotting")} <= seen
