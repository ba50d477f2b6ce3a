"""JND-driven simplification (jnd.simplification, paper §6.1) and the manifold checks."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import trimesh

from jnd import kernel
from jnd.errors import JndlabError
from jnd.mesh import Mesh, load_mesh
from jnd.profiler import Profiler
from jnd.roughness import boundary_vertices
from jnd.simplification import (
    EDGE_REACH,
    Simplifier,
    SimplifyOptions,
    collapse_fraction,
    edge_cost,
    edge_search_bound,
    flipped_faces,
    manifold_report,
    simplification_score,
    simplify,
)
from jnd.simplification.dense import midpoint_subdivision
from jnd.simplification.edge_jnd import EdgeJnd, profiler_search_settings
from jnd.simplification.selection import valid_collapse
from jnd.simplification.state import MeshState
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


# --------------------------------------------------------------------------- Eqs. 15-17 and the search bound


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


def test_edge_search_bound_stops_short_of_the_other_end():
    # min(upper, EDGE_REACH * L): an edge shorter than the bound is searched up to (1 - 1e-6) of its length.
    np.testing.assert_array_equal(edge_search_bound([1.0, 10.0, 100.0], 5.0), [EDGE_REACH, 5.0, 5.0])
    assert EDGE_REACH == 1.0 - 1e-6
    # A JND at the bound still makes the edge collapsible whenever the other end tolerates 1e-6 of it.
    assert edge_cost(EDGE_REACH, 2e-6, 1.0) < 0 < edge_cost(EDGE_REACH, 0.0, 1.0)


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
    with pytest.raises(ValueError, match=r"target_vertices=2: must be a whole number >= 4"):
        SimplifyOptions(target_vertices=2)
    with pytest.raises(ValueError, match=r"n_lights=0: must be a whole number >= 1"):
        SimplifyOptions(n_lights=0)
    with pytest.raises(ValueError, match=r"n_lights=True"):
        SimplifyOptions(n_lights=True)
    with pytest.raises(ValueError, match=r"upper_bound=-1"):
        SimplifyOptions(upper_bound=-1)
    with pytest.raises(ValueError, match=r"batch_size=0"):
        SimplifyOptions(batch_size=0)


# --------------------------------------------------------------------------- validity of one collapse


def _state(mesh: Mesh) -> MeshState:
    topo = build_topology(mesh)
    return MeshState.from_topology(topo, ~boundary_vertices(topo))


def _valid(state: MeshState, a: int, b: int, p) -> bool:
    mark = np.zeros(state.pos.shape[0], dtype=np.int64)
    return bool(valid_collapse(a, b, np.asarray(p, float), state.faces, state.vf_start, state.vf_count, state.pool,
                               state.pos, state.normals0, mark, 10))


def test_link_condition_refuses_the_tetrahedron_and_allows_a_valence_3_vertex():
    # Tetrahedron: for every edge (a, b) the faces (a, c, d) and (b, c, d) both exist: Lk(a) and Lk(b)
    # share the edge (c, d), so the collapse would pinch the surface (Dey et al. 1999).
    v = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    tet = _state(Mesh(v, f))
    assert not any(_valid(tet, a, b, (v[a] + v[b]) / 2) for a, b in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
    # An octahedron (+x, -x, +y, -y, +z, -z) with its face (0, 2, 4) split at the centroid 6, which then has
    # valence 3 (ring 0, 2, 4).  Collapsing (0, 6) keeps a manifold: the opposite vertices are 2 and 4, and only
    # the face (2, 4, 6) around 6 joins them, none around 0.  (The rule before this version refused it.)
    v = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    f = np.array([[2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5],
                  [0, 2, 6], [2, 4, 6], [4, 0, 6]])
    split = Mesh(np.vstack([v, v[[0, 2, 4]].mean(axis=0)]), f)
    assert manifold_report(split)["valid_manifold"] and manifold_report(split)["euler_characteristic"] == 2
    assert _valid(_state(split), 0, 6, v[0])  # the half-edge collapse 6 -> 0 removes the valence-3 vertex
    # Collapsing (0, 2) instead: its opposite vertices are 6 and 5, but 4 is a neighbour of both ends too.
    assert not _valid(_state(split), 0, 2, (v[0] + v[2]) / 2)


def test_tetrahedron_cannot_collapse():
    v = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    r = simplify(Mesh(v, f), options=SimplifyOptions(target_vertices=4, n_lights=8))
    assert r.collapses == 0 and r.vertices_after == 4
    r = simplify(Mesh(v * 1.0, f), options=SimplifyOptions(n_lights=8))
    assert r.collapses == 0 and r.stopped == "jnd"


# --------------------------------------------------------------------------- the edge JNDs are the Profiler's


def _half_edges(mesh: Mesh):
    f = mesh.faces
    return f.ravel(), f[:, [1, 2, 0]].ravel()


def _profiler_edge_jnds(profiler: Profiler, src, dst, *, upper_bound: float, n_lights: int) -> np.ndarray:
    """The Profiler's JND of src[i] towards dst[i]: one direction field per call, one query per vertex."""
    mesh = profiler.mesh
    d = mesh.vertices[dst] - mesh.vertices[src]
    out = np.empty(src.size)
    order = np.argsort(src, kind="stable")
    first = np.searchsorted(src[order], src[order])
    slot = np.empty(src.size, dtype=np.int64)
    slot[order] = np.arange(src.size) - first
    for k in range(int(slot.max()) + 1):
        sel = np.flatnonzero(slot == k)
        field = np.tile([0.0, 0.0, 1.0], (mesh.n_vertices, 1))
        field[src[sel]] = d[sel]
        out[sel] = profiler.thresholds(direction=field, light="independent", n_lights=n_lights,
                                       upper_bound=upper_bound, vertices=src[sel]).jnd
    return out


