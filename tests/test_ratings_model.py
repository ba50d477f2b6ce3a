"""The mixed model of the rating study (analysis/ratings/model.py): crossed random intercepts, contrasts, Holm."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from analysis.ratings.model import fit_mixed_model, holm, model_report
from analysis.ratings.power import StudyDesign, closed_form_contrast, method_shift, simulate_ratings, simulated_table
from experiments.observers import SimulatedRater

METHODS = ("jnd", "roughness", "uniform")


def gaussian_study(*, n_p=8, n_r=6, sd_p=0.7, sd_r=0.5, sd_e=0.4, seed=0):
    """A complete balanced crossed design with continuous scores: every participant rates every mesh x
    method x level x direction under two lights; cell means ``mu`` below, light effect +-0.1."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(0, sd_p, n_p), rng.normal(0, sd_r, n_r)
    mu = {m: 1.0 + k * 0.3 for k, m in enumerate(METHODS)}
    rows = []
    for p, r, m, lv, d, li in itertools.product(range(n_p), range(n_r), METHODS, (1.0, 2.0), ("normal", "random"),
                                                ("front", "top-left")):
        y = mu[m] + 1.5 * (lv - 1) + (0.1 if li == "front" else -0.1) + a[p] + b[r] + rng.normal(0, sd_e)
        rows.append({"participant": f"p{p}", "reference": f"r{r}", "noise_method": m, "noise_level": lv,
                     "direction": d, "light": li, "score": y})
    return pd.DataFrame(rows)


def anova_estimators(t: pd.DataFrame):
    """Variance components by the ANOVA (expected mean squares) method, written out independently.

    Balanced crossed design, N ratings, P participants, R meshes: E[MS_P] = s_e^2 + (N/P) s_p^2,
    E[MS_R] = s_e^2 + (N/R) s_r^2, E[MS_E] = s_e^2 with MS_E the residual mean square of the regression
    on cell, light, participant and mesh indicators (Searle, Casella & McCulloch 1992, ch. 4; REML
    equals these estimators on balanced data when they are positive, ibid. ch. 6).
    """
    y = t["score"].to_numpy()
    n = len(y)
    cells = t["noise_method"] + t["noise_level"].astype(str) + t["direction"]
    x = pd.concat([pd.get_dummies(cells), pd.get_dummies(t["light"]).iloc[:, 1:],
                   pd.get_dummies(t["participant"]).iloc[:, 1:], pd.get_dummies(t["reference"]).iloc[:, 1:]],
                  axis=1).to_numpy(float)
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    mse = ((y - x @ beta) ** 2).sum() / (n - np.linalg.matrix_rank(x))
    out = {"residual": mse}
    for name in ("participant", "reference"):
        means = t.groupby(name)["score"].mean()
        k = len(means)
        ms = (n / k) * ((means - y.mean()) ** 2).sum() / (k - 1)
        out[name] = (ms - mse) / (n / k)
    return out


def test_crossed_variance_components_equal_the_anova_estimators():
    t = gaussian_study()
    res = fit_mixed_model(t)
    ref = anova_estimators(t)
    for name in ("participant", "reference", "residual"):
        assert res.variances[name] == pytest.approx(ref[name], rel=2e-3), name
    # fixed effects: on balanced data GLS = OLS, so each method's marginal mean is its raw mean
    raw = t.groupby("noise_method")["score"].mean()
    mm = res.marginal_means.set_index("method")["mean"]
    for m in METHODS:
        assert mm[m] == pytest.approx(raw[m], abs=1e-6)
    # the contrast's standard error is sqrt(MS_E (1/n_a + 1/n_b)); n = 8*6*2*2*2 = 384 per method
    c = next(c for c in res.contrasts if c.name == "jnd - uniform")
    assert c.estimate == pytest.approx(raw["jnd"] - raw["uniform"], abs=1e-6)
    assert c.se == pytest.approx(np.sqrt(ref["residual"] * 2 / 384), rel=2e-3)
    # Westfall, Kenny & Judd's d: the contrast over the root of the summed variance components
    assert c.d == pytest.approx(c.estimate / np.sqrt(sum(res.variances.values())), rel=1e-9)
    # the method Wald test, written for a balanced one-way layout of marginal means:
    # chi2 = sum_m n_m (mean_m - grand)^2 / MS_E on 2 df
    grand = t["score"].mean()
    chi2 = sum(384 * (raw[m] - grand) ** 2 for m in METHODS) / ref["residual"]
    method_test = next(w for w in res.tests if w.term == "method")
    assert method_test.df == 2 and method_test.chi2 == pytest.approx(chi2, rel=5e-3)
    # and the variances recover the truth (0.49, 0.25, 0.16) within sampling error (8 and 6 levels)
    assert res.variances["residual"] == pytest.approx(0.16, rel=0.1)


