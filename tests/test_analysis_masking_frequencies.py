"""The preliminary masking check of §3.3.2: masking at 3 frequencies, and whether the normalised curves agree.

``protocols/masking-frequencies.toml`` (its conditions, its validation), a real simulated session of
it (one CSF threshold per frequency, logged), and ``jndlab fit`` on simulated panels
(:mod:`experiments.fast_panel`): observers of the paper's model, whose normalised curves are the
same at every frequency by construction (the fit must say they agree), and observers whose masking
gain is twice as large at 4 cpd (the fit must say they differ).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.fit import FitOptions, fit_logs
from analysis.logs import read_log
from analysis.masking_frequencies import compare_frequencies, gain_with_shape
from experiments.csf_threshold import model_csf_threshold
from experiments.fast_panel import fast_panel
from experiments.protocol import MaskingProtocol, ProtocolError, load_protocol
from experiments.session import run_session
from experiments.yesno import csf_threshold_metadata, masking_csf_thresholds, plan_conditions
from jnd.perception import CSF, Masking, PerceptualModel
from stimuli.lab import PAPER_CSF_FREQUENCIES_CPD, PAPER_MASKING_FREQUENCY_CPD
from stimuli.masking import masking_stimulus

REPO = Path(__file__).resolve().parents[1]
PROTOCOL = REPO / "protocols" / "masking-frequencies.toml"
CSF_PROTOCOL = REPO / "protocols" / "csf.toml"
FREQUENCIES = (1.12, 2.0, 4.0)  # our choice (the paper does not name its 3): protocols/masking-frequencies.toml
MASKS = np.geomspace(0.6, 4.0, 7)  # the paper's 7 masks, 0.6-4 x the CSF threshold (§3.3.2)
PAPER_GAIN = 0.0078 * 88.29  # k1 * k2**s of the paper's Eq. 7 fit (s = 1): 0.6887


# ----------------------------------------------------------------------------- the protocol


def test_the_protocol_measures_the_papers_masks_at_three_csf_frequencies():
    p = load_protocol(PROTOCOL)
    assert isinstance(p, MaskingProtocol) and p.task == "masking"
    assert p.frequencies_cpd == FREQUENCIES
    assert set(FREQUENCIES) <= set(PAPER_CSF_FREQUENCIES_CPD)  # measured by the CSF experiment, not interpolated
    assert p.stimulus.frequency_cpd is None and p.stimulus.subdivisions == 3  # the sphere of Fig. 6
    assert p.conditions[0].dummy and sum(c.dummy for c in p.conditions) == 1
    measured = [c for c in p.conditions if not c.dummy]
    assert len(measured) == 21
    for f in FREQUENCIES:
        norms = [c.mask_contrast_norm for c in measured if c.frequency_cpd == f]
        np.testing.assert_allclose(norms, MASKS, rtol=1e-6)
    for c in p.conditions:  # t_guess_norm = log10(masking(c~)), Eq. 7 with the paper's fit, to the 4 decimals written
        assert c.t_guess_norm == pytest.approx(float(np.log10(Masking()(c.mask_contrast_norm))), abs=5e-5)
    ids = p.condition_ids
    assert len(set(ids)) == len(ids)
    assert ids[0] == "f02.00m2.000" and ids[1] == "f01.12m0.600" and ids[-1] == "f04.00m4.000"
    assert all(p.n_trials_of(c) == 20 for c in p.conditions)
    # The paper's one-frequency protocol keeps its ids and its 2 cpd.
    main = load_protocol(REPO / "protocols" / "masking.toml")
    assert main.condition_ids[1] == "m0.600" and main.frequencies_cpd == (PAPER_MASKING_FREQUENCY_CPD,)


def test_the_target_pair_dominates_at_the_protocols_frequencies_and_not_at_8_cpd():
    """Why 4 cpd is the highest frequency (the protocol's comment): measured with the stimulus builder."""
    model = PerceptualModel()
    for f in FREQUENCIES:
        t_csf = 1.0 / float(model.csf(f))
        for c in (MASKS[0], MASKS[-1]):
            for k in (1.0, 4.0):  # increments of 1 and 4 x the Eq. 8 threshold
                s = masking_stimulus(c * t_csf, k * float(model.threshold(c * t_csf, f)), frequency_cpd=f,
                                     viewport_px=(160, 180))
                assert s.neighbour_contrast_ratio < 0.97, (f, c, k)
    t8 = 1.0 / float(model.csf(8.0))
    s = masking_stimulus(2.915693 * t8, float(model.threshold(2.915693 * t8, 8.0)), frequency_cpd=8.0,
                         viewport_px=(160, 180))
    assert s.neighbour_contrast_ratio > 1.0  # 1.23 measured: another pair changes more than the target


def test_each_condition_is_scaled_by_the_csf_threshold_at_its_own_frequency():
    p = load_protocol(PROTOCOL)
    model = PerceptualModel()
    thresholds = masking_csf_thresholds(p, lambda f: model_csf_threshold(model, f))
    assert sorted(thresholds) == list(FREQUENCIES)
    plans = plan_conditions(p, csf_thresholds=thresholds)
    for plan, c in zip(plans, p.conditions):
        t_csf = 1.0 / CSF()(c.frequency_cpd)  # Eq. 6 of the paper: 0.02207, 0.02117, 0.02620 at 1.12, 2, 4 cpd
        assert plan.frequency_cpd == c.frequency_cpd
        assert plan.mask_contrast == pytest.approx(c.mask_contrast_norm * t_csf, rel=1e-12)
        assert plan.t_guess == pytest.approx(c.t_guess_norm + np.log10(t_csf), abs=1e-12)
    record = csf_threshold_metadata(thresholds)
    assert list(record) == ["csf_thresholds_at_stimulus"]
    assert [r["frequency_cpd"] for r in record["csf_thresholds_at_stimulus"]] == list(FREQUENCIES)
    one = {2.0: model_csf_threshold(model, 2.0)}
    assert csf_threshold_metadata(one) == {"csf_threshold_at_stimulus": one[2.0]}  # the one-frequency record, unchanged


def _conditions_text(frequencies, *, own=True) -> str:
    out = ""
    for k, f in enumerate(frequencies):
        out += "\n[[conditions]]\n" + (f"frequency_cpd = {f}\n" if f is not None and own else "")
        out += f"mask_contrast_norm = {1.0 + 0.5 * k}\nt_guess_norm = 0.05\n"
    return out


BASE = PROTOCOL.read_text()[:PROTOCOL.read_text().index("# mask_contrast_norm = mask contrast")]
TAIL = PROTOCOL.read_text()[PROTOCOL.read_text().index("[simulation]"):]

HOSTILE = [
    ("missing", _conditions_text([2.0, None, 4.0]), r"conditions\[1\]\.frequency_cpd is missing: the other conditions "
                                                    r"set their own frequency"),
    ("negative", _conditions_text([2.0, -2.0, 4.0]), r"conditions\[1\]\.frequency_cpd=-2\.0: must be a finite number"),
    ("zero", _conditions_text([0.0, 2.0]), r"conditions\[0\]\.frequency_cpd=0\.0: must be a finite number"),
    ("not a number", _conditions_text(['"4"', 2.0]), r"conditions\[0\]\.frequency_cpd='4': expected a number"),
    ("nan", _conditions_text(["nan", 2.0]), r"conditions\[0\]\.frequency_cpd=nan: must be a finite number"),
]


@pytest.mark.parametrize("case, conditions, message", HOSTILE, ids=[h[0] for h in HOSTILE])
def test_a_bad_condition_frequency_is_one_line_naming_file_and_field(tmp_path, case, conditions, message):
    path = tmp_path / "bad.toml"
    path.write_text(BASE + conditions + "\n" + TAIL, encoding="utf-8")
    with pytest.raises(ProtocolError, match=message) as info:
        load_protocol(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and "\n" not in text


def test_a_frequency_in_two_places_or_a_condition_twice_is_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace("subdivisions = 3", "frequency_cpd = 2.0\nsubdivisions = 3") + _conditions_text([2.0, 4.0])
                    + "\n" + TAIL)
    with pytest.raises(ProtocolError, match=r"bad\.toml: stimulus\.frequency_cpd=2\.0: the conditions set their own "
                                            r"frequency_cpd; give the frequency in one place"):
        load_protocol(path)
    twice = _conditions_text([4.0, 2.0]) + "\n[[conditions]]\nfrequency_cpd = 4.0\nmask_contrast_norm = 1.0\nt_guess_norm = 0.1\n"
    path.write_text(BASE + twice + "\n" + TAIL)
    with pytest.raises(ProtocolError, match=r"conditions\[2\]='f04\.00m1\.000': the same condition is listed twice"):
        load_protocol(path)


def test_the_cli_refuses_a_negative_frequency_in_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE + _conditions_text([2.0, -4.0]) + "\n" + TAIL)
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "run", str(path), "--participant", "01",
                          "--session", "1", "--data-dir", str(tmp_path / "data"), "--observer", "simulated"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jndlab run: error: ") and "conditions[1].frequency_cpd=-4.0" in lines[0]
    assert not (tmp_path / "data").exists()


