"""Mesh reading, validation and topology; bad inputs through the CLI."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import trimesh

from jnd.errors import MeshError
from jnd.mesh import Mesh, load_mesh
from jnd.topology import ROLE_A, ROLE_B, ROLE_E0, ROLE_E1, build_topology

TETRA_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # outward-facing


def test_tetrahedron_topology():
    topo = build_topology(Mesh(TETRA_V, TETRA_F))
    # 6 edges, all interior and consistently oriented: 6 face pairs.
    assert topo.n_pairs == 6
    assert topo.counts["boundary_edges"] == 0
    # Every vertex has 3 incident edges (roles e0/e1) and 3 opposite edges (roles a/b): 6 pairs each.
    for v in range(4):
        roles = topo.vertex_role[topo.vertex_ptr[v]:topo.vertex_ptr[v + 1]]
        assert np.sum((roles == ROLE_E0) | (roles == ROLE_E1)) == 3
        assert np.sum((roles == ROLE_A) | (roles == ROLE_B)) == 3
    # Outward normals: the (1,1,1) face's normal is (1,1,1)/sqrt(3).
    assert np.allclose(topo.face_normals[3], np.ones(3) / np.sqrt(3))
    # Pair convention: face A = (e0, e1, a) has the winding of a mesh face.
    faces = {tuple(np.roll(f, k)) for f in TETRA_F for k in range(3)}
    for e0, e1, a, b in topo.pairs:
        assert (e0, e1, a) in faces and (e1, e0, b) in faces


def test_boundary_nonmanifold_degenerate_and_inconsistent_edges_are_counted():
    # Two triangles sharing an edge (one pair), plus a third on the same edge (non-manifold),
    # plus a degenerate face, plus a pair with inconsistent winding.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 1],
                  [5, 0, 0], [6, 0, 0], [5, 1, 0], [6, 1, 0], [7, 7, 7]], float)
    f = np.array([[0, 1, 2], [1, 3, 2], [1, 2, 4],  # edge 1-2 has three faces
                  [5, 6, 7], [6, 7, 8],            # inconsistent: both traverse 6->7
                  [0, 0, 9]])                       # degenerate (repeated index)
    topo = build_topology(Mesh(v, f))
    assert topo.counts["nonmanifold_edges"] == 1
    assert topo.counts["inconsistent_edges"] == 1
    assert topo.counts["degenerate_faces"] == 1
    assert topo.n_pairs == 0
    assert "non-manifold" in topo.summary() and "degenerate" in topo.summary()


def test_duplicate_positions_are_merged_like_an_stl(tmp_path, mesh_path):
    cow = load_mesh(mesh_path("cow.obj"))
    stl = tmp_path / "cow.stl"
    trimesh.Trimesh(cow.vertices, cow.faces, process=False).export(stl)
    soup = load_mesh(stl)
    assert soup.n_vertices == 3 * cow.n_faces  # STL stores every corner
    a, b = build_topology(cow), build_topology(soup)
    assert b.counts["merged_vertices"] == 3 * cow.n_faces - cow.n_vertices
    assert a.n_pairs == b.n_pairs


def test_obj_keeps_file_indexing_and_counts_unreferenced(mesh_path):
    bunny = load_mesh(mesh_path("stanford-bunny.obj"))
    # README: 35,947 'v' lines, 34,834 referenced by faces, 223 boundary edges.
    assert bunny.n_vertices == 35947
    topo = build_topology(bunny)
    assert topo.counts["unreferenced_vertices"] == 35947 - 34834
    assert topo.counts["boundary_edges"] == 223
    # The first 'v' line of the file is vertex 0.
    first = next(ln for ln in mesh_path("stanford-bunny.obj").read_text().splitlines() if ln.startswith("v "))
    np.testing.assert_allclose(bunny.vertices[0], [float(x) for x in first.split()[1:4]])


def test_obj_with_texture_keeps_v_lines(mesh_path):
    spot = load_mesh(mesh_path("spot.obj"))
    n_v = sum(1 for ln in mesh_path("spot.obj").read_text().splitlines() if ln.startswith("v "))
    assert spot.n_vertices == n_v == 2930  # trimesh would split seams into 3,225 vertices


def test_tab_separated_obj_reads_correctly(tmp_path):
    # trimesh returns an empty mesh for this file (DESIGN.md); ours reads the faces.
    path = tmp_path / "tabs.obj"
    path.write_text("v\t0\t0\t0\nv\t1\t0\t0\nv\t0\t1\t0\nv\t1\t1\t0\nf\t1\t2\t3\nf\t2\t4\t3\n")
    m = load_mesh(path)
    assert (m.n_vertices, m.n_faces) == (4, 2)


def test_polygons_are_triangulated(tmp_path):
    path = tmp_path / "quad.off"
    path.write_text("OFF\n5 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 1.5 0\n5 0 1 2 4 3\n")
    m = load_mesh(path)
    assert m.n_faces == 3
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 4], [0, 4, 3]])


def test_tristrip_ply_is_converted(mesh_path):
    igea = load_mesh(mesh_path("igea.ply"))
    assert igea.n_vertices == 134345
    topo = build_topology(igea)
    # A closed surface: every edge interior and consistently oriented, so the strips' alternating
    # winding was undone correctly (a wrong parity would make edges inconsistent).
    assert topo.counts["boundary_edges"] == 0
    assert topo.counts["inconsistent_edges"] == 0
    assert topo.n_pairs * 2 == topo.faces.shape[0] * 3


def _jndlab(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


BAD_FILES = {
    "empty.obj": ("", "the file is empty"),
    "points.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "has no faces"),
    "nan.obj": ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite coordinates"),
    "inf.off": ("OFF\n3 1 0\n0 0 0\n1 inf 0\n0 1 0\n3 0 1 2\n", "NaN or infinite coordinates"),
    "badindex.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "face indices must be in"),
    "garbage.ply": ("this is not a ply file\n", "not a PLY file"),
    "broken.off": ("OFF\n3 1 0\n0 0 0\n", "malformed OFF"),
    "strips.ply": ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                   "element tristrips 1\nproperty list int int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
                   "has no faces"),
    "mesh.xyz": ("1 2 3\n", "unsupported mesh format"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_mesh_files_give_one_line_errors_through_the_cli(tmp_path, name):
    text, message = BAD_FILES[name]
    path = tmp_path / name
    path.write_text(text)
    res = _jndlab("profile", path, "-o", tmp_path / "out.ply")
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert message in lines[0] and str(path) in lines[0]
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "out.ply").exists()


def test_missing_and_unreadable_files(tmp_path):
    res = _jndlab("profile", tmp_path / "absent.obj", "-o", tmp_path / "o.ply")
    assert res.returncode == 2 and "no such mesh file" in res.stderr
    folder = tmp_path / "dir.obj"
    folder.mkdir()
    res = _jndlab("profile", folder, "-o", tmp_path / "o.ply")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_loader_errors_are_mesh_errors(tmp_path):
    path = tmp_path / "x.obj"
    path.write_text("v 0 0 0\nf 1 2 x\n")
    with pytest.raises(MeshError, match=r"x.obj:2: face corner 'x' is not a vertex index"):
        load_mesh(path)


def test_triangle_strips_are_converted_like_the_strip_by_strip_loop(rng):
    from jnd.mesh import _strips_to_triangles

    def by_loop(strips):  # the previous implementation: one strip at a time
        ends = np.flatnonzero(strips < 0)
        starts = np.concatenate([[0], ends[:-1] + 1])
        tris = []
        for s0, e in zip(starts, ends):
            s = strips[s0:e]
            for i in range(s.size - 2):
                tris.append((s[i + 1], s[i], s[i + 2]) if i % 2 else (s[i], s[i + 1], s[i + 2]))
        t = np.array(tris, dtype=np.int64).reshape(-1, 3)
        return t[(t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])]

    for _ in range(300):
        strips = np.append(rng.integers(-1, 6, size=rng.integers(0, 40)), -1)
        np.testing.assert_array_equal(_strips_to_triangles(strips), by_loop(strips))


@pytest.mark.parametrize("name", ["bimba.off", "buste.off"])
def test_off_fast_path_reads_what_the_line_by_line_reader_reads(mesh_path, name):
    from jnd.mesh import _read_off, _read_off_triangles

    path = mesh_path(name)
    text = path.read_text()
    fast = _read_off_triangles(text)
    assert fast is not None  # the shared meshes are plain triangle OFF files
    slow = _read_off(("# a comment: the line-by-line reader\n" + text).encode(), path)
    assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1])
    assert fast[1].dtype == np.int64 and fast[0].shape == (int(text.split()[1]), 3)


@pytest.mark.parametrize("text", [
    "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2 255 0 0\n",  # a face colour: ignored by the line reader
    "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n4 1 3 2 0\n",  # a quad
    "OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",  # counts on the OFF line
])
def test_off_files_the_fast_path_declines_are_read_line_by_line(tmp_path, text):
    from jnd.mesh import _read_off_triangles

    path = tmp_path / "m.off"
    path.write_text(text)
    mesh = load_mesh(path)
    assert mesh.n_vertices == int(text.split()[1]) and np.all(mesh.faces[0] == [0, 1, 2])
    if "255" in text or "\n4 " in text:
        assert _read_off_triangles(text) is None
