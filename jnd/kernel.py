"""The per-vertex visibility evaluation (paper §4.2, Eqs. 9-12) and threshold search (§4.3, Algorithm 1).

Compiled with numba (numpy alone cannot do the light-independent mode at interactive speed: a
vertex affects about 12 face pairs, the light-independent mode evaluates each under 64-256 lights,
and the search evaluates that several times per vertex).  The perceptual formulas are not
rewritten here: they are :mod:`jnd.perception`'s own functions, compiled (Eq. 7 with one power fewer when
``s = 1``, the same numbers: :func:`_masking`).  Queries run in parallel
over blocks of vertices (``numba.prange`` over lanes that share the blocks out as they go,
:func:`jnd._numba.lane_walk`); every vertex is computed on its own with the same arithmetic whatever the
number of threads or which thread takes it, so results are identical to a serial run, bit for bit.

A *query* is one vertex with ``K`` displacement directions and ``N`` lights.  Its visibility at a
displacement magnitude ``d`` is the largest detection probability over every (direction, light,
affected face pair) *element*; its JND is the smallest ``d`` at which that visibility reaches ``th``
(the minimum over directions and lights of each one's first crossing).

Per face pair (§4.2): the displaced vertex replaces its position in the pair's faces, the two face
normals are recomputed from the cross products (Eq. 9 is the same cross product written out for one
moved corner), the new contrast follows Eq. (2) (Eq. (3) wherever both faces are lit), the contrast
change follows Eq. (12) *including* the convexity flip (``delta_c = c' + c`` when
``sgn(nA . (b - e0))`` changes; meshJND computes the flip and then ignores it), the threshold is
Eq. (8) at the *initial* contrast and at the more sensitive (larger CSF) of the initial and new
frequencies, and the probability is Eq. (11).

Which pairs count under a light: those whose two faces are both lit (``l . n > 0``) before the
displacement.  The paper states that the contrast is defined only there (§4.4, Eq. 3 is derived
for it, and the masking experiment measured it there).  A pair with a face in shadow has Michelson
contrast 1 (Eq. 2) however dim its lit face, and 0 when both go dark, so including it would make
the visibility jump between 0 and 1 at the shadow terminator; the back of a model under a front
light (both faces dark) would get the distance to the nearest terminator as its JND.  Left out, a
region in shadow is invisible up to the bound (flagged).  After the displacement, Eq. (2) applies as
written: a face that turns away from the light has luminance 0.

The first crossing (``METHOD_FIRST_CROSSING``, the default)
-----------------------------------------------------------
Algorithm 1 brackets ``[0, upper]`` and bisects; it assumes the visibility grows with ``d``.  Where
it does not (a convexity flip, a face turning from the light, a near-degenerate face that swings
round at a tiny displacement), bisection can step over an earlier crossing and report a
displacement larger than one that is already visible.  This search cannot: it sweeps ``d`` upwards
from 0 and only advances over an interval ``[d0, d1]`` once it has *proved* that no displacement in
it reaches the threshold, by an upper bound of the visibility over the whole interval:

- Moving one vertex along a line, the un-normalised normal of every face through it is linear in
  ``d`` (a cross product of two edges from the moving vertex; the quadratic term is ``u x u = 0``),
  so the unit normal runs along the shorter great-circle arc between its values at ``d0`` and
  ``d1``.  On that arc ``l . n = M cos(psi) + V sin(psi)`` (``psi`` the angle from the arc's midpoint):
  its largest value is an end's or, where it peaks inside the arc, ``sqrt(M^2 + V^2)``, and its smallest
  an end's (a positive cosine has no inner minimum on an arc shorter than a half circle): each face's
  luminance range over the step, exact up to rounding (:func:`_luminance_top`; never wider than the arc
  slack ``1 - cos(gamma / 2)`` for a unit light, ``gamma`` the arc's angle, the bound used before).
- The new contrast ``|la - lb| / (la + lb)`` is a function of ``la / lb`` alone, so over the box of
  luminances its extremes are at two corners (and 0 when the box meets ``la = lb``).
- The convexity sign ``nA . (b - e0)`` has the sign of the tetrahedron volume of the pair, which is
  affine in the moving vertex: it can change inside the interval only if it differs at an end, and then
  at the zero of the volume's interpolation, where the two faces are coplanar; the step is bounded on
  each side of that point with its own sign (one box spanning both sides would take ``c' + c0`` with the
  larger ``c'`` of either side, a bound loose by about ``2 c'``).
- The frequency of the pairs whose opposite vertex moves: the projected end point runs along a
  segment on screen (perspective maps segments to segments while in front of the camera), so the
  cycle's pixel length lies between the point-to-segment distance and the larger end distance; the
  CSF over a frequency range ``[f_lo, f_hi]`` is at most ``(1 - a + f_hi / f0) exp(-f_lo^p)`` (a
  growing factor times a falling one) and never more than its global maximum.  Eq. (8)'s threshold
  falls as the sensitivity rises (for ``s = 1``; the general case takes each term's own extreme).

The step from ``d0`` aims at the lower part of the band ``[th - precision, th)``: at the displacement where
the element (direction, pair, light) that gave the latest evaluation its visibility reaches that goal, found
on that one element's own ratio (:func:`_element_solve`, a few scalar evaluations); where that fails, by
interpolating or extrapolating the visibility itself (:func:`_interpolate`).  A step whose bound fails
is shortened, and the sweep stops at the first proved point whose visibility is in that band.
The reported JND ``d`` therefore has ``th - precision <= p(d) < th`` and *every* displacement below it
has visibility below ``th`` (the property ``tests/test_jnd_first_crossing.py`` checks on a fine grid).
It is one-sided where Algorithm 1 accepts ``|p - th| <= precision``: a JND at ``p = 0.953`` would have
visible displacements just below it.

Flags (bit field): ``FLAG_AT_BOUND`` the displacement is invisible up to ``upper`` (the bound is
returned); ``FLAG_JUMP`` the visibility jumps across the whole band (it is not continuous there:
both faces of a pair going dark at once); the sweep closes in on the jump to ``1e-10`` of ``d`` and
returns the largest proved-invisible displacement; ``FLAG_NO_PAIRS`` the vertex affects no face pair
(the bound is returned); ``FLAG_MAX_EVALS`` the search ran out of evaluations (the largest
proved-invisible displacement is returned); ``FLAG_BEHIND_CAMERA`` (set by :mod:`jnd.profiler`) the vertex is behind the camera; ``FLAG_NON_MONOTONE`` the visibility was seen to fall as
the displacement grows: below the threshold at the upper bound although the JND is below it (where
Algorithm 1, which tests the bound first, would have returned the bound), or lower at a larger
displacement of the sweep than at a smaller one.

``METHOD_BISECTION`` is Algorithm 1 verbatim (bound first, then midpoints, ``|p - th| <= precision``),
kept to compare with the paper; it is the search that can step over a crossing.
"""

from __future__ import annotations

import numpy as np

from . import perception
from ._numba import lane_take, lane_walk, numba

from .flags import (FLAG_AT_BOUND, FLAG_BEHIND_CAMERA, FLAG_JUMP, FLAG_MAX_EVALS,  # noqa: F401  (re-exported)
                    FLAG_NO_PAIRS, FLAG_NON_MONOTONE, METHOD_BISECTION, METHOD_FIRST_CROSSING)

#: A step is proved invisible when its bound is below the threshold ratio by this relative margin
#: (room for the rounding of the end-point evaluations; the bound itself is exact arithmetic).
CERT_MARGIN = 1e-9
#: Absolute room added to every luminance range for the rounding of the unit normals.
SLACK_EPS = 1e-12
#: Relative and absolute (times ``upper``) step below which the sweep declares a jump.
JUMP_REL = 1e-10
JUMP_ABS = 1e-14
#: Proved steps shorter than this (relative) twice in a row: the bound cannot close the gap (a face
#: swinging round as it passes through a degenerate position, a jump): stop there, flagged as a jump.
STALL_REL = 1e-7
#: Elements whose cheap box bound reaches this fraction of the threshold ratio get the refined bound (only those can
#: fail a step; the step control aims at the band whatever the bound, so it needs no tighter estimate of the rest:
#: 0.8 and 0.99 took the same evaluations, 3.128 per vertex on 19,891 of horse.ply subdivided twice, 64 lights).
REFINE_FRACTION = 0.99
#: The sweep's first step (:func:`_first_step`): ``FIRST_STEP_OF_THRESHOLD / S + tangent * tau`` of the
#: mean length of the edges at the vertex, ``S`` the largest initial sensitivity (the CSF at the
#: frequency, Eq. 6) of its pairs, ``1 / S`` the contrast threshold without masking (Eq. 8), ``tau`` the
#: direction's component tangent to the vertex's faces; at most half the search bound;
#: ``FIRST_STEP_OF_UPPER`` of the bound for a vertex without an incident edge in its pairs.  Measured:
#: along the normal the JND is 0.4-3 % of the mean edge on buste.off and horse.ply (5th-95th percentiles,
#: light-independent, ``S`` 28-47) and 4-9 % on horse.ply subdivided twice (edges a quarter as long, so
#: at the display's Nyquist frequency, ``S = 4.3``): a share of the edge alone started that mesh 10x
#: too low (6.05 evaluations per vertex, 5.00 with ``1 / S``).  Along an edge the JND is 11 % (buste.off
#: subdivided once) to 24 % (horse.ply) of the edge's length (medians; 5th percentiles 0.5 % and 6 %).
#: The profile (:func:`search`) passes ``tangent = 0``; the simplification's edge JNDs pass
#: :data:`FIRST_STEP_TANGENT`: evaluations per edge JND of the subdivided buste.off's simplification
#: 6.47 with 0, 4.67 with 0.093 (measured with the share of the edge, 0.007, for the first term).
FIRST_STEP_OF_THRESHOLD = 0.25
FIRST_STEP_TANGENT = 0.093
FIRST_STEP_OF_UPPER = 5e-4
#: Secant steps of the step control's element solve (:func:`_element_solve`).
ELEMENT_STEPS = 3

# modes of _evaluate
_VALUE = 0  # visibility at d1 only
_BOUND = 2  # ... and the bound over [d0, d1] from the state at d0, and the state at d1 for a later step
_REACHES = 1  # whether the visibility at d1 reaches a level: as _VALUE, stopping at the first pair that reaches it

