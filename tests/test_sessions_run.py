"""Simulated sessions offscreen with the real renderer: the paper's CSF and masking protocols, logs, resume and refusals."""

from __future__ import annotations

import fcntl
import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments.csf_threshold import participant_csf_threshold
from experiments.design import randomisation_key
from analysis.log_format import column
from experiments.logs import YESNO_COLUMNS, LogError, columns_dict, read_rows, read_tsv
from experiments.observers import SimulatedObserver
from experiments.protocol import load_protocol
from experiments.session import run_session, simulate_panel
from experiments.yesno import StimulusFactory, plan_conditions, replay_staircases, snap_to_grid
from jnd.errors import JndlabError
from jnd.perception import PerceptualModel
from quest import Quest
from quest.grid import grid_step
from session_files import crash_after, meta

REPO = Path(__file__).resolve().parents[1]
CSF = REPO / "protocols" / "csf.toml"
MASKING = REPO / "protocols" / "masking.toml"
TIME_COLUMNS = ("onset_utc", "response_utc")

SIDECAR_KEYS = ("schema_version", "task", "participant", "session", "protocol_file", "protocol_sha256",
                "software_version", "seed", "start_utc", "end_utc", "completed", "state", "display", "observer", "quest",
                "conditions", "integrity")


@pytest.fixture(scope="module")
def paper_sessions(tmp_path_factory):
    """A simulated CSF session (9 conditions x 20 trials) and then a masking session of the same participant."""
    data = tmp_path_factory.mktemp("data")
    csf = run_session(CSF, participant="sim01", data_dir=data, observer="simulated", seed=3)
    masking = run_session(MASKING, participant="sim01", data_dir=data, observer="simulated", seed=3)
    return data, csf, masking


def _check_dtypes(tsv: Path, sidecar: dict) -> pd.DataFrame:
    frame = read_tsv(tsv)
    want = {"int": np.int64, "float": np.float64, "str": object, "datetime": object}
    for name in frame.columns:
        assert frame[name].dtype == want[column("yesno", name).dtype], name
    return frame


