"""JND-driven mesh simplification (paper §6.1, Eqs. 15-17) and mesh validity checks.

An edge ``(v1, v2)`` of length ``L`` costs (Eq. 15, with ``v1' = v1 + jnd_1 * u``,
``v2' = v2 - jnd_2 * u``, ``u`` the unit vector from ``v1`` to ``v2``)::

    c = (v1v2 . v1'v2') / L**2 = 1 - (jnd_1 + jnd_2) / L

where ``jnd_1`` is the JND of ``v1`` displaced along ``u`` and ``jnd_2`` that of ``v2`` along ``-u``
(each in the direction it moves in the collapse: the JND depends on the sign of the direction).
Edges are collapsed cheapest first while the cheapest cost is ``<= 0``; the new vertex lies on the
edge at ``||v1 vn|| = L * jnd_1**2 / (jnd_1**2 + jnd_2**2)`` (Eq. 17).

Choices the paper leaves open, made here:

- **Light.** The light-independent mode by default: a simplified mesh is viewed interactively,
  with the light fixed to the camera and so moving relative to the model, and the minimum over
  lights is the conservative JND.  The camera and the search's upper bound are those of the
  original mesh (a tenth of its bounding-box diagonal) throughout, so that they do not drift with
  the geometry.
- **Vertex placement.** Eq. (17) exactly.  Note that it minimises Eq. (16) along the edge but does
  not always put ``vn`` inside ``A ∩ B`` (Fig. 14): when the two JNDs differ, the endpoint with
  the larger JND may move up to about 1.21 times its JND (``(1 + r) / (1 + r**2)`` at
  ``r = jnd_2 / jnd_1 = sqrt(2) - 1``).  We follow the paper: clamping ``vn`` into ``A ∩ B`` was
  tried and gave a slightly *higher* score S against the original (bimba.off: 0.2775 vs 0.2730;
  spot.obj: 0.0765 vs 0.0730), so it is not offered.
- **Order and local updates.** Collapses are applied in *rounds*: the candidates (cost ``<= 0``)
  are visited in increasing cost, and one is collapsed when it is valid (below) and none of its
  endpoints lies in the *influence set* of a collapse already made in the round — the closed 1-rings
  of ``v1`` and ``v2`` plus the vertices across the outer edges of their faces, which is exactly the
  set of vertices whose JNDs (and whose edges' validity) a collapse changes.  Every collapse is
  therefore made with up-to-date costs, as if made one at a time; the order departs from strict
  cheapest-first only between collapses that do not influence each other.  After each round, the
  JNDs along every edge of every vertex in an influence set are recomputed (on a sub-mesh of the
  faces around them, which gives the same JNDs as the whole mesh), and nothing else is.
- **Topology safety.** A collapse is valid when (1) neither endpoint is on a boundary, so every
  boundary loop is kept exactly; (2) the edge has two faces and the link condition holds: the
  endpoints' common neighbours are exactly the two vertices opposite the edge, and no face other
  than the edge's own joins those two (Dey et al. 1999), so the result stays a 2-manifold; (3) no
  face around the edge flips or degenerates: each face that keeps an endpoint keeps a non-zero area
  and a normal with a positive dot product with its old normal *and* with the input mesh's vertex
  normals at its three corners.  (The first test alone lets a face turn by up to 90 degrees per
  collapse, and two such turns fold it over: we saw it happen on bimba.off.)
- **Input.** The mesh must be edge- and vertex-manifold and consistently oriented (checked, with a
  one-line error otherwise).  Copies of a vertex at the same position are merged first
  (:func:`jnd.topology.build_topology`), and degenerate faces are dropped; the output is indexed like
  the merged vertices that remain (``SimplificationResult.vertex_ids``).
- **Target.** With ``target_vertices``, collapses go on past the JND stop (edges with ``c > 0``,
  still cheapest first) until that many vertices remain, or stop there if it comes first.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba
import numpy as np

from .display import Camera, Display
from .errors import JndlabError
from .lighting import DEFAULT_N_LIGHTS
from .mesh import Mesh
from .mrms import surface_index
from .perception import PerceptualModel
from .profiler import Profiler
from .roughness import boundary_vertices
from .score import ScoreResult, first_copies, jnd_score
from .topology import build_topology


@dataclass(frozen=True)
class SimplifyOptions:
    """Options of :func:`simplify`.

    Attributes
    ----------
    light : ``"independent"``, ``"front"``, ``"top-left"`` or (3,) float
        Light of the JNDs (default: the light-independent mode).
    n_lights : int
        Lights per vertex in the light-independent mode.
    target_vertices : int, optional
        Collapse until this many vertices remain, past the JND stop if needed.
    upper_bound : float, model units, optional
        Upper bound of the JND search (default: a tenth of the original bounding-box diagonal).
    max_rounds : int
        Safety limit on the number of rounds.
    """

    light: object = "independent"
    n_lights: int = DEFAULT_N_LIGHTS
    target_vertices: int | None = None
    upper_bound: float | None = None
    max_rounds: int = 100_000

    def __post_init__(self) -> None:
        if isinstance(self.n_lights, bool) or int(self.n_lights) != self.n_lights or self.n_lights < 1:
            raise ValueError(f"n_lights={self.n_lights!r}: must be a positive integer")
        t = self.target_vertices
        if t is not None and (isinstance(t, bool) or int(t) != t or t < 4):
            raise ValueError(f"target_vertices={t!r}: must be an integer >= 4")
        if self.upper_bound is not None and not (np.isfinite(self.upper_bound) and self.upper_bound > 0):
            raise ValueError(f"upper_bound={self.upper_bound!r}: must be a finite displacement > 0 (model units)")
        if isinstance(self.max_rounds, bool) or int(self.max_rounds) != self.max_rounds or self.max_rounds < 1:
            raise ValueError(f"max_rounds={self.max_rounds!r}: must be a positive integer")


@dataclass(frozen=True, eq=False)
class SimplificationResult:
    """A simplified mesh and how it was obtained.

    Attributes
    ----------
    mesh : Mesh
    vertex_ids : (k,) int64
        For each output vertex, its index among the merged vertices of the input.
    vertices_before, vertices_after : int
        Merged (distinct) vertices of the input, vertices of the output.
    faces_before, faces_after : int
    collapses, rounds, jnd_queries : int
    stopped : str
        ``"jnd"`` (no edge with cost <= 0 can be collapsed), ``"target"``, ``"no valid collapse"``
        (with a target: no valid edge left) or ``"max_rounds"``.
    max_cost : float
        Largest cost of an edge collapsed (<= 0 unless a target forced more).
    seconds : float
    settings : dict
    """

    mesh: Mesh
    vertex_ids: np.ndarray
    vertices_before: int
    vertices_after: int
    faces_before: int
    faces_after: int
    collapses: int
    rounds: int
    jnd_queries: int
    stopped: str
    max_cost: float
    seconds: float
    settings: dict = field(default_factory=dict)

    @property
    def reduction(self) -> float:
        """Fraction of the vertices removed."""
        return 1.0 - self.vertices_after / self.vertices_before

    def summary(self) -> dict:
        return {
            "vertices_before": self.vertices_before,
            "vertices_after": self.vertices_after,
            "vertex_reduction": self.reduction,
            "faces_before": self.faces_before,
            "faces_after": self.faces_after,
            "collapses": self.collapses,
            "rounds": self.rounds,
            "jnd_queries": self.jnd_queries,
            "stopped": self.stopped,
            "max_cost": self.max_cost,
            "seconds": self.seconds,
            "settings": self.settings,
        }


# --------------------------------------------------------------------------- Eqs. 15 and 17


def edge_cost(jnd_1, jnd_2, length):
    """Eq. (15) for edges of ``length`` whose endpoints tolerate ``jnd_1``, ``jnd_2`` along the edge.

    ``c = v1v2 . v1'v2' / ||v1v2||**2 = 1 - (jnd_1 + jnd_2) / length`` (all arrays of the same
    shape, model units); ``c <= 0`` means the collapse is invisible.
    """
    return 1.0 - (np.asarray(jnd_1, dtype=np.float64) + np.asarray(jnd_2, dtype=np.float64)) / np.asarray(length)


def collapse_fraction(jnd_1, jnd_2):
    """Eq. (17): ``||v1 vn|| / ||v1 v2|| = jnd_1**2 / (jnd_1**2 + jnd_2**2)``, the minimiser of Eq. (16) on the edge."""
    j1 = np.asarray(jnd_1, dtype=np.float64) ** 2
    return j1 / (j1 + np.asarray(jnd_2, dtype=np.float64) ** 2)


# --------------------------------------------------------------------------- validity


def manifold_report(mesh: Mesh) -> dict:
    """Topological facts about a triangle mesh (no vertex merging).

    Returns
    -------
    dict
        ``vertices`` (referenced), ``faces``, ``degenerate_faces`` (repeated index or zero area),
        ``duplicate_faces`` (same three vertices), ``boundary_edges``, ``nonmanifold_edges`` (more than
        two faces), ``inconsistent_edges`` (two faces traversing it the same way), ``nonmanifold_vertices``
        (faces around it forming more than one fan), ``boundary_loops``, ``components``,
        ``euler_characteristic`` and ``valid_manifold``: no degenerate or duplicate faces, no
        non-manifold edge or vertex, consistently oriented.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(mesh.faces, dtype=np.int64)
    v = mesh.vertices
    m = f.shape[0]
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    degenerate = repeated | (area2 == 0)
    sorted_f = np.sort(f, axis=1)
    _, counts_f = np.unique(sorted_f, axis=0, return_counts=True)
    duplicate = int(np.sum(counts_f[counts_f > 1] - 1))
    used = np.unique(f)
    n = int(v.shape[0])
    u = f.ravel()
    w = f[:, [1, 2, 0]].ravel()
    hf = np.repeat(np.arange(m), 3)
    lo, hi = np.minimum(u, w), np.maximum(u, w)
    key = lo * np.int64(n) + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    uniq, start, count = np.unique(ks, return_index=True, return_counts=True)
    boundary_edges = int(np.sum(count == 1))
    nonmanifold_edges = int(np.sum(count > 2))
    two = start[count == 2]
    h1, h2 = order[two], order[two + 1]
    inconsistent = int(np.sum(u[h1] == u[h2]))
    # Fans around each vertex: corners (face, k) joined across the interior edges at that vertex.
    corner = lambda face, vert: face * 3 + np.argmax(f[face] == vert[:, None], axis=1)  # noqa: E731
    if two.size:
        a1, a2 = corner(hf[h1], u[h1]), corner(hf[h2], u[h1])
        b1, b2 = corner(hf[h1], w[h1]), corner(hf[h2], w[h1])
        rows = np.concatenate([a1, b1])
        cols = np.concatenate([a2, b2])
    else:
        rows = cols = np.zeros(0, dtype=np.int64)
    graph = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(3 * m, 3 * m))
    _, labels = connected_components(graph, directed=False)
    fans = np.unique(np.stack([f.ravel(), labels]), axis=1)[0]
    nonmanifold_vertices = int(np.sum(np.bincount(fans, minlength=n) > 1))
    # Boundary loops: components of the boundary-edge graph.
    one = start[count == 1]
    bu, bw = u[order[one]], w[order[one]]
    if bu.size:
        bv = np.unique(np.concatenate([bu, bw]))
        ru = np.searchsorted(bv, bu)
        rw = np.searchsorted(bv, bw)
        g = coo_matrix((np.ones(ru.size), (ru, rw)), shape=(bv.size, bv.size))
        loops, _ = connected_components(g, directed=False)
    else:
        loops = 0
    fg = coo_matrix((np.ones(u.size), (u, w)), shape=(n, n))
    _, lab = connected_components(fg, directed=False)
    components = int(np.unique(lab[used]).size)
    n_edges = int(uniq.size)
    report = {
        "vertices": int(used.size),
        "faces": int(m),
        "degenerate_faces": int(degenerate.sum()),
        "duplicate_faces": duplicate,
        "boundary_edges": boundary_edges,
        "nonmanifold_edges": nonmanifold_edges,
        "inconsistent_edges": inconsistent,
        "nonmanifold_vertices": nonmanifold_vertices,
        "boundary_loops": int(loops),
        "components": components,
        "euler_characteristic": int(used.size) - n_edges + int(m),
    }
    report["valid_manifold"] = bool(
        report["degenerate_faces"] == 0 and duplicate == 0 and nonmanifold_edges == 0
        and inconsistent == 0 and nonmanifold_vertices == 0
    )
    return report


