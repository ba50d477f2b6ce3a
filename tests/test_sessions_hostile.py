"""Hostile inputs to ``run`` and ``fit`` (issue 11, the session and log cases): one line naming the file, option or
field, exit status 2 through the CLI, and nothing written or changed (checksums of the data folder before and after).

- resume refuses a log that does not match its sidecar (TSV deleted or cut, sidecar fields edited);
- fit trusts a log only when its identity holds (copied or moved logs, orphans, foreign conditions, unknown
  schema_version, duplicated or reordered trial numbers), or lists it with ``--skip-bad``;
- ``run`` options and files: ``--data-dir ""``, ``--seed -1``, a ``[simulation] viewport_px`` the GL driver cannot
  allocate, a dangling symbolic link where a session's file goes;
- ``schema_version`` must be an integer in params.toml and in sidecars.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.log_format import METADATA_KEY, seal
from analysis.logs import LogError, read_folder
from experiments.session import run_session
from jnd.errors import ParamsError
from jnd.params import load_params
from jnd.perception import PerceptualModel
from session_files import crash_after
from sim_logs import write_panel

SMALL = """\
schema_version = 1
kind = "csf"
task = "csf"

[session]
sessions_per_participant = 2
order = "interleaved"

[quest]
n_trials = 4
t_guess_sd = 0.5
p_threshold = 0.637
beta = 3.6
delta = 0.01
gamma = 0.03

[[conditions]]
frequency_cpd = 2.0
t_guess = -1.674

