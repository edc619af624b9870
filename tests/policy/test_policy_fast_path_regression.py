"""The compiled acting path changes no result (issue 14, prediction/training speed).

Acting and training use the compiled encoder (``policy.relative.FastEncoderV2``, with the
planner's T_UB column from ``policy.durations.planner_bound_nb`` inside its kernel). A second
computation: the same episodes with the readable encoders (``policy.sartsa.featurize_reference``:
``policy.relative`` + ``policy.encoding`` + ``policy.durations.planner_service_bounds``, numpy).
Same seed: the same action sequence, Q values, episode metrics, and, for a short training run,
the same metrics rows and the same weights, bit for bit.
"""

import csv
import dataclasses
from pathlib import Path

import numpy as np
import torch

import policy.sartsa as sartsa
from contracts.scenario import load_scenario
from policy.api import load_policy
from policy.discrete_event import FirefightCore
from policy.train import train


def _greedy_episode(core, seed, q_of):
    core.reset(seed)
    actions, qs = [], []
    while not core.done:
        q = q_of(core.observation_input())
        a = int(np.argmax(q))
        actions.append(a)
        qs.append(q)
        core.step(a)
    return actions, qs, core.metrics()


def test_greedy_paper_episode_is_the_same_with_the_readable_encoders():
    sc = load_scenario("paper")
    pol = load_policy("sartsa", sc)
    core = FirefightCore(sc)

    def reference(inp):
        f = sartsa.featurize_reference(inp, pol.team, pol.net.pool_cells, pol.explore_return)
        return pol._q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f)

    fast = _greedy_episode(core, 30_000_007, pol.q_values)
    ref = _greedy_episode(core, 30_000_007, reference)
    assert fast[0] == ref[0]  # the action sequence
    assert len(fast[0]) > 200 and len(set(fast[0])) > 3  # a real episode with exploits
    assert all(np.array_equal(a, b) for a, b in zip(fast[1], ref[1]))
    assert fast[2] == ref[2]  # every metric, exactly
    assert dataclasses.asdict(fast[2])["n_drops"] > 0


def _train_rows_and_weights(tmp: Path, sc):
    cfg = sartsa.TrainConfig(episodes=3, warmup_transitions=200, updates_per_episode=4, eval_every=0, seed=4)
    train(sc, cfg, tmp, quiet=True, checkpoint_every=10**9)
    with open(tmp / "metrics.csv") as fh:
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]
    return rows, torch.load(tmp / "checkpoint.pt", weights_only=True)["state_dict"]


def test_short_training_run_is_the_same_with_the_readable_encoders(tmp_path, monkeypatch):
    sc = load_scenario("paper")
    fast_rows, fast_w = _train_rows_and_weights(tmp_path / "fast", sc)
    monkeypatch.setattr(sartsa.Learner, "featurize",
                        lambda self, inp, team: sartsa.featurize_reference(inp, team, self.net.pool_cells))
    ref_rows, ref_w = _train_rows_and_weights(tmp_path / "ref", sc)
    assert fast_rows == ref_rows
    assert any(r["loss"] for r in fast_rows)  # replay updates happened
    assert fast_w.keys() == ref_w.keys()
    assert all(torch.equal(fast_w[k], ref_w[k]) for k in fast_w)


def test_a_map_of_the_same_cell_count_but_another_shape_is_still_refused_when_its_inputs_do_not_fit():
    """The index check is skipped only where no index can reach the net's input count."""
    import pytest

    from policy.api import PolicyError
    from policy.encoding import KnownFire, MapSpec, ObservationInput, TankerInfo

    sc = load_scenario("paper")
    pol = load_policy("sartsa", sc)
    tankers = (TankerInfo(0.0, 0.0, 0.0, 2, 0.5, 3000.0),)
    long_thin = MapSpec(10_000, 1, 10.0)  # the same 10 000 cells in one row: far more coarse inputs
    far = ObservationInput(0.0, long_thin, (KnownFire(0, 99_000.0, 5.0, 800.0, 3.0, 0, False),), ((99_500.0, 5.0),),
                           tankers, 0)
    with pytest.raises(PolicyError, match="needs more"):
        pol.q_values(far)
    tall = MapSpec(50, 200, 10.0)  # fewer coarse inputs than the net has: never refused
    inp = ObservationInput(0.0, tall, (KnownFire(0, 450.0, 1900.0, 800.0, 3.0, 0, False),), ((5.0, 5.0),), tankers, 0)
    assert pol.q_values(inp).shape == (2,)


