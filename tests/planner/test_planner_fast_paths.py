"""The planner's fast paths equal the plain formulas they stand in for, to the bit.

``waypoints._run_in_legs`` repeats ``leg_length``'s run-in formula with the pose converted once (a
heading search calls it ~80 times), and ``types._lambda_max`` skips LAPACK for a diagonal velocity
prior; both must give exactly what the plain code gives, or plans would differ from the
environment's and the ground station's (docs/BENCHMARKS.md, sixth speed round).
"""

import math

import numpy as np

from planner.types import _lambda_max
from planner.waypoints import _run_in_legs, leg_length


def test_run_in_legs_is_leg_length_bit_for_bit():
    rng = np.random.default_rng(11)
    n = 0
    for _ in range(400):
        e, n_m, heading = rng.uniform(-3000, 3000), rng.uniform(-3000, 3000), rng.uniform(-math.pi, 2 * math.pi)
        pose = (float(e), float(n_m), float(heading))
        x, y = float(rng.uniform(-3000, 3000)), float(rng.uniform(-3000, 3000))
        radius = float(rng.choice([50.0, 120.0, rng.uniform(10, 800)]))
        run = float(rng.choice([600.0, 2700.0, rng.uniform(1, 3000)]))
        leg_at = _run_in_legs(pose, x, y, radius, run)
        for h in rng.uniform(-2 * math.pi, 2 * math.pi, 10):
            assert leg_at(h) == leg_length(pose, x, y, float(h), radius, run)
            n += 1
    assert n == 4000


def test_lambda_max_is_eigvalsh_bit_for_bit():
    rng = np.random.default_rng(12)
    cases = [np.diag(rng.uniform(1e-6, 1e3, 2)) for _ in range(2000)]
    cases += [np.diag([a, a]) for a in rng.uniform(1e-4, 10, 200)]  # isotropic, the usual prior
    cases += [np.diag([0.0, 1.0]), np.diag([1e-120, 2.0]), np.diag([3.0, 1e120]), np.zeros((2, 2))]  # LAPACK path
    for _ in range(500):  # not diagonal: the LAPACK path
        a = rng.normal(size=(2, 2))
        cases.append(a @ a.T)
    for p in cases:
        assert _lambda_max(p) == float(max(np.linalg.eigvalsh(p)[-1], 0.0)), p
