"""The vectorised topology build gives exactly the arrays of the implementation it replaced.

The reference is the previous ``jnd.topology`` (commit 4c08ab9) kept verbatim in
``tests/topology_reference.py``; every array and count must be identical (bit for bit for the
float arrays), on every shared mesh and on small meshes with each special case.
"""

from __future__ import annotations

import numpy as np
import pytest

import topology_reference as old
from jnd.mesh import Mesh, load_mesh
from jnd.topology import build_topology, pair_faces, sort_keys

SHARED = ["buste.off", "bimba.off", "rocker-arm.obj", "stanford-bunny.obj", "horse.ply", "nefertiti.obj",
          "cow.obj", "spot.obj", "igea.ply"]
FIELDS = ["positions", "file_to_merged", "faces", "face_normals", "pairs", "vertex_normals", "vertex_ptr",
          "vertex_pair", "vertex_role", "alpha_bar", "reference_neighbour"]
#: The index arrays stored narrower than the reference's int64 (the same values): about 10 MiB less
#: on horse.ply's 145,449 pairs and 581,796 incidences (issue 16's 180 MiB peak).
NARROW = {"pairs": np.int32, "vertex_pair": np.int32, "vertex_role": np.int8}


def assert_same_topology(mesh: Mesh) -> None:
    new, ref = build_topology(mesh), old.build_topology(Mesh(mesh.vertices, mesh.faces, mesh.source))
    for name in FIELDS:
        a, b = getattr(new, name), getattr(ref, name)
        assert a.dtype == NARROW.get(name, b.dtype) and a.shape == b.shape, (name, a.dtype)
        np.testing.assert_array_equal(a, b, err_msg=f"{mesh.source}: {name}")
    assert new.counts == ref.counts
    for x, y in zip(new.pair_normals(), ref.pair_normals()):
        np.testing.assert_array_equal(x, y, err_msg=f"{mesh.source}: pair_normals")


@pytest.mark.parametrize("name", SHARED)
def test_shared_meshes_match_the_previous_implementation(mesh_path, name):
    # The file's own winding (the reference implementation never reoriented).
    assert_same_topology(load_mesh(mesh_path(name), orient=False))


@pytest.mark.parametrize("name", ["horse.ply", "cow.obj"])
def test_oriented_meshes_match_the_previous_implementation(mesh_path, rng, name):
    # The oriented mesh reuses the edge map orientation computed (remapped for the flipped faces).
    mesh = load_mesh(mesh_path(name))
    assert_same_topology(mesh)
    flip = rng.random(mesh.n_faces) < 0.3
    faces = mesh.faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    from jnd.orientation import orient

    fixed = orient(Mesh(mesh.vertices, faces, "scrambled"))
    assert fixed.orientation.faces_flipped == int(flip.sum())
    assert "_edge_map_valid" in fixed.__dict__
    assert_same_topology(fixed)


def test_special_cases_match_the_previous_implementation(rng):
    # Duplicated vertices (-0.0 and 0.0 among them), an unreferenced vertex, a degenerate face, a
    # non-manifold edge, an inconsistent edge and a folded pair.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 1], [-0.0, 0, 0], [9, 9, 9],
                  [5, 0, 0], [6, 0, 0], [5, 1, 0], [6, 1, 0], [2, 2, 2]], float)
    f = np.array([[0, 1, 2], [1, 3, 2], [1, 2, 4], [5, 4, 1], [7, 8, 9], [8, 9, 10], [0, 0, 11],
                  [0, 1, 4], [1, 0, 4]])
    assert_same_topology(Mesh(v, f, "special"))
    # A random soup: every face on its own copies of shuffled grid vertices.
    grid = rng.integers(0, 4, size=(60, 3)).astype(float)
    faces = rng.integers(0, 60, size=(200, 3))
    assert_same_topology(Mesh(grid, faces, "soup"))


def test_sort_keys_is_a_stable_argsort(rng):
    keys = rng.integers(0, 50, size=10_000)
    np.testing.assert_array_equal(sort_keys(keys, 50), np.argsort(keys, kind="stable"))
    big = rng.integers(0, 2**62, size=1000)  # key and index do not fit in 63 bits: argsort path
    np.testing.assert_array_equal(sort_keys(big, 2**62), np.argsort(big, kind="stable"))


def test_sort_keys_in_place_is_the_same_stable_argsort(rng):
    # More keys than one block of or-ed indices (_CHUNK), and the argsort path when keys are too large.
    from jnd.topology import _CHUNK, _sort_keys_in_place

    keys = rng.integers(0, 700, size=3 * _CHUNK + 17)
    np.testing.assert_array_equal(_sort_keys_in_place(keys.copy(), 700), np.argsort(keys, kind="stable"))
    big = rng.integers(0, 2**62, size=1000)
    np.testing.assert_array_equal(_sort_keys_in_place(big.copy(), 2**62), np.argsort(big, kind="stable"))


def test_topology_is_built_once_per_mesh(mesh_path):
    # The profile, roughness and the benchmarks ask for the topology of one mesh more than once.
    mesh = load_mesh(mesh_path("cow.obj"))
    assert build_topology(mesh) is build_topology(mesh)
    assert build_topology(mesh.with_vertices(mesh.vertices * 2.0)) is not build_topology(mesh)


@pytest.mark.parametrize("name", ["stanford-bunny.obj", "cow.obj"])
def test_referenced_vertices_are_those_np_unique_selects(mesh_path, name):
    # stanford-bunny.obj has 1,113 unreferenced vertices (meshes README); cow.obj none.
    mesh = load_mesh(mesh_path(name))
    expected = mesh.vertices[np.unique(mesh.faces)]
    np.testing.assert_array_equal(mesh.referenced_vertices(), expected)
    fresh = Mesh(mesh.vertices, mesh.faces, "no cached merge")
    np.testing.assert_array_equal(fresh.referenced_vertices(), expected)
    np.testing.assert_array_equal(fresh.bounds(), np.stack([expected.min(axis=0), expected.max(axis=0)]))


def test_pair_faces_matches_the_previous_implementation(rng):
    faces = rng.integers(0, 30, size=(300, 3))
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    a, b = pair_faces(faces, 30), old.pair_faces(faces, 30)
    np.testing.assert_array_equal(a.pairs, b.pairs)
    np.testing.assert_array_equal(a.pair_faces, b.pair_faces)
    assert (a.boundary_edges, a.nonmanifold_edges, a.inconsistent_edges, a.folded_pairs) == \
        (b.boundary_edges, b.nonmanifold_edges, b.inconsistent_edges, b.folded_pairs)