_csf = numba.njit(cache=True)(perception.csf_formula)


_masking_of_power = numba.njit(cache=True)(perception.masking_of_power)


@numba.njit(cache=True)
def _masking(c_norm, k1, k2, s, b):
    """Eq. (7), :func:`jnd.perception.masking_formula`, without the power ``x**s`` when ``s == 1`` (the paper's
    fit): ``pow(x, 1.0)`` is ``x`` exactly, and the pow it saves was a third of the search's
    (``tests/test_jnd_kernel.py`` compares the two bit for bit)."""
    return _masking_of_power(k2 * c_norm if s == 1.0 else (k2 * c_norm) ** s, k1, b)


@numba.njit(cache=True, inline="always")
def _cross_unit(ax, ay, az, bx, by, bz):
    """Unit cross product and the cross product's length (0 for parallel vectors)."""
    x = ay * bz - az * by
    y = az * bx - ax * bz
    z = ax * by - ay * bx
    n = np.sqrt(x * x + y * y + z * z)
    if n > 0.0:
        return x / n, y / n, z / n, n
    return 0.0, 0.0, 0.0, 0.0


@numba.njit(cache=True, inline="always")
def _curvature_terms(n0x, n0y, n0z, len0, n1x, n1y, n1z, len1, step):
    """For a face whose cross product ``C(s) = C0 + s C1`` is linear in the step ``s in [0, step]``
    (``C(0) = len0 n0``, ``C(step) = len1 n1``): ``(K1, K2)`` such that for a unit light, with
    ``P(s) = l . C(s)``, the luminance ``l . n(s) = P(s) / |C(s)|`` deviates from its linear
    interpolation between the ends by at most ``step^2 / 8 * (|P'| K1 + max|P| K2)``
    (the interpolation error bound, with ``|(P/|C|)''| <= |P'| |Q'| / Q^1.5 + |P| (3/4 Q'^2 / Q^2.5 + |C1|^2 / Q^1.5)``,
    ``Q = |C|^2``, at the interval's worst ``Q`` and ``Q'``).  ``K1 < 0`` when ``|C|`` may vanish.
    """
    c0x = n0x * len0
    c0y = n0y * len0
    c0z = n0z * len0
    c1x = (n1x * len1 - c0x) / step
    c1y = (n1y * len1 - c0y) / step
    c1z = (n1z * len1 - c0z) / step
    cc = c1x * c1x + c1y * c1y + c1z * c1z
    bq = c0x * c1x + c0y * c1y + c0z * c1z
    q_min = min(len0 * len0, len1 * len1)
    if cc > 0.0:
        s_star = -bq / cc
        if 0.0 < s_star < step:
            q_min = max(len0 * len0 - bq * bq / cc, 0.0)
    q_min *= 1.0 - 1e-9
    if not q_min > 0.0:
        return -1.0, -1.0
    dq = 2.0 * max(abs(bq), abs(bq + step * cc))
    q15 = q_min * np.sqrt(q_min)
    return dq / q15, 0.75 * dq * dq / (q15 * q_min) + cc / q15


@numba.njit(cache=True, inline="always")
def _view_rows(view):
    """The three rows of the (4, 4) view matrix that place a point in eye space, as tuples of numbers (what
    :func:`_length_px` reads; an element's record, :func:`_element_record`, carries them instead of the array)."""
    return ((view[0, 0], view[0, 1], view[0, 2], view[0, 3]), (view[1, 0], view[1, 1], view[1, 2], view[1, 3]),
            (view[2, 0], view[2, 1], view[2, 2], view[2, 3]))


@numba.njit(cache=True, inline="always")
def _length_px(px, py, pz, qx, qy, qz, rows, focal_px, width_px, height_px):
    """On-screen pixel length of segment p-q (see jnd.display.Camera.length_px, same rule); ``rows`` the view
    matrix's (:func:`_view_rows`)."""
    v0, v1, v2 = rows
    pe0 = v0[0] * px + v0[1] * py + v0[2] * pz + v0[3]
    pe1 = v1[0] * px + v1[1] * py + v1[2] * pz + v1[3]
    pe2 = v2[0] * px + v2[1] * py + v2[2] * pz + v2[3]
    qe0 = v0[0] * qx + v0[1] * qy + v0[2] * qz + v0[3]
    qe1 = v1[0] * qx + v1[1] * qy + v1[2] * qz + v1[3]
    qe2 = v2[0] * qx + v2[1] * qy + v2[2] * qz + v2[3]
    dp = -pe2
    dq = -qe2
    if dp <= 0.0 or dq <= 0.0:
        depth = max(abs(dp), abs(dq))
        length3 = np.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)
        return length3 * focal_px / max(depth, 1e-300)
    ux = width_px / 2.0 + pe0 * focal_px / dp
    uy = height_px / 2.0 + pe1 * focal_px / dp
    wx = width_px / 2.0 + qe0 * focal_px / dq
    wy = height_px / 2.0 + qe1 * focal_px / dq
    return np.sqrt((ux - wx) ** 2 + (uy - wy) ** 2)


@numba.njit(cache=True, inline="always")
def _displaced_pair(r, nx, ny, nz, corners, sign0, sens0, rows, cam, a_, f0_, p_):
    """A face pair whose corner of role ``r`` (0-3: e0, e1, a, b) moved to ``(nx, ny, nz)``; ``corners`` its four
    corners before, as 3-tuples.  Returns ``(ax, ay, az, lena, bx, by, bz, lenb, vol, sens, moved)``: the unit
    normals and cross-product lengths of face A = (e0, e1, a) and face B = (e1, e0, b); where both are > 0 also
    ``vol``, the pair's signed volume ``(e1 - e0) x (a - e0) . (b - e0)`` times the initial sign ``sign0`` of
    ``nA . (b - e0)`` (negative where the convexity flipped, Eq. 12; affine in the displacement, as a determinant
    with one moving column, so that a step can find where it changes sign) and the sensitivity
    the threshold uses: the more sensitive of the initial ``sens0`` and the new frequency's (Eq. 10; only the pairs
    whose opposite vertex moved change it), ``moved`` when the new one is.  :func:`_evaluate` and
    :func:`_element_ratio_at` share it, so that the element solve's ratio is the evaluation's number."""
    ex, ey, ez = (nx, ny, nz) if r == 0 else corners[0]
    fx, fy, fz = (nx, ny, nz) if r == 1 else corners[1]
    gx, gy, gz = (nx, ny, nz) if r == 2 else corners[2]
    hx, hy, hz = (nx, ny, nz) if r == 3 else corners[3]
    ax, ay, az, lena = _cross_unit(fx - ex, fy - ey, fz - ez, gx - ex, gy - ey, gz - ez)
    bx, by, bz, lenb = _cross_unit(ex - fx, ey - fy, ez - fz, hx - fx, hy - fy, hz - fz)
    sens = sens0
    if not (lena > 0.0 and lenb > 0.0):
        return ax, ay, az, lena, bx, by, bz, lenb, 0.0, sens, False  # a face collapsed to a segment
    vol = (ax * (hx - ex) + ay * (hy - ey) + az * (hz - ez)) * lena * sign0
    moved = False
    if r >= 2:
        focal_px, width_px, height_px, px_per_degree = cam
        npx = _length_px(gx, gy, gz, hx, hy, hz, rows, focal_px, width_px, height_px)
        s_new = _csf(px_per_degree / max(npx, 2.0), a_, f0_, p_)
        if s_new > sens:
            sens = s_new
            moved = True
    return ax, ay, az, lena, bx, by, bz, lenb, vol, sens, moved


@numba.njit(cache=True, inline="always")
def _project(x, y, z, view, focal_px, width_px, height_px):
    """Pixel coordinates and depth of a model point (depth <= 0: behind the camera, pixels undefined)."""
    ex = view[0, 0] * x + view[0, 1] * y + view[0, 2] * z + view[0, 3]
    ey = view[1, 0] * x + view[1, 1] * y + view[1, 2] * z + view[1, 3]
    ez = view[2, 0] * x + view[2, 1] * y + view[2, 2] * z + view[2, 3]
    dep = -ez
    if dep <= 0.0:
        return 0.0, 0.0, dep
    return width_px / 2.0 + ex * focal_px / dep, height_px / 2.0 + ey * focal_px / dep, dep


@numba.njit(cache=True, inline="always")
def _segment_distance(px, py, ax, ay, bx, by):
    """Distance from point p to segment a-b in the plane."""
    dx = bx - ax
    dy = by - ay
    den = dx * dx + dy * dy
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / den
        t = min(max(t, 0.0), 1.0)
    return np.sqrt((ax + t * dx - px) ** 2 + (ay + t * dy - py) ** 2)


@numba.njit(cache=True, inline="always")
def _michelson(a, b):
    t = a + b
    return abs(a - b) / t if t > 0.0 else 0.0


@numba.njit(cache=True, inline="always")
def _arc_slack(x0, y0, z0, x1, y1, z1):
    """``1 - cos(gamma/2)`` for unit vectors 1 and 0 at angle ``gamma`` (from the chord ``2 sin(gamma/2)``)."""
    q = ((x1 - x0) ** 2 + (y1 - y0) ** 2 + (z1 - z0) ** 2) / 4.0
    if q >= 1.0:
        return 1.0 + SLACK_EPS
    return q / (1.0 + np.sqrt(1.0 - q)) + SLACK_EPS


@numba.njit(cache=True, inline="always")
def _arc_geometry(moves, x0, y0, z0, x1, y1, z1):
    """What :func:`_luminance_top` needs of a face's unit normal running along the shorter great-circle arc from
    ``(x0, y0, z0)`` to ``(x1, y1, z1)`` (a face with one moving corner: its cross product is linear in ``d``):
    ``(q, 1 / cos^2, 1 / sin^2, slack, floor, below)``.  ``q = sin^2`` of half the arc's angle where the exact
    extremes apply (a face that moves along an arc shorter than a half circle), else 0; ``slack`` the arc slack
    (:func:`_arc_slack`; :data:`SLACK_EPS` for a face that does not move), the most the largest value can exceed
    the ends'; ``floor`` what it exceeds them by at least (``slack`` where the extremes are not exact, else 0);
    ``below`` how far the smallest can fall below the ends' (:data:`SLACK_EPS` where exact, else ``slack``)."""
    if not moves:
        return 0.0, 0.0, 0.0, SLACK_EPS, SLACK_EPS, SLACK_EPS
    q = ((x1 - x0) ** 2 + (y1 - y0) ** 2 + (z1 - z0) ** 2) / 4.0
    slack = _arc_slack(x0, y0, z0, x1, y1, z1)
    if 0.0 < q < 1.0:
        return q, 1.0 / (1.0 - q), 1.0 / q, slack, 0.0, SLACK_EPS
    return 0.0, 0.0, 0.0, slack, slack, slack


