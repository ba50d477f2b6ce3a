"""Issue 11, the inputs of quantize, mrms, noise and stimulus-set: each refused in one line, exit 2, nothing written."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=cwd or str(REPO))


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def refused(proc, command: str, pattern: str) -> None:
    import re

    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"jndlab {command}: error: "), lines[0]
    assert re.search(pattern, lines[0]), lines[0]


def one_triangle(tmp_path: Path) -> Path:
    path = tmp_path / "tri.off"
    path.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    return path


def test_quantize_refuses_a_mesh_without_face_pairs(tmp_path):
    """Today's 'optimal: 4 bpc' on a lone triangle: now refused as simplify refuses it."""
    mesh = one_triangle(tmp_path)
    before = snapshot(tmp_path)
    proc = run("quantize", mesh, "--bits", "4-8", "--plot", tmp_path / "q.png", "--draco", tmp_path / "q.drc")
    refused(proc, "quantize", r"tri\.off: the mesh has no face pairs")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("command", ["mrms", "noise", "stimulus-set"])
def test_samples_beyond_the_memory_limit_are_refused_before_allocating(command, mesh_path, tmp_path):
    # 10^10 samples would need about 3.7 TiB (400 bytes each): refused at once, nothing allocated or written.
    cow = mesh_path("cow.obj")
    args = {"mrms": ["mrms", cow, cow],
            "noise": ["noise", cow, "--level", "1", "-o", tmp_path / "n.ply"],
            "stimulus-set": ["stimulus-set", tmp_path / "list.tsv", "-o", tmp_path / "out.tsv"]}[command]
    (tmp_path / "list.tsv").write_text(f"reference\tstimulus\tnoise_method\tnoise_level\tdirection\n"
                                       f"{cow}\ts.ply\tjnd\t1\tnormal\n")
    before = snapshot(tmp_path)
    proc = run(*args, "--samples", "10000000000")
    refused(proc, command, r"--samples '10000000000': would need about 3.73e\+03 GiB, above the limit of 2 GiB")
    assert snapshot(tmp_path) == before


def test_mrms_ratio_without_match_mrms_is_refused(mesh_path, tmp_path):
    proc = run("noise", mesh_path("cow.obj"), "--level", "1", "--mrms-ratio", "0.9", "-o", tmp_path / "n.ply")
    refused(proc, "noise", r"--mrms-ratio '0\.9': only applies with --match-mrms")
    assert not (tmp_path / "n.ply").exists()


def _list(tmp_path: Path, ref: Path, stimulus: str, level: str = "1") -> Path:
    path = tmp_path / "list" / "stimuli.tsv"
    path.parent.mkdir(exist_ok=True)
    path.write_text(f"reference\tstimulus\tnoise_method\tnoise_level\tdirection\n{ref}\t{stimulus}\tjnd\t{level}\tnormal\n")
    return path


@pytest.mark.parametrize("stimulus, pattern", [
    ("s.npy", r"stimulus 's\.npy' is not a mesh file this command writes \(expected \.ply\)"),
    ("s.csv", r"stimulus 's\.csv' is not a mesh file this command writes"),
    ("/tmp/elsewhere.ply", r"stimulus '/tmp/elsewhere\.ply' is an absolute path"),
    ("../escape.ply", r"stimulus '\.\./escape\.ply' leaves the list's folder"),
    ("sub/../../escape.ply", r"stimulus 'sub/\.\./\.\./escape\.ply' leaves the list's folder"),
])
def test_stimulus_set_refuses_stimulus_paths(stimulus, pattern, mesh_path, tmp_path):
    lst = _list(tmp_path, mesh_path("cow.obj"), stimulus)
    before = snapshot(tmp_path)
    proc = run("stimulus-set", lst, "-o", lst.parent / "out.tsv")
    refused(proc, "stimulus-set", r"stimuli\.tsv: line 2: " + pattern)
    assert snapshot(tmp_path) == before


def test_stimulus_set_refuses_a_kept_stimulus_made_from_another_mesh(mesh_path, tmp_path):
    """Found by a review: an existing file made from another reference was kept, and its MRMS measured against this
    one (exit 0)."""
    lst = _list(tmp_path, mesh_path("cow.obj"), "other.ply")
    from jnd.mesh import load_mesh
    from experiments.outputs import write_values

    write_values(lst.parent / "other.ply", load_mesh(mesh_path("spot.obj")), {})
    before = snapshot(tmp_path)
    proc = run("stimulus-set", lst, "-o", lst.parent / "out.tsv")
    refused(proc, "stimulus-set", r"line 2: stimulus other\.ply \(2930 vertices, 5856 faces\) does not have the "
                                  r"vertices and faces of its reference .*cow\.obj \(2903 vertices, 5804 faces\): it "
                                  r"was made from another mesh; remove it and rerun")
    assert snapshot(tmp_path) == before


def test_stimulus_set_refuses_to_keep_a_stimulus_without_its_recipe(mesh_path, tmp_path):
    """A noisy copy of the reference written by another tool (no jndlab-stimulus comment): what made it is unknown."""
    from jnd.mesh import load_mesh
    from experiments.outputs import write_values

    cow = load_mesh(mesh_path("cow.obj"))
    lst = _list(tmp_path, mesh_path("cow.obj"), "foreign.ply")
    write_values(lst.parent / "foreign.ply", cow.with_vertices(cow.vertices * (1 + 1e-3)), {})
    before = snapshot(tmp_path)
    proc = run("stimulus-set", lst, "-o", lst.parent / "out.tsv")
    refused(proc, "stimulus-set", r"line 2: stimulus foreign\.ply exists without a jndlab-stimulus recipe")
    assert snapshot(tmp_path) == before


def test_stimulus_set_refuses_a_stimulus_identical_to_its_reference(mesh_path, tmp_path):
    # A stimulus file that is a copy of its reference (MRMS 0), and a level 0 (which would make one).
    cow = mesh_path("cow.obj")
    lst = _list(tmp_path, cow, "copy.ply")
    from jnd.mesh import load_mesh
    from experiments.outputs import write_values

    write_values(lst.parent / "copy.ply", load_mesh(cow), {})
    before = snapshot(tmp_path)
    proc = run("stimulus-set", lst, "-o", lst.parent / "out.tsv")
    refused(proc, "stimulus-set", r"line 2: stimulus copy\.ply is identical to its reference .*\(MRMS 0\)")
    assert snapshot(tmp_path) == before
    lst = _list(tmp_path, cow, "zero.ply", level="0")
    proc = run("stimulus-set", lst, "-o", lst.parent / "out.tsv")
    refused(proc, "stimulus-set", r"line 2: noise_level 0: must be > 0 .*identical to its reference")
    assert not (lst.parent / "zero.ply").exists() and not (lst.parent / "out.tsv").exists()


def test_json_is_strict(capsys):
    """NaN and infinities are not JSON (RFC 8259): --json prints null for them."""
    import numpy as np

    from experiments.cli.common import print_json

    print_json({"a": float("nan"), "b": [np.inf, -np.inf, np.float64(2.5)], "c": np.array([1.0, np.nan]),
                "d": {"e": np.float32("nan"), "f": np.int64(3)}})
    text = capsys.readouterr().out
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict constant {c}")) == {
        "a": None, "b": [None, None, 2.5], "c": [1.0, None], "d": {"e": None, "f": 3}}