def flipped_faces(simplified: Mesh, original: Mesh) -> np.ndarray:
    """(m,) bool: faces of ``simplified`` that face away from the ``original`` surface beneath them.

    A face is flipped when its normal has a non-positive dot product with the normal of the
    original face closest to its centroid.
    """
    tri = simplified.vertices[simplified.faces]
    n_s = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    _, face, _ = surface_index(original).closest_points(tri.mean(axis=1))
    ot = original.vertices[original.faces[face]]
    n_o = np.cross(ot[:, 1] - ot[:, 0], ot[:, 2] - ot[:, 0])
    return np.sum(n_s * n_o, axis=1) <= 0


# --------------------------------------------------------------------------- numba helpers


@numba.njit(cache=True, inline="always")
def _has(faces, f, x):
    return faces[f, 0] == x or faces[f, 1] == x or faces[f, 2] == x


@numba.njit(cache=True)
def _flip_free(a, b, p, faces, vf_ptr, vf_idx, pos, normals0):
    """Faces around ``a`` (not containing ``b``) keep their orientation and a non-zero area when ``a`` moves to ``p``.

    Orientation is checked against the face's current normal and against the *original* vertex
    normals of its three corners (so that small rotations cannot add up to a fold-over).
    """
    for s in range(vf_ptr[a], vf_ptr[a + 1]):
        f = vf_idx[s]
        if _has(faces, f, b):
            continue
        q = np.empty((3, 3))
        for k in range(3):
            vk = faces[f, k]
            for c in range(3):
                q[k, c] = p[c] if vk == a else pos[vk, c]
        o = np.empty((3, 3))
        for k in range(3):
            for c in range(3):
                o[k, c] = pos[faces[f, k], c]
        n_new = np.cross(q[1] - q[0], q[2] - q[0])
        n_old = np.cross(o[1] - o[0], o[2] - o[0])
        area_new = np.sqrt(np.sum(n_new * n_new))
        area_old = np.sqrt(np.sum(n_old * n_old))
        if not area_new > 1e-12 * area_old:
            return False
        if np.sum(n_new * n_old) <= 0.0:
            return False
        for k in range(3):
            vk = faces[f, k]
            if n_new[0] * normals0[vk, 0] + n_new[1] * normals0[vk, 1] + n_new[2] * normals0[vk, 2] <= 0.0:
                return False
    return True


