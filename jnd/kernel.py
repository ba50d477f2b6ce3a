"""The per-vertex visibility evaluation (paper §4.2, Eqs. 9-12) and threshold search (§4.3, Algorithm 1).

Compiled with numba (numpy alone cannot do the light-independent mode at interactive speed: a
vertex affects about 12 face pairs, the light-independent mode evaluates each under 64-256 lights,
and the search evaluates that 5-20 times per vertex).  The perceptual formulas are not rewritten
here: they are :mod:`jnd.perception`'s own functions, compiled.

A *query* is one vertex with ``K`` displacement directions and ``N`` lights.  Its visibility at a
displacement magnitude ``d`` is the largest detection probability over every (direction, light,
affected face pair); its threshold is the ``d`` at which that visibility reaches ``th``.  Taking the
maximum over directions and lights inside one search is the same as searching each (direction,
light) separately and taking the smallest threshold, whenever visibility grows with ``d``, which is
what Algorithm 1 itself assumes; it costs one search instead of ``K * N``.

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
the visibility jump between 0 and 1 at the shadow terminator, where no displacement reaches the
0.95 band; the back of a model under a front light (both faces dark) would get the distance to the
nearest terminator as its JND.  Left out, a region in shadow is invisible up to the bound (flagged),
and the visibility is continuous in ``d`` up to the first crossing, so Algorithm 1's stopping test
can be met.  After the displacement, Eq. (2) applies as written: a face that turns away from the
light has luminance 0.

Search (Algorithm 1): bracket ``[lo, hi] = [0, upper]``, evaluate at ``upper``; while the visibility
is farther than ``precision`` from ``th``, evaluate at a point inside the bracket and keep the half
on the right side of ``th``.  ``method=0`` splits at the midpoint exactly as Algorithm 1 does.
``method=1`` (the default) keeps the same bracket, the same test and the same result up to the
precision, but chooses the split point by interpolation: the first one assumes the contrast change
grows linearly with ``d`` (true for small ``d``), the next ones interpolate ``log(delta_c/T)``
linearly in ``log d`` between the bracket ends, and a step that fails to shrink the bracket from
both sides falls back to a (geometric) midpoint, so it can never be slower than bisection by more
than one step in two.  It needs about 4 evaluations per vertex instead of about 15.

Flags (bit field): ``FLAG_AT_BOUND`` the displacement is invisible even at ``upper`` (the bound is
returned); ``FLAG_JUMP`` the visibility jumps across the whole band ``th +- precision`` (it is not
continuous there: both faces of a pair going dark at once; the bracket shrank below ``1e-10`` of its
upper end without landing in the band) -- the *invisible* end of the bracket is returned, the
largest displacement found still below the band, so that a JND is always a displacement that stays
invisible; ``FLAG_NO_PAIRS`` the vertex affects no face pair (the bound is returned);
``FLAG_MAX_EVALS`` the search ran out of evaluations with its bracket still open (not seen on the
test meshes; the invisible end is returned).
"""

from __future__ import annotations

import numba
import numpy as np

from . import perception

FLAG_AT_BOUND = 1
FLAG_JUMP = 2
FLAG_NO_PAIRS = 4
FLAG_MAX_EVALS = 8

METHOD_BISECTION = 0
METHOD_INTERPOLATING = 1

_csf = numba.njit(cache=True)(perception.csf_formula)
_masking = numba.njit(cache=True)(perception.masking_formula)


@numba.njit(cache=True, inline="always")
def _cross_unit(ax, ay, az, bx, by, bz):
    x = ay * bz - az * by
    y = az * bx - ax * bz
    z = ax * by - ay * bx
    n = np.sqrt(x * x + y * y + z * z)
    if n > 0.0:
        return x / n, y / n, z / n, True
    return 0.0, 0.0, 0.0, False