def test_simulated_csf_session_writes_valid_logs(paper_sessions):
    data, result, _ = paper_sessions
    assert result.state == "completed" and result.n_logged == result.n_planned == 180 and not result.resumed
    assert result.tsv == data / "sub-sim01" / "ses-1" / "beh" / "sub-sim01_ses-1_task-csf_beh.tsv"
    document = json.loads(result.json.read_text())
    sidecar = document["jndlab"]
    for key in SIDECAR_KEYS:
        assert key in sidecar, key
    assert sidecar["state"] == "completed" and sidecar["completed"] is True and sidecar["end_utc"]
    assert {k: document[k] for k in columns_dict(YESNO_COLUMNS)} == columns_dict(YESNO_COLUMNS)  # at the top level
    assert document["TaskName"] == "csf" and "Press Y" in document["Instructions"]
    assert sidecar["observer"]["kind"] == "simulated" and sidecar["observer"]["false_alarm_rate"] == 0.03
    assert sidecar["quest"]["beta"] == 3.6 and sidecar["quest"]["method"] == "quantile"
    assert len(sidecar["conditions"]) == 9 and sidecar["conditions"][0]["dummy"]
    assert sidecar["protocol_sha256"] == load_protocol(CSF).sha256
    assert sidecar["display"]["transfer"] == {"kind": "gamma", "gamma": 2.2}
    assert [e["event"] for e in sidecar["history"]] == ["start", "end"]
    frame = _check_dtypes(result.tsv, sidecar)
    assert list(frame["trial"]) == list(range(1, 181))
    assert (frame.groupby("condition").size() == 20).all() and frame["condition"].nunique() == 9
    assert (frame["condition"].iloc[:20] == "f03.00").all() and (frame["dummy"].iloc[:20] == 1).all()
    assert frame["dummy"].iloc[20:].eq(0).all() and frame["mask_contrast"].isna().all()
    assert frame["response"].isin([0, 1]).all() and (frame["response_key"] == "simulated").all()
    # QUEST was updated with the achieved contrast.
    np.testing.assert_allclose(frame["intensity_used"], np.log10(frame["contrast_achieved"]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(frame["contrast_achieved"], frame["contrast_commanded"], rtol=1e-9)
    np.testing.assert_allclose(frame["frequency_achieved_cpd"], frame["frequency_cpd"], rtol=1e-9)
    # Each commanded contrast is QUEST's suggestion moved onto its grid (simulation.snap_to_grid).
    tg = {c["id"]: c["t_guess"] for c in sidecar["conditions"]}
    steps = (np.log10(frame["contrast_commanded"]) - frame["condition"].map(tg)) / 0.01
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert np.all(np.abs(np.log10(frame["contrast_commanded"]) - frame["intensity_commanded"]) <= 0.005 + 1e-9)
    # The observer answered through Eq. 11 with the achieved contrast and frequency.
    obs = SimulatedObserver()
    for row in frame.iloc[::17].itertuples():
        assert row.p_yes_model == pytest.approx(obs.p_yes(row.contrast_achieved, mask_contrast=0.0,
                                                          frequency_cpd=row.frequency_achieved_cpd), rel=1e-12)


def test_csf_staircases_replay_and_estimate_the_model(paper_sessions):
    data, result, _ = paper_sessions
    sidecar = meta(result.json)
    rows = read_rows(result.tsv, YESNO_COLUMNS).rows
    q = sidecar["quest"]
    errors = []
    model = PerceptualModel()
    for cond in sidecar["conditions"]:
        trials = [(r["intensity_used"], r["response"]) for r in rows if r["condition"] == cond["id"]]
        quest = Quest.replay(trials, cond["t_guess"], q["t_guess_sd"],
                             **{k: q[k] for k in ("p_threshold", "beta", "delta", "gamma", "grain", "range")})
        last = [r for r in rows if r["condition"] == cond["id"]][-1]
        assert quest.mean() == last["quest_mean"] and quest.sd() == last["quest_sd"]  # bitwise
        if not cond["dummy"]:
            errors.append(quest.mean() - quest.x_threshold - math.log10(1 / model.csf(cond["frequency_cpd"])))
    errors = np.array(errors)
    assert np.all(np.abs(errors) < 0.35) and abs(errors.mean()) < 0.12, errors  # 20 trials each: QuestSd ~ 0.1


def test_simulated_masking_session_uses_the_participants_csf(paper_sessions):
    data, csf, result = paper_sessions
    assert result.state == "completed" and result.n_logged == 160
    sidecar = meta(result.json)
    thr = sidecar["csf_threshold_at_stimulus"]
    assert thr["source"] == "participant" and thr["sessions"] == [str(csf.tsv)]
    assert thr == participant_csf_threshold(data, "sim01", 2.0)  # replayed from the CSF log, f = 2 measured
    assert 0.5 < thr["value"] / (1 / PerceptualModel().csf(2.0)) < 2.0
    frame = _check_dtypes(result.tsv, sidecar)
    for cond in sidecar["conditions"]:
        assert cond["mask_contrast"] == pytest.approx(cond["mask_contrast_norm"] * thr["value"], rel=1e-12)
        assert cond["t_guess"] == pytest.approx(cond["t_guess_norm"] + thr["log10_value"], rel=1e-12)
        part = frame[frame["condition"] == cond["id"]]
        assert len(part) == 20 and (part["mask_contrast"] == cond["mask_contrast"]).all()
        np.testing.assert_allclose(part["mask_contrast_achieved"], cond["mask_contrast"], rtol=1e-9)
    np.testing.assert_allclose(frame["intensity_used"], np.log10(frame["contrast_achieved"]), atol=1e-12)
    np.testing.assert_allclose(frame["stimulus_contrast"], frame["mask_contrast_achieved"] + frame["contrast_achieved"],
                               rtol=1e-9)
    assert (frame["max_delta_contrast"] >= frame["contrast_achieved"] * (1 - 1e-9)).all()
    obs = SimulatedObserver()
    for row in frame.iloc[::13].itertuples():
        assert row.p_yes_model == pytest.approx(obs.p_yes(row.contrast_achieved, mask_contrast=row.mask_contrast_achieved,
                                                          frequency_cpd=row.frequency_achieved_cpd), rel=1e-12)


def test_a_completed_session_is_never_overwritten(paper_sessions, tmp_path):
    data, result, _ = paper_sessions
    before = result.tsv.read_bytes(), result.json.read_bytes()
    with pytest.raises(LogError, match=r"already completed; nothing is overwritten \(pass --new-session"):
        run_session(CSF, participant="sim01", data_dir=data, observer="simulated", seed=3)
    assert (result.tsv.read_bytes(), result.json.read_bytes()) == before


def test_compact_csf_plane_has_the_full_planes_metadata():
    p = load_protocol(CSF)
    display = p.display.display()
    full = StimulusFactory(p, display, viewport_px=(960, 1080), compact=False)
    compact = StimulusFactory(p, display, viewport_px=p.simulation.viewport_px, compact=True)
    for plan in plan_conditions(p):
        a, b = full.build(plan, 0.05), compact.build(plan, 0.05)
        assert b.test.n_faces < a.test.n_faces or plan.frequency_cpd < 1.2
        # The edge is solved for each viewport's camera and the contrast measured on each lattice's own
        # coordinates, both to the solver's 1e-13 (stimuli/csf.py): equal to rounding (9 ulp seen).
        assert b.contrast == pytest.approx(a.contrast, rel=1e-13)
        assert b.displacement == pytest.approx(a.displacement, rel=1e-12)
        assert b.frequency_cpd == pytest.approx(a.frequency_cpd, rel=1e-12)
        np.testing.assert_array_equal(b.light, a.light)


def test_snapping_to_the_grid_keeps_quests_step(rng):
    p = load_protocol(CSF)
    q = Quest.from_params(p.quest.quest_params(-1.6))
    for x in rng.uniform(-4.5, 0.5, 500):
        x = float(np.clip(x, p.quest.min_intensity, p.quest.max_intensity))
        s = snap_to_grid(x, q)
        assert p.quest.min_intensity <= s <= p.quest.max_intensity
        kw = dict(t_guess=-1.6, grain=0.01, half=250)
        if abs(s - x) < 0.005 - 1e-12:
            assert grid_step(s, **kw) == grid_step(x, **kw)


# --------------------------------------------------------------------------- a small protocol for resume tests

SMALL = """\
schema_version = 1
kind = "csf"
task = "csf"

[session]
sessions_per_participant = 2
order = "interleaved"

[quest]
n_trials = 6
t_guess_sd = 0.5
p_threshold = 0.637
beta = 3.6
delta = 0.01
gamma = 0.03

[[conditions]]
dummy = true
frequency_cpd = 3.0
t_guess = -1.639

[[conditions]]
frequency_cpd = 2.0
t_guess = -1.674

[[conditions]]
frequency_cpd = 8.0
t_guess = -1.286
"""


@pytest.fixture
def small(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL, encoding="utf-8")
    return path


def _rows(tsv):
    return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in read_rows(tsv, YESNO_COLUMNS).rows]


def test_resume_after_a_crash_equals_an_uninterrupted_run(small, tmp_path):
    ref = run_session(small, participant="p1", data_dir=tmp_path / "a", observer="simulated", seed=5)
    crashed = run_session(small, participant="p1", data_dir=tmp_path / "b", observer="simulated", seed=5)
    crash_after(crashed, 7, extra=b"8\tf02.00\t0\t2.0\tn/a\t-1.6")  # and a truncated 8th line
    resumed = run_session(small, participant="p1", data_dir=tmp_path / "b", observer="simulated", seed=5)
    assert resumed.resumed and resumed.state == "completed" and resumed.n_run == 11 and resumed.n_logged == 18
    assert _rows(resumed.tsv) == _rows(ref.tsv)
    saved = resumed.tsv.with_name(resumed.tsv.name + ".truncated-1")
    assert saved.read_bytes() == b"8\tf02.00\t0\t2.0\tn/a\t-1.6"
    history = meta(resumed.json)["history"]
    assert [e["event"] for e in history] == ["start", "end", "resume", "end"]
    assert history[2]["next_trial"] == 8 and history[2]["truncated_line_saved_to"] == str(saved)


def test_resume_refuses_an_edited_log(small, tmp_path):
    r = run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")
    crash_after(r, 9)
    lines = r.tsv.read_text().split("\n")
    cells = lines[3].split("\t")
    cells[9] = str(1 - int(cells[9]))  # flip the response of trial 3
    lines[3] = "\t".join(cells)
    r.tsv.write_text("\n".join(lines))
    with pytest.raises(LogError, match=r"line 4: quest_mean=.* in the log but replaying the trials gives"):
        run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")


def test_resume_refuses_a_log_of_another_schedule(small, tmp_path):
    r = run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")
    crash_after(r, 5)
    text = r.tsv.read_text().replace("\tf03.00\t", "\tf02.00\t", 1)
    r.tsv.write_text(text)
    with pytest.raises(LogError, match=r"where the session's schedule has"):
        run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")


@pytest.mark.parametrize("change, message", [
    ({"seed": 1}, r"seed=0 in the sidecar, 1 now \(rerun with the session's --seed\)"),
    # the key that differs is named (a review found two identical 120-character cuts of the observers' JSON)
    ({"observer": SimulatedObserver(false_alarm_rate=0.1)},
     r"was started with another observer \(observer.false_alarm_rate=0.03 then, 0.1 now\); resume it with the same "
     r"--observer and --params"),
])
def test_resume_refuses_another_seed_or_observer(small, tmp_path, change, message):
    r = run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")
    crash_after(r, 4)
    kw = dict(participant="p1", data_dir=tmp_path, observer="simulated")
    with pytest.raises(LogError, match=message):
        run_session(small, **{**kw, **change})


def test_resume_refuses_a_changed_protocol_file(small, tmp_path):
    r = run_session(small, participant="p1", data_dir=tmp_path / "d", observer="simulated")
    crash_after(r, 4)
    small.write_text(SMALL.replace("n_trials = 6", "n_trials = 7"), encoding="utf-8")
    with pytest.raises(LogError, match=r"protocol_sha256=.* \(the protocol file changed since the session started"):
        run_session(small, participant="p1", data_dir=tmp_path / "d", observer="simulated")
    again = run_session(small, participant="p1", data_dir=tmp_path / "d", observer="simulated", new_session=True)
    assert again.session == 2 and again.state == "completed"


def test_new_session_and_the_session_limit(small, tmp_path):
    a = run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")
    b = run_session(small, participant="p1", data_dir=tmp_path, observer="simulated", new_session=True)
    assert (a.session, b.session) == (1, 2)
    assert b.tsv.name == "sub-p1_ses-2_task-csf_beh.tsv"
    # Another session gives another order.
    assert [r["condition"] for r in _rows(a.tsv)] != [r["condition"] for r in _rows(b.tsv)]
    with pytest.raises(JndlabError, match=r"session=3: .* has sessions_per_participant = 2"):
        run_session(small, participant="p1", data_dir=tmp_path, observer="simulated", new_session=True)


def test_a_log_without_its_sidecar_and_a_locked_folder_are_refused(small, tmp_path):
    folder = tmp_path / "sub-p1" / "ses-1" / "beh"
    folder.mkdir(parents=True)
    (folder / "sub-p1_ses-1_task-csf_beh.tsv").write_text("trial\n")
    with pytest.raises(LogError, match=r"exists without its sidecar"):
        run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")
    other = tmp_path / "sub-p2" / "ses-1" / "beh"
    other.mkdir(parents=True)
    fd = os.open(other, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        with pytest.raises(LogError, match=r"another process is running a session in this folder"):
            run_session(small, participant="p2", data_dir=tmp_path, observer="simulated")
    finally:
        os.close(fd)


def test_an_interrupt_between_a_rows_write_and_its_count_counts_the_row(small, tmp_path, monkeypatch):
    """SIGTERM (raised as KeyboardInterrupt by the CLI) can land after a row is written and before the loop counts it
    (a fresh-clone CI run of test_cli_interrupt saw 8 rows and a sidecar saying 7).  Here the interrupt comes right
    after the 5th row's write: the sidecar must say 5 trials logged, and the resumed session must equal an
    uninterrupted one."""
    from experiments.logs import TsvLog

    ref = run_session(small, participant="p1", data_dir=tmp_path / "a", observer="simulated", seed=5)
    append = TsvLog.append

    def append_then_interrupt(self, row):
        append(self, row)
        if row["trial"] == 5:
            raise KeyboardInterrupt

    monkeypatch.setattr(TsvLog, "append", append_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_session(small, participant="p1", data_dir=tmp_path / "b", observer="simulated", seed=5)
    monkeypatch.setattr(TsvLog, "append", append)
    sidecar = meta(next((tmp_path / "b").rglob("*_beh.json")))
    assert sidecar["state"] == "aborted" and sidecar["history"][-1]["event"] == "interrupted"
    assert sidecar["n_trials_logged"] == sidecar["history"][-1]["trials_logged"] == 5  # the 5 rows on disk
    resumed = run_session(small, participant="p1", data_dir=tmp_path / "b", observer="simulated", seed=5)
    assert resumed.resumed and resumed.n_run == 13 and resumed.n_logged == 18  # 18 = 3 conditions x 6 trials (SMALL)
    assert _rows(resumed.tsv) == _rows(ref.tsv)


def test_a_crash_before_the_first_row_resumes(small, tmp_path):
    r = run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")
    ref = _rows(r.tsv)
    crash_after(r, 0, header_sealed=False)
    r.tsv.write_bytes(b"tri")  # even the header was cut
    again = run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")
    assert again.n_run == 18 and _rows(again.tsv) == ref


def test_masking_needs_the_participants_csf_or_a_model(tmp_path):
    with pytest.raises(JndlabError, match=r"participant 'nobody' has no completed 'csf' session"):
        run_session(MASKING, participant="nobody", data_dir=tmp_path, observer="simulated")
    assert not list(tmp_path.glob("sub-nobody/ses-1/beh/*.tsv"))


def test_masking_contrasts_from_a_params_model(tmp_path):
    text = MASKING.read_text().replace('csf_threshold_source = "participant"', 'csf_threshold_source = "params"')
    text = text.replace("n_trials = 20", "n_trials = 2")
    path = tmp_path / "m.toml"
    path.write_text(text)
    model = PerceptualModel().replace(csf=PerceptualModel().csf.__class__(a=-10.0))
    r = run_session(path, participant="p1", data_dir=tmp_path, observer="simulated", params=model)
    thr = meta(r.json)["csf_threshold_at_stimulus"]
    assert thr["source"] == "params" and thr["value"] == pytest.approx(1 / model.csf(2.0))
    # Bounds the stimulus cannot reach are lowered for the session (and logged per condition).
    low = {c["id"]: c["max_contrast"] for c in meta(r.json)["conditions"]}
    assert all(v <= 0.5 for v in low.values())
    big = tmp_path / "big.toml"
    big.write_text(text.replace("mask_contrast_norm = 4.0", "mask_contrast_norm = 30.0"))
    r2 = run_session(big, participant="p2", data_dir=tmp_path, observer="simulated")
    conds = {c["id"]: c for c in meta(r2.json)["conditions"]}
    assert conds["m30.000"]["max_contrast"] <= 0.99 - conds["m30.000"]["mask_contrast"]
    frame = read_tsv(r2.tsv)
    assert (frame["contrast_commanded"] <= frame["condition"].map({k: c["max_contrast"] for k, c in conds.items()})
            * (1 + 1e-9)).all()
    huge = tmp_path / "huge.toml"
    huge.write_text(text.replace("mask_contrast_norm = 4.0", "mask_contrast_norm = 60.0"))
    with pytest.raises(JndlabError, match=r"condition m60.000: mask contrast .* must be below 0.99"):
        run_session(huge, participant="p3", data_dir=tmp_path, observer="simulated")


def test_panel_is_the_same_in_one_or_two_processes(small, tmp_path):
    one = simulate_panel([small], data_dir=tmp_path / "one", participants=2, sessions=1)
    two = simulate_panel([small], data_dir=tmp_path / "two", participants=2, sessions=1, processes=2)
    assert [(r.participant, r.session) for r in one] == [(r.participant, r.session) for r in two] == \
        [("sim01", 1), ("sim02", 1)]
    for a, b in zip(one, two):
        assert _rows(a.tsv) == _rows(b.tsv)
    assert _rows(one[0].tsv) != _rows(one[1].tsv)


def test_replay_helper_matches_the_log(small, tmp_path):
    r = run_session(small, participant="p1", data_dir=tmp_path, observer="simulated")
    sidecar = meta(r.json)
    p = load_protocol(small)
    plans = plan_conditions(p)
    quests = replay_staircases(plans, p.quest, read_rows(r.tsv, YESNO_COLUMNS).rows, source="x")
    assert set(quests) == {"f03.00", "f02.00", "f08.00"} and all(q.n_trials == 6 for q in quests.values())
    assert sidecar["randomisation_key"] == randomisation_key(protocol_sha256=p.sha256, task="csf", participant="p1",
                                                             session=1)


def test_cli_refuses_to_rerun_a_completed_session(paper_sessions):
    import subprocess
    import sys

    data, result, _ = paper_sessions
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "run", str(CSF), "--participant", "sim01",
                          "--data-dir", str(data), "--observer", "simulated", "--seed", "3"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"jndlab run: error: {result.json}: sub-sim01 ses-1 task-csf is already completed; nothing is overwritten "
        "(pass --new-session for the next free session)"]


def test_text_screens_are_drawn_with_pillow():
    from experiments.screens import fill, text_image

    img = text_image(fill("Press {yes} or {no}", {"yes": "Y", "no": "N"}), (1920, 1080), font_px=40, luminance=0.8)
    assert img.dtype == np.float32 and img.shape[0] <= 1080 and img.shape[1] <= 1920
    assert img.max() == pytest.approx(0.8) and img.min() == 0.0 and (img > 0.4).mean() < 0.3


def test_cli_observer_rates_and_exit_status(small, tmp_path, capsys):
    from experiments.cli import main

    args = ["run", str(small), "--participant", "c1", "--data-dir", str(tmp_path), "--observer", "simulated", "--quiet"]
    assert main(args + ["--false-alarm-rate", "0.2", "--lapse-rate", "0.05"]) == 0
    sidecar = meta(next(tmp_path.glob("sub-c1/ses-1/beh/*.json")))
    assert sidecar["observer"]["false_alarm_rate"] == 0.2 and sidecar["observer"]["lapse_rate"] == 0.05
    assert "completed, 18/18 trials logged" in capsys.readouterr().out
    assert main(args[:-3] + ["--observer", "human", "--lapse-rate", "0.1"]) == 2
    assert capsys.readouterr().err.strip() == \
        "jndlab run: error: --false-alarm-rate/--lapse-rate: only with --observer simulated"
