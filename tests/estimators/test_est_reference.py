"""Our filters against an independent plain-numpy EKF written here from the paper's equations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from estimators import Detection, FirespotEKF, FirespotTracker, MeasurementNoise, ProcessNoise, TrackerConfig
from models.camera import initial_state_from_detection, simulate_detection
from models.world import SpotTruth

K = 1.0 / 60.0
QN = ProcessNoise(0.02, 2e-4, 3e-4, 4e-5)  # test-only random walks: exercise every term of Q
SHIPPED_Q = ProcessNoise.from_scenario(load_scenario("paper"))  # all zero: the world's fires do not drift


# ---- an independent EKF: own C(R,U), own exact derivatives, own angle model ------------------
def _lb(u):
    return 0.936 * math.exp(0.256 * u) + 0.461 * math.exp(-0.154 * u) - 0.397


def _lbp(u):
    return 0.936 * 0.256 * math.exp(0.256 * u) - 0.461 * 0.154 * math.exp(-0.154 * u)


def _c_and_grad(r, u):
    lb = _lb(u)
    sg = math.sqrt(lb * lb - 1.0)
    c = r * (1.0 - lb / (lb + sg))
    # d/dU of 1 - LB/(LB+sqrt(GB)) with GB = LB^2 - 1, by the quotient rule, written out here
    dsg = lb * _lbp(u) / sg
    dfrac = (_lbp(u) * (lb + sg) - lb * (_lbp(u) + dsg)) / (lb + sg) ** 2
    return c, 1.0 - lb / (lb + sg), -r * dfrac


def ref_predict(x, P, dt, qn=QN):
    r, u, th = x[2], x[3], x[4]
    c, dcr, dcu = _c_and_grad(r, u)
    v = K * c * np.array([math.sin(th), math.cos(th)])
    J = K * np.array([[dcr * math.sin(th), dcu * math.sin(th), c * math.cos(th)],
                      [dcr * math.cos(th), dcu * math.cos(th), -c * math.sin(th)]])
    F = np.eye(5)
    F[:2, 2:] = dt * J
    # exact discretisation by numerical quadrature of Phi(s) Qc Phi(s)^T (Simpson, exact for cubics)
    Qc = np.diag([qn.q_pos_m2_s, qn.q_pos_m2_s, qn.q_r_per_s, qn.q_u_per_s, qn.q_theta_rad2_s])

    def integrand(s):
        Ph = np.eye(5)
        Ph[:2, 2:] = s * J
        return Ph @ Qc @ Ph.T

    Q = dt / 6.0 * (integrand(0.0) + 4 * integrand(dt / 2) + integrand(dt))
    xn = x.copy()
    xn[:2] += dt * v
    return xn, F @ P @ F.T + Q


def ref_update(x, P, z, pose, Rm):
    dx, dy, pz = x[0] - pose[0], x[1] - pose[1], pose[2]
    hx = np.array([math.atan2(dx, pz), math.atan2(dy, pz), x[2], x[3], x[4]])
    H = np.eye(5)
    H[0, 0] = 1.0 / (1.0 + (dx / pz) ** 2) / pz
    H[1, 1] = 1.0 / (1.0 + (dy / pz) ** 2) / pz
    y = z - hx
    for i in (0, 1, 4):
        y[i] = (y[i] + math.pi) % (2 * math.pi) - math.pi
    S = H @ P @ H.T + Rm
    Kg = P @ H.T @ np.linalg.inv(S)
    I_KH = np.eye(5) - Kg @ H
    return x + Kg @ y, I_KH @ P @ I_KH.T + Kg @ Rm @ Kg.T


def _scenario_detections(seed=3, n=40):
    rng = np.random.default_rng(seed)
    noise = MeasurementNoise(0.02, 0.4, 0.3, 0.15)
    spot = dict(x=120.0, y=80.0, r=5.0, u=4.0, th=2.8)  # heading south-east-ish: theta wraps in residuals
    dets, t = [], 0.0
    for _ in range(n):
        t += rng.uniform(0.5, 6.0)
        c, _, _ = _c_and_grad(spot["r"], spot["u"])
        q = np.array([spot["x"], spot["y"]]) + t * K * c * np.array([math.sin(spot["th"]), math.cos(spot["th"])])
        truth = SpotTruth(0, q[0], q[1], 0, 0, 500.0, 500.0, spot["r"], spot["u"], spot["th"], 0.0, -1, 0)
        pose = (q[0] + rng.uniform(-25, 25), q[1] + rng.uniform(-25, 25), rng.uniform(30, 80))
        dets.append(simulate_detection(truth, pose, rng, noise, t_s=t, scout_sysid=1))
    return dets


@pytest.mark.parametrize("qn", [QN, SHIPPED_Q], ids=["random-walks", "shipped"])
def test_firespot_ekf_matches_independent_ekf(qn):
    dets = _scenario_detections()
    ekf = FirespotEKF.from_detection(dets[0], K, qn)
    x, P = initial_state_from_detection(dets[0])
    t = dets[0].t_s
    for d in dets[1:]:
        ekf.update_detection(d)
        x, P = ref_predict(x, P, d.t_s - t, qn)
        x, P = ref_update(x, P, d.z, d.scout_enu, d.noise_cov)
        t = d.t_s
        np.testing.assert_allclose(ekf.x, x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ekf.P, P, rtol=0, atol=1e-9)
    assert abs(ekf.x[4] - 2.8) < 0.2  # the filter actually learnt something


def test_tracker_equals_filterpy_ekf_for_one_fire():
    dets = _scenario_detections(seed=11)
    cfg = TrackerConfig(spread_scale_m_s=K, process_noise=QN, measurement_noise=MeasurementNoise(0.02, 0.4, 0.3, 0.15),
                        max_position_std_m=1e6)
    tracker = FirespotTracker(cfg)
    ekf = FirespotEKF.from_detection(dets[0], K, QN)
    tracker.update(dets[0].t_s, [dets[0]])
    for d in dets[1:]:
        ids = tracker.update(d.t_s, [d])
        ekf.update_detection(d)
        assert ids == [1]
        (tr,) = tracker.tracks
        np.testing.assert_allclose(tr.x, ekf.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr.P, ekf.P, rtol=0, atol=1e-9)
    # pure prediction to a later time: the tracker's vectorised predict equals filterpy's
    tracker.predict_to(dets[-1].t_s + 500.0)
    ekf.predict_to(dets[-1].t_s + 500.0)
    np.testing.assert_allclose(tracker.tracks[0].P, ekf.P, rtol=0, atol=1e-9)


def test_detection_is_frozen_and_validated():
    d = _scenario_detections(n=1)[0]
    with pytest.raises(AttributeError):
        d.t_s = 3.0  # type: ignore[misc]
    assert d.problem() is None
    bad = Detection(**{**d.__dict__, "scout_u_m": 0.0})
    assert "scout_u_m" in bad.problem()
    assert Detection(**{**d.__dict__, "phi_x_rad": float("nan")}).problem() == "non-finite field"