@numba.njit(cache=True)
def _length_px(p, q, view, focal_px, width_px, height_px):
    """On-screen pixel length of segment p-q (see jnd.display.Camera.length_px, same rule)."""
    pe0 = view[0, 0] * p[0] + view[0, 1] * p[1] + view[0, 2] * p[2] + view[0, 3]
    pe1 = view[1, 0] * p[0] + view[1, 1] * p[1] + view[1, 2] * p[2] + view[1, 3]
    pe2 = view[2, 0] * p[0] + view[2, 1] * p[1] + view[2, 2] * p[2] + view[2, 3]
    qe0 = view[0, 0] * q[0] + view[0, 1] * q[1] + view[0, 2] * q[2] + view[0, 3]
    qe1 = view[1, 0] * q[0] + view[1, 1] * q[1] + view[1, 2] * q[2] + view[1, 3]
    qe2 = view[2, 0] * q[0] + view[2, 1] * q[1] + view[2, 2] * q[2] + view[2, 3]
    dp = -pe2
    dq = -qe2
    if dp <= 0.0 or dq <= 0.0:
        depth = max(abs(dp), abs(dq))
        length3 = np.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)
        return length3 * focal_px / max(depth, 1e-300)
    ux = width_px / 2.0 + pe0 * focal_px / dp
    uy = height_px / 2.0 + pe1 * focal_px / dp
    wx = width_px / 2.0 + qe0 * focal_px / dq
    wy = height_px / 2.0 + qe1 * focal_px / dq
    return np.sqrt((ux - wx) ** 2 + (uy - wy) ** 2)


@numba.njit(cache=True, inline="always")
def _masking_floor(c_norm, k1, k2, s):
    """``max(1, k1 * (k2 * c~)**s)``: a lower bound of Eq. (7) within a factor ``2**(1/b)`` of it."""
    g = k1 * k2 * c_norm if s == 1.0 else k1 * (k2 * c_norm) ** s
    return max(1.0, g)


@numba.njit(cache=True)
def _ratio(d, v, dirs, lights, quad, role, pair_sign0, sens0, c0, floor0, t0, view, cam, model):
    """Largest ``delta_c / T`` over directions, pairs and lights at displacement magnitude ``d``.

    quad : (m, 4, 3) positions of each affected pair's (e0, e1, a, b).
    c0 : (L, m) initial contrasts, -1 where the pair does not count under that light.
    floor0 : (L, m) ``_masking_floor`` at the initial contrast and frequency.
    t0 : (L, m) Eq. (8) at the initial contrast and frequency, computed on first use (-1 = not yet).

    Eq. (8)'s masking term costs two powers; it is evaluated only for the (light, pair) entries whose
    upper bound ``delta_c * S / floor`` could beat the largest ratio found so far.  The result is the
    exact maximum.
    """
    a_, f0_, p_, k1, k2, s, b, beta = model
    focal_px, width_px, height_px, px_per_degree = cam
    m = quad.shape[0]
    nl = lights.shape[0]
    best = 0.0
    q = np.empty((4, 3))
    for k in range(dirs.shape[0]):
        nx = v[0] + d * dirs[k, 0]
        ny = v[1] + d * dirs[k, 1]
        nz = v[2] + d * dirs[k, 2]
        for j in range(m):
            for r in range(4):
                q[r, 0] = quad[j, r, 0]
                q[r, 1] = quad[j, r, 1]
                q[r, 2] = quad[j, r, 2]
            rj = role[j]
            q[rj, 0] = nx
            q[rj, 1] = ny
            q[rj, 2] = nz
            # Face A = (e0, e1, a), face B = (e1, e0, b).
            ax, ay, az, oka = _cross_unit(q[1, 0] - q[0, 0], q[1, 1] - q[0, 1], q[1, 2] - q[0, 2],
                                          q[2, 0] - q[0, 0], q[2, 1] - q[0, 1], q[2, 2] - q[0, 2])
            bx, by, bz, okb = _cross_unit(q[0, 0] - q[1, 0], q[0, 1] - q[1, 1], q[0, 2] - q[1, 2],
                                          q[3, 0] - q[1, 0], q[3, 1] - q[1, 1], q[3, 2] - q[1, 2])
            if not (oka and okb):
                continue  # a face collapsed to a segment at this d: no normal, no contrast
            # Eq. (12): convexity flip test on sgn(nA . (b - e0)).
            side = ax * (q[3, 0] - q[0, 0]) + ay * (q[3, 1] - q[0, 1]) + az * (q[3, 2] - q[0, 2])
            flip = side * pair_sign0[j] < 0.0
            # Frequency: only the pairs whose opposite vertex moved change it (Eq. 10); the
            # threshold uses the more sensitive of the initial and new frequencies.
            sens = sens0[j]
            moved_frequency = False
            if rj >= 2:
                npx = _length_px(q[2], q[3], view, focal_px, width_px, height_px)
                s_new = _csf(px_per_degree / max(npx, 2.0), a_, f0_, p_)
                if s_new > sens:
                    sens = s_new
                    moved_frequency = True
            for l in range(nl):
                cj = c0[l, j]
                if cj < 0.0:
                    continue
                lx = lights[l, 0]
                ly = lights[l, 1]
                lz = lights[l, 2]
                la = max(lx * ax + ly * ay + lz * az, 0.0)
                lb = max(lx * bx + ly * by + lz * bz, 0.0)
                tot = la + lb
                c_new = abs(la - lb) / tot if tot > 0.0 else 0.0
                dc = c_new + cj if flip else abs(c_new - cj)
                if moved_frequency:
                    if dc * sens <= best * _masking_floor(cj * sens, k1, k2, s):
                        continue
                    t = _masking(cj * sens, k1, k2, s, b) / sens
                else:
                    if dc * sens <= best * floor0[l, j]:
                        continue
                    t = t0[l, j]
                    if t < 0.0:
                        t = _masking(cj * sens, k1, k2, s, b) / sens
                        t0[l, j] = t
                x = dc / t
                if x > best:
                    best = x
    return best


