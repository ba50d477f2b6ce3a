"""Checks of a (simplified) mesh: its topology (manifold, oriented, boundaries) and faces that flipped."""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from ..mrms import surface_index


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
    n = int(v.shape[0])
    sorted_f = np.sort(f, axis=1)
    # one int64 key per face's vertex set (n**3 < 2**63 for n < 2 million; np.unique(axis=0) is much slower)
    _, counts_f = np.unique((sorted_f[:, 0] * n + sorted_f[:, 1]) * n + sorted_f[:, 2], return_counts=True)
    duplicate = int(np.sum(counts_f[counts_f > 1] - 1))
    used = mesh.referenced_indices()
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
    fans = _distinct(f.ravel() * np.int64(3 * m) + labels) // np.int64(3 * m)  # distinct (vertex, fan)
    nonmanifold_vertices = int(np.sum(np.bincount(fans, minlength=n) > 1))
    # Boundary loops: components of the boundary-edge graph.
    one = start[count == 1]
    bu, bw = u[order[one]], w[order[one]]
    if bu.size:
        bv = _distinct(np.concatenate([bu, bw]))
        ru = np.searchsorted(bv, bu)
        rw = np.searchsorted(bv, bw)
        g = coo_matrix((np.ones(ru.size), (ru, rw)), shape=(bv.size, bv.size))
        loops, _ = connected_components(g, directed=False)
    else:
        loops = 0
    fg = coo_matrix((np.ones(u.size), (u, w)), shape=(n, n))
    _, lab = connected_components(fg, directed=False)
    components = int(np.count_nonzero(np.bincount(lab[used])))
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


def _distinct(values: np.ndarray) -> np.ndarray:
    """``np.unique(values)`` of integers by a sort (numpy 2.4's hash-table unique is 26 times slower here on a
    million values: :meth:`jnd.mesh.Mesh.referenced_indices`)."""
    x = np.sort(values)
    return x[np.concatenate([[True], x[1:] != x[:-1]])] if x.size else x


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
