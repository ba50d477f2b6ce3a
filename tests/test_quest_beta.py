"""quest.beta_analysis (Psychtoolbox's QuestBetaAnalysis)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quest import BETA_GRID, Quest, QuestRangeWarning, SimulatedYesNoObserver, beta_analysis, psychometric_table
from quest.grid import matlab_round

GAMMA, LAPSE = 0.02, 0.01
PARAMS = dict(p_threshold=0.63, beta=3.5, delta=LAPSE / (1 - GAMMA), gamma=GAMMA)


def test_beta_grid_is_psychtoolbox():
    # QuestBetaAnalysis1: for i=1:16, q2(i).beta=2^(i/4): 2**0.25 = 1.189 ... 2**4 = 16.
    assert len(BETA_GRID) == 16
    assert BETA_GRID[0] == pytest.approx(2**0.25) and BETA_GRID[-1] == 16.0
    assert BETA_GRID[3] == 2.0 and BETA_GRID[7] == 4.0


def test_no_trials_gives_uniform_weights():
    # Without trials every beta's pdf is the same prior, so its mean threshold is t_guess, the pdf
    # at that mean is the same for all 16 betas, and the weights are uniform (1/16 each):
    #   beta = 1 / mean(1/b) = 16 / sum(2**(-i/4)), beta_mean = mean(b),
    #   beta_sd = population SD of the grid, threshold = t_guess, threshold_sd = SD of the prior
    #   sampled with grain 0.02 over +-2.5 (0.5: truncation at 5 SD is negligible).
    b = np.array([2 ** (i / 4) for i in range(1, 17)])
    res = beta_analysis(Quest(-1.0, 0.5, **PARAMS))
    np.testing.assert_allclose(res.weights, np.full(16, 1 / 16), rtol=1e-12)
    assert res.beta == pytest.approx(16 / np.sum(1 / b), rel=1e-12)  # the harmonic mean of the grid
    # sum(2**(-i/4)) = r (1 - r**16) / (1 - r), r = 2**-0.25: 4.9549; 16 / 4.9549 = 3.2291
    assert res.beta == pytest.approx(3.2291, abs=1e-4)
    assert res.beta_mean == pytest.approx(b.mean(), rel=1e-12)
    assert res.beta_sd == pytest.approx(b.std(), rel=1e-10)
    assert res.inverse_beta_sd == pytest.approx((1 / b).std(), rel=1e-10)
    assert res.threshold == pytest.approx(-1.0, abs=1e-12)
    assert res.threshold_sd == pytest.approx(0.5, rel=1e-4)
    assert res.omitted_betas == ()


def transcribed_beta_analysis(q: Quest) -> dict:
    """QuestBetaAnalysis written out literally: unnormalised pdfs, dim 250, grain 0.02."""
    p = q.params
    grain, dim = 0.02, 250
    i = np.arange(-dim // 2, dim // 2 + 1)
    x = i * grain
    t2, p2, sds = [], [], []
    for b in BETA_GRID:
        table = psychometric_table(p_threshold=p.p_threshold, beta=b, delta=p.delta, gamma=p.gamma, grain=grain, dim=dim)
        s2 = np.vstack([table.p_no, table.p_yes])[:, ::-1]  # fliplr([1-p2; p2])
        pdf = np.exp(-0.5 * (x / p.t_guess_sd) ** 2)
        pdf = pdf / pdf.sum()
        for intensity, response in q.trials:
            ii = len(pdf) + i - matlab_round((intensity - p.t_guess) / grain)  # 1-based columns
            pdf = pdf * s2[response, ii - 1]
        t = p.t_guess + np.sum(pdf * x) / np.sum(pdf)  # QuestMean
        k = min(len(pdf), max(1, matlab_round((t - p.t_guess) / grain) + 1 + dim // 2))  # QuestPdf
        t2.append(t)
        p2.append(pdf[k - 1])
        sds.append(math.sqrt(np.sum(pdf * x**2) / pdf.sum() - (np.sum(pdf * x) / pdf.sum()) ** 2))
    p2, betas = np.array(p2), np.array(BETA_GRID)
    best = int(np.argmax(p2))
    total = p2.sum()
    return {
        "beta": 1 / (np.sum(p2 / betas) / total),
        "beta_sd": math.sqrt(np.sum(p2 * betas**2) / total - (np.sum(p2 * betas) / total) ** 2),
        "threshold": t2[best],
        "threshold_sd": sds[best],
    }


def test_matches_a_literal_transcription(rng):
    # 60 trials: the unnormalised pdf stays far from underflow, so Psychtoolbox's procedure can be
    # run as written; ours rescales all betas by a common factor per trial: same numbers.
    q = Quest(-1.5, 0.75, **PARAMS)
    obs = SimulatedYesNoObserver(10**-1.7, beta=3.6, gamma=GAMMA, lapse=LAPSE)
    for _ in range(60):
        x = q.next_intensity()
        q.update(x, obs.respond(10**x, rng))
    ref = transcribed_beta_analysis(q)
    res = beta_analysis(q)
    assert res.beta == pytest.approx(ref["beta"], rel=1e-10)
    assert res.beta_sd == pytest.approx(ref["beta_sd"], rel=1e-8)
    assert res.threshold == pytest.approx(ref["threshold"], rel=1e-10)
    assert res.threshold_sd == pytest.approx(ref["threshold_sd"], rel=1e-8)


@pytest.mark.parametrize("true_beta", [2.0, 8.0])
def test_recovers_beta_from_constant_stimuli(rng, true_beta):
    # Trials placed for slope (method of constant stimuli, 7 levels spanning the function), not by
    # QUEST: beta is then identifiable.  2,100 trials; the weights must favour the true beta.
    log_t = -1.7
    obs = SimulatedYesNoObserver(10**log_t, beta=true_beta, gamma=GAMMA, lapse=LAPSE)
    q = Quest(-1.6, 0.5, p_threshold=0.5 * (GAMMA + 1 - LAPSE), beta=3.5, delta=LAPSE / (1 - GAMMA), gamma=GAMMA)
    spread = 0.6 / true_beta
    levels = log_t + np.linspace(-spread, spread, 7)
    for _ in range(300):
        for x in levels:
            q.update(float(x), obs.respond(10**x, rng))
    res = beta_analysis(q)
    # 2,100 trials: Psychtoolbox's unnormalised pdfs would all have underflowed to 0 (each answer
    # multiplies them by ~0.5); ours keep every beta whose likelihood is within ~1e-308 of the best.
    assert len(res.betas) >= 8 and sum(res.weights) == pytest.approx(1.0)
    assert all(abs(math.log2(b / true_beta)) > 1 for b in res.omitted_betas)
    assert res.beta == pytest.approx(true_beta, rel=0.2)
    assert BETA_GRID[int(np.argmax(res.weights))] == pytest.approx(true_beta, rel=0.2)


def test_off_beta_grid_trial_warns():
    q = Quest(0.0, 1.0, **PARAMS, range=10.0)
    q.update(4.0, 1)  # on the run's grid (+-5), off the beta analysis's (+-2.5)
    with pytest.warns(QuestRangeWarning, match=r"off the beta-analysis grid"):
        beta_analysis(q)


def test_all_betas_impossible_is_an_error():
    # delta = gamma = 0: "no" has probability (1 - p) = 0 in doubles once p rounds to 1, i.e. once
    # u = 10**(beta*(x + x_threshold)) > 36.7 (e**-36.7 < eps/2).  Prior sd 0.01: candidates within
    # +-0.386 (beyond, the Gaussian underflows).  "No" at intensity 2: x >= 1.614 for every
    # candidate; with p_threshold 0.5, x_threshold = log10(ln 2)/beta = -0.159/beta.
    #   run's beta 1:      beta*(x + x_threshold) >= 1.614 - 0.159 = 1.455 < log10(36.7) = 1.565: possible;
    #   grid's beta >= 1.19: 1.19*1.614 - 0.159 = 1.762 > 1.565: impossible for all 16 betas.
    q = Quest(0.0, 0.01, p_threshold=0.5, beta=1.0, delta=0.0, gamma=0.0)
    q.update(2.0, 0)
    with pytest.raises(ValueError, match=r"probability 0 under every beta"):
        beta_analysis(q)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"grain": 0.0}, r"grain=0.0: must be > 0"),
        ({"grain": "a"}, r"grain='a': must be a real number"),
        ({"range": -1.0}, r"range=-1.0: must be > 0"),
        ({"range": math.nan}, r"range=nan: must be finite"),
    ],
)
def test_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        beta_analysis(Quest(0.0, 1.0, **PARAMS), **kwargs)


def test_rejects_non_quest():
    with pytest.raises(TypeError, match=r"quest=3: must be a quest.Quest"):
        beta_analysis(3)
