"""``jndlab profile`` end to end: output formats, JSON summary, options and refusals."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from jnd.mesh import load_mesh
from jnd.params import model_to_toml
from jnd.perception import CSF, PerceptualModel
from jnd import kernel
from jnd.profiler import profile, profile_details


def jndlab(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_profile_writes_a_ply_that_trimesh_reads_with_a_jnd_property(tmp_path, mesh_path):
    out = tmp_path / "cow_jnd"
    res = jndlab("profile", mesh_path("cow.obj"), "-o", out, "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    ply = trimesh.load(tmp_path / "cow_jnd.ply", process=False)
    jnd = np.asarray(ply.metadata["_ply_raw"]["vertex"]["data"]["jnd"], dtype=np.float64)
    cow = load_mesh(mesh_path("cow.obj"))
    np.testing.assert_allclose(ply.vertices, cow.vertices)
    np.testing.assert_array_equal(ply.faces, cow.faces)
    expected = profile(cow)
    np.testing.assert_allclose(jnd, expected.astype(np.float32), rtol=1e-6)  # stored as float32
    assert summary["vertices"] == cow.n_vertices
    assert summary["jnd_median"] == pytest.approx(float(np.median(expected)))
    # the summary's figures are those of the profile (a review found them only checked to exist)
    details = profile_details(cow)
    assert summary["jnd_min"] == pytest.approx(float(np.nanmin(expected)))
    assert summary["jnd_max"] == pytest.approx(float(np.nanmax(expected)))
    assert summary["flagged_at_bound"] == int(np.sum(details.flags & kernel.FLAG_AT_BOUND != 0)) > 0
    assert summary["seconds"] > 0
    assert summary["settings"]["light"] == "front"
    assert summary["settings"]["display"]["resolution_px"] == [1920, 1080]


def test_profile_npy_and_csv_and_options(tmp_path, mesh_path):
    cow = mesh_path("cow.obj")
    res = jndlab("profile", cow, "-o", tmp_path / "a.npy", "--light", "independent", "--lights", "8",
                 "--screen", "1280x720", "--diagonal-in", "15.6", "--distance-cm", "70", "--fov-deg", "45")
    assert res.returncode == 0, res.stderr
    a = np.load(tmp_path / "a.npy")
    from jnd.display import Display

    expected = profile(load_mesh(cow), light="independent", n_lights=8, fov_deg=45,
                       display=Display.from_diagonal_in(15.6, resolution_px=(1280, 720), viewing_distance_cm=70))
    np.testing.assert_allclose(a, expected)
    res = jndlab("profile", cow, "-o", tmp_path / "b.csv", "--light", "0,1,1")
    assert res.returncode == 0, res.stderr
    lines = (tmp_path / "b.csv").read_text().splitlines()
    assert lines[0] == "vertex,jnd,jnd_flags" and len(lines) == 2903 + 1


def test_profile_direction_file_and_params(tmp_path, mesh_path):
    cow = load_mesh(mesh_path("cow.obj"))
    dirs = np.tile([0.0, 0.0, 1.0], (cow.n_vertices, 1))
    np.save(tmp_path / "dirs.npy", dirs)
    # A more sensitive CSF (twice the sensitivity everywhere via the level term) must lower the JND.
    sensitive = PerceptualModel(csf=CSF(a=-2 * 15.13 - 1, f0=0.0096 / 2, p=0.64))
    (tmp_path / "params.toml").write_text(model_to_toml(sensitive))
    base = jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / "base.npy", "--direction", tmp_path / "dirs.npy")
    fitted = jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / "fit.npy", "--direction", tmp_path / "dirs.npy",
                    "--params", tmp_path / "params.toml")
    assert base.returncode == 0 and fitted.returncode == 0, base.stderr + fitted.stderr
    b, f = np.load(tmp_path / "base.npy"), np.load(tmp_path / "fit.npy")
    # the file's directions were used: the profile along (0, 0, 1) everywhere, not along the normals
    np.testing.assert_allclose(b, profile(cow, direction=dirs), rtol=1e-12)
    assert not np.allclose(b, profile(cow), equal_nan=True)
    ok = np.isfinite(b) & (b < cow.diagonal() / 10)  # not at the bound
    assert np.median(f[ok] / b[ok]) < 0.7


@pytest.mark.parametrize(
    "args, message",
    [
        (["--direction", "sideways"], "expected normal, tangent, random or a .npy file"),
        (["--direction", "random"], "needs --seed"),
        (["--direction", "missing.npy"], "no such file"),
        (["--light", "behind"], "expected front, top-left, independent or three numbers"),
        (["--screen", "big"], "expected WIDTHxHEIGHT"),
        (["--distance-cm", "-3"], "expected a finite number > 0"),
        (["--params", "nope.toml"], "no such parameters file"),
    ],
)
def test_profile_bad_options_are_one_line_errors(tmp_path, mesh_path, args, message):
    res = jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / "o.ply", *args, cwd=tmp_path)
    assert res.returncode == 2
    assert message in res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "o.ply").exists()


def test_profile_never_overwrites_without_flag(tmp_path, mesh_path):
    out = tmp_path / "o.npy"
    out.write_bytes(b"precious")
    res = jndlab("profile", mesh_path("cow.obj"), "-o", out)
    assert res.returncode == 2 and "already exists" in res.stderr
    assert out.read_bytes() == b"precious"
    res = jndlab("profile", mesh_path("cow.obj"), "-o", out, "--overwrite")
    assert res.returncode == 0 and np.load(out).shape == (2903,)


def test_profile_wrong_direction_field_shape(tmp_path, mesh_path):
    np.save(tmp_path / "d.npy", np.ones((5, 3)))
    res = jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / "o.ply", "--direction", tmp_path / "d.npy")
    assert res.returncode == 2 and "expected shape (2903, 3)" in res.stderr