[[conditions]]
frequency_cpd = 8.0
t_guess = -1.286
"""


def jndlab(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def checksums(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def one_line_error(res, command: str) -> str:
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"jndlab {command}: error: "), res.stderr
    return lines[0]


@pytest.fixture
def small(tmp_path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL, encoding="utf-8")
    return path


def _run(small, data, **kw):
    return run_session(small, participant="p1", data_dir=data, observer="simulated", **kw)


# --------------------------------------------------------------------------- resume checks the log against its sidecar


def _edit_meta(result, path, value) -> None:
    document = json.loads(result.json.read_text())
    target = document[METADATA_KEY]
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    result.json.write_text(json.dumps(document))


@pytest.mark.parametrize("damage, message", [
    ("delete tsv", r"_beh.tsv: missing, but its sidecar sealed \d+ bytes of it; restore it from a backup; nothing was "
                   r"changed \(or start the next session with --new-session\)"),
    ("cut tsv", r"_beh.tsv: \d+ bytes, shorter than the \d+ its sidecar sealed: the log was cut or edited after the "
                r"session wrote it"),
    ("quest.grain = 0", r"_beh.json: jndlab's metadata in this sidecar were changed after the session wrote them"),
    ("history not a list", r"_beh.json: jndlab.history='x': expected array"),
    ("t_guess = null", r"_beh.json: jndlab's metadata in this sidecar were changed"),
    ("schema_version 2.0", r"_beh.json: jndlab.schema_version=2.0: must be an integer \(2\)"),
    ("schema_version true", r"_beh.json: jndlab.schema_version=True: must be an integer \(2\)"),
])
def test_resume_refuses_a_log_that_does_not_match_its_sidecar(small, tmp_path, damage, message):
    data = tmp_path / "data"

    def pause_at_6(event, info):
        if event == "logged" and info["trial"] == 6:
            raise KeyboardInterrupt  # aborted after 6 trials: the sidecar seals the TSV's 6 rows

    with pytest.raises(KeyboardInterrupt):
        _run(small, data, progress=pause_at_6)
    from types import SimpleNamespace

    js = next(data.glob("sub-p1/ses-1/beh/*.json"))
    result = SimpleNamespace(json=js, tsv=js.with_suffix(".tsv"))
    if damage == "delete tsv":
        result.tsv.unlink()
    elif damage == "cut tsv":
        result.tsv.write_bytes(b"\n".join(result.tsv.read_bytes().split(b"\n")[:4]) + b"\n")  # 3 of 6 rows
    elif damage == "quest.grain = 0":
        _edit_meta(result, ("quest", "grain"), 0)
    elif damage == "history not a list":
        _edit_meta(result, ("history",), "x")
    elif damage == "t_guess = null":
        _edit_meta(result, ("conditions", 0, "t_guess"), None)
    elif damage == "schema_version 2.0":
        _edit_meta(result, ("schema_version",), 2.0)
    else:
        _edit_meta(result, ("schema_version",), True)
    before = checksums(data)
    res = jndlab("run", small, "--participant", "p1", "--data-dir", data, "--observer", "simulated")
    assert re.search(message, one_line_error(res, "run")), res.stderr
    assert checksums(data) == before  # nothing changed: no "running" sidecar, no recovery, no new file


def test_a_log_deleted_right_after_the_session_started_is_noticed(small, tmp_path):
    r = _run(small, tmp_path)
    crash_after(r, 0)  # killed before the first answer: the sidecar sealed the TSV's header
    r.tsv.unlink()
    with pytest.raises(LogError, match=r"missing, but its sidecar sealed \d+ bytes of it"):
        _run(small, tmp_path)


# --------------------------------------------------------------------------- fit trusts a log only when its identity holds


@pytest.fixture(scope="module")
def panel(tmp_path_factory):
    root = tmp_path_factory.mktemp("panel")
    write_panel(root, PerceptualModel(), np.random.default_rng(3), participants=2, sessions=1)
    return root


def _copy(panel, tmp_path) -> Path:
    return Path(shutil.copytree(panel, tmp_path / "d"))


def test_resume_refuses_a_display_calibration_that_changed(small, tmp_path):
    """The calibration file is recorded by its SHA-256 (``display.transfer.sha256``); the protocol's own hash does not
    cover it (found by a review: a resume with tripled luminances went through)."""
    cal = tmp_path / "display.json"
    cal.write_text(json.dumps({"schema_version": 1, "format": "jndlab-display-calibration", "bits": 8,
                               "codes": [0, 128, 255], "luminance_cd_m2": [1.0, 10.0, 100.0]}))
    protocol = tmp_path / "cal.toml"
    protocol.write_text(SMALL + '\n[display]\ncalibration = "display.json"\n', encoding="utf-8")
    data = tmp_path / "data"

    def stop_at_3(event, info):
        if event == "logged" and info["trial"] == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run(protocol, data, progress=stop_at_3)
    cal.write_text(cal.read_text().replace("[1.0, 10.0, 100.0]", "[3.0, 30.0, 300.0]"))
    before = checksums(data)
    with pytest.raises(LogError, match=r"_beh.json: display.transfer.sha256='[0-9a-f]{64}' in the sidecar, "
                                       r"'[0-9a-f]{64}' now \(the display calibration .*display.json changed since the "
                                       r"session started: restore it, or pass --new-session\)"):
        _run(protocol, data)
    assert checksums(data) == before


def test_a_copied_participant_is_refused_not_counted_twice(panel, tmp_path):
    root = _copy(panel, tmp_path)
    shutil.copytree(root / "sub-p01", root / "sub-p03")  # the files inside still say sub-p01
    before = checksums(root)
    line = one_line_error(jndlab("fit", root, "-o", tmp_path / "p.toml", "--bootstrap", "0"), "fit")
    assert "sub-p03/ses-1/beh/sub-p01_ses-1_task-csf_beh.tsv: a log of sub-p01 ses-1 must be in sub-p01/ses-1/beh/" \
           in line
    assert checksums(root) == before and not (tmp_path / "p.toml").exists()
    # renamed to match its new folder: the sidecar still says p01
    for path in sorted((root / "sub-p03").rglob("*_beh.*")):
        path.rename(path.with_name(path.name.replace("sub-p01", "sub-p03")))
    with pytest.raises(LogError, match=r"sub-p03_ses-1_task-csf_beh.json: its participant is 'p01' but the file name "
                                       r"says 'p03' \(a log moved, copied or renamed is not used\)"):
        read_folder(root)
    # --skip-bad: the copies are listed as exclusions, the originals fitted
    res = jndlab("fit", root, "-o", tmp_path / "p.toml", "--bootstrap", "0", "--skip-bad",
                 "--json")
    assert res.returncode == 0, res.stderr
    skipped = json.loads(res.stdout)["skipped"]
    assert sorted(Path(p).name for p in skipped) == ["sub-p03_ses-1_task-csf_beh.tsv",
                                                     "sub-p03_ses-1_task-masking_beh.tsv"]
    assert res.stderr.count("jndlab fit: skipped") == 2


def _log(root, p="p01", task="csf") -> Path:
    return root / f"sub-{p}" / "ses-1" / "beh" / f"sub-{p}_ses-1_task-{task}_beh.tsv"


def _reseal(tsv: Path, change=None) -> None:
    """Edit a sidecar (``change(meta)``) and seal it again over the TSV as it is: a forger's edit, not a slip."""
    js = tsv.with_suffix(".json")
    document = json.loads(js.read_text())
    if change is not None:
        change(document[METADATA_KEY])
    seal(document[METADATA_KEY], tsv.read_bytes())
    js.write_text(json.dumps(document))


def _edit_row(tsv: Path, k: int, column: str, value: str) -> None:
    lines = tsv.read_text().splitlines()
    header = lines[0].split("\t")
    cells = lines[k].split("\t")
    cells[header.index(column)] = value
    lines[k] = "\t".join(cells)
    tsv.write_text("\n".join(lines) + "\n")


