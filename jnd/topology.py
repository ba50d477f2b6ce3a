"""Mesh topology for the JND model: merged vertices, face pairs, and the pairs each vertex affects.

A *face pair* is two triangles sharing an interior manifold edge (paper §3.1).  We store it as four
vertex indices ``(e0, e1, a, b)``: face A is ``(e0, e1, a)`` and face B is ``(e1, e0, b)`` in the
mesh's winding order, so that ``e0 -> e1`` is the shared edge as face A traverses it, and ``a``,
``b`` are the vertices opposite the shared edge (their distance is one cycle of the pattern, §3.2).

Displacing a vertex changes the pairs it belongs to (paper Fig. 8):

- pairs across the edges *incident* to it (role ``e0`` or ``e1``): both normals change, the
  frequency does not;
- pairs across the edges of its 1-ring *opposite* it (role ``a`` or ``b``): one normal changes, and
  the frequency changes because the vertex is one end of the cycle (Eq. 10).

Choices the paper leaves open, made here:

- Vertices at the same position are merged for adjacency (STL files and meshes with seams store
  copies), and results are mapped back to every copy.
- Degenerate faces (area below ``(1e-10 * diagonal)**2 / 2``, or a repeated index after merging)
  are left out: they have no normal.  Edges of a degenerate face form no pair.
- Boundary edges (one face), non-manifold edges (more than two faces) and edges whose two faces are
  inconsistently oriented (both traverse the edge the same way) form no pair: their contrast is
  undefined or depends on an orientation the file does not give.  Each kind is counted.
- Vertex normals (the default displacement direction) are area-weighted means of the face normals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._threads import concurrently
from .errors import MeshError
from .mesh import Mesh

#: Rows per block where a computation over face pairs is done in blocks (bounded temporaries).
_CHUNK = 1 << 16

#: Roles of a vertex in a face pair, as stored in :attr:`Topology.vertex_role`.
ROLE_E0, ROLE_E1, ROLE_A, ROLE_B = 0, 1, 2, 3


@dataclass(frozen=True, eq=False)
class Topology:
    """Adjacency of a mesh as the JND model needs it (build with :func:`build_topology`).

    Attributes
    ----------
    positions : (nu, 3) float64
        Merged vertex positions (referenced vertices only).
    file_to_merged : (n,) int64
        For every vertex of the input file, its merged index, or -1 if no face references it.
    faces : (m, 3) int64
        Non-degenerate faces, merged indices.
    face_normals : (m, 3) float64
        Unit normals of ``faces`` (right-hand rule on the winding; a property computed on first use).
    pairs : (p, 4) int32
        Face pairs ``(e0, e1, a, b)`` (merged vertex indices; int32 halves the largest per-pair arrays).
    vertex_normals : (nu, 3) float64
        Area-weighted vertex normals; ``(0, 0, 0)`` for a vertex with no non-degenerate face.
    vertex_ptr (int64), vertex_pair (int32), vertex_role (int8: ``ROLE_E0``... ``ROLE_B``) : arrays
        CSR lists: the pairs affected by merged vertex ``v`` are
        ``vertex_pair[vertex_ptr[v]:vertex_ptr[v+1]]`` with the vertex's role in each.
    alpha_bar : (nu,) float64, radians
        ``pi/2 -`` the mean angle between the vertex normal and its faces' normals (light-independent mode).
    reference_neighbour : (nu,) int64
        A neighbour of each vertex (lowest merged index), -1 if none; it fixes the azimuth origin of
        the light-independent lights and the tangent directions, intrinsically to the mesh.
    counts : dict of int
        ``unreferenced_vertices``, ``merged_vertices``, ``degenerate_faces``, ``boundary_edges``,
        ``nonmanifold_edges``, ``inconsistent_edges``, ``folded_pairs``, ``pairs``.
    """

    positions: np.ndarray
    file_to_merged: np.ndarray
    faces: np.ndarray
    pairs: np.ndarray
    vertex_normals: np.ndarray
    vertex_ptr: np.ndarray
    vertex_pair: np.ndarray
    vertex_role: np.ndarray
    alpha_bar: np.ndarray
    reference_neighbour: np.ndarray
    counts: dict = field(default_factory=dict)

    @property
    def face_normals(self) -> np.ndarray:
        """(m, 3) float64 unit normals of ``faces``, computed on first use and kept (the profile never
        reads them, so the build does not keep its own: 2.2 MiB on horse.ply); the build's numbers."""
        cached = self.__dict__.get("_face_normals")
        if cached is None:
            cached = face_normals(self.positions, self.faces)
            self.__dict__["_face_normals"] = cached
        return cached

    @property
    def n_vertices(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_pairs(self) -> int:
        return int(self.pairs.shape[0])

    def diagonal(self) -> float:
        lo, hi = self.bounds()
        return float(np.linalg.norm(hi - lo))

    def bounds(self) -> np.ndarray:
        """(2, 3) float64: min and max of ``positions`` (computed once)."""
        return _cached_bounds(self, self.positions)

    def pair_normals(self, positions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Unit normals ``(nA, nB)`` of every pair's two faces ((p, 3) each), for ``positions`` (default: the mesh's)."""
        pos = self.positions if positions is None else positions
        pairs = self.pairs
        na = np.empty((pairs.shape[0], 3))
        nb = np.empty((pairs.shape[0], 3))
        for s in range(0, pairs.shape[0], _CHUNK):  # blocks: temporaries of a few MiB whatever the mesh
            p = pairs[s:s + _CHUNK]
            e0, e1 = pos[p[:, 0]], pos[p[:, 1]]
            d = e1 - e0
            na[s:s + _CHUNK] = _cross(d, pos[p[:, 2]] - e0)
            nb[s:s + _CHUNK] = _cross(-d, pos[p[:, 3]] - e1)
            _normalise_in_place(na[s:s + _CHUNK])  # row by row: the same numbers as over the whole array
            _normalise_in_place(nb[s:s + _CHUNK])
        return na, nb

    def to_file_order(self, values: np.ndarray, fill=np.nan) -> np.ndarray:
        """Map per-merged-vertex values (nu, ...) to the input file's vertices (n, ...); unreferenced get ``fill``."""
        values = np.asarray(values)
        out = np.full((self.file_to_merged.shape[0],) + values.shape[1:], fill, dtype=np.result_type(values, type(fill)))
        ok = self.file_to_merged >= 0
        out[ok] = values[self.file_to_merged[ok]]
        return out

    def summary(self) -> str:
        c = self.counts
        parts = [f"{self.n_vertices} vertices", f"{c['pairs']} face pairs"]
        for key, label in (
            ("unreferenced_vertices", "unreferenced vertices (NaN)"),
            ("merged_vertices", "duplicate vertices merged"),
            ("degenerate_faces", "degenerate faces skipped"),
            ("boundary_edges", "boundary edges"),
            ("nonmanifold_edges", "non-manifold edges skipped"),
            ("inconsistent_edges", "inconsistently oriented edges skipped"),
            ("folded_pairs", "folded face pairs skipped"),
        ):
            if c.get(key):
                parts.append(f"{c[key]} {label}")
        return ", ".join(parts)


def _normalise(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, v / n, 0.0)


def _normalise_in_place(v: np.ndarray) -> np.ndarray:
    """:func:`_normalise` of (n, 3) ``v`` overwriting it (the same values, without the temporaries)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        v /= n
    v[n[:, 0] == 0] = 0.0
    return v


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of (n, 3) arrays, the same arithmetic (``a1 * b2 - a2 * b1``...) without its overhead."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.multiply(a1, b2, out=out[..., 0])
    out[..., 0] -= a2 * b1
    np.multiply(a2, b0, out=out[..., 1])
    out[..., 1] -= a0 * b2
    np.multiply(a0, b1, out=out[..., 2])
    out[..., 2] -= a1 * b0
    return out


def face_normals(vertices, faces) -> np.ndarray:
    """Unit normals of triangles by the right-hand rule on their winding ((m, 3); zero for zero-area faces)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p0 = v[f[:, 0]]
    n = _cross(v[f[:, 1]] - p0, v[f[:, 2]] - p0)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= length
    n[~(length[:, 0] > 0)] = 0.0  # as _normalise: zero (and NaN) lengths give zero normals
    return n


def area_weighted_vertex_normals(vertices, faces) -> np.ndarray:
    """Unit vertex normals, the area-weighted mean of the face normals ((n, 3); zero where no face)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p0 = v[f[:, 0]]
    cross = _cross(v[f[:, 1]] - p0, v[f[:, 2]] - p0)
    return _normalise(_corner_sums(f, cross, v.shape[0]))


def _corner_sums(faces: np.ndarray, face_values: np.ndarray, n: int) -> np.ndarray:
    """For every vertex, the sum of ``face_values`` ((m, 3)) over the faces it is a corner of ((n, 3)).

    One ``bincount`` per coordinate over the corners taken column by column (all first corners,
    then all second, then all third), which adds in the same order as ``np.add.at`` column by column.
    """
    corners = faces.T.ravel()
    out = np.empty((n, 3))
    for k in range(3):
        out[:, k] = np.bincount(corners, weights=np.tile(face_values[:, k], 3), minlength=n)
    return out


def sort_keys(keys: np.ndarray, key_bound: int) -> np.ndarray:
    """Stable argsort of non-negative int64 ``keys`` (all below ``key_bound``).

    When a key and an index fit in 63 bits together, ``key << b | index`` is sorted with one
    ``np.sort`` (several times faster than ``np.argsort``) and the indices are read back; equal
    keys keep their order, as in a stable sort.  Otherwise ``np.argsort(kind="stable")``.
    """
    n = keys.size
    shift = max(int(n - 1).bit_length(), 1)
    if n and int(key_bound - 1).bit_length() + shift <= 63:
        packed = keys.astype(np.int64, copy=True)
        packed <<= shift
        packed |= np.arange(n, dtype=np.int64)
        packed.sort()
        packed &= (1 << shift) - 1  # in place: one array of n int64 besides the keys
        return packed
    return np.argsort(keys, kind="stable")


def _sort_keys_in_place(keys: np.ndarray, key_bound: int) -> np.ndarray:
    """:func:`sort_keys` of ``keys``, overwriting them (the caller's own copy): the same order without a
    second array of n int64 (the indices are or-ed in by blocks)."""
    n = keys.size
    shift = max(int(n - 1).bit_length(), 1)
    if n and int(key_bound - 1).bit_length() + shift <= 63:
        keys <<= shift
        for s in range(0, n, _CHUNK):
            keys[s:s + _CHUNK] |= np.arange(s, min(s + _CHUNK, n), dtype=np.int64)
        keys.sort()
        keys &= (1 << shift) - 1
        return keys
    return np.argsort(keys, kind="stable")


def _sorted_keys(keys: np.ndarray, key_bound: int) -> tuple[np.ndarray, np.ndarray]:
    """``(keys[order], order)`` with ``order`` the stable argsort of int64 ``keys`` (see :func:`sort_keys`);
    ``keys`` itself is overwritten."""
    n = keys.size
    shift = max(int(n - 1).bit_length(), 1)
    if n and int(key_bound - 1).bit_length() + shift <= 63:
        packed = keys
        packed <<= shift
        packed |= np.arange(n, dtype=np.int64)
        packed.sort()
        order = packed & ((1 << shift) - 1)
        packed >>= shift
        return packed, order
    order = np.argsort(keys, kind="stable")
    return keys[order], order


@dataclass(frozen=True, eq=False)
class EdgeMap:
    """Half-edges of a triangle list grouped by undirected edge (:func:`edge_map`).

    Half-edge ``h = 3 * face + k`` goes from corner ``k`` to corner ``k + 1`` of ``face``.
    ``order`` lists the half-edges sorted by edge (ties in half-edge order); the half-edges of edge
    ``e`` are ``order[start[e]:start[e] + count[e]]``; edges are sorted by ``min * n + max`` of their
    two vertices.
    """

    u: np.ndarray       # (3m,) int64 tail of each half-edge
    v: np.ndarray       # (3m,) int64 head
    order: np.ndarray   # (3m,) int64
    start: np.ndarray   # (e,) int64
    count: np.ndarray   # (e,) int64
    keys: np.ndarray    # (e,) int64 ``min * n + max`` of each edge, increasing
    n_vertices: int


def edge_map(faces: np.ndarray, n_vertices: int) -> EdgeMap:
    """Group the half-edges of ``faces`` ((m, 3) int64, indices < ``n_vertices``) by undirected edge."""
    f = np.asarray(faces, dtype=np.int64)
    u = f.ravel()
    v = np.roll(f, -1, axis=1).ravel()
    nu = max(int(n_vertices), 1)
    key = np.minimum(u, v)
    key *= nu
    key += np.maximum(u, v)
    sk, order = _sorted_keys(key, nu * nu)  # overwrites key
    if sk.size:
        start = np.flatnonzero(np.concatenate(([True], sk[1:] != sk[:-1])))
    else:
        start = np.zeros(0, dtype=np.int64)
    count = np.diff(np.append(start, sk.size))
    return EdgeMap(u=u, v=v, order=order, start=start, count=count, keys=sk[start], n_vertices=nu)


@dataclass(frozen=True, eq=False)
class EdgePairing:
    """Result of :func:`pair_faces`: the face pairs of a triangle list and its edge counts."""

    pairs: np.ndarray          # (p, 4) int64 (e0, e1, a, b)
    pair_faces: np.ndarray | None  # (p, 2) int64 indices of face A and face B (None: not asked for)
    boundary_edges: int
    nonmanifold_edges: int
    inconsistent_edges: int
    folded_pairs: int


def pair_faces(faces, n_vertices: int | None = None) -> EdgePairing:
    """Face pairs across the interior, manifold, consistently oriented edges of a triangle list.

    Parameters
    ----------
    faces : (m, 3) int
        Triangles (no degenerate ones: a repeated index makes a bogus edge).
    n_vertices : int, optional
        Number of vertices (default ``faces.max() + 1``).
    """
    f = np.asarray(faces, dtype=np.int64)
    m = f.shape[0]
    nu = int(n_vertices) if n_vertices is not None else (int(f.max()) + 1 if m else 0)
    emap = edge_map(f, nu)
    return _pairing(emap, f)


#: Half-edge ``3f + k`` (corner k to k + 1 of face f) is opposite corner ``(k + 2) % 3``: ``3f + k + _TO_OPPOSITE_CORNER[k]``.
_TO_OPPOSITE_CORNER = np.array([2, -1, -1], dtype=np.int64)


def _pairing(emap: EdgeMap, f: np.ndarray, *, with_faces: bool = True) -> EdgePairing:
    u, order, start, count = emap.u, emap.order, emap.start, emap.count
    two = start[count == 2]
    h1, h2 = order[two], order[two + 1]
    # Two half-edges of one edge either run the same way (u equal) or opposite ways.
    consistent = u[h1] != u[h2]
    h1, h2 = h1[consistent], h2[consistent]
    flat = f.ravel()
    pairs = np.empty((h1.size, 4), dtype=np.int64)
    pairs[:, 0] = u[h1]
    pairs[:, 1] = emap.v[h1]
    pairs[:, 2] = flat[h1 + _TO_OPPOSITE_CORNER[h1 % 3]]  # the corner opposite each half-edge
    pairs[:, 3] = flat[h2 + _TO_OPPOSITE_CORNER[h2 % 3]]
    folded = pairs[:, 2] == pairs[:, 3]
    n_folded = int(folded.sum())
    if with_faces:
        pair_faces = np.empty((h1.size, 2), dtype=np.int64)
        pair_faces[:, 0] = h1 // 3
        pair_faces[:, 1] = h2 // 3
    else:
        pair_faces = None
    del h1, h2
    if n_folded:
        pairs = pairs[~folded]
        pair_faces = None if pair_faces is None else pair_faces[~folded]
    return EdgePairing(
        pairs=pairs,
        pair_faces=pair_faces,
        boundary_edges=int(np.sum(count == 1)),
        nonmanifold_edges=int(np.sum(count > 2)),
        inconsistent_edges=int(consistent.size - np.count_nonzero(consistent)),
        folded_pairs=n_folded,
    )


@dataclass(frozen=True, eq=False)
class VertexMerge:
    """Referenced vertices merged by position (:func:`merge_vertices`).

    Attributes
    ----------
    file_to_merged : (n,) int64
        Merged index of every file vertex, -1 for vertices no face references.
    positions : (nu, 3) float64
        One position per merged vertex, numbered in the order of its first copy in the file.
    n_referenced : int
        File vertices referenced by a face.
    """

    file_to_merged: np.ndarray
    positions: np.ndarray
    n_referenced: int

    @property
    def is_identity(self) -> bool:
        """Every file vertex referenced and none merged: merged indices are the file's, ``positions`` its vertices."""
        return self.n_referenced == self.file_to_merged.shape[0] == self.positions.shape[0]

    def bounds(self) -> np.ndarray:
        """(2, 3) float64: ``positions.min(axis=0)`` and ``max(axis=0)``, computed once (a copy is returned)."""
        return _cached_bounds(self, self.positions)


def _cached_bounds(owner, positions: np.ndarray) -> np.ndarray:
    """``np.stack([positions.min(axis=0), positions.max(axis=0)])``, kept in ``owner.__dict__`` (a frozen
    dataclass over immutable data); the orientation, the topology, the geometry check and the camera
    framing all ask for it."""
    b = owner.__dict__.get("_bounds")
    if b is None:
        b = np.stack([positions.min(axis=0), positions.max(axis=0)])
        owner.__dict__["_bounds"] = b
    return b.copy()


def merge_vertices(mesh: Mesh) -> VertexMerge:
    """Merge the referenced vertices of ``mesh`` that share a position (exact equality; -0.0 == 0.0).

    Merged vertices are numbered in the order of their first copy in the file, so a mesh without
    duplicate or unreferenced vertices keeps its own indices.  The result is computed once per
    :class:`~jnd.mesh.Mesh` (meshes are immutable) and shared by orientation and topology.
    """
    cached = mesh.__dict__.get("_vertex_merge")
    if cached is not None:
        return cached
    verts, faces = mesh.vertices, mesh.faces
    n_file = verts.shape[0]
    referenced = np.zeros(n_file, dtype=bool)
    referenced[faces.ravel()] = True
    ref_ids = np.flatnonzero(referenced)
    pts = verts[ref_ids]
    k = pts.shape[0]
    # Equal positions have equal hashes of their coordinates' bits: sort the hashes, and compare whole
    # rows only within runs of equal hashes (the duplicates, and rare collisions).  Each vertex gets
    # the first of its copies in the file (``rep``).
    rep = np.arange(k, dtype=np.int64)
    if k > 1:
        bits = (pts + 0.0).view(np.uint64)  # + 0.0 turns -0.0 into 0.0: equal positions, equal bits
        h = bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)
        h ^= bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)
        h ^= bits[:, 2] * np.uint64(0x165667B19E3779F9)
        del bits
        o = np.argsort(h)
        sh = h[o]
        eq = sh[1:] == sh[:-1]
        if eq.any():
            in_run = np.zeros(k, dtype=bool)
            in_run[1:] |= eq
            in_run[:-1] |= eq
            cand = o[in_run]
            sub = pts[cand]
            lo = np.lexsort((cand, sub[:, 2], sub[:, 1], sub[:, 0]))  # equal rows in file order
            srt = sub[lo]
            new = np.empty(cand.size, dtype=bool)
            new[0] = True
            np.any(srt[1:] != srt[:-1], axis=1, out=new[1:])
            group_first = cand[lo][new]
            rep[cand[lo]] = group_first[np.cumsum(new) - 1]
    first = rep == np.arange(k)
    rank = np.cumsum(first) - 1
    inverse = rank[rep]
    if k == n_file and first.all():  # nothing merged or unreferenced: the mesh's own (read-only) array
        positions = np.ascontiguousarray(verts, dtype=np.float64)
    else:
        positions = np.ascontiguousarray(pts[first], dtype=np.float64)
    del pts
    file_to_merged = np.full(n_file, -1, dtype=np.int64)
    file_to_merged[ref_ids] = inverse
    result = VertexMerge(file_to_merged=file_to_merged, positions=positions, n_referenced=int(k))
    mesh.__dict__["_vertex_merge"] = result
    return result


