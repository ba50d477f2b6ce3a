"""MRMS and exact closest points (jnd.mrms)."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from jnd.mesh import Mesh, load_mesh
from jnd.mrms import (
    MrmsReference,
    face_areas,
    mrms,
    sample_surface,
    surface_index,
)
from jnd.surface_kernels import closest_on_triangle as _closest_on_triangle


def grid(n: int = 20, size: float = 1.0) -> Mesh:
    """A flat n x n square grid in the z = 0 plane, normals +z."""
    xs = np.linspace(0.0, size, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(v.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return Mesh(v, f, "grid")


def brute_force(points, mesh):
    tri = mesh.vertices[mesh.faces]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        out[i] = min(np.linalg.norm(p - np.array(_closest_on_triangle(p[0], p[1], p[2], t[0], t[1], t[2]))) for t in tri)
    return out


def test_closest_on_triangle_regions():
    # Hand derivation on the unit right triangle (0,0,0), (1,0,0), (0,1,0): the seven Voronoi regions.
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    cases = {
        (-1.0, -1.0, 2.0): (0, 0, 0),        # vertex a
        (2.0, -0.5, 0.0): (1, 0, 0),         # vertex b
        (-0.5, 3.0, 0.0): (0, 1, 0),         # vertex c
        (0.5, -2.0, 1.0): (0.5, 0, 0),       # edge ab
        (-2.0, 0.25, 0.0): (0, 0.25, 0),     # edge ac
        (1.0, 1.0, 0.0): (0.5, 0.5, 0),      # edge bc
        (0.2, 0.3, -5.0): (0.2, 0.3, 0),     # interior: the projection
    }
    for p, q in cases.items():
        np.testing.assert_allclose(_closest_on_triangle(*p, a, b, c), q, atol=1e-15)


def test_closest_on_degenerate_triangle_uses_its_edges():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([2.0, 0, 0])  # collinear
    np.testing.assert_allclose(_closest_on_triangle(1.5, 1.0, 0.0, a, b, c), (1.5, 0, 0), atol=1e-15)


def test_closest_points_match_brute_force(mesh_path, rng):
    mesh = load_mesh(mesh_path("cow.obj"))
    lo, hi = mesh.bounds()
    # Points near, on and far from the surface (up to 30 % of the box outside it).
    pts = lo + (hi - lo) * (rng.random((150, 3)) * 1.6 - 0.3)
    d, face, closest = surface_index(mesh).closest_points(pts)
    np.testing.assert_allclose(d, brute_force(pts, mesh), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(closest - pts, axis=1), d, atol=1e-12)
    assert face.min() >= 0


def test_sampling_is_stratified_by_area(rng):
    mesh = grid(4)
    pts, face = sample_surface(mesh, 10_000, rng)
    expected = 10_000 * face_areas(mesh) / face_areas(mesh).sum()
    counts = np.bincount(face, minlength=mesh.n_faces)
    assert np.all((counts == np.floor(expected)) | (counts == np.ceil(expected)))
    assert np.all(np.abs(pts[:, 2]) == 0) and pts[:, :2].min() >= 0 and pts[:, :2].max() <= 1


def test_the_compiled_sampler_gives_the_numpy_formulas_points_bit_for_bit(mesh_path):
    # The module docstring's rule written in numpy, as sample_surface computed it before it was compiled:
    # face f's k-th sample is R2 point k from the face's random offset, through the sqrt map.
    from jnd.mrms import _R2_STEP

    mesh = load_mesh(mesh_path("bimba.off"))
    pts, face = sample_surface(mesh, 50_000, np.random.default_rng(7))
    rng = np.random.default_rng(7)
    area = face_areas(mesh)
    extra, offset = rng.random(mesh.n_faces), rng.random((mesh.n_faces, 2))
    expected = 50_000 * area / area.sum()
    count = (np.floor(expected) + (extra < expected - np.floor(expected))).astype(np.int64)
    ref_face = np.repeat(np.arange(mesh.n_faces), count)
    k = np.arange(ref_face.size) - np.repeat(np.cumsum(count) - count, count)
    r = np.mod(offset[ref_face] + k[:, None] * _R2_STEP[None, :], 1.0)
    r1, r2 = np.sqrt(r[:, 0]), r[:, 1]
    corner = mesh.faces[ref_face]
    ref = (1.0 - r1)[:, None] * mesh.vertices[corner[:, 0]]
    ref += (r1 * (1.0 - r2))[:, None] * mesh.vertices[corner[:, 1]]
    ref += (r1 * r2)[:, None] * mesh.vertices[corner[:, 2]]
    assert np.array_equal(face, ref_face)
    assert np.array_equal(pts, ref)


def test_mrms_of_a_mesh_with_itself_is_zero(mesh_path):
    mesh = load_mesh(mesh_path("bimba.off"))
    r = mrms(mesh, mesh, n_samples=20_000)
    # Zero up to the rounding of the sample positions (coordinates ~1, float64 eps 2.2e-16).
    assert r.mrms <= 1e-15 and r.a_to_b.rms <= 1e-15 and r.b_to_a.rms <= 1e-15


@pytest.mark.parametrize("t_rel", [1e-4, 1e-3, 1e-2])
def test_translation_along_a_flat_faces_normal_gives_t(t_rel):
    # Every point of a plane is at distance t from its copy translated by t along the normal
    # (the copy covers the same x-y square), so MRMS = t / diagonal of the union box.
    mesh = grid(16, size=2.0)
    diag = mesh.diagonal()
    t = t_rel * diag
    moved = mesh.with_vertices(mesh.vertices + [0.0, 0.0, t])
    r = mrms(mesh, moved, n_samples=20_000)
    assert r.mrms == pytest.approx(t_rel, rel=0.01)
    assert r.mrms_abs == pytest.approx(t, rel=1e-9)
    assert r.diagonal == pytest.approx(np.hypot(diag, t), rel=1e-12)


def test_mrms_is_symmetric_exactly(mesh_path, rng):
    mesh = load_mesh(mesh_path("cow.obj"))
    other = mesh.with_vertices(mesh.vertices + rng.normal(scale=1e-3 * mesh.diagonal(), size=mesh.vertices.shape))
    ab = mrms(mesh, other, n_samples=20_000, seed=3)
    ba = mrms(other, mesh, n_samples=20_000, seed=3)
    assert ab.mrms == ba.mrms
    assert ab.a_to_b.rms == ba.b_to_a.rms and ab.b_to_a.rms == ba.a_to_b.rms


def test_mrms_error_estimate_covers_the_seed_to_seed_spread(mesh_path, rng):
    mesh = load_mesh(mesh_path("cow.obj"))
    other = mesh.with_vertices(mesh.vertices + rng.normal(scale=1e-3 * mesh.diagonal(), size=mesh.vertices.shape))
    results = [mrms(mesh, other, n_samples=5_000, seed=s) for s in range(8)]
    values = np.array([r.mrms for r in results])
    assert values.std(ddof=1) <= 2.0 * np.mean([r.stderr for r in results])
    assert all(4_800 < r.a_to_b.n_samples < 5_200 for r in results)


def test_reference_reuse_equals_mrms(mesh_path, rng):
    mesh = load_mesh(mesh_path("cow.obj"))
    other = mesh.with_vertices(mesh.vertices + rng.normal(scale=1e-3, size=mesh.vertices.shape))
    assert MrmsReference(mesh, n_samples=5_000, seed=2).mrms(other).mrms == mrms(mesh, other, n_samples=5_000, seed=2).mrms


def test_bad_sample_counts_are_refused():
    mesh = grid(2)
    with pytest.raises(ValueError, match=r"n_samples=10: must be a whole number >= 100"):
        mrms(mesh, mesh, n_samples=10)
    with pytest.raises(ValueError, match=r"zero area"):
        sample_surface(Mesh(np.zeros((3, 3)), [[0, 1, 2]]), 100, np.random.default_rng(0))


# --------------------------------------------------------------------------- the closest-point hierarchy (issue 16)


def raw_mesh(path) -> Mesh:
    """The file's arrays as trimesh reads them (process=False), independent of jnd's loader."""
    import trimesh

    t = trimesh.load(path, process=False)
    return Mesh(np.asarray(t.vertices, dtype=float), np.asarray(t.faces, dtype=np.int64), path.name)


def perturbed(mesh: Mesh, kind: str, seed: int = 0) -> Mesh:
    """A noisy copy: random unit directions; 'near' moves every vertex up to 0.2 % of the diagonal, 'far' also
    moves half of them by 10 % of it (the spikes ``noise --light front`` makes where the search bound is used)."""
    rng = np.random.default_rng(seed)
    n = mesh.vertices.shape[0]
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    diag = float(np.linalg.norm(mesh.vertices.max(0) - mesh.vertices.min(0)))
    if kind == "near":
        mag = rng.uniform(0, 2e-3 * diag, n)
    else:
        mag = np.where(rng.random(n) < 0.5, 0.1 * diag, rng.uniform(0, 2e-3 * diag, n))
    return Mesh(mesh.vertices + mag[:, None] * d, mesh.faces, kind)


# MRMS of the previous implementation (the sparse uniform grid of jnd/mrms.py at commit 4c08ab9), same meshes,
# samples and seed: (mrms, stderr) as it printed them.
PREVIOUS = {
    ("cow.obj", "near", 20_000): (0.00046838395574806067, 2.5063194890263575e-06),
    ("cow.obj", "far", 20_000): (0.025158035168537648, 0.0001170295486894765),
    ("bimba.off", "near", 50_000): (0.0004654643844642058, 1.6278932093826568e-06),
    ("bimba.off", "far", 50_000): (0.024802799832172418, 7.346503369999974e-05),
}


@pytest.mark.parametrize("key", sorted(PREVIOUS))
def test_mrms_agrees_with_the_previous_implementation(mesh_path, key):
    """Acceptance (issue 16): MRMS values agree with the previous implementation within its standard error."""
    name, kind, n = key
    mesh = raw_mesh(mesh_path(name))
    r = mrms(mesh, perturbed(mesh, kind), n_samples=n, seed=0)
    old, old_se = PREVIOUS[key]
    assert abs(r.mrms - old) <= old_se
    # Same samples and exact distances both times: equal up to rounding, far inside the error.
    assert r.mrms == pytest.approx(old, rel=1e-9) and r.stderr == pytest.approx(old_se, rel=1e-6)


def test_far_closest_points_equal_libigl(mesh_path, rng):
    """The spiky copy's distances equal libigl's exact point_mesh_squared_distance (AABB tree, a reference tool)."""
    import igl

    mesh = raw_mesh(mesh_path("bimba.off"))
    far = perturbed(mesh, "far")
    for target, pts in ((far, sample_surface(mesh, 20_000, rng)[0]), (mesh, sample_surface(far, 20_000, rng)[0])):
        d, face, closest = surface_index(target).closest_points(pts)
        d2_igl, _, _ = igl.point_mesh_squared_distance(pts, target.vertices, target.faces)
        np.testing.assert_allclose(d * d, d2_igl, rtol=1e-9, atol=1e-15)
        # The face reported holds the closest point: its own distance is the minimum.
        tri = target.vertices[target.faces[face]]
        own = np.array([np.linalg.norm(p - np.array(_closest_on_triangle(*p, *t))) for p, t in zip(pts[:500], tri[:500])])
        np.testing.assert_allclose(own, d[:500], rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(closest - pts, axis=1), d, rtol=1e-12, atol=1e-15)


def test_long_faces_are_split_into_pieces_that_cover_them():
    # One needle (100 x 1) among ten small faces: the needle is split until no piece edge exceeds the
    # limit, its pieces' areas add up to its area, and distances equal those to the unsplit needle.
    from jnd.closest import surface_index as build

    small = np.array([[0.0, 0, 1], [0.5, 0, 1], [0, 0.5, 1]])
    v = np.vstack([[[0.0, 0, 0], [100.0, 0, 0], [0.0, 1.0, 0]]] + [small + [10.0 * k, 0, 0] for k in range(10)])
    f = np.arange(v.shape[0]).reshape(-1, 3)
    idx = build(v, f)
    needle = idx.pieces[idx.piece_face == 0]
    edges = np.linalg.norm(needle - np.roll(needle, 1, axis=1), axis=2)
    assert needle.shape[0] > 1 and edges.max() <= idx.piece_edge * (1 + 1e-12)
    area = 0.5 * np.linalg.norm(np.cross(needle[:, 1] - needle[:, 0], needle[:, 2] - needle[:, 0]), axis=1).sum()
    assert area == pytest.approx(50.0, rel=1e-12)
    pts = np.random.default_rng(1).uniform([-5, -5, -5], [105, 5, 5], size=(2000, 3))
    d, face, _ = idx.closest_points(pts)
    np.testing.assert_allclose(d, brute_force(pts, Mesh(v, f)), rtol=0, atol=1e-12)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="one numba thread: nothing to compare the serial run with")
def test_results_do_not_depend_on_the_number_of_threads(mesh_path):
    mesh = raw_mesh(mesh_path("cow.obj"))
    pts, _ = sample_surface(perturbed(mesh, "far"), 30_000, np.random.default_rng(4))
    idx = surface_index(mesh)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = idx.closest_points(pts)
        numba.set_num_threads(before)
        many = idx.closest_points(pts)
    finally:
        numba.set_num_threads(before)
    for a, b in zip(one, many):
        np.testing.assert_array_equal(a, b)
