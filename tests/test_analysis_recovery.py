"""Parameter recovery: a simulated panel through the real session runner, then ``jndlab fit``.

5 simulated observers x 4 sessions of ``protocols/csf.toml`` and ``protocols/masking.toml``
(offscreen, the real renderer and QUEST), with known true parameters; the fit must give the CSF
within 10 % at each of the 8 frequencies, the masking curve within 10 % over normalised mask
contrasts 0.6-4, beta within 20 %, and the true CSF inside its 95 % interval (parametric bootstrap)
at >= 7 of the 8 frequencies.  Twice: with the paper's parameters, and with a CSF peaking near 3 cpd,
other masking and beta = 2.5 (the protocols, and so QUEST's assumed beta of 3.6 and its priors, stay
the paper's: the lab does not know the truth).

The paper's panel runs through the real runner and ``jndlab fit``.  The other one runs through
:func:`experiments.fast_panel.fast_panel` and :func:`analysis.fit.fit_logs` (the same sessions in
memory, without drawing the stimuli: about 150 s less of the test suite's CPU time);
``tests/test_sessions_fast_panel.py`` runs the real runner and the fast panel with this very model
and finds every trial's intensity equal to 1e-9 and every answer equal.

The masking sessions are answered by the pooled observer (issue 13 point 5): its visibility of a
trial is the JND model's own pooling over every face pair the displacement changes
(:func:`experiments.observers.pooled_visibility`); the stimulus makes the target pair dominate
(every masking trial logs ``neighbour_contrast_ratio`` < 1), and the fit says the thresholds are
the target pair's.  The calibration of the intervals is measured by ``make coverage``, not here.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from analysis.fit import FitOptions, fit_logs
from analysis.log_format import METADATA_KEY
from experiments import simulate_panel
from experiments.fast_panel import fast_panel
from jnd.params import load_params, model_to_toml
from jnd.perception import CSF, Masking, PerceptualModel, Psychometric

REPO = Path(__file__).resolve().parents[1]
FREQS = np.array([1.12, 2, 2.83, 4, 5.66, 8, 11.30, 16])
MASKS = np.geomspace(0.6, 4.0, 25)

TRUTHS = {
    "paper": PerceptualModel(),
    # A smaller p moves the peak of (f/f0) exp(-f**p) up ((1/p)**(1/p) = 3.3 cpd for p = 0.53; the 1 - a
    # term pulls it back to 2.99 cpd, CSF.peak_cpd); f0 keeps the peak sensitivity near the paper's (50).
    "shifted": PerceptualModel(csf=CSF(a=-15.13, f0=0.0105, p=0.53), masking=Masking(k1=0.006, k2=88.29, s=1.0, b=3.0),
                               psychometric=Psychometric(2.5)),
}


@pytest.mark.slow
def test_fit_recovers_the_simulated_panel_through_the_real_runner(tmp_path):
    truth = TRUTHS["paper"]
    true_params = tmp_path / "truth.toml"
    true_params.write_text(model_to_toml(truth))
    results = simulate_panel([REPO / "protocols" / "csf.toml", REPO / "protocols" / "masking.toml"],
                             data_dir=tmp_path / "data", participants=5, params=true_params, seed=11, processes=2)
    assert len(results) == 5 * 4 * 2 and all(r.state == "completed" for r in results)

    out = tmp_path / "params.toml"
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "fit", tmp_path / "data", "-o", out,
                          "--json"], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    cs = tomllib.loads(out.read_text())["provenance"]["csf_sensitivity"]  # params.toml's provenance
    _check_recovery("paper", truth, load_params(out), cs, summary["psychometric"]["beta"],
                    summary["psychometric"]["beta_ci95"])

    # The masking thresholds are the target pair's: every masking trial's other pairs changed less, and the
    # sidecar says the observer pooled with the JND model.
    pair = summary["masking"]["threshold_pair"]
    assert pair["pair"] == "target pair" and pair["trials_not_dominated"] == 0 and pair["trials"] == 5 * 4 * 140
    assert pair["neighbour_contrast_ratio_max"] < 1.0
    side = json.loads(next((tmp_path / "data").glob("sub-*/ses-1/beh/*task-masking_beh.json")).read_text())
    assert "Profiler.visibility" in side[METADATA_KEY]["observer"]["rule"]


@pytest.mark.slow
def test_fit_recovers_a_panel_with_another_csf_peak_masking_and_slope():
    truth = TRUTHS["shifted"]
    assert 2.8 < truth.csf.peak_cpd() < 3.2  # the premise: a different peak
    folder = fast_panel([REPO / "protocols" / "csf.toml", REPO / "protocols" / "masking.toml"], participants=5,
                        seed=11, model=truth)
    assert len(folder.logs) == 5 * 4 * 2
    fit = fit_logs(folder, FitOptions())
    _check_recovery("shifted", truth, fit.model, fit.bootstrap.intervals["csf_sensitivity"], fit.slope_info["beta"],
                    fit.slope_info["beta_ci95"])


def _check_recovery(name, truth, fitted, cs, beta, beta_ci95):
    """The fit within the tolerances of the module docstring; ``cs`` the CSF's 95 % intervals per frequency."""
    csf_err = fitted.csf(FREQS) / truth.csf(FREQS) - 1
    masking_err = fitted.masking(MASKS) / truth.masking(MASKS) - 1
    beta_err = fitted.psychometric.beta / truth.psychometric.beta - 1
    print(f"{name}: CSF rel. error per frequency {np.round(csf_err, 3).tolist()}, masking max "
          f"{np.abs(masking_err).max():.3f}, beta {fitted.psychometric.beta:.3f} (true {truth.psychometric.beta})")
    assert np.all(np.abs(csf_err) < 0.10)
    assert np.all(np.abs(masking_err) < 0.10)
    assert abs(beta_err) < 0.20

    # The true CSF inside its 95 % interval at the measured frequencies.
    f = np.array(cs["frequency_cpd"])
    np.testing.assert_allclose(f, FREQS, rtol=1e-9)
    inside = (truth.csf(f) >= np.array(cs["lower"])) & (truth.csf(f) <= np.array(cs["upper"]))
    print(f"{name}: true CSF inside the 95 % interval at {int(inside.sum())} of 8 frequencies; "
          f"beta {beta:.3f} {list(beta_ci95)}")
    assert inside.sum() >= 7
    assert beta_ci95[0] < beta < beta_ci95[1]
