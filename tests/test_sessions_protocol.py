"""Protocol files: the three paper protocols parse and say what the paper says; malformed files give one-line errors."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from experiments.protocol import (CsfProtocol, MaskingProtocol, ProtocolError, QuestSpec, RatingProtocol,
                                  load_protocol, load_stimulus_list, paper_csf_t_guess)
from jnd.perception import Masking
from quest import p_yes_at_threshold
from stimuli.lab import PAPER_CSF_FREQUENCIES_CPD

REPO = Path(__file__).resolve().parents[1]
PROTOCOLS = REPO / "protocols"


def test_the_three_protocols_parse():
    csf = load_protocol(PROTOCOLS / "csf.toml")
    masking = load_protocol(PROTOCOLS / "masking.toml")
    validation = load_protocol(PROTOCOLS / "validation.toml")
    assert isinstance(csf, CsfProtocol) and isinstance(masking, MaskingProtocol)
    assert isinstance(validation, RatingProtocol)
    for p in (csf, masking, validation):
        assert re.fullmatch(r"[0-9a-f]{64}", p.sha256) and p.source.is_file()
        assert p.display.resolution_px == (1920, 1080) and p.display.diagonal_in == 23.0


def test_csf_protocol_is_the_papers():
    p = load_protocol(PROTOCOLS / "csf.toml")
    assert p.display.viewing_distance_cm == 100.0
    measured = [c for c in p.conditions if not c.dummy]
    assert tuple(c.frequency_cpd for c in measured) == PAPER_CSF_FREQUENCIES_CPD  # the 8 frequencies, §3.3.1
    assert p.conditions[0].dummy and sum(c.dummy for c in p.conditions) == 1  # a dummy frequency, first
    assert all(p.n_trials_of(c) == 20 for c in p.conditions)  # 20 QUEST trials each
    assert p.session.sessions_per_participant == 4 and not p.session.interaction
    assert p.quest.beta == 3.6 and 0.02 <= p.quest.gamma <= 0.05
    assert p.condition_ids[1:3] == ("f01.12", "f02.00")
    # t_guess is log10(1/csf(f)) of the paper's CSF (Eq. 6), to the 3 decimals written.
    for c in p.conditions:
        assert c.t_guess == pytest.approx(paper_csf_t_guess(c.frequency_cpd), abs=5e-4)
    # QUEST's threshold is Eq. 11's T: p_threshold = gamma + (1 - gamma - lapse) * (1 - 1/e).
    lapse = p.quest.delta * (1 - p.quest.gamma)
    assert p.quest.p_threshold == pytest.approx(p_yes_at_threshold(false_alarm_rate=p.quest.gamma,
                                                                   lapse_rate=lapse), abs=5e-4)


def test_masking_protocol_is_the_papers():
    p = load_protocol(PROTOCOLS / "masking.toml")
    measured = [c for c in p.conditions if not c.dummy]
    norms = np.array([c.mask_contrast_norm for c in measured])
    np.testing.assert_allclose(norms, np.geomspace(0.6, 4.0, 7), rtol=1e-6)  # 7 log-spaced 0.6..4 x CSF threshold
    assert p.conditions[0].dummy
    assert p.stimulus.frequency_cpd == 2.0 and p.stimulus.subdivisions == 3
    assert p.stimulus.csf_threshold_source == "participant"
    for c in p.conditions:  # t_guess_norm = log10(masking(c~)), Eq. 7 with the paper's fit
        assert c.t_guess_norm == pytest.approx(float(np.log10(Masking()(c.mask_contrast_norm))), abs=5e-5)
    assert p.condition_ids == ("m2.000", "m0.600", "m0.823", "m1.129", "m1.549", "m2.125", "m2.916", "m4.000")


def test_validation_protocol_is_the_papers():
    p = load_protocol(PROTOCOLS / "validation.toml")
    assert p.display.viewing_distance_cm == 50.0
    assert p.session.min_interaction_s == 10.0 and p.session.n_dummy_trials == 5
    assert p.session.lights == ("front", "top-left")
    assert p.session.lights_of(1) == ("front",) and p.session.lights_of(2) == ("top-left",)
    assert p.keys.rating_of("0") == 0 and p.keys.rating_of("kp_5") == 5 and p.keys.rating_of("6") is None
    assert len(p.entries) == 60
    assert {e.noise_method for e in p.entries} == {"jnd", "roughness", "uniform"}
    assert {e.direction for e in p.entries} == {"normal", "random"}
    assert {e.noise_level for e in p.entries} == {1.0, 2.0}
    assert len({e.model for e in p.entries}) == 5
    assert all(e.reference_path.resolve().is_file() for e in p.entries)  # the shared meshes


# --------------------------------------------------------------------------- malformed protocols

MINIMAL = """\
schema_version = 1
kind = "csf"
task = "csf"

