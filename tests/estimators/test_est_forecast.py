"""Forecasts (prediction steps only) for the TEB and the planner; Theorem 2 where it holds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _est_mc import NOISE, OLD_Q, SCENARIO, SHIPPED, ZERO_Q, K, forecast_d2, run_mc
from scipy.integrate import solve_ivp
from scipy.stats import chi2

from contracts.scenario import load_scenario
from estimators import FirespotEKF, FirespotTracker, ProcessNoise, TrackerConfig
from estimators.process import batch_predict, process_jacobian
from models.camera import measurement_jacobian, simulate_detection
from models.world import SpotTruth

QBIG = ProcessNoise(0.05, 1e-3, 2e-3, 1e-4)


def _tracked(seed=0, n=12, qn=QBIG, alt=50.0, bounds=None):
    """A tracker with one confirmed track observed from a circling scout, plus the filterpy EKF twin."""
    rng = np.random.default_rng(seed)
    cfg = TrackerConfig(spread_scale_m_s=K, process_noise=qn, measurement_noise=NOISE, max_position_std_m=1e6,
                        map_bounds_m=bounds)
    tracker = FirespotTracker(cfg)
    ekf = None
    for k in range(n):
        t = 3.0 * k
        q = np.array([400.0, 300.0]) + t * np.array([0.03, -0.04])
        s = SpotTruth(0, q[0], q[1], 0, 0, 800.0, 800.0, 7.0, 6.0, 2.5, 0.0, -1, 0)
        pose = (q[0] + 15 * math.cos(k), q[1] + 15 * math.sin(k), alt)
        d = simulate_detection(s, pose, rng, NOISE, t_s=t, scout_sysid=2)
        tracker.update(t, [d])
        if ekf is None:
            ekf = FirespotEKF.from_detection(d, K, qn)
        else:
            ekf.update_detection(d)
    return tracker, tracker.tracks[0], ekf


@pytest.mark.parametrize("n_steps", [1, 7, 300])
def test_closed_form_forecast_equals_step_by_step_ekf_predict(n_steps):
    _, tr, ekf = _tracked()
    tau = 420.0
    for _ in range(n_steps):
        ekf.predict_dt(tau / n_steps)
    np.testing.assert_allclose(tr.position_at(tau), ekf.x[:2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.position_cov_at(tau), ekf.P[:2, :2], rtol=0, atol=1e-9)
    x, P = tr.state_at(tau)
    np.testing.assert_allclose(x, ekf.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P, ekf.P, rtol=0, atol=1e-9)
    assert tr.t_s == 33.0  # forecasting does not move the track


def test_covariance_grows_as_the_continuous_model_says():
    """Integrate dP/dt = A P + P A^T + Qc (Lyapunov ODE, linearised model) with scipy: same P(tau)."""
    _, tr, _ = _tracked(seed=1)
    A = np.zeros((5, 5))
    A[:2, 2:] = process_jacobian(tr.x, 1.0, K)[:2, 2:]
    Qc = np.diag([QBIG.q_pos_m2_s, QBIG.q_pos_m2_s, *QBIG.qp])
    sol = solve_ivp(lambda t, p: (A @ p.reshape(5, 5) + p.reshape(5, 5) @ A.T + Qc).ravel(), (0.0, 600.0),
                    tr.P.ravel(), t_eval=[60.0, 300.0, 600.0], rtol=1e-11, atol=1e-13)
    prev = 0.0
    for i, tau in enumerate(sol.t):
        np.testing.assert_allclose(tr.position_cov_at(tau), sol.y[:, i].reshape(5, 5)[:2, :2], rtol=1e-7)
        tr_now = np.trace(tr.position_cov_at(tau))
        assert tr_now > prev
        prev = tr_now
    # the large-tau growth is cubic, driven by the random walk of R, U, theta through J
    m3 = tr._M[3]
    big = tr.position_cov_at(1e5) / 1e15
    np.testing.assert_allclose(big, m3, rtol=1e-3)


def test_innovation_cov_at_is_h_p_ht_plus_gamma():
    _, tr, ekf = _tracked(seed=2)
    for _ in range(10):
        ekf.predict_dt(12.0)
    H = measurement_jacobian(ekf.x, (ekf.x[0], ekf.x[1], 60.0))
    np.testing.assert_allclose(tr.innovation_cov_at(120.0), H @ ekf.P @ H.T + NOISE.covariance(), atol=1e-12)
    pose = (ekf.x[0] + 30.0, ekf.x[1] - 10.0, 45.0)
    H2 = measurement_jacobian(ekf.x, pose)
    np.testing.assert_allclose(tr.innovation_cov_at(120.0, pose), H2 @ ekf.P @ H2.T + NOISE.covariance(), atol=1e-12)


def test_forecast_of_removed_track_is_frozen():
    tracker, tr, _ = _tracked(seed=3)
    before = tr.position_cov_at(100.0)
    tracker.mark_out(tr.id)
    tracker.predict_to(500.0)
    assert not tr.alive and tr.t_s == 33.0
    np.testing.assert_array_equal(tr.position_cov_at(100.0), before)


_Q95 = chi2.ppf(0.95, 2)
_MEDIAN = chi2.ppf(0.5, 2)  # 2 ln 2: the median d^2 of an honest 2-D forecast


@pytest.mark.parametrize("name", SHIPPED)
def test_forecast_ellipse_coverage_in_the_shipped_configuration(name):
    """2000 runs, 60 looks (shipped configuration, SITL truth, map bounds), then the predicted 95%
    position ellipse 60 s and 300 s ahead covers the world's fire in 95 +- 2% of runs, and the median
    Mahalanobis d^2 is chi2(2)'s (2 ln 2 = 1.386; a too-wide ellipse gives less, as issue 13 found)."""
    res = run_mc(2000, 60, load_scenario(name), seed=21, horizon_s=29.5 + 300.0)
    for tau in (60.0, 300.0):
        d2 = forecast_d2(res, tau)
        cov = float(np.mean(d2 <= _Q95))
        print(f"{name} tau={tau:.0f} s: 95% ellipse coverage {cov:.4f}, median d^2 {np.median(d2):.3f}"
              f" (honest {_MEDIAN:.3f}), mean d^2 {d2.mean():.2f}")
        assert abs(cov - 0.95) <= 0.02
        assert abs(np.median(d2) - _MEDIAN) <= 0.15  # ~3 standard errors of the median at 2000 runs


