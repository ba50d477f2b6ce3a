"""The JND PLY as the field's tools read it: MeshLab (pymeshlab), trimesh, plyfile and jndlab itself."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import trimesh

from experiments.outputs import ply_with_values, write_values
from jnd.mesh import Mesh, load_mesh, read_vertex_property


@pytest.fixture(scope="module")
def buste_profile(tmp_path_factory, mesh_path):
    out = tmp_path_factory.mktemp("ply") / "buste_jnd.ply"
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "profile", mesh_path("buste.off"), "-o", out],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return out


def test_meshlab_reads_quality_equal_to_jnd(buste_profile, mesh_path):
    import pymeshlab

    jnd = read_vertex_property(buste_profile, "jnd")
    assert np.all(np.isfinite(jnd)) and jnd.min() > 0
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(buste_profile))
    m = ms.current_mesh()
    buste = load_mesh(mesh_path("buste.off"))
    assert m.vertex_number() == buste.n_vertices and m.face_number() == buste.n_faces
    quality = m.vertex_scalar_array()
    # jnd is stored as float32; MeshLab's quality is the same float32 value, widened.
    np.testing.assert_array_equal(quality, jnd)
    np.testing.assert_array_equal(m.vertex_matrix(), buste.vertices)  # double coordinates, file order
    # MeshLab's own "Colorize by vertex quality" runs on it and colours by the JND.
    ms.compute_color_from_scalar_per_vertex()
    colours = ms.current_mesh().vertex_color_matrix()
    assert len(np.unique(colours.round(3), axis=0)) > 10


def test_trimesh_and_plyfile_read_every_property(buste_profile):
    from plyfile import PlyData

    ply = PlyData.read(str(buste_profile))
    names = [p.name for p in ply["vertex"].properties]
    assert names == ["x", "y", "z", "jnd", "jnd_flags", "quality"]
    assert [p.val_dtype for p in ply["vertex"].properties] == ["f8", "f8", "f8", "f4", "i4", "f4"]
    # trimesh keeps the PLY's raw vertex table (every property) in its metadata.
    t = trimesh.load(buste_profile, process=False)
    raw = t.metadata["_ply_raw"]["vertex"]["data"]
    np.testing.assert_array_equal(raw["quality"], ply["vertex"]["jnd"])
    np.testing.assert_array_equal(raw["jnd_flags"], ply["vertex"]["jnd_flags"])
    np.testing.assert_array_equal(t.vertices, np.stack([ply["vertex"][k] for k in "xyz"], axis=1))


def _plyfile_bytes(mesh, vert_fields: dict) -> bytes:
    """The PLY that plyfile writes for the same vertex and face elements (the previous writer of jndlab)."""
    import io

    from plyfile import PlyData, PlyElement

    vert = np.empty(mesh.n_vertices, dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
                    + [(k, v.dtype.str) for k, v in vert_fields.items()])
    for k, c in zip("xyz", mesh.vertices.T):
        vert[k] = c
    for k, v in vert_fields.items():
        vert[k] = v
    face = np.empty(mesh.n_faces, dtype=[("vertex_indices", "<i4", (3,))])
    face["vertex_indices"] = mesh.faces
    ply = PlyData([PlyElement.describe(vert, "vertex"),
                   PlyElement.describe(face, "face", len_types={"vertex_indices": "u1"},
                                       val_types={"vertex_indices": "i4"})],
                  text=False, byte_order="<", comments=["written by jndlab"])
    buf = io.BytesIO()
    ply.write(buf)
    return buf.getvalue()


@pytest.mark.parametrize("name", ["bimba.off", "horse.ply"])
def test_ply_bytes_equal_plyfiles(mesh_path, rng, name):
    mesh = load_mesh(mesh_path(name))
    jnd = rng.random(mesh.n_vertices) * 1e-3
    flags = rng.integers(0, 64, mesh.n_vertices)
    ours = ply_with_values(mesh, {"jnd": jnd, "jnd_flags": flags}, quality_from="jnd")
    ref = _plyfile_bytes(mesh, {"jnd": jnd.astype("<f4"), "jnd_flags": flags.astype("<i4"),
                                "quality": jnd.astype("<f4")})
    assert ours == ref
    assert ply_with_values(mesh, {}) == _plyfile_bytes(mesh, {})  # coordinates and faces alone

def test_written_ply_round_trips_exactly(tmp_path, rng):
    # Large coordinates keep every bit (double), faces keep their winding, NaN stays NaN.
    v = rng.normal(size=(50, 3)) * 1e7 + 1e9
    f = rng.integers(0, 50, size=(30, 3))
    values = {"jnd": rng.random(50), "jnd_flags": rng.integers(-1, 8, 50).astype(np.int32)}
    values["jnd"][3] = np.nan
    path = write_values(tmp_path / "x.ply", Mesh(v, f), values, quality_from="jnd")
    back = load_mesh(path, orient=False)
    np.testing.assert_array_equal(back.vertices, v)
    np.testing.assert_array_equal(back.faces, f)
    np.testing.assert_array_equal(read_vertex_property(path, "quality"), values["jnd"].astype(np.float32))
    np.testing.assert_array_equal(read_vertex_property(path, "jnd_flags"), values["jnd_flags"])
    with pytest.raises(ValueError, match="quality_from='nope'"):
        ply_with_values(Mesh(v, f), values, quality_from="nope")
