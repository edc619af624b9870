"""Filter consistency (NEES/NIS) and accuracy over seeded Monte Carlo runs against the SITL's own
fires (``models.world.FireWorld``), in the shipped configuration unless a test says otherwise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _est_mc import NOISE, OLD_Q, SHIPPED, ZERO_Q, K, run_mc
from scipy.stats import binom, chi2

from contracts.scenario import load_scenario
from estimators.process import ProcessNoise
from estimators.track import Track, TrackContext
from models.world import FireWorld

N_RUNS = 300
N_LOOKS = 60


def _interval(n_runs: int, p: float = 0.95, dof: int = 5):
    """Two-sided ``p`` interval of the average of ``n_runs`` chi-square(``dof``) variables."""
    return chi2.ppf([(1.0 - p) / 2.0, (1.0 + p) / 2.0], n_runs * dof) / n_runs


def _check_consistency(res):
    n_runs, looks = res.nees.shape[1], res.nees.shape[0]
    nees, nis = res.nees.mean(axis=1), res.nis.mean(axis=1)  # run averages per look
    lo, hi = _interval(n_runs)  # pointwise 95%
    # Simultaneous 95% band over all looks (Bonferroni): a consistent filter leaves it with probability
    # <= 5% however the looks are correlated. The pointwise interval at *every* look is no test: NIS is
    # white over looks, so a consistent filter would keep all 59 per-look NIS inside with p = 0.95^59 = 5%.
    blo, bhi = _interval(n_runs, 1.0 - 0.05 / looks)
    lo_all, hi_all = _interval(res.nis.size)  # NIS is white: the pooled average has runs * updates * 5 dof
    out_nees = int(np.sum((nees < lo) | (nees > hi)))
    out_nis = int(np.sum((nis < lo) | (nis > hi)))
    ratio = res.ratio.mean(axis=1)  # (looks, 5): each state's own e^2 / P
    slo, shi = _interval(n_runs, 1.0 - 0.05 / ratio.size, dof=1)
    print(f"NEES look 1/5/15/30/60 {np.round(nees[[0, 4, 14, 29, -1]], 3)}, outside pointwise [{lo:.3f}, {hi:.3f}]"
          f" at {out_nees}/{looks} looks, band [{blo:.3f}, {bhi:.3f}]; NIS range [{nis.min():.3f}, {nis.max():.3f}],"
          f" outside pointwise at {out_nis}/{len(nis)}, pooled {res.nis.mean():.4f} in [{lo_all:.4f}, {hi_all:.4f}];"
          f" e^2/P range per state {np.round(ratio.min(0), 2)}..{np.round(ratio.max(0), 2)}")
    assert np.all((nees >= blo) & (nees <= bhi))
    assert np.all((nis >= blo) & (nis <= bhi))
    assert lo_all <= res.nis.mean() <= hi_all
    assert out_nis <= binom.ppf(0.995, len(nis), 0.05)  # independent looks: Binomial(59, 0.05) exceedances
    assert np.all((ratio >= slo) & (ratio <= shi))  # no state over- or under-cautious


def test_shipped_process_noise_is_the_world_models_diffusion():
    """The world's fires (models.world) have no random motion: every spot, initial or spotted, keeps its R,
    U, theta and moves by exactly ``k C(R, U) D(theta)`` per second until it stops at the map edge. The
    diffusion of that motion is 0, so the shipped process noise is 0 in every intensity."""
    for name in SHIPPED:
        sc = load_scenario(name)
        assert ProcessNoise.from_scenario(sc) == ZERO_Q
        w_m, h_m, k = sc.map.width_m, sc.map.height_m, sc.fire.spread_scale_m_s
        n_checked = 0
        for terr in range(sc.map.n_terrains):
            world = FireWorld(sc, seed=terr)
            prev = {}
            for t in np.arange(0.0, 3600.0 + 1e-9, 60.0):
                world.advance_to(t)
                now = {s.id: s for s in world.snapshot().spots}
                for sid, s in now.items():
                    if sid not in prev:
                        continue
                    p = prev[sid]
                    assert (s.r, s.u, s.theta_rad) == (p.r, p.u, p.theta_rad)
                    # C(R, U) written out here (paper Sec. II-A), not taken from models.fire
                    lb = 0.936 * math.exp(0.256 * s.u) + 0.461 * math.exp(-0.154 * s.u) - 0.397
                    c = k * s.r * (1.0 - lb / (lb + math.sqrt(lb * lb - 1.0)))
                    step = np.array([s.x_m - p.x_m, s.y_m - p.y_m])
                    free = c * 60.0 * np.array([math.sin(s.theta_rad), math.cos(s.theta_rad)])
                    on_edge = min(s.x_m, s.y_m, w_m - s.x_m, h_m - s.y_m) < 1e-6
                    if on_edge:  # stopped at the fire break during the step: part of the straight line
                        frac = np.linalg.norm(step) / np.linalg.norm(free)
                        assert frac <= 1.0 + 1e-9
                        np.testing.assert_allclose(step, frac * free, atol=1e-9)
                    else:
                        np.testing.assert_allclose(step, free, atol=1e-9)
                    n_checked += 1
                prev = now
        assert n_checked > 1000


@pytest.mark.parametrize("name", SHIPPED)
def test_nees_nis_consistent_in_the_shipped_configuration(name):
    """300 runs of 60 looks: the scenario's Q and noise, a look per world step, SITL truth, map bounds."""
    res = run_mc(N_RUNS, N_LOOKS, load_scenario(name), seed=1)
    _check_consistency(res)


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_nees_nis_consistent_in_the_shipped_configuration_5000_runs(name):
    """The same with 5000 runs: the intervals are ~4x tighter, so a bias of ~2% would show."""
    res = run_mc(5000, N_LOOKS, load_scenario(name), seed=101)
    _check_consistency(res)