@numba.njit(cache=True)
def _valid(a, b, p, faces, vf_ptr, vf_idx, pos, normals0, mark, stamp):
    """Link condition and no flips for collapsing edge (a, b) to position p (module docstring)."""
    shared = 0
    c = -1
    d = -1
    f_c = -1
    f_d = -1
    for s in range(vf_ptr[a], vf_ptr[a + 1]):
        f = vf_idx[s]
        if _has(faces, f, b):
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
    for s in range(vf_ptr[a], vf_ptr[a + 1]):
        f = vf_idx[s]
        for k in range(3):
            mark[faces[f, k]] = stamp
    common = 0
    for s in range(vf_ptr[b], vf_ptr[b + 1]):
        f = vf_idx[s]
        for k in range(3):
            x = faces[f, k]
            if x != a and x != b and mark[x] == stamp:
                mark[x] = stamp - 1  # count each once
                common += 1
    if common != 2:
        return False
    # No face other than the edge's own two joins c and d around a or b (link edges).
    for e in range(2):
        v = a if e == 0 else b
        for s in range(vf_ptr[v], vf_ptr[v + 1]):
            f = vf_idx[s]
            if f != f_c and f != f_d and _has(faces, f, c) and _has(faces, f, d):
                return False
    return (_flip_free(a, b, p, faces, vf_ptr, vf_idx, pos, normals0)
            and _flip_free(b, a, p, faces, vf_ptr, vf_idx, pos, normals0))