@numba.njit(cache=True)
def _prepare(v, pairs_of_v, roles_of_v, positions, pairs, na0, nb0, sens0_all, lights, model):
    """Local copies for one query: pair corners, roles, initial convexity sign, sensitivity and contrast."""
    a_, f0_, p_, k1, k2, s, b, beta = model
    m = pairs_of_v.shape[0]
    nl = lights.shape[0]
    quad = np.empty((m, 4, 3))
    role = np.empty(m, dtype=np.int64)
    sign0 = np.empty(m)
    sens0 = np.empty(m)
    c0 = np.empty((nl, m))
    floor0 = np.empty((nl, m))
    t0 = np.full((nl, m), -1.0)
    for j in range(m):
        p = pairs_of_v[j]
        role[j] = roles_of_v[j]
        for r in range(4):
            for c in range(3):
                quad[j, r, c] = positions[pairs[p, r], c]
        sign0[j] = (na0[p, 0] * (quad[j, 3, 0] - quad[j, 0, 0]) + na0[p, 1] * (quad[j, 3, 1] - quad[j, 0, 1])
                    + na0[p, 2] * (quad[j, 3, 2] - quad[j, 0, 2]))
        sens = sens0_all[p]
        sens0[j] = sens
        for l in range(nl):
            la = lights[l, 0] * na0[p, 0] + lights[l, 1] * na0[p, 1] + lights[l, 2] * na0[p, 2]
            lb = lights[l, 0] * nb0[p, 0] + lights[l, 1] * nb0[p, 1] + lights[l, 2] * nb0[p, 2]
            if la <= 0.0 or lb <= 0.0:
                # Not lit on both faces: the pair does not count under this light (module docstring).
                c0[l, j] = -1.0
                floor0[l, j] = 1.0
                continue
            c = abs(la - lb) / (la + lb)
            c0[l, j] = c
            floor0[l, j] = _masking_floor(c * sens, k1, k2, s)
    return quad, role, sign0, sens0, c0, floor0, t0