def test_nees_nis_consistent_when_truth_follows_the_noisy_model():
    """Test-only: truth drifting with OLD_Q random walks (no map edge), the filter with the same Q.
    Checks the random-walk code path the shipped configuration does not use."""
    res = run_mc(N_RUNS, N_LOOKS, dt_s=2.0, qn=OLD_Q, seed=2, truth_noise=OLD_Q, bounded=False)
    _check_consistency(res)


def test_a_random_walk_q_is_over_cautious_on_world_fires():
    """Test-only: the Q shipped before issue 13 (OLD_Q) against the world's fires (which do not drift):
    NEES and NIS fall below their intervals, the over-caution issue 13 measured."""
    res = run_mc(N_RUNS, N_LOOKS, qn=OLD_Q, seed=1)
    lo, _ = _interval(N_RUNS)
    lo_all, _ = _interval(res.nis.size)
    print(f"OLD_Q NEES on world fires: look 60 {res.nees[-1].mean():.3f}, NIS {res.nis.mean():.3f} (consistent: 5)")
    assert res.nees[-1].mean() < lo
    assert res.nis.mean() < lo_all


def test_hovering_scout_accuracy_and_parameter_convergence():
    """Scout hovers at the paper scenario's 60 m over where it first saw the fire, a look per world
    step (2 Hz), shipped noise and Q.

    Stated bound: after 30 observations the position RMSE is below 0.35 m (one look at 60 m with
    0.01 rad angle noise gives ~0.6 m per axis, i.e. ~0.85 m RMSE); R, U, theta errors shrink
    like 1/sqrt(n) of their direct measurements.
    """
    res = run_mc(400, 30, seed=5, hover=True)
    rmse_pos = np.sqrt((res.err[:, :, :2] ** 2).sum(-1).mean(1))
    rmse_par = np.sqrt((res.err[:, :, 2:] ** 2).mean(1))
    print(f"position RMSE first look {rmse_pos[0]:.3f} m -> after 30 {rmse_pos[-1]:.3f} m; "
          f"R/U/theta RMSE {rmse_par[0].round(3)} -> {rmse_par[-1].round(3)}")
    assert 0.7 < rmse_pos[0] < 1.0
    assert rmse_pos[-1] < 0.35
    sd = np.array([NOISE.r_std, NOISE.u_std, NOISE.theta_std_rad])
    np.testing.assert_array_less(rmse_par[-1], 1.5 * sd / np.sqrt(30))
    assert np.all(rmse_par[-1] < 0.3 * rmse_par[0])


@pytest.mark.parametrize("alpha", [0.05, 0.2])
def test_speed_quantile_is_exceeded_with_probability_alpha(alpha):
    """Over many runs (shipped configuration, 15 looks) the true speed exceeds the track's zeta^alpha
    in ~alpha of them (linear), and at most alpha (ellipse bound)."""
    res = run_mc(2000, 15, seed=7)
    t = float(res.t_s[-1])
    true_speed = np.array([np.hypot(s.vx_m_s, s.vy_m_s) for s in res.fires.spots(t)])
    ctx = TrackContext(t, K, res.qn, NOISE, 60.0)
    tracks = [Track(i, res.X[i], res.P[i], ctx, t, 0.0) for i in range(len(res.X))]
    lin = np.mean(true_speed > np.array([tr.speed_quantile(alpha) for tr in tracks]))
    ell = np.mean(true_speed > np.array([tr.speed_quantile(alpha, "ellipse") for tr in tracks]))
    print(f"alpha {alpha}: exceeded linear {lin:.4f}, ellipse {ell:.4f}")
    assert abs(lin - alpha) < 0.02
    assert ell <= alpha


@pytest.mark.parametrize("r_sd,u_sd", [(0.5, 0.5), (0.1, 0.1), (1.5, 1.0)])
def test_speed_quantile_against_posterior_sampling(r_sd, u_sd):
    """Sample (R, U) from the Gaussian posterior itself: P(speed > zeta) vs alpha."""
    rng = np.random.default_rng(13)
    from models.fire import spread_rate
    for r, u in [(6.0, 5.0), (3.0, 8.0), (9.0, 2.0)]:
        P = np.diag([1.0, 1.0, r_sd**2, u_sd**2, 0.01])
        P[2, 3] = P[3, 2] = 0.3 * r_sd * u_sd
        tr = Track(1, np.array([0.0, 0.0, r, u, 0.3]), P, TrackContext(0.0, K, ZERO_Q, NOISE, 60.0), 0.0, 0.0)
        s = rng.multivariate_normal([r, u], P[2:4, 2:4], size=100_000)
        speed = K * np.abs(spread_rate(s[:, 0], s[:, 1]))
        for alpha in (0.05, 0.2):
            p_lin = np.mean(speed > tr.speed_quantile(alpha))
            p_ell = np.mean(speed > tr.speed_quantile(alpha, "ellipse"))
            assert abs(p_lin - alpha) < 0.25 * alpha + 0.005, (r, u, alpha, p_lin)
            assert p_ell <= alpha
