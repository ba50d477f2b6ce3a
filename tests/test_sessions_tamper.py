"""Tampering with a session folder never gives a third outcome: ``fit`` and ``run`` give exactly the untampered
result, or refuse in one line and change nothing on disk (issue 11's acceptance, a hypothesis property).

The folder: a tiny CSF protocol built here (4 frequencies x 3 trials), two completed simulated sessions (p1, p2) and
one aborted after 5 trials (p3, resumable).  Untampered, ``fit`` gives one result and ``run`` resumes p3 into the
rows of an uninterrupted session.  Each example applies one tampering: delete, duplicate, reorder or edit rows of a
TSV; edit a field of a sidecar (jndlab's metadata or its BIDS part); delete a file; move files between
participants.  Deterministic (``derandomize``), a few dozen examples.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from analysis.fit import FitOptions, fit_folder
from experiments.logs import YESNO_COLUMNS, read_rows
from experiments.protocol import load_protocol
from experiments.session import run_session
from experiments.yesno import StimulusCache, simulation_renderer
from checks import CheckError
from jnd.errors import JndlabError

PROTOCOL = """\
schema_version = 1
kind = "csf"
task = "csf"

[session]
order = "interleaved"

[quest]
n_trials = 3
t_guess_sd = 0.5
p_threshold = 0.637
beta = 3.6
delta = 0.01
gamma = 0.03

[[conditions]]
frequency_cpd = 1.12
t_guess = -1.5

[[conditions]]
frequency_cpd = 2.0
t_guess = -1.674

[[conditions]]
frequency_cpd = 5.66
t_guess = -1.55