def test_marginal_mean_uncertainty_is_that_of_crossed_effects():
    """A method's marginal mean is the mean of its N_m = 384 ratings: mu_m + mean(a) + mean(b) + mean(e), so
    its variance is s_p^2 / P + s_r^2 / R + s_e^2 / N_m with P = 8 participants and R = 6 meshes shared by all
    (crossed).  Nesting the meshes in the participants (what groups=participant would give) would count
    P * R = 48 independent mesh effects instead: s_r^2 / 48."""
    t = gaussian_study(seed=1)
    res = fit_mixed_model(t)
    v = res.variances
    crossed = np.sqrt(v["participant"] / 8 + v["reference"] / 6 + v["residual"] / 384)
    nested = np.sqrt(v["participant"] / 8 + v["reference"] / 48 + v["residual"] / 384)
    se = res.marginal_means.set_index("method")["se"]
    for m in METHODS:
        assert se[m] == pytest.approx(crossed, rel=1e-3)
    assert abs(crossed - nested) > 0.05 * crossed


def test_fixed_effect_covariance_at_a_variance_on_its_boundary():
    """Each participant's scores centred (as --zscore does): the participant variance is 0 by construction.  The
    fixed-effect covariance is then (X' V^-1 X)^-1 at the estimates, not MixedLM's joint inverse Hessian, which is
    singular there (a review measured SEs of 1.3e6, and unequal pairwise SEs on a balanced design).  Balanced:
    each pairwise contrast's SE is sqrt(MS_E * 2 / 384), all three equal (as in the test above)."""
    t = gaussian_study(seed=3)
    t["score"] = t["score"] - t.groupby("participant")["score"].transform("mean")
    res = fit_mixed_model(t)
    assert res.variances["participant"] < 1e-6 * res.variances["residual"]  # on the boundary, as intended
    ses = [c.se for c in res.contrasts]
    assert len(ses) == 3 and max(ses) == pytest.approx(min(ses), rel=1e-9)
    assert ses[0] == pytest.approx(np.sqrt(res.variances["residual"] * 2 / 384), rel=1e-9)
    # the marginal means' SEs: that of crossed mesh effects and residuals only (participant variance 0)
    v = res.variances
    se = res.marginal_means.set_index("method")["se"]
    for m in METHODS:
        assert se[m] == pytest.approx(np.sqrt(v["participant"] / 8 + v["reference"] / 6 + v["residual"] / 384),
                                      rel=1e-3)


