"""Reference values for quest.Quest derived by hand from Psychtoolbox's definitions.

Psychtoolbox (QuestCreate/QuestRecompute/QuestUpdate/QuestQuantile/QuestMean/QuestSd/QuestMode/
QuestPdf/QuestP, Denis Pelli): grid of candidate thresholds ``t_guess + i*grain``, i = -dim/2..dim/2,
Gaussian prior ``exp(-x**2 / (2 sd**2))`` normalised, table ``p(x) = delta*gamma + (1-delta)*(1 -
(1-gamma)*exp(-10**(beta*(x + x_threshold))))`` on ``x = (-dim..dim)*grain``, likelihood of
candidate T for a trial at intensity I: ``p(I - T)`` for response 1 and ``1 - p(I - T)`` for 0,
the pdf normalised after every trial.  QuestMean/QuestSd: moments of the pdf; QuestMode: first
maximum; QuestQuantile: linear interpolation of the cumulative pdf.

The numbers below are computed from closed forms with ``math`` only (never with quest's code),
the derivation beside each.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quest import Quest, QuestParams, weibull_log10

E = math.e
# MATLAB eps, which Psychtoolbox adds inside the logs of the quantile order.
EPS = 2.0**-52


def hand_quantile_order(pl: float, ph: float) -> float:
    """QuestRecompute's quantile order, transcribed as a formula (Pelli 1987)."""
    pe = (
        ph * math.log(ph + EPS)
        - pl * math.log(pl + EPS)
        + (1 - ph + EPS) * math.log(1 - ph + EPS)
        - (1 - pl + EPS) * math.log(1 - pl + EPS)
    )
    pe = 1 / (1 + math.exp(pe / (pl - ph)))
    return (pe - pl) / (ph - pl)


# --------------------------------------------------------------------------------------------
# A three-point grid: t_guess = 0, grain = 1, range = 2 -> dim = 2*ceil(2/1/2) = 2, candidates
# T in {-1, 0, 1}; table x in {-2, -1, 0, 1, 2}.
# gamma = delta = 0, beta = 1: p(x) = 1 - exp(-10**(x + x_threshold)).
# p_threshold = 1 - 1/e is the unshifted table's value at x = 0, so x_threshold = 0 and
#   p(-2) = 1 - e**-0.01, p(-1) = 1 - e**-0.1, p(0) = 1 - e**-1, p(1) = 1 - e**-10, p(2) = 1 - e**-100.
# t_guess_sd = 1/sqrt(2 ln 2): prior weights exp(-x**2 ln 2) = (1/2, 1, 1/2) -> (1/4, 1/2, 1/4).
# --------------------------------------------------------------------------------------------
SD3 = 1 / math.sqrt(2 * math.log(2))
P = {x: 1 - math.exp(-(10.0**x)) for x in (-2, -1, 0, 1, 2)}


def three_point_quest() -> Quest:
    return Quest(0.0, SD3, p_threshold=1 - 1 / E, beta=1.0, delta=0.0, gamma=0.0, grain=1.0, range=2.0)


def test_three_point_grid_prior_and_table():
    q = three_point_quest()
    assert q.params.dim == 2  # 2*ceil(2/1/2)
    np.testing.assert_allclose(q.intensities, [-1.0, 0.0, 1.0], rtol=0, atol=0)
    np.testing.assert_allclose(q.pdf, [0.25, 0.5, 0.25], rtol=1e-15)  # (1/2, 1, 1/2) / 2
    assert q.x_threshold == pytest.approx(0.0, abs=1e-15)  # p_threshold is the table's p(0)
    np.testing.assert_allclose(q.params.table.p_yes, [P[-2], P[-1], P[0], P[1], P[2]], rtol=1e-13)
    assert q.mean() == pytest.approx(0.0, abs=1e-15)  # symmetric prior
    assert q.sd() == pytest.approx(math.sqrt(0.5), rel=1e-14)  # 1/4 + 1/4 of x**2 = 1
    assert q.mode() == 0.0
    # Quantile order from the table's ends pL = p(-2) = 1 - e**-0.01, pH = p(2) = 1 (in doubles).
    assert q.quantile_order == pytest.approx(hand_quantile_order(P[-2], 1.0), abs=1e-14)
    assert q.quantile_order == pytest.approx(0.5091959294666871, abs=1e-12)  # the formula's value


