"""Exact closest points on a triangle mesh: a bounding-volume hierarchy over small pieces of the faces.

``SurfaceIndex.closest_points(points)`` returns, for every query point, the exact Euclidean
distance to the closest point of the closest face (Ericson, *Real-Time Collision Detection*,
§5.1.5, for one triangle), that face and that point.  It is the minimum over all faces, not an
approximation from vertices or centroids.  The time per query does not grow with the distance to
the surface, which matters for MRMS between meshes far apart (a noisy copy whose back-facing
vertices got the search bound, about 10 % of the diagonal).

How (choices made here):

- **Pieces.**  A long face (a spike of a noisy mesh) has a large axis-aligned box that many queries
  would have to test.  Faces whose longest edge exceeds ``L`` are therefore split in two across
  their longest edge, again and again, until every piece's longest edge is at most ``L``:
  2.5 times the edge of an equilateral triangle of the median face area (a length scale that a mesh
  of long thin spikes does not inflate), raised by half while the pieces would exceed
  ``max(4 per face, 100,000)``.  The pieces of a face cover exactly that face (up to the rounding of
  the midpoints, ~1e-16 of the coordinates), so the closest point over its pieces is its closest
  point; each piece remembers its face.
- **Hierarchy.**  A binary tree of boxes built top-down: each node splits its pieces along the longest
  axis of their box centres at the plane, among 16 evenly spaced ones, of least surface-area cost
  (binned SAH, Wald 2007); leaves hold at most 4 pieces.  Inside a leaf a piece's own box is tested
  before the exact closest point.
- **Queries.**  Queries are processed in Morton order, in fixed chunks of 256 spread over the cores
  (numba ``prange``); inside a chunk the closest piece of the previous query starts as the best
  candidate, which gives a tight bound from the first node on.  The tree is descended nearer child
  first, skipping every node whose box is farther than the best distance so far.  On equal
  distances the first piece found wins, so the face reported is deterministic (fixed chunks) but is
  one of the tied faces, not a particular one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._numba import lane_count, lane_take, lane_walk, numba

#: Pieces per leaf of the hierarchy.
LEAF_SIZE = 4
#: Queries per chunk (a chunk reuses its previous closest piece as a first candidate).
CHUNK = 256
#: Longest piece edge as a multiple of the faces' length scale by area (see :func:`surface_index`).
PIECE_EDGE_FACTOR = 2.5
#: Most pieces per face on average before ``L`` is raised (a mesh this small may always have ``MIN_PIECE_BUDGET``).
MAX_PIECES_PER_FACE = 4.0
#: (100,000 rather than more: the JND-noise copy of bimba.off under a front light, 17,710 faces of which the
#: back-facing ones are spikes, got 191,072 pieces under 400,000 and 72,244 under 100,000: the build, serial,
#: fell from 0.46 s to 0.20 s and the 400,000 queries of its MRMS took 2 % longer; ``benchmarks/bench_apps.py``.)
MIN_PIECE_BUDGET = 100_000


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
def _closest_on_triangle(px, py, pz, a, b, c):
    """Closest point of triangle (a, b, c) ((3,) arrays) to p (Ericson 2005, §5.1.5)."""
    return _closest_xyz(px, py, pz, a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2])


# --------------------------------------------------------------------------- the hierarchy


@numba.njit(cache=True, nogil=True)
def _split_pass(tri, limit2, out, out_face, fill):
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


def _split_long_faces(tri: np.ndarray, max_edge: float, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Split triangles across their longest edge until every edge is <= ``max_edge``.

    Returns ``(pieces (p, 3, 3), face (p,))``; a face already short enough is one piece.  ``n`` is the
    number of pieces if already counted.
    """
    limit2 = float(max_edge) ** 2
    if n is None:
        n = _split_pass(tri, limit2, _NO_PIECES, _NO_FACES, False)
    out = np.empty((n, 3, 3))
    out_face = np.empty(n, dtype=np.int64)
    _split_pass(tri, limit2, out, out_face, True)
    return out, out_face


_NO_PIECES = np.empty((0, 3, 3))
_NO_FACES = np.empty(0, dtype=np.int64)


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """Insert two zero bits between the 10 low bits of ``x`` (uint64)."""
    x = x & np.uint64(0x3FF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x30000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x300F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x9249249)
    return x


def morton_codes(points: np.ndarray, origin: np.ndarray, extent: float) -> np.ndarray:
    """(n,) uint64 Morton codes of ``points`` on a 1024-cell grid over the cube ``origin + [0, extent]``."""
    q = np.clip(np.floor((points - origin) * (1024.0 / extent)), 0, 1023).astype(np.uint64)
    return _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))


#: Bins of the surface-area-heuristic split.
_BINS = 16


@numba.njit(cache=True, nogil=True)
def _build(plo, phi, leaf_size):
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


@numba.njit(parallel=True, cache=True)
def _query(points, order, pieces, piece_box, box, child, start, count, chunk, n_lanes):
    n = points.shape[0]
    dist2 = np.empty(n)
    piece = np.empty(n, dtype=np.int64)
    closest = np.empty((n, 3))
    n_chunks = (n + chunk - 1) // chunk
    taken = np.zeros(n_chunks, dtype=np.bool_)
    for lane in numba.prange(n_lanes):  # the chunks shared out as the lanes go (jnd._numba.lane_walk)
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
    return dist2, piece, closest


