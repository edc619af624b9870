"""Coarse + egocentric encoding (v2) against a loop-by-loop construction, and its factored Q vs dense forward."""

import numpy as np
import torch

from policy.encoding import KnownFire, MapSpec, ObservationInput, TankerInfo
from policy.qnet import FactoredQNet, NumpyQ, dense_forward, dense_input_rows
from policy.relative import CoarseGrid, relative_action_rows, relative_observation

MAP = MapSpec(20, 10, 10.0)  # 200 m x 100 m; pool 4 -> a 5 x 3 coarse grid (last row/column partial)


def _inp(fires, agent=0):
    return ObservationInput(
        t_s=100.0, map=MAP, fires=tuple(fires), scouts_e_n=((5.0, 5.0), (195.0, 95.0), (61.0, 41.0)),
        tankers=(TankerInfo(-300.0, -300.0, 0.0, 4), TankerInfo(55.0, 45.0, 400.0, 0)), agent_index=agent,
    )


def _fire(tid, e, n, inten=800.0, std=4.0, k=0, serv=False):
    return KnownFire(tid, e, n, inten, std, k, serv, -1, 0.05, 0.02)


def _brute(inp, pool):
    """Dense maps built point by point in metres (independent of the vectorised index arithmetic)."""
    gw, gh = -(-MAP.width_cells // pool), -(-MAP.height_cells // pool)
    ab = np.zeros((4, gh, gw))
    eg = np.zeros((4, 2 * gh - 1, 2 * gw - 1))
    side = pool * MAP.cell_size_m

    def cxy(e, n):  # clip onto the map, then coarse cell
        e = min(max(e, 0.0), MAP.width_cells * MAP.cell_size_m - 1e-9)
        n = min(max(n, 0.0), MAP.height_cells * MAP.cell_size_m - 1e-9)
        return int(e // side), int(n // side)

    sx, sy = cxy(*inp.scouts_e_n[inp.agent_index])
    for f in inp.fires:
        x, y = cxy(f.e_m, f.n_m)
        serv = 0.5 * min(f.exploited_count, 4) + f.being_serviced
        ab[0, y, x] += f.intensity_kw_m / 1000
        ab[1, y, x] += min(f.pos_std_m / MAP.cell_size_m, 10) / 10
        ab[2, y, x] += serv
        eg[0, y - sy + gh - 1, x - sx + gw - 1] += f.intensity_kw_m / 1000
        eg[1, y - sy + gh - 1, x - sx + gw - 1] += serv
    for i, (e, n) in enumerate(inp.scouts_e_n):
        x, y = cxy(e, n)
        ab[3, y, x] += 1.0 if i == inp.agent_index else 0.5
        if i != inp.agent_index:
            eg[2, y - sy + gh - 1, x - sx + gw - 1] += 0.5
    for tk in inp.tankers:
        x, y = cxy(tk.e_m, tk.n_m)
        v = 0.25 if tk.free_at_s <= inp.t_s else -0.25
        ab[3, y, x] += v
        eg[3, y - sy + gh - 1, x - sx + gw - 1] += v
    return np.concatenate([ab.ravel(), eg.ravel()]), (gw, gh)


def test_coarse_and_egocentric_maps_match_a_point_by_point_construction():
    fires = [_fire(0, 12.0, 31.0, 900.0, 5.0, 1, True), _fire(1, 188.0, 2.0, 300.0, 250.0, 6),
             _fire(2, 15.0, 35.0, 200.0)]  # fires 0 and 2 share a coarse cell: they add
    for agent in (0, 1, 2):
        inp = _inp(fires, agent)
        grid = CoarseGrid(MAP, 4)
        idx, val = relative_observation(inp, grid)
        got = np.zeros(grid.n_obs)
        np.add.at(got, idx, val)
        want, (gw, gh) = _brute(inp, 4)
        assert (grid.gw, grid.gh) == (gw, gh) and grid.n_obs == want.size
        np.testing.assert_allclose(got, want, atol=1e-6)


def test_action_rows_point_at_the_absolute_and_relative_cells():
    fires = [_fire(0, 12.0, 31.0), _fire(1, 188.0, 2.0)]
    grid = CoarseGrid(MAP, 4)
    rows = relative_action_rows(_inp(fires, agent=1), grid)  # scout 1 at (195, 95): coarse (4, 2)
    np.testing.assert_array_equal(rows[0], [-1, -1])
    # fire 0 at coarse (0, 0): offset (-4, -2) -> ego cell (0, 0); fire 1 at coarse (4, 0): offset (0, -2)
    np.testing.assert_array_equal(rows[1:, 0], [0, 4])
    np.testing.assert_array_equal(rows[1:, 1], [grid.n_abs + 0, grid.n_abs + 4])
    assert CoarseGrid.for_map(MapSpec(100, 100, 10.0)).pool == 5 and CoarseGrid.for_map(MapSpec(60, 60, 10.0)).gw == 20


def test_factored_v2_q_all_equals_dense_forward_on_real_encodings():
    grid = CoarseGrid(MAP, 4)
    torch.manual_seed(0)
    net = FactoredQNet(MAP.n_cells, 4, 4, 9, 128, 32, encoder="coarse-relative-v2", n_obs_inputs=grid.n_obs,
                       n_action_rows=grid.n_act, action_slots=2, pool_cells=4)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.1 * torch.randn_like(p))
        net.act.weight[grid.n_act].zero_()
    rng = np.random.default_rng(4)
    for agent in (0, 2):
        fires = [_fire(k, *rng.uniform(0, 100, 2) * (2, 1), 900 * rng.random(), 5.0, k % 3, k == 1) for k in range(6)]
        inp = _inp(fires, agent)
        idx, val = relative_observation(inp, grid)
        rows = relative_action_rows(inp, grid)
        g = rng.normal(size=4).astype(np.float32)
        f = rng.normal(size=(len(rows), 9)).astype(np.float32)
        x = torch.from_numpy(np.stack([dense_input_rows(grid.n_obs, grid.n_act, idx, val, g, r, f[k])
                                       for k, r in enumerate(rows)]))
        args = [torch.from_numpy(a) for a in (idx, val, g, rows, f)]
        with torch.no_grad():
            want = dense_forward(net, x).numpy()
            np.testing.assert_allclose(net.q_all(*args).numpy(), want, rtol=1e-5, atol=1e-5)
            offs = torch.arange(0, 1, dtype=torch.long)
            batched = net(args[0], offs, args[1], args[2].unsqueeze(0).expand(len(rows), -1).contiguous()[:1],
                          args[3][2:3], args[4][2:3])
            np.testing.assert_allclose(batched.numpy(), want[2:3], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(NumpyQ(net).q_all(idx, val, g, rows, f), want, rtol=1e-4, atol=1e-5)


def test_shipped_demo_checkpoint_loads_and_acts():
    from contracts.scenario import load_scenario
    from policy import load_policy
    from policy.discrete_event import FirefightCore

    sc = load_scenario("demo")
    pol = load_policy("sartsa", sc)
    core = FirefightCore(sc)
    core.reset(11)
    while not core.known_fires() and not core.done:
        core.step(0)
    inp = core.observation_input()
    q = pol.q_values(inp)
    assert q.shape == (1 + len(inp.fires),) and np.all(np.isfinite(q))
    assert pol.net.encoder == "coarse-relative-v2"
