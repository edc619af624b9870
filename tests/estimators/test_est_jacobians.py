"""Every Jacobian against central finite differences over random states (hypothesis).

Derandomised so CI is reproducible; ``EST_HYPOTHESIS_EXAMPLES=5000`` explores more.
"""

from __future__ import annotations

import os

import numpy as np
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from estimators.process import (
    ProcessNoise,
    batch_velocity_and_jacobian,
    fx,
    process_jacobian,
    process_noise,
    velocity,
)
from models.camera import measure, measurement_jacobian

K = 1.0 / 60.0
N_EX = int(os.environ.get("EST_HYPOTHESIS_EXAMPLES", "200"))

states = st.tuples(
    st.floats(-2000, 2000), st.floats(-2000, 2000),  # qx, qy
    st.floats(0.2, 20.0), st.floats(0.05, 15.0), st.floats(-7.0, 7.0),  # R, U, theta
).map(np.array)
poses = st.tuples(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(5.0, 500.0)).map(np.array)
dts = st.floats(0.01, 60.0)
scales = st.sampled_from([K, 1.0, 0.3])


def central_jacobian(f, x, rel=1e-6):
    x = np.asarray(x, float)
    cols = []
    for i in range(len(x)):
        h = rel * max(1.0, abs(x[i]))
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.column_stack(cols)


@settings(max_examples=N_EX, deadline=None, derandomize=True)
@given(states, dts, scales)
def test_process_jacobian_matches_finite_differences(x, dt, k):
    F = process_jacobian(x, dt, k)
    # The model is translation invariant (checked here), so difference it at q = 0: at large |q|
    # the tiny increment dt*v drowns in the rounding of q + dt*v.
    x0 = x.copy()
    x0[:2] = 0.0
    np.testing.assert_allclose(fx(x, dt, k) - fx(x0, dt, k), np.r_[x[:2], 0, 0, 0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(process_jacobian(x0, dt, k), F, rtol=0, atol=0)
    F_fd = central_jacobian(lambda s: fx(s, dt, k), x0)
    # rounding error of a central difference: ~ eps * |f| / h with h = 1e-6 (relative)
    np.testing.assert_allclose(F, F_fd, rtol=1e-5, atol=1e-9 * max(1.0, np.abs(fx(x0, dt, k)).max()))


@settings(max_examples=N_EX, deadline=None, derandomize=True)
@given(states, poses)
def test_measurement_jacobian_matches_finite_differences(x, pose):
    H = measurement_jacobian(x, pose)
    H_fd = central_jacobian(lambda s: measure(s, pose), x)
    np.testing.assert_allclose(H, H_fd, rtol=1e-5, atol=1e-9)


@settings(max_examples=N_EX // 2, deadline=None, derandomize=True)
@given(st.lists(states, min_size=1, max_size=6), scales)
def test_batched_jacobian_equals_scalar_one(xs, k):
    X = np.array(xs)
    V, J = batch_velocity_and_jacobian(X, k)
    for x, v, j in zip(X, V, J):
        np.testing.assert_allclose(v, velocity(x, k), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(j, process_jacobian(x, 1.0, k)[:2, 2:], rtol=1e-12, atol=1e-15)


@settings(max_examples=N_EX // 3, deadline=None, derandomize=True)
@given(states, dts, scales)
def test_process_noise_is_the_exact_discretisation(x, dt, k):
    """Van Loan's matrix exponential (independent of our closed form) gives the same Q(dt)."""
    noise = ProcessNoise(0.02, 3e-4, 2e-4, 5e-5)
    A = np.zeros((5, 5))
    A[:2, 2:] = process_jacobian(x, 1.0, k)[:2, 2:]
    Qc = np.diag([noise.q_pos_m2_s, noise.q_pos_m2_s, *noise.qp])
    M = np.zeros((10, 10))
    M[:5, :5] = -A
    M[:5, 5:] = Qc
    M[5:, 5:] = A.T
    E = scipy.linalg.expm(M * dt)
    Phi = E[5:, 5:].T
    Qd = Phi @ E[:5, 5:]
    np.testing.assert_allclose(Phi, process_jacobian(x, dt, k), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(process_noise(x, dt, k, noise), Qd, rtol=1e-7, atol=1e-12 * max(1.0, dt**3))