def test_three_point_grid_after_one_yes():
    # Trial 1: response 1 at I = 0.  Likelihood of T = -1, 0, 1 is p(0 - T) = p(1), p(0), p(-1):
    #   pdf ∝ (p(1)/4, p(0)/2, p(-1)/4).
    q = three_point_quest()
    assert q.update(0.0, 1) == 0.0
    w = np.array([P[1] / 4, P[0] / 2, P[-1] / 4])
    post = w / w.sum()  # (0.42382481719755, 0.53584108773241, 0.04033409507004)
    np.testing.assert_allclose(q.pdf, post, rtol=1e-14)
    np.testing.assert_allclose(post, [0.4238248171975543, 0.5358410877324056, 0.040334095070039946], rtol=1e-14)
    mean = -post[0] + post[2]  # sum(pdf * x) = -0.38349072212751
    assert q.mean() == pytest.approx(mean, rel=1e-14)
    assert q.mean() == pytest.approx(-0.3834907221275144, rel=1e-13)
    sd = math.sqrt(post[0] + post[2] - mean**2)  # E[x^2] - E[x]^2 -> 0.56311080464657
    assert q.sd() == pytest.approx(sd, rel=1e-13)
    assert q.mode() == 0.0  # the largest weight is p(0)/2
    # Median: the cumulative pdf (0.4238, 0.9597, 1) crosses 0.5 between T = -1 and T = 0:
    #   -1 + (0.5 - post[0]) / post[1] = -0.85783997430132
    assert q.quantile(0.5) == pytest.approx(-1 + (0.5 - post[0]) / post[1], rel=1e-13)
    # Below the first cumulative value the quantile is the first grid point (QuestQuantile).
    assert q.quantile(0.2) == -1.0
    assert q.interval(0.2, 0.5) == (q.quantile(0.2), q.quantile(0.5))


def test_three_point_grid_after_yes_then_no():
    # Trial 2: response 0 at I = 1.  Likelihood of T = -1, 0, 1 is 1 - p(1 - T) = 1 - p(2), 1 - p(1),
    # 1 - p(0) = e**-100 (exactly 0 in doubles: 1 - e**-100 rounds to 1), e**-10, e**-1.
    q = three_point_quest()
    q.update(0.0, 1)
    q.update(1.0, 0)
    w1 = np.array([P[1] / 4, P[0] / 2, P[-1] / 4])
    w = w1 * np.array([0.0, math.exp(-10), math.exp(-1)])
    post = w / w.sum()  # (0, 0.0016368237, 0.9983631763)
    np.testing.assert_allclose(q.pdf, post, rtol=1e-12, atol=0)
    assert q.pdf[0] == 0.0
    assert q.mean() == pytest.approx(post[2], rel=1e-13)  # 0*post[1] + 1*post[2]
    assert q.sd() == pytest.approx(math.sqrt(post[2] - post[2] ** 2), rel=1e-12)  # Bernoulli on {0, 1}
    assert q.mode() == 1.0
    # Median: cumulative (0, post[1], 1) crosses 0.5 between T = 0 and T = 1: (0.5 - post[1]) / post[2].
    assert q.quantile(0.5) == pytest.approx((0.5 - post[1]) / post[2], rel=1e-13)
    assert q.quantile(0.0) == 0.0  # the first grid point with probability (T = -1 has none)
    assert q.quantile(1.0) == 1.0


def test_intensity_rounds_to_grid_half_away_from_zero():
    # QuestUpdate rounds (I - t_guess)/grain with MATLAB's round: 0.5 -> 1, -0.5 -> -1 (numpy's
    # round would give 0 for both).  So a trial at 0.5 has the likelihood of a trial at 1, but the
    # intensity recorded is 0.5 (the one tested).
    a, b = three_point_quest(), three_point_quest()
    assert a.update(0.5, 0) == 0.5
    b.update(1.0, 0)
    np.testing.assert_array_equal(a.pdf, b.pdf)
    a, b = three_point_quest(), three_point_quest()
    a.update(-0.5, 1)
    b.update(-1.0, 1)
    np.testing.assert_array_equal(a.pdf, b.pdf)
    assert a.trials == [(-0.5, 1)]


