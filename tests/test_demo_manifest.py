"""``jndlab demo`` never deletes a file it did not write (experiments.manifest), and checks its options first."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from experiments.manifest import MANIFEST, OwnedFolder, files_under
from jnd.errors import JndlabError

OWNED = ("data", "summary.md")


def _run_once(root, *, overwrite=False, content="v1"):
    """What a command run does: prepare, write its files, record."""
    folder = OwnedFolder(root, command="jndlab demo", owned=OWNED)
    folder.prepare(overwrite=overwrite)
    (root / "data" / "sub-1").mkdir(parents=True, exist_ok=True)
    (root / "data" / "sub-1" / "log.tsv").write_text(content)
    (root / "summary.md").write_text(content)
    folder.record("ended")
    return folder


def test_rerun_replaces_only_its_own_files(tmp_path):
    root = tmp_path / "out"
    _run_once(root)
    listed = json.loads((root / MANIFEST).read_text())["files"]
    assert sorted(listed) == ["data/sub-1/log.tsv", "summary.md"]
    (root / "notes.txt").write_text("mine")          # the user's, not where the demo writes
    (root / "extra").mkdir()
    (root / "extra" / "keep.bin").write_bytes(b"\x00\x01")
    _run_once(root, overwrite=True, content="v2")
    assert (root / "notes.txt").read_text() == "mine"
    assert (root / "extra" / "keep.bin").read_bytes() == b"\x00\x01"
    assert (root / "summary.md").read_text() == "v2"
    # the user's files are not claimed by the new manifest either
    assert sorted(json.loads((root / MANIFEST).read_text())["files"]) == ["data/sub-1/log.tsv", "summary.md"]


def test_without_overwrite_a_previous_run_is_refused(tmp_path):
    root = tmp_path / "out"
    _run_once(root)
    with pytest.raises(JndlabError, match="holds the output of a previous jndlab demo .pass --overwrite"):
        OwnedFolder(root, command="jndlab demo", owned=OWNED).prepare(overwrite=False)


@pytest.mark.parametrize("where", ["data/sub-2/their.tsv", "summary.md"])
def test_foreign_file_in_the_way_is_refused_and_nothing_removed(tmp_path, where):
    root = tmp_path / "out"
    root.mkdir()
    (root / where).parent.mkdir(parents=True, exist_ok=True)
    (root / where).write_text("theirs")
    before = files_under(root)
    with pytest.raises(JndlabError, match="was not written by jndlab demo"):
        OwnedFolder(root, command="jndlab demo", owned=OWNED).prepare(overwrite=True)
    assert files_under(root) == before and not (root / MANIFEST).exists()


def test_foreign_file_in_the_way_after_a_run_is_refused(tmp_path):
    root = tmp_path / "out"
    _run_once(root)
    (root / "data" / "sub-9").mkdir()
    (root / "data" / "sub-9" / "real-participant.tsv").write_text("precious")
    before = files_under(root)
    with pytest.raises(JndlabError, match=r"sub-9/real-participant.tsv: was not written by jndlab demo"):
        OwnedFolder(root, command="jndlab demo", owned=OWNED).prepare(overwrite=True)
    assert files_under(root) == before


def test_a_file_the_user_edited_is_refused(tmp_path):
    root = tmp_path / "out"
    _run_once(root)
    (root / "summary.md").write_text("my notes on the demo")
    with pytest.raises(JndlabError, match="summary.md: was changed after jndlab demo wrote it"):
        OwnedFolder(root, command="jndlab demo", owned=OWNED).prepare(overwrite=True)
    assert (root / "summary.md").read_text() == "my notes on the demo"


def test_an_interrupted_run_is_replaceable(tmp_path):
    root = tmp_path / "out"
    folder = OwnedFolder(root, command="jndlab demo", owned=OWNED)
    folder.prepare(overwrite=False)
    try:
        (root / "data").mkdir()
        (root / "data" / "half.tsv").write_text("partial")
        raise KeyboardInterrupt
    except KeyboardInterrupt:
        folder.record("ended")  # what run_demo's finally does
    _run_once(root, overwrite=True)
    assert not (root / "data" / "half.tsv").exists()


def test_a_tampered_manifest_is_refused(tmp_path):
    root = tmp_path / "out"
    _run_once(root)
    (root / MANIFEST).write_text('{"schema_version": true, "files": {}}')
    with pytest.raises(JndlabError, match="not a manifest this jndlab wrote"):
        OwnedFolder(root, command="jndlab demo", owned=OWNED).prepare(overwrite=True)


@pytest.mark.parametrize("option, value, message", [
    ("--bootstrap", "-1", r"--bootstrap '-1': must be a whole number in \[0, 100000\]"),
    # fit's rule, before the panel runs (a review found the demo failing at its fit step, with two lines)
    ("--bootstrap", "5", r"--bootstrap '5': must be 0 \(no intervals\) or a whole number >= 10"),
    ("--seed", "-1", r"--seed '-1': must be a whole number"),
    ("--participants", "0", r"--participants '0': must be a whole number in \[1, 99\]"),
    ("--sessions", "9", r"sessions=9: must be a whole number in \[1, 4\]"),
    ("-o", "", r"-o '': must name an output folder"),
])
def test_demo_options_are_checked_before_anything_is_written(tmp_path, option, value, message):
    out = tmp_path / "demo"
    args = ["-o", str(out), option, value] if option != "-o" else ["-o", value]
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "demo", "--quiet", *args], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jndlab demo: error: ")
    import re

    assert re.search(message, lines[0]), lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []
