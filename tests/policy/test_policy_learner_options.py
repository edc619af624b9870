"""Issue 14's learner options (TrainConfig.mask_serviced, target="expected", explore_return), each
against an independent computation: the known fires' own flags, the torch target network, the
sweep chunk's geometry."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from contracts.scenario import load_scenario
from mission.explore_legs import SweepPlan
from policy.api import SartsaPolicy, load_policy
from policy.baselines import Myopic
from policy.discrete_event import FirefightCore
from policy.encoding import TRAVEL_COLUMN
from policy.rollout import run_learning_episode, run_policy_episode
from policy.sartsa import Learner, ReplayBuffer, TrainConfig, choose_action
from policy.train import main as train_main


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
            core.step(choose_action(learner, feats, eps, rng, inp))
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


# ------------------------------------------------------------------ behaviour "myopic" (policy improvement over myopic)
def test_myopic_behaviour_without_noise_flies_the_myopic_baselines_episode(paper):
    """eps = 0: the learner's behaviour is exactly the evaluated baseline (same worlds, same metrics), and Q is
    never asked (the non-random choice is the heuristic's, also at a time-limit cut)."""
    sc, core = paper
    learner = _learner(sc, core, behaviour="myopic")
    for seed in (0, 1):
        items = []
        m = run_learning_episode(core, seed, learner, 0.0, np.random.default_rng(0), items.append)
        ref, _ = run_policy_episode(core, seed, Myopic(), np.random.default_rng(0))
        assert m == ref
        assert len(items) == m.n_decisions  # one transition per decision (each scout's last one closed at the end)
    assert learner._np is None


def test_myopic_behaviour_under_the_mask_takes_the_oldest_own_fire_without_a_drop_in_flight(paper):
    sc, core = paper
    learner = _learner(sc, core, behaviour="myopic", mask_serviced=True)
    cases = _serviced_decisions(core, learner, seeds=range(3))
    rng = np.random.default_rng(5)
    n_own_serviced = 0
    for inp, feats in cases:
        own = [(f.track_id, i) for i, f in enumerate(inp.fires, start=1) if f.found_by == inp.agent_index]
        free = [(t, i) for t, i in own if not inp.fires[i - 1].being_serviced]  # from the fires, not the features
        n_own_serviced += len(free) < len(own)
        assert choose_action(learner, feats, 0.0, rng, inp) == (min(free)[1] if free else 0)
    assert n_own_serviced > 5  # the mask changed myopic's choice in some of these decisions


def test_myopic_behaviour_with_noise_explores_the_other_options(paper):
    sc, core = paper
    learner = _learner(sc, core, behaviour="myopic")
    cases = [(inp, feats) for inp, feats in _serviced_decisions(core, learner, seeds=range(2)) if len(inp.fires) >= 3]
    rng = np.random.default_rng(9)
    inp, feats = cases[0]
    picks = {choose_action(learner, feats, 0.5, rng, inp) for _ in range(400)}
    assert picks == set(range(len(inp.fires) + 1))


def test_bad_behaviour_settings_are_refused():
    with pytest.raises(ValueError, match="behaviour must be one of"):
        TrainConfig(behaviour="coop")
    with pytest.raises(ValueError, match="expected target"):
        TrainConfig(behaviour="myopic", target="expected")
    with pytest.raises(ValueError, match="eps_start must be in"):
        TrainConfig(eps_start=1.5)
    with pytest.raises(ValueError, match="eps_decay_fraction"):
        TrainConfig(eps_decay_fraction=0.0)


def test_train_cli_records_the_behaviour_and_epsilon_schedule(tmp_path, capsys):
    out = tmp_path / "run"
    assert train_main(["--scenario", "test", "--episodes", "3", "--seed", "1", "--out", str(out), "--quiet",
                       "--no-tensorboard", "--eval-every", "0", "--behaviour", "myopic", "--eps-start", "0.2",
                       "--eps-end", "0.05", "--eps-decay-fraction", "1.0", "--mask-serviced"]) == 0
    tc = json.loads((out / "config.json").read_text())["train_config"]
    assert (tc["behaviour"], tc["eps_start"], tc["eps_end"], tc["eps_decay_fraction"]) == ("myopic", 0.2, 0.05, 1.0)
    with open(out / "metrics.csv") as fh:
        eps = [float(r["epsilon"]) for r in csv.DictReader(fh)]
    assert eps == pytest.approx([0.2, 0.2 - 0.15 / 3, 0.2 - 0.3 / 3], abs=1e-4)
    pol = load_policy(str(out / "checkpoint.pt"), load_scenario("test"))  # an ordinary, greedy checkpoint
    assert isinstance(pol, SartsaPolicy)
    assert train_main(["--scenario", "test", "--episodes", "2", "--out", str(tmp_path / "bad"), "--quiet",
                       "--behaviour", "myopic", "--target", "expected"]) == 2
    assert "use target 'sarsa'" in capsys.readouterr().err