def test_pdf_at_nearest_grid_point():
    # QuestPdf: pdf at round((t - t_guess)/grain) + dim/2 + 1, clamped to the grid.
    q = three_point_quest()
    q.update(0.0, 1)
    pdf = q.pdf
    assert q.pdf_at(0.49) == pdf[1]
    assert q.pdf_at(0.5) == pdf[2]  # rounds away from zero
    assert q.pdf_at(-0.5) == pdf[0]
    assert q.pdf_at(7.0) == pdf[2]  # clamped
    assert q.pdf_at(-math.inf) == pdf[0]


def test_p_yes_is_the_table_interpolated():
    # QuestP: the table at x (relative to threshold), linearly interpolated, clamped to its ends.
    q = three_point_quest()
    assert q.p_yes(0.0) == pytest.approx(P[0], rel=1e-14)
    assert q.p_yes(0.5) == pytest.approx((P[0] + P[1]) / 2, rel=1e-14)
    assert q.p_yes(-9.0) == pytest.approx(P[-2], rel=1e-14)
    np.testing.assert_allclose(q.p_yes([1.0, 2.0]), [P[1], P[2]], rtol=1e-14)


# --------------------------------------------------------------------------------------------
# Quantile order Psychtoolbox derives from gamma and delta: depends only on the table's ends,
# pL ≈ gamma (far below threshold) and pH ≈ delta*gamma + 1 - delta (far above).
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("gamma", "delta", "p_threshold", "expected"),
    [
        # 2AFC: pL = 0.5, pH = 1: pE = 1/(1 + exp(ln 2 / (0.5 - 1))) = 1/(1 + 1/4) = 0.8,
        # order (0.8 - 0.5)/(1 - 0.5) = 0.6 (QuestRecompute's comment: "best quantileOrder=0.60").
        (0.5, 0.0, 0.82, 0.6),
        # Ideal Yes/No: pL = 0, pH = 1: the entropy terms vanish, pE = 1/(1 + e**0) = 0.5, order 0.5.
        (0.0, 0.0, 0.5, 0.5),
        # This project's Yes/No: pL = 0.02, pH = 0.01*0.02 + 0.99 = 0.9902; the formula gives 0.5061...
        (0.02, 0.01, 0.63, hand_quantile_order(0.02, 0.9902)),
        # 4AFC-like guessing with lapses: pL = 0.25, pH = 0.02*0.25 + 0.98 = 0.985.
        (0.25, 0.02, 0.7, hand_quantile_order(0.25, 0.985)),
    ],
)
def test_quantile_order_from_gamma_and_delta(gamma, delta, p_threshold, expected):
    q = Quest(0.0, 3.0, p_threshold=p_threshold, beta=3.5, delta=delta, gamma=gamma)
    # The table's ends differ from the asymptotes by (1-delta)(1-gamma)(1 - exp(-10**(-3.5*5))) ~ 3e-18.
    assert q.quantile_order == pytest.approx(expected, abs=1e-12)


def test_quantile_order_values():
    # Worked values of the formula (the parametrised cases above, spelled out).
    assert hand_quantile_order(0.5, 1.0) == pytest.approx(0.6, abs=1e-14)
    assert hand_quantile_order(0.0, 1.0) == pytest.approx(0.5, abs=1e-14)
    assert hand_quantile_order(0.02, 0.9902) == pytest.approx(0.50615, abs=1e-5)


# --------------------------------------------------------------------------------------------
# x_threshold: the unshifted table p(x) = 1 - exp(-u), u = 10**(beta*x) (gamma = delta = 0) reaches
# p at x* = log10(-ln(1 - p)) / beta.  QuestRecompute finds it by linear interpolation of the table,
# whose error in p is at most grain**2/8 * |p''|, i.e. at most grain**2/8 * |p''| / p' in x, with
# p' = beta ln10 u e**-u and p'' = (beta ln10)**2 u e**-u (1 - u) at x* (bound doubled for the
# variation of p'' over one grain).  E.g. p = 0.75, beta = 3.5: u = ln 4, x* = 0.040530, bound 7.8e-5.
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("p_threshold", "beta"), [(0.75, 3.5), (0.5, 2.0), (0.9, 6.0)])
def test_x_threshold_closed_form(p_threshold, beta):
    grain = 0.01
    q = Quest(0.0, 2.0, p_threshold=p_threshold, beta=beta, delta=0.0, gamma=0.0, grain=grain)
    u = -math.log(1 - p_threshold)
    k = beta * math.log(10)
    d1, d2 = k * u * math.exp(-u), k**2 * u * math.exp(-u) * abs(1 - u)
    p_bound = 2 * grain**2 / 8 * d2
    assert q.x_threshold == pytest.approx(math.log10(u) / beta, abs=p_bound / d1)
    assert q.p_yes(0.0) == pytest.approx(p_threshold, abs=p_bound)


