"""JND-driven simplification (jnd.simplification, paper §6.1) and the manifold checks."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from jnd.errors import JndlabError
from jnd.mesh import Mesh, load_mesh
from jnd.profiler import Profiler
from jnd.simplification import (
    SimplifyOptions,
    _select,
    _vertex_faces,
    collapse_fraction,
    edge_cost,
    flipped_faces,
    manifold_report,
    simplification_score,
    simplify,
)
from jnd.topology import build_topology


def plane(n: int, *, rng=None, noise_left: float = 0.0) -> Mesh:
    """An open n x n grid on [0, 1]^2, optionally with normal noise on the half x < 0.5."""
    xs = np.linspace(0, 1, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    if noise_left:
        left = (v[:, 0] < 0.5) & (v[:, 0] > 0) & (v[:, 1] > 0) & (v[:, 1] < 1)
        v[left, 2] = rng.choice([-1.0, 1.0], size=int(left.sum())) * noise_left
    idx = np.arange(v.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return Mesh(v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]), "plane")


# --------------------------------------------------------------------------- Eqs. 15-17


def test_edge_cost_is_eq15_in_vector_form(rng):
    v1, v2 = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    j1, j2 = rng.random(50), rng.random(50)
    L = np.linalg.norm(v2 - v1, axis=1)
    u = (v2 - v1) / L[:, None]
    v1p, v2p = v1 + j1[:, None] * u, v2 - j2[:, None] * u  # Fig. 14
    c = np.sum((v2 - v1) * (v2p - v1p), axis=1) / L**2
    np.testing.assert_allclose(edge_cost(j1, j2, L), c, rtol=1e-12, atol=1e-12)
    # Overlapping tolerance segments (j1 + j2 > L) <=> negative cost <=> invisible collapse.
    assert np.all((edge_cost(j1, j2, L) <= 0) == (j1 + j2 >= L))


def test_collapse_fraction_minimises_eq16(rng):
    for j1, j2 in rng.random((20, 2)) + 0.01:
        t = np.linspace(0, 1, 200_001)
        energy = (t / j1) ** 2 + ((1 - t) / j2) ** 2  # Eq. (16) on a unit edge
        assert collapse_fraction(j1, j2) == pytest.approx(t[np.argmin(energy)], abs=1e-5)


# --------------------------------------------------------------------------- manifold checks


def test_manifold_report_on_known_meshes(mesh_path):
    cow = load_mesh(mesh_path("cow.obj"))
    r = manifold_report(cow)
    # cow.obj has one pinch vertex (two cones meeting): chi = 2 - 1.
    assert r["nonmanifold_vertices"] == 1 and r["euler_characteristic"] == 1 and not r["valid_manifold"]
    bunny = manifold_report(load_mesh(mesh_path("stanford-bunny.obj")))
    # ../shared/meshes/README.md: 223 boundary edges (five holes).
    assert bunny["boundary_edges"] == 223 and bunny["boundary_loops"] == 5 and bunny["valid_manifold"]
    ico = trimesh.creation.icosahedron()
    f = ico.faces.copy()
    f[0] = f[0, ::-1]
    bad = manifold_report(Mesh(ico.vertices, f))
    assert bad["inconsistent_edges"] == 3 and not bad["valid_manifold"]
    assert manifold_report(Mesh(ico.vertices, ico.faces))["valid_manifold"]
    dup = manifold_report(Mesh(ico.vertices, np.vstack([ico.faces, ico.faces[:1]])))
    assert dup["duplicate_faces"] == 1 and dup["nonmanifold_edges"] == 3


def test_non_manifold_input_is_refused(mesh_path):
    with pytest.raises(JndlabError, match=r"cow.obj: simplification needs a manifold.*1 nonmanifold vertices"):
        simplify(load_mesh(mesh_path("cow.obj")))


def test_options_are_validated():
    with pytest.raises(ValueError, match=r"target_vertices=2: must be an integer >= 4"):
        SimplifyOptions(target_vertices=2)
    with pytest.raises(ValueError, match=r"n_lights=0"):
        SimplifyOptions(n_lights=0)
    with pytest.raises(ValueError, match=r"upper_bound=-1"):
        SimplifyOptions(upper_bound=-1)


# --------------------------------------------------------------------------- behaviour


def test_tetrahedron_cannot_collapse():
    # Every edge of a tetrahedron fails the link condition (the opposite edge joins c and d).
    v = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    r = simplify(Mesh(v, f), options=SimplifyOptions(target_vertices=4, n_lights=8))
    assert r.collapses == 0 and r.vertices_after == 4
    r = simplify(Mesh(v * 1.0, f), options=SimplifyOptions(n_lights=8))
    assert r.collapses == 0 and r.stopped == "jnd"


def test_fig15_invisible_part_is_simplified_visible_noise_is_kept(rng):
    # Paper Fig. 15: noise above the JND survives, flat (or sub-threshold) parts are simplified.
    mesh = plane(24, rng=rng, noise_left=0.01)
    r = simplify(mesh, options=SimplifyOptions(n_lights=16))
    topo = build_topology(mesh)
    kept = r.vertex_ids
    interior_left = (topo.positions[:, 0] < 0.5) & (topo.positions[:, 0] > 0) & (topo.positions[:, 1] > 0) & (
        topo.positions[:, 1] < 1)
    interior_right = (topo.positions[:, 0] > 0.5) & (topo.positions[:, 0] < 1) & (topo.positions[:, 1] > 0) & (
        topo.positions[:, 1] < 1)
    # Measured (seed 20161101): 84.6 % of the noisy half kept, 7.5 % of the flat half.  The noisy
    # vertices that go are inside patches whose vertices drew the same sign, which are coplanar
    # (a translated piece of the plane) so their collapses are invisible too: the kept fraction is
    # the same at noise 0.005, 0.01 and 0.02.
    assert np.isin(np.flatnonzero(interior_left), kept).mean() > 0.8
    assert np.isin(np.flatnonzero(interior_right), kept).mean() < 0.15
    before, after = manifold_report(mesh), manifold_report(r.mesh)
    assert after["valid_manifold"] and after["boundary_loops"] == before["boundary_loops"] == 1
    # Boundary vertices are never moved or removed.
    boundary = ~(interior_left | interior_right | (topo.positions[:, 0] == 0.5))
    boundary &= (topo.positions[:, 0] == 0) | (topo.positions[:, 0] == 1) | (topo.positions[:, 1] == 0) | (
        topo.positions[:, 1] == 1)
    ids = np.flatnonzero(boundary)
    assert np.isin(ids, kept).all()
    np.testing.assert_array_equal(r.mesh.vertices[np.searchsorted(kept, ids)], topo.positions[ids])
    assert flipped_faces(r.mesh, mesh).sum() == 0


def fresh_collapsible(original: Mesh, result, n_lights: int) -> int:
    """Edges of the output that a *fresh* JND computation would still collapse (valid, cost <= 0)."""
    topo = build_topology(original)
    prof0 = Profiler(original)
    out = result.mesh
    prof = Profiler(out, camera=prof0.camera)
    upper = topo.diagonal() / 10
    f = out.faces
    hu, hv = f.ravel(), f[:, [1, 2, 0]].ravel()
    d = out.vertices[hv] - out.vertices[hu]
    jnd = np.empty(hu.size)
    order = np.argsort(hu, kind="stable")
    first = np.searchsorted(hu[order], hu[order])
    slot = np.empty(hu.size, dtype=np.int64)
    slot[order] = np.arange(hu.size) - first
    for k in range(slot.max() + 1):
        sel = np.flatnonzero(slot == k)
        field = np.tile([0.0, 0.0, 1.0], (out.n_vertices, 1))
        field[hu[sel]] = d[sel]
        jnd[sel] = prof.thresholds(direction=field, light="independent", n_lights=n_lights, upper_bound=upper,
                                   vertices=hu[sel]).jnd
    key = hu * out.n_vertices + hv
    srt = np.argsort(key)
    rev = srt[np.searchsorted(key[srt], hv * out.n_vertices + hu)]
    cost = edge_cost(jnd, jnd[rev], np.linalg.norm(d, axis=1))
    cand = np.flatnonzero((cost <= 0) & (hu < hv))
    a, b = hu[cand], hv[cand]
    w = collapse_fraction(jnd[cand], jnd[rev][cand])[:, None]
    p = out.vertices[a] + w * (out.vertices[b] - out.vertices[a])
    vf_ptr, vf_idx = _vertex_faces(f, out.n_vertices)
    normals0 = topo.vertex_normals[result.vertex_ids]
    lock = np.zeros(out.n_vertices, dtype=bool)
    mark = np.zeros(out.n_vertices, dtype=np.int64)
    acc = _select(a, b, np.ascontiguousarray(p), np.ascontiguousarray(f), vf_ptr, vf_idx,
                  np.ascontiguousarray(out.vertices), np.ascontiguousarray(normals0), a.size, lock, mark)
    return int(acc.sum())


def test_spot_stops_by_itself_and_fresh_jnds_agree(mesh_path):
    mesh = load_mesh(mesh_path("spot.obj"))
    r = simplify(mesh, options=SimplifyOptions(n_lights=16))
    assert r.stopped == "jnd" and 0 < r.collapses == r.vertices_before - r.vertices_after
    assert r.max_cost <= 0
    # The local JND updates left nothing out: recomputing every JND of the output from scratch finds
    # no valid edge with cost <= 0.
    assert fresh_collapsible(mesh, r, n_lights=16) == 0
    assert manifold_report(r.mesh)["valid_manifold"]


def test_target_vertices_goes_past_the_jnd_stop(mesh_path):
    mesh = load_mesh(mesh_path("spot.obj"))
    r = simplify(mesh, options=SimplifyOptions(n_lights=8, target_vertices=1500))
    assert r.vertices_after == 1500 and r.stopped == "target" and r.max_cost > 0
    rep = manifold_report(r.mesh)
    assert rep["valid_manifold"] and rep["euler_characteristic"] == 2
    assert flipped_faces(r.mesh, mesh).sum() == 0


def test_bimba_acceptance_and_quadric_baseline(mesh_path):
    """Acceptance: bimba.off stops by itself, valid manifold, no flips; lower S than quadric simplification."""
    import fast_simplification  # a declared test dependency: missing is a failure, not a skip
    mesh = load_mesh(mesh_path("bimba.off"))
    r = simplify(mesh)
    before, after = manifold_report(mesh), manifold_report(r.mesh)
    assert r.stopped == "jnd" and r.vertices_after < r.vertices_before
    assert after["valid_manifold"] and after["boundary_loops"] == before["boundary_loops"]
    assert flipped_faces(r.mesh, mesh).sum() == 0
    prof = Profiler(mesh)
    s_jnd = simplification_score(prof, r.mesh).score
    pts, tri = fast_simplification.simplify(np.array(mesh.vertices), mesh.faces.astype(np.int32),
                                            target_count=r.faces_after)
    quadric = Mesh(pts, tri, "quadric")
    assert quadric.n_vertices == r.vertices_after
    s_qem = simplification_score(prof, quadric).score
    print(f"bimba.off: {r.vertices_before} -> {r.vertices_after} vertices; S jnd {s_jnd:.4f}, S quadric {s_qem:.4f}")
    assert s_jnd < s_qem