@pytest.mark.parametrize("collapses", [0, 400])
def test_edge_jnds_equal_a_profiler_of_the_current_mesh(mesh_path, collapses):
    """EdgeJnd on the edited state == a Profiler built from scratch on the same mesh (same bound, 16 lights).

    With ``reach = inf`` every edge is searched up to the Profiler's own bound, so the two searches see the
    same inputs; they differ only by rounding (the kernel's on-screen length instead of Camera.length_px).
    After 400 collapses the state's face lists, pairs and normals come from the incremental edits.  The
    sweep's step control takes discrete decisions (whether a bound is refined, which element leads, whether
    a step is proved), and where one of them sits within rounding of its edge the two searches take other
    steps to the band: 2 of the 17,568 edges (0.16 and 0.22 %) before any collapse, measured.  So all but
    0.05 % agree to 1e-9 and every one within the band's width (2 %: the driver module docstring).
    """
    mesh = load_mesh(mesh_path("spot.obj"))
    simplifier = Simplifier(mesh, options=SimplifyOptions(n_lights=16))
    if collapses:
        simplifier.run(target_vertices=simplifier.topology.n_vertices - collapses)
    state = simplifier.state
    current, ids = state.mesh("current")
    prof = Profiler(current, camera=simplifier.camera)
    upper = simplifier.jnd.upper_bound
    settings = profiler_search_settings(prof, light="independent", n_lights=16, upper_bound=upper)
    # the Profiler's first step (tangent term 0), so that both searches take the same steps
    engine = EdgeJnd(prof.display, prof.camera, prof.model, light="independent", n_lights=16, settings=settings,
                     reach=np.inf, first_step_tangent=0.0)
    src, dst = _half_edges(current)
    interior = state.interior[ids]
    keep = interior[src] & interior[dst]
    src, dst = src[keep], dst[keep]
    ours = engine.compute(state, ids[src], ids[dst])
    theirs = _profiler_edge_jnds(prof, src, dst, upper_bound=upper, n_lights=16)
    assert src.size > 15_000
    rel = np.abs(ours / theirs - 1)
    assert np.mean(rel > 1e-9) < 5e-4 and rel.max() < 0.02, (np.sum(rel > 1e-9), rel.max())
    # The simplification's own first step along edges (kernel.FIRST_STEP_TANGENT) takes other steps to a first
    # crossing in the same band p in [0.945, 0.95): with beta = 3.6 that band is -0.9 %..+1.0 % of d where the
    # contrast grows linearly (driver module docstring), so two JNDs in it differ by < 2 % there.
    stepped = EdgeJnd(prof.display, prof.camera, prof.model, light="independent", n_lights=16, settings=settings,
                      reach=np.inf)
    assert stepped.first_step_tangent > 0
    ours_t = stepped.compute(state, ids[src], ids[dst])
    rel = np.abs(ours_t / theirs - 1)
    assert np.median(rel) < 2e-3 and np.mean(rel < 0.02) > 0.99, (np.median(rel), np.mean(rel < 0.02))
    assert stepped.evaluations < engine.evaluations
    # ... and the simplifier's own bound is the edge length (1 - 1e-6) where that is smaller (cost.edge_search_bound).
    sample = np.arange(0, src.size, 997)
    capped = EdgeJnd(prof.display, prof.camera, prof.model, light="independent", n_lights=16, settings=settings,
                     first_step_tangent=0.0)
    ours_c = capped.compute(state, ids[src[sample]], ids[dst[sample]])
    bounds = edge_search_bound(np.linalg.norm(current.vertices[dst[sample]] - current.vertices[src[sample]], axis=1),
                               upper)
    theirs_c = [prof.thresholds(direction=np.tile(current.vertices[b] - current.vertices[a], (current.n_vertices, 1)),
                                light="independent", n_lights=16, upper_bound=float(bd), vertices=[a]).jnd[0]
                for a, b, bd in zip(src[sample], dst[sample], bounds)]
    np.testing.assert_allclose(ours_c, theirs_c, rtol=1e-9, atol=0)


