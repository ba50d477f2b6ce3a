"""Hostile inputs through the command line: one line naming the option or file, exit 2, nothing written.

Each case runs the real ``jndlab`` in a subprocess and compares a checksum of the folders it could
write to before and after.  Cases owned by one command's own test file are there; this file holds the
ones that cut across commands.
"""

from __future__ import annotations

import hashlib
import re
import subprocess
import sys
from pathlib import Path

import pytest


def jndlab(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def tree_digest(root: Path) -> str:
    """SHA-256 over every path and file content below ``root`` (what "nothing changed" means)."""
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        h.update(str(p.relative_to(root)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def refused(res, command: str, pattern: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"jndlab {command}: error: ")
    assert re.search(pattern, lines[0]), lines[0]


@pytest.fixture
def data_dir(tmp_path):
    d = tmp_path / "data"
    d.mkdir()
    return d


@pytest.mark.parametrize("args, pattern", [
    # --plots naming an existing file: refused before params.toml is written (today it wrote it, then failed)
    (["--plots", "{tmp}/plots.png"], r"--plots '.*plots.png': exists and is not a folder"),
    (["--plots", ""], r"--plots '': must name a folder"),
    (["--plots", "{tmp}/no/such/plots"], r"its parent folder .* does not exist"),
    (["-o", ""], r"-o '': must name an output file"),
    (["-o", "{tmp}/missing/p.toml"], r"output folder does not exist"),
    (["-o", "{tmp}"], r"is a directory"),
    (["-o", "{tmp}/params.txt"], r"-o '.*params.txt': must end in .toml"),  # as every other command's -o
    (["--bootstrap", "-1"], r"--bootstrap '-1': must be a whole number in \[0, 100000\]"),
    (["--bootstrap", "5"], r"--bootstrap '5': must be 0 \(no intervals\) or a whole number >= 10"),
    (["--seed", "-1"], r"--seed '-1': must be a whole number"),
])
def test_fit_checks_every_output_and_option_first(tmp_path, data_dir, args, pattern):
    (tmp_path / "plots.png").write_bytes(b"not a folder")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "-o" not in args:
        args = ["-o", str(tmp_path / "params.toml"), *args]
    before = tree_digest(tmp_path)
    res = jndlab("fit", data_dir, *args, cwd=tmp_path)
    refused(res, "fit", pattern)
    assert tree_digest(tmp_path) == before


# --------------------------------------------------------------------------- an empty output path, every command

EMPTY_OUTPUT_CASES = [
    ("profile", ["{mesh}", "-o", ""], r"-o '': must name an output file"),
    ("render", ["{mesh}", "-o", ""], r"-o '': must name an output file"),
    ("noise", ["{mesh}", "--level", "1", "-o", ""], r"-o '': must name an output file"),
    ("simplify", ["{mesh}", "-o", ""], r"-o '': must name an output file"),
    ("simplify", ["{mesh}", "--compare", "-o", ""], r"-o '': must name an output folder"),
    ("quantize", ["{mesh}", "--plot", ""], r"--plot '': must name an output file"),
    ("quantize", ["{mesh}", "--draco", ""], r"--draco '': must name an output file"),
    ("fit", ["{tmp}", "-o", ""], r"-o '': must name an output file"),
    ("fit", ["{tmp}", "--plots", ""], r"--plots '': must name a folder"),
    ("ratings", ["{tmp}", "--plots", ""], r"--plots '': must name a folder"),
    ("demo", ["-o", ""], r"-o '': must name an output folder"),
    ("stimulus-set", ["{list}", "-o", ""], r"-o '': must name an output file"),
    ("run", ["{protocol}", "--participant", "p01", "--data-dir", ""], r"--data-dir '': must name a folder"),
]


@pytest.mark.parametrize("command, args, pattern", EMPTY_OUTPUT_CASES, ids=[" ".join(c[1][-2:]) + " " + c[0]
                                                                            for c in EMPTY_OUTPUT_CASES])
def test_an_empty_output_path_is_one_line_for_every_command(tmp_path, mesh_path, command, args, pattern):
    # issue 11: `-o ""` (and the other output options) must be refused in one line naming the option,
    # before anything is read or written
    root = Path(__file__).resolve().parents[1]
    subs = {"{mesh}": str(mesh_path("spot.obj")), "{tmp}": str(tmp_path), "{list}": str(root / "protocols" /
            "validation-stimuli.tsv"), "{protocol}": str(root / "protocols" / "csf.toml")}
    before = tree_digest(tmp_path)
    res = jndlab(command, *[subs.get(a, a) for a in args], cwd=tmp_path)
    refused(res, command, pattern)
    assert tree_digest(tmp_path) == before
