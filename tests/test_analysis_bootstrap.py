"""analysis.bootstrap and analysis.batch_fit: the replicates are analysed exactly as the data are."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis import bootstrap as boot
from analysis.batch_fit import fit_csf_replicates, fit_masking_replicates
from analysis.csf_fit import csf_points, fit_csf, pooled_points
from analysis.fit import FitOptions, fit_folder
from analysis.logs import read_folder
from analysis.masking_fit import fit_masking, masking_points, normalise_with, pooled_masking_points
from analysis.simulate import SimulatedRuns
from analysis.thresholds import all_thresholds
from jnd.perception import CSF, Masking, PerceptualModel

from sim_logs import write_panel

FREQS = np.array([1.12, 2, 2.83, 4, 5.66, 8, 11.3, 16])


@pytest.fixture(scope="module")
def small_panel(tmp_path_factory):
    root = tmp_path_factory.mktemp("panel")
    write_panel(root, PerceptualModel(), np.random.default_rng(4), participants=3, sessions=2,
                mask_factors=tuple(np.geomspace(0.6, 4, 7)))
    return root


def test_batch_fits_equal_the_scalar_fits():
    rng = np.random.default_rng(0)
    truth = CSF()
    y = np.log10(truth(FREQS))[None, :] + rng.normal(0, 0.04, (12, FREQS.size))
    se = rng.uniform(0.02, 0.08, (12, FREQS.size))
    se[3, 2] = np.nan  # floored like the scalar fit does
    params, ok = fit_csf_replicates(FREQS, y, se, start=truth)
    assert ok.all()
    w = 1 / np.maximum(np.where(np.isfinite(se), se, 0.01), 0.01)

    def cost(model, k):
        return np.sum((w[k] * (np.log10(model(FREQS)) - y[k])) ** 2)

    for k in range(12):
        ref = fit_csf(FREQS, y[k], se[k], start=truth, multistart=False).csf
        got = CSF(a=params[k, 0], f0=params[k, 1], p=params[k, 2])
        # The same optimum: curves within 1e-5 (scipy stops at ftol 1e-8), and never a worse one.
        np.testing.assert_allclose(got(FREQS), ref(FREQS), rtol=1e-5)
        assert cost(got, k) <= cost(ref, k) * (1 + 1e-9)
    c = np.geomspace(0.6, 4.0, 7)[None, :] * rng.uniform(0.9, 1.1, (12, 1))
    m = Masking()
    yt = np.log10(m(c)) + rng.normal(0, 0.03, c.shape)
    se_m = rng.uniform(0.02, 0.06, c.shape)
    q, ok = fit_masking_replicates(c, yt, se_m, start=m)
    assert ok.all()
    for k in range(12):
        ref = fit_masking(c[k], yt[k], se_m[k], start=m, multistart=False)
        got = Masking(k1=q[k, 0] / 88.29 ** q[k, 1], k2=88.29, s=q[k, 1], b=q[k, 2])  # k1 = gain / k2**s
        np.testing.assert_allclose(got(np.geomspace(0.6, 4, 15)), ref.masking(np.geomspace(0.6, 4, 15)), rtol=1e-5)
        assert np.sum((np.log10(got(c[k])) - yt[k]) ** 2 / se_m[k] ** 2) <= np.sum(
            (np.log10(ref.masking(c[k])) - yt[k]) ** 2 / se_m[k] ** 2) * (1 + 1e-9)


def test_pooled_points_of_the_replicates_are_the_data_pipelines(small_panel):
    """The two-level means and SEs of a replicate (numpy) equal analysis.csf_fit / masking_fit's (pandas)."""
    folder = read_folder(small_panel)
    table = all_thresholds(folder.logs)
    design = boot.design_of(folder, table)
    measured = table[~table["dummy"].astype(bool)]
    assert design.size == len(measured) == 3 * 2 * (8 + 7)
    key = {(r.participant, r.session, r.task, r.condition): (r.log10_threshold, r.log10_threshold_sd)
           for r in measured.itertuples()}
    est = np.array([[key[(p, s, t, c)][0] for p, s, t, c in zip(design.participant, design.session, design.task,
                                                                   design.condition)]])
    sd = np.array([[key[(p, s, t, c)][1] for p, s, t, c in zip(design.participant, design.session, design.task,
                                                                  design.condition)]])
    cp = boot._Pooling.of(design, "csf")
    y, se = cp.pool(-est[:, cp.members], sd[:, cp.members])
    ref = pooled_points(csf_points(table)).sort_values("condition")
    np.testing.assert_allclose(y[0], ref["log10_sensitivity"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(se[0], ref["se"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(cp.mean_of(design.frequency_cpd[cp.members]), ref["frequency_cpd"], rtol=1e-12)
    csf = CSF(a=-12.0, f0=0.01, p=0.66)
    mp = boot._Pooling.of(design, "masking")
    m = mp.members
    sens = csf(design.frequency_cpd[m])
    lmn, _ = mp.pool(np.log10(design.mask_contrast[m] * sens)[None, :], sd[:, m])
    ltn, se_m = mp.pool(est[:, m] + np.log10(sens), sd[:, m])
    ref_m = pooled_masking_points(masking_points(table, normalise_with(csf))).sort_values("condition")
    np.testing.assert_allclose(10 ** lmn[0], ref_m["mask_norm"], rtol=1e-12)
    np.testing.assert_allclose(ltn[0], ref_m["log10_threshold_norm"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(se_m[0], ref_m["se"], rtol=0, atol=1e-12)


def test_the_design_is_the_logged_one(small_panel):
    folder = read_folder(small_panel)
    design = boot.design_of(folder)
    log = folder.logs[0]
    q = log.sidecar["quest"]
    cond = [c for c in log.sidecar["conditions"] if not c["dummy"]][0]
    k = int(np.flatnonzero((design.participant == log.participant) & (design.session == log.session)
                           & (design.task == log.task) & (design.condition == cond["id"]))[0])
    p = design.params[k]
    assert (p.t_guess, p.t_guess_sd, p.p_threshold, p.beta, p.delta, p.gamma) == (
        cond["t_guess"], q["t_guess_sd"], q["p_threshold"], q["beta"], q["delta"], q["gamma"])
    assert design.n_trials[k] == 20 and design.methods[k] == "quantile"
    # one slope group per participant x task x condition: 3 x 15 of them, each with 2 sessions
    assert np.bincount(design.group).tolist() == [2] * 45


def test_basic_interval_and_its_monte_carlo_error():
    # D = log(q*/q_sim) uniform on [-0.2, 0.2] (1001 values): the 2.5 / 97.5 % points are -0.19, +0.19, so
    # the interval is q_hat * exp(-0.19) .. q_hat * exp(0.19) (hand value); a bias of +0.1 shifts it down.
    d = np.linspace(-0.2, 0.2, 1001)
    iv = boot.basic_interval(10.0, 5.0, 5.0 * np.exp(d))
    assert iv["lower"] == pytest.approx(10 * math.exp(-0.19), rel=1e-12)
    assert iv["upper"] == pytest.approx(10 * math.exp(0.19), rel=1e-12)
    assert iv["bias_log"] == pytest.approx(0.0, abs=1e-12) and iv["n"] == 1001
    # order statistics B p +- sqrt(B p (1 - p)) = 975.975 +- 4.94: indices 971 and 981, 10 steps of 0.0004 apart
    assert iv["lower_mc_se"] == pytest.approx(iv["lower"] * 0.5 * 10 * 0.0004, rel=1e-9)
    shifted = boot.basic_interval(10.0, 5.0, 5.0 * np.exp(d + 0.1))
    assert shifted["upper"] == pytest.approx(10 * math.exp(0.19 - 0.1), rel=1e-12)
    assert shifted["bias_log"] == pytest.approx(0.1)
    vec = boot.basic_interval([10.0, 20.0], [5.0, 5.0], np.stack([5 * np.exp(d), 5 * np.exp(d)], axis=1))
    assert vec["upper"][1] == pytest.approx(20 * math.exp(0.19))
    failed = boot.basic_interval(10.0, 5.0, np.full(5, np.nan))
    assert math.isnan(failed["lower"]) and failed["n"] == 0


def test_fit_folder_reports_intervals_with_their_monte_carlo_error(small_panel):
    res = fit_folder(small_panel, FitOptions(n_boot=60, seed=3))
    iv = res.bootstrap.intervals
    for name in ("csf_peak_sensitivity", "masking_gain", "beta"):
        assert iv[name]["lower"] < iv[name]["upper"] and iv[name]["lower_mc_se"] > 0
    cs = iv["csf_sensitivity"]
    assert len(cs["frequency_cpd"]) == 8 and np.all(np.array(cs["lower"]) < np.array(cs["upper"]))
    np.testing.assert_allclose(cs["frequency_cpd"], FREQS, rtol=1e-9)
    s = res.summary()
    assert s["psychometric"]["beta"] == pytest.approx(res.model.psychometric.beta)
    assert s["psychometric"]["beta_ml"] > s["psychometric"]["beta"]  # QUEST placement: ML slopes are too steep
    assert s["ci95"]["beta"] == [iv["beta"]["lower"], iv["beta"]["upper"]]
    assert res.band("csf")[0].shape == (41,) and res.band("masking") is not None
    assert s["bootstrap"]["replicates"] == 60
    assert s["bootstrap"]["pilot_replicates"] == max(10, round(boot.PILOT_FRACTION * 60))  # analysis.bootstrap.run


def test_a_slope_the_replicates_cannot_fit_is_left_uncorrected_with_a_warning(tmp_path):
    """One pilot session, 6 trials per condition: almost every replicate's slope fit ends on its bound.

    (Found by a review: ``jndlab fit`` then stopped with ``psychometric.beta=nan``, writing nothing.)
    """
    from sim_logs import write_session

    write_session(tmp_path, "p01", 1, "csf", PerceptualModel(), np.random.default_rng(0), trials=6)
    res = fit_folder(tmp_path, FitOptions(n_boot=10, seed=0))
    finite = res.bootstrap.info["beta_replicates_finite"]
    assert finite < 10 and res.bootstrap.beta is None  # too few replicates for a bias estimate
    # The ML slope and its profile interval, not NaN.
    assert res.model.psychometric.beta == res.slope.beta and math.isfinite(res.slope.beta)
    assert res.slope_info["beta_ci95"] == res.slope.beta_ci
    assert f"slope bias not corrected: only {finite} of 10 simulated experiments" in " ".join(res.warnings)


def test_replicates_are_analysed_like_the_data(small_panel):
    """Feed the data's own thresholds and trials in as one 'replicate': its fits are the data's fits."""
    folder = read_folder(small_panel)
    table = all_thresholds(folder.logs)
    design = boot.design_of(folder, table)
    res = fit_folder(small_panel, FitOptions(n_boot=0))
    measured = table[~table["dummy"].astype(bool)].set_index(["participant", "session", "task", "condition"])
    idx = list(zip(design.participant, design.session, design.task, design.condition))
    est = measured.loc[idx, "log10_threshold"].to_numpy()[None, :]
    sd = measured.loc[idx, "log10_threshold_sd"].to_numpy()[None, :]
    xs, rs = [], []
    for (p, s, t, c) in idx:
        log = next(g for g in folder.logs if (g.participant, g.session, g.task) == (p, s, t))
        trials = log.trials[log.trials["condition"] == c]
        xs.append(trials["intensity_used"].to_numpy(float))
        rs.append(trials["response"].to_numpy(int))
    runs = SimulatedRuns(np.concatenate(xs)[None, :], np.concatenate(rs)[None, :],
                         np.repeat(np.arange(design.size), [len(x) for x in xs]), est, sd)
    reps = boot.analyse(design, runs, start=res.model, gamma=res.slope.gamma, lapse=res.slope.lapse,
                        beta0=3.6, t0_groups=None, with_masking=True)  # the slope from 3.6, thresholds from the trials
    np.testing.assert_allclose(reps.csf[0], res.model.csf(reps.frequency_cpd), rtol=1e-6)
    assert reps.gain[0] == pytest.approx(res.masking.gain, rel=1e-5)
    assert reps.beta[0] == pytest.approx(res.slope.beta, rel=1e-4)


def test_the_batch_slope_fit_reaches_fit_slopes_optimum():
    from analysis.simulate import simulate_staircases
    from analysis.slope_fit import fit_slope, fit_slope_replicates
    from quest import QuestParams

    rng = np.random.default_rng(2)
    base = dict(p_threshold=0.637, beta=3.6, delta=0.01, gamma=0.03, grain=0.01, range=5.0, max_intensity=0.0)
    truth = rng.normal(-1.6, 0.3, 30)
    params = [QuestParams(float(t + rng.normal(0, 0.2)), 0.5, **base) for t in np.repeat(truth, 2)]
    runs = simulate_staircases(params, [20] * 60, ["quantile"] * 60, np.repeat(truth, 2), beta=3.0, gamma=0.03,
                               lapse=0.0097, rng=rng, n_rep=4)
    groups = (np.arange(60) // 2)[runs.staircase]  # two sessions per threshold
    beta, _, _ = fit_slope_replicates(runs.x, runs.r, groups, gamma=0.03, lapse=0.0097, beta0=3.0, t0=truth)
    for k in range(4):
        ref = fit_slope(runs.x[k], runs.r[k], groups, gamma=0.03, lapse=0.0097)
        assert beta[k] == pytest.approx(ref.beta, rel=2e-5)  # fit_slope's own tolerance: xatol 1e-5 in log beta