def _spot_interior_half_edges(mesh_path):
    """spot.obj's simplification state, its exact edge-JND engine at 16 lights, and every interior half-edge."""
    simplifier = Simplifier(load_mesh(mesh_path("spot.obj")), options=SimplifyOptions(n_lights=16))
    state = simplifier.state
    src, dst = _half_edges(Mesh(state.pos, state.faces, "spot"))
    keep = state.interior[src] & state.interior[dst]
    return state, simplifier.jnd, src[keep], dst[keep]


def test_a_test_displacement_proves_the_jnd_below_it_and_changes_nothing_else(mesh_path):
    """EdgeJnd.compute's ``test_at``: where the visibility there reaches the threshold, the search's JND is below it.

    The first-crossing search proves every displacement up to its JND invisible, so a displacement shown
    visible bounds the JND from above (what lets the simplification set a visible edge aside without its
    JNDs, jnd.simplification.selection).  Checked against the searched JNDs of every interior half-edge of
    spot.obj at 16 lights: a test at 1.5 x the JND proves (the visibility grows past the threshold just
    above the JND on almost every edge), every proof is above the searched JND, a test at 0.5 x proves
    nothing and leaves the searched JNDs the same bit for bit, and a test beyond the bound proves without
    evaluating anything.  The reach-first try (an infinite guess) returns the same JNDs bit for bit.
    """
    state, engine, src, dst = _spot_interior_half_edges(mesh_path)
    jnd = engine.compute(state, src, dst)
    evaluations = engine.evaluations
    assert not engine.last_proved.any()
    above = engine.compute(state, src, dst, test_at=1.5 * jnd)
    proved = engine.last_proved
    assert proved.mean() > 0.9, proved.mean()  # measured: 0.99
    assert np.all(jnd[proved] < above[proved]) and np.array_equal(above[proved], 1.5 * jnd[proved])
    np.testing.assert_array_equal(above[~proved], jnd[~proved])  # not proved: searched as without the test
    below = engine.compute(state, src, dst, test_at=0.5 * jnd)
    assert not engine.last_proved.any()
    np.testing.assert_array_equal(below, jnd)
    length = np.linalg.norm(state.pos[dst] - state.pos[src], axis=1)
    before = engine.evaluations
    beyond = engine.compute(state, src, dst, test_at=2.0 * length)
    assert engine.last_proved.all() and engine.evaluations == before and np.array_equal(beyond, 2.0 * length)
    reach_first = engine.compute(state, src, dst, guess=np.full(src.size, np.inf))
    np.testing.assert_array_equal(reach_first, jnd)
    assert engine.proofs == int(proved.sum()) + src.size and engine.evaluations > evaluations


