"""Participant ids, task names and session numbers: nothing that could put a file outside the data folder."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.ids import IdError, check_participant, check_session, check_task, log_stem, session_dir
from experiments.session import run_session

REPO = Path(__file__).resolve().parents[1]

BAD_IDS = ["", "../x", "a/b", "a\\b", "..", ".", "x y", " x", "sub-01", "a_b", "a.b", "a\x00b", "a\nb", "a\tb",
           "a\x1bb", "\x7f", "é", "ü01", "٣", "a" * 65, "/abs", "~", "x;rm", "*", None, 7, b"ab"]


@pytest.mark.parametrize("bad", BAD_IDS, ids=[repr(b) for b in BAD_IDS])
def test_bad_participant_ids_are_refused(bad):
    with pytest.raises(IdError, match=r"participant=.*: must be"):
        check_participant(bad)


@pytest.mark.parametrize("bad", ["", "../csf", "csf/x", "task-csf", "c s f", "csf\n"])
def test_bad_task_names_are_refused(bad):
    with pytest.raises(IdError, match=r"task=.*: must be 1 to 64 ASCII letters or digits"):
        check_task(bad)


@pytest.mark.parametrize("good", ["01", "sim01", "P3", "a" * 64, "ABCxyz789"])
def test_good_ids(good):
    assert check_participant(good) == good and check_task(good) == good


@pytest.mark.parametrize("bad", [0, -1, 10000, 1.5, "1", True, None])
def test_bad_session_numbers(bad):
    with pytest.raises(IdError, match=r"session=.*: must be a whole number from 1 to 9999"):
        check_session(bad)


def test_paths_are_inside_the_data_folder(tmp_path):
    folder = session_dir(tmp_path, "p01", 3)
    assert folder == tmp_path / "sub-p01" / "ses-3"
    assert log_stem("p01", 3, "csf") == "sub-p01_ses-3_task-csf_beh"


def test_a_symlink_out_of_the_data_folder_is_refused(tmp_path):
    data, outside = tmp_path / "data", tmp_path / "outside"
    data.mkdir()
    outside.mkdir()
    os.symlink(outside, data / "sub-p01")
    with pytest.raises(IdError, match=r"outside the data folder"):
        session_dir(data, "p01", 1)


@pytest.mark.parametrize("bad", ["../x", "a/b", "", "a\x07b"])
def test_run_session_refuses_bad_ids_before_writing_anything(tmp_path, bad):
    with pytest.raises(IdError, match=r"participant="):
        run_session(REPO / "protocols" / "csf.toml", participant=bad, data_dir=tmp_path / "data", observer="simulated")
    assert not (tmp_path / "data").exists() and not (tmp_path / "x").exists()


def test_cli_refuses_a_bad_id_with_one_line_and_status_2(tmp_path):
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "run", str(REPO / "protocols" / "csf.toml"),
                          "--participant", "../../etc", "--data-dir", str(tmp_path / "data"), "--observer", "simulated"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "jndlab run: error: participant='../../etc': must be 1 to 64 ASCII letters or digits "
        "(a BIDS label: no '/', '.', '-', '_', spaces or control characters)"]
    assert not (tmp_path / "data").exists()
