"""The first-crossing sweep's step control (jnd.kernel): the first step and the interpolation it predicts with.

The sweep's proof does not depend on these (tests/test_jnd_first_crossing.py checks the property); these
tests check that each piece computes what its docstring says, with the expected numbers derived beside them.
"""

from __future__ import annotations

import numpy as np
import pytest

from jnd import kernel


def _quadratic(a, b, t):
    return a * t + b * t * t


@pytest.mark.parametrize("a, b, scale", [(2.0, 5.0, 1.0), (1e5, 1e9, 1e-6), (3.0, -0.5, 1.0), (0.1, 40.0, 1.0)])
def test_quadratic_solve_recovers_the_root_of_a_quadratic_through_the_origin(a, b, scale):
    # Two points of x = a t + b t^2 determine it (it passes through the origin); the aim's root is then exact
    # up to rounding, inside the bracket and beyond it (extrapolation).
    t_lo, t_hi = 0.4 * scale, 1.1 * scale
    for t_star in np.array([0.5, 0.8, 1.05, 1.6, 2.5]) * scale:
        x_aim = _quadratic(a, b, t_star)
        if b < 0 and t_star > -a / (2 * b):
            continue  # past the concave model's peak: not the smallest root
        got = kernel._quadratic_solve(t_lo, _quadratic(a, b, t_lo), t_hi, _quadratic(a, b, t_hi), x_aim)
        assert got == pytest.approx(t_star, rel=1e-9)


def test_quadratic_solve_has_no_root_below_a_concave_peak_or_for_unusable_points():
    a, b = 3.0, -0.5  # peak x = a^2 / (4 |b|) = 4.5 at t = 3
    x_lo, x_hi = _quadratic(a, b, 1.0), _quadratic(a, b, 2.0)
    assert kernel._quadratic_solve(1.0, x_lo, 2.0, x_hi, 4.6) == -1.0
    assert kernel._quadratic_solve(0.0, 0.0, 2.0, x_hi, 1.0) == -1.0  # t_lo = 0: one point only
    assert kernel._quadratic_solve(2.0, x_hi, 1.0, x_lo, 1.0) == -1.0  # t_lo > t_hi
    assert kernel._quadratic_solve(1.0, -1.0, 2.0, x_hi, 1.0) == -1.0  # a ratio below 0


def test_interpolate_stays_strictly_inside_its_bracket():
    # Whatever the two points (power laws of any exponent, noise, plateaus), the next displacement lies in
    # (t_lo, t_hi): the sweep relies on it to make progress.
    rng = np.random.default_rng(11)
    for _ in range(3000):
        t_lo = 10 ** rng.uniform(-9, 0)
        t_hi = t_lo * (1 + 10 ** rng.uniform(-6, 1))
        x_lo = 10 ** rng.uniform(-4, 0.1) if rng.random() < 0.9 else 0.0
        x_hi = x_lo * (1 + 10 ** rng.uniform(-6, 1.5)) if x_lo else 10 ** rng.uniform(-1, 1)
        x_aim = x_lo + (x_hi - x_lo) * rng.uniform(0.001, 0.999)
        t = kernel._interpolate(t_lo, x_lo, t_hi, x_hi, x_aim)
        assert t_lo < t < t_hi, (t_lo, x_lo, t_hi, x_hi, x_aim, t)


def test_interpolate_uses_the_quadratic_where_its_root_is_in_the_bracket():
    a, b = 62000.0, 1.3e9  # the ratio of a vertex of horse.ply subdivided twice, fitted to two of its evaluations
    t_lo, t_hi = 1.43e-5, 1.74e-5
    t = kernel._interpolate(t_lo, _quadratic(a, b, t_lo), t_hi, _quadratic(a, b, t_hi), _quadratic(a, b, 1.6e-5))
    assert t == pytest.approx(1.6e-5, rel=1e-9)


def _query_state(edges, sens):
    """Scratch of a query (kernel._alloc) with pair ``j`` sharing an edge of length ``edges[j]`` through the vertex
    (role 0; ``None``: the vertex is opposite that pair's edge, role 2) and initial sensitivity ``sens[j]``; face
    normals left at 0, so the direction's tangent component is taken as 1."""
    m = len(edges)
    qs = kernel._alloc(m, 1, 1)
    quad, role, sens0 = qs[0], qs[1], qs[3]
    quad[:] = 0.0
    for j, (length, s) in enumerate(zip(edges, sens)):
        role[j] = 0 if length is not None else 2
        quad[j, 1, 0] = 1.0 if length is None else length
        sens0[j] = s
    return qs, m


def test_first_step_is_a_quarter_of_the_contrast_threshold_times_the_mean_edge():
    # FIRST_STEP_OF_THRESHOLD / S of the mean edge through the vertex: edges 1 and 2 (the role-2 pair's edge does
    # not pass through the vertex) -> mean 1.5; S = 40, the largest sensitivity (a role-2 pair's counts too).
    qs, m = _query_state([1.0, 2.0, None], [10.0, 25.0, 40.0])
    dirs = np.array([[0.0, 0.0, 1.0]])
    assert kernel._first_step(qs, m, 100.0, dirs, 0.0) == pytest.approx(0.25 / 40.0 * 1.5, rel=1e-15)
    # The tangent term adds tangent * tau of the edge (tau = 1 here: no normal to measure the direction from).
    assert kernel._first_step(qs, m, 100.0, dirs, 0.093) == pytest.approx((0.25 / 40.0 + 0.093) * 1.5, rel=1e-15)
    # At most half the search bound.
    assert kernel._first_step(qs, m, 0.001, dirs, 0.0) == 0.0005


def test_first_step_ignores_pairs_that_do_not_count_and_falls_back_on_the_bound():
    # A negative sensitivity marks a pair behind the camera: S is the largest of the others.
    qs, m = _query_state([1.0, 3.0], [-1.0, 5.0])
    dirs = np.array([[0.0, 0.0, 1.0]])
    assert kernel._first_step(qs, m, 100.0, dirs, 0.0) == pytest.approx(0.25 / 5.0 * 2.0, rel=1e-15)
    # No pair counts: FIRST_STEP_OF_UPPER of the bound, as for a vertex without an edge of its own.
    qs, m = _query_state([1.0, 3.0], [-1.0, -1.0])
    assert kernel._first_step(qs, m, 100.0, dirs, 0.0) == kernel.FIRST_STEP_OF_UPPER * 100.0
    qs, m = _query_state([None], [5.0])
    assert kernel._first_step(qs, m, 100.0, dirs, 0.0) == kernel.FIRST_STEP_OF_UPPER * 100.0