@numba.njit(cache=True, inline="always")
def _luminance_top(r0, r1, geo):
    """The largest ``l . n`` over a face's arc (:func:`_arc_geometry`) whose ends give ``r0`` and ``r1``, up to
    rounding.  On the arc, ``l . n = M cos(psi) + V sin(psi)`` for ``psi`` in ``[-h, h]`` from its midpoint, with
    ``M cos(h) = (r0 + r1) / 2`` and ``V sin(h) = (r1 - r0) / 2``: it peaks inside where ``M > 0`` and
    ``|V| cos(h) < M sin(h)``, at ``R = sqrt(M^2 + V^2)``, otherwise at an end.  ``R - max`` is bounded by
    ``(R^2 - max^2) / (2 max)`` (no square root), and never taken above the arc slack (which bounds it too).  The
    smallest is at an end (or <= 0: on an arc shorter than a half circle a positive cosine has no inner minimum).
    """
    q, inv_c2, inv_s2, slack, floor, _ = geo
    top = _mx(r0, r1)
    p = 0.5 * (r0 + r1)
    h = 0.5 * (r1 - r0)
    inner = (p > 0.0) & (_ab(h) * (1.0 - q) < p * q)  # never where q = 0
    excess = (p * p * inv_c2 + h * h * inv_s2 - top * top) / (2.0 * _mx(top, 1e-300))  # (top > 0 where inner)
    return top + _mx(_mn(slack, _mx(excess if inner else 0.0, 0.0) + SLACK_EPS), floor)


@numba.njit(cache=True, inline="always")
def _box_dc(ra0, rb0, ra1, rb1, geo_a, geo_b, cj, fsign):
    """Bound of ``delta_c = |c' - fsign c0|`` over a step whose ends give the raw luminances ``(ra0, rb0)`` and
    ``(ra1, rb1)`` and along which the convexity sign does not change: each face's luminance within its range over
    its arc (:func:`_luminance_top`; the smallest at an end), and the contrast over that box (:func:`_corner_dc`)."""
    return _corner_dc(_mx(_mn(ra0, ra1) - geo_a[5], 0.0), _mx(_luminance_top(ra0, ra1, geo_a), 0.0),
                      _mx(_mn(rb0, rb1) - geo_b[5], 0.0), _mx(_luminance_top(rb0, rb1, geo_b), 0.0), cj, fsign)


@numba.njit(cache=True, inline="always")
def _corner_dc(alo, ahi, blo, bhi, cj, fsign):
    """Bound of ``delta_c = |c' - fsign c0|`` over the luminance box ``[alo, ahi] x [blo, bhi]``: the new contrast
    ``|la - lb| / (la + lb)`` (a function of ``la / lb``) is largest at one of the box's two extreme corners and
    smallest there too, or 0 where the box meets ``la = lb``."""
    g1 = _ab(ahi - blo) / _mx(ahi + blo, 1e-300)
    g2 = _ab(alo - bhi) / _mx(alo + bhi, 1e-300)
    cmax = _mx(g1, g2)
    cmin = 0.0 if (alo <= bhi and blo <= ahi) else _mn(g1, g2)
    return _mx(cmax - fsign * cj, cj - cmin)


@numba.njit(cache=True)
def _ratio_at(probability, beta):
    """``delta_c / T`` at which Eq. (11) gives ``probability``."""
    return (-np.log1p(-probability)) ** (1.0 / beta)


@numba.njit(cache=True)
def _probability(x, beta):
    return 1.0 - np.exp(-(x**beta))


@numba.njit(cache=True)
def _alloc(mmax, nl, nk):
    """One query's scratch (sized for ``mmax`` pairs, ``nl`` lights, ``nk`` directions), as a tuple:

    quad (m, 4, 3) pair corners; role (m,); sign0 (m,) initial convexity sign; sens0 (m,) initial
    sensitivity; fixed_px (m, 3) pixels and depth of the opposite vertex that stays;
    c0 (m, L) initial contrast, -1 where the pair does not count under the light;
    inv_floor (m, L) ``1 / max(1/sens0, gain sens0^(s-1))`` (``delta_c * inv_floor >= delta_c / T``; 0 where it
    does not count); inv_gain (m, L) ``1 / gain`` with ``gain = k1 (k2 c0)^s`` (0 where it does not count);
    gain (m, L); t0 (m, L) Eq. (8) at the initial contrast and frequency, computed on first use (-1 = not yet);
    state buffers (3, K, m, ...): na, nb unit normal and cross-product length of faces A and B; vols the
    signed volume of :func:`_displaced_pair` (negative: flipped);
    pm pixels and depth of the moving vertex; ra, rb raw luminances ``l . n``; cs new contrast;
    work arrays (L,): ub, dc, xb, dcb.

    Buffer 0 holds the state at ``d = 0`` (:func:`_prepare`) and a search never writes it: its steps
    alternate between buffers 1 and 2 (:func:`_next_buffer`), so that one preparation serves every
    search of the same vertex (``jnd.simplification.edge_jnd`` searches several edges of a vertex), as
    does ``t0``, filled on first use.
    """
    return (np.empty((mmax, 4, 3)), np.empty(mmax, dtype=np.int64), np.empty(mmax), np.empty(mmax),
            np.zeros((mmax, 3)), np.empty((mmax, nl)), np.empty((mmax, nl)), np.empty((mmax, nl)),
            np.empty((mmax, nl)), np.empty((mmax, nl)),
            np.zeros((3, nk, mmax, 4)), np.zeros((3, nk, mmax, 4)), np.zeros((3, nk, mmax)),
            np.zeros((3, nk, mmax, 3)), np.zeros((3, nk, mmax, nl)), np.zeros((3, nk, mmax, nl)),
            np.zeros((3, nk, mmax, nl)),
            np.empty(nl), np.empty(nl), np.empty(nl), np.empty(nl))


@numba.njit(cache=True, inline="always")
def _next_buffer(cur):
    """The state buffer a step from buffer ``cur`` writes: 1 from 0 or 2, 2 from 1 (buffer 0 stays the state at 0)."""
    return 2 if cur == 1 else 1


@numba.njit(cache=True)
def _prepare(v, nk, pairs_of_v, roles_of_v, positions, pairs, na0, nb0, sens0_all, lights, model, view, cam, qs):
    """Fill one query's scratch ``qs`` (see :func:`_alloc`) and state buffer 0 with the state at ``d = 0``
    for each of the ``nk`` directions.  Returns the number of (pair, light) elements that count.

    lights : (3, L) float64, unit directions towards the lights (one row per coordinate).
    """
    (quad, role, sign0, sens0, fixed_px, c0, inv_floor, inv_gain, gain, t0,
     na, nb, vols, pm, ra, rb, cs, w_ub, w_dc, w_xb, w_dcb) = qs
    k1, k2, s = model[3], model[4], model[5]
    focal_px, width_px, height_px = cam[0], cam[1], cam[2]
    m = pairs_of_v.shape[0]
    nl = lights.shape[1]
    vu, vv, vd = _project(positions[v, 0], positions[v, 1], positions[v, 2], view, focal_px, width_px, height_px)
    n_count = 0
    for j in range(m):
        p = pairs_of_v[j]
        r = roles_of_v[j]
        role[j] = r
        for c in range(4):
            for x in range(3):
                quad[j, c, x] = positions[pairs[p, c], x]
        sign0[j] = (na0[p, 0] * (quad[j, 3, 0] - quad[j, 0, 0]) + na0[p, 1] * (quad[j, 3, 1] - quad[j, 0, 1])
                    + na0[p, 2] * (quad[j, 3, 2] - quad[j, 0, 2]))
        sens = sens0_all[p]
        sens0[j] = sens
        if r >= 2:
            o = 5 - r  # the opposite vertex that does not move: b (3) when a moves, a (2) when b moves
            fu, fv, fd = _project(quad[j, o, 0], quad[j, o, 1], quad[j, o, 2], view, focal_px, width_px, height_px)
            fixed_px[j, 0] = fu
            fixed_px[j, 1] = fv
            fixed_px[j, 2] = fd
        _, _, _, lena = _cross_unit(quad[j, 1, 0] - quad[j, 0, 0], quad[j, 1, 1] - quad[j, 0, 1],
                                    quad[j, 1, 2] - quad[j, 0, 2], quad[j, 2, 0] - quad[j, 0, 0],
                                    quad[j, 2, 1] - quad[j, 0, 1], quad[j, 2, 2] - quad[j, 0, 2])
        _, _, _, lenb = _cross_unit(quad[j, 0, 0] - quad[j, 1, 0], quad[j, 0, 1] - quad[j, 1, 1],
                                    quad[j, 0, 2] - quad[j, 1, 2], quad[j, 3, 0] - quad[j, 1, 0],
                                    quad[j, 3, 1] - quad[j, 1, 1], quad[j, 3, 2] - quad[j, 1, 2])
        for k in range(nk):
            for x in range(3):
                na[0, k, j, x] = na0[p, x]
                nb[0, k, j, x] = nb0[p, x]
            na[0, k, j, 3] = lena
            nb[0, k, j, 3] = lenb
            vols[0, k, j] = sign0[j] * sign0[j] * lena  # the state at d = 0 is not flipped
            pm[0, k, j, 0] = vu
            pm[0, k, j, 1] = vv
            pm[0, k, j, 2] = vd
        e0 = 1.0 if s == 1.0 else sens ** (s - 1.0)
        sens_inv = 1.0 / sens if sens != 0.0 else np.inf
        counts = sens >= 0.0  # a negative sensitivity marks a pair that does not count (behind the camera)
        # Short loops over the lights, each writing one to three arrays, so that they vectorise (one loop
        # writing all eight did not): buste.off at 256 lights, one thread, 2.04-2.13 -> 1.94-2.01 s.
        nax, nay, naz = na0[p, 0], na0[p, 1], na0[p, 2]
        nbx, nby, nbz = nb0[p, 0], nb0[p, 1], nb0[p, 2]
        for l in range(nl):
            ra[0, 0, j, l] = lights[0, l] * nax + lights[1, l] * nay + lights[2, l] * naz
            rb[0, 0, j, l] = lights[0, l] * nbx + lights[1, l] * nby + lights[2, l] * nbz
        for l in range(nl):
            # Not lit on both faces: the pair does not count under this light (module docstring).
            la = ra[0, 0, j, l]
            lb = rb[0, 0, j, l]
            lit = counts & (la > 0.0) & (lb > 0.0)
            c = _ab(la - lb) / _mx(la + lb, 1e-300)
            c0[j, l] = c if lit else -1.0
            cs[0, 0, j, l] = c if lit else 0.0
        for l in range(nl):
            c = c0[j, l]
            lit = c >= 0.0
            g = k1 * k2 * c if s == 1.0 else k1 * (k2 * _mx(c, 0.0)) ** s
            gain[j, l] = g if lit else 0.0
            inv_floor[j, l] = 1.0 / _mx(sens_inv, g * e0) if lit else 0.0
            inv_gain[j, l] = (1.0 / g if g > 0.0 else np.inf) if lit else 0.0
        for l in range(nl):
            t0[j, l] = -1.0
        for l in range(nl):
            n_count += 1 if c0[j, l] >= 0.0 else 0
        for k in range(1, nk):
            for l in range(nl):
                ra[0, k, j, l] = ra[0, 0, j, l]
                rb[0, k, j, l] = rb[0, 0, j, l]
                cs[0, k, j, l] = cs[0, 0, j, l]
    return n_count