[quest]
n_trials = 3
t_guess_sd = 0.5
p_threshold = 0.637
beta = 3.6
delta = 0.01
gamma = 0.03

[[conditions]]
frequency_cpd = 2.0
t_guess = -1.674
"""


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


#: (case, how to change MINIMAL, what the one-line error must say)
MALFORMED = [
    ("not toml", lambda t: t + "\n[quest\n", r"not valid TOML"),
    ("no schema_version", lambda t: _edit(t, "schema_version = 1\n", ""), r"missing key 'schema_version'"),
    ("schema_version 2", lambda t: _edit(t, "schema_version = 1", "schema_version = 2"), r"schema_version=2"),
    ("no kind", lambda t: _edit(t, 'kind = "csf"\n', ""), r"missing key 'kind'"),
    ("unknown kind", lambda t: _edit(t, 'kind = "csf"', 'kind = "2afc"'), r"kind='2afc': expected one of"),
    ("unknown top-level key", lambda t: "colour = 1\n" + t, r"unknown key 'colour' \(allowed in the top level"),
    ("unknown section", lambda t: t + "\n[extras]\na = 1\n", r"unknown key 'extras'"),
    ("unknown quest key", lambda t: _edit(t, "beta = 3.6", "betta = 3.6"), r"unknown key 'quest.betta' \(allowed in \[quest\]"),
    ("missing quest key", lambda t: _edit(t, "beta = 3.6\n", ""), r"missing key 'quest.beta'"),
    ("missing quest table", lambda t: t.split("[quest]")[0] + "[[conditions]]\nfrequency_cpd = 2.0\nt_guess = -1.6\n",
     r"missing key 'quest'"),
    ("wrong type", lambda t: _edit(t, "beta = 3.6", 'beta = "3.6"'), r"quest.beta='3.6': expected a number"),
    ("bool for int", lambda t: _edit(t, "n_trials = 3", "n_trials = true"), r"quest.n_trials=True: expected a whole number"),
    ("float for int", lambda t: _edit(t, "n_trials = 3", "n_trials = 2.5"), r"quest.n_trials=2.5: expected a whole number"),
    ("negative beta", lambda t: _edit(t, "beta = 3.6", "beta = -3.6"), r"quest.beta=-3.6: must be a finite number in \(0"),
    ("nan", lambda t: _edit(t, "t_guess_sd = 0.5", "t_guess_sd = nan"), r"quest.t_guess_sd=nan: must be a finite"),
    ("gamma above p_threshold", lambda t: _edit(t, "gamma = 0.03", "gamma = 0.45").replace("p_threshold = 0.637", "p_threshold = 0.4"),
     r"quest.gamma=0.45: must be < p_threshold=0.4"),
    ("bad method", lambda t: _edit(t, "gamma = 0.03", 'gamma = 0.03\nmethod = "median"'),
     r"quest.method='median': expected one of 'quantile', 'mean', 'mode'"),
    ("min above max contrast", lambda t: _edit(t, "gamma = 0.03", "gamma = 0.03\nmin_contrast = 0.5\nmax_contrast = 0.1"),
     r"quest.min_contrast=0.5: must be < max_contrast=0.1"),
    ("contrast 1", lambda t: _edit(t, "gamma = 0.03", "gamma = 0.03\nmax_contrast = 1.0"), r"quest.max_contrast=1.0"),
    ("no conditions", lambda t: t.split("[[conditions]]")[0], r"missing key 'conditions'"),
    ("only a dummy", lambda t: _edit(t, "frequency_cpd = 2.0", "dummy = true\nfrequency_cpd = 2.0"),
     r"every condition is a dummy"),
    ("duplicate condition", lambda t: t + "\n[[conditions]]\nfrequency_cpd = 2.0\nt_guess = -1.6\n",
     r"conditions\[1\]='f02.00': the same condition is listed twice"),
    ("condition unknown key", lambda t: _edit(t, "t_guess = -1.674", "t_guess = -1.674\ncontrast = 0.1"),
     r"unknown key 'conditions\[0\].contrast'"),
    ("condition missing t_guess", lambda t: _edit(t, "t_guess = -1.674\n", ""), r"missing key 'conditions\[0\].t_guess'"),
    ("condition frequency 0", lambda t: _edit(t, "frequency_cpd = 2.0", "frequency_cpd = 0.0"),
     r"conditions\[0\].frequency_cpd=0.0: must be a finite number in \(0, 64\]"),
    ("conditions not an array", lambda t: "conditions = 3\n" + t.split("[[conditions]]")[0],
     r"conditions=3: expected an array of tables"),
    ("bad task label", lambda t: _edit(t, 'task = "csf"', 'task = "../csf"'), r"task='../csf': must be 1 to 64 ASCII"),
    ("odd screen width", lambda t: t + "\n[display]\nresolution_px = [1921, 1080]\n",
     r"display.resolution_px=\[1921, 1080\]: the width must be even"),
    ("resolution of 3", lambda t: t + "\n[display]\nresolution_px = [1920, 1080, 3]\n",
     r"display.resolution_px=\[1920, 1080, 3\]: expected a list of 2"),
    ("gamma and calibration", lambda t: t + '\n[display]\ngamma = 2.2\ncalibration = "c.json"\n',
     r"display.calibration='c.json': give either gamma or calibration, not both"),
    ("10 bits? 12", lambda t: t + "\n[display]\nbits_per_channel = 12\n", r"display.bits_per_channel=12: must be 8 or 10"),
    ("distance 0", lambda t: t + "\n[display]\nviewing_distance_cm = 0\n", r"display.viewing_distance_cm=0.0"),
    ("unknown key name", lambda t: t + '\n[keys]\nyes = ["yes"]\n', r"keys.yes=\['yes'\]: 'yes' is not a key name"),
    ("same key for yes and no", lambda t: t + '\n[keys]\nyes = ["y"]\nno = ["y"]\n',
     r"keys.no=\['y'\]: key 'y' is also in yes"),
    ("pause key answers", lambda t: t + '\n[keys]\npause = ["n"]\n', r"keys.pause=\['n'\]: key 'n' is also in no"),
    ("empty key list", lambda t: t + "\n[keys]\nyes = []\n", r"keys.yes=\[\]: must list at least one key"),
    ("interaction", lambda t: t + "\n[session]\ninteraction = true\n", r"session.interaction=True: .* must be false"),
    ("bad order", lambda t: t + '\n[session]\norder = "random"\n', r"session.order='random': expected one of"),
    ("zero sessions", lambda t: t + "\n[session]\nsessions_per_participant = 0\n",
     r"session.sessions_per_participant=0: must be a whole number in \[1, 9999\]"),
    ("false alarms + lapses", lambda t: t + "\n[simulation]\nfalse_alarm_rate = 0.6\nlapse_rate = 0.5\n",
     r"simulation.lapse_rate=0.5: false_alarm_rate \+ lapse_rate must be < 1"),
    ("table for a number", lambda t: t + "\n[stimulus]\ntilt_deg = {a = 1}\n", r"stimulus.tilt_deg=\{'a': 1\}: expected a number"),
    ("tilt 90", lambda t: t + "\n[stimulus]\ntilt_deg = 90\n", r"stimulus.tilt_deg=90.0: must be a finite number in \[0, 80\]"),
    ("masking key in csf", lambda t: t + "\n[stimulus]\nsubdivisions = 3\n", r"unknown key 'stimulus.subdivisions'"),
    # an instruction placeholder must name a key (found by a review: a typo was shown to the participant as typed)
    ("unknown placeholder", lambda t: t + '\n[instructions]\ntext = "Press {maybe}"\n',
     r"instructions.text: unknown placeholder \{maybe\} \(the keys it can name: \{yes\}, \{no\}, \{start\}"),
    ("open brace", lambda t: t + '\n[instructions]\npause_text = "Press {resume to go on"\n',
     r"instructions.pause_text: a brace without its pair in 'Press \{resume to go on'"),
    # (a masking condition may give its own frequency_cpd since the preliminary check: t_guess is the csf key left)
    ("masking needs norm", lambda t: _edit(t, 'kind = "csf"', 'kind = "masking"'),
     r"unknown key 'conditions\[0\].t_guess'"),
]


@pytest.mark.parametrize("case, change, message", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_protocol_gives_a_one_line_error_naming_file_and_key(tmp_path, case, change, message):
    path = tmp_path / "bad.toml"
    path.write_text(change(MINIMAL), encoding="utf-8")
    with pytest.raises(ProtocolError, match=message) as info:
        load_protocol(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and "\n" not in text, text


def test_minimal_protocol_parses_with_defaults(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(MINIMAL, encoding="utf-8")
    p = load_protocol(path)
    assert p.condition_ids == ("f02.00",) and p.display.transfer_gamma == 2.2 and p.keys.yes == ("y",)


def test_dummy_sharing_a_frequency_gets_a_distinct_id(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(MINIMAL + "\n[[conditions]]\ndummy = true\nfrequency_cpd = 2.0\nt_guess = -1.6\n", encoding="utf-8")
    assert load_protocol(path).condition_ids == ("f02.00", "f02.00d")


def test_missing_and_unreadable_protocol_files(tmp_path):
    with pytest.raises(ProtocolError, match=r"no such protocol file"):
        load_protocol(tmp_path / "absent.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ProtocolError, match=r"not UTF-8"):
        load_protocol(tmp_path / "bin.toml")


def test_quest_spec_checks_in_python_too():
    with pytest.raises(ValueError, match=r"beta=0.0: must be a finite number in \(0, 100\]"):
        QuestSpec(n_trials=20, t_guess_sd=0.5, p_threshold=0.6, beta=0.0, delta=0.01, gamma=0.03)
    spec = QuestSpec(n_trials=20, t_guess_sd=0.5, p_threshold=0.6, beta=3.6, delta=0.01, gamma=0.03)
    assert spec.max_intensity == pytest.approx(math.log10(0.9))


# --------------------------------------------------------------------------- the validation stimulus list

VALIDATION = """\
schema_version = 1
kind = "validation"
task = "validation"

