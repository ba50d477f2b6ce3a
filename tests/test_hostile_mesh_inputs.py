"""Hostile mesh files and inputs (issue 11): one line naming the file, exit 2, nothing written, no hang.

Each case runs the real command line in a subprocess with a timeout (a FIFO that hangs the reader
fails the test instead of blocking the suite) and checks the folder's contents before and after.
"""

from __future__ import annotations

import hashlib
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jnd.mesh import load_mesh

TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"


def _jndlab(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def _snapshot(folder: Path) -> dict:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and not p.is_symlink():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[str(p)] = "dir" if p.is_dir() else "other"
    return out


def assert_refused(folder: Path, args, *, names, says):
    before = _snapshot(folder)
    res = _jndlab(*args)
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    assert str(names) in lines[0], lines[0]
    assert says in lines[0], lines[0]
    assert _snapshot(folder) == before  # nothing written, nothing changed
    return lines[0]


PLY_HEAD = "ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"

BAD_MESHES = {
    # name: (content, what the message says)
    "huge-index.obj": (TRI + "f 1 2 9223372036854775808\n", "face index 9223372036854775808 is out of range"),
    "huge-negative.obj": (TRI + "f 1 2 -99999999999999999999\n", "is out of range"),
    "huge-index.off": ("OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 9223372036854775808\n",
                       "face indices must be in [0, 3], found 9223372036854775808"),
    # The header says 4 vertices and 1 face; the data holds 3 vertices and 1 face (trimesh reads a phantom
    # vertex from the face line and drops the face).
    "counts-short.ply": (PLY_HEAD.format(nv=4) + "element face 1\nproperty list uchar int vertex_indices\n"
                         "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "shorter than its header says"),
    # The header says 3 vertices, 1 face; the data holds 4 vertices and 2 faces.
    "counts-long.ply": (PLY_HEAD.format(nv=3) + "element face 1\nproperty list uchar int vertex_indices\n"
                        "end_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n",
                        "values more than its header's element counts"),
    "points.ply": (PLY_HEAD.format(nv=3) + "end_header\n0 0 0\n1 0 0\n0 1 0\n", "has no faces (a PLY point cloud"),
    "empty-faces.ply": (PLY_HEAD.format(nv=3) + "element face 0\nproperty list uchar int vertex_indices\n"
                        "end_header\n0 0 0\n1 0 0\n0 1 0\n", "has no faces"),
    # Found by a review (each was read without a word, its extra or damaged data dropped or truncated, or named
    # badly):
    "underscore.obj": (TRI.replace("v 1 0 0", "v 1_0 0 0") + "f 1 2 3\n", "a vertex coordinate is not a number ('1_0')"),
    "back-past.obj": (TRI + "f 1 2 -10\n", ":5: face index -10 counts back past the first vertex (only 4 vertices"),
    "faces-long.off": ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
                       "2 line(s) after the 4 vertices and 2 faces its header counts"),
    "corners-short.off": ("OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n5 0 1 2\n", "face 0 declares 5 corners but lists 3"),
    "colours.off": ("COFF\n3 1 0\n0 0 0 1 1 1 1\n1 0 0 1 1 1 1\n0 1 0 1 1 1 1\n3 0 1 2\n",
                    "only plain OFF is supported, not 'COFF'"),
    "fraction-index.ply": (PLY_HEAD.format(nv=4) + "element face 2\nproperty list uchar float vertex_indices\n"
                           "end_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 3.5 2\n",
                           "vertex index 3.5 in the faces: indices must be whole numbers"),
    "fraction-int.ply": (PLY_HEAD.format(nv=3) + "element face 1\nproperty list uchar int vertex_indices\n"
                         "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2.5\n", "PLY value 2.5 of a property of type int"),
    # binary: the header says 1 face, the data holds 2
    "counts-long-binary.ply": ((PLY_HEAD.format(nv=3).replace("ascii", "binary_little_endian") + "element face 1\n"
                                "property list uchar int vertex_indices\nend_header\n").encode()
                               + struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + 2 * struct.pack("<B3i", 3, 0, 1, 2),
                               "13 bytes more than its header's element counts (vertex 3, face 1)"),
    # binary STL: the header counts 10 triangles, the file holds 1 (trimesh's ASCII fallback then named a module)
    "count-wrong.stl": (bytes(80) + struct.pack("<I", 10) + struct.pack("<12fH", *([0.0] * 3), 0, 0, 0, 1, 0, 0, 0, 1,
                                                                          0, 0),
                        "a binary STL whose header says 10 triangles (584 bytes), in a file of 134 bytes"),
}


@pytest.mark.parametrize("name", sorted(BAD_MESHES))
def test_bad_mesh_files(tmp_path, name):
    content, says = BAD_MESHES[name]
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    for command in (["profile", path, "-o", tmp_path / "out.ply"], ["render", path, "-o", tmp_path / "out.png"]):
        assert_refused(tmp_path, command, names=path, says=says)


def test_mrms_refuses_coordinates_whose_distances_overflow(tmp_path):
    """Found by a review: ``mrms`` printed about 20 RuntimeWarnings, then numpy's 'zero-size array to reduction
    operation maximum'; the bound is the profile's (jnd.profiler.DIAGONAL_RANGE)."""
    small = tmp_path / "small.obj"
    small.write_text(TRI + "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    huge = tmp_path / "huge.obj"
    huge.write_text(TRI.replace(" 1", " 1e200") + "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    assert_refused(tmp_path, ["mrms", small, huge, "--samples", "1000"], names=huge,
                   says="bounding-box diagonal 1.73e+200 model units is outside [1e-100, 1e+100]")


def test_obj_with_a_utf8_bom_is_read(tmp_path):
    plain = tmp_path / "plain.obj"
    plain.write_text(TRI + "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    bom = tmp_path / "bom.obj"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())  # as Windows Notepad saves "UTF-8"
    a, b = load_mesh(plain), load_mesh(bom)
    np.testing.assert_array_equal(a.vertices, b.vertices)  # the first vertex line is not lost
    np.testing.assert_array_equal(a.faces, b.faces)
    off = tmp_path / "bom.off"
    off.write_bytes(b"\xef\xbb\xbfOFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    np.testing.assert_array_equal(load_mesh(off).faces, a.faces - 0)


def test_a_directory_named_like_a_mesh(tmp_path):
    folder = tmp_path / "x.obj"
    folder.mkdir()
    assert_refused(tmp_path, ["profile", folder, "-o", tmp_path / "o.ply"], names=folder, says="is a directory")


@pytest.fixture
def fifo(tmp_path):
    def make(name):
        path = tmp_path / name
        os.mkfifo(path)
        return path
    return make


def test_fifos_are_refused_without_hanging(tmp_path, fifo, mesh_path):
    cow = mesh_path("cow.obj")
    mesh = fifo("pipe.obj")
    assert_refused(tmp_path, ["profile", mesh, "-o", tmp_path / "o.ply"], names=mesh, says="not a regular file")
    assert_refused(tmp_path, ["render", mesh, "-o", tmp_path / "o.png"], names=mesh, says="not a regular file")
    params = fifo("params.toml")
    assert_refused(tmp_path, ["profile", cow, "-o", tmp_path / "o.ply", "--params", params], names=params,
                   says="not a regular file")
    values = fifo("values.ply")
    assert_refused(tmp_path, ["render", cow, "-o", tmp_path / "o.png", "--values", values], names=values,
                   says="not a regular file")
    calibration = fifo("calibration.json")
    assert_refused(tmp_path, ["render", cow, "-o", tmp_path / "o.png", "--calibration", calibration],
                   names=calibration, says="not a regular file")


def test_empty_output_path_is_refused(tmp_path, mesh_path):
    assert_refused(tmp_path, ["render", mesh_path("cow.obj"), "-o", ""], names="-o ''", says="must name an output file")


# --------------------------------------------------------------------------- renders far from the origin


@pytest.fixture(scope="module")
def renderer(gl_context):
    from stimuli.render import Renderer

    r = Renderer(gl_context, (320, 240), dither=False)
    yield r
    r.release()


def _picture(renderer, mesh):
    from jnd.display import Camera

    renderer.draw(mesh, Camera.framing(mesh.bounds(), viewport_px=renderer.size_px), "front")
    return renderer.read_codes()[:, :, 0].astype(int)


@pytest.mark.parametrize("offset, scale", [(1e4, 1.0), (1e5, 1.0), (-3e5, 1.0), (0.0, 1e-6), (0.0, 1e6),
                                           (1e5, 1e-3)])
def test_renders_are_invariant_under_translation_and_scale(renderer, mesh_path, offset, scale):
    cow = load_mesh(mesh_path("cow.obj"))  # diagonal about 1.3 model units
    reference = _picture(renderer, cow)
    assert np.mean(reference > 0) > 0.1  # a real picture, not an empty frame
    moved = cow.with_vertices(cow.vertices * scale + np.array([offset, -0.5 * offset, 2.0 * offset]))
    picture = _picture(renderer, moved)
    # The same picture, up to pixels the rasteriser covers differently because the moved coordinates round
    # differently: measured (320x240 frame), none differ in five of the six cases, and one in the sixth ((1e5, 1e-3):
    # an edge pixel that changes face, by 132 codes).  So at most 0.1 % of the pixels may differ (77).  Before the
    # fix, offsets of 1e4-1e5 gave an all-black frame.
    assert np.sum(picture != reference) <= 0.001 * picture.size
    assert abs(np.mean(picture > 0) - np.mean(reference > 0)) < 0.001


def test_render_cli_far_from_the_origin_shows_the_same_picture(tmp_path, mesh_path):
    from PIL import Image

    cow = load_mesh(mesh_path("cow.obj"))
    pictures = []
    for name, offset in (("near.off", 0.0), ("far.off", 1e5)):
        path = tmp_path / name
        v = cow.vertices + offset
        path.write_text("OFF\n" + f"{len(v)} {cow.n_faces} 0\n"
                        + "".join(f"{float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in v)
                        + "".join(f"3 {a} {b} {c}\n" for a, b, c in cow.faces))
        res = _jndlab("render", path, "-o", tmp_path / f"{name}.png", "--width", "320", "--height", "240",
                      "--no-dither")
        assert res.returncode == 0, res.stderr
        pictures.append(np.asarray(Image.open(tmp_path / f"{name}.png"))[:, :, 0].astype(int))
    near, far = pictures
    assert np.mean(near > 0) > 0.1
    assert np.mean(far != near) < 0.002
