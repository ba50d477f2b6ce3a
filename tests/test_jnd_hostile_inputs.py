"""``jndlab profile`` against hostile inputs (issue 11, the profile's part): every case is refused
before anything is computed or written, with one line naming the option or file, exit status 2."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from jnd import kernel
from jnd.display import Camera
from jnd.errors import JndlabError
from jnd.mesh import Mesh, load_mesh
from jnd.profiler import Profiler, check_geometry


def jndlab(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def refused(res, *needles):
    """Exit 2, one line on stderr naming what is wrong, no traceback."""
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("jndlab profile: error: ")
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert "Traceback" not in res.stderr
    return lines[0]


def listing(folder):
    return sorted(os.listdir(folder))


def write_off(path, vertices, faces):
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"]
    lines += [" ".join(repr(float(x)) for x in v) for v in vertices]
    lines += ["3 " + " ".join(str(i) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


TETRA_FACES = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


@pytest.mark.parametrize(
    "args, needles",
    [
        (["--upper-bound", "1e308"], ["--upper-bound 1e+308", "at most 100 bounding-box diagonals"]),
        (["--camera-distance", "1e300"], ["--camera-distance 1e+300", "at least 1 px"]),
        (["--direction", "tangent", "--tangent-directions", "1000000000"],
         ["--tangent-directions 1000000000", "GiB, above the limit of 2 GiB"]),
        (["--light", "independent", "--lights", "100000000"], ["--lights 100000000", "GiB"]),
        (["--light-band", "0.9,0.5"], ["--light-band", "LO must not exceed HI"]),
        (["--light-band", "0.5,1.5"], ["--light-band", "must be a finite number in (0, 1]"]),
        (["--light-band", "half"], ["--light-band 'half'", "two numbers LO,HI"]),
        (["--direction", "random", "--seed", "-1"], ["--seed -1"]),
        (["--threshold", "1.5"], ["--threshold 1.5", "(0, 1)"]),
        (["--precision", "0.2"], ["--precision 0.2"]),
        (["--trace", "99999"], ["--trace 99999", "2903 vertices"]),
        (["--trace", "-3"], ["--trace '-3'"]),
    ],
)
def test_bad_options_are_refused_before_computing(tmp_path, mesh_path, args, needles):
    before = listing(tmp_path)
    out = tmp_path / ("o.png" if "--trace" in args else "o.ply")
    refused(jndlab("profile", mesh_path("cow.obj"), "-o", out, *args), *needles)
    assert listing(tmp_path) == before


@pytest.mark.parametrize("name, values, needle", [
    # found by a review: a string array stopped with numpy's "could not convert string to float", complex and bool
    # ones were taken as directions, and the shape and non-finite messages named a "direction field"
    ("str", np.array([["a", "b", "c"]] * 2903), "holds str32 values; expected real numbers"),
    ("complex", np.ones((2903, 3), complex), "holds complex128 values; expected real numbers"),
    ("bool", np.ones((2903, 3), bool), "holds bool values; expected real numbers"),
    ("shape", np.ones((3, 3)), "expected shape (2903, 3), one direction per mesh vertex, got (3, 3)"),
    ("nan", np.where(np.arange(2903)[:, None] == 7, np.nan, np.ones((2903, 3))),
     "1 directions are zero or not finite (first at vertex 7: [nan, nan, nan])"),
])
def test_a_bad_direction_file_is_named(tmp_path, mesh_path, name, values, needle):
    field = tmp_path / f"{name}.npy"
    np.save(field, values)
    before = listing(tmp_path)
    refused(jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / "o.npy", "--direction", field),
            f"--direction {field}: {needle}")
    assert listing(tmp_path) == before


def test_directions_whose_squares_overflow_or_underflow_are_the_unit_vectors_they_point_along(mesh_path):
    """1e300 and 1e-200 components (finite, non-zero): the norm would overflow to inf or underflow to 0."""
    prof = Profiler(mesh_path("cow.obj"))
    unit = np.tile([0.0, 0.6, 0.8], (prof.topology.file_to_merged.shape[0], 1))
    ref = prof.directions(unit)
    for scale in (1e300, 1e-200):
        np.testing.assert_allclose(prof.directions(unit * scale), ref, rtol=1e-15, atol=0)


def test_output_checked_before_the_mesh_is_even_read(tmp_path):
    # the mesh is garbage: were it read first, the error would be about it
    bad_mesh = tmp_path / "bad.off"
    bad_mesh.write_text("not a mesh\n")
    line = refused(jndlab("profile", bad_mesh, "-o", tmp_path / "missing_dir" / "x.ply"), "output folder does not exist")
    assert "missing_dir" in line
    refused(jndlab("profile", bad_mesh, "-o", ""), "-o ''", "the path is empty")
    refused(jndlab("profile", bad_mesh, "-o", tmp_path / "x.txt"), "must end in .ply or .npy or .csv")
    refused(jndlab("profile", bad_mesh, "-o", tmp_path / "x.ply", "--trace", "3"), "must end in .png")
    assert listing(tmp_path) == ["bad.off"]


def test_a_fifo_as_mesh_is_refused_without_hanging(tmp_path):
    fifo = tmp_path / "mesh.ply"
    os.mkfifo(fifo)
    refused(jndlab("profile", fifo, "-o", tmp_path / "o.ply"), "is not a regular file")
    assert listing(tmp_path) == ["mesh.ply"]


@pytest.mark.parametrize(
    "vertices, needle",
    [
        ([(1e308, 0, 0), (-1e308, 1, 0), (0, 0, 1e308), (0, 1e308, 0)], "coordinates too large"),
        ([(1.0, 1.0, 1.0)] * 4, "are at the same point"),
        ([(1e6, 0, 0), (1e6, 1e-6, 0), (1e6, 0, 1e-6), (1e6 + 1e-6, 1e-6, 1e-6)], "translate the mesh towards the origin"),
        ([(0, 0, 0), (1e-120, 0, 0), (0, 1e-120, 0), (0, 0, 1e-120)], "outside [1e-100, 1e+100]"),
    ],
)
def test_unusable_coordinates_name_the_real_problem(tmp_path, vertices, needle):
    mesh = write_off(tmp_path / "m.off", vertices, TETRA_FACES)
    line = refused(jndlab("profile", mesh, "-o", tmp_path / "o.ply"), needle)
    assert "distance=inf" not in line and str(mesh) in line
    assert listing(tmp_path) == ["m.off"]
    with pytest.raises(JndlabError, match="m.off"):
        check_geometry(load_mesh(mesh))


def test_json_is_strict(tmp_path, mesh_path):
    from experiments.cli.common import strict_json

    assert strict_json({"a": float("nan"), "b": [np.float64("inf"), 1.5, np.int64(3)], "c": np.array([np.nan, 2.0])}) == \
        {"a": None, "b": [None, 1.5, 3], "c": [None, 2.0]}
    # a mesh with unreferenced vertices (NaN JNDs) and flagged vertices: the summary parses with a parser
    # that refuses NaN and Infinity
    res = jndlab("profile", mesh_path("stanford-bunny.obj"), "-o", tmp_path / "b.npy", "--json")
    assert res.returncode == 0, res.stderr

    def no_constants(name):
        raise AssertionError(f"non-strict JSON constant {name}")

    summary = json.loads(res.stdout, parse_constant=no_constants)
    assert summary["unreferenced_vertices"] == 1113
    assert summary["settings"]["search"] == "first-crossing" and summary["settings"]["light_band"] is None


def test_light_band_is_recorded_and_changes_the_lights(tmp_path, mesh_path):
    res = jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / "a.npy", "--light", "independent", "--lights", "8",
                 "--light-band", "0.8,0.85", "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["settings"]["light_band"] == [0.8, 0.85]
    text = jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / "b.npy", "--light", "independent", "--lights", "8")
    assert "polar band 0.5-0.85 of alpha_bar" in text.stdout
    a, b = np.load(tmp_path / "a.npy"), np.load(tmp_path / "b.npy")
    assert not np.array_equal(a, b)
    # the lights themselves: polar angle band * alpha_bar from the vertex normal
    prof = Profiler(mesh_path("cow.obj"), light_band=(0.8, 0.85))
    normal = prof._normals[prof.topology.file_to_merged[10]]
    alpha = max(prof.topology.alpha_bar[prof.topology.file_to_merged[10]], np.pi / 8)
    polar = np.arccos(np.clip(prof.vertex_lights(10, light="independent", n_lights=8) @ normal, -1, 1))
    assert np.all(polar >= 0.8 * alpha - 1e-12) and np.all(polar <= 0.85 * alpha + 1e-12)
    assert np.sum(np.isclose(polar, 0.85 * alpha)) == 4  # half of them on the outer ring


def test_a_camera_inside_the_mesh_flags_the_vertices_behind_it(tmp_path, mesh_path):
    cow = load_mesh(mesh_path("cow.obj"))
    lo, hi = cow.bounds()
    centre = (lo + hi) / 2
    cam = Camera(position=tuple(centre), target=tuple(centre - np.array([0.0, 0.0, 1.0])), near=1e-3, far=10.0)
    prof = Profiler(cow, camera=cam)
    res = prof.thresholds(light="front")
    depth = -cam.to_eye(cow.vertices)[:, 2]  # computed here, not by the profiler
    behind = depth <= 0
    assert 0.2 < behind.mean() < 0.8  # the premise: the camera sits inside, half the vertices behind it
    flagged = (res.flags & kernel.FLAG_BEHIND_CAMERA) != 0
    np.testing.assert_array_equal(flagged, behind)
    # not evaluated as if visible: the bound, flagged, visibility 0
    upper = res.settings["upper_bound"]
    assert np.all(res.jnd[behind] == upper) and np.all((res.flags[behind] & kernel.FLAG_AT_BOUND) != 0)
    assert np.all(res.visibility[behind] == 0.0)
    # the vertices in front still get JNDs, and a pair reaching behind the camera does not count
    assert np.sum(~behind & (res.flags == 0)) > 100
    assert np.all(prof._sens0[behind[prof.topology.pairs].any(axis=1)] < 0)
    # and the command line reports it
    out = jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / "c.npy", "--camera-distance", "0.01", "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["flagged_behind_camera"] > 0


def test_library_checks_name_their_parameters(mesh_path):
    prof = Profiler(mesh_path("cow.obj"))
    with pytest.raises(ValueError, match=r"^n_tangent=0: must be a whole number >= 1"):
        prof.thresholds(direction="tangent", n_tangent=0)
    with pytest.raises(ValueError, match=r"^upper_bound=1e\+308: must be at most 100"):
        prof.thresholds(upper_bound=1e308)
    with pytest.raises(ValueError, match=r"^camera_distance=1e\+300: the model"):
        Profiler(mesh_path("cow.obj"), camera_distance=1e300)
    with pytest.raises(ValueError, match=r"^light_band=\(0.9, 0.1\): LO must not exceed HI"):
        Profiler(mesh_path("cow.obj"), light_band=(0.9, 0.1))
    assert math.isclose(prof.thresholds(vertices=[5], upper_bound=1e-9).jnd[0], 1e-9)
