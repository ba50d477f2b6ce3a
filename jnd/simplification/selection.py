"""Selecting the next collapse: the cheapest queued edge whose JNDs are current and whose collapse is valid (compiled).

:func:`advance` pops edges cheapest first.  An edge whose endpoints' JNDs along it are out of date
(a collapse nearby changed them, :mod:`.apply`) is not collapsed: its half-edges are *requested* and
the edge leaves the queue until the JNDs are delivered (:mod:`.driver`), when it is queued again at
its new cost.  An edge with current JNDs is collapsed when its cost is still the smallest in the
queue, the cost is ``<= 0`` (or a target vertex count is being reached), and the collapse is valid;
otherwise it is set aside until a collapse nearby queues it again.  So every collapse is made with
the JNDs of the mesh as it is at that moment, and the run stops only when no edge with current
JNDs and cost ``<= 0`` can be collapsed.  A half-edge may hold, instead of its JND, a displacement
shown visible (:attr:`.state.MeshState.he_exact`): the JND is below it, so while the two halves sum
to less than the edge's length the cost is proved above 0 and the edge is set aside as visible
without its JNDs; when they do not, or past the JND stop, the bounded halves are requested.

A collapse of ``(a, b)`` to ``p`` is valid when (1) both endpoints are interior, so every boundary
loop is kept exactly; (2) the edge has two faces and the link condition holds (Dey et al. 1999,
``Lk(a) ∩ Lk(b) = Lk(ab)``): the endpoints' common neighbours are exactly the two vertices ``c``,
``d`` opposite the edge, and the faces ``(a, c, d)`` and ``(b, c, d)`` do not both exist, so the
result stays a 2-manifold (the rule used before this version also refused a collapse when only one
of them existed, which forbids removing a vertex of valence 3 and left 904 of the 24,474 midpoints
of the once-subdivided buste.off in place); (3) no face around the edge
flips or degenerates: each face that keeps an endpoint keeps a non-zero area and a normal with a
positive dot product with its old normal, and a cosine above :data:`MIN_CORNER_COS` (0.2, 78
degrees) with the input mesh's vertex normals at its three corners.  (The first test alone lets a
face turn by up to 90 degrees per collapse, and two such turns fold it over: we saw it happen on
bimba.off.  With the corner test at cosine 0, the once-subdivided buste.off kept a sliver standing
on edge, its normal at cosine 0.003 with a corner's normal and -0.011 with the surface beneath it;
at 0.2 no face of that run's result is flipped.)
"""

from __future__ import annotations

import numpy as np

from .._numba import numba
from .apply import collapse, influence, requeue_edges
from .queue import pop, push
from .state import cross, has_vertex, twin

#: :func:`advance` return codes.
NEED_JNDS = 0   # the request buffer is full: deliver JNDs, then advance again
QUEUE_EMPTY = 1  # nothing left to collapse in this phase
TARGET_REACHED = 2

#: Smallest cosine between a changed face's normal and the input mesh's vertex normal at each of its
#: corners (module docstring, rule 3): a face may not stand within 12 degrees of on edge to the input.
MIN_CORNER_COS = 0.2

#: Counters of a run (``counters`` array indices).
C_COLLAPSES, C_ALIVE, C_MARK, C_REQUESTS = 0, 1, 2, 3


@numba.njit(cache=True, inline="always")
def _length(pos, u, v):
    """``||pos[v] - pos[u]||`` as numpy's norm computes it ((x^2 + y^2) + z^2)."""
    x = pos[v, 0] - pos[u, 0]
    y = pos[v, 1] - pos[u, 1]
    z = pos[v, 2] - pos[u, 2]
    return np.sqrt(x * x + y * y + z * z)