def test_one_preparation_per_vertex_serves_all_its_edges_bit_for_bit(mesh_path):
    """EdgeJnd.compute prepares a vertex's state at d = 0 once for all of its requests in a call (the searches
    never write that state, jnd.kernel._alloc's buffer 0, and keep the masking terms they compute).  Each
    request must come out as if it had been alone: every interior half-edge of spot.obj at 16 lights in one
    call, against rounds in which no vertex has two requests (the k-th edge of every vertex in round k), with
    searches, reach-first tries and tests (at 1.5 x the JND, which prove, and 0.5 x, which fall back to the
    search) mixed along each vertex's edges so that a request follows every other kind."""
    state, engine, src, dst = _spot_interior_half_edges(mesh_path)
    plain = engine.compute(state, src, dst)
    kind = np.arange(src.size) % 4  # 0 search, 1 reach-first, 2 a test that proves, 3 a test that searches
    guess = np.where(kind == 1, np.inf, 0.0)
    test_at = np.select([kind == 2, kind == 3], [1.5 * plain, 0.5 * plain], 0.0)
    together = engine.compute(state, src, dst, guess=guess, test_at=test_at)
    proved_together = engine.last_proved.copy()
    order = np.argsort(src, kind="stable")
    rank = np.empty(src.size, dtype=np.int64)
    rank[order] = np.arange(src.size) - np.searchsorted(src[order], src[order])  # k-th edge of its vertex
    assert np.bincount(src).max() > 4  # vertices with many requests in the one call
    alone = np.empty(src.size)
    proved_alone = np.zeros(src.size, dtype=bool)
    for k in range(rank.max() + 1):
        sel = np.flatnonzero(rank == k)
        alone[sel] = engine.compute(state, src[sel], dst[sel], guess=guess[sel], test_at=test_at[sel])
        proved_alone[sel] = engine.last_proved
    np.testing.assert_array_equal(together, alone)
    np.testing.assert_array_equal(proved_together, proved_alone)
    assert proved_together[kind == 2].mean() > 0.9 and not proved_together[kind == 3].any()
    np.testing.assert_array_equal(together[kind < 2], plain[kind < 2])
    np.testing.assert_array_equal(together[kind == 3], plain[kind == 3])


def fresh_collapsible(original: Mesh, result, simplifier: Simplifier) -> int:
    """Edges of the output that a *fresh* computation would still collapse: valid and cost <= 0.

    Everything is computed from scratch on the output mesh (a new state, every edge JND of every
    half-edge; the engine equals a Profiler of that mesh, test above), with the input mesh's vertex
    normals for the flip test, as the simplifier uses.
    """
    out = result.mesh
    topo = build_topology(out)
    state = MeshState.from_topology(topo, ~boundary_vertices(topo))
    state.normals0[:] = simplifier.topology.vertex_normals[result.vertex_ids]
    src, dst = _half_edges(out)
    keep = state.interior[src] & state.interior[dst]
    src, dst = src[keep], dst[keep]
    jnd = simplifier.jnd.compute(state, src, dst)
    key = src * out.n_vertices + dst
    srt = np.argsort(key)
    rev = srt[np.searchsorted(key[srt], dst * out.n_vertices + src)]
    cost = edge_cost(jnd, jnd[rev], np.linalg.norm(out.vertices[dst] - out.vertices[src], axis=1))
    cand = np.flatnonzero((cost <= 0) & (src < dst))
    t = collapse_fraction(jnd[cand], jnd[rev][cand])[:, None]
    p = out.vertices[src[cand]] + t * (out.vertices[dst[cand]] - out.vertices[src[cand]])
    return sum(_valid(state, a, b, q) for a, b, q in zip(src[cand], dst[cand], p))


def test_spot_stops_by_itself_and_fresh_jnds_agree(mesh_path):
    mesh = load_mesh(mesh_path("spot.obj"))
    simplifier = Simplifier(mesh, options=SimplifyOptions(n_lights=16))
    r = simplifier.run()
    assert r.stopped == "jnd" and 0 < r.collapses == r.vertices_before - r.vertices_after
    assert r.max_cost <= 0
    # The incremental updates left nothing out: recomputing every JND of the output from scratch finds
    # no valid edge with cost <= 0.
    assert fresh_collapsible(mesh, r, simplifier) == 0
    assert manifold_report(r.mesh)["valid_manifold"] and flipped_faces(r.mesh, mesh).sum() == 0
    # edges set aside as proved visible (a displacement below their length shown visible) are among those
    # the fresh check above searched: none of them could be collapsed
    assert r.jnd_proofs > 0
    # every search is counted under its flag value, those with FLAG_NON_MONOTONE (16) among them
    counts = simplifier.jnd.flag_counts
    assert counts.sum() == simplifier.jnd.queries  # the run's and fresh_collapsible's
    assert counts[kernel.FLAG_NON_MONOTONE:].sum() > 0  # spot.obj has such edges (404 of 19,122 searches at 16 lights, measured)