def rounded_study(seed: int, *, sd_p: float = 0.0) -> pd.DataFrame:
    """Whole ratings 0-5 (rounded and clipped): 10 participants (offsets SD ``sd_p``), 5 meshes (SD 0.3), 3 methods,
    2 levels, 2 directions, 2 lights, noise SD 0.6: the generator of a review that found MixedLM's lbfgs stopping
    short (seed 104), its random draws in the same order."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(0, sd_p, 10), rng.normal(0, 0.3, 5)
    rng.normal(0, 0.0, (10, 3)), rng.normal(0, 0.0, (5, 3))  # (the review's method x participant / mesh draws, 0)
    shift = {"jnd": 0.0, "roughness": -0.2, "uniform": 0.6}
    rows = []
    for p, li in itertools.product(range(10), ("front", "top-left")):
        for r, m, lv, d in itertools.product(range(5), METHODS, (1.0, 2.0), ("normal", "random")):
            latent = (5 * (lv / 1.5) ** 2 / (1 + (lv / 1.5) ** 2) + shift[m] + a[p] + b[r]
                      + (0.1 if li == "front" else -0.1) + rng.normal(0, 0.6))
            rows.append({"participant": f"p{p}", "reference": f"m{r}", "noise_method": m, "noise_level": lv,
                         "direction": d, "light": li, "score": float(np.clip(np.round(latent), 0, 5))})
    return pd.DataFrame(rows)


def test_the_reml_fit_is_the_best_any_optimiser_finds():
    """On the review's case lbfgs alone stops at participant 0.00105, mesh 0.150, REML log-likelihood 1.7 below
    the optimum (participant 0, mesh 0.040, which bfgs, Powell and Nelder-Mead all find); the fit keeps the best."""
    from analysis.ratings.model import _best_reml, _design, _fit_reml, _vc_spec

    t = rounded_study(104)
    x, *_ = _design(t)
    vc, names = _vc_spec(t, random_method_effects=False)
    y = t["score"].to_numpy(float)
    best, vcomp = _best_reml(y, x, vc, names, [])
    lbfgs = _fit_reml(y, x, vc, [], methods=("lbfgs",))
    assert lbfgs.llf < best.llf - 1.0  # the data show the problem
    for methods in (("bfgs",), ("powell",), ("nm",)):
        assert _fit_reml(y, x, vc, [], methods=methods).llf <= best.llf + 1e-6, methods
    assert vcomp["participant"] < 1e-4 and vcomp["reference"] == pytest.approx(0.040, abs=0.001)
    res = fit_mixed_model(t)
    assert res.variances["reference"] == pytest.approx(vcomp["reference"], rel=1e-12)


def test_fixed_effect_covariance_is_mixedlms_away_from_the_boundary():
    from statsmodels.regression.mixed_linear_model import MixedLM

    from analysis.ratings.model import _design, _fixed_covariance, _vc_spec

    t = gaussian_study(seed=2)
    x, *_ = _design(t)
    vc, names = _vc_spec(t, random_method_effects=False)
    res = MixedLM(t["score"].to_numpy(float), x, groups=np.zeros(len(t)), exog_re=np.zeros((len(t), 0)),
                  exog_vc=vc).fit(reml=True)
    ours = _fixed_covariance(x, [m[0] for m in vc.mats], list(res.vcomp), float(res.scale))
    theirs = np.asarray(res.cov_params())[: x.shape[1], : x.shape[1]]
    np.testing.assert_allclose(ours, theirs, rtol=1e-4, atol=1e-10)


def simulated(n_participants, effect, seed, n_references=5):
    rater = SimulatedRater()
    rows, y = simulate_ratings(StudyDesign.paper(n_references=n_references), n_participants, n_studies=1,
                               expected_rating=rater.expected_rating, noise_sd=0.5, shift=method_shift(effect),
                               participant_sd=0.5, reference_sd=0.3, rng=np.random.default_rng(seed))
    return rows, simulated_table(rows, y[0])


def test_planted_difference_is_found_with_the_right_signs():
    rows, t = simulated(6, effect=0.6, seed=11)
    res = fit_mixed_model(t)
    by = {c.name: c for c in res.contrasts}
    # planted: uniform 0.6 and roughness 0.3 rating points above JND noise
    assert res.main.name == "jnd - uniform" and res.main.p < 0.01 and res.main.estimate < 0
    assert by["jnd - roughness"].estimate < 0 and by["roughness - uniform"].estimate < 0
    assert by["jnd - uniform"].p_holm < 0.01
    assert res.main.ci_high < 0
    est, se = closed_form_contrast(rows, t["rating"].to_numpy()[None, :])
    assert res.main.estimate == pytest.approx(est[0], abs=1e-6) and res.main.se == pytest.approx(se[0], rel=1e-3)
    text = "\n".join(model_report(res))
    assert "JND noise rated less visible than uniform noise" in text and "p_holm" in text


@pytest.mark.slow  # four variance components: MixedLM takes several seconds
def test_random_method_effects_widen_the_interval_when_meshes_disagree():
    rows, t = simulated(4, effect=0.0, seed=4, n_references=4)
    # each mesh gets its own JND-vs-uniform difference (+-0.8 points), averaging to zero over meshes
    per_mesh = dict(zip(sorted(t["reference"].unique()), (0.8, -0.8, 0.8, -0.8)))
    shift = t["reference"].map(per_mesh) * (t["noise_method"] == "uniform")
    t = t.assign(score=t["score"] + shift)
    plain = fit_mixed_model(t).main
    wide = fit_mixed_model(t, random_method_effects=True)
    assert "reference:method" in wide.variances and "participant:method" in wide.variances
    assert wide.main.se > 3 * plain.se


def test_holm_by_hand_and_against_statsmodels():
    from statsmodels.stats.multitest import multipletests

    # sorted 0.01, 0.03, 0.04 -> 3*0.01 = 0.03, 2*0.03 = 0.06, max(0.06, 1*0.04) = 0.06
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    p = np.random.default_rng(0).random(7) ** 3
    assert holm(p) == pytest.approx(multipletests(p, method="holm")[1])


def test_one_method_is_refused():
    t = gaussian_study(n_p=3, n_r=2)
    with pytest.raises(ValueError, match="at least 2 noise methods"):
        fit_mixed_model(t[t["noise_method"] == "jnd"])
