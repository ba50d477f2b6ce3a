"""``jndlab stimulus-set``: the validation study's noisy meshes and their MRMS."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from experiments.protocol import load_stimulus_list
from jnd.fmpd import fmpd
from jnd.mesh import load_mesh


def test_stimulus_set_builds_matched_noises_and_fills_mrms(tmp_path, mesh_path):
    ref = mesh_path("spot.obj")
    rows = ["reference\tstimulus\tnoise_method\tnoise_level\tdirection"]
    for method in ("jnd", "roughness", "uniform"):
        rows.append(f"{ref}\tmeshes/spot-{method}-1.ply\t{method}\t1\tnormal")
    (tmp_path / "list.tsv").write_text("# a comment kept in the output\n" + "\n".join(rows) + "\n")
    run = lambda *a: subprocess.run([sys.executable, "-m", "experiments.cli", "stimulus-set", tmp_path / "list.tsv",
                                     "-o", tmp_path / "done.tsv", "--samples", "20000", *a], capture_output=True,
                                    text=True, timeout=600)
    res = run()
    assert res.returncode == 0, res.stderr
    assert "3 stimuli written" in res.stdout
    entries = load_stimulus_list(tmp_path / "done.tsv")
    mrms = {e.noise_method: e.mrms for e in entries}
    # paper section 5.1: the JND-modulated mesh has the largest MRMS at its level
    assert mrms["jnd"] > mrms["roughness"] > 0 and mrms["jnd"] > mrms["uniform"] > 0
    assert (tmp_path / "done.tsv").read_text().startswith("# a comment kept in the output")
    original = load_mesh(ref)
    from jnd.mrms import MrmsReference

    reference = MrmsReference(original, n_samples=20000, seed=0)  # the command's --samples, and its seed 0
    for e in entries:
        noisy = load_mesh(e.stimulus_path)
        # the list's mrms column: jnd.mrms of the noisy mesh against its reference (6 significant digits)
        assert e.mrms == pytest.approx(reference.mrms(noisy).mrms, rel=1e-5)
        # the list's fmpd column: jnd.fmpd of the noisy mesh against its reference (6 significant digits)
        assert e.fmpd == pytest.approx(fmpd(original, noisy), rel=1e-5, abs=1e-9) and 0 < e.fmpd <= 1
        assert noisy.n_vertices == original.n_vertices
        np.testing.assert_array_equal(noisy.faces, original.faces)
        assert np.any(noisy.vertices != original.vertices)
    # existing stimuli are kept, the list is not replaced without --overwrite
    before = {e.stimulus: e.stimulus_path.stat().st_mtime_ns for e in entries}
    again = run()
    assert again.returncode == 2 and "already exists" in again.stderr
    again = run("--overwrite")
    assert again.returncode == 0 and "0 stimuli written, 3 kept" in again.stdout
    assert before == {e.stimulus: e.stimulus_path.stat().st_mtime_ns for e in load_stimulus_list(tmp_path / "done.tsv")}
    # each file carries its recipe; a run with another seed refuses to keep meshes made with seed 1 (a review found
    # existing files kept whatever made them)
    from experiments.outputs import ply_comments

    recipe = json.loads(next(c for c in ply_comments(entries[0].stimulus_path) if c.startswith("jndlab-stimulus "))
                        .split(" ", 1)[1])
    assert recipe["seed"] == 1 and recipe["n_samples"] == 20000 and recipe["noise_level"] == 1.0
    other = run("--overwrite", "--seed", "2")
    assert other.returncode == 2 and "was made with seed=1, this run has 2; remove its group's files" in other.stderr
    assert before == {e.stimulus: e.stimulus_path.stat().st_mtime_ns for e in load_stimulus_list(tmp_path / "done.tsv")}


def test_stimulus_set_refuses_an_unknown_method(tmp_path, mesh_path):
    (tmp_path / "list.tsv").write_text(f"reference\tstimulus\tnoise_method\tnoise_level\tdirection\n"
                                       f"{mesh_path('spot.obj')}\tx.ply\tblur\t1\tnormal\n")
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "stimulus-set", tmp_path / "list.tsv", "-o",
                          tmp_path / "o.tsv"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "noise_method 'blur'" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_stimulus_set_refuses_a_partial_group(tmp_path, mesh_path):
    ref = mesh_path("spot.obj")
    rows = ["reference\tstimulus\tnoise_method\tnoise_level\tdirection"]
    rows += [f"{ref}\tm/spot-{m}.ply\t{m}\t1\tnormal" for m in ("jnd", "uniform")]
    (tmp_path / "list.tsv").write_text("\n".join(rows) + "\n")
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "spot-jnd.ply").write_bytes(b"from another run")
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "stimulus-set", tmp_path / "list.tsv", "-o",
                          tmp_path / "o.tsv"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "exists but other stimuli of spot.obj, level 1, normal do not" in res.stderr
    assert (tmp_path / "m" / "spot-jnd.ply").read_bytes() == b"from another run" and not (tmp_path / "o.tsv").exists()
