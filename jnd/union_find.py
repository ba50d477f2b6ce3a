"""Union-find with parity over the faces of a mesh: which faces :mod:`jnd.orientation` must flip for a
consistent winding, component by component (compiled: a loop over edges that numpy cannot vectorise).

Built ahead of time with the JND search (:mod:`jnd._aot`), so that loading a mesh does not import numba;
:func:`jnd._aot.function` falls back to this module's compiled functions where that build is missing.
"""

from __future__ import annotations

import numpy as np

from ._numba import numba


@numba.njit(cache=True)
def _find(parent, parity, x):
    """Root of ``x`` and the parity of the path to it, compressing the path."""
    r = x
    p = 0
    while parent[r] != r:
        p ^= parity[r]
        r = parent[r]
    cur = x
    pc = p
    while parent[cur] != cur:
        nxt = parent[cur]
        pn = pc ^ parity[cur]
        parent[cur] = r
        parity[cur] = pc
        cur = nxt
        pc = pn
    return r, p


@numba.njit(cache=True)
def union_with_parity(n, a, b, same):
    """Union-find over faces joined by edges ``(a[e], b[e])``; ``same[e]`` is 1 when the two faces traverse
    their shared edge in the same direction (one of them must flip).

    Returns the root of every face (its component's lowest face index), its flip parity relative to
    the root, and for every edge whether it contradicts the parities found so far (non-orientable).
    """
    parent = np.arange(n)
    parity = np.zeros(n, np.int64)
    conflict = np.zeros(a.size, np.bool_)
    for e in range(a.size):
        ra, pa = _find(parent, parity, a[e])
        rb, pb = _find(parent, parity, b[e])
        w = same[e]
        if ra == rb:
            if (pa ^ pb) != w:
                conflict[e] = True
        elif ra < rb:
            parent[rb] = ra
            parity[rb] = pa ^ pb ^ w
        else:
            parent[ra] = rb
            parity[ra] = pa ^ pb ^ w
    root = np.empty(n, np.int64)
    flip = np.empty(n, np.int64)
    for i in range(n):
        r, p = _find(parent, parity, i)
        root[i] = r
        flip[i] = p
    return root, flip, conflict