def test_identity_and_row_checks_name_the_file(panel, tmp_path):
    cases = []
    root = _copy(panel, tmp_path / "a")
    _log(root).with_suffix(".json").unlink()
    cases.append((root, r"sub-p01_ses-1_task-csf_beh.tsv: missing sidecar sub-p01_ses-1_task-csf_beh.json"))
    root = _copy(panel, tmp_path / "b")
    _log(root).unlink()
    cases.append((root, r"sub-p01_ses-1_task-csf_beh.json: a sidecar without its log sub-p01_ses-1_task-csf_beh.tsv"))
    root = _copy(panel, tmp_path / "c")
    _edit_row(_log(root), 3, "condition", "f99.00")
    cases.append((root, r"sub-p01_ses-1_task-csf_beh.tsv: line 4: condition 'f99.00' is not one of its sidecar's"))
    root = _copy(panel, tmp_path / "d")
    _edit_row(_log(root), 5, "trial", "4")
    cases.append((root, r"sub-p01_ses-1_task-csf_beh.tsv: line 6: trial 4 where 5 was expected \(trial numbers "
                        r"repeated: the log was edited\)"))
    root = _copy(panel, tmp_path / "e")
    lines = _log(root).read_text().splitlines()
    lines[2], lines[3] = lines[3], lines[2]
    _log(root).write_text("\n".join(lines) + "\n")
    cases.append((root, r"sub-p01_ses-1_task-csf_beh.tsv: line 3: trial 3 where 2 was expected \(trial numbers out of "
                        r"order or missing: the log was edited\)"))
    root = _copy(panel, tmp_path / "f")
    _reseal(_log(root), lambda m: m.update(schema_version=3))
    cases.append((root, r"sub-p01_ses-1_task-csf_beh.json: jndlab.schema_version=3: unknown to this jndlab"))
    root = _copy(panel, tmp_path / "g")
    lines = _log(root).read_text().splitlines()
    flipped = "1" if lines[7].split("\t")[lines[0].split("\t").index("response")] == "0" else "0"
    _edit_row(_log(root), 7, "response", flipped)  # a valid answer, the other one: only the seal sees it
    cases.append((root, r"sub-p01_ses-1_task-csf_beh.tsv: its first \d+ bytes are not those its sidecar sealed"))
    for root, message in cases:
        before = checksums(root)
        with pytest.raises(LogError, match=message):
            read_folder(root)
        assert checksums(root) == before


def test_the_same_session_twice_is_used_once(panel, tmp_path):
    root = _copy(panel, tmp_path)
    src = _log(root, "p02")
    dst = root / "sub-p02" / "ses-2" / "beh"
    dst.mkdir(parents=True)
    for ext in (".tsv", ".json"):  # session 2 a copy of session 1, its sidecar and seal made to match
        shutil.copy(src.with_suffix(ext), dst / src.with_suffix(ext).name.replace("ses-1", "ses-2"))
    copy = dst / src.name.replace("ses-1", "ses-2")
    _reseal(copy, lambda m: m.update(session=2))
    with pytest.raises(LogError, match=r"its randomisation_key is not the one its protocol, task, participant and "
                                       r"session give"):
        read_folder(root)
    from analysis.log_format import randomisation_key

    _reseal(copy, lambda m: m.update(randomisation_key=randomisation_key(
        protocol_sha256=m["protocol_sha256"], task="csf", participant="p02", session=2)))
    # Now only its trials give it away; these synthetic logs have no onset times to tell copies apart, so it is
    # a second session (a real session's rows carry their onset times: see test_real_copies_are_found_by_their_rows)
    assert len(read_folder(root).of_task("csf")) == 3


def test_real_copies_are_found_by_their_rows(small, tmp_path):
    data = tmp_path / "data"
    a = _run(small, data)
    b = _run(small, data, new_session=True)
    shutil.copy(a.tsv, b.tsv)  # session 2's log replaced by session 1's, its sidecar resealed over it
    _reseal(b.tsv, lambda m: m.update(n_trials_logged=8, condition_order=json.loads(a.json.read_text())
                                      [METADATA_KEY]["condition_order"]))
    folder = read_folder(data, skip_bad=True)
    assert [log.session for log in folder.logs] == ["1"]
    assert [why for _, why in folder.skipped] == [f"{b.tsv}: the same trials as {a.tsv}: a copied log is not used twice"]


# --------------------------------------------------------------------------- options and files of run


