"""The compiled loops of the MRMS and of the closest points (:mod:`jnd.mrms`, :mod:`jnd.closest` explain them):
samples on faces, faces cut into pieces, the hierarchy over the pieces, and the exact closest-point queries.

They are compiled with numba (loops over faces, pieces and tree nodes that numpy cannot vectorise) and ahead
of time with the JND search (:mod:`jnd._aot`), so that ``jndlab mrms`` does not import numba;
:func:`jnd._aot.function` falls back to the functions here where that build is missing.
"""

from __future__ import annotations

import numpy as np

from ._numba import lane_take, lane_walk, numba

#: Bins of the surface-area-heuristic split.
_BINS = 16


# --------------------------------------------------------------------------- closest point on a triangle


@numba.njit(cache=True, inline="always")
def _closest_on_segment(px, py, pz, ax, ay, az, bx, by, bz):
    ux, uy, uz = bx - ax, by - ay, bz - az
    den = ux * ux + uy * uy + uz * uz
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * ux + (py - ay) * uy + (pz - az) * uz) / den
        t = min(max(t, 0.0), 1.0)
    return ax + t * ux, ay + t * uy, az + t * uz


@numba.njit(cache=True, inline="always")
def _closest_xyz(px, py, pz, a0, a1, a2, b0, b1, b2, c0, c1, c2):
    """Closest point of triangle (a, b, c), given by coordinates, to p (Ericson 2005, §5.1.5); segments for
    degenerate triangles."""
    abx, aby, abz = b0 - a0, b1 - a1, b2 - a2
    acx, acy, acz = c0 - a0, c1 - a1, c2 - a2
    apx, apy, apz = px - a0, py - a1, pz - a2
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return a0, a1, a2
    bpx, bpy, bpz = px - b0, py - b1, pz - b2
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return b0, b1, b2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:
        v = d1 / (d1 - d3)
        return a0 + v * abx, a1 + v * aby, a2 + v * abz
    cpx, cpy, cpz = px - c0, py - c1, pz - c2
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return c0, c1, c2
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
        w = d2 / (d2 - d6)
        return a0 + w * acx, a1 + w * acy, a2 + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b0 + w * (c0 - b0), b1 + w * (c1 - b1), b2 + w * (c2 - b2)
    den = va + vb + vc
    if den > 0.0:
        v = vb / den
        w = vc / den
        return a0 + abx * v + acx * w, a1 + aby * v + acy * w, a2 + abz * v + acz * w
    # Degenerate (zero-area) triangle: the closest of its three edges.
    best = np.inf
    qx, qy, qz = a0, a1, a2
    for e in range(3):
        if e == 0:
            sx, sy, sz = _closest_on_segment(px, py, pz, a0, a1, a2, b0, b1, b2)
        elif e == 1:
            sx, sy, sz = _closest_on_segment(px, py, pz, b0, b1, b2, c0, c1, c2)
        else:
            sx, sy, sz = _closest_on_segment(px, py, pz, c0, c1, c2, a0, a1, a2)
        d = (px - sx) ** 2 + (py - sy) ** 2 + (pz - sz) ** 2
        if d < best:
            best = d
            qx, qy, qz = sx, sy, sz
    return qx, qy, qz


@numba.njit(cache=True)
def closest_on_triangle(px, py, pz, a, b, c):
    """Closest point of triangle (a, b, c) ((3,) arrays) to p (Ericson 2005, §5.1.5)."""
    return _closest_xyz(px, py, pz, a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2])



# --------------------------------------------------------------------------- pieces and hierarchy


