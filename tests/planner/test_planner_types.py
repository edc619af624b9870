"""Planner data types: the closed-form target against Monte Carlo, scenario adapters."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from planner import LinearGaussianTarget, PlannerConfig, PlannerTarget, TankerState
from planner.types import G_M_S2


def _target(rng, **kw):
    a = rng.normal(size=(4, 4))
    joint = a @ a.T * 0.5 + np.eye(4) * 0.1  # a full pos/vel joint covariance
    return LinearGaussianTarget(
        id=7, position_m=(100.0, 50.0), velocity_m_s=(0.3, -0.2), position_cov_m2=joint[:2, :2],
        velocity_cov=joint[2:, 2:], pos_vel_cov=joint[:2, 2:], process_noise_m2_s=0.4, **kw), joint


def test_linear_gaussian_target_is_a_planner_target():
    t, _ = _target(np.random.default_rng(0))
    assert isinstance(t, PlannerTarget)
    assert np.allclose(t.position_at(10.0), [103.0, 48.0])


def test_position_cov_matches_monte_carlo_propagation():
    """P(tau) = Ppp + tau(Ppv+Pvp) + tau^2 Pvv + q tau, against a sampled random walk."""
    rng = np.random.default_rng(1)
    t, joint = _target(rng)
    tau, steps, n = 6.0, 60, 40_000
    x0 = rng.multivariate_normal(np.r_[t.position_m, t.velocity_m_s], joint, size=n)
    pos, vel = x0[:, :2].copy(), x0[:, 2:]
    dt = tau / steps
    for _ in range(steps):  # Euler-Maruyama of dq = v dt + sqrt(q) dW
        pos += vel * dt + rng.normal(scale=math.sqrt(t.process_noise_m2_s * dt), size=pos.shape)
    emp = np.cov(pos.T)
    pred = t.position_cov_at(tau)
    assert np.allclose(emp, pred, rtol=0.05, atol=0.05 * np.trace(pred))
    assert t.position_cov_trace_at(tau) == pytest.approx(np.trace(pred))


@pytest.mark.parametrize("alpha", [0.01, 0.05, 0.3])
def test_speed_quantile_covers_the_velocity_posterior(alpha):
    rng = np.random.default_rng(2)
    t, _ = _target(rng)
    v = rng.multivariate_normal(t.velocity_m_s, t.velocity_cov, size=200_000)
    freq = np.mean(np.hypot(*v.T) <= t.speed_quantile(alpha))
    assert freq >= 1 - alpha
    assert t.speed_quantile(alpha) > t.speed_quantile(min(0.5, 2 * alpha))  # monotone in alpha


def test_innovation_cov_overhead_is_position_over_altitude_squared():
    t, _ = _target(np.random.default_rng(3), scout_altitude_m=50.0)
    lam = t.innovation_cov_at(4.0)
    assert lam.shape == (5, 5)
    assert np.allclose(lam[:2, :2], t.position_cov_at(4.0) / 50.0**2 + np.diag(t.meas_noise_var[:2]))
    # A scout off to the side sees smaller angle gradients pz/(dx^2+pz^2): less angle variance.
    side = t.innovation_cov_at(4.0, scout_pose=(t.position_at(4.0)[0] - 80.0, t.position_at(4.0)[1], 50.0))
    assert side[0, 0] < lam[0, 0] and side[1, 1] == pytest.approx(lam[1, 1])


def test_tanker_from_scenario_turn_radius():
    sc = load_scenario("paper")
    tk = TankerState.from_scenario(sc, 4, (0.0, 0.0), 0.0)
    v, bank = sc.tankers.cruise_speed_m_s, math.radians(sc.tankers.bank_max_deg)
    assert tk.min_turn_radius_m == pytest.approx(v**2 / (G_M_S2 * math.tan(bank)))
    assert tk.omega_max_rad_s * tk.min_turn_radius_m == pytest.approx(v)
    assert tk.loads_remaining == sc.tankers.capacity_drops
    assert np.allclose(tk.home_m, (sc.site.airbase_e_m, sc.site.airbase_n_m))
    assert tk.turn_radius_m(2 * v) == pytest.approx(4 * tk.min_turn_radius_m)
    with pytest.raises(ValueError):
        TankerState(1, (0, 0), 0.0, 90.0, 80.0, 85.0, 0.1, 500.0, 1, 100.0)
    with pytest.raises(ValueError):
        TankerState(1, (0, 0), 0.0, 50.0, 80.0, 60.0)  # no turn limit at all
    assert TankerState(1, (0, 0), 0.0, 50.0, 80.0, 60.0, omega_max_rad_s=0.1).min_turn_radius_m == pytest.approx(600.0)
    assert TankerState(1, (0, 0), 0.0, 50.0, 80.0, 60.0, min_turn_radius_m=300.0).omega_max_rad_s == pytest.approx(0.2)


def test_planner_config_from_scenario_and_validation():
    sc = load_scenario("test")
    cfg = PlannerConfig.from_scenario(sc)
    assert cfg.alpha == sc.mission.alpha and cfg.teb_mode == sc.mission.teb_mode
    assert cfg.teb_threshold == sc.mission.teb_radius_m**2
    assert cfg.fov_width_m == pytest.approx(2 * sc.scouts.altitude_m * math.tan(math.radians(35.0)))
    assert PlannerConfig.from_scenario(sc, case=2).case == 2
    for bad in (dict(alpha=0.0), dict(teb_mode="x"), dict(case=4), dict(speed_source="fast")):
        with pytest.raises(ValueError):
            PlannerConfig(**bad)
    json.dumps(TankerState.from_scenario(sc, 1, (0, 0), 0.0).position_m.tolist())
