"""Applying a collapse: edit the mesh state and mark what the collapse changed (compiled).

:func:`collapse` moves ``a`` to the new position, rewrites ``b`` as ``a`` in the faces that keep
it, and kills the edge's two faces.  :func:`influence` then bumps the stamp of every vertex whose
JNDs (and whose edges' validity) the collapse can have changed, and queues every edge incident to
them again at its last cost.  That set is the closed 1-ring of the new vertex plus the vertices
across the outer edges of its faces: a vertex's JND depends on its own faces (normal, light frame,
the pairs across its edges) and on the faces across the edges opposite it (the pairs in which it is
the opposite vertex), and nothing else (:mod:`jnd.topology`).
"""

from __future__ import annotations

from .._numba import numba

from .queue import push
from .state import compact_pool, corner, has_vertex, twin


@numba.njit(cache=True)
def _remove_face(vf_start, vf_count, pool, v, f):
    s0 = vf_start[v]
    n = vf_count[v]
    for s in range(s0, s0 + n):
        if pool[s] == f:
            pool[s] = pool[s0 + n - 1]
            vf_count[v] = n - 1
            return


@numba.njit(cache=True)
def collapse(a, b, p, pos, faces, face_alive, vf_start, vf_count, pool, pool_end, alive):
    """Collapse edge ``(a, b)`` to position ``p``: ``a`` stays (moved), ``b`` goes."""
    need = vf_count[a] + vf_count[b]
    if pool_end[0] + need > pool.shape[0]:
        compact_pool(vf_start, vf_count, pool, pool_end, alive)
    start = pool_end[0]
    w = start
    for s in range(vf_start[a], vf_start[a] + vf_count[a]):
        f = pool[s]
        if has_vertex(faces, f, b):
            face_alive[f] = False
            for k in range(3):
                x = faces[f, k]
                if x != a and x != b:
                    _remove_face(vf_start, vf_count, pool, x, f)
        else:
            pool[w] = f
            w += 1
    for s in range(vf_start[b], vf_start[b] + vf_count[b]):
        f = pool[s]
        if not face_alive[f]:
            continue
        faces[f, corner(faces, f, b)] = a
        pool[w] = f
        w += 1
    vf_start[a] = start
    vf_count[a] = w - start
    pool_end[0] = w
    vf_count[b] = 0
    alive[b] = False
    for c in range(3):
        pos[a, c] = p[c]


@numba.njit(cache=True)
def influence(a, faces, face_alive, vf_start, vf_count, pool, stamp, mark, mark_id, out):
    """Write the vertices influenced by the collapse that produced ``a`` into ``out``; returns how many.

    Each is stamped once (``mark[v] == mark_id`` afterwards) with ``mark_id`` itself, a value no vertex has
    had before (the ids only grow): a half-edge slot whose start the collapse rewrote from ``b`` to ``a``
    keeps ``b``'s old stamp, which must never equal ``a``'s new one (with per-vertex counters it could,
    and an out-of-date JND was then taken as current).
    """
    n = 0
    for s in range(vf_start[a], vf_start[a] + vf_count[a]):
        f = pool[s]
        for k in range(3):
            x = faces[f, k]
            if mark[x] != mark_id:
                mark[x] = mark_id
                stamp[x] = mark_id
                out[n] = x
                n += 1
        # the face across the edge opposite a
        ka = corner(faces, f, a)
        g, kg = twin(faces, vf_start, vf_count, pool, f, (ka + 1) % 3)
        if g >= 0:
            z = faces[g, (kg + 2) % 3]
            if mark[z] != mark_id:
                mark[z] = mark_id
                stamp[z] = mark_id
                out[n] = z
                n += 1
    return n


@numba.njit(cache=True)
def requeue_edges(vertices, n, faces, face_alive, vf_start, vf_count, pool, interior, he_cost,
                  keys, slots, versions, size, slot_version, push_mark, queued, mark_id, penalty):
    """Queue again every collapsible edge incident to ``vertices[:n]`` that is not queued any more (set aside
    as visible or invalid), at its last cost plus ``penalty`` (its JNDs are out of date).

    An edge still queued keeps its entry: it is found out of date when it reaches the front.
    """
    for i in range(n):
        w = vertices[i]
        if not interior[w]:
            continue
        for s in range(vf_start[w], vf_start[w] + vf_count[w]):
            f = pool[s]
            for k in range(3):
                u = faces[f, k]
                v = faces[f, (k + 1) % 3]
                if u > v or (u != w and v != w) or not (interior[u] and interior[v]):
                    continue
                slot = 3 * f + k
                if push_mark[slot] == mark_id or queued[slot]:
                    continue
                push_mark[slot] = mark_id
                push(keys, slots, versions, size, slot_version, queued, face_alive, he_cost[f, k] + penalty, slot)
