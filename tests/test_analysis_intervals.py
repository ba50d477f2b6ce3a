"""analysis.fit_se (delta-method SEs) and analysis.intervals (the studentized bootstrap interval)."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import approx_fprime, least_squares

from analysis import fit_se
from analysis.csf_fit import fit_csf, weights
from analysis.intervals import basic_interval, studentized_interval
from analysis.masking_fit import fit_masking
from jnd.perception import CSF, Masking

FREQS = np.array([1.12, 2, 2.83, 4, 5.66, 8, 11.3, 16])
MASKS = np.geomspace(0.6, 4.0, 7)


def _csf_of(theta):
    big_a, f0, p = np.exp(theta)
    return CSF(a=1.0 - big_a, f0=f0, p=p)


def _masking_of(theta):
    g, s, b = np.exp(theta)
    return Masking(k1=g / 88.29**s, k2=88.29, s=s, b=b)


def test_gradients_equal_finite_differences():
    # Reference: central differences of the model functions themselves (jnd.perception), step 1e-3 in theta
    # (the peak is found numerically by CSF.peak_cpd, to 1e-10 in ln f, so a smaller step drowns in its tolerance).
    th = fit_se.csf_theta([[CSF().a, CSF().f0, CSF().p]])[0] + np.array([0.2, -0.1, 0.05])
    csf = _csf_of(th)
    eye = np.eye(3) * 1e-3
    num = np.array([(np.log(_csf_of(th + e)(4.0)) - np.log(_csf_of(th - e)(4.0))) / 2e-3 for e in eye])
    np.testing.assert_allclose(fit_se.csf_log_grad(th[None], np.array([4.0]))[0, 0], num, rtol=1e-5)
    peak = csf.peak_cpd()
    num = np.array([(math.log(_csf_of(th + e).peak_cpd()) - math.log(_csf_of(th - e).peak_cpd())) / 2e-3 for e in eye])
    np.testing.assert_allclose(fit_se.csf_peak_log_grad(th[None], np.array([peak]))[0], num, rtol=1e-4, atol=1e-6)
    tm = fit_se.masking_theta([[0.5, 0.9, 3.0]])[0]
    num = np.array([(np.log(_masking_of(tm + e)(2.0)) - np.log(_masking_of(tm - e)(2.0))) / 2e-3 for e in eye])
    np.testing.assert_allclose(fit_se.masking_log_grad(tm[None], np.array([2.0]))[0, 0], num, rtol=1e-5)


def test_covariance_is_the_gauss_newton_one_of_the_fit():
    # Reference: sigma^2 (J^T J)^-1 from scipy's own finite-difference Jacobian of the fit's residuals at its optimum.
    rng = np.random.default_rng(3)
    y = np.log10(CSF()(FREQS)) + rng.normal(0, 0.05, FREQS.size)
    se = rng.uniform(0.03, 0.08, FREQS.size)
    fit = fit_csf(FREQS, y, se)
    th = fit_se.csf_theta([[fit.csf.a, fit.csf.f0, fit.csf.p]])[0]
    w = weights(se, FREQS.size)

    def resid(t):
        return w * (np.log10(_csf_of(t)(FREQS)) - y)

    jac = np.array([approx_fprime(th, lambda t, k=k: resid(t)[k], 1e-7) for k in range(FREQS.size)])
    ref = np.sum(resid(th) ** 2) / (FREQS.size - 3) * np.linalg.inv(jac.T @ jac)
    from analysis.batch_fit import csf_residual_jac

    got = fit_se.covariance(csf_residual_jac(FREQS, y[None], w[None]), th[None])[0]
    np.testing.assert_allclose(got, ref, rtol=1e-4)
    # The derived SE of ln csf at 4 cpd: grad^T C grad with the finite-difference gradient.
    g = approx_fprime(th, lambda t: float(np.log(_csf_of(t)(4.0))), 1e-7)
    out = fit_se.csf_log_se([[fit.csf.a, fit.csf.f0, fit.csf.p]], FREQS, y[None], se[None], at_cpd=[4.0],
                            peak_cpd=[fit.csf.peak_cpd()])
    np.testing.assert_allclose(out["csf"][0, 0], math.sqrt(g @ ref @ g), rtol=1e-3)


def test_masking_se_matches_the_scatter_of_refits():
    # The delta-method SE of ln g predicts the spread of g over refits of noisy copies of one curve (a check of
    # scale, not only of form): within 10 % over 1,000 refits at 1 % noise, where the fit is close to linear
    # (the 95 % binomial-free MC error of an SD from 1,000 draws is about 4.5 %).
    from analysis.batch_fit import fit_masking_replicates

    rng = np.random.default_rng(5)
    m = Masking(k1=0.0078, k2=88.29, s=1.0, b=4.207)
    c = np.geomspace(0.6, 8.0, 9)
    y = np.log10(m(c)) + rng.normal(0, 0.01, (1000, c.size))
    se = np.full(y.shape, 0.01)
    q, ok = fit_masking_replicates(np.tile(c, (1000, 1)), y, se, start=m)
    assert ok.all()
    pred = fit_se.masking_log_se(q, np.tile(c, (1000, 1)), y, se, at_mask_norm=MASKS)
    # Each fit's SE (scaled by its own residual variance, 6 degrees of freedom) scatters around the spread:
    assert abs(np.std(np.log(q[:, 0])) / np.median(pred["gain"]) - 1) < 0.10
    # and its points: the SE of ln masking(c~) at c~ = 4 against the spread of the refitted curves there.
    refit = np.log([_masking_of(np.log(row))(4.0) for row in q])
    assert abs(np.std(refit) / np.median(pred["points"][:, -1]) - 1) < 0.10


def test_studentized_interval_is_exact_for_a_studentized_pivot():
    # Replicates d = se* z with z ~ N(0, 1) and se* varying 10x: t is N(0, 1), so the interval is
    # ln q_hat -+ 1.96 se_hat (1.96: the normal 97.5 % point), whatever se* did, to the MC error of 20,000 draws.
    rng = np.random.default_rng(1)
    rep_se = np.exp(rng.uniform(np.log(0.02), np.log(0.2), 20_000))
    q_sim, q_hat, se_hat = 2.0, 2.5, 0.05
    rep = q_sim * np.exp(rep_se * rng.standard_normal(rep_se.size))
    iv = studentized_interval(q_hat, se_hat, q_sim, rep, rep_se)
    assert math.isclose(iv["lower"], q_hat * math.exp(-1.96 * se_hat), rel_tol=2e-3)
    assert math.isclose(iv["upper"], q_hat * math.exp(1.96 * se_hat), rel_tol=2e-3)
    assert iv["n"] == rep.size and iv["lower_mc_se"] > 0
    # The basic interval of the same replicates is about twice as wide in log units (0.41 against 2 x 1.96 x 0.05
    # = 0.196): it reads the mixture of spreads, not the spread of a fit like the data's.
    basic = basic_interval(q_hat, q_sim, rep)
    assert math.log(basic["upper"] / basic["lower"]) > 1.5 * math.log(iv["upper"] / iv["lower"])


def test_studentized_interval_edge_cases():
    rep = np.full(50, 2.0) * np.exp(np.linspace(-0.1, 0.1, 50))
    se = np.full(50, 0.05)
    assert math.isnan(studentized_interval(2.0, 0.0, 2.0, rep, se)["lower"])  # no SE of the data: no interval
    assert math.isnan(studentized_interval(2.0, 0.05, 2.0, np.full(5, 2.0), np.full(5, 0.05))["lower"])  # < 10
    se[:10] = 0.0  # a replicate with a zero SE has an infinite t and stays in: the lower tail is unbounded
    iv = studentized_interval(2.0, 0.05, 2.0, rep, se)
    assert iv["n"] == 50 and iv["upper"] == math.inf and iv["upper_mc_se"] == math.inf  # t = -inf: d < 0 there
    vec = studentized_interval([2.0, 3.0], [0.05, 0.05], [2.0, 3.0], np.stack([rep, rep * 1.5], 1),
                               np.full((50, 2), 0.05))
    assert len(vec["lower"]) == 2


def test_percentile_interval_keeps_the_skew_and_bc_equals_basic_for_a_shift():
    from analysis.intervals import percentile_interval

    rng = np.random.default_rng(2)
    # Replicates piled against a bound with a tail away from it (ln q* - ln q_sim = |z| 0.1 >= 0): the percentile
    # interval lies on the tail's side of the estimate, the basic one mirrors it to the other side.
    d = np.abs(rng.standard_normal(4000)) * 0.1
    pct = percentile_interval(2.0, 2.0, 2.0 * np.exp(d))
    lo, hi = np.quantile(d, [0.025, 0.975])  # the definition: the replicates' own quantiles
    assert math.isclose(pct["lower"], 2.0 * math.exp(lo)) and math.isclose(pct["upper"], 2.0 * math.exp(hi))
    basic = basic_interval(2.0, 2.0, 2.0 * np.exp(d))
    assert pct["lower"] >= 2.0 and basic["upper"] <= 2.0 * math.exp(1e-12)
    assert pct["n"] == 4000 and pct["lower_mc_se"] > 0 and math.isclose(pct["bias_log"], float(np.mean(d)))
    # A pure shift (a bias b = 0.05 in log units on a normal spread sigma = 0.1): BC reads the quantiles at
    # Phi(2 z0 -+ 1.96) with z0 = -b / sigma, i.e. -b -+ 1.96 sigma: the basic interval (Efron & Tibshirani 1993,
    # ch. 14), to the Monte Carlo error of the 0.15 % quantile of 40,000 replicates.
    z = rng.standard_normal(40_000) * 0.1 + 0.05
    bc = percentile_interval(3.0, 2.0, 2.0 * np.exp(z), bias_corrected=True)
    ref = basic_interval(3.0, 2.0, 2.0 * np.exp(z))
    assert math.isclose(bc["lower"], ref["lower"], rel_tol=0.01) and math.isclose(bc["upper"], ref["upper"], rel_tol=0.01)


def test_quantiles_next_to_an_infinite_t_are_infinite_not_nan():
    from analysis.intervals import _quantile_sorted

    s = np.array([-np.inf, -np.inf, 1.0, 2.0, np.inf])
    assert _quantile_sorted(s, 0.3) == -np.inf  # between -inf and 1.0 (np.quantile gives nan with a warning)
    assert _quantile_sorted(s, 0.9) == np.inf
    assert _quantile_sorted(s, 0.625) == 1.5  # linear interpolation as np.quantile between finite values