@numba.njit(cache=True)
def _independent_lights(normal, t1, t2, alpha_bar, polar_fraction, azimuth):
    nl = polar_fraction.shape[0]
    out = np.empty((nl, 3))
    for l in range(nl):
        th = alpha_bar * polar_fraction[l]
        st = np.sin(th)
        ct = np.cos(th)
        ca = np.cos(azimuth[l])
        sa = np.sin(azimuth[l])
        for c in range(3):
            out[l, c] = ct * normal[c] + st * (ca * t1[c] + sa * t2[c])
    return out


@numba.njit(cache=True)
def _probability(x, beta):
    return 1.0 - np.exp(-(x**beta))


@numba.njit(cache=True)
def _search_one(v, dirs, lights, quad, role, sign0, sens0, c0, floor0, t0, view, cam, model,
                th, precision, upper, method, max_evals):
    """Algorithm 1 for one query; returns ``(d, visibility at d, flags, evaluations)``."""
    beta = model[7]
    x_target = (-np.log1p(-th)) ** (1.0 / beta)
    lo = 0.0
    x_lo = 0.0
    hi = upper
    x_hi = -1.0  # not evaluated yet
    n_evals = 0
    last_side = 0  # +1: the previous step moved hi, -1: it moved lo
    repeat = 0
    while n_evals < max_evals:
        if method == METHOD_BISECTION:
            # Algorithm 1 exactly: first the upper bound, then midpoints.
            d = hi if x_hi < 0.0 else lo + (hi - lo) / 2.0
        elif x_hi < 0.0:
            # Upper end not evaluated yet: probe small, then extrapolate linearly from the lower end,
            # at least doubling the step after each undershoot (a plateau must not stall the search).
            if lo == 0.0:
                d = upper * 1e-3
            elif x_lo > 0.0:
                growth = 2.0 ** (repeat - 1) if repeat > 1 else 1.0
                d = min(max(lo * x_target / x_lo, lo * growth), upper)
            else:
                d = min(lo * 100.0, upper)
        elif repeat >= 2:
            d = np.sqrt(lo * hi) if (lo > 0.0 and hi > 4.0 * lo) else lo + (hi - lo) / 2.0
        elif lo == 0.0 or x_lo <= 0.0:
            d = hi * x_target / x_hi
            if not (lo < d < hi):
                d = lo + (hi - lo) / 2.0
        else:
            w = (np.log(x_target) - np.log(x_lo)) / (np.log(x_hi) - np.log(x_lo))
            d = np.exp(np.log(lo) + w * (np.log(hi) - np.log(lo)))
            if not (lo < d < hi):
                d = lo + (hi - lo) / 2.0
        x = _ratio(d, v, dirs, lights, quad, role, sign0, sens0, c0, floor0, t0, view, cam, model)
        p = _probability(x, beta)
        n_evals += 1
        if abs(p - th) <= precision:
            return d, p, 0, n_evals
        if p > th:
            hi = d
            x_hi = x
            side = 1
        else:
            if d >= upper:
                return upper, p, FLAG_AT_BOUND, n_evals
            lo = d
            x_lo = x
            side = -1
        repeat = repeat + 1 if side == last_side else 1
        last_side = side
        if x_hi >= 0.0 and hi - lo <= 1e-10 * hi:
            break
    if x_hi < 0.0:  # out of evaluations before the upper end was tried: Algorithm 1's first test
        x_hi = _ratio(upper, v, dirs, lights, quad, role, sign0, sens0, c0, floor0, t0, view, cam, model)
        p_hi = _probability(x_hi, beta)
        n_evals += 1
        if p_hi < th - precision:
            return upper, p_hi, FLAG_AT_BOUND, n_evals
        if abs(p_hi - th) <= precision:
            return upper, p_hi, 0, n_evals
    if x_hi >= 0.0 and hi - lo <= 1e-10 * hi:
        return lo, _probability(x_lo, beta), FLAG_JUMP, n_evals
    return lo, _probability(x_lo, beta), FLAG_MAX_EVALS, n_evals


