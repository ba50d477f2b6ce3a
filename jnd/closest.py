"""Exact closest points on a triangle mesh: a bounding-volume hierarchy over small pieces of the faces.

``SurfaceIndex.closest_points(points)`` returns, for every query point, the exact Euclidean
distance to the closest point of the closest face (Ericson, *Real-Time Collision Detection*,
§5.1.5, for one triangle), that face and that point.  It is the minimum over all faces, not an
approximation from vertices or centroids.  The time per query does not grow with the distance to
the surface, which matters for MRMS between meshes far apart (a noisy copy whose back-facing
vertices got the search bound, about 10 % of the diagonal).

How (choices made here; the compiled loops are :mod:`jnd.surface_kernels`):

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
  (numba ``prange``, or forked workers with the ahead-of-time build of :mod:`jnd._aot`); inside a chunk
  the closest piece of the previous query starts as the best candidate, which gives a tight bound from the first node on.  The tree is descended nearer child
  first, skipping every node whose box is farther than the best distance so far.  On equal
  distances the first piece found wins, so the face reported is deterministic (fixed chunks) but is
  one of the tied faces, not a particular one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _aot

#: Pieces per leaf of the hierarchy.
LEAF_SIZE = 4
#: Queries per chunk (a chunk reuses its previous closest piece as a first candidate).
CHUNK = 256
#: The ahead-of-time queries fork a worker for every this many chunks at most (forking costs 1-4 ms, a chunk of
#: 256 queries 0.05-0.5 ms; :func:`jnd._aot.run_lanes`).
MIN_CHUNKS_PER_WORKER = 32
#: Longest piece edge as a multiple of the faces' length scale by area (see :func:`surface_index`).
PIECE_EDGE_FACTOR = 2.5
#: Most pieces per face on average before ``L`` is raised (a mesh this small may always have ``MIN_PIECE_BUDGET``).
MAX_PIECES_PER_FACE = 4.0
#: (100,000 rather than more: the JND-noise copy of bimba.off under a front light, 17,710 faces of which the
#: back-facing ones are spikes, got 191,072 pieces under 400,000 and 72,244 under 100,000: the build, serial,
#: fell from 0.46 s to 0.20 s and the 400,000 queries of its MRMS took 2 % longer; ``benchmarks/bench_apps.py``.)
MIN_PIECE_BUDGET = 100_000


# --------------------------------------------------------------------------- the pieces and the hierarchy


def _split_long_faces(tri: np.ndarray, max_edge: float, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Split triangles across their longest edge until every edge is <= ``max_edge``.

    Returns ``(pieces (p, 3, 3), face (p,))``; a face already short enough is one piece.  ``n`` is the
    number of pieces if already counted.
    """
    limit2 = float(max_edge) ** 2
    if n is None:
        n = _aot.function("split_pass")(tri, limit2, _NO_PIECES, _NO_FACES, False)
    out = np.empty((n, 3, 3))
    out_face = np.empty(n, dtype=np.int64)
    _aot.function("split_pass")(tri, limit2, out, out_face, True)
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
        d2, piece, closest = _query(p, order, self._flat_pieces, self._piece_box, self._node_box, self.node_child,
                                    self.node_start, self.node_count, CHUNK)
        return np.sqrt(d2), self.piece_face[piece], closest


def _query(*args):
    """:func:`jnd.surface_kernels.query` of ``args`` (every argument but the lane count): the ahead-of-time lanes in
    forked processes where they are built (:mod:`jnd._aot`), else numba's parallel loop; the same results."""
    from . import _forked

    n, chunk = args[0].shape[0], args[-1]
    if _aot.entry("query_lanes") is not None:
        closest = _forked.shared_empty(3 * n, np.float64).reshape(n, 3)
        outputs = (_forked.shared_empty(n, np.float64), _forked.shared_empty(n, np.int64), closest)
        if _aot.run_lanes("query_lanes", (n + chunk - 1) // chunk, outputs, args,
                          min_blocks_per_worker=MIN_CHUNKS_PER_WORKER):
            return outputs[0], outputs[1], closest.copy()  # returned to the caller: not shared with later forks
    from ._numba import lane_count
    from .surface_kernels import query

    return query(*args, lane_count())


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
        n_pieces = _aot.function("split_pass")(tri, target * target, _NO_PIECES, _NO_FACES, False)
        if n_pieces <= max_pieces or target >= extent:
            break
        target *= 1.5
    pieces, piece_face = _split_long_faces(tri, target, n_pieces)
    plo, phi = pieces.min(axis=1), pieces.max(axis=1)
    # Morton order first, so that the nodes of the build read nearby memory.
    pre = np.argsort(morton_codes(0.5 * (plo + phi), lo_all, extent), kind="stable")
    pieces, piece_face, plo, phi = pieces[pre], piece_face[pre], plo[pre], phi[pre]
    order, node_lo, node_hi, child, start, count = _aot.function("build")(plo, phi, LEAF_SIZE)
    return SurfaceIndex(
        triangles=tri, pieces=np.ascontiguousarray(pieces[order]), piece_face=np.ascontiguousarray(piece_face[order]),
        piece_lo=np.ascontiguousarray(plo[order]), piece_hi=np.ascontiguousarray(phi[order]), piece_edge=float(target),
        node_lo=node_lo, node_hi=node_hi, node_child=child, node_start=start, node_count=count,
        origin=lo_all, extent=extent,
    )