@numba.njit(cache=True)
def _lock(a, b, faces, vf_ptr, vf_idx, lock):
    """Mark the influence set of collapsing (a, b): closed 1-rings and the vertices across the outer edges."""
    for e in range(2):
        v = a if e == 0 else b
        other = b if e == 0 else a
        for s in range(vf_ptr[v], vf_ptr[v + 1]):
            f = vf_idx[s]
            for k in range(3):
                lock[faces[f, k]] = True
            if _has(faces, f, other):
                continue
            # outer edge (x, y) of f opposite v; the face across it.
            x = -1
            y = -1
            for k in range(3):
                w = faces[f, k]
                if w != v:
                    if x < 0:
                        x = w
                    else:
                        y = w
            for t in range(vf_ptr[x], vf_ptr[x + 1]):
                g = vf_idx[t]
                if g != f and _has(faces, g, y):
                    for k in range(3):
                        lock[faces[g, k]] = True


@numba.njit(cache=True)
def _select(cand_a, cand_b, cand_p, faces, vf_ptr, vf_idx, pos, normals0, max_accept, lock, mark):
    n = cand_a.shape[0]
    accepted = np.zeros(n, dtype=np.bool_)
    n_acc = 0
    stamp = 2
    for i in range(n):
        if n_acc >= max_accept:
            break
        a = cand_a[i]
        b = cand_b[i]
        if lock[a] or lock[b]:
            continue
        stamp += 2
        if not _valid(a, b, cand_p[i], faces, vf_ptr, vf_idx, pos, normals0, mark, stamp):
            continue
        accepted[i] = True
        n_acc += 1
        _lock(a, b, faces, vf_ptr, vf_idx, lock)
    return accepted