@numba.njit(cache=True)
def _flip_free(a, b, p, faces, vf_start, vf_count, pool, pos, normals0):
    """Faces around ``a`` (not containing ``b``) keep their orientation and a non-zero area when ``a`` moves to ``p``.

    In scalars (no arrays: this runs for every collapse tried), each value as numpy computes it: the
    normals as ``np.cross`` of the edge vectors, the areas and dot products summed in coordinate order.
    """
    for s in range(vf_start[a], vf_start[a] + vf_count[a]):
        f = pool[s]
        if has_vertex(faces, f, b):
            continue
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        o0x, o0y, o0z = pos[i0, 0], pos[i0, 1], pos[i0, 2]
        o1x, o1y, o1z = pos[i1, 0], pos[i1, 1], pos[i1, 2]
        o2x, o2y, o2z = pos[i2, 0], pos[i2, 1], pos[i2, 2]
        q0x, q0y, q0z = (p[0], p[1], p[2]) if i0 == a else (o0x, o0y, o0z)
        q1x, q1y, q1z = (p[0], p[1], p[2]) if i1 == a else (o1x, o1y, o1z)
        q2x, q2y, q2z = (p[0], p[1], p[2]) if i2 == a else (o2x, o2y, o2z)
        nx, ny, nz = cross(q1x - q0x, q1y - q0y, q1z - q0z, q2x - q0x, q2y - q0y, q2z - q0z)
        mx, my, mz = cross(o1x - o0x, o1y - o0y, o1z - o0z, o2x - o0x, o2y - o0y, o2z - o0z)
        area_new = np.sqrt(nx * nx + ny * ny + nz * nz)
        area_old = np.sqrt(mx * mx + my * my + mz * mz)
        if not area_new > 1e-12 * area_old:
            return False
        if nx * mx + ny * my + nz * mz <= 0.0:
            return False
        for k in range(3):
            vk = faces[f, k]
            dot = nx * normals0[vk, 0] + ny * normals0[vk, 1] + nz * normals0[vk, 2]
            if dot <= MIN_CORNER_COS * area_new:
                return False
    return True


@numba.njit(cache=True)
def valid_collapse(a, b, p, faces, vf_start, vf_count, pool, pos, normals0, mark, mark_id):
    """Link condition and no flips for collapsing edge ``(a, b)`` to ``p`` (module docstring); uses ``mark``."""
    shared = 0
    c = -1
    d = -1
    f_c = -1
    f_d = -1
    for s in range(vf_start[a], vf_start[a] + vf_count[a]):
        f = pool[s]
        if has_vertex(faces, f, b):
            shared += 1
            for k in range(3):
                x = faces[f, k]
                if x != a and x != b:
                    if c < 0:
                        c = x
                        f_c = f
                    else:
                        d = x
                        f_d = f
    if shared != 2 or c < 0 or d < 0 or c == d:
        return False
    # Common neighbours of a and b must be exactly {c, d}.
    for s in range(vf_start[a], vf_start[a] + vf_count[a]):
        f = pool[s]
        for k in range(3):
            mark[faces[f, k]] = mark_id
    common = 0
    for s in range(vf_start[b], vf_start[b] + vf_count[b]):
        f = pool[s]
        for k in range(3):
            x = faces[f, k]
            if x != a and x != b and mark[x] == mark_id:
                mark[x] = mark_id - 1  # count each once
                common += 1
    if common != 2:
        return False
    # The links of a and b share no edge: faces (a, c, d) and (b, c, d) do not both exist.
    joined = 0
    for e in range(2):
        v = a if e == 0 else b
        for s in range(vf_start[v], vf_start[v] + vf_count[v]):
            f = pool[s]
            if f != f_c and f != f_d and has_vertex(faces, f, c) and has_vertex(faces, f, d):
                joined += 1
                break
    if joined == 2:
        return False
    return (_flip_free(a, b, p, faces, vf_start, vf_count, pool, pos, normals0)
            and _flip_free(b, a, p, faces, vf_start, vf_count, pool, pos, normals0))