[[conditions]]
frequency_cpd = 11.3
t_guess = -1.1
"""
PARTICIPANTS = ("p1", "p2", "p3")
TIME_COLUMNS = ("onset_utc", "response_utc")
FIT = FitOptions(n_boot=0)


def _stem(p: str) -> str:
    return f"sub-{p}/ses-1/beh/sub-{p}_ses-1_task-csf_beh"


def checksums(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _rows(tsv: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in read_rows(tsv, YESNO_COLUMNS).rows]


class Lab:
    """The untampered folder, what fit and run give on it, and a renderer shared by every run."""

    def __init__(self, root: Path) -> None:
        (root / "tiny.toml").write_text(PROTOCOL, encoding="utf-8")
        self.protocol = load_protocol(root / "tiny.toml")
        self.renderer = simulation_renderer(self.protocol)
        self.cache = StimulusCache()
        self.data = root / "data"
        for p in ("p1", "p2"):
            self.run(p, self.data)

        def abort_at_trial_5(event, info):
            if event == "logged" and info["trial"] == 5:
                raise KeyboardInterrupt  # Ctrl-C: the session is left aborted, resumable

        with pytest.raises(KeyboardInterrupt):
            self.run("p3", self.data, progress=abort_at_trial_5)
        self.fit = fit_folder(self.data, FIT).summary()
        self.p3_rows = _rows(self.run("p3", root / "reference").tsv)  # p3 uninterrupted

    def run(self, participant: str, data: Path, **kw):
        return run_session(self.protocol, participant=participant, data_dir=data, observer="simulated",
                           renderer=self.renderer, stimulus_cache=self.cache, **kw)

    def release(self) -> None:
        self.renderer.release()


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    lab = Lab(tmp_path_factory.mktemp("tamper"))
    yield lab
    lab.release()


# --------------------------------------------------------------------------- tamperings


def _edit_lines(path: Path, change) -> None:
    lines = path.read_bytes().split(b"\n")
    body, tail = lines[1:-1], lines[-1]  # the file ends with a newline: tail == b""
    path.write_bytes(b"\n".join([lines[0]] + change(body)) + b"\n" + tail)


def tsv_rows(op: str, i: int, j: int):
    def change(body):
        i_, j_ = i % len(body), j % len(body)
        if op == "delete":
            return body[:i_] + body[i_ + 1:]
        if op == "duplicate":
            return body[:i_ + 1] + [body[i_]] + body[i_ + 1:]
        out = list(body)  # reorder
        out[i_], out[j_] = out[j_], out[i_]
        return out
    return change


def tsv_cell(i: int, column: int, value: bytes):
    def change(body):
        cells = body[i % len(body)].split(b"\t")
        cells[column % len(cells)] = value
        out = list(body)
        out[i % len(body)] = b"\t".join(cells)
        return out
    return change


SIDECAR_EDITS = {
    "quest.grain": ("jndlab", "quest", "grain"), "quest.beta": ("jndlab", "quest", "beta"),
    "t_guess": ("jndlab", "conditions", 0, "t_guess"), "state": ("jndlab", "state"),
    "completed": ("jndlab", "completed"), "n_trials_logged": ("jndlab", "n_trials_logged"),
    "participant": ("jndlab", "participant"), "session": ("jndlab", "session"), "history": ("jndlab", "history"),
    "seed": ("jndlab", "seed"), "schema_version": ("jndlab", "schema_version"),
    "integrity": ("jndlab", "integrity", "tsv_bytes"), "TaskDescription": ("TaskDescription",),
    "column description": ("rt_s", "Description"),
}
VALUES = st.sampled_from([0, 1, 2, -1, 0.5, 3.5, 2.0, True, False, None, "x", "p2", "running", "completed", [], {}])


def _set(document, path, value) -> None:
    target = document
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value


tamperings = st.one_of(
    st.tuples(st.just("rows"), st.sampled_from(PARTICIPANTS), st.sampled_from(["delete", "duplicate", "reorder"]),
              st.integers(0, 11), st.integers(0, 11)),
    st.tuples(st.just("cell"), st.sampled_from(PARTICIPANTS), st.integers(0, 11), st.integers(0, 25),
              st.sampled_from([b"n/a", b"0", b"1", b"2", b"-1.5", b"0.031", b"f02.00", b"f16.00", b"x", b""])),
    st.tuples(st.just("sidecar"), st.sampled_from(PARTICIPANTS), st.sampled_from(sorted(SIDECAR_EDITS)), VALUES),
    st.tuples(st.just("delete"), st.sampled_from(PARTICIPANTS), st.sampled_from([".tsv", ".json"])),
    st.tuples(st.just("move"), st.sampled_from(PARTICIPANTS), st.sampled_from(PARTICIPANTS),
              st.sampled_from(["rename", "keep name", "swap"])),
)


def tamper(data: Path, t) -> None:
    kind, p = t[0], t[1]
    stem = data / _stem(p)
    if kind == "rows":
        _edit_lines(stem.with_suffix(".tsv"), tsv_rows(t[2], t[3], t[4]))
    elif kind == "cell":
        _edit_lines(stem.with_suffix(".tsv"), tsv_cell(t[2], t[3], t[4]))
    elif kind == "sidecar":
        path = stem.with_suffix(".json")
        document = json.loads(path.read_text())
        _set(document, SIDECAR_EDITS[t[2]], t[3])
        path.write_text(json.dumps(document, indent=2))
    elif kind == "delete":
        stem.with_suffix(t[2]).unlink()
    else:
        q, how = t[2], t[3]
        other = data / _stem(q)
        if how == "swap" and p != q:
            for ext in (".tsv", ".json"):
                a, b = stem.with_suffix(ext), other.with_suffix(ext)
                tmp = a.with_name(a.name + ".swap")
                a.rename(tmp), b.rename(a), tmp.rename(b)
        elif how != "swap":
            for ext in (".tsv", ".json"):
                src = stem.with_suffix(ext)
                dst = other.with_suffix(ext) if how == "rename" else other.parent / src.name
                if src != dst:
                    shutil.move(src, dst)


def one_line(exc: BaseException, data) -> bool:
    """A user error (jndlab's own, not any ValueError: a numpy or pandas failure would be one too), one line, naming
    a file of the tampered folder."""
    text = str(exc).strip()
    return isinstance(exc, (JndlabError, CheckError)) and "\n" not in text and str(data) in text


@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(t=tamperings)
# Besides the drawn ones, every move between two participants, and edits of the sidecar's BIDS part (not sealed:
# documentation, read by neither fit nor run) and of sealed fields that keep their type.
@example(t=("move", "p1", "p2", "swap"))
@example(t=("move", "p3", "p1", "swap"))
@example(t=("move", "p1", "p2", "rename"))
@example(t=("move", "p3", "p2", "keep name"))
@example(t=("sidecar", "p3", "TaskDescription", "x"))
@example(t=("sidecar", "p1", "column description", "x"))
@example(t=("sidecar", "p2", "quest.beta", 3.5))
@example(t=("sidecar", "p3", "t_guess", -1.0))
@example(t=("sidecar", "p3", "state", "running"))
@example(t=("cell", "p1", 0, 9, b"1"))
def test_fit_and_run_give_the_untampered_result_or_refuse_in_one_line(lab, tmp_path, t):
    data = tmp_path / "data"
    if data.exists():
        shutil.rmtree(data)
    shutil.copytree(lab.data, data)
    tamper(data, t)
    before = checksums(data)
    try:
        fitted = fit_folder(data, FIT).summary()
    except Exception as exc:  # noqa: BLE001  (the property: a refusal must be one line of a user error)
        assert one_line(exc, data), (t, repr(exc))
        assert checksums(data) == before
    else:
        assert fitted == lab.fit, t
    try:
        resumed = lab.run("p3", data)
    except Exception as exc:  # noqa: BLE001
        assert one_line(exc, data), (t, repr(exc))
        assert checksums(data) == before, t  # nothing on disk changes when resume refuses
    else:
        assert resumed.state == "completed" and _rows(resumed.tsv) == lab.p3_rows, t


def test_the_property_sees_tampering(lab, tmp_path):
    """The untampered folder gives the reference results, and an edited cell is refused by both (the test can fail)."""
    data = tmp_path / "data"
    shutil.copytree(lab.data, data)
    assert fit_folder(data, FIT).summary() == lab.fit
    _edit_lines(data / f"{_stem('p3')}.tsv", tsv_cell(2, 11, b"0.123"))  # rt_s of trial 3: used by neither
    with pytest.raises(JndlabError, match=r"sub-p3_ses-1_task-csf_beh.tsv: .* the log was edited after the session wrote it"):
        fit_folder(data, FIT)
    with pytest.raises(JndlabError, match=r"sub-p3_ses-1_task-csf_beh.tsv: .* the log was edited after the session wrote it"):
        lab.run("p3", data)
    clean = tmp_path / "clean"
    shutil.copytree(lab.data, clean)
    assert _rows(lab.run("p3", clean).tsv) == lab.p3_rows
