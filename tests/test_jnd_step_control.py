"""The first-crossing sweep's step control (jnd.kernel): the first step, the interpolation it predicts with, and the
element solve that aims each step (one element's own ratio, the evaluation's number).

The sweep's proof does not depend on these (tests/test_jnd_first_crossing.py checks the property); these
tests check that each piece computes what its docstring says, with the expected numbers derived beside them.
"""

from __future__ import annotations

import numpy as np
import pytest

from jnd import kernel
from jnd.profiler import Profiler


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


def _cow_query(mesh_path, v, n_lights=16):
    """A real query of cow.obj's merged vertex ``v`` (light-independent lights, its normal): the kernel's scratch
    after kernel._query_setup, and the arguments kernel._evaluate takes after them."""
    prof = Profiler(mesh_path("cow.obj"))
    topo = prof.topology
    independent, fixed, pattern = prof._lights("independent", n_lights)
    verts = np.array([v])
    normals, t1, t2, alpha = prof._query_arrays(verts)
    dirs = prof._directions_of(prof._direction_source("normal", 4, None), verts)[0]
    m = int(topo.vertex_ptr[v + 1] - topo.vertex_ptr[v])
    qs = kernel._alloc(m, n_lights, 1)
    lights = np.empty((3, n_lights))
    kernel._query_setup(0, v, 1, topo.positions, topo.pairs, prof._na0, prof._nb0, prof._sens0, topo.vertex_ptr,
                        topo.vertex_pair, topo.vertex_role, np.ascontiguousarray(fixed.T), independent, normals, t1,
                        t2, alpha, pattern.polar_fraction, np.cos(pattern.azimuth_rad), np.sin(pattern.azimuth_rad),
                        prof._view, prof._cam, prof._model, lights, qs)
    jnd = float(prof.thresholds(light="independent", n_lights=n_lights,
                                vertices=[int(prof.first_file_vertices()[v])]).jnd[0])
    return prof, qs, m, lights, dirs, jnd


@pytest.mark.parametrize("v", [0, 17, 1500])
def test_element_ratio_is_the_evaluations_own_number_for_every_element(mesh_path, v):
    prof, qs, m, lights, dirs, jnd = _cow_query(mesh_path, v)
    topo = prof.topology
    vpos, c0 = topo.positions[v], qs[5]
    args = (prof._view, prof._cam, prof._model)
    pair_args = (topo.positions, topo.pairs, prof._na0, prof._nb0, prof._sens0, topo.vertex_ptr, topo.vertex_pair,
                 topo.vertex_role, *args)
    for d in (0.3 * jnd, jnd, 3.0 * jnd):
        best, _, _, arg = kernel._evaluate(kernel._VALUE, 0, 0.0, d, vpos, dirs, m, qs, lights, *args, 0.0, 0.0)
        # the element _evaluate names as its largest has exactly its largest ratio
        assert arg >= 0 and kernel._element_ratio(d, arg, vpos, dirs, m, qs, lights, *args) == best
        # and every counting element (pair j, light l) has the ratio kernel.pair_ratios computes for it alone
        for l in range(lights.shape[1]):
            alone = kernel.pair_ratios(v, dirs[0], np.array([d]), np.ascontiguousarray(lights[:, l]), *pair_args)[0]
            for j in range(m):
                if c0[j, l] >= 0.0:
                    assert kernel._element_ratio(d, j * lights.shape[1] + l, vpos, dirs, m, qs, lights, *args) \
                        == alone[j], (d, j, l)


def test_element_solve_finds_where_the_element_reaches_its_aim(mesh_path):
    prof, qs, m, lights, dirs, jnd = _cow_query(mesh_path, 17)
    vpos, args = prof.topology.positions[17], (prof._view, prof._cam, prof._model)
    t1 = 0.4 * jnd
    x1, _, _, arg = kernel._evaluate(kernel._VALUE, 0, 0.0, t1, vpos, dirs, m, qs, lights, *args, 0.0, 0.0)
    for aim in (0.5 * x1, 2.0 * x1, 2.5 * x1):
        t = kernel._element_solve(t1, x1, aim, kernel._element_record(arg, vpos, dirs, m, qs, lights, *args))
        assert t > 0.0
        x = kernel._element_ratio(t, arg, vpos, dirs, m, qs, lights, *args)
        # close to the aim on the element's own ratio after ELEMENT_STEPS (3) secant steps on the quadratic through
        # the origin (measured: 8e-9, 4e-6 and 2e-5 relative for aims 0.5, 2 and 2.5 times x1; the band a step
        # aims into is 0.9 % of the ratio wide)
        assert abs(x / aim - 1) < 1e-4
        assert (t < t1) == (aim < x1)  # the ratio grows with the displacement here
