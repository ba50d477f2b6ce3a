"""The search's bound of a face's luminance over a step (``jnd.kernel._luminance_top``) is the true largest
``l . n`` over the great-circle arc its unit normal runs along, up to rounding, and never looser than the arc slack it
replaced; the contrast-change box over two such arcs (``jnd.kernel._box_dc``) holds the true contrast change."""

from __future__ import annotations

import numpy as np
import pytest

from jnd import kernel


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _arc(n0, n1, count):
    """``count`` unit vectors along the shorter great-circle arc from ``n0`` to ``n1`` (slerp)."""
    gamma = np.arccos(np.clip(n0 @ n1, -1.0, 1.0))
    t = np.linspace(0.0, 1.0, count)[:, None]
    return (np.sin((1 - t) * gamma) * n0 + np.sin(t * gamma) * n1) / np.sin(gamma)


def _geometry(n0, n1):
    return kernel._arc_geometry(True, *n0, *n1)


@pytest.mark.parametrize("angle", [1e-6, 1e-3, 0.05, 0.5, 2.0, 3.0])
def test_luminance_top_is_the_arcs_largest_value(angle):
    rng = np.random.default_rng(11)
    for _ in range(200):
        n0 = _unit(rng.normal(size=3))
        axis = _unit(np.cross(n0, rng.normal(size=3)))
        n1 = np.cos(angle) * n0 + np.sin(angle) * axis  # at ``angle`` from n0
        light = _unit(rng.normal(size=3))
        arc = _arc(n0, n1, 20001)
        values = arc @ light
        true_max = values.max()
        r0, r1 = light @ n0, light @ n1
        top = kernel._luminance_top(r0, r1, _geometry(n0, n1))
        # an upper bound (the grid's largest is below the true one) ...
        assert top >= true_max - 1e-12
        # ... and the true one up to the grid (between grid points a cosine peak exceeds them by at most
        # 1 - cos(step / 2) ~ step^2 / 8, step = angle / 20000), SLACK_EPS, rounding, and the square-root-free
        # form: (R^2 - m^2) / (2 m) exceeds R - m by (R - m)^2 / (2 m), m the larger end value
        m = max(r0, r1)
        over = (true_max - m) ** 2 / (2 * m) if true_max > m else 0.0
        assert top <= true_max + (angle / 20000) ** 2 / 8 + over * 1.01 + 2 * kernel.SLACK_EPS + 1e-15
        # never looser than the arc slack it replaced (jnd.kernel._arc_slack)
        assert top <= max(r0, r1) + kernel._arc_slack(*n0, *n1) + 1e-15


def test_luminance_top_finds_a_peak_inside_the_arc():
    # a light at the arc's midpoint: both ends give cos(angle / 2), the middle gives 1
    n0 = np.array([1.0, 0.0, 0.0])
    n1 = np.array([0.0, 1.0, 0.0])
    light = _unit(n0 + n1)
    top = kernel._luminance_top(light @ n0, light @ n1, _geometry(n0, n1))
    assert top == pytest.approx(1.0, abs=1e-11)  # the peak, cos(0) (the ends: cos(pi / 4) = 0.707)


def test_box_bounds_the_contrast_change_of_two_moving_faces():
    # Two faces whose normals run along arcs (parametrised together, as both faces of a pair moving with one
    # vertex); the bound holds the true |c' - c0| at every point of the step, for each sign of Eq. (12).
    rng = np.random.default_rng(5)
    for _ in range(200):
        a0, b0 = _unit(rng.normal(size=3)), _unit(rng.normal(size=3))
        a1 = _unit(a0 + rng.normal(scale=0.3, size=3))
        b1 = _unit(b0 + rng.normal(scale=0.3, size=3))
        light = _unit(a0 + b0 + rng.normal(scale=0.5, size=3))
        la = np.maximum(_arc(a0, a1, 2001) @ light, 0.0)
        lb = np.maximum(_arc(b0, b1, 2001) @ light, 0.0)
        contrast = np.abs(la - lb) / np.maximum(la + lb, 1e-300)
        c0 = rng.uniform(0.0, 0.5)
        for fsign in (1.0, -1.0):
            true = np.abs(contrast - fsign * c0).max()
            got = kernel._box_dc(light @ a0, light @ b0, light @ a1, light @ b1, _geometry(a0, a1), _geometry(b0, b1),
                                 c0, fsign)
            assert got >= true - 1e-9