[stimuli]
list = "list.tsv"
"""

LIST_HEADER = "reference\tstimulus\tnoise_method\tnoise_level\tdirection\n"


def _validation(tmp_path, body: str, header: str = LIST_HEADER, protocol: str = VALIDATION) -> Path:
    (tmp_path / "list.tsv").write_text(header + body, encoding="utf-8")
    (tmp_path / "v.toml").write_text(protocol, encoding="utf-8")
    return tmp_path / "v.toml"


BAD_LISTS = [
    ("unknown column", "a.ply\ta1.ply\tjnd\t1\tnormal\n", LIST_HEADER.replace("direction", "dir"),
     r"list.tsv: line 1: unknown column 'dir'"),
    ("missing column", "a.ply\ta1.ply\tjnd\t1\n", "reference\tstimulus\tnoise_method\tnoise_level\n",
     r"list.tsv: line 1: missing column 'direction'"),
    ("field count", "a.ply\ta1.ply\tjnd\t1\n", LIST_HEADER, r"list.tsv: line 2: 4 tab-separated fields"),
    ("bad level", "a.ply\ta1.ply\tjnd\tone\tnormal\n", LIST_HEADER, r"line 2: column 'noise_level' is 'one'"),
    ("negative level", "a.ply\ta1.ply\tjnd\t-1\tnormal\n", LIST_HEADER,
     r"line 2: column 'noise_level' is '-1', expected a number >= 0$"),
    ("infinite mrms", "a.ply\ta1.ply\tjnd\t1\tnormal\tinf\n", LIST_HEADER.replace("direction", "direction\tmrms"),
     r"line 2: column 'mrms' is 'inf', expected a number >= 0 or n/a$"),
    ("duplicate stimulus", "a.ply\ta1.ply\tjnd\t1\tnormal\nb.ply\ta1.ply\tjnd\t1\tnormal\n", LIST_HEADER,
     r"line 3: stimulus 'a1.ply' is already listed on line 2"),
    ("empty", "", LIST_HEADER, r"the stimulus list has no stimuli"),
    # two references under one model name would be pooled by the analysis (found by a review)
    ("one name, two references", "x/bunny.ply\ta1.ply\tjnd\t1\tnormal\ny/bunny.ply\tb1.ply\tjnd\t1\tnormal\n",
     LIST_HEADER, r"line 3: model 'bunny' is already the name of reference 'x/bunny.ply' \(line 2\), not of "
                  r"'y/bunny.ply'; give each reference its own name in a model column"),
    ("one reference only", "a.ply\ta1.ply\tjnd\t1\tnormal\na.ply\ta2.ply\tjnd\t2\tnormal\n", LIST_HEADER,
     r"2 of 2 stimuli derive from .*a.ply"),
]


@pytest.mark.parametrize("case, body, header, message", BAD_LISTS, ids=[b[0] for b in BAD_LISTS])
def test_malformed_stimulus_list(tmp_path, case, body, header, message):
    path = _validation(tmp_path, body, header)
    with pytest.raises(ProtocolError, match=message) as info:
        load_protocol(path)
    assert "\n" not in str(info.value)


def test_stimulus_list_comments_optional_columns_and_paths(tmp_path):
    header = "# comment\n\nreference\tstimulus\tnoise_method\tnoise_level\tdirection\tmrms\tmodel\n"
    body = "m/a.ply\tn/a1.ply\tjnd\t1\tnormal\t0.001\tA\nm/b.ply\tn/b1.ply\tuniform\t2\trandom\tn/a\t\n"
    entries = load_stimulus_list(_validation(tmp_path, body, header).with_name("list.tsv"))
    assert [e.model for e in entries] == ["A", "b"] and entries[0].mrms == 0.001 and entries[1].mrms is None
    assert entries[0].reference_path == tmp_path / "m" / "a.ply" and entries[1].line == 5


def test_validation_missing_list(tmp_path):
    (tmp_path / "v.toml").write_text(VALIDATION, encoding="utf-8")
    with pytest.raises(ProtocolError, match=r"list.tsv: no such stimulus list"):
        load_protocol(tmp_path / "v.toml")