@numba.njit(cache=True, inline="always")
def _mx(a, b):
    return a if a > b else b


@numba.njit(cache=True, inline="always")
def _mn(a, b):
    return a if a < b else b


@numba.njit(cache=True, inline="always")
def _ab(a):
    return a if a >= 0.0 else -a


@numba.njit(cache=True, inline="always")
def _ratio_bounds(w_dcb, w_xb, inv_floor, inv_gain, j, nl, fixed_sens, sens_b, eb_inv, x_ref, bmax):
    """The cheap bound of each light's ratio over a step, ``w_xb``, from its contrast-change bound ``w_dcb``
    (``delta_c`` times a bound of ``1 / T``: :func:`_alloc`'s ``inv_floor`` for a pair whose frequency stays,
    else ``min(sens_b, inv_gain * eb_inv)``); returns how many are left to refine (at least ``x_ref`` and not
    below ``bmax``)."""
    n_ref = 0
    for l in range(nl):
        xb = w_dcb[l] * (inv_floor[j, l] if fixed_sens else _mn(sens_b, inv_gain[j, l] * eb_inv))
        w_xb[l] = xb
        n_ref += 1 if (xb >= x_ref and xb * (1.0 + 1e-12) >= bmax) else 0
    return n_ref


@numba.njit(cache=True, inline="always")
def _path_bound(ra0, rb0, ra1, rb1, lena0, lena, lenb0, lenb, c_s, c_e, cj, fsign_b, ka1, ka2, kb1, kb2, step, h8):
    """Contrast-change bound over a step for a pair whose two faces move: the contrast along the straight
    path between the end luminances (``la/lb`` is a Moebius function of ``d`` on it, so the contrast is
    monotone but where it crosses 0), widened by each luminance's interpolation error times the
    contrast's gradient (:func:`_curvature_terms`); ``inf`` where a luminance may reach 0."""
    pa0 = ra0 * lena0
    pa1 = ra1 * lena
    pb0 = rb0 * lenb0
    pb1 = rb1 * lenb
    eps_a = h8 * (abs(pa1 - pa0) / step * ka1 + max(abs(pa0), abs(pa1)) * ka2) + SLACK_EPS
    eps_b = h8 * (abs(pb1 - pb0) / step * kb1 + max(abs(pb0), abs(pb1)) * kb2) + SLACK_EPS
    s_lo = min(ra0 + rb0, ra1 + rb1) - eps_a - eps_b
    if not (min(ra0, ra1) - eps_a > 0.0 and min(rb0, rb1) - eps_b > 0.0 and s_lo > 0.0):
        return np.inf
    grad = 2.0 * ((max(rb0, rb1) + eps_b) * eps_a + (max(ra0, ra1) + eps_a) * eps_b) / (s_lo * s_lo)
    cmax = max(c_s, c_e) + grad
    cmin = min(c_s, c_e) - grad if (ra0 - rb0) * (ra1 - rb1) > 0.0 else 0.0
    return max(cmax - fsign_b * cj, cj - cmin)