@numba.njit(parallel=True, cache=True)
def search(vertices, dirs, positions, pairs, na0, nb0, sens0, vertex_ptr, vertex_pair, vertex_role,
           fixed_lights, independent, normals, t1, t2, alpha_bar, polar_fraction, azimuth,
           view, cam, model, th, precision, upper, method, max_evals):
    """Threshold search for every query.

    Parameters
    ----------
    vertices : (q,) int64            merged vertex index of each query
    dirs : (q, K, 3) float64          unit displacement directions of each query
    fixed_lights : (L, 3) float64     lights shared by all queries (used when ``independent`` is False)
    normals, t1, t2 : (q, 3) float64  frame of each query's independent lights
    alpha_bar : (q,) float64          polar-angle scale of each query's independent lights
    cam : (4,) float64                focal_px, viewport width px, viewport height px, pixels per degree
    model : (8,) float64              a, f0, p, k1, k2, s, b, beta

    Returns
    -------
    d : (q,) float64, p : (q,) float64, flags : (q,) int64, evals : (q,) int64
    """
    nq = vertices.shape[0]
    out_d = np.empty(nq)
    out_p = np.empty(nq)
    out_flag = np.zeros(nq, dtype=np.int64)
    out_evals = np.zeros(nq, dtype=np.int64)
    for i in numba.prange(nq):
        v = vertices[i]
        s0 = vertex_ptr[v]
        s1 = vertex_ptr[v + 1]
        if s1 == s0:
            out_d[i] = upper
            out_p[i] = 0.0
            out_flag[i] = FLAG_NO_PAIRS | FLAG_AT_BOUND
            continue
        if independent:
            lights = _independent_lights(normals[i], t1[i], t2[i], alpha_bar[i], polar_fraction, azimuth)
        else:
            lights = fixed_lights
        quad, role, sign0, sens_loc, c0, floor0, t0 = _prepare(
            v, vertex_pair[s0:s1], vertex_role[s0:s1], positions, pairs, na0, nb0, sens0, lights, model)
        d, p, flag, ne = _search_one(positions[v], dirs[i], lights, quad, role, sign0, sens_loc, c0, floor0, t0,
                                     view, cam, model, th, precision, upper, method, max_evals)
        out_d[i] = d
        out_p[i] = p
        out_flag[i] = flag
        out_evals[i] = ne
    return out_d, out_p, out_flag, out_evals


@numba.njit(parallel=True, cache=True)
def visibility(vertices, dirs, magnitudes, positions, pairs, na0, nb0, sens0, vertex_ptr, vertex_pair,
               vertex_role, fixed_lights, independent, normals, t1, t2, alpha_bar, polar_fraction, azimuth,
               view, cam, model):
    """Visibility (largest detection probability) of displacing each query by ``magnitudes[i]`` along each of its dirs."""
    nq = vertices.shape[0]
    out = np.zeros(nq)
    beta = model[7]
    for i in numba.prange(nq):
        v = vertices[i]
        s0 = vertex_ptr[v]
        s1 = vertex_ptr[v + 1]
        if s1 == s0:
            continue
        if independent:
            lights = _independent_lights(normals[i], t1[i], t2[i], alpha_bar[i], polar_fraction, azimuth)
        else:
            lights = fixed_lights
        quad, role, sign0, sens_loc, c0, floor0, t0 = _prepare(
            v, vertex_pair[s0:s1], vertex_role[s0:s1], positions, pairs, na0, nb0, sens0, lights, model)
        x = _ratio(magnitudes[i], positions[v], dirs[i], lights, quad, role, sign0, sens_loc, c0, floor0, t0,
                   view, cam, model)
        out[i] = _probability(x, beta)
    return out