def test_run_refuses_an_empty_data_dir_and_writes_nothing(small, tmp_path):
    work = tmp_path / "cwd"
    work.mkdir()
    line = one_line_error(jndlab("run", small, "--participant", "p1", "--data-dir", "", "--observer", "simulated",
                                 cwd=work), "run")
    assert line == "jndlab run: error: --data-dir '': must name a folder (the path is empty)"
    assert list(work.iterdir()) == []
    with pytest.raises(ValueError, match=r"data_dir='': must name a folder"):
        _run(small, "")


def test_a_run_refused_before_its_first_write_leaves_no_folder_behind(small, tmp_path):
    """A masking session for a participant without a completed CSF session is refused inside the session's lock:
    the ``sub-*/ses-*/beh/`` folders it created go again (the BIDS validator's PARTICIPANT_ID_MISMATCH, found by a
    review), and so does a data folder it created; folders that were there stay."""
    masking = Path(__file__).resolve().parents[1] / "protocols" / "masking.toml"
    data = tmp_path / "data"
    _run(small, data, session=1)  # participant p1: one CSF session, not all of them
    before = sorted(p.relative_to(data) for p in data.rglob("*"))
    line = one_line_error(jndlab("run", masking, "--participant", "p3", "--data-dir", data, "--observer", "simulated"),
                          "run")
    assert "participant 'p3' has no completed 'csf' session" in line
    assert sorted(p.relative_to(data) for p in data.rglob("*")) == before  # no sub-p3
    fresh = tmp_path / "fresh" / "data"
    one_line_error(jndlab("run", masking, "--participant", "p3", "--data-dir", fresh, "--observer", "simulated"), "run")
    assert not fresh.exists() and not fresh.parent.exists()


def test_run_names_the_seed_option(small, tmp_path):
    line = one_line_error(jndlab("run", small, "--participant", "p1", "--data-dir", tmp_path / "d", "--seed", "-1"),
                          "run")
    assert line == ("jndlab run: error: argument --seed: '-1': expected a whole number from 0 to 2**63 - 1 "
                    "(see jndlab run --help)")
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("viewport, message", [
    ("[9000, 100]", r"simulation.viewport_px = \[9000, 100\]: the two viewports side by side make a 18000x100 frame; "
                    r"this GL driver \(.*\) allows at most \d+x\d+ \(GL_MAX_TEXTURE_SIZE"),
    ("[16000, 16000]", r"simulation.viewport_px = \[16000, 16000\]: would need about 13.4 GiB, above the limit of 2 GiB"),
])
def test_run_refuses_a_viewport_the_gl_driver_cannot_allocate(tmp_path, viewport, message):
    # llvmpipe allows 16384 pixels a side (GL_MAX_TEXTURE_SIZE = GL_MAX_RENDERBUFFER_SIZE = 16384): 2 x 9000 is over;
    # 32000 x 16000 x 28 bytes (RGBA32F scene, depth, 16-bit output) = 13.4 GiB is over the 2 GiB budget
    path = tmp_path / "big.toml"
    path.write_text(SMALL + f"\n[simulation]\nviewport_px = {viewport}\n", encoding="utf-8")
    line = one_line_error(jndlab("run", path, "--participant", "p1", "--data-dir", tmp_path / "d", "--observer",
                                 "simulated"), "run")
    assert re.search(message, line), line
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("which", ["tsv", "json", "beh folder"])
def test_a_dangling_symlink_where_a_session_file_goes_is_named_and_nothing_is_written(small, tmp_path, which):
    data = tmp_path / "data"
    beh = data / "sub-p1" / "ses-1" / "beh"
    stem = "sub-p1_ses-1_task-csf_beh"
    if which == "beh folder":
        beh.parent.mkdir(parents=True)
        os.symlink(tmp_path / "nowhere", beh)
        link = beh
    else:
        beh.mkdir(parents=True)
        link = beh / f"{stem}.{which}"
        os.symlink(tmp_path / "nowhere", link)
    line = one_line_error(jndlab("run", small, "--participant", "p1", "--data-dir", data, "--observer", "simulated"),
                          "run")
    assert line == (f"jndlab run: error: {link}: is a symbolic link to {str(tmp_path / 'nowhere')!r}, which does not "
                    "exist; a session's files are regular files that jndlab writes itself (move the link away)")
    assert [p for p in data.rglob("*") if p.is_file()] == []  # no "running" sidecar, no dataset files


# --------------------------------------------------------------------------- schema_version is an integer


@pytest.mark.parametrize("value", ["true", "1.0"])
def test_params_schema_version_must_be_an_integer(tmp_path, value):
    path = tmp_path / "p.toml"
    path.write_text(f"schema_version = {value}\n[csf]\na = -15.13\nf0 = 0.0096\np = 0.64\n")
    shown = {"true": "True", "1.0": "1.0"}[value]
    with pytest.raises(ParamsError, match=rf"p.toml: schema_version={shown}: must be an integer \(1\)"):
        load_params(path)
