"""The mesh being simplified: positions, faces and per-vertex face lists that edge collapses edit in place.

Everything here is plain arrays so that the compiled steps (:mod:`.selection`, :mod:`.apply`,
:mod:`.edge_jnd`) can read and change them without copies.  Vertex and face indices never change
during a simplification: a collapse of ``(a, b)`` keeps ``a`` (moved to the new position), marks
``b`` dead, kills the edge's two faces and rewrites ``b`` as ``a`` in the others.  The output is
indexed like the surviving vertices in their input order, so a vertex's lowest-index neighbour (the
azimuth origin of its light-independent lights, :mod:`jnd.topology`) is the same in the output as
here.

Half-edges are face slots: slot ``(f, k)`` runs from ``faces[f, k]`` to ``faces[f, (k + 1) % 3]``.
An undirected edge is *canonical* in the slot whose start has the lower index; its other slot is
its *twin*.  Per slot the state keeps the JND of the slot's start along the slot (towards its end), or an upper
bound of it that proves the edge visible, the vertex stamp it was computed at, and the last cost of
the edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numba import numba
from ..mesh import Mesh
from ..topology import Topology


@dataclass(eq=False)
class MeshState:
    """Mutable arrays of a mesh under simplification (see the module docstring).

    Attributes
    ----------
    pos : (n, 3) float64, model units
    faces : (m, 3) int64
    face_alive : (m,) bool
    vf_start, vf_count : (n,) int64
        Faces around vertex ``v``: ``pool[vf_start[v]:vf_start[v] + vf_count[v]]`` (unordered).
    pool : (P,) int64
    pool_end : (1,) int64
        First free entry of ``pool``.
    interior : (n,) bool
        Not on a boundary: only edges between interior vertices are collapsed.
    normals0 : (n, 3) float64
        Vertex normals of the input mesh (the flip test compares against them).
    alive : (n,) bool
    stamp : (n,) int64
        Bumped whenever a collapse changes what the vertex's JNDs depend on.
    he_jnd : (m, 3) float64, model units
        JND of the slot's start along the slot.
    he_stamp : (m, 3) int64
        ``stamp`` of the slot's start when ``he_jnd`` was computed (-1: never).
    he_cost : (m, 3) float64
        Last cost (Eq. 15) computed for the slot's edge (stored on both slots of the edge).
    he_pending : (m, 3) int64
        1 while the slot's JND is requested and not yet delivered, -1 otherwise.
    he_exact : (m, 3) bool
        True: ``he_jnd`` is the search's JND.  False (a current stamp): ``he_jnd`` is a displacement
        shown visible, so the JND is below it (:meth:`.edge_jnd.EdgeJnd.compute`'s ``test_at``); it
        proves the edge visible while ``1 - (he_jnd + he_jnd of the twin) / L > 0``.
    """

    pos: np.ndarray
    faces: np.ndarray
    face_alive: np.ndarray
    vf_start: np.ndarray
    vf_count: np.ndarray
    pool: np.ndarray
    pool_end: np.ndarray
    interior: np.ndarray
    normals0: np.ndarray
    alive: np.ndarray
    stamp: np.ndarray
    he_jnd: np.ndarray
    he_stamp: np.ndarray
    he_cost: np.ndarray
    he_pending: np.ndarray
    he_exact: np.ndarray

    @classmethod
    def from_topology(cls, topology: Topology, interior: np.ndarray) -> "MeshState":
        """The state of a merged, validated mesh (``topology.faces`` are its faces)."""
        pos = np.ascontiguousarray(topology.positions, dtype=np.float64).copy()
        faces = np.ascontiguousarray(topology.faces, dtype=np.int64).copy()
        n, m = pos.shape[0], faces.shape[0]
        flat = faces.ravel()
        count = np.bincount(flat, minlength=n).astype(np.int64)
        start = np.zeros(n, dtype=np.int64)
        np.cumsum(count[:-1], out=start[1:])
        pool = np.zeros(2 * 3 * m + 64, dtype=np.int64)
        pool[: 3 * m] = np.argsort(flat, kind="stable") // 3
        alive = np.zeros(n, dtype=bool)
        alive[flat] = True
        return cls(
            pos=pos, faces=faces, face_alive=np.ones(m, dtype=bool), vf_start=start, vf_count=count, pool=pool,
            pool_end=np.array([3 * m], dtype=np.int64), interior=np.ascontiguousarray(interior, dtype=bool),
            normals0=np.ascontiguousarray(topology.vertex_normals, dtype=np.float64), alive=alive,
            stamp=np.zeros(n, dtype=np.int64), he_jnd=np.full((m, 3), np.nan), he_stamp=np.full((m, 3), -1, np.int64),
            he_cost=np.full((m, 3), np.inf), he_pending=np.full((m, 3), -1, np.int64),
            he_exact=np.ones((m, 3), dtype=bool),
        )

    @property
    def n_alive(self) -> int:
        return int(self.alive.sum())

    def mesh(self, source: str) -> tuple[Mesh, np.ndarray]:
        """The current mesh (surviving vertices in input order) and, per output vertex, its merged input index."""
        faces = self.faces[self.face_alive]
        ids = np.flatnonzero(self.alive)
        local = np.full(self.pos.shape[0], -1, dtype=np.int64)
        local[ids] = np.arange(ids.size)
        return Mesh(self.pos[ids], local[faces], source), ids

    def arrays(self) -> tuple:
        """The arrays in the order the compiled functions take them (``MESH`` in their signatures)."""
        return (self.pos, self.faces, self.face_alive, self.vf_start, self.vf_count, self.pool, self.pool_end)


# --------------------------------------------------------------------------- compiled helpers


@numba.njit(cache=True, inline="always")
def cross(a0, a1, a2, b0, b1, b2):
    """numpy's cross product of two 3-vectors, term by term (the same numbers as ``np.cross``)."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True, inline="always")
def has_vertex(faces, f, x):
    return faces[f, 0] == x or faces[f, 1] == x or faces[f, 2] == x


@numba.njit(cache=True, inline="always")
def corner(faces, f, x):
    """Position (0, 1, 2) of vertex ``x`` in face ``f``; -1 if absent."""
    for k in range(3):
        if faces[f, k] == x:
            return k
    return -1


@numba.njit(cache=True)
def twin(faces, vf_start, vf_count, pool, f, k):
    """The slot ``(g, kg)`` running opposite to slot ``(f, k)``; ``(-1, -1)`` on a boundary."""
    u = faces[f, k]
    v = faces[f, (k + 1) % 3]
    for s in range(vf_start[u], vf_start[u] + vf_count[u]):
        g = pool[s]
        if g == f:
            continue
        kv = corner(faces, g, v)
        if kv >= 0 and faces[g, (kv + 1) % 3] == u:
            return g, kv
    return -1, -1


@numba.njit(cache=True)
def sorted_faces(vf_start, vf_count, pool, v):
    """Faces around ``v`` in increasing index (the order the topology's sums use)."""
    s0 = vf_start[v]
    n = vf_count[v]
    out = pool[s0:s0 + n].copy()
    for i in range(1, n):  # insertion sort: a vertex has a handful of faces
        x = out[i]
        j = i - 1
        while j >= 0 and out[j] > x:
            out[j + 1] = out[j]
            j -= 1
        out[j + 1] = x
    return out


@numba.njit(cache=True)
def compact_pool(vf_start, vf_count, pool, pool_end, alive):
    """Move the face lists of the living vertices to the front of ``pool``."""
    tmp = np.empty(pool_end[0], dtype=np.int64)
    w = 0
    for v in range(vf_start.shape[0]):
        if not alive[v]:
            vf_count[v] = 0
            continue
        s0 = vf_start[v]
        for s in range(s0, s0 + vf_count[v]):
            tmp[w + s - s0] = pool[s]
        vf_start[v] = w
        w += vf_count[v]
    pool[:w] = tmp[:w]
    pool_end[0] = w
