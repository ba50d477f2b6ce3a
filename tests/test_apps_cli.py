"""``jndlab noise|mrms|simplify|quantize`` through the real command line (subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from jnd.mesh import load_mesh

REPO_ARGS = [sys.executable, "-m", "experiments.cli"]


def run(*args, cwd=None):
    return subprocess.run([*REPO_ARGS, *map(str, args)], capture_output=True, text=True, timeout=600,
                          cwd=cwd or str(__import__("pathlib").Path(__file__).resolve().parents[1]))


def one_line_error(proc, command: str, pattern: str) -> None:
    import re

    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"jndlab {command}: error: "), lines[0]
    assert re.search(pattern, lines[0]), lines[0]
    assert proc.stdout == ""


def test_noise_writes_the_mesh_and_reports(mesh_path, tmp_path):
    out = tmp_path / "n.ply"
    proc = run("noise", mesh_path("cow.obj"), "--method", "jnd", "--level", "1", "--direction", "random",
               "--seed", "3", "-o", out, "--samples", "20000", "--json")
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["method"] == "jnd" and s["beta"] == 1.0 and s["mrms"]["n_samples_requested"] == 20000
    noisy, orig = load_mesh(out), load_mesh(mesh_path("cow.obj"))
    np.testing.assert_array_equal(noisy.faces, orig.faces)
    d = np.linalg.norm(noisy.vertices - orig.vertices, axis=1)
    assert d.max() == pytest.approx(s["magnitude_max"], rel=1e-9)
    import trimesh

    props = trimesh.load(out, process=False).metadata["_ply_raw"]["vertex"]["data"]
    np.testing.assert_allclose(props["magnitude"], d, rtol=1e-6)  # stored as float32
    assert set(np.unique(props["sign"])) == {-1, 1}
    # An existing output is never replaced without --overwrite.
    again = run("noise", mesh_path("cow.obj"), "--level", "1", "-o", out)
    one_line_error(again, "noise", r"already exists \(pass --overwrite")


def test_noise_match_mrms_prints_the_three_mrms(mesh_path, tmp_path):
    proc = run("noise", mesh_path("cow.obj"), "--method", "roughness", "--level", "1", "--match-mrms",
               "--samples", "20000", "-o", tmp_path / "r.ply")
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "largest MRMS: jnd" in text
    rows = {line.split()[0]: float(line.split("MRMS = ")[1].split()[0]) for line in text.splitlines()
            if "MRMS = " in line and line.startswith("  ")}
    assert set(rows) == {"jnd", "roughness", "uniform"}
    assert rows["jnd"] > rows["roughness"] and rows["jnd"] > rows["uniform"]


def test_mrms_cli(mesh_path, tmp_path):
    a = mesh_path("cow.obj")
    proc = run("mrms", a, a, "--samples", "5000", "--json")
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["mrms"] <= 1e-15 and s["a_to_b"]["n_samples"] > 4000
    text = run("mrms", a, a, "--samples", "5000").stdout
    assert text.startswith("MRMS = ") and "samples" in text


def test_simplify_cli(mesh_path, tmp_path):
    out = tmp_path / "s"
    proc = run("simplify", mesh_path("spot.obj"), "-o", out, "--lights", "8", "--json")
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    # 2930: the 'v' lines of spot.obj (tests/test_jnd_mesh.py::test_obj_with_texture_keeps_v_lines)
    assert s["stopped"] == "jnd" and s["vertices_after"] < s["vertices_before"] == 2930
    assert s["output_check"]["valid_manifold"] and s["seconds"] > 0
    assert load_mesh(tmp_path / "s.ply").n_vertices == s["vertices_after"]
    # the faces facing away from the input surface beneath them (jnd.simplification.flipped_faces), counted: none
    # at the JND stop; a review found 6 on bimba.off pushed to --target-vertices 4, which the summary did not say
    from jnd.simplification import flipped_faces

    assert s["flipped_faces"] == int(flipped_faces(load_mesh(tmp_path / "s.ply"), load_mesh(mesh_path("spot.obj"))).sum())
    assert s["flipped_faces"] == 0


def test_quantize_cli_table_and_plot(mesh_path, tmp_path):
    png = tmp_path / "q.png"
    proc = run("quantize", mesh_path("bimba.off"), "--bits", "9-12", "--plot", png)
    assert proc.returncode == 0, proc.stderr
    # 11 bpc: the regression value of test_apps_quantization.py::test_bimba_sweep_is_monotone_with_an_optimal_level
    assert "optimal: 11 bpc" in proc.stdout and "<- optimal" in proc.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s = json.loads(run("quantize", mesh_path("bimba.off"), "--bits", "10,11", "--json").stdout)
    assert s["bits"] == [10, 11] and s["optimal_bits"] == 11


def test_quantize_draco_acceptance(mesh_path, tmp_path):
    """Issue 12 item 3: per-bit S from Draco's decoded mesh and the encoded size; the file round-trips through
    DracoPy; Draco's optimal level is within one bit of the uniform grid's."""
    import DracoPy

    from jnd.quantization import draco_decoded_positions

    drc, png = tmp_path / "b.drc", tmp_path / "b.png"
    proc = run("quantize", mesh_path("bimba.off"), "--bits", "9-12", "--draco", drc, "--plot", png, "--json")
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    d = s["draco"]
    assert d["codec"] == "draco" and d["bits"] == [9, 10, 11, 12] and len(d["scores"]) == len(d["bytes"]) == 4
    # Each extra bit costs bytes and lowers S; Draco's cube grid is coarser than the per-axis one on bimba's
    # shorter axes, so its S is higher at every level.
    assert all(a < b for a, b in zip(d["bytes"], d["bytes"][1:])) and all(a > b for a, b in zip(d["scores"], d["scores"][1:]))
    assert all(sd > su for sd, su in zip(d["scores"], s["scores"]))
    assert d["optimal_bits"] is not None and abs(d["optimal_bits"] - s["optimal_bits"]) <= 1
    data = drc.read_bytes()
    assert len(data) == d["output_bytes"] == d["bytes"][d["bits"].index(d["optimal_bits"])]
    decoded = DracoPy.decode(data)
    mesh = load_mesh(mesh_path("bimba.off"))
    assert np.asarray(decoded.faces).reshape(-1, 3).shape == mesh.faces.shape
    positions = draco_decoded_positions(mesh, data, d["optimal_bits"])
    assert {tuple(p) for p in np.asarray(decoded.points, dtype=np.float32)} == \
        {tuple(p) for p in positions.astype(np.float32)}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # each level's FMPD: jnd.fmpd.fmpd (checked against its authors' MATLAB in test_apps_fmpd.py) of the uniform grid
    from jnd.fmpd import fmpd
    from jnd.quantization import quantize

    assert s["fmpd"] == pytest.approx([fmpd(mesh, quantize(mesh, b)) for b in range(9, 13)], rel=1e-9)


@pytest.mark.parametrize(
    "args, command, pattern",
    [
        (["noise", "NOPE.obj", "--level", "1", "-o", "{tmp}/x.ply"], "noise", r"NOPE.obj: no such mesh file"),
        (["noise", "{cow}", "--level", "-1", "-o", "{tmp}/x.ply"], "noise", r"--level '-1': must be a finite number >= 0"),
        (["noise", "{cow}", "--level", "abc", "-o", "{tmp}/x.ply"], "noise", r"--level 'abc': must be a finite number >= 0"),
        (["noise", "{cow}", "--level", "1", "--method", "gauss", "-o", "{tmp}/x.ply"], "noise",
         r"--method 'gauss': must be one of jnd, roughness, uniform"),
        (["noise", "{cow}", "--level", "1", "--direction", "up", "-o", "{tmp}/x.ply"], "noise",
         r"--direction 'up': must be one of normal, random"),
        (["noise", "{cow}", "--level", "1", "--seed", "-2", "-o", "{tmp}/x.ply"], "noise", r"--seed '-2': must be a whole number >= 0"),
        (["noise", "{cow}", "--level", "1", "--match-mrms", "--mrms-ratio", "1.5", "-o", "{tmp}/x.ply"], "noise",
         r"--mrms-ratio '1.5': must be a finite number in \(0, 1\]"),
        (["noise", "{cow}", "--level", "1", "-o", "{tmp}/x.obj"], "noise", r"-o '.*x\.obj': must end in \.ply"),
        (["noise", "{cow}", "--level", "1", "-o", "{tmp}/missing/x.ply"], "noise", r"output folder does not exist"),
        (["mrms", "{cow}", "NOPE.off"], "mrms", r"NOPE.off: no such mesh file"),
        (["mrms", "{cow}", "{cow}", "--samples", "10"], "mrms", r"--samples '10': must be a whole number >= 100"),
        (["simplify", "{cow}", "-o", "{tmp}/s.ply"], "simplify",
         r"simplification needs a manifold, consistently oriented mesh \(1 nonmanifold vertices\)"),
        (["simplify", "{spot}", "-o", "{tmp}/s.ply", "--target-vertices", "2"], "simplify",
         r"--target-vertices '2': must be (a whole number )?>= 4"),
        (["simplify", "{spot}", "-o", "{tmp}/s.ply", "--target-vertices", "x"], "simplify",
         r"--target-vertices 'x': (expected|must be) a whole number"),
        # options of another option, given without it: refused, not ignored (found by a review)
        (["quantize", "{cow}", "--draco-level", "3"], "quantize", r"--draco-level 3: only applies with --draco OUT.drc"),
        (["simplify", "{spot}", "-o", "{tmp}/s.ply", "--mrms-samples", "1000"], "simplify",
         r"--mrms-samples 1000: only applies with --compare"),
        (["quantize", "{cow}", "--bits", "16-6"], "quantize", r"--bits '16-6': range 16-6 is empty"),
        (["quantize", "{cow}", "--bits", "six"], "quantize", r"--bits 'six': expected N, LO-HI"),
        (["quantize", "{cow}", "--bits", "0-4"], "quantize", r"must be in \[1, 30\]"),
        (["quantize", "{cow}", "--plot", "{tmp}/q.jpg"], "quantize", r"--plot '.*q.jpg': must end in \.png"),
    ],
)
def test_bad_input_gives_one_line_errors(args, command, pattern, mesh_path, tmp_path):
    fill = {"tmp": tmp_path, "cow": mesh_path("cow.obj"), "spot": mesh_path("spot.obj")}
    proc = run(*[a.format(**fill) for a in args])
    one_line_error(proc, command, pattern)