def test_forecast_ellipse_coverage_noisy_model_fires():
    """Test-only: truth drifting with OLD_Q random walks (no map edge) and the filter using that Q."""
    res = run_mc(2000, 15, dt_s=2.0, qn=OLD_Q, seed=22, horizon_s=28.0 + 300.0, truth_noise=OLD_Q, bounded=False)
    cov = float(np.mean(forecast_d2(res, 300.0) <= _Q95))
    print(f"coverage of the 95% ellipse at tau=300 s (noisy-model fires): {cov:.4f}")
    assert abs(cov - 0.95) <= 0.02


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.parametrize("n_looks", [1, 15, 60])
def test_forecast_ellipse_coverage_shipped_many_runs(name, n_looks):
    """5000 runs in the shipped configuration, forecasts after 1, 15 or 60 looks, 60 s to 30 min ahead."""
    t_last = (n_looks - 1) * 0.5
    res = run_mc(5000, n_looks, load_scenario(name), seed=23, horizon_s=t_last + 1800.0)
    for tau in (60.0, 300.0, 900.0, 1800.0):
        cov = float(np.mean(forecast_d2(res, tau) <= _Q95))
        print(f"{name} looks {n_looks} tau={tau:.0f} s: coverage {cov:.4f}")
        assert abs(cov - 0.95) <= 0.015


@pytest.mark.slow
@pytest.mark.parametrize("tau", [60.0, 900.0, 1800.0])
def test_forecast_ellipse_coverage_long_horizons_noisy_model(tau):
    """Test-only: OLD_Q random-walk truth and filter, as above, longer horizons."""
    res = run_mc(5000, 15, dt_s=2.0, qn=OLD_Q, seed=23, horizon_s=28.0 + tau, truth_noise=OLD_Q, bounded=False)
    cov = float(np.mean(forecast_d2(res, tau) <= _Q95))
    print(f"coverage tau={tau}: {cov:.4f}")
    assert abs(cov - 0.95) <= 0.015


# ---- Theorem 2 (Sec. V-A2, Appendix A) -------------------------------------------------------
def _visit(latency_s: float, offset=(6.0, -4.0), alt=50.0):
    """Predict a fresh track ``latency_s`` ahead, then observe it from ``offset`` of its predicted mean."""
    _, _, ekf = _tracked(seed=4, n=3)
    ekf.predict_to(ekf.t_s + latency_s)
    prior = ekf.P.copy()
    pose = (ekf.x[0] + offset[0], ekf.x[1] + offset[1], alt)
    # the measurement's value does not enter the covariance: observe exactly the predicted angles
    H = measurement_jacobian(ekf.x, pose)
    F_at_visit = process_jacobian(ekf.x, 2.0, K)
    z = np.array([math.atan2(ekf.x[0] - pose[0], alt), math.atan2(ekf.x[1] - pose[1], alt), *ekf.x[2:]])
    ekf.update(z, measurement_jacobian, lambda x, p: np.array([math.atan2(x[0] - p[0], p[2]),
                                                               math.atan2(x[1] - p[1], p[2]), *x[2:]]),
               R=NOISE.covariance(), args=(pose,), hx_args=(pose,))
    return prior, ekf.P.copy(), H, F_at_visit