@numba.njit(cache=True)
def advance(pos, faces, face_alive, vf_start, vf_count, pool, pool_end,
            interior, normals0, alive, stamp, he_jnd, he_stamp, he_cost, he_pending, he_exact,
            keys, slots, versions, size, slot_version, push_mark, queued,
            requests, max_requests, jnd_phase, target, counters, stats, mark, scratch, penalty):
    """Collapse edges cheapest first until JNDs are needed, the queue is empty or ``target`` vertices remain.

    Parameters
    ----------
    requests : (R,) int64
        Out: half-edge slots whose JNDs are needed; ``counters[C_REQUESTS]`` of them are filled.
    max_requests : int
        Return ``NEED_JNDS`` once that many are requested.
    jnd_phase : bool
        True: only edges with cost ``<= 0`` are collapsed.  False: any valid edge, cheapest first.
    target : int
        Stop when this many vertices remain (-1: no target).
    counters : (4,) int64
        ``C_COLLAPSES``, ``C_ALIVE`` (vertices left), ``C_MARK`` (a fresh id per use of ``mark``
        and ``push_mark``), ``C_REQUESTS``.
    stats : (1,) float64
        Largest cost collapsed so far.
    mark : (n,) int64, scratch : (n,) int64
    """
    while True:
        if counters[C_REQUESTS] >= max_requests:
            return NEED_JNDS
        if target >= 0 and counters[C_ALIVE] <= target:
            return TARGET_REACHED
        if size[0] == 0:
            return QUEUE_EMPTY
        key, slot, version = pop(keys, slots, versions, size, slot_version, queued)
        f = slot // 3
        k = slot % 3
        if not face_alive[f] or slot_version[slot] != version:
            continue
        u = faces[f, k]
        v = faces[f, (k + 1) % 3]
        if u > v or not (interior[u] and interior[v]):
            continue
        g, kg = twin(faces, vf_start, vf_count, pool, f, k)
        if g < 0:
            continue
        fresh_u = he_stamp[f, k] == stamp[u]
        fresh_v = he_stamp[g, kg] == stamp[v]
        if fresh_u and fresh_v and not (he_exact[f, k] and he_exact[g, kg]):
            # a half holds an upper bound of its JND (a test showed that displacement visible), so the
            # edge's cost is above this bound
            bound = 1.0 - (he_jnd[f, k] + he_jnd[g, kg]) / _length(pos, u, v)
            he_cost[f, k] = bound
            he_cost[g, kg] = bound
            if jnd_phase and bound > 0.0:
                continue  # proved visible: set aside until a collapse nearby changes it
            fresh_u = he_exact[f, k]  # not proved (or exact costs needed past the stop): search the bounded halves
            fresh_v = he_exact[g, kg]
        if not (fresh_u and fresh_v):
            if not fresh_u and he_pending[f, k] < 0:
                he_pending[f, k] = 1
                requests[counters[C_REQUESTS]] = 3 * f + k
                counters[C_REQUESTS] += 1
            if not fresh_v and he_pending[g, kg] < 0:
                he_pending[g, kg] = 1
                requests[counters[C_REQUESTS]] = 3 * g + kg
                counters[C_REQUESTS] += 1
            continue
        j_u = he_jnd[f, k]
        j_v = he_jnd[g, kg]
        cost = 1.0 - (j_u + j_v) / _length(pos, u, v)  # Eq. (15), as cost.edge_cost
        he_cost[f, k] = cost
        he_cost[g, kg] = cost
        if cost > key and size[0] > 0 and cost > keys[0]:
            push(keys, slots, versions, size, slot_version, queued, face_alive, cost, slot)  # no longer the cheapest
            continue
        if jnd_phase and cost > 0.0:
            continue  # visible: set aside until a collapse nearby changes it
        w1 = j_u * j_u
        t = w1 / (w1 + j_v * j_v)  # Eq. (17), as cost.collapse_fraction
        p = np.empty(3)
        for c in range(3):
            p[c] = pos[u, c] + t * (pos[v, c] - pos[u, c])
        counters[C_MARK] += 2
        if not valid_collapse(u, v, p, faces, vf_start, vf_count, pool, pos, normals0, mark, counters[C_MARK]):
            continue  # invalid now: set aside until a collapse nearby changes it
        collapse(u, v, p, pos, faces, face_alive, vf_start, vf_count, pool, pool_end, alive)
        counters[C_COLLAPSES] += 1
        counters[C_ALIVE] -= 1
        if cost > stats[0]:
            stats[0] = cost
        counters[C_MARK] += 2
        n_inf = influence(u, faces, face_alive, vf_start, vf_count, pool, stamp, mark, counters[C_MARK], scratch)
        requeue_edges(scratch, n_inf, faces, face_alive, vf_start, vf_count, pool, interior, he_cost,
                      keys, slots, versions, size, slot_version, push_mark, queued, counters[C_MARK], penalty)