def test_x_threshold_with_gamma_and_delta():
    # p = delta*gamma + (1-delta)(1 - (1-gamma) exp(-u)), u = 10**(beta*x): solve for u:
    # exp(-u) = (1 - (p - delta*gamma)/(1-delta)) / (1 - gamma).  gamma 0.5, delta 0.01, p 0.82,
    # beta 3.5: u = -ln((1 - 0.8181/0.99)/0.5) = 1.0563..., x = log10(u)/3.5 = 0.006802...
    gamma, delta, p, beta = 0.5, 0.01, 0.82, 3.5
    u = -math.log((1 - (p - delta * gamma) / (1 - delta)) / (1 - gamma))
    q = Quest(0.0, 2.0, p_threshold=p, beta=beta, delta=delta, gamma=gamma)
    assert q.x_threshold == pytest.approx(math.log10(u) / beta, abs=1e-5)


def test_weibull_log10_definition():
    # delta*gamma + (1-delta)(1-(1-gamma) e**-1) at x = 0; gamma at -inf; delta*gamma + 1 - delta at +inf.
    assert weibull_log10(0.0, beta=3.5, delta=0.01, gamma=0.5) == pytest.approx(
        0.005 + 0.99 * (1 - 0.5 / E), rel=1e-15
    )
    assert weibull_log10(-50.0, beta=3.5, delta=0.01, gamma=0.5) == pytest.approx(0.5, abs=1e-15)
    assert weibull_log10(500.0, beta=3.5, delta=0.01, gamma=0.5) == pytest.approx(0.995, abs=1e-15)


# --------------------------------------------------------------------------------------------
# The prior: a Gaussian sampled on the grid.  Its mean is t_guess by symmetry; its SD is t_guess_sd
# up to the truncation at +-range/2 (5 SD here: the variance loses ~1.5e-5 of itself) and the
# sampling error (exp(-2 pi**2 sd**2 / grain**2): nil).
# --------------------------------------------------------------------------------------------
def test_prior_moments_and_grid_size():
    q = Quest(-1.3, 0.5, p_threshold=0.63, beta=3.6, delta=0.01, gamma=0.02)
    assert q.params.dim == 500  # Psychtoolbox's default when range is not given
    assert q.intensities.size == 501
    assert q.intensities[0] == pytest.approx(-1.3 - 2.5, abs=1e-12)
    assert q.mean() == pytest.approx(-1.3, abs=1e-12)
    assert q.sd() == pytest.approx(0.5, rel=2e-5)
    assert q.mode() == pytest.approx(-1.3, abs=1e-12)
    # QuestQuantile interpolates the cumulative pdf C_k = p_1 + ... + p_k *at* x_k, so a symmetric
    # pdf has C = 1/2 - p_c/2 at x_c - grain and 1/2 + p_c/2 at x_c: the median is exactly half a
    # grain below the centre, x_c - grain/2 = -1.305 (Psychtoolbox's half-grain offset, kept).
    assert q.quantile(0.5) == pytest.approx(-1.3 - 0.005, abs=1e-9)
    # Phi(-1) = 0.158655: one SD below the mean for the continuous Gaussian; on the grid, the same
    # half-grain offset (plus an O(grain**2) interpolation error): -1.8 - 0.005.
    assert q.quantile(0.158655253931457) == pytest.approx(-1.805, abs=1e-3)


@pytest.mark.parametrize(
    ("range_", "grain", "dim"),
    [(5.0, 0.01, 500), (2.0, 1.0, 2), (0.001, 0.01, 2), (3.0, 0.02, 150), (5.01, 0.02, 252)],
)
def test_dim_is_range_over_grain_rounded_up_to_even(range_, grain, dim):
    # QuestCreate: dim = range/grain; dim = 2*ceil(dim/2).  e.g. 5.01/0.02 = 250.5 -> 2*ceil(125.25) = 252.
    assert QuestParams(0.0, 1.0, p_threshold=0.63, beta=3.6, delta=0.01, gamma=0.02, grain=grain, range=range_).dim == dim
