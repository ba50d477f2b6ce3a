"""A data folder of the first layout (``tests/data/layout1``, written by commit 4c08ab9): refused by fit, ratings and
run with one line naming ``jndlab upgrade-data``; converted in place by it without losing a byte; then read,
resumed and fitted like any folder."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from analysis.log_format import METADATA_KEY
from analysis.logs import LogError, read_folder
from experiments.logs import YESNO_COLUMNS, read_rows
from experiments.session import run_session
from experiments.upgrade import ORIGINALS, upgrade

FIXTURE = Path(__file__).resolve().parent / "data" / "layout1"
PROTOCOLS = FIXTURE / "protocols"
TIME_COLUMNS = ("onset_utc", "response_utc")


def jndlab(*args):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def checksums(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def old(tmp_path) -> Path:
    data = tmp_path / "data"
    shutil.copytree(FIXTURE / "data", data)
    return data


def _protocol_args():
    return [a for name in ("csf", "masking", "validation") for a in ("--protocol", PROTOCOLS / f"{name}.toml")]


def test_fit_ratings_and_run_refuse_the_old_layout_in_one_line_and_change_nothing(old, tmp_path):
    before = checksums(old)
    first = old / "sub-f01" / "ses-1" / "sub-f01_ses-1_task-csf_beh.json"
    for args, example in ((("fit", old, "-o", tmp_path / "p.toml"), first),
                          (("ratings", old), old / "sub-f02" / "ses-1" / "sub-f02_ses-1_task-validation_beh.json"),
                          (("run", PROTOCOLS / "csf.toml", "--participant", "f01", "--session", "2", "--data-dir", old,
                            "--observer", "simulated", "--seed", "4"), first)):
        res = jndlab(*args)
        assert res.returncode == 2, res.stderr
        assert res.stderr.splitlines() == [
            f"jndlab {args[0]}: error: {example}: a log in jndlab's first layout (before BIDS: no beh/ folder); "
            f"convert the data folder in place with `jndlab upgrade-data {old}` (nothing is lost)"]
    assert checksums(old) == before and not (tmp_path / "p.toml").exists()


def test_upgrade_converts_in_place_and_loses_nothing(old):
    tsvs = {p.relative_to(old): p.read_bytes() for p in old.glob("sub-*/ses-*/*_beh.tsv")}
    sidecars = {p.relative_to(old): p.read_bytes() for p in old.glob("sub-*/ses-*/*_beh.json")}
    assert len(tsvs) == len(sidecars) == 4
    res = jndlab("upgrade-data", old, *_protocol_args())
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == (f"{old}: converted 4 session(s) to the BIDS layout (sub-*/ses-*/beh/); the original "
                                  f"sidecars are in {old / ORIGINALS}")
    for rel, data in tsvs.items():  # every log moved into beh/, byte for byte
        assert not (old / rel).exists() and (old / rel.parent / "beh" / rel.name).read_bytes() == data
    for rel, data in sidecars.items():
        assert not (old / rel).exists()
        assert (old / ORIGINALS / rel).read_bytes() == data  # the original sidecar, kept byte for byte
        original = json.loads(data)
        document = json.loads((old / rel.parent / "beh" / rel.name).read_text())
        meta = document[METADATA_KEY]
        # every original field is there (the column descriptions are now BIDS ones, at the top level)
        assert {k: v for k, v in meta.items() if k not in ("schema_version", "history", "integrity")} == \
            {k: v for k, v in original.items() if k not in ("schema_version", "history", "columns")}
        assert meta["schema_version"] == 2 and original["schema_version"] == 1
        assert meta["history"][:-1] == original["history"] and meta["history"][-1]["event"] == "upgraded"
        assert set(original["columns"]) <= set(document) and document["TaskName"] == original["task"]
        assert "Press" in document["Instructions"]  # from the protocol file, found by its SHA-256
    for name in ("dataset_description.json", "README", "participants.tsv", "participants.json", ".bidsignore"):
        assert (old / name).is_file(), name
    assert (old / "participants.tsv").read_text() == "participant_id\tobserver\nsub-f01\tsimulated\nsub-f02\tsimulated\n"
    folder = read_folder(old)
    assert sorted((log.participant, log.session, log.task, log.sidecar["state"]) for log in folder.logs) == [
        ("f01", "1", "csf", "completed"), ("f01", "1", "masking", "completed"), ("f01", "2", "csf", "running"),
        ("f02", "1", "validation", "completed")]
    again = jndlab("upgrade-data", old)
    assert again.returncode == 0 and again.stdout.strip() == f"{old}: no logs of jndlab's first layout; nothing to convert"


def test_a_converted_crashed_session_resumes_as_if_never_interrupted(old, tmp_path, monkeypatch):
    # The fixture's simulated observer describes its rule as the code of its time did (before the masking
    # trials were pooled over every changed pair); resume rightly refuses an observer that is not the one
    # recorded.  Its CSF answers are the same (the CSF rule did not change), so here the observer reports the
    # recorded description: what is tested is that the conversion keeps the session resumable.
    from experiments.observers import SimulatedObserver

    recorded = json.loads((FIXTURE / "data" / "sub-f01" / "ses-2" / "sub-f01_ses-2_task-csf_beh.json")
                          .read_text())["observer"]["rule"]
    real_to_dict = SimulatedObserver.to_dict
    monkeypatch.setattr(SimulatedObserver, "to_dict", lambda self: {**real_to_dict(self), "rule": recorded})
    upgrade(old, protocols=[PROTOCOLS / "csf.toml"])
    kw = dict(participant="f01", session=2, observer="simulated", seed=4)
    resumed = run_session(PROTOCOLS / "csf.toml", data_dir=old, **kw)
    assert resumed.resumed and resumed.state == "completed" and resumed.n_run == 11 and resumed.n_logged == 18
    fresh = run_session(PROTOCOLS / "csf.toml", data_dir=tmp_path / "fresh", **kw)
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in rows]  # noqa: E731
    # trials 1-7 written by the old code, 8-18 by this one: the same as one uninterrupted run.  The same
    # answers, intensities and conditions; the stimulus geometry the old code solved by bisection is now
    # solved by Brent's method (stimuli.geometry.solve_bracketed), both to 1e-13, so the floats agree to that.
    rows_resumed, rows_fresh = strip(read_rows(resumed.tsv, YESNO_COLUMNS).rows), strip(read_rows(fresh.tsv, YESNO_COLUMNS).rows)
    assert [r.keys() for r in rows_resumed] == [r.keys() for r in rows_fresh]
    for a, b in zip(rows_resumed, rows_fresh, strict=True):
        exact = {k: v for k, v in a.items() if not isinstance(v, float)}
        assert exact == {k: b[k] for k in exact}
        assert {k: v for k, v in a.items() if isinstance(v, float)} == pytest.approx(
            {k: v for k, v in b.items() if isinstance(v, float)}, rel=1e-11, abs=1e-15)
    fragment = resumed.tsv.with_name(resumed.tsv.name + ".truncated-1")
    assert fragment.read_bytes() == (FIXTURE / "data" / "sub-f01" / "ses-2" / resumed.tsv.name).read_bytes()[-20:]
    assert [log.sidecar["state"] for log in read_folder(old).logs] == ["completed"] * 4


def test_an_interrupted_upgrade_is_finished_by_running_it_again(old, monkeypatch):
    import experiments.upgrade as up

    tsvs = {p.name: p.read_bytes() for p in old.glob("sub-*/ses-*/*_beh.tsv")}
    real = up.os.rename
    calls = []

    def crash_on_second(src, dst):
        calls.append(src)
        if len(calls) == 2:
            raise KeyboardInterrupt  # killed between two sessions' moves
        return real(src, dst)

    monkeypatch.setattr(up.os, "rename", crash_on_second)
    with pytest.raises(KeyboardInterrupt):
        upgrade(old, protocols=[PROTOCOLS / "csf.toml"])
    monkeypatch.setattr(up.os, "rename", real)
    with pytest.raises(LogError, match=r"a log in jndlab's first layout"):
        read_folder(old)  # half converted: still refused
    report = upgrade(old, protocols=[PROTOCOLS / "csf.toml"])
    assert len(report.converted) == 3  # the first session was converted whole before the interruption, the second half
    assert {p.name: p.read_bytes() for p in old.glob("sub-*/ses-*/beh/*_beh.tsv")} == tsvs
    assert not list(old.glob("sub-*/ses-*/*_beh.*")) and len(read_folder(old).logs) == 4


def test_upgrade_checks_every_session_before_converting_any(old):
    bad = old / "sub-f02" / "ses-1" / "sub-f02_ses-1_task-validation_beh.json"
    sidecar = json.loads(bad.read_text())
    sidecar["participant"] = "f03"
    bad.write_text(json.dumps(sidecar))
    before = checksums(old)
    res = jndlab("upgrade-data", old)
    assert res.returncode == 2 and res.stderr.splitlines() == [
        f"jndlab upgrade-data: error: {bad}: its participant, session and task are not its file name's; nothing was "
        "converted"]
    assert checksums(old) == before


def test_a_file_already_where_a_new_sidecar_goes_is_refused_not_replaced(old):
    """Found by a review: a user's file at ``beh/<stem>.json`` was overwritten by the conversion, and lost."""
    session = old / "sub-f01" / "ses-1"
    mine = session / "beh" / "sub-f01_ses-1_task-csf_beh.json"
    mine.parent.mkdir()
    mine.write_text("mine")
    before = checksums(old)
    res = jndlab("upgrade-data", old)
    assert res.returncode == 2 and res.stderr.splitlines() == [
        f"jndlab upgrade-data: error: {mine}: already exists beside the sidecar to convert there, "
        f"{session / mine.name}; nothing was converted (move it away)"]
    assert checksums(old) == before


def test_without_its_protocol_file_the_instructions_are_left_out_and_said(old):
    report = upgrade(old)  # the sidecars' protocol_file paths are those of a temporary folder, gone
    assert len(report.without_instructions) == 4 and "have no Instructions" in report.summary()
    document = json.loads(report.converted[0].read_text())
    assert "Instructions" not in document and document["TaskDescription"].startswith("Yes/No detection")