@numba.njit(cache=True)
def queue_all(faces, face_alive, vf_start, vf_count, pool, interior, he_cost,
              keys, slots, versions, size, slot_version, push_mark, queued, mark_id):
    """Queue every collapsible edge (both endpoints interior) at its last cost."""
    for f in range(faces.shape[0]):
        if not face_alive[f]:
            continue
        for k in range(3):
            u = faces[f, k]
            v = faces[f, (k + 1) % 3]
            if u < v and interior[u] and interior[v]:
                g, kg = twin(faces, vf_start, vf_count, pool, f, k)
                if g >= 0:
                    push(keys, slots, versions, size, slot_version, queued, face_alive, he_cost[f, k], 3 * f + k)


@numba.njit(cache=True, inline="always")
def _known(jnd):
    """A last JND usable as a guess: itself where positive and finite, else 0."""
    return jnd if np.isfinite(jnd) and jnd > 0.0 else 0.0


@numba.njit(cache=True, inline="always")
def _test_point(length, twin_jnd, last_jnd, margin):
    """Where to test a half-edge whose twin has ``twin_jnd`` (or a bound of it) on an edge of ``length``: halfway
    between its last JND (a guess; 0 if unknown) and the rest of the length, so that the proof survives the
    twin's JND growing by half the slack; never beyond ``(1 - margin)`` of the rest."""
    rest = (length - twin_jnd) * (1.0 - margin)
    last = _known(last_jnd)
    return 0.5 * (last + rest) if last < rest else rest


@numba.njit(cache=True, inline="always")
def _pair_point(length, last_1, last_2, margin):
    """Where to test the first of both halves of an edge of ``length``: at its last JND (a guess) plus half the
    slack the two leave (``length / 2`` each without guesses, or when the guesses leave none); the two points sum
    to ``(1 - margin) length``."""
    a = _known(last_1)
    b = _known(last_2)
    total = length * (1.0 - margin)
    slack = total - a - b
    return a + 0.5 * slack if slack > 0.0 else 0.5 * total