@numba.njit(cache=True, nogil=True)
def split_pass(tri, limit2, out, out_face, fill):
    """Split each triangle across its longest edge until no edge is longer than sqrt(limit2); count the
    pieces, and with ``fill`` write them to ``out`` / ``out_face``."""
    stack = np.empty((64, 3, 3))
    n_out = 0
    for f in range(tri.shape[0]):
        stack[0] = tri[f]
        sp = 1
        while sp > 0:
            sp -= 1
            t = stack[sp].copy()
            best = -1.0
            k = 0
            for e in range(3):
                d = 0.0
                for a in range(3):
                    d += (t[(e + 1) % 3, a] - t[e, a]) ** 2
                if d > best:
                    best = d
                    k = e
            if best <= limit2 or sp >= 62:
                if fill:
                    out[n_out] = t
                    out_face[n_out] = f
                n_out += 1
                continue
            # Edge (k, k+1) is the longest: split it at its midpoint.
            a_, b_, c_ = k, (k + 1) % 3, (k + 2) % 3
            for a in range(3):
                m = 0.5 * (t[a_, a] + t[b_, a])
                stack[sp, 0, a] = t[a_, a]
                stack[sp, 1, a] = m
                stack[sp, 2, a] = t[c_, a]
                stack[sp + 1, 0, a] = m
                stack[sp + 1, 1, a] = t[b_, a]
                stack[sp + 1, 2, a] = t[c_, a]
            sp += 2
    return n_out


@numba.njit(cache=True, nogil=True)
def build(plo, phi, leaf_size):
    """Top-down binned-SAH hierarchy over boxes ``plo``/``phi`` ((p, 3)).

    Returns ``(order, node_lo, node_hi, child, start, count)``: ``child[i]`` is the first of node i's
    two children (the second is ``child[i] + 1``) or -1 for a leaf holding ``order[start:start+count]``.
    """
    n = plo.shape[0]
    order = np.arange(n)
    cen = 0.5 * (plo + phi)
    max_nodes = 2 * n + 1
    node_lo = np.empty((max_nodes, 3))
    node_hi = np.empty((max_nodes, 3))
    child = np.full(max_nodes, -1, dtype=np.int64)
    start = np.zeros(max_nodes, dtype=np.int64)
    count = np.zeros(max_nodes, dtype=np.int64)
    stack = np.empty((128, 2), dtype=np.int64)
    start[0] = 0
    count[0] = n
    stack[0, 0] = 0
    stack[0, 1] = 0
    sp = 1
    n_nodes = 1
    bin_lo = np.empty((_BINS, 3))
    bin_hi = np.empty((_BINS, 3))
    bin_n = np.empty(_BINS, dtype=np.int64)
    left_area = np.empty(_BINS)
    left_n = np.empty(_BINS, dtype=np.int64)
    while sp > 0:
        sp -= 1
        node = stack[sp, 0]
        s0 = start[node]
        c0 = count[node]
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        clo = np.full(3, np.inf)
        chi = np.full(3, -np.inf)
        for t in range(s0, s0 + c0):
            k = order[t]
            for a in range(3):
                lo[a] = min(lo[a], plo[k, a])
                hi[a] = max(hi[a], phi[k, a])
                clo[a] = min(clo[a], cen[k, a])
                chi[a] = max(chi[a], cen[k, a])
        for a in range(3):
            node_lo[node, a] = lo[a]
            node_hi[node, a] = hi[a]
        if c0 <= leaf_size:
            continue
        axis = 0
        for a in range(1, 3):
            if chi[a] - clo[a] > chi[axis] - clo[axis]:
                axis = a
        span = chi[axis] - clo[axis]
        mid = -1
        if span > 0.0:
            for b in range(_BINS):
                bin_n[b] = 0
                for a in range(3):
                    bin_lo[b, a] = np.inf
                    bin_hi[b, a] = -np.inf
            scale = _BINS / span
            for t in range(s0, s0 + c0):
                k = order[t]
                b = min(int((cen[k, axis] - clo[axis]) * scale), _BINS - 1)
                bin_n[b] += 1
                for a in range(3):
                    bin_lo[b, a] = min(bin_lo[b, a], plo[k, a])
                    bin_hi[b, a] = max(bin_hi[b, a], phi[k, a])
            # Sweep: area of the boxes left of each split plane, then right.
            alo = np.full(3, np.inf)
            ahi = np.full(3, -np.inf)
            acc = 0
            for b in range(_BINS - 1):
                acc += bin_n[b]
                for a in range(3):
                    alo[a] = min(alo[a], bin_lo[b, a])
                    ahi[a] = max(ahi[a], bin_hi[b, a])
                left_n[b] = acc
                ex, ey, ez = ahi[0] - alo[0], ahi[1] - alo[1], ahi[2] - alo[2]
                left_area[b] = (ex * ey + ey * ez + ez * ex) if acc > 0 else 0.0
            alo[:] = np.inf
            ahi[:] = -np.inf
            best_cost = np.inf
            best_b = -1
            acc = 0
            for b in range(_BINS - 1, 0, -1):
                acc += bin_n[b]
                for a in range(3):
                    alo[a] = min(alo[a], bin_lo[b, a])
                    ahi[a] = max(ahi[a], bin_hi[b, a])
                ex, ey, ez = ahi[0] - alo[0], ahi[1] - alo[1], ahi[2] - alo[2]
                right_area = (ex * ey + ey * ez + ez * ex) if acc > 0 else 0.0
                nl = left_n[b - 1]
                if nl == 0 or acc == 0:
                    continue
                cost = left_area[b - 1] * nl + right_area * acc
                if cost < best_cost:
                    best_cost = cost
                    best_b = b
            if best_b > 0:
                # Partition order[s0:s0+c0] by bin < best_b.
                i = s0
                j = s0 + c0 - 1
                while i <= j:
                    k = order[i]
                    if min(int((cen[k, axis] - clo[axis]) * scale), _BINS - 1) < best_b:
                        i += 1
                    else:
                        order[i] = order[j]
                        order[j] = k
                        j -= 1
                mid = i
        if mid <= s0 or mid >= s0 + c0:
            # Coincident centres or a degenerate split: halve by position in the list.
            mid = s0 + c0 // 2
        first = n_nodes
        n_nodes += 2
        child[node] = first
        start[first] = s0
        count[first] = mid - s0
        start[first + 1] = mid
        count[first + 1] = s0 + c0 - mid
        stack[sp, 0] = first
        sp += 1
        stack[sp, 0] = first + 1
        sp += 1
    return order, node_lo[:n_nodes].copy(), node_hi[:n_nodes].copy(), child[:n_nodes].copy(), \
        start[:n_nodes].copy(), count[:n_nodes].copy()