def test_fig15_invisible_part_is_simplified_visible_noise_is_kept(rng):
    # Paper Fig. 15: noise above the JND survives, flat (or sub-threshold) parts are simplified.
    mesh = plane(24, rng=rng, noise_left=0.01)
    r = simplify(mesh, options=SimplifyOptions(n_lights=16))
    topo = build_topology(mesh)
    kept = r.vertex_ids
    p = topo.positions
    inside = (p[:, 1] > 0) & (p[:, 1] < 1)
    interior_left = (p[:, 0] < 0.5) & (p[:, 0] > 0) & inside
    interior_right = (p[:, 0] > 0.5) & (p[:, 0] < 1) & inside
    # Measured (seed 20161101): 85 % of the noisy half kept, under 10 % of the flat half.  The noisy
    # vertices that go are inside patches whose vertices drew the same sign, which are coplanar
    # (a translated piece of the plane) so their collapses are invisible too.
    assert np.isin(np.flatnonzero(interior_left), kept).mean() > 0.8
    assert np.isin(np.flatnonzero(interior_right), kept).mean() < 0.15
    before, after = manifold_report(mesh), manifold_report(r.mesh)
    assert after["valid_manifold"] and after["boundary_loops"] == before["boundary_loops"] == 1
    # Boundary vertices are never moved or removed.
    boundary = (p[:, 0] == 0) | (p[:, 0] == 1) | (p[:, 1] == 0) | (p[:, 1] == 1)
    ids = np.flatnonzero(boundary)
    assert np.isin(ids, kept).all()
    np.testing.assert_array_equal(r.mesh.vertices[np.searchsorted(kept, ids)], p[ids])
    assert flipped_faces(r.mesh, mesh).sum() == 0


def test_target_vertices_goes_past_the_jnd_stop_and_runs_chain(mesh_path):
    mesh = load_mesh(mesh_path("spot.obj"))
    options = SimplifyOptions(n_lights=8, target_vertices=1500)
    r = simplify(mesh, options=options)
    assert r.vertices_after == 1500 and r.stopped == "target" and r.max_cost > 0
    rep = manifold_report(r.mesh)
    assert rep["valid_manifold"] and rep["euler_characteristic"] == 2
    assert flipped_faces(r.mesh, mesh).sum() == 0
    # The JND stop, then on to the target from there, is the same run (the "5 % more" mesh of --compare).
    chained = Simplifier(mesh, options=SimplifyOptions(n_lights=8))
    stop = chained.run()
    assert stop.stopped == "jnd" and stop.vertices_after > 1500
    again = chained.run(target_vertices=1500)
    np.testing.assert_array_equal(again.mesh.faces, r.mesh.faces)
    np.testing.assert_array_equal(again.mesh.vertices, r.mesh.vertices)
    # a target above the vertex count left changes nothing
    assert chained.run(target_vertices=2000).collapses == again.collapses


def test_progress_goes_to_a_callback_and_jnd_draws_no_bars():
    seen = []
    r = simplify(plane(12), options=SimplifyOptions(n_lights=8), progress=seen.append)
    stages = [p.stage for p in seen]
    assert stages[0] == "costs" and stages[-1] == "collapses" and set(stages) == {"costs", "collapses"}
    assert seen[-1].collapses == r.collapses and seen[-1].vertices == r.vertices_after
    assert seen[-1].jnd_queries == r.jnd_queries
    costs = [p for p in seen if p.stage == "costs"]
    assert costs[-1].done == costs[-1].total > 0
    # jnd.simplification reports progress; it never imports tqdm (the command line draws the bar).
    for path in (Path(__file__).resolve().parents[1] / "jnd" / "simplification").rglob("*.py"):
        names = {n.name for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.Import)
                 for n in node.names} | {node.module for node in ast.walk(ast.parse(path.read_text()))
                                         if isinstance(node, ast.ImportFrom) and node.module}
        assert "tqdm" not in names, path


# --------------------------------------------------------------------------- dense meshes


