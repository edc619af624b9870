"""Filter consistency (NEES/NIS) and accuracy over seeded Monte Carlo runs on world-model fires."""

from __future__ import annotations

import numpy as np
import pytest
from _est_mc import NOISE, SCENARIO, ZERO_Q, K, run_mc
from scipy.stats import chi2

from estimators.process import ProcessNoise
from estimators.track import Track, TrackContext

N_RUNS = 300
DEFAULT_Q = ProcessNoise.from_scenario(SCENARIO)


def _bounds(n_runs: int, dof: int):
    return chi2.ppf([0.025, 0.975], n_runs * dof) / n_runs


def _check_consistency(res, n_runs):
    lo, hi = _bounds(n_runs, 5)
    nees = res.nees.mean(axis=1)  # run-average NEES at each step
    nis = res.nis.mean(axis=1)
    # NIS is white over time: the run-and-time average has n_runs * steps * 5 degrees of freedom
    lo_all, hi_all = chi2.ppf([0.025, 0.975], res.nis.size * 5) / res.nis.size
    print(f"NEES final {nees[-1]:.3f} in [{lo:.3f}, {hi:.3f}], steps inside {np.mean((nees >= lo) & (nees <= hi)):.2%};"
          f" NIS all {res.nis.mean():.3f} in [{lo_all:.3f}, {hi_all:.3f}],"
          f" steps inside {np.mean((nis >= lo) & (nis <= hi)):.2%}")
    assert lo <= nees[-1] <= hi
    assert lo_all <= res.nis.mean() <= hi_all
    # each per-step average lies inside its 95% interval ~95% of the time if the filter is consistent
    # (NEES is correlated over time, so a run of neighbouring steps can fall out together)
    assert np.mean((nees >= lo) & (nees <= hi)) >= 0.8
    assert np.mean((nis >= lo) & (nis <= hi)) >= 0.85


def test_nees_nis_consistent_on_world_model_fires():
    """World fires move deterministically (constant R, U, theta): the matching filter has Q = 0."""
    res = run_mc(N_RUNS, 60, 2.0, ZERO_Q, seed=1)
    _check_consistency(res, N_RUNS)


def test_nees_nis_consistent_when_truth_follows_the_noisy_model():
    """Truth with the scenario's process noise (random walks): the filter with the same Q."""
    res = run_mc(N_RUNS, 60, 2.0, DEFAULT_Q, seed=2, truth_noise=DEFAULT_Q)
    _check_consistency(res, N_RUNS)


def test_default_q_is_conservative_on_noise_free_fires():
    """The scenario's Q > 0 models drift the world model does not have: NEES falls below 5."""
    res = run_mc(N_RUNS, 60, 2.0, DEFAULT_Q, seed=1)
    lo, hi = _bounds(N_RUNS, 5)
    print(f"default-Q NEES on noise-free fires: final {res.nees[-1].mean():.3f} (consistent would be 5)")
    assert res.nees[-1].mean() < lo  # conservative, not overconfident
    assert res.nis.mean() < 5.0


def test_hovering_scout_accuracy_and_parameter_convergence():
    """Scout hovers at 60 m over where it first saw the fire, 1 Hz, scenario noise and Q.

    Stated bound: after 30 observations the position RMSE is below 0.35 m (one look at 60 m with
    0.01 rad angle noise gives ~0.6 m per axis, i.e. ~0.85 m RMSE); R, U, theta errors shrink
    like 1/sqrt(n) of their direct measurements.
    """
    res = run_mc(400, 30, 1.0, DEFAULT_Q, seed=5, hover=True, altitude_m=(60.0, 60.0))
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
    """Over many runs the true speed exceeds the track's zeta^alpha in ~alpha of them (linear),
    and at most alpha (ellipse bound)."""
    res = run_mc(2000, 15, 2.0, ZERO_Q, seed=7)
    true_speed = np.array([np.hypot(s.vx_m_s, s.vy_m_s) for s in res.fires.spots(28.0)])
    ctx = TrackContext(28.0, K, ZERO_Q, NOISE, 60.0)
    tracks = [Track(i, res.X[i], res.P[i], ctx, 28.0, 0.0) for i in range(len(res.X))]
    lin = np.mean(true_speed > np.array([t.speed_quantile(alpha) for t in tracks]))
    ell = np.mean(true_speed > np.array([t.speed_quantile(alpha, "ellipse") for t in tracks]))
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