# --------------------------------------------------------------------------- queries


@numba.njit(cache=True, inline="always")
def _box_d2(box, node, px, py, pz):
    dx = max(box[node, 0] - px, 0.0, px - box[node, 3])
    dy = max(box[node, 1] - py, 0.0, py - box[node, 4])
    dz = max(box[node, 2] - pz, 0.0, pz - box[node, 5])
    return dx * dx + dy * dy + dz * dz


@numba.njit(cache=True, inline="always")
def _piece_d2(pieces, k, px, py, pz):
    qx, qy, qz = _closest_xyz(px, py, pz, pieces[k, 0], pieces[k, 1], pieces[k, 2], pieces[k, 3], pieces[k, 4],
                              pieces[k, 5], pieces[k, 6], pieces[k, 7], pieces[k, 8])
    return (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2, qx, qy, qz


@numba.njit(cache=True)
def query_lanes(lane0, lane_step, taken, dist2, piece, closest, points, order, pieces, piece_box, box, child, start,
                count, chunk, n_lanes):
    """Lanes ``lane0, lane0 + lane_step, ...`` of :func:`query`'s ``n_lanes``, one after the other: the
    closest piece of every query of each lane's chunks (``taken`` (chunks,) bool shared by the lanes) into
    ``dist2``, ``piece`` and ``closest``.  :func:`query` runs one lane per thread; the ahead-of-time module
    (:mod:`jnd._aot`) runs them in forked processes sharing ``taken`` and the outputs.  Returns 0."""
    n = points.shape[0]
    n_chunks = (n + chunk - 1) // chunk
    for lane in range(lane0, n_lanes, lane_step):  # the chunks shared out as the lanes go (jnd._numba.lane_walk)
        c_first, c_stop, c_step = lane_walk(lane, n_lanes, n_chunks)
        for c in range(c_first, c_stop, c_step):
            if not lane_take(taken, c):
                break  # the other lane of this segment has it
            stack = np.empty(256, dtype=np.int64)
            stack_d = np.empty(256)
            hint = -1
            for s in range(c * chunk, min(n, (c + 1) * chunk)):
                i = order[s]
                px, py, pz = points[i, 0], points[i, 1], points[i, 2]
                best = np.inf
                best_k = -1
                bx, by, bz = px, py, pz
                if hint >= 0:
                    best, bx, by, bz = _piece_d2(pieces, hint, px, py, pz)
                    best_k = hint
                stack[0] = 0
                stack_d[0] = _box_d2(box, 0, px, py, pz)
                sp = 1
                while sp > 0:
                    sp -= 1
                    node = stack[sp]
                    if stack_d[sp] >= best:
                        continue
                    first = child[node]
                    if first < 0:
                        for k in range(start[node], start[node] + count[node]):
                            if k == best_k or _box_d2(piece_box, k, px, py, pz) >= best:
                                continue
                            d, qx, qy, qz = _piece_d2(pieces, k, px, py, pz)
                            if d < best:
                                best, best_k, bx, by, bz = d, k, qx, qy, qz
                        continue
                    dl = _box_d2(box, first, px, py, pz)
                    dr = _box_d2(box, first + 1, px, py, pz)
                    if dl <= dr:
                        if dr < best:
                            stack[sp] = first + 1
                            stack_d[sp] = dr
                            sp += 1
                        if dl < best:
                            stack[sp] = first
                            stack_d[sp] = dl
                            sp += 1
                    else:
                        if dl < best:
                            stack[sp] = first
                            stack_d[sp] = dl
                            sp += 1
                        if dr < best:
                            stack[sp] = first + 1
                            stack_d[sp] = dr
                            sp += 1
                hint = best_k
                dist2[i] = best
                piece[i] = best_k
                closest[i, 0] = bx
                closest[i, 1] = by
                closest[i, 2] = bz
    return 0


@numba.njit(parallel=True, cache=True)
def query(points, order, pieces, piece_box, box, child, start, count, chunk, n_lanes):
    """Exact squared distance, piece and point of the closest piece to every query, in Morton ``order``, in
    ``chunk``s shared out over ``n_lanes`` lanes (:func:`jnd._numba.lane_walk`), one per thread.
    Returns ``(dist2 (q,), piece (q,) int64, closest (q, 3))``."""
    n = points.shape[0]
    dist2 = np.empty(n)
    piece = np.empty(n, dtype=np.int64)
    closest = np.empty((n, 3))
    taken = np.zeros((n + chunk - 1) // chunk, dtype=np.bool_)
    for lane in numba.prange(n_lanes):
        query_lanes(lane, n_lanes, taken, dist2, piece, closest, points, order, pieces, piece_box, box, child, start,
                    count, chunk, n_lanes)
    return dist2, piece, closest


# --------------------------------------------------------------------------- samples


@numba.njit(cache=True, nogil=True)
def face_samples(vertices, faces, count, offset, step0, step1):
    """``count[f]`` samples of each face ``f``: the R2 sequence from ``offset[f]``, through the ``sqrt`` map.

    One pass over the samples (the numpy expression it replaces built five (N,)- and (N, 3)-arrays:
    0.05-0.09 s for 200,000 samples of bimba.off, this 0.004 s), with the same operations in the same
    order, so the same points bit for bit (``tests/test_apps_mrms.py``).
    """
    n = 0
    for f in range(count.shape[0]):
        n += count[f]
    points = np.empty((n, 3))
    face = np.empty(n, dtype=np.int64)
    i = 0
    for f in range(count.shape[0]):
        c0, c1, c2 = faces[f, 0], faces[f, 1], faces[f, 2]
        for k in range(count[f]):
            r1 = np.sqrt((offset[f, 0] + k * step0) % 1.0)
            r2 = (offset[f, 1] + k * step1) % 1.0
            w0, w1, w2 = 1.0 - r1, r1 * (1.0 - r2), r1 * r2
            for a in range(3):
                points[i, a] = w0 * vertices[c0, a] + w1 * vertices[c1, a] + w2 * vertices[c2, a]
            face[i] = f
            i += 1
    return points, face
