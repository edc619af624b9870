"""The compiled v2 encoder and Q kernel against the readable reference implementations.

`FastEncoderV2` (numba) must give the same arrays, bit for bit and with the same dtypes, as
``featurize_reference`` (the per-part encoders ``relative_observation``, ``relative_action_rows``,
``global_features``, ``action_features``) on every decision of real episodes; the compiled Q kernel
must agree with the numpy and the torch dense forward of the same weights.
"""

import numpy as np
import pytest
import torch

from contracts.scenario import load_scenario
from policy.baselines import EpsilonGreedy
from policy.discrete_event import FirefightCore
from policy.durations import TeamModel
from policy.encoding import KnownFire, MapSpec, ObservationInput, TankerInfo
from policy.qnet import NumpyQ, dense_forward, dense_input_rows
from policy.sartsa import TrainConfig, featurize, featurize_for, featurize_reference, make_net


def _same(a, b):
    for x, y, name in zip((a.obs_index, a.obs_value, a.g, a.cells, a.f), (b.obs_index, b.obs_value, b.g, b.cells, b.f),
                          ("obs_index", "obs_value", "g", "cells", "f")):
        assert x.dtype == y.dtype and x.shape == y.shape, (name, x.dtype, y.dtype, x.shape, y.shape)
        assert np.array_equal(x, y), (name, x, y)


@pytest.mark.parametrize("name", ["paper", "demo", "test"])
def test_fast_encoder_equals_reference_on_whole_episodes(name):
    sc = load_scenario(name)
    core = FirefightCore(sc)
    net = make_net(MapSpec.from_scenario(sc), TrainConfig())
    rng, pol, n = np.random.default_rng(3), EpsilonGreedy(0.7), 0
    for seed in range(11, 19):
        core.reset(seed)
        while not core.done and n < 400:
            inp = core.observation_input()
            _same(featurize_for(net, inp, core.team), featurize_reference(inp, core.team, net.pool_cells))
            core.step(pol.act(inp, rng))
            n += 1
    assert n > 20


def test_fast_encoder_edge_cases_no_fires_no_tankers_clipped_points():
    sc = load_scenario("test")
    team = TeamModel.from_scenario(sc)
    m = MapSpec(20, 10, 10.0)
    net = make_net(m, TrainConfig())
    fires = (KnownFire(0, -50.0, 500.0, 700.0, 3.0, 5, True, 1, 0.3, 0.05),  # off the map: clipped
             KnownFire(4, 12.0, 31.0, 0.0, 0.0, 0, False, 0, 0.0, 0.1),  # zero intensity and std: dropped entries
             KnownFire(9, 199.9, 99.9, 1200.0, 250.0, 2, False, -1, 99.0, 1.0))  # faster than the tankers
    tankers = (TankerInfo(-300.0, -300.0, 0.0, 4), TankerInfo(55.0, 45.0, 400.0, 0))
    for fs in ((), fires):
        for tk in ((), tankers):
            for agent in (0, 1):
                for scouts in (((5.0, 5.0), (250.0, -20.0)), ((5.0, 5.0),)):  # with and without another scout
                    if agent >= len(scouts):
                        continue
                    inp = ObservationInput(100.0, m, fs, scouts, tk, agent, 0.25)
                    _same(featurize_for(net, inp, team), featurize_reference(inp, team, net.pool_cells))
                    _same(featurize(inp, team, net.pool_cells), featurize_reference(inp, team, net.pool_cells))


def test_q_kernel_matches_numpy_and_dense_forward():
    sc = load_scenario("paper")
    core = FirefightCore(sc)
    net = make_net(MapSpec.from_scenario(sc), TrainConfig())
    with torch.no_grad():  # non-trivial action rows (they start at zero)
        net.act.weight.normal_(0.0, 0.05)
        net.act.weight[net.n_act].zero_()
    q = NumpyQ(net)
    core.reset(21)
    rng, pol, checked = np.random.default_rng(0), EpsilonGreedy(0.6), 0
    while not core.done and checked < 60:
        inp = core.observation_input()
        f = featurize_for(net, inp, core.team)
        fast = q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f)
        ref = q.q_all_numpy(f.obs_index, f.obs_value, f.g, f.cells, f.f)
        assert fast.dtype == np.float32 and fast.shape == (len(f.cells),)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=2e-6)
        if checked % 10 == 0:
            x = torch.from_numpy(np.stack([dense_input_rows(net.n_obs, net.n_act, f.obs_index, f.obs_value, f.g, c,
                                                            f.f[k]) for k, c in enumerate(f.cells)]))
            with torch.no_grad():
                np.testing.assert_allclose(fast, dense_forward(net, x).numpy(), rtol=0, atol=1e-5)
        core.step(pol.act(inp, rng))
        checked += 1
    assert checked == 60