@numba.njit(cache=True)
def plan(requests, n_requests, jnd_phase, pos, faces, face_alive, vf_start, vf_count, pool, interior, stamp,
         he_jnd, he_stamp, he_cost, he_exact, slot_of, margin):
    """What to compute for the half-edge slots ``requests[:n_requests]``: ``(computed, src, dst, guess, test_at)``.

    ``computed[i]``: the slot's face is alive, both its ends interior and its JND out of date (or only
    bounded); ``src[i] -> dst[i]`` its half-edge; ``guess[i]`` its last JND (or bound).  In the JND phase,
    a computed half of an edge whose last cost was above 0 (likely visible still) gets a test point
    ``test_at[i] > 0`` instead of a search (:mod:`.driver`): with its twin current, halfway between its last
    JND and what the twin leaves of the edge (:func:`_test_point`); with its twin requested too, its share
    of the length (:func:`_pair_point`).  Elsewhere ``test_at`` is 0 (search).  ``slot_of`` (3 m,) int64 is
    scratch, -1 everywhere before and after.
    """
    n = n_requests
    computed = np.zeros(n, dtype=np.bool_)
    src = np.empty(n, dtype=np.int64)
    dst = np.empty(n, dtype=np.int64)
    guess = np.empty(n)
    test_at = np.zeros(n)
    for i in range(n):
        slot = requests[i]
        f = slot // 3
        k = slot % 3
        u = faces[f, k]
        v = faces[f, (k + 1) % 3]
        src[i] = u
        dst[i] = v
        guess[i] = he_jnd[f, k]
        computed[i] = (face_alive[f] and (he_stamp[f, k] != stamp[u] or not he_exact[f, k]) and interior[u]
                       and interior[v])
    if not jnd_phase:
        return computed, src, dst, guess, test_at
    for i in range(n):
        if computed[i]:
            slot_of[requests[i]] = i
    for i in range(n):
        slot = requests[i]
        f = slot // 3
        k = slot % 3
        if not computed[i] or not he_cost[f, k] > 0.0:
            continue
        g, kg = twin(faces, vf_start, vf_count, pool, f, k)
        if g < 0:
            continue
        u = src[i]
        v = dst[i]
        if slot_of[3 * g + kg] >= 0:  # both halves requested: each tested at its share of the length
            test_at[i] = _pair_point(_length(pos, u, v), he_jnd[f, k], he_jnd[g, kg], margin)
        elif he_stamp[g, kg] == stamp[v]:  # the twin is current
            test_at[i] = _test_point(_length(pos, u, v), he_jnd[g, kg], he_jnd[f, k], margin)
    for i in range(n):
        if computed[i]:
            slot_of[requests[i]] = -1
    return computed, src, dst, guess, test_at


@numba.njit(cache=True)
def deliver(requests, n_requests, values, computed, exact, pos, faces, face_alive, vf_start, vf_count, pool,
            interior, stamp, he_jnd, he_stamp, he_cost, he_pending, he_exact, keys, slots, versions, size, slot_version,
            push_mark, queued, mark_id, penalty):
    """Store the JNDs computed for ``requests[:n_requests]`` and queue their edges again.

    ``computed[i]`` is False for a request that was not computed (its face died, or its JND was
    current again); ``values[i]`` is the JND of the slot's start along the slot, on the mesh as it
    is now, or where ``exact[i]`` is False a displacement shown visible (an upper bound of it).  An
    edge whose two halves are now current is queued at its new cost (Eq. 15; with a bound, a lower
    bound of the cost, which :func:`advance` checks), any other at its last cost.
    """
    for i in range(n_requests):
        slot = requests[i]
        f = slot // 3
        k = slot % 3
        he_pending[f, k] = -1
        if computed[i]:
            he_jnd[f, k] = values[i]
            he_stamp[f, k] = stamp[faces[f, k]]
            he_exact[f, k] = exact[i]
    for i in range(n_requests):
        slot = requests[i]
        f = slot // 3
        k = slot % 3
        if not face_alive[f]:
            continue
        u = faces[f, k]
        v = faces[f, (k + 1) % 3]
        if not (interior[u] and interior[v]):
            continue
        g, kg = twin(faces, vf_start, vf_count, pool, f, k)
        if g < 0:
            continue
        if u > v:  # the canonical slot is the twin
            f, k, g, kg, u, v = g, kg, f, k, v, u
        canonical = 3 * f + k
        if push_mark[canonical] == mark_id:
            continue
        push_mark[canonical] = mark_id
        key = he_cost[f, k] + penalty
        if he_stamp[f, k] == stamp[u] and he_stamp[g, kg] == stamp[v]:
            cost = 1.0 - (he_jnd[f, k] + he_jnd[g, kg]) / _length(pos, u, v)  # Eq. (15) (or below it)
            he_cost[f, k] = cost
            he_cost[g, kg] = cost
            key = cost
        push(keys, slots, versions, size, slot_version, queued, face_alive, key, canonical)
