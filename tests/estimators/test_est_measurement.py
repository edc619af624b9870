"""The measurement contract: inverse model, simulated detections, the literal model's flaw."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from estimators import (
    Detection,
    MeasurementNoise,
    initial_state_from_detection,
    simulate_clutter,
    simulate_detection,
    simulate_scan,
)
from models.camera import literal_angles, measure, measurement_jacobian, measurement_residual, wrap_angle

NOISE = MeasurementNoise(0.01, 0.5, 0.5, 0.1)
SPOT = SimpleNamespace(x_m=130.0, y_m=95.0, r=6.0, u=5.0, theta_rad=3.1, intensity_kw_m=700.0)
POSE = (120.0, 100.0, 60.0)


def test_inverse_model_inverts_the_noise_free_measurement():
    z = measure([SPOT.x_m, SPOT.y_m, 6.0, 5.0, 3.1], POSE)
    det = Detection(0.0, 1, *POSE, z[0], z[1], 6.0, 5.0, 3.1, 700.0, 0.01, 0.5, 0.5, 0.1)
    x, _ = initial_state_from_detection(det)
    np.testing.assert_allclose(x, [SPOT.x_m, SPOT.y_m, 6.0, 5.0, 3.1], atol=1e-12)


def test_simulated_detections_have_the_stated_statistics():
    """Empirical mean/covariance of the inverse-model state over many detections vs the model's."""
    rng = np.random.default_rng(0)
    xs, Ps = [], []
    for _ in range(20_000):
        x, P = initial_state_from_detection(simulate_detection(SPOT, POSE, rng, NOISE, t_s=1.0, scout_sysid=3))
        xs.append(x)
        Ps.append(P)
    xs = np.array(xs)
    err = xs - [SPOT.x_m, SPOT.y_m, SPOT.r, SPOT.u, SPOT.theta_rad]
    err[:, 4] = wrap_angle(err[:, 4])
    np.testing.assert_allclose(err.mean(0), 0.0, atol=0.02)
    emp = np.cov(err.T)
    np.testing.assert_allclose(np.diag(emp), np.diag(np.mean(Ps, 0)), rtol=0.05)


def test_angle_residuals_wrap():
    y = measurement_residual([0.0, 0.0, 1.0, 1.0, -3.1], [0.0, 0.0, 1.0, 1.0, 3.1])
    assert abs(y[4] - (2 * math.pi - 6.2)) < 1e-12


def test_clutter_lies_in_the_footprint():
    rng = np.random.default_rng(1)
    for _ in range(500):
        d = simulate_clutter(POSE, 30.0, rng, NOISE, t_s=2.0)
        assert d.problem() is None
        assert math.hypot(*(d.ground_enu - POSE[:2])) <= 30.0 + 1e-9


def test_literal_paper_angles_are_unobservable_and_ours_are_not():
    """Eq. 10 read literally: the two angles sum to pi/2 and only carry the range, so every point
    on a circle around the scout gives the same measurement. Our per-axis angles tell them apart."""
    p = np.array(POSE)
    for ang in np.linspace(0, 2 * np.pi, 7):
        q = p[:2] + 25.0 * np.array([math.cos(ang), math.sin(ang)])
        lit = literal_angles(q, p)
        assert abs(lit.sum() - math.pi / 2) < 1e-12
        np.testing.assert_allclose(lit, literal_angles(p[:2] + [25.0, 0.0], p), atol=1e-12)
    H = measurement_jacobian([130.0, 95.0, 6.0, 5.0, 3.1], p)
    assert np.linalg.matrix_rank(H) == 5


def test_detection_dict_round_trip_and_errors():
    rng = np.random.default_rng(2)
    d = simulate_detection(SPOT, POSE, rng, NOISE, t_s=4.0, scout_sysid=7)
    assert Detection.from_dict(d.to_dict()) == d
    bad = d.to_dict()
    del bad["r_std"]
    bad["extra"] = 1
    try:
        Detection.from_dict(bad)
    except ValueError as exc:
        assert "r_std" in str(exc) and "extra" in str(exc)
    else:
        raise AssertionError("expected ValueError")


def test_simulated_scan_detection_probability_and_clutter_rate():
    rng = np.random.default_rng(3)
    inside = SimpleNamespace(**{**SPOT.__dict__, "x_m": 125.0, "y_m": 104.0})
    outside = SimpleNamespace(**{**SPOT.__dict__, "x_m": 200.0, "y_m": 100.0})
    n_real = n_clutter = 0
    frames = 4000
    for k in range(frames):
        dets = simulate_scan([inside, outside], POSE, rng, NOISE, 30.0, t_s=k * 0.5, scout_sysid=1,
                             detection_probability=0.9, clutter_rate_per_s=0.4, dt_s=0.5)
        for d in dets:
            near = math.hypot(*(d.ground_enu - (125.0, 104.0))) < 3.0 and abs(d.r_meas - SPOT.r) < 3.0
            n_real += near
            n_clutter += not near
    assert abs(n_real / frames - 0.9) < 0.02
    assert abs(n_clutter / frames - 0.2) < 0.03