@dataclass(frozen=True, eq=False)
class SurfaceIndex:
    """A triangle mesh prepared for exact closest-point queries (build with :func:`surface_index`).

    Attributes
    ----------
    triangles : (m, 3, 3) float64, model units
        Corner positions of every face.
    pieces : (p, 3, 3) float64, model units
        The faces split so that no piece edge is longer than ``piece_edge``, in the order of the leaves.
    piece_lo, piece_hi : (p, 3) float64
        Boxes of the pieces.
    piece_face : (p,) int64
        The face each piece belongs to.
    piece_edge : float, model units
    node_lo, node_hi : (nodes, 3) float64
        Boxes of the tree's nodes (node 0 is the root).
    node_child : (nodes,) int64
        First child of each node (the second is the next node), -1 for a leaf.
    node_start, node_count : (nodes,) int64
        The pieces of each leaf.
    origin : (3,) float64, extent : float
        The cube of the Morton codes that order the queries.
    """

    triangles: np.ndarray
    pieces: np.ndarray
    piece_face: np.ndarray
    piece_lo: np.ndarray
    piece_hi: np.ndarray
    piece_edge: float
    node_lo: np.ndarray
    node_hi: np.ndarray
    node_child: np.ndarray
    node_start: np.ndarray
    node_count: np.ndarray
    origin: np.ndarray
    extent: float

    def __post_init__(self) -> None:
        # Contiguous rows for the query kernel: a piece's 9 coordinates, a box's lo then hi.
        object.__setattr__(self, "_flat_pieces", np.ascontiguousarray(self.pieces.reshape(-1, 9)))
        object.__setattr__(self, "_piece_box", np.ascontiguousarray(np.hstack([self.piece_lo, self.piece_hi])))
        object.__setattr__(self, "_node_box", np.ascontiguousarray(np.hstack([self.node_lo, self.node_hi])))

    def closest_points(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact closest surface points.

        Parameters
        ----------
        points : (q, 3) float64, model units

        Returns
        -------
        distance : (q,) float64, model units
        face : (q,) int64
            Index of the face the closest point lies on (one of them on ties; see the module docstring).
        closest : (q, 3) float64, model units
        """
        p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if p.shape[0] == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        if not np.all(np.isfinite(p)):
            raise ValueError("points: must be finite")
        order = np.argsort(morton_codes(p, self.origin, self.extent), kind="stable")
        d2, piece, closest = _query(p, order, self._flat_pieces, self._piece_box, self._node_box,
                                    self.node_child,
                                    self.node_start, self.node_count, CHUNK, lane_count())
        return np.sqrt(d2), self.piece_face[piece], closest


def surface_index(vertices, faces, *, source: str = "<array>") -> SurfaceIndex:
    """Build the closest-point index of a triangle mesh (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float64, model units
    faces : (m, 3) int64
    """
    faces = np.asarray(faces, dtype=np.int64)
    if faces.shape[0] == 0:
        raise ValueError(f"{source}: the mesh has no faces")
    tri = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[faces])
    if not np.all(np.isfinite(tri)):
        raise ValueError(f"{source}: vertex coordinates must be finite")
    m = tri.shape[0]
    edge = np.sqrt(np.stack([np.sum((tri[:, (k + 1) % 3] - tri[:, k]) ** 2, axis=1) for k in range(3)], 1).max(1))
    lo_all, hi_all = tri.reshape(-1, 3).min(axis=0), tri.reshape(-1, 3).max(axis=0)
    extent = float(np.max(hi_all - lo_all))
    if not extent > 0:
        extent = 1.0
    # The length scale of the faces by area: the edge of an equilateral triangle of the median area
    # (for a mesh of needles it is their width-weighted size, not their length).
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    target = PIECE_EDGE_FACTOR * float(np.sqrt(4.0 * np.median(area) / np.sqrt(3.0)))
    if not target > 0:
        target = float(np.median(edge)) if np.median(edge) > 0 else extent / 1024.0
    max_pieces = max(MAX_PIECES_PER_FACE * m, MIN_PIECE_BUDGET)
    while True:
        n_pieces = _split_pass(tri, target * target, _NO_PIECES, _NO_FACES, False)
        if n_pieces <= max_pieces or target >= extent:
            break
        target *= 1.5
    pieces, piece_face = _split_long_faces(tri, target, n_pieces)
    plo, phi = pieces.min(axis=1), pieces.max(axis=1)
    # Morton order first, so that the nodes of the build read nearby memory.
    pre = np.argsort(morton_codes(0.5 * (plo + phi), lo_all, extent), kind="stable")
    pieces, piece_face, plo, phi = pieces[pre], piece_face[pre], plo[pre], phi[pre]
    order, node_lo, node_hi, child, start, count = _build(plo, phi, LEAF_SIZE)
    return SurfaceIndex(
        triangles=tri, pieces=np.ascontiguousarray(pieces[order]), piece_face=np.ascontiguousarray(piece_face[order]),
        piece_lo=np.ascontiguousarray(plo[order]), piece_hi=np.ascontiguousarray(phi[order]), piece_edge=float(target),
        node_lo=node_lo, node_hi=node_hi, node_child=child, node_start=start, node_count=count,
        origin=lo_all, extent=extent,
    )