def _pairs_and_incidence(emap: EdgeMap | None, gfaces: np.ndarray, nu: int, source) -> tuple:
    """The face pairs of faces ``gfaces`` (merged indices, ``nu`` vertices; ``emap`` their edge map, or None to build
    it) and their incidence: ``(pairs (p, 4) int32, pairing counts, reference_neighbour, vertex_ptr, vertex_pair,
    vertex_role)`` (see :class:`Topology`)."""
    if emap is None:
        emap = edge_map(gfaces, nu)
    pairing = _pairing(emap, gfaces, with_faces=False)
    n_pairs = pairing.pairs.shape[0]
    if 4 * n_pairs >= 2**31:  # 536 million pairs: far beyond the memory limit (jnd.profiler.MEMORY_LIMIT_BYTES)
        raise MeshError(f"{source}: {n_pairs} face pairs; at most {2**31 // 4 - 1} can be indexed")
    pairs = pairing.pairs.astype(np.int32)  # vertex indices < nu < 2**31

    # Lowest-index neighbour of each vertex, from the edges (lo, hi) sorted by lo then hi: a vertex's
    # lowest higher neighbour is the hi of its first edge as lo; lower neighbours come through minimum.at.
    ref = np.full(nu, np.iinfo(np.int64).max, dtype=np.int64)
    if emap.keys.size:
        lo, hi = np.divmod(emap.keys, max(emap.n_vertices, 1))
        head = np.concatenate(([True], lo[1:] != lo[:-1]))
        ref[lo[head]] = hi[head]
        np.minimum.at(ref, hi, lo)
        del lo, hi, head
    ref[ref == np.iinfo(np.int64).max] = -1

    # Vertex -> pairs incidence (each pair affects its four vertices), role-major within a vertex.
    inc_vertex = pairing.pairs.T.ravel()  # role-major: all e0, then e1, a, b (a copy, sorted in place below)
    pairing_counts = {key: getattr(pairing, key) for key in
                      ("boundary_edges", "nonmanifold_edges", "inconsistent_edges", "folded_pairs")}
    del pairing
    vertex_ptr = np.zeros(nu + 1, dtype=np.int64)
    np.cumsum(np.bincount(inc_vertex, minlength=nu), out=vertex_ptr[1:])
    incidence = _sort_keys_in_place(inc_vertex, max(nu, 1))  # incidence index = role * n_pairs + pair
    del inc_vertex
    if n_pairs:
        vertex_role = (incidence // n_pairs).astype(np.int8)
        np.remainder(incidence, n_pairs, out=incidence)  # = incidence - role * n_pairs (non-negative)
    else:
        vertex_role = np.zeros(0, dtype=np.int8)
    vertex_pair = incidence.astype(np.int32)  # < n_pairs < 2**29 (checked above)
    return pairs, pairing_counts, ref, vertex_ptr, vertex_pair, vertex_role


def _normals_and_alpha_bar(gfaces: np.ndarray, gcross: np.ndarray, garea2: np.ndarray, nu: int) -> tuple:
    """``(vertex_normals (nu, 3), alpha_bar (nu,))`` of faces ``gfaces`` from their cross products ``gcross``
    (overwritten) and their lengths ``garea2``: area-weighted unit vertex normals, and pi/2 - the mean angle between
    a vertex's normal and its faces' normals (pi/2 without a face)."""
    # the vertex normals from the unnormalised cross products, then the unit face normals in place: gcross / garea2,
    # the same numbers without another (m, 3) array (Topology.face_normals recomputes them if asked)
    vertex_normals = _normalise(_corner_sums(gfaces, gcross, nu))
    m = gfaces.shape[0]
    for s in range(0, m, _CHUNK):
        gcross[s:s + _CHUNK] /= garea2[s:s + _CHUNK, None]
    unit_face_normals = gcross
    corner_v = gfaces.ravel()
    cosang = np.empty((m, 3))
    for s in range(0, m, _CHUNK):
        g, u = gfaces[s:s + _CHUNK], unit_face_normals[s:s + _CHUNK]
        for k in range(3):  # the corners face by face, as gfaces.ravel() lists them
            cosang[s:s + _CHUNK, k] = np.sum(vertex_normals[g[:, k]] * u, axis=1)
    cosang = cosang.ravel()
    np.clip(cosang, -1.0, 1.0, out=cosang)
    np.arccos(cosang, out=cosang)
    ang_sum = np.bincount(corner_v, weights=cosang, minlength=nu)
    del cosang
    deg = np.bincount(corner_v, minlength=nu)
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha_bar = np.where(deg > 0, np.pi / 2 - ang_sum / np.maximum(deg, 1), np.pi / 2)
    return vertex_normals, alpha_bar


def build_topology(mesh: Mesh) -> Topology:
    """Merge duplicate vertices, drop degenerate faces, and build the face pairs and vertex incidence.

    Vectorised throughout: edges and incidences are grouped by sorting integer keys
    (:func:`sort_keys`), per-vertex sums are bincounts; per-face and per-pair arithmetic runs in
    blocks of rows, so temporaries stay a few MiB whatever the mesh.  The result is computed once
    per :class:`~jnd.mesh.Mesh` (meshes are immutable): a second call returns the same object.
    """
    cached_topology = mesh.__dict__.get("_topology")
    if cached_topology is not None:
        return cached_topology
    merge = merge_vertices(mesh)
    file_to_merged, positions = merge.file_to_merged, merge.positions
    n_file = file_to_merged.shape[0]
    nu = positions.shape[0]
    # Every file vertex referenced and none merged: merged indices are the file's, the faces are the mesh's.
    identity = merge.is_identity
    mfaces = mesh.faces if identity else file_to_merged[mesh.faces]
    m_all = mfaces.shape[0]

    # Degenerate faces (the cross product and its norm row by row, in blocks).
    if nu:
        lo, hi = merge.bounds()
        diag = float(np.linalg.norm(hi - lo))
    else:
        diag = 0.0
    cross = np.empty((m_all, 3))
    double_area = np.empty(m_all)
    for s in range(0, m_all, _CHUNK):
        f = mfaces[s:s + _CHUNK]
        p0 = positions[f[:, 0]]
        c = np.cross(positions[f[:, 1]] - p0, positions[f[:, 2]] - p0)
        cross[s:s + _CHUNK] = c
        double_area[s:s + _CHUNK] = np.linalg.norm(c, axis=1)
    repeated = (mfaces[:, 0] == mfaces[:, 1]) | (mfaces[:, 1] == mfaces[:, 2]) | (mfaces[:, 0] == mfaces[:, 2])
    degenerate = repeated | (double_area <= (1e-10 * diag) ** 2)
    good = ~degenerate
    all_good = bool(good.all())
    gfaces = mfaces if all_good else mfaces[good]
    gcross = cross if all_good else cross[good]
    garea2 = double_area if all_good else double_area[good]
    del cross, double_area

    cached = mesh.__dict__.pop("_edge_map_valid", None)  # from jnd.orientation (faces without repeated indices); used once
    emap = cached if cached is not None and np.array_equal(degenerate, repeated) else None  # None: built below
    del cached, repeated, good
    # The face pairs with the vertex incidence, and the vertex normals with each vertex's alpha_bar: independent, so
    # at once (jnd._threads).
    (pairs, pairing_counts, ref, vertex_ptr, vertex_pair, vertex_role), (vertex_normals, alpha_bar) = concurrently(
        lambda: _pairs_and_incidence(emap, gfaces, nu, mesh.source),
        lambda: _normals_and_alpha_bar(gfaces, gcross, garea2, nu))
    del emap, gcross, garea2

    counts = {
        "unreferenced_vertices": int(n_file - merge.n_referenced),
        "merged_vertices": int(merge.n_referenced - nu),
        "degenerate_faces": int(degenerate.sum()),
        **pairing_counts,
        "pairs": int(pairs.shape[0]),
    }
    topology = Topology(
        positions=positions,
        file_to_merged=file_to_merged,
        faces=np.ascontiguousarray(gfaces),
        pairs=pairs,
        vertex_normals=vertex_normals,
        vertex_ptr=vertex_ptr,
        vertex_pair=vertex_pair,
        vertex_role=vertex_role,
        alpha_bar=alpha_bar,
        reference_neighbour=ref,
        counts=counts,
    )
    if "_bounds" in merge.__dict__:
        topology.__dict__["_bounds"] = merge.__dict__["_bounds"]  # the same positions
    mesh.__dict__["_topology"] = topology
    return topology