@numba.njit(cache=True)
def _evaluate(mode, cur, d0, d1, vpos, dirs, m, qs, lights, view, cam, model, csf_max, x_cert):
    """One query at ``d1``, every direction: ``(best, fail, bmax, arg)``.

    ``best`` is the largest ratio ``delta_c / T`` (exact) over (direction, pair, light), and ``arg`` the
    element that has it, ``(k m + j) L + l`` for direction ``k``, pair ``j``, light ``l`` (-1 while ``best`` is
    0).  In ``_REACHES`` mode the evaluation stops after the first pair where ``best`` reaches ``x_cert``
    (then the level asked about, not the certification margin): ``best >= x_cert`` is then the same answer
    as in ``_VALUE`` mode, and ``best`` is exact only below ``x_cert``.  (Where a displacement is visible one
    pair shows it, and the rest are not needed: a simplification's test, the search's look at the bound.)
    In ``_BOUND`` mode also: ``bmax`` an upper bound of the ratio over ``[d0, d1]`` from the state at ``d0``
    (buffer ``cur``), ``fail`` whether it reaches ``x_cert`` (then ``bmax`` is only an estimate of the
    bound's size), and the state at ``d1`` into buffer :func:`_next_buffer` ``(cur)`` (never buffer 0, the
    state at ``d = 0``).

    The bound of the new contrast: first a cheap luminance box (each face's luminance within its end
    values widened by the arc slack; one vectorised loop over the lights).  For the elements it does not
    prove, the tightest of: the box of each face's exact luminance range (:func:`_box_dc`; exact when one
    face moves); for a pair whose convexity flips inside the step, that box on each side of the flip with
    its own sign; and for pairs whose two faces move, the contrast along the straight path between the end
    luminances (monotone in ``d`` but where it crosses 0: ``la/lb`` is a Moebius function of ``d`` there)
    widened by the interpolation error of each luminance (second order in the step) times the contrast's
    gradient.

    Eq. (8)'s masking term costs two powers; it is evaluated only for the elements whose cheap upper
    bound (``delta_c * inv_floor``, Eq. 7 at least ``max(1, k1 (k2 c~)^s)``) could beat the largest
    ratio found so far (or reach ``x_cert``).  The light loops are branch-free, index the scratch
    arrays directly and call nothing, so that they vectorise (a call with array arguments costs
    reference counting per array, more than a loop over 64 lights).
    """
    (quad, role, sign0, sens0, fixed_px, c0, inv_floor, inv_gain, gain, t0,
     na, nb, vols, pm, ra, rb, cs, w_ub, w_dc, w_xb, w_dcb) = qs
    a_, f0_, p_, k1, k2, s, b, beta = model
    focal_px, width_px, height_px, px_per_degree = cam[0], cam[1], cam[2], cam[3]
    nl = lights.shape[1]
    nxt = _next_buffer(cur)
    want_bound = mode == _BOUND
    step = d1 - d0
    h8 = step * step / 8.0
    best = 0.0
    arg = -1
    fail = False
    bmax = 0.0
    x_ref = REFINE_FRACTION * x_cert
    rows = _view_rows(view)
    cam4 = (focal_px, width_px, height_px, px_per_degree)
    for k in range(dirs.shape[0]):
        nx = vpos[0] + d1 * dirs[k, 0]
        ny = vpos[1] + d1 * dirs[k, 1]
        nz = vpos[2] + d1 * dirs[k, 2]
        for j in range(m):
            r = role[j]
            # the pair's corners as numbers, not an array (no allocation); face A = (e0, e1, a), face B = (e1, e0, b)
            corners = ((quad[j, 0, 0], quad[j, 0, 1], quad[j, 0, 2]), (quad[j, 1, 0], quad[j, 1, 1], quad[j, 1, 2]),
                       (quad[j, 2, 0], quad[j, 2, 1], quad[j, 2, 2]), (quad[j, 3, 0], quad[j, 3, 1], quad[j, 3, 2]))
            ax, ay, az, lena, bx, by, bz, lenb, vol, sens, moved = _displaced_pair(
                r, nx, ny, nz, corners, sign0[j], sens0[j], rows, cam4, a_, f0_, p_)
            flip = vol < 0.0
            if not (lena > 0.0 and lenb > 0.0):
                # A face collapsed to a segment at this d: no normal, no contrast (and nothing proved).
                if want_bound:
                    fail = True
                    bmax = np.inf
                continue
            fsign = -1.0 if flip else 1.0  # delta_c = |c' - fsign c0|: c' + c0 after a flip (both >= 0)
            # the threshold uses the more sensitive of the initial and new frequencies (_displaced_pair)
            e1_inv = 1.0 if (s == 1.0 or not moved) else sens ** (1.0 - s)
            # -------------------------------------------------------------- the value at d1 (every mode)
            # n_up: the lights whose cheap bound could beat ``best`` (counted in the vectorised loop, so
            # that the scalar loop below runs only for a pair that has one; ``best`` only grows in it)
            n_up = 0
            if want_bound:
                for l in range(nl):
                    ra1 = lights[0, l] * ax + lights[1, l] * ay + lights[2, l] * az
                    rb1 = lights[0, l] * bx + lights[1, l] * by + lights[2, l] * bz
                    la = _mx(ra1, 0.0)
                    lb = _mx(rb1, 0.0)
                    cn = _ab(la - lb) / _mx(la + lb, 1e-300)
                    ra[nxt, k, j, l] = ra1
                    rb[nxt, k, j, l] = rb1
                    cs[nxt, k, j, l] = cn
                    dc = _ab(cn - fsign * c0[j, l])
                    w_dc[l] = dc
                    ub = dc * (_mn(sens, inv_gain[j, l] * e1_inv) if moved else inv_floor[j, l])
                    w_ub[l] = ub
                    n_up += 1 if ub * (1.0 + 1e-12) > best else 0
            else:
                for l in range(nl):
                    la = _mx(lights[0, l] * ax + lights[1, l] * ay + lights[2, l] * az, 0.0)
                    lb = _mx(lights[0, l] * bx + lights[1, l] * by + lights[2, l] * bz, 0.0)
                    dc = _ab(_ab(la - lb) / _mx(la + lb, 1e-300) - fsign * c0[j, l])
                    w_dc[l] = dc
                    ub = dc * (_mn(sens, inv_gain[j, l] * e1_inv) if moved else inv_floor[j, l])
                    w_ub[l] = ub
                    n_up += 1 if ub * (1.0 + 1e-12) > best else 0
            for l in range(nl if n_up > 0 else 0):
                if w_ub[l] * (1.0 + 1e-12) > best and c0[j, l] >= 0.0:  # the cheap bound could beat best
                    cj = c0[j, l]
                    if moved:
                        t = _masking(cj * sens, k1, k2, s, b) / sens
                    else:
                        t = t0[j, l]
                        if t < 0.0:
                            t = _masking(cj * sens, k1, k2, s, b) / sens
                            t0[j, l] = t
                    x = w_dc[l] / t
                    if x > best:
                        best = x
                        arg = (k * m + j) * nl + l
            if not want_bound:
                if mode == _REACHES and best >= x_cert:
                    return best, fail, bmax, arg
                continue
            # -------------------------------------------------------------- the bound over [d0, d1]
            na[nxt, k, j, 0] = ax
            na[nxt, k, j, 1] = ay
            na[nxt, k, j, 2] = az
            na[nxt, k, j, 3] = lena
            nb[nxt, k, j, 0] = bx
            nb[nxt, k, j, 1] = by
            nb[nxt, k, j, 2] = bz
            nb[nxt, k, j, 3] = lenb
            vols[nxt, k, j] = vol
            vol0 = vols[cur, k, j]
            fsign_b = -1.0 if (vol < 0.0 or vol0 < 0.0) else 1.0
            # luminance slack of each face (rounding only for a face that does not move)
            slack_a = SLACK_EPS
            slack_b = SLACK_EPS
            if r != 3:  # face A moves
                slack_a = _arc_slack(na[cur, k, j, 0], na[cur, k, j, 1], na[cur, k, j, 2], ax, ay, az)
            if r != 2:  # face B moves
                slack_b = _arc_slack(nb[cur, k, j, 0], nb[cur, k, j, 1], nb[cur, k, j, 2], bx, by, bz)
            # sensitivity bound over the step (pairs whose opposite vertex moves)
            sens_b = sens
            eb_inv = 1.0
            if r >= 2:
                pu, pv, pd = _project(nx, ny, nz, view, focal_px, width_px, height_px)
                pm[nxt, k, j, 0] = pu
                pm[nxt, k, j, 1] = pv
                pm[nxt, k, j, 2] = pd
                fu = fixed_px[j, 0]
                fv = fixed_px[j, 1]
                qu = pm[cur, k, j, 0]
                qv = pm[cur, k, j, 1]
                cb = csf_max
                if fixed_px[j, 2] > 0.0 and pm[cur, k, j, 2] > 0.0 and pd > 0.0:
                    dmin = _segment_distance(fu, fv, qu, qv, pu, pv)
                    dmax = max(np.sqrt((qu - fu) ** 2 + (qv - fv) ** 2), np.sqrt((pu - fu) ** 2 + (pv - fv) ** 2))
                    f_lo = px_per_degree / max(dmax * (1.0 + 1e-9), 2.0)
                    f_hi = px_per_degree / max(dmin * (1.0 - 1e-9), 2.0)
                    cb = min(csf_max, (1.0 - a_ + f_hi / f0_) * np.exp(-(f_lo**p_)))
                sens_b = max(sens0[j], sens, cb)
                if s != 1.0:
                    eb_inv = (sens0[j] if s > 1.0 else sens_b) ** (1.0 - s)
            fixed_sens = r < 2
            for l in range(nl):
                # the luminance box, each face's range widened by its arc slack (the exact range, _box_dc, is for
                # the elements this does not prove: computed below, as it does not vectorise)
                ra0 = ra[cur, k, j, l]
                rb0 = rb[cur, k, j, l]
                ra1 = ra[nxt, k, j, l]
                rb1 = rb[nxt, k, j, l]
                w_dcb[l] = _corner_dc(_mx(_mn(ra0, ra1) - slack_a, 0.0), _mx(_mx(ra0, ra1) + slack_a, 0.0),
                                      _mx(_mn(rb0, rb1) - slack_b, 0.0), _mx(_mx(rb0, rb1) + slack_b, 0.0), c0[j, l],
                                      fsign_b)
            n_ref = _ratio_bounds(w_dcb, w_xb, inv_floor, inv_gain, j, nl, fixed_sens, sens_b, eb_inv, x_ref, bmax)
            # (only where the box leaves an element to refine: elsewhere it proves the step already)
            split = n_ref > 0 and (vol < 0.0) != (vol0 < 0.0) and step > 0.0
            if split:
                # The convexity flips inside the step, where the signed volume (affine in d) is 0: the whole step's box
                # takes delta_c = c' + c0 with the larger c' of either side; bounded on each side of the flip with its
                # own sign instead (the faces there nearly coplanar, c' near 0), the bound is as tight as without a flip.
                d_flip = min(max(d0 + step * (vol0 / (vol0 - vol)), d0), d1)
                sax, say, saz, slena, sbx, sby, sbz, slenb, _, _, _ = _displaced_pair(
                    r, vpos[0] + d_flip * dirs[k, 0], vpos[1] + d_flip * dirs[k, 1], vpos[2] + d_flip * dirs[k, 2],
                    corners, sign0[j], sens0[j], rows, cam4, a_, f0_, p_)
                split = slena > 0.0 and slenb > 0.0
                if split:
                    geo_a0 = _arc_geometry(r != 3, na[cur, k, j, 0], na[cur, k, j, 1], na[cur, k, j, 2], sax, say, saz)
                    geo_b0 = _arc_geometry(r != 2, nb[cur, k, j, 0], nb[cur, k, j, 1], nb[cur, k, j, 2], sbx, sby, sbz)
                    geo_a1 = _arc_geometry(r != 3, sax, say, saz, ax, ay, az)
                    geo_b1 = _arc_geometry(r != 2, sbx, sby, sbz, bx, by, bz)
                    fsign0 = -1.0 if vol0 < 0.0 else 1.0
                    fsign1 = -1.0 if vol < 0.0 else 1.0
                    for l in range(nl):
                        cj = c0[j, l]
                        ras = lights[0, l] * sax + lights[1, l] * say + lights[2, l] * saz
                        rbs = lights[0, l] * sbx + lights[1, l] * sby + lights[2, l] * sbz
                        dcb = _mn(w_dcb[l], _mx(_box_dc(ra[cur, k, j, l], rb[cur, k, j, l], ras, rbs, geo_a0, geo_b0, cj,
                                                        fsign0),
                                                _box_dc(ras, rbs, ra[nxt, k, j, l], rb[nxt, k, j, l], geo_a1, geo_b1, cj,
                                                        fsign1)))
                        w_dcb[l] = dcb
                    n_ref = _ratio_bounds(w_dcb, w_xb, inv_floor, inv_gain, j, nl, fixed_sens, sens_b, eb_inv, x_ref,
                                          bmax)
            if n_ref == 0:
                # nothing to refine (``bmax`` only grows in the loop below): the largest box bound
                for l in range(nl):
                    bmax = _mx(w_xb[l], bmax)  # as below: a NaN bound is passed over
                continue
            # the elements the cheap box bound does not prove: refine (exact luminance ranges, path bound, exact Eq. 8);
            # each face's unit normal runs along a great-circle arc over the step (_arc_geometry)
            geo_a = _arc_geometry(r != 3, na[cur, k, j, 0], na[cur, k, j, 1], na[cur, k, j, 2], ax, ay, az)
            geo_b = _arc_geometry(r != 2, nb[cur, k, j, 0], nb[cur, k, j, 1], nb[cur, k, j, 2], bx, by, bz)
            curv = False
            ka1 = -1.0
            ka2 = 0.0
            kb1 = -1.0
            kb2 = 0.0
            for l in range(nl):
                xb = w_xb[l]
                # Refined only where it can matter: a bound the step control can use (REFINE_FRACTION), and
                # above the largest so far (the refined bound is below the cheap one, up to rounding, so it
                # would change neither bmax nor fail; bmax >= x_cert only when fail is already set).
                if xb >= x_ref and xb * (1.0 + 1e-12) >= bmax and c0[j, l] >= 0.0:
                    cj = c0[j, l]
                    dcb = w_dcb[l]
                    if not split:  # (a split step's bound has the exact ranges already)
                        dcb = _mn(dcb, _box_dc(ra[cur, k, j, l], rb[cur, k, j, l], ra[nxt, k, j, l], rb[nxt, k, j, l],
                                               geo_a, geo_b, cj, fsign_b))
                    if r < 2 and step > 0.0:
                        if not curv:
                            curv = True
                            ka1, ka2 = _curvature_terms(na[cur, k, j, 0], na[cur, k, j, 1], na[cur, k, j, 2],
                                                        na[cur, k, j, 3], ax, ay, az, lena, step)
                            kb1, kb2 = _curvature_terms(nb[cur, k, j, 0], nb[cur, k, j, 1], nb[cur, k, j, 2],
                                                        nb[cur, k, j, 3], bx, by, bz, lenb, step)
                        if ka1 >= 0.0 and kb1 >= 0.0:
                            dcb = min(dcb, _path_bound(ra[cur, k, j, l], rb[cur, k, j, l], ra[nxt, k, j, l],
                                                       rb[nxt, k, j, l], na[cur, k, j, 3], lena, nb[cur, k, j, 3],
                                                       lenb, cs[cur, k, j, l], cs[nxt, k, j, l], cj, fsign_b, ka1,
                                                       ka2, kb1, kb2, step, h8))
                    if r < 2:
                        t = t0[j, l]
                        if t < 0.0:
                            t = _masking(cj * sens, k1, k2, s, b) / sens
                            t0[j, l] = t
                        xb = dcb / t
                    else:
                        # Eq. (8) at the largest sensitivity (for s != 1 each term at its own extreme)
                        t_lb = (1.0 + (gain[j, l] / eb_inv * sens_b) ** b) ** (1.0 / b) / sens_b
                        xb = dcb / t_lb
                    if xb >= x_cert:
                        fail = True
                if xb > bmax:
                    bmax = xb
    return best, fail, bmax, arg


