"""The shared encoding: dense maps, action maps and action features against independent computations."""

import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from policy.durations import TeamModel, exploit_duration_estimate
from policy.encoding import (
    K_MAPS,
    KnownFire,
    MapSpec,
    ObservationInput,
    TankerInfo,
    action_cells,
    action_features,
    action_map,
    action_options,
    encode_observation,
)

MAP = MapSpec(20, 10, 10.0)


def _inp(fires, agent=0):
    return ObservationInput(
        t_s=100.0, map=MAP, fires=tuple(fires), scouts_e_n=((5.0, 5.0), (195.0, 95.0)),
        tankers=(TankerInfo(-300.0, -300.0, 0.0, 4), TankerInfo(55.0, 45.0, 400.0, 0)), agent_index=agent,
    )


def _fire(tid, e, n, inten=800.0, std=4.0, k=0, serv=False, by=-1):
    return KnownFire(tid, e, n, inten, std, k, serv, by, 0.05, 0.02)


def test_dense_maps_match_a_cell_by_cell_construction():
    fires = [_fire(0, 12.0, 31.0, 900.0, 5.0, 1, True, 0), _fire(1, 188.0, 2.0, 300.0, 250.0, 6, False, 1)]
    got = encode_observation(_inp(fires)).dense()
    want = np.zeros((K_MAPS, 10, 20), dtype=np.float32)
    want[0, 3, 1], want[1, 3, 1], want[2, 3, 1] = 0.9, 0.05, 0.5 + 1.0
    want[0, 0, 18], want[1, 0, 18], want[2, 0, 18] = 0.3, 1.0, 2.0  # std and count are capped
    want[3, 0, 0] += 1.0  # deciding scout
    want[3, 9, 19] += 0.5  # the other scout
    want[3, 0, 0] += 0.25  # tanker 0 (off the map, clipped onto the corner cell), free
    want[3, 4, 5] -= 0.25  # tanker 1, busy until t = 400
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_two_fires_in_one_cell_add_up():
    fires = [_fire(0, 51.0, 51.0, 500.0), _fire(1, 58.0, 59.0, 700.0)]
    d = encode_observation(_inp(fires)).dense()
    assert d[0, 5, 5] == pytest.approx(1.2)


def test_action_options_and_one_hot_maps():
    fires = [_fire(3, 12.0, 31.0), _fire(7, 188.0, 2.0)]
    inp = _inp(fires)
    opts = action_options(inp)
    assert [o.kind for o in opts] == ["explore", "exploit", "exploit"]
    assert [o.track_id for o in opts[1:]] == [3, 7]
    assert action_map(inp, 0).sum() == 0
    for i, (e, n) in enumerate([(12.0, 31.0), (188.0, 2.0)], start=1):
        a = action_map(inp, i)
        assert a.sum() == 1 and a[int(n // 10), int(e // 10)] == 1
    np.testing.assert_array_equal(action_cells(inp), [-1, 3 * 20 + 1, 18])


def test_action_features_equal_the_scalar_duration_model():
    team = TeamModel.from_scenario(load_scenario("paper"))
    fires = [_fire(0, 12.0, 31.0, by=0), _fire(1, 188.0, 2.0, serv=True), _fire(2, 90.0, 60.0, k=2)]
    inp = _inp(fires)
    f = action_features(inp, team)
    assert f.shape == (4, 9) and f[0, 0] == 1.0 and np.all(f[1:, 0] == 0)
    for i, fire in enumerate(fires, start=1):
        travel, service = exploit_duration_estimate(5.0, 5.0, fire, inp.tankers, inp.t_s, team)
        assert f[i, 2] == pytest.approx(travel / 100.0, rel=1e-5)
        assert f[i, 7] == pytest.approx(service / 100.0, rel=1e-5)
        assert math.hypot(fire.e_m - 5.0, fire.n_m - 5.0) / team.scout_speed_m_s == pytest.approx(travel)
    np.testing.assert_array_equal(f[1:, 8], [1, 0, 0])
    np.testing.assert_array_equal(f[1:, 6], [0, 1, 0])