def test_a_real_session_logs_each_conditions_frequency_and_csf_threshold(tmp_path):
    """The real runner (offscreen render, simulated observer) on the protocol cut to its dummy and the lowest and
    highest mask at each frequency, 2 trials each."""
    text = BASE.replace('csf_threshold_source = "participant"', 'csf_threshold_source = "params"')
    text = text.replace("n_trials = 20", "n_trials = 2")
    conditions = "\n[[conditions]]\ndummy = true\nfrequency_cpd = 2.0\nmask_contrast_norm = 2.0\nt_guess_norm = 0.1629\n"
    for f in FREQUENCIES:
        for c, t in ((0.6, 0.0025), (4.0, 0.4415)):
            conditions += f"\n[[conditions]]\nfrequency_cpd = {f}\nmask_contrast_norm = {c}\nt_guess_norm = {t}\n"
    path = tmp_path / "mf.toml"
    path.write_text(text + conditions + "\n" + TAIL)
    r = run_session(path, participant="p1", data_dir=tmp_path / "data", observer="simulated", seed=5)
    assert r.state == "completed" and r.n_logged == 7 * 2
    log = read_log(r.tsv)  # the analysis reads and checks it (sidecar keys of analysis.log_format)
    meta = log.sidecar
    assert "csf_threshold_at_stimulus" not in meta
    thresholds = meta["csf_thresholds_at_stimulus"]
    assert [t["frequency_cpd"] for t in thresholds] == list(FREQUENCIES)
    for t in thresholds:
        assert t["value"] == pytest.approx(1.0 / CSF()(t["frequency_cpd"]), rel=1e-12)  # Eq. 6, the params source
    conditions = {c["id"]: c for c in meta["conditions"]}
    trials = log.trials
    for cid, rows in trials.groupby("condition"):
        c = conditions[cid]
        assert cid.startswith(f"f{c['frequency_cpd']:05.2f}m")
        np.testing.assert_allclose(rows["frequency_cpd"], c["frequency_cpd"], rtol=0)
        np.testing.assert_allclose(pd.to_numeric(rows["frequency_achieved_cpd"]), c["frequency_cpd"], rtol=1e-9)
        np.testing.assert_allclose(rows["mask_contrast"], c["mask_contrast"], rtol=0)
    assert meta["stimulus"]["frequency_cpd"] == list(FREQUENCIES)