# --------------------------------------------------------------------------- the simplifier


def _vertex_faces(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    flat = faces.ravel()
    order = np.argsort(flat, kind="stable")
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=n), out=ptr[1:])
    return ptr, (order // 3).astype(np.int64)


class _EdgeJnd:
    """JNDs of vertices along their edges, on the current mesh, computed on sub-meshes."""

    def __init__(self, display, camera, model, light, n_lights, upper_bound):
        self.display = display
        self.camera = camera
        self.model = model
        self.light = light
        self.n_lights = n_lights
        self.upper_bound = upper_bound
        self.queries = 0

    def compute(self, pos, faces, vf_ptr, vf_idx, src, dst) -> np.ndarray:
        """JND of ``src[i]`` displaced towards ``dst[i]`` ((q,) each, global ids)."""
        out = np.empty(src.size)
        if src.size == 0:
            return out
        n = pos.shape[0]
        # Sub-mesh: every face around the closed 1-ring of each source vertex.
        ring = np.zeros(n, dtype=bool)
        ring[src] = True
        touched = np.zeros(n, dtype=bool)
        star = ring[faces].any(axis=1)
        touched[faces[star].ravel()] = True
        sub = touched[faces].any(axis=1)
        sub_faces = faces[sub]
        ids = np.unique(sub_faces)
        local = np.full(n, -1, dtype=np.int64)
        local[ids] = np.arange(ids.size)
        mesh = Mesh(pos[ids], local[sub_faces], "<simplification sub-mesh>")
        prof = Profiler(mesh, display=self.display, camera=self.camera, model=self.model)
        ls = local[src]
        d = pos[dst] - pos[src]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        # One query per (vertex, edge): group the queries in slots with distinct vertices.
        order = np.argsort(ls, kind="stable")
        ls_sorted = ls[order]
        first = np.searchsorted(ls_sorted, ls_sorted, side="left")
        slot = np.empty(src.size, dtype=np.int64)
        slot[order] = np.arange(src.size) - first
        for k in range(int(slot.max()) + 1):
            sel = np.flatnonzero(slot == k)
            field_ = np.tile([0.0, 0.0, 1.0], (ids.size, 1))
            field_[ls[sel]] = d[sel]
            res = prof.thresholds(direction=field_, light=self.light, n_lights=self.n_lights,
                                  upper_bound=self.upper_bound, vertices=ls[sel])
            out[sel] = res.jnd
        self.queries += int(src.size)
        return out


def simplify(
    mesh: Mesh,
    *,
    options: SimplifyOptions = SimplifyOptions(),
    display: Display | None = None,
    camera: Camera | None = None,
    model: PerceptualModel | None = None,
    progress: bool = False,
) -> SimplificationResult:
    """JND-driven simplification (§6.1): collapse edges cheapest first while the cost (Eq. 15) is <= 0.

    Parameters
    ----------
    mesh : Mesh
        Edge- and vertex-manifold, consistently oriented triangle mesh.
    options : SimplifyOptions
    display, camera, model : optional
        Viewing conditions and perceptual model (defaults as :class:`jnd.profiler.Profiler`); the
        camera is fixed from the original mesh.
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    SimplificationResult
    """
    start = time.perf_counter()
    topo = build_topology(mesh)
    pos = topo.positions.copy()
    faces = topo.faces.copy()
    n = pos.shape[0]
    base = Mesh(pos.copy(), faces.copy(), mesh.source)
    report = manifold_report(base)
    bad = {k: report[k] for k in ("nonmanifold_edges", "nonmanifold_vertices", "inconsistent_edges", "duplicate_faces")
           if report[k]}
    if bad:
        detail = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in bad.items())
        raise JndlabError(f"{mesh.source}: simplification needs a manifold, consistently oriented mesh ({detail})")
    original = Profiler(base, display=display, camera=camera, model=model)
    cam = original.camera
    upper = options.upper_bound if options.upper_bound is not None else topo.diagonal() / 10.0
    jnd = _EdgeJnd(original.display, cam, original.model, options.light, options.n_lights, upper)

    # Boundary vertices never move.
    interior = ~boundary_vertices(topo)
    normals0 = np.ascontiguousarray(topo.vertex_normals)
    alive = np.zeros(n, dtype=bool)
    alive[np.unique(faces)] = True
    dirty = alive & interior
    store_key = np.zeros(0, dtype=np.int64)
    store_val = np.zeros(0)
    target = options.target_vertices
    collapses = 0
    rounds = 0
    max_cost = -np.inf
    stopped = "max_rounds"
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=None, desc="simplify", unit="collapse", delay=1.0, leave=False)
    lock = np.zeros(n, dtype=bool)
    mark = np.zeros(n, dtype=np.int64)
    n_alive = int(alive.sum())
    while rounds < options.max_rounds:
        if target is not None and n_alive <= target:
            stopped = "target"
            break
        vf_ptr, vf_idx = _vertex_faces(faces, n)
        # Half-edges between interior vertices, keyed u * n + v.
        hu = faces.ravel()
        hv = faces[:, [1, 2, 0]].ravel()
        keep = interior[hu] & interior[hv]
        hu, hv = hu[keep], hv[keep]
        key = hu * np.int64(n) + hv
        order = np.argsort(key)
        hu, hv, key = hu[order], hv[order], key[order]
        val = np.full(key.size, np.nan)
        if store_key.size:
            at = np.minimum(np.searchsorted(store_key, key), store_key.size - 1)
            found = store_key[at] == key
            val[found] = store_val[at[found]]
        need = dirty[hu] | np.isnan(val)
        val[need] = jnd.compute(pos, faces, vf_ptr, vf_idx, hu[need], hv[need])
        store_key, store_val = key, val
        # Undirected interior edges and their costs (Eq. 15).
        fwd = hu < hv
        eu, ev, j_uv = hu[fwd], hv[fwd], val[fwd]
        rev = np.searchsorted(key, ev * np.int64(n) + eu)
        rev = np.minimum(rev, key.size - 1)
        has_rev = key[rev] == ev * np.int64(n) + eu
        eu, ev, j_uv, j_vu = eu[has_rev], ev[has_rev], j_uv[has_rev], val[rev[has_rev]]
        length = np.linalg.norm(pos[ev] - pos[eu], axis=1)
        cost = edge_cost(j_uv, j_vu, length)
        cand = np.flatnonzero(cost <= 0.0) if target is None else np.arange(cost.size)
        cand = cand[np.argsort(cost[cand], kind="stable")]
        if cand.size == 0:
            stopped = "jnd" if target is None else "no valid collapse"
            break
        a, b = eu[cand], ev[cand]
        w = collapse_fraction(j_uv[cand], j_vu[cand])[:, None]  # Eq. (17)
        p = pos[a] + w * (pos[b] - pos[a])
        lock[:] = False
        mark[:] = 0
        max_accept = n_alive - target if target is not None else cand.size
        accepted = _select(a, b, np.ascontiguousarray(p), faces, vf_ptr, vf_idx, pos, normals0, int(max_accept),
                           lock, mark)
        k = int(accepted.sum())
        if k == 0:
            stopped = "jnd" if target is None else "no valid collapse"
            break
        a_acc, b_acc, p_acc = a[accepted], b[accepted], p[accepted]
        max_cost = max(max_cost, float(cost[cand][accepted].max()))
        pos[a_acc] = p_acc
        remap = np.arange(n)
        remap[b_acc] = a_acc
        faces = remap[faces]
        faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
        alive[b_acc] = False
        n_alive -= k
        collapses += k
        rounds += 1
        dirty = lock & alive & interior
        if bar is not None:
            bar.update(k)
            bar.set_postfix(rounds=rounds, vertices=n_alive, refresh=False)
    if bar is not None:
        bar.close()
    ids = np.unique(faces)
    local = np.full(n, -1, dtype=np.int64)
    local[ids] = np.arange(ids.size)
    out = Mesh(pos[ids], local[faces], f"{mesh.source} simplified")
    settings = {
        "light": options.light if isinstance(options.light, str) else [float(x) for x in np.ravel(options.light)],
        "n_lights": int(options.n_lights),
        "upper_bound": float(upper),
        "target_vertices": target,
        "camera": cam.to_dict(),
        "display": original.display.to_dict(),
    }
    return SimplificationResult(
        mesh=out, vertex_ids=ids, vertices_before=int(topo.n_vertices), vertices_after=int(ids.size),
        faces_before=int(topo.faces.shape[0]), faces_after=int(faces.shape[0]), collapses=collapses,
        rounds=rounds, jnd_queries=jnd.queries, stopped=stopped,
        max_cost=float(max_cost) if collapses else float("nan"), seconds=time.perf_counter() - start,
        settings=settings,
    )


def simplification_score(
    original: Profiler,
    simplified: Mesh,
    *,
    light="independent",
    n_lights: int = DEFAULT_N_LIGHTS,
    upper_bound: float | None = None,
) -> ScoreResult:
    """Eq. (19) of a simplified mesh against the original: each original vertex displaced to its closest
    point on the simplified surface, over its JND (on the original mesh) in the direction of that displacement."""
    verts = original.mesh.vertices
    first = first_copies(original)
    _, _, closest = surface_index(simplified).closest_points(verts[first])
    disp_m = closest - verts[first]
    disp = original.topology.to_file_order(disp_m, fill=0.0)
    return jnd_score(original, disp, light=light, n_lights=n_lights, upper_bound=upper_bound)