def test_theorem2_holds_for_the_jacobians_and_the_information_gain():
    """Where Theorem 2 holds: H depends only on the displacement and height (not on time), F only
    on R, U, theta, and the information a visit adds, inv(P_post) - inv(P_prior) = H^T Gamma^-1 H,
    is the same whenever the visit happens."""
    p2, q2, H2, F2 = _visit(10.0)
    p3, q3, H3, F3 = _visit(600.0)
    np.testing.assert_allclose(H2, H3, rtol=1e-12)
    np.testing.assert_allclose(F2, F3, rtol=1e-12)
    gain2 = np.linalg.inv(q2) - np.linalg.inv(p2)
    gain3 = np.linalg.inv(q3) - np.linalg.inv(p3)
    expected = H2.T @ np.linalg.inv(NOISE.covariance()) @ H2
    np.testing.assert_allclose(gain2, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
    np.testing.assert_allclose(gain3, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
    # ... and it is a function of the displacement: a farther visit adds less position information
    _, _, H_far, _ = _visit(10.0, offset=(40.0, -30.0))
    assert H_far[0, 0] < H2[0, 0] and H_far[1, 1] < H2[1, 1]


def test_theorem2_does_not_hold_for_the_covariance_drop():
    """Where it does not hold: the drop in covariance (trace of P_prior - P_post, the paper's
    Eq. 14 "uncertainty drop") grows with the latency of the visit, because the prior it
    starts from has grown (Eq. 15) -- the same observation removes more uncertainty later."""
    drops = []
    for lat in (10.0, 120.0, 600.0):
        p, q, _, _ = _visit(lat)
        drops.append(np.trace(p[:2, :2]) - np.trace(q[:2, :2]))
    print("position-trace drop at latency 10/120/600 s:", np.round(drops, 4))
    assert drops[0] < drops[1] < drops[2]
    assert drops[2] > 1.5 * drops[0]


# ---- the map edge is a fire break (world model): bounded prediction ------------------------
def test_bounded_forecast_equals_step_by_step_across_the_edge():
    """A track heading east for the map edge at x = 425 m: closed form == tracker predict in 1, 7
    and 300 steps, and the mean stops on the edge."""
    for n_steps in (1, 7, 300):
        tracker, tr, _ = _tracked(seed=5, bounds=(425.0, 1000.0))
        t0, tau = tracker.t_s, 2000.0
        assert tr.velocity_m_s[0] > 0 and tr.position_m[0] + tau * tr.velocity_m_s[0] > 425.0
        mean, cov = tr.position_at(tau), tr.position_cov_at(tau)
        x_f, P_f = tr.state_at(tau)
        for k in range(1, n_steps + 1):
            tracker.predict_to(t0 + tau * k / n_steps)
        np.testing.assert_allclose(tr.x[:2], mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr.P[:2, :2], cov, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr.x, x_f, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr.P, P_f, rtol=0, atol=1e-9)
        assert abs(tr.x[0] - 425.0) < 1e-9 and np.all(tr.velocity_m_s == 0.0)
        assert tracker.tracks_payload()["tracks"][0]["ve_m_s"] == 0.0


def test_bounded_forecast_covers_fires_that_stop_at_the_edge():
    """World fires (6x faster) that reach the map edge during the 300 s horizon: the bounded
    forecast keeps them; the unbounded one sends them off the map."""
    sc = SCENARIO.replace(**{"fire.spread_scale_m_s": 0.1, "fire.spotting_rate_per_s": 0.0})  # test-only
    res = run_mc(2000, 15, sc, dt_s=2.0, qn=ZERO_Q, seed=31, horizon_s=328.0, stop_after_s=28.0)
    truth = res.fires.truth(328.0)
    out = {}
    for name, bounds in (("unbounded", None), ("bounded", (sc.map.width_m, sc.map.height_m))):
        Xf, Pf = batch_predict(res.X, res.P, 300.0, 0.1, ZERO_Q, bounds)
        e = Xf[:, :2] - truth[:, :2]
        d2 = np.einsum("ri,ri->r", e, np.linalg.solve(Pf[:, :2, :2] + 1e-9 * np.eye(2), e[:, :, None])[:, :, 0])
        out[name] = (float(np.sqrt((e**2).sum(1).mean())), float(np.mean(d2 <= chi2.ppf(0.95, 2))))
    print("edge fires, tau 300 s: RMSE m / 95%-ellipse coverage", out)
    assert out["bounded"][0] < 0.05 * out["unbounded"][0]
    assert out["unbounded"][1] < 0.2
    # the switch happens at the *estimated* stop time, so coverage is a little below 95% (Q = 0, as shipped)
    assert out["bounded"][1] >= 0.88
