"""Issue 14's learner options (TrainConfig.mask_serviced, target="expected", explore_return), each
against an independent computation: the known fires' own flags, the torch target network, the
sweep chunk's geometry."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from contracts.scenario import load_scenario
from mission.explore_legs import SweepPlan
from policy.api import SartsaPolicy
from policy.discrete_event import FirefightCore
from policy.encoding import TRAVEL_COLUMN
from policy.rollout import run_learning_episode
from policy.sartsa import Learner, ReplayBuffer, TrainConfig, choose_action


def _learner(sc, core, **kw):
    return Learner(sc.map.width_cells * sc.map.height_cells, core.gamma, TrainConfig(**kw))


def _serviced_decisions(core, learner, seeds=range(4), eps=0.6):
    """(observation input, features) of decisions where some known fire has a drop in flight."""
    rng = np.random.default_rng(0)
    out = []
    for seed in seeds:
        core.reset(seed)
        while not core.done:
            inp = core.observation_input()
            feats = learner.featurize(inp, core.team)
            if any(f.being_serviced for f in inp.fires):
                out.append((inp, feats))
            core.step(choose_action(learner, feats, eps, rng))
    return out


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("paper")
    return sc, FirefightCore(sc)


def test_mask_keeps_every_choice_off_fires_with_a_drop_in_flight(paper):
    sc, core = paper
    learner = _learner(sc, core, mask_serviced=True)
    cases = _serviced_decisions(core, learner)
    assert len(cases) > 20
    rng = np.random.default_rng(3)
    pol = SartsaPolicy(learner.net, core.team, {"train_config": dataclasses.asdict(learner.cfg)})
    for inp, feats in cases:
        banned = {i for i, f in enumerate(inp.fires, start=1) if f.being_serviced}  # from the fires, not features
        for eps in (1.0, 0.0):
            assert all(choose_action(learner, feats, eps, rng) not in banned for _ in range(20))
        a = pol.act(inp, rng)
        q = pol.last_q_values
        want = max((i for i in range(len(q)) if i not in banned), key=lambda i: q[i])
        assert a == want and a not in banned
    # random options over the allowed ones only: every allowed option is drawn
    inp, feats = max(cases, key=lambda c: len(c[0].fires))
    banned = {i for i, f in enumerate(inp.fires, start=1) if f.being_serviced}
    drawn = {choose_action(learner, feats, 1.0, rng) for _ in range(400)}
    assert drawn == set(range(len(inp.fires) + 1)) - banned


def test_unmasked_policy_and_learner_keep_the_old_choice(paper):
    """All options off (and old checkpoints, whose train_config lacks them): plain argmax / uniform."""
    sc, core = paper
    learner = _learner(sc, core)
    pol = SartsaPolicy(learner.net, core.team, {"train_config": {"credit": "team"}})
    assert not pol.mask_serviced and not pol.explore_return
    for inp, feats in _serviced_decisions(core, learner, seeds=[1])[:10]:
        assert pol.act(inp, np.random.default_rng(0)) == int(np.argmax(pol.last_q_values))
        r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
        for _ in range(10):  # the same random stream as `rng.random() < eps` then `rng.integers(0, n)`
            a = choose_action(learner, feats, 0.5, r1)
            want = int(r2.integers(0, len(feats.cells))) if r2.random() < 0.5 else int(np.argmax(learner.q_all(feats)))
            assert a == want


@pytest.mark.parametrize("mask", [False, True])
def test_expected_target_is_the_epsilon_greedy_mean_of_the_torch_target_net(paper, mask):
    sc, core = paper
    learner = _learner(sc, core, target="expected", mask_serviced=mask, target_update_interval=3)
    buf = ReplayBuffer(5000, 0)
    run_learning_episode(core, 2, learner, 1.0, np.random.default_rng(1), buf.add)
    for _ in range(4):  # move the nets apart and through one target sync
        learner.update(buf.sample(32))
    learner.eps = 0.3
    checked = 0
    for item in buf.sample(40):
        f = item[4]
        args = [torch.from_numpy(np.asarray(x)) for x in (f.obs_index, f.obs_value, f.g, f.cells, f.f)]
        with torch.no_grad():
            q = learner.target.q_all(*args).double().numpy()
        ok = np.ones(len(q), bool)
        if mask:
            ok[1:] = [bool(v == 0) for v in f.f[1:, 6]]
        want = 0.7 * q[ok].max() + 0.3 * q[ok].mean()
        assert learner.expected_target_q(f) == pytest.approx(want, rel=1e-5, abs=1e-6)
        checked += 1
    assert checked == 40
    loss = learner.loss_on(buf.sample(16))  # and the loss uses it: finite, differentiable
    assert torch.isfinite(loss) and loss.requires_grad


def test_explore_return_is_the_flight_back_to_the_sweep(paper):
    sc, core = paper
    learner = _learner(sc, core, explore_return=True)
    plain = _learner(sc, core)
    rng = np.random.default_rng(2)
    core.reset(4)
    seen_away = 0
    while not core.done and core.n_decisions < 300:
        i = core.current
        inp = core.observation_input()
        ch = core.chunks[i]
        resume = ch.xy2[core.ptr[i]]  # where _start_explore flies first
        pe, pn = inp.scouts_e_n[i]
        want = math.hypot(resume[0] - pe, resume[1] - pn) / sc.scouts.cruise_speed_m_s
        assert inp.explore_return_s == pytest.approx(want, abs=1e-9)
        f = learner.featurize(inp, core.team).f
        assert f[0, TRAVEL_COLUMN] == np.float32(min(want, 3600.0) / 100.0)
        g = plain.featurize(inp, core.team).f
        assert g[0, TRAVEL_COLUMN] == 0.0 and np.array_equal(np.delete(f, 0, 0), np.delete(g, 0, 0))
        seen_away += want > 100.0
        core.step(choose_action(learner, learner.featurize(inp, core.team), 0.5, rng))
    assert seen_away > 5  # after exploits the scout is far from its sweep


def test_ground_station_resume_point_is_where_the_next_explore_leg_transits_to():
    sc = load_scenario("demo")
    plan = SweepPlan.from_scenario(sc, 3)
    for k in range(3):
        for _ in range(5):
            plan.next_leg(k, plan.resume_point(k), 0.0)  # fly a few legs
        far = (plan.resume_point(k)[0] + 900.0, plan.resume_point(k)[1] - 700.0)
        assert plan.next_leg(k, far, 0.0) == plan.resume_point(k)  # the transit leg goes there


def test_bad_target_name_is_refused():
    with pytest.raises(ValueError, match="target must be one of"):
        TrainConfig(target="q-learning")