def test_dense_meshes(mesh_path, rng):
    from jnd.mrms import surface_index
    from jnd.simplification.dense import perturb_along_normals, split_longest_edges

    mesh = load_mesh(mesh_path("buste.off"))
    sub = midpoint_subdivision(mesh)
    # V + E vertices and 4 F faces; buste.off is closed with chi = 2, so E = V + F - 2 = 24,474.
    assert sub.n_vertices == 8160 + 24474 == 32634 and sub.n_faces == 4 * 16316
    np.testing.assert_array_equal(sub.vertices[:8160], mesh.vertices)
    rep = manifold_report(sub)
    assert rep["valid_manifold"] and rep["euler_characteristic"] == 2
    # The surface is unchanged: every new vertex lies on the original surface.
    dist, _, _ = surface_index(mesh).closest_points(sub.vertices[8160:])
    assert dist.max() < 1e-9 * mesh.diagonal()
    refined = split_longest_edges(sub, 40_000)
    rep = manifold_report(refined)
    assert refined.n_vertices == 40_000 and rep["valid_manifold"] and rep["euler_characteristic"] == 2
    noisy = perturb_along_normals(refined, 0.01, rng)
    step = np.linalg.norm(noisy.vertices - refined.vertices, axis=1)
    f = refined.faces
    longest = np.linalg.norm(refined.vertices[np.roll(f, -1, 1)] - refined.vertices[f], axis=2).max()
    assert 0 < step.max() <= 0.01 * longest
    with pytest.raises(ValueError, match=r"n_vertices=10"):
        split_longest_edges(sub, 10)


# --------------------------------------------------------------------------- acceptance on real meshes


def test_bimba_acceptance(mesh_path):
    """Acceptance: bimba.off stops by itself, valid manifold, no flips, below the JND on average against the original.

    S < 1 is the paper's criterion for a distortion below the visibility threshold (§6.2, Eq. 19).
    MeshLab's quadric collapse at the same size scores lower still on this mesh (0.18 against our 0.25,
    measured; the fast-simplification quadric of the previous version scored higher): on a mesh reduced by
    16 % both are far below 1, and the comparison of the two is the business of ``jndlab simplify --compare``
    (tests/test_apps_simplification_compare.py).
    """
    mesh = load_mesh(mesh_path("bimba.off"))
    r = simplify(mesh)
    before, after = manifold_report(mesh), manifold_report(r.mesh)
    assert r.stopped == "jnd" and r.vertices_after < r.vertices_before
    assert after["valid_manifold"] and after["boundary_loops"] == before["boundary_loops"]
    assert flipped_faces(r.mesh, mesh).sum() == 0
    assert simplification_score(Profiler(mesh), r.mesh).score < 1.0


@pytest.mark.slow
def test_subdivided_buste_stops_where_the_original_stops(mesh_path):
    """The once-subdivided buste.off (32,634 vertices): its midpoints are invisible to remove (they lie on the
    original surface), so its simplification should end about where simplifying buste.off itself ends.

    Measured (this version): buste.off -> 7,342 vertices; subdivided -> 7,285, with 93 of the
    24,474 midpoints left (0.4 %), 96 % of the vertices the direct run keeps also kept, S against
    buste.off 0.35 (the direct run: 0.17).  Midpoints are left where Eq. (17) moved their neighbours
    off the original edge through them (a neighbour collapsed into another midpoint moves a little
    towards it), after which removing them is no longer invisible, or the collapse would flip a face.
    The bounds below leave room around those measurements; the fresh check at the end is exact.
    """
    original = load_mesh(mesh_path("buste.off"))
    direct = simplify(original)
    sub = midpoint_subdivision(original)
    simplifier = Simplifier(sub)
    r = simplifier.run()
    assert r.stopped == "jnd"
    midpoints_left = int(np.sum(r.vertex_ids >= original.n_vertices))
    assert midpoints_left <= 0.01 * 24474  # >= 99 % of the midpoints removed
    assert abs(r.vertices_after - direct.vertices_after) <= 0.01 * direct.vertices_after
    kept = np.isin(direct.vertex_ids, r.vertex_ids).mean()
    print(f"subdivided buste: {r.vertices_after} vertices (direct {direct.vertices_after}), {midpoints_left} midpoints "
          f"left, {100 * kept:.1f} % of the direct run's vertices kept")
    assert kept >= 0.93  # no feature of the original lost: what the direct run keeps, this run keeps
    assert simplification_score(Profiler(original), r.mesh).score < 1.0  # invisible against the original
    assert manifold_report(r.mesh)["valid_manifold"] and flipped_faces(r.mesh, sub).sum() == 0
    assert fresh_collapsible(sub, r, simplifier) == 0