# ----------------------------------------------------------------------------- the test itself


def _points(gains: dict, *, noise_log10: float, seed: int) -> pd.DataFrame:
    """Pooled points on Eq. 7 (paper's s and b) with each frequency's gain, plus Gaussian noise of known SD."""
    rng = np.random.default_rng(seed)
    rows = []
    for f, g in gains.items():
        y = np.log10(Masking(k1=g / 88.29)(MASKS)) + noise_log10 * rng.standard_normal(MASKS.size)
        rows += [{"frequency_cpd": f, "mask_norm": c, "log10_threshold_norm": v, "se": noise_log10}
                 for c, v in zip(MASKS, y)]
    return pd.DataFrame(rows)


def test_the_f_test_on_points_of_known_curves():
    same = compare_frequencies(_points(dict.fromkeys(FREQUENCIES, PAPER_GAIN), noise_log10=0.02, seed=1))
    assert same.df_num == 6 and same.df_den == 12  # 3 x 3 - 3 and 21 - 9 (module docstring)
    assert same.agree and same.p_value > 0.05
    for c in same.curves:  # the common shape is the truth's: each gain within 5 % (noise 0.02 log10 on 7 points)
        assert c.gain_common_shape == pytest.approx(PAPER_GAIN, rel=0.05)
        assert c.gain_common_shape_ci95[0] < c.gain_common_shape < c.gain_common_shape_ci95[1]
    differ = compare_frequencies(_points({1.12: PAPER_GAIN, 2.0: PAPER_GAIN, 4.0: 1.5 * PAPER_GAIN},
                                         noise_log10=0.02, seed=1))
    assert not differ.agree and differ.p_value < 1e-3
    # Not testable: one frequency, or too few points for the separate curves.
    assert compare_frequencies(_points({2.0: PAPER_GAIN}, noise_log10=0.02, seed=2)) is None
    few = _points(dict.fromkeys((2.0, 4.0), PAPER_GAIN), noise_log10=0.02, seed=2)
    assert compare_frequencies(few.groupby("frequency_cpd").head(3)) is None  # 6 points, 6 parameters
    with pytest.raises(ValueError, match=r"alpha=1\.5: must be in \(0, 1\)"):
        compare_frequencies(few, alpha=1.5)


