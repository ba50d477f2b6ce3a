"""The psychometric slope β (Eq. 11) by a joint maximum-likelihood fit over all trials.

QUEST places trials near each threshold, so a single staircase barely constrains β (DESIGN.md: a
standard per-run fit returned β ~ 6 for a true 3.5).  We fit every trial of every non-dummy
condition at once with the Yes/No observer model

    p_yes(x) = gamma + (1 - gamma - lapse) * (1 - exp(-10**(beta * (x - t_g))))

(``x`` the log10 contrast used, ``t_g`` the log10 threshold of the trial's group), with one
threshold per participant x task x condition (shared by that participant's sessions, so each
threshold rests on all sessions' trials) and one β shared by everybody.  ``gamma`` (false-alarm
rate) and ``lapse`` are fixed at the values the protocol's QUEST assumed unless asked to be fitted.

Given β, the thresholds decouple into one-dimensional problems, solved together by Fisher
scoring; the profile log-likelihood of β is then maximised by a bounded scalar search in log β, and
its 95 % confidence interval is where the profile drops by ``chi2(1, 0.95) / 2 = 1.92``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize, minimize_scalar

LN10 = np.log(10.0)
CHI2_1_95_HALF = 1.920729410347062  # chi2.ppf(0.95, 1) / 2
BETA_BOUNDS = (0.3, 30.0)


@dataclass(frozen=True)
class SlopeFit:
    """Result of :func:`fit_slope`.

    Attributes
    ----------
    beta : float
    beta_ci : (float, float)
        95 % profile-likelihood interval.
    gamma, lapse : float
        False-alarm and lapse rates (fitted or the fixed values).
    thresholds : (G,) float64
        log10 thresholds of the groups at the fitted β.
    log_likelihood : float
    n_trials, n_groups : int
    at_bound : bool
        True when the slope is at the end of its search range :data:`BETA_BOUNDS` (not determined).
    """

    beta: float
    beta_ci: tuple[float, float]
    gamma: float
    lapse: float
    thresholds: np.ndarray
    log_likelihood: float
    n_trials: int
    n_groups: int
    at_bound: bool = False


def _p_yes(x, t, beta, gamma, lapse):
    u = np.exp(np.clip(beta * LN10 * (x - t), -700, 700))
    return gamma + (1 - gamma - lapse) * (1 - np.exp(-u)), u


def _profile(beta, x, r, groups, n_groups, gamma, lapse, t0, lo, hi, iterations=40):
    """Thresholds maximising the likelihood at fixed β (Fisher scoring per group), and that likelihood."""
    t = t0.copy()
    for _ in range(iterations):
        tg = t[groups]
        p, u = _p_yes(x, tg, beta, gamma, lapse)
        p = np.clip(p, 1e-12, 1 - 1e-12)
        dp = -(1 - gamma - lapse) * np.exp(-u) * u * beta * LN10  # dp/dt
        score = np.bincount(groups, weights=(r / p - (1 - r) / (1 - p)) * dp, minlength=n_groups)
        info = np.bincount(groups, weights=dp**2 / (p * (1 - p)), minlength=n_groups)
        step = np.clip(score / np.maximum(info, 1e-12), -0.3, 0.3)
        t = np.clip(t + step, lo, hi)
        if np.max(np.abs(step)) < 1e-9:
            break
    p, _ = _p_yes(x, t[groups], beta, gamma, lapse)
    p = np.clip(p, 1e-12, 1 - 1e-12)
    ll = float(np.sum(r * np.log(p) + (1 - r) * np.log(1 - p)))
    return ll, t


def fit_slope(log10_contrast, response, groups, *, gamma: float, lapse: float, fit_rates: bool = False) -> SlopeFit:
    """Joint ML fit of a shared β and one threshold per group.

    Parameters
    ----------
    log10_contrast : (n,) float
        Log10 contrast of each trial (the value QUEST was updated with).
    response : (n,) 0/1
    groups : (n,) int
        Group (participant x task x condition) of each trial, 0..G-1.
    gamma, lapse : float
        False-alarm and lapse rates; the starting values when ``fit_rates`` is True.
    fit_rates : bool
        Also fit ``gamma`` and ``lapse`` (shared by all trials).
    """
    x = np.asarray(log10_contrast, dtype=np.float64)
    r = np.asarray(response, dtype=np.float64)
    g = np.asarray(groups, dtype=np.int64)
    if not (x.shape == r.shape == g.shape) or x.ndim != 1 or x.size == 0:
        raise ValueError("fit_slope: log10_contrast, response and groups must be equal-length 1-D arrays")
    if not np.all(np.isfinite(x)) or not np.all((r == 0) | (r == 1)):
        raise ValueError("fit_slope: contrasts must be finite and responses 0 or 1")
    if not (0 <= gamma < 1 and 0 <= lapse < 1 and gamma + lapse < 1):
        raise ValueError(f"fit_slope: gamma={gamma!r}, lapse={lapse!r}: need 0 <= gamma, lapse and gamma + lapse < 1")
    n_groups = int(g.max()) + 1
    # start every threshold at its group's mean intensity (QUEST puts trials near threshold)
    t0 = np.bincount(g, weights=x, minlength=n_groups) / np.maximum(np.bincount(g, minlength=n_groups), 1)
    lo, hi = x.min() - 3.0, x.max() + 3.0

    def neg_profile(log_beta, gam, lap):
        ll, _ = _profile(np.exp(log_beta), x, r, g, n_groups, gam, lap, t0, lo, hi)
        return -ll

    def best_beta(gam, lap):
        grid = np.log(np.geomspace(*BETA_BOUNDS, 24))
        vals = np.array([neg_profile(lb, gam, lap) for lb in grid])
        k = int(np.argmin(vals))
        a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        res = minimize_scalar(neg_profile, bounds=(a, b), args=(gam, lap), method="bounded",
                              options={"xatol": 1e-5})
        return res.x, res.fun

    if fit_rates:
        def objective(theta):
            gam, lap = 1 / (1 + np.exp(-theta[0])), 1 / (1 + np.exp(-theta[1]))
            if gam + lap >= 0.99:
                return 1e300
            return best_beta(gam, lap)[1]

        start = np.log([max(gamma, 1e-3) / (1 - max(gamma, 1e-3)), max(lapse, 1e-3) / (1 - max(lapse, 1e-3))])
        res = minimize(objective, start, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-3})
        gamma, lapse = (float(1 / (1 + np.exp(-v))) for v in res.x)
    log_beta, nll = best_beta(gamma, lapse)
    beta = float(np.exp(log_beta))
    ll, thresholds = _profile(beta, x, r, g, n_groups, gamma, lapse, t0, lo, hi)

    def drop(lb):
        return -neg_profile(lb, gamma, lapse) - (ll - CHI2_1_95_HALF)

    lo_b, hi_b = np.log(BETA_BOUNDS[0]), np.log(BETA_BOUNDS[1])
    ci_lo = float(np.exp(brentq(drop, lo_b, log_beta))) if drop(lo_b) < 0 else BETA_BOUNDS[0]
    ci_hi = float(np.exp(brentq(drop, log_beta, hi_b))) if drop(hi_b) < 0 else BETA_BOUNDS[1]
    at_bound = bool(beta <= BETA_BOUNDS[0] * 1.01 or beta >= BETA_BOUNDS[1] / 1.01)
    return SlopeFit(beta=beta, beta_ci=(ci_lo, ci_hi), gamma=float(gamma), lapse=float(lapse), thresholds=thresholds,
                    log_likelihood=ll, n_trials=int(x.size), n_groups=n_groups, at_bound=at_bound)


# ----------------------------------------------------------------------------- bias of the ML slope


@dataclass(frozen=True)
class Staircase:
    """How one staircase was run: what a simulation needs to re-run it.

    group : its threshold group in the joint fit; n_trials : non-dummy trials;
    t_guess, t_guess_sd : QUEST prior (log10); quest : other :class:`quest.Quest` keyword arguments
    (p_threshold, beta, delta, gamma, grain, range, min_intensity, max_intensity); method : placement.
    """

    group: int
    n_trials: int
    t_guess: float
    t_guess_sd: float
    quest: dict
    method: str = "quantile"


def simulate_slope_ratios(staircases, thresholds, *, beta: float, gamma: float, lapse: float,
                          rng: np.random.Generator, n_rep: int = 20) -> np.ndarray:
    """Parametric bootstrap of the joint fit: ``beta_hat_sim / beta`` for ``n_rep`` simulated experiments.

    Each replicate re-runs every staircase with QUEST as logged, against a simulated observer whose
    thresholds are the fitted ``thresholds`` and whose slope and rates are ``beta``, ``gamma``,
    ``lapse``, then refits.  The ratios measure the bias of the ML slope under QUEST placement (the
    thresholds are incidental parameters estimated from few, well-placed trials: the slope comes
    out too steep, by ~ 10 % for 80 trials per threshold) and its spread.
    """
    import warnings

    from quest import Quest, QuestRangeWarning

    ratios = []
    for _ in range(int(n_rep)):
        xs, rs, gs = [], [], []
        for sc in staircases:
            t_true = float(thresholds[sc.group])
            q = Quest(sc.t_guess, sc.t_guess_sd, **sc.quest)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", QuestRangeWarning)
                for _ in range(sc.n_trials):
                    x = q.next_intensity(sc.method)
                    p, _ = _p_yes(x, t_true, beta, gamma, lapse)
                    r = int(rng.random() < p)
                    x = q.update(x, r)
                    xs.append(x)
                    rs.append(r)
                    gs.append(sc.group)
        fit = fit_slope(np.array(xs), np.array(rs), np.array(gs), gamma=gamma, lapse=lapse)
        ratios.append(fit.beta / beta)
    return np.asarray(ratios)


def bias_corrected(beta_hat: float, ratios: np.ndarray) -> tuple[float, tuple[float, float]]:
    """Bias-corrected slope and 95 % interval from simulated ratios ``beta_sim / beta``.

    The bias is taken as multiplicative (it scales with the slope): ``beta = beta_hat / mean(ratio)``;
    the interval is the basic bootstrap interval in log units, ``beta_hat / q97.5 .. beta_hat / q2.5``
    of the ratios.
    """
    r = np.asarray(ratios, dtype=float)
    r = r[np.isfinite(r) & (r > 0)]
    if r.size == 0:
        return beta_hat, (np.nan, np.nan)
    geo = float(np.exp(np.mean(np.log(r))))
    lo, hi = np.percentile(r, [97.5, 2.5])
    return beta_hat / geo, (beta_hat / float(lo), beta_hat / float(hi))