@numba.njit(cache=True)
def _element_record(arg, vpos, dirs, m, qs, lights, view, cam, model):
    """Element ``arg = (k m + j) L + l`` (direction ``k``, pair ``j``, light ``l``; what :func:`_evaluate` returns as
    its largest) as a tuple of numbers: what its ratio at any displacement needs (:func:`_element_ratio_at`), gathered
    once.  Compiled code counts references to the arrays a call is passed or unpacks, every call; evaluated from the
    record, the element solve touches none (measured, search of 3,000 horse.ply vertices with 64 lights: reference
    counting 11.2 M -> 6.4 M instructions, the whole search 681.6 M -> 654.2 M; perf of the 775,730-vertex profile
    before: reference counting 7 % of its samples)."""
    quad, role, sign0, sens0, c0, t0 = qs[0], qs[1], qs[2], qs[3], qs[5], qs[9]
    nl = lights.shape[1]
    l = arg % nl
    j = (arg // nl) % m
    k = arg // nl // m
    corners = ((quad[j, 0, 0], quad[j, 0, 1], quad[j, 0, 2]), (quad[j, 1, 0], quad[j, 1, 1], quad[j, 1, 2]),
               (quad[j, 2, 0], quad[j, 2, 1], quad[j, 2, 2]), (quad[j, 3, 0], quad[j, 3, 1], quad[j, 3, 2]))
    return (role[j], (vpos[0], vpos[1], vpos[2]), (dirs[k, 0], dirs[k, 1], dirs[k, 2]), corners,
            (sign0[j], sens0[j], c0[j, l], t0[j, l]), (lights[0, l], lights[1, l], lights[2, l]), _view_rows(view),
            (cam[0], cam[1], cam[2], cam[3]), (model[0], model[1], model[2], model[3], model[4], model[5], model[6]))


@numba.njit(cache=True)
def _element_ratio_at(d, record):
    """``delta_c / T`` of one element (its :func:`_element_record`) at displacement ``d``, with :func:`_evaluate`'s
    arithmetic for it (the same number); -1 where a face of the pair collapses."""
    r, (vx, vy, vz), (dx, dy, dz), corners, (sign0, sens0, cj, t0), (lx, ly, lz), rows, cam, model = record
    a_, f0_, p_, k1, k2, s, b = model
    nx = vx + d * dx
    ny = vy + d * dy
    nz = vz + d * dz
    ax, ay, az, lena, bx, by, bz, lenb, vol, sens, moved = _displaced_pair(r, nx, ny, nz, corners, sign0, sens0, rows,
                                                                          cam, a_, f0_, p_)
    if not (lena > 0.0 and lenb > 0.0):
        return -1.0
    fsign = -1.0 if vol < 0.0 else 1.0
    la = _mx(lx * ax + ly * ay + lz * az, 0.0)
    lb = _mx(lx * bx + ly * by + lz * bz, 0.0)
    dc = _ab(_ab(la - lb) / _mx(la + lb, 1e-300) - fsign * cj)
    if moved or t0 < 0.0:
        return dc / (_masking(cj * sens, k1, k2, s, b) / sens)
    return dc / t0


@numba.njit(cache=True)
def _element_ratio(d, arg, vpos, dirs, m, qs, lights, view, cam, model):
    """``delta_c / T`` of element ``arg`` (:func:`_element_record`) at displacement ``d``."""
    return _element_ratio_at(d, _element_record(arg, vpos, dirs, m, qs, lights, view, cam, model))


@numba.njit(cache=True)
def _element_solve(t1, x1, x_aim, record):
    """The displacement at which an element (its :func:`_element_record`), whose ratio is ``x1`` at ``t1``, reaches
    ``x_aim``: :data:`ELEMENT_STEPS` secant steps on its own ratio (:func:`_element_ratio_at`) from the origin (where
    it is 0) and ``t1``, each on the quadratic through the origin and the two latest points
    (:func:`_quadratic_solve`); -1 where they fail.  A fixed number of steps, not a tolerance, so that the result
    moves smoothly with its inputs (a stopping rule would turn their rounding into a step's worth of difference)."""
    t_a = 0.0
    x_a = 0.0
    t_b = t1
    x_b = x1
    t_new = -1.0
    for _ in range(ELEMENT_STEPS):
        if t_a > 0.0:
            t_new = (_quadratic_solve(t_a, x_a, t_b, x_b, x_aim) if t_a < t_b else
                     _quadratic_solve(t_b, x_b, t_a, x_a, x_aim))
            if not t_new > 0.0 and x_b != x_a:
                t_new = t_b + (x_aim - x_b) * (t_b - t_a) / (x_b - x_a)  # the secant itself
        else:
            t_new = t_b * x_aim / x_b
        if not (t_new > 0.0 and t_new < np.inf):
            return -1.0
        x_new = _element_ratio_at(t_new, record)
        if x_new < 0.0:
            return -1.0
        if x_new == x_aim:
            return t_new
        if t_a <= 0.0 or abs(t_new - t_b) <= abs(t_new - t_a):
            t_a, x_a = t_b, x_b
        t_b, x_b = t_new, x_new
    return t_new


@numba.njit(cache=True)
def _independent_lights(normal, t1, t2, alpha_bar, polar_fraction, cos_az, sin_az, out):
    """(3, L) lights of one vertex: polar angle ``alpha_bar * polar_fraction`` from ``normal``, azimuth from ``t1``."""
    nl = polar_fraction.shape[0]
    last = -1.0
    st = 0.0
    ct = 1.0
    for l in range(nl):
        if polar_fraction[l] != last:  # the ring's lights share one polar angle
            last = polar_fraction[l]
            th = alpha_bar * last
            st = np.sin(th)
            ct = np.cos(th)
        ca = cos_az[l]
        sa = sin_az[l]
        for c in range(3):
            out[c, l] = ct * normal[c] + st * (ca * t1[c] + sa * t2[c])


@numba.njit(cache=True)
def _quadratic_solve(t_lo, x_lo, t_hi, x_hi, x_aim):
    """The ``t > 0`` where ``a t + b t^2 = x_aim``, the model through the origin, ``(t_lo, x_lo)`` and
    ``(t_hi, x_hi)`` (the ratio vanishes at ``d = 0``; to second order a smooth function of ``d``);
    -1 where there is none (the points not both positive and increasing in ``t``, a concave model
    that stays below the aim)."""
    if not (0.0 < t_lo < t_hi and x_lo > 0.0 and x_hi > 0.0):
        return -1.0
    b = (x_hi / t_hi - x_lo / t_lo) / (t_hi - t_lo)
    a = x_lo / t_lo - b * t_lo
    disc = a * a + 4.0 * b * x_aim
    if not disc >= 0.0:
        return -1.0
    r = np.sqrt(disc)
    if a > 0.0:
        return 2.0 * x_aim / (a + r)  # the root of smallest magnitude, without cancellation
    if b > 0.0:
        return (r - a) / (2.0 * b)
    return -1.0


@numba.njit(cache=True)
def _interpolate(t_lo, x_lo, t_hi, x_hi, x_aim):
    """Displacement in (t_lo, t_hi) where the ratio is ``x_aim``: on the quadratic through the origin and
    the two points (:func:`_quadratic_solve`), else interpolating log x linearly in log t (a power law)."""
    t = _quadratic_solve(t_lo, x_lo, t_hi, x_hi, x_aim)
    if t_lo < t < t_hi:
        return t
    if t_lo > 0.0 and x_lo > 0.0 and x_hi > x_lo:
        w = (np.log(x_aim) - np.log(x_lo)) / (np.log(x_hi) - np.log(x_lo))
        t = np.exp(np.log(t_lo) + w * (np.log(t_hi) - np.log(t_lo)))
    elif x_hi > 0.0:
        t = t_lo + (t_hi - t_lo) * min(x_aim / x_hi, 1.0)  # linear through the lower end
    else:
        t = -1.0
    if not (t_lo < t < t_hi):
        t = np.sqrt(t_lo * t_hi) if (t_lo > 0.0 and t_hi > 4.0 * t_lo) else t_lo + (t_hi - t_lo) / 2.0
    return t


@numba.njit(cache=True)
def _first_step(qs, m, upper, dirs, tangent):
    """The sweep's first displacement (see :data:`FIRST_STEP_OF_THRESHOLD`), from the query's state at
    ``d = 0`` (:func:`_prepare`): its incident edges are its pairs' shared edges through the vertex,
    its pairs' initial sensitivities give ``S``, and their faces' summed unit normals give the normal
    that the directions ``dirs`` (K, 3) are measured from (the smallest step over the directions)."""
    quad, role, sens0, na, nb = qs[0], qs[1], qs[3], qs[10], qs[11]
    e_sum = 0.0
    e_n = 0
    s_max = 0.0
    nx = 0.0
    ny = 0.0
    nz = 0.0
    for j in range(m):
        s_max = max(s_max, sens0[j])  # negative: a pair that does not count (behind the camera)
        if role[j] < 2:
            e_sum += np.sqrt((quad[j, 1, 0] - quad[j, 0, 0]) ** 2 + (quad[j, 1, 1] - quad[j, 0, 1]) ** 2
                             + (quad[j, 1, 2] - quad[j, 0, 2]) ** 2)
            e_n += 1
            nx += na[0, 0, j, 0] + nb[0, 0, j, 0]
            ny += na[0, 0, j, 1] + nb[0, 0, j, 1]
            nz += na[0, 0, j, 2] + nb[0, 0, j, 2]
    if not (e_n > 0 and e_sum > 0.0 and s_max > 0.0):
        return FIRST_STEP_OF_UPPER * upper
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    tau = 1.0
    if nn > 0.0:
        for k in range(dirs.shape[0]):  # the smallest over the directions
            c = (dirs[k, 0] * nx + dirs[k, 1] * ny + dirs[k, 2] * nz) / nn
            tau = min(tau, np.sqrt(max(1.0 - c * c, 0.0)))
    return min((FIRST_STEP_OF_THRESHOLD / s_max + tangent * tau) * e_sum / e_n, 0.5 * upper)


@numba.njit(cache=True)
def _first_crossing(vpos, dirs, m, qs, lights, view, cam, model, csf_max, th, precision, upper, max_evals,
                    check_upper, t_first):
    """The proved first crossing of one query; returns ``(d, visibility at d, flags, evaluations)``.

    ``check_upper``: once found, evaluate the visibility at ``upper`` too (one more evaluation, for
    :data:`FLAG_NON_MONOTONE`'s first case; it does not change ``d``).  ``t_first``: the first
    displacement tried (:func:`_first_step` for a vertex's own JND).

    Step control: the first displacement is ``t_first``; each next one aims at the goal ratio ``x_low``, in the
    lower part of the band (the bound is tight enough to prove the whole way there in most steps: each face's
    luminance range over the step is exact, :func:`_box_dc`, and a step across a convexity flip is bounded on
    each side of it).  The displacement
    is where the element that gave the latest evaluation its ratio reaches the goal (:func:`_element_solve`:
    the visibility is that element's until another overtakes it, so the step lands on the goal, where a
    model of the visibility from two or three of its values landed a few per cent off and cost a step
    more).  Where that solve fails, and on a plateau of the ratio (where the step grows 4x, so as not to
    stall below a level the visibility does not reach), the step is predicted from the ratio itself (on the
    quadratic through the origin and two points, :func:`_interpolate`, between the last proved point and
    the nearest point evaluated above it; or extrapolated on that quadratic through the two nearest points
    below the goal, else on a power law, growing by at least 0.1 %).  After a step whose bound failed although
    its visibility was below the threshold, the step is limited by a length ``h`` that doubles after a proved
    step and shrinks after a failed one (by the fraction of the step the bound could have proved were it linear
    in it, within [0.05, 0.9]), so that a region the bound cannot prove in one step is crossed in steps that
    grow again behind it; and where that step's visibility was in the band, its displacement is the next target
    (proved in steps of ``h``: it is the answer once the bound reaches it).  A step whose visibility itself
    reached the threshold sets no ``h``: the element solve lands below it.
    (These constants were tuned on buste.off with 256 lights and horse.ply with 64 lights and one front
    light: 6.67, 6.66 and 3.76 evaluations per vertex before, 5.03, 4.89 and 3.25 after; with the
    sensitivity in the first step, the quadratic and ``h`` unlimited until a failure, 4.93, 4.79 and 3.05,
    and horse.ply subdivided twice 6.05 -> 5.00; with the element solve, the exact luminance ranges, the
    bound split at a convexity flip and the goal at ``x_low``, benchmarks/README.md.  The proof, and so the
    first-crossing property, does not depend on them.)
    """
    beta = model[7]
    x_t = _ratio_at(th, beta)
    x_cert = x_t * (1.0 - CERT_MARGIN)
    x_acc = _ratio_at(th - precision, beta)
    x_low = _ratio_at(th - 0.7 * precision, beta)
    cur = 0  # the state at d = 0 is in buffer 0 (_prepare)
    x_c = 0.0
    t_c = 0.0
    t_prev = -1.0
    x_prev = 0.0
    t_hi = -1.0  # smallest displacement seen with ratio >= x_acc above t_c (-1: none)
    x_hi = 0.0
    t_n = -1.0  # the latest displacement above t_c evaluated without being proved (-1: none)
    x_n = 0.0
    h = np.inf
    stalls = 0
    flags = 0
    n_evals = 0
    t_try = t_first
    found = False
    while n_evals < max_evals:
        t1 = min(t_try, upper)
        x1, fail, bmax, arg1 = _evaluate(_BOUND, cur, t_c, t1, vpos, dirs, m, qs, lights, view, cam, model, csf_max,
                                         x_cert)
        n_evals += 1
        if not fail:  # proved: no displacement in [t_c, t1] is visible
            if x1 < x_c * (1.0 - 1e-9):
                flags |= FLAG_NON_MONOTONE
            stalls = stalls + 1 if t1 - t_c <= STALL_REL * t1 else 0
            if h < np.inf:  # unlimited until a step fails
                h = 2.0 * (t1 - t_c)
            t_prev, x_prev = t_c, x_c
            t_c, x_c = t1, x1
            cur = _next_buffer(cur)
            if x_c >= x_acc:
                found = True
                break
            if t_c >= upper:
                return upper, _probability(x_c, beta), flags | FLAG_AT_BOUND, n_evals
            if stalls >= 2:
                return t_c, _probability(x_c, beta), flags | FLAG_JUMP, n_evals
            if t_hi <= t_c:
                t_hi = -1.0
            if t_n <= t_c:
                t_n = -1.0
        else:
            if x1 >= x_acc and (t_hi < 0.0 or t1 < t_hi):
                t_hi, x_hi = t1, x1
            t_n, x_n = t1, x1
            frac = 0.5
            if bmax > x_c:
                frac = min(max(0.9 * (x_t - x_c) / (bmax - x_c), 0.05), 0.9)
            h = (t1 - t_c) * frac if x1 < x_cert else np.inf
            if h <= max(JUMP_REL * t_c, JUMP_ABS * upper):
                return t_c, _probability(x_c, beta), flags | FLAG_JUMP, n_evals
        goal = x_low
        plateau = False
        if t_n > 0.0 and x_n >= goal:
            t_try = _interpolate(t_c, x_c, t_n, x_n, goal)
        elif t_hi > 0.0:
            if t_n > 0.0 and t_n < t_hi:
                t_try = _interpolate(t_n, x_n, t_hi, x_hi, goal)
            else:
                t_try = _interpolate(t_c, x_c, t_hi, x_hi, goal)
        else:
            # extrapolate with the local power law of the two nearest points below the goal
            ta, xa, tb, xb = t_prev, x_prev, t_c, x_c
            if t_n > 0.0:
                ta, xa, tb, xb = t_c, x_c, t_n, x_n
            if xb > 0.0:
                gamma = 1.0
                if ta > 0.0 and xa > 0.0 and xb > xa:
                    gamma = np.log(xb / xa) / np.log(tb / ta)
                t_try = tb * max((goal / xb) ** (1.0 / min(max(gamma, 0.5), 3.0)), 1.001)
                t_quad = _quadratic_solve(ta, xa, tb, xb, goal)
                if t_quad > 1.001 * tb:  # the quadratic through the origin where it extrapolates
                    t_try = t_quad
                if ta > 0.0 and (xb <= xa or gamma < 0.1):
                    t_try = max(t_try, 4.0 * tb)  # a plateau: do not stall
                    plateau = True
            else:
                t_try = tb * 100.0
        if arg1 >= 0 and x1 > 0.0 and not plateau:
            # rather: where the latest evaluation's largest element reaches the goal
            t_elem = _element_solve(t1, x1, goal, _element_record(arg1, vpos, dirs, m, qs, lights, view, cam, model))
            if t_elem > t_c * (1.0 + 1e-6) and not (t_hi > 0.0 and t_elem >= t_hi):
                t_try = t_elem
        if t_hi > 0.0 and t_try - t_c < 0.02 * (t_hi - t_c):
            # a visible displacement is known but the goal allows only a tiny step (a plateau, or a
            # bound that is loose however short the step where the visibility jumps): close in by halves
            t_try = t_c + 0.5 * (t_hi - t_c)
        if t_hi > 0.0 and x_hi < x_cert:
            t_try = t_hi  # in the band: the answer once proved (in steps of h)
        t_try = min(t_try, t_c + h)
    if not found:
        return t_c, _probability(x_c, beta), flags | FLAG_MAX_EVALS, n_evals
    # found: th - precision <= p(t_c) < th, and nothing below t_c reaches th
    if check_upper and t_c < upper:
        x_up, _, _, _ = _evaluate(_REACHES, cur, t_c, upper, vpos, dirs, m, qs, lights, view, cam, model, csf_max,
                                  x_t)
        n_evals += 1
        if x_up < x_t:
            flags |= FLAG_NON_MONOTONE
    return t_c, _probability(x_c, beta), flags, n_evals


@numba.njit(cache=True)
def _bisection(vpos, dirs, m, qs, lights, view, cam, model, csf_max, th, precision, upper, max_evals):
    """Algorithm 1 verbatim: the bound first, then midpoints until ``|p - th| <= precision``."""
    beta = model[7]
    lo = 0.0
    p_lo = 0.0
    hi = upper
    d = upper
    p = 0.0
    n_evals = 0
    while n_evals < max_evals:
        x, _, _, _ = _evaluate(_VALUE, 0, 0.0, d, vpos, dirs, m, qs, lights, view, cam, model, csf_max, 0.0)
        p = _probability(x, beta)
        n_evals += 1
        if n_evals == 1 and p < th - precision:
            return upper, p, FLAG_AT_BOUND, n_evals
        if abs(p - th) <= precision:
            return d, p, 0, n_evals
        if p > th:
            hi = d
        else:
            lo = d
            p_lo = p
        if hi - lo <= JUMP_REL * hi:
            return lo, p_lo, FLAG_JUMP, n_evals
        d = lo + (hi - lo) / 2.0
    return d, p, FLAG_MAX_EVALS, n_evals


@numba.njit(cache=True)
def _max_pairs(vertices, vertex_ptr, s, e):
    mmax = 1
    for i in range(s, e):
        v = vertices[i]
        mmax = max(mmax, vertex_ptr[v + 1] - vertex_ptr[v])
    return mmax


@numba.njit(cache=True, inline="always")
def _light_setup(fixed_lights, independent, polar_fraction, azimuth):
    """A run's lights: ``(L, cos azimuth, sin azimuth, fixed lights as (3, L))`` (see :func:`search`)."""
    nl = polar_fraction.shape[0] if independent else fixed_lights.shape[0]
    return nl, np.cos(azimuth), np.sin(azimuth), np.ascontiguousarray(fixed_lights.T)


@numba.njit(cache=True, inline="always")
def _block_setup(bi, block, nq, vertices, vertex_ptr, nl, nk):
    """Block ``bi``'s queries ``[s, e)`` and its scratch: ``(s, e, qs, lights)``, one per parallel block."""
    s = bi * block
    e = min(nq, s + block)
    return s, e, _alloc(_max_pairs(vertices, vertex_ptr, s, e), nl, nk), np.empty((3, nl))


@numba.njit(cache=True, inline="always")
def _query_setup(i, v, nk, positions, pairs, na0, nb0, sens0, vertex_ptr, vertex_pair, vertex_role, fixed_t,
                 independent, normals, t1, t2, alpha_bar, polar_fraction, cos_az, sin_az, view, cam, model, lights, qs):
    """Query ``i`` (merged vertex ``v``, with pairs): its lights into ``lights``, its pairs' initial state
    into ``qs`` (:func:`_prepare`).  Returns how many of its pairs count under some light."""
    if independent:
        _independent_lights(normals[i], t1[i], t2[i], alpha_bar[i], polar_fraction, cos_az, sin_az, lights)
    else:
        lights[:, :] = fixed_t
    s0 = vertex_ptr[v]
    s1 = vertex_ptr[v + 1]
    return _prepare(v, nk, vertex_pair[s0:s1], vertex_role[s0:s1], positions, pairs, na0, nb0, sens0, lights, model,
                    view, cam, qs)


@numba.njit(cache=True)
def search_lanes(lane0, lane_step, taken, out_d, out_p, out_flag, out_evals, vertices, dirs, positions, pairs, na0, nb0,
                 sens0, vertex_ptr, vertex_pair, vertex_role, fixed_lights, independent, normals, t1, t2, alpha_bar,
                 polar_fraction, azimuth, view, cam, model, csf_max, th, precision, upper, method, max_evals, block,
                 n_lanes):
    """Lanes ``lane0, lane0 + lane_step, ...`` of :func:`search`'s ``n_lanes``, one after the other: each
    lane's blocks (:func:`jnd._numba.lane_walk`, ``taken`` (blocks,) bool shared by the lanes) into ``out_d``,
    ``out_p``, ``out_flag``, ``out_evals``.  :func:`search` runs one lane per thread; the ahead-of-time kernel
    (:mod:`jnd._aot`) runs them in forked processes that share ``taken`` and the outputs.  Returns 0."""
    nq = vertices.shape[0]
    nk = dirs.shape[1]
    nl, cos_az, sin_az, fixed_t = _light_setup(fixed_lights, independent, polar_fraction, azimuth)
    n_blocks = (nq + block - 1) // block
    for lane in range(lane0, n_lanes, lane_step):
        first, stop, step = lane_walk(lane, n_lanes, n_blocks)
        for bi in range(first, stop, step):
            if not lane_take(taken, bi):
                break  # the other lane of this segment has it
            s, e, qs, lights = _block_setup(bi, block, nq, vertices, vertex_ptr, nl, nk)
            for i in range(s, e):
                v = vertices[i]
                m = vertex_ptr[v + 1] - vertex_ptr[v]
                out_d[i] = upper
                out_p[i] = 0.0
                out_flag[i] = FLAG_AT_BOUND
                out_evals[i] = 0
                if m == 0:
                    out_flag[i] = FLAG_NO_PAIRS | FLAG_AT_BOUND
                    continue
                n_count = _query_setup(i, v, nk, positions, pairs, na0, nb0, sens0, vertex_ptr, vertex_pair,
                                       vertex_role, fixed_t, independent, normals, t1, t2, alpha_bar, polar_fraction,
                                       cos_az, sin_az, view, cam, model, lights, qs)
                if n_count == 0:
                    # no pair counts under any light (every face around it unlit, or behind the camera):
                    # invisible whatever the displacement
                    continue
                if method == METHOD_BISECTION:
                    d, p, flag, ne = _bisection(positions[v], dirs[i], m, qs, lights, view, cam, model, csf_max, th,
                                                precision, upper, max_evals)
                else:
                    d, p, flag, ne = _first_crossing(positions[v], dirs[i], m, qs, lights, view, cam, model, csf_max,
                                                     th, precision, upper, max_evals, True,
                                                     _first_step(qs, m, upper, dirs[i], 0.0))
                out_d[i] = d
                out_p[i] = p
                out_flag[i] = flag
                out_evals[i] = ne
    return 0


@numba.njit(parallel=True, cache=True)
def search(vertices, dirs, positions, pairs, na0, nb0, sens0, vertex_ptr, vertex_pair, vertex_role,
           fixed_lights, independent, normals, t1, t2, alpha_bar, polar_fraction, azimuth,
           view, cam, model, csf_max, th, precision, upper, method, max_evals, block, n_lanes):
    """Threshold search for every query, in parallel over blocks of ``block`` queries (the threads balanced by
    :func:`jnd._numba.lane_walk`, ``n_lanes`` from :func:`jnd._numba.lane_count`; one lane per thread,
    :func:`search_lanes`).

    Parameters
    ----------
    vertices : (q,) int64            merged vertex index of each query
    dirs : (q, K, 3) float64          unit displacement directions of each query
    fixed_lights : (L, 3) float64     lights shared by all queries (used when ``independent`` is False)
    normals, t1, t2 : (q, 3) float64  frame of each query's independent lights
    alpha_bar : (q,) float64          polar-angle scale of each query's independent lights
    cam : (4,) float64                focal_px, viewport width px, viewport height px, pixels per degree
    model : (8,) float64              a, f0, p, k1, k2, s, b, beta
    csf_max : float                   largest CSF value at any displayable frequency (the bound's cap)
    method : METHOD_FIRST_CROSSING or METHOD_BISECTION

    Returns
    -------
    d : (q,) float64, p : (q,) float64, flags : (q,) int64, evals : (q,) int64
    """
    nq = vertices.shape[0]
    out_d = np.empty(nq)
    out_p = np.empty(nq)
    out_flag = np.empty(nq, dtype=np.int64)
    out_evals = np.empty(nq, dtype=np.int64)
    taken = np.zeros((nq + block - 1) // block, dtype=np.bool_)
    for lane in numba.prange(n_lanes):
        search_lanes(lane, n_lanes, taken, out_d, out_p, out_flag, out_evals, vertices, dirs, positions, pairs, na0,
                     nb0, sens0, vertex_ptr, vertex_pair, vertex_role, fixed_lights, independent, normals, t1, t2,
                     alpha_bar, polar_fraction, azimuth, view, cam, model, csf_max, th, precision, upper, method,
                     max_evals, block, n_lanes)
    return out_d, out_p, out_flag, out_evals


@numba.njit(parallel=True, cache=True)
def visibility(vertices, dirs, magnitudes, positions, pairs, na0, nb0, sens0, vertex_ptr, vertex_pair,
               vertex_role, fixed_lights, independent, normals, t1, t2, alpha_bar, polar_fraction, azimuth,
               view, cam, model, block):
    """Visibility of displacing query ``i`` by each ``magnitudes[i, g]`` along each of its dirs.

    magnitudes : (q, G) float64, model units.  Returns (q, G) float64 detection probabilities.
    """
    nq = vertices.shape[0]
    ng = magnitudes.shape[1]
    nk = dirs.shape[1]
    nl, cos_az, sin_az, fixed_t = _light_setup(fixed_lights, independent, polar_fraction, azimuth)
    out = np.zeros((nq, ng))
    beta = model[7]
    n_blocks = (nq + block - 1) // block
    for bi in numba.prange(n_blocks):
        s, e, qs, lights = _block_setup(bi, block, nq, vertices, vertex_ptr, nl, nk)
        for i in range(s, e):
            v = vertices[i]
            m = vertex_ptr[v + 1] - vertex_ptr[v]
            if m == 0:
                continue
            _query_setup(i, v, nk, positions, pairs, na0, nb0, sens0, vertex_ptr, vertex_pair, vertex_role, fixed_t,
                         independent, normals, t1, t2, alpha_bar, polar_fraction, cos_az, sin_az, view, cam, model,
                         lights, qs)
            for g in range(ng):
                x, _, _, _ = _evaluate(_VALUE, 0, 0.0, magnitudes[i, g], positions[v], dirs[i], m, qs, lights,
                                       view, cam, model, 0.0, 0.0)
                out[i, g] = _probability(x, beta)
    return out


@numba.njit(cache=True)
def vertex_lights(normal, t1, t2, alpha_bar, polar_fraction, azimuth):
    """(L, 3) lights of one vertex in the light-independent mode: the search's own arithmetic."""
    out = np.empty((3, polar_fraction.shape[0]))
    _independent_lights(normal, t1, t2, alpha_bar, polar_fraction, np.cos(azimuth), np.sin(azimuth), out)
    return np.ascontiguousarray(out.T)


@numba.njit(cache=True)
def pair_ratios(v, direction, magnitudes, light, positions, pairs, na0, nb0, sens0, vertex_ptr, vertex_pair,
                vertex_role, view, cam, model):
    """``delta_c / T`` of every pair vertex ``v`` affects, one direction and one light, at each magnitude.

    The same arithmetic as :func:`visibility`, one pair at a time: the maximum over pairs of the
    result is exactly the ratio :func:`visibility` turns into a probability.  Returns (G, m) float64,
    0 where the pair does not count under the light.  For :meth:`jnd.profiler.Profiler.trace`.
    """
    s0 = vertex_ptr[v]
    s1 = vertex_ptr[v + 1]
    m = s1 - s0
    lights = np.empty((3, 1))
    lights[:, 0] = light
    qs = _alloc(max(m, 1), 1, 1)
    ng = magnitudes.shape[0]
    out = np.zeros((ng, m))
    dirs = np.empty((1, 3))
    dirs[0, :] = direction
    for j in range(m):
        # a query of the one pair j: its maximum is the pair's ratio
        _prepare(v, 1, vertex_pair[s0 + j:s0 + j + 1], vertex_role[s0 + j:s0 + j + 1], positions, pairs, na0, nb0,
                 sens0, lights, model, view, cam, qs)
        for g in range(ng):
            x, _, _, _ = _evaluate(_VALUE, 0, 0.0, magnitudes[g], positions[v], dirs, 1, qs, lights, view, cam,
                                   model, 0.0, 0.0)
            out[g, j] = x
    return out