# ----------------------------------------------------------------------------- simulated panels


@dataclasses.dataclass(frozen=True)
class GainAtOneFrequency(PerceptualModel):
    """An observer whose masking depends on frequency: Eq. 8 with ``masking_at`` at ``at_cpd`` (to 0.01 cpd),
    ``masking`` elsewhere.  Its CSF is the paper's, so normalising by the CSF cannot remove the difference."""

    masking_at: Masking = dataclasses.field(default_factory=Masking)
    at_cpd: float = 4.0

    def threshold(self, contrast, f_cpd):
        f = np.asarray(f_cpd, dtype=np.float64)
        other = PerceptualModel(csf=self.csf, masking=self.masking_at, psychometric=self.psychometric)
        return np.where(np.abs(f - self.at_cpd) < 0.005, other.threshold(contrast, f),
                        PerceptualModel.threshold(self, contrast, f))


PANEL = dict(participants=3, sessions=2)  # 3 observers x 2 sessions of both protocols: ~10 s each on 2 cores


def _gains_with_the_truths_shape(result) -> dict:
    """Each frequency's gain with s and b held at the paper's (1, 4.207): comparable with a true gain (with free s
    the gain trades off against s; DESIGN.md: compare curves, not raw k1, k2)."""
    return {c.frequency_cpd: gain_with_shape(c.fit.mask_norm, c.fit.log10_threshold_norm, c.fit.se, s=1.0, b=4.207,
                                             start_gain=PAPER_GAIN)[0] for c in result.masking_frequencies.curves}