def _random_input(rng, m, n_scouts=3):
    """A decision input with tankers close to the fires (the planner bound's heading search), fires with a
    drop in flight (the mask), and explore-return times below and above the feature's 3600 s cap."""
    from policy.encoding import KnownFire, ObservationInput, TankerInfo

    side = m.width_cells * m.cell_size_m
    fires = tuple(KnownFire(k, float(rng.uniform(0, side)), float(rng.uniform(0, side)), float(rng.uniform(0, 3000)),
                            float(rng.uniform(0, 80)), int(rng.integers(0, 5)), bool(rng.random() < 0.4),
                            int(rng.integers(-1, n_scouts)), float(rng.uniform(0, 0.5)), float(rng.uniform(0, 0.2)))
                  for k in range(int(rng.integers(0, 12))))
    tankers = []
    for _ in range(2):
        near = fires[int(rng.integers(0, len(fires)))] if fires and rng.random() < 0.7 else None
        e, n = ((near.e_m + rng.uniform(-150, 150), near.n_m + rng.uniform(-150, 150)) if near
                else (rng.uniform(0, side), rng.uniform(0, side)))
        tankers.append(TankerInfo(float(e), float(n), float(rng.choice([0.0, rng.uniform(0, 900)])),
                                  int(rng.integers(0, 3)), float(rng.uniform(0, 2 * np.pi)),
                                  float(rng.choice([np.inf, rng.uniform(60, 4000)]))))
    scouts = tuple((float(rng.uniform(0, side)), float(rng.uniform(0, side))) for _ in range(n_scouts))
    return ObservationInput(float(rng.uniform(0, 20000)), m, fires, scouts, tuple(tankers),
                            int(rng.integers(0, n_scouts)), float(rng.uniform(0, 1)),
                            float(rng.choice([rng.uniform(0, 500), rng.uniform(3000, 9000)])))


def test_act_is_q_values_and_the_masked_argmax_on_random_inputs():
    """``SartsaPolicy.act`` (one compiled call, policy.api._act_kernel) against its readable definition:
    ``q_values`` (its own Q vector), then ``greedy_action`` over ``allowed_options``; every checkpoint kind
    (mask + explore_return + planner features; planner features only; none), inputs that need the heading
    search (act's fallback path) among them."""
    from policy.api import CHECKPOINT_DIR
    from policy.encoding import MapSpec, allowed_options
    from policy.sartsa import greedy_action

    rng = np.random.default_rng(5)
    for ck, name in (("sartsa_paper.pt", "paper"), ("sartsa_demo.pt", "demo"), ("sartsa_paper_v1.pt", "paper")):
        sc = load_scenario(name)
        pol = load_policy(str(CHECKPOINT_DIR / ck), sc)
        m = MapSpec.from_scenario(sc)
        calls, masked = {"fallback": 0}, 0
        q_values = pol.q_values

        def counted(inp, q_values=q_values, calls=calls):
            calls["fallback"] += 1
            return q_values(inp)

        for _ in range(400):
            inp = _random_input(rng, m)
            want_q = q_values(inp)
            ok = allowed_options(pol._last_features.f, pol.mask_serviced)
            want = greedy_action(want_q, ok)
            pol.q_values = counted
            got = pol.act(inp, rng)
            del pol.q_values
            assert got == want and pol.last_q_values.tobytes() == want_q.tobytes(), ck
            assert pol.last_allowed().tobytes() == ok.tobytes()
            masked += int(not ok.all())
        if pol.planner_features:
            assert calls["fallback"] > 5, (ck, calls)  # the heading search's path was exercised
        if pol.mask_serviced:
            assert masked > 100, masked