@pytest.mark.slow
def test_a_panel_of_the_papers_model_agrees_and_one_with_frequency_dependent_masking_does_not():
    paper = fit_logs(fast_panel([CSF_PROTOCOL, PROTOCOL], seed=21, **PANEL), FitOptions(n_boot=0))
    mf = paper.masking_frequencies
    assert mf is not None and [c.frequency_cpd for c in mf.curves] == list(FREQUENCIES)
    print("\n".join(mf.lines()))
    assert mf.agree and mf.p_value > 0.05  # p = 0.26 measured (seed 21)
    # Each frequency's gain within 10 % of the paper's 0.6887 (measured: 0.712, 0.695, 0.664; seeds 21 and 22 gave
    # at most 4.6 % off), and its own Eq. 7 curve within 15 % of the true one at the 7 masks (measured: <= 8.5 %).
    for f, g in _gains_with_the_truths_shape(paper).items():
        assert g == pytest.approx(PAPER_GAIN, rel=0.10), f
    for c in mf.curves:
        assert np.all(np.abs(c.fit.masking(MASKS) / Masking()(MASKS) - 1) < 0.15), c.frequency_cpd
    assert not any("DIFFER" in w for w in paper.warnings)

    truth = GainAtOneFrequency(masking_at=Masking(k1=2 * 0.0078), at_cpd=4.0)  # gain 1.377 at 4 cpd
    other = fit_logs(fast_panel([CSF_PROTOCOL, PROTOCOL], seed=21, model=truth, **PANEL), FitOptions(n_boot=0))
    mf = other.masking_frequencies
    print("\n".join(mf.lines()))
    assert not mf.agree and mf.p_value < 1e-3  # p < 1e-6 measured (seeds 21, 22)
    gains = _gains_with_the_truths_shape(other)
    # 4 cpd within 10 % of the doubled gain 1.377 (measured 1.347), the others of 0.6887 (0.712, 0.695).
    assert gains[4.0] == pytest.approx(2 * PAPER_GAIN, rel=0.10)
    for f in (1.12, 2.0):
        assert gains[f] == pytest.approx(PAPER_GAIN, rel=0.10)
    assert any("masking curves DIFFER between frequencies" in w for w in other.warnings)


@pytest.mark.slow
def test_jndlab_fit_prints_the_check_and_writes_it(tmp_path, capsys):
    """`jndlab fit` on a panel written to disk by the real runner: summary lines, --json, params.toml, the figure."""
    import tomllib

    from experiments import simulate_panel
    from experiments.cli import main

    data = tmp_path / "data"
    small = tmp_path / "mf.toml"  # 3 trials per staircase: what is checked here is the output, not the estimates
    small.write_text(PROTOCOL.read_text().replace("n_trials = 20", "n_trials = 3"))
    csf_small = tmp_path / "csf.toml"
    csf_small.write_text(CSF_PROTOCOL.read_text().replace("n_trials = 20", "n_trials = 3"))
    simulate_panel([csf_small, small], data_dir=data, participants=1, sessions=1, seed=4)
    out = tmp_path / "params.toml"
    capsys.readouterr()
    assert main(["fit", str(data), "-o", str(out), "--bootstrap", "0", "--plots", str(tmp_path / "plots")]) == 0
    lines = capsys.readouterr().out.splitlines()
    start = lines.index("masking per frequency (normalised by the CSF at each; the preliminary check of section 3.3.2):")
    for k, f in enumerate(FREQUENCIES):
        assert lines[start + 1 + k].startswith(f"  {f:5.2f} cpd: k1*k2^s = ")
    assert lines[start + 4].startswith("  common: k1*k2^s = ")
    assert "the normalised masking curves" in lines[start + 5] and "F(6, 12) = " in lines[start + 5]
    prov = tomllib.loads(out.read_text())["provenance"]["masking_frequencies"]
    assert prov["frequency_cpd"] == list(FREQUENCIES) and prov["df_num"] == 6 and prov["df_den"] == 12
    assert 0.0 <= prov["p_value"] <= 1.0 and prov["agree"] == (prov["p_value"] > 0.05)
    assert f"p = {prov['p_value']:.3g}" in lines[start + 5]
    assert (tmp_path / "plots" / "masking_frequencies.png").stat().st_size > 10_000
    assert main(["fit", str(data), "-o", str(tmp_path / "p2.toml"), "--bootstrap", "0", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["masking_frequencies"]["p_value"] == pytest.approx(prov["p_value"], rel=1e-12)
    assert summary["masking_frequencies"]["gain_k1_k2s"] == pytest.approx(prov["gain_k1_k2s"], rel=1e-12)
