"""Bootstrap intervals of a positive quantity from simulated replicates: basic, percentile (BC) and studentized.

Every interval here is computed in log units from the replicates of a parametric bootstrap
(:mod:`analysis.bootstrap`): ``q_hat`` is the data's estimate, ``q_sim`` the quantity's value in the
model the replicates were simulated from, ``q*`` each replicate's estimate.

- :func:`basic_interval`: ``D = ln q* - ln q_sim``; ``q_hat exp(-D_975) .. q_hat exp(-D_025)``.
  Exact when the error's distribution does not depend on the parameters (a pivot); it corrects a bias.
- :func:`percentile_interval` (optionally bias-corrected, BC): ``q_hat exp(D_025) .. q_hat exp(D_975)``;
  it keeps the skew of replicates piled against a bound of the quantity's range.
- :func:`studentized_interval` (bootstrap-t): ``t = (ln q* - ln q_sim) / se*`` with each replicate's
  own standard error (:mod:`analysis.fit_se`); ``ln q_hat - t_975 se_hat .. ln q_hat - t_025 se_hat``.
  Meant for a spread that depends on the parameters; with the fits' 4-5 residual degrees of freedom
  the SEs are too noisy, and it covers less than the two others (``make coverage``).

Which one each of ``jndlab fit``'s quantities gets: :data:`analysis.bootstrap.INTERVAL_METHODS`.

The Monte Carlo error of each bound is the half-width of the 68 % binomial interval of the order
statistic it is read from (``B p +- sqrt(B p (1 - p))``), propagated to the bound.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["basic_interval", "percentile_interval", "studentized_interval"]


def _order_stat_se(d: np.ndarray, p: float) -> float:
    """Monte Carlo SE of the ``p`` quantile of ``d``: half the spread of the order statistics ``B p +- sqrt(B p (1-p))``."""
    b = d.size
    half = math.sqrt(b * p * (1.0 - p))
    lo = int(min(b - 1, max(0, math.floor(b * p - half))))
    hi = int(min(b - 1, max(0, math.ceil(b * p + half))))
    s = np.sort(d)
    if not (np.isfinite(s[hi]) and np.isfinite(s[lo])):
        return math.inf  # an order statistic at +-inf (a studentized error with a zero SE)
    return float(0.5 * (s[hi] - s[lo]))


def basic_interval(estimate, simulated, replicates, *, level: float = 0.95) -> dict:
    """Basic bootstrap interval of a positive quantity in log units, with the Monte Carlo SE of each bound.

    Parameters
    ----------
    estimate : float or (F,) float
        From the data.
    simulated : float or (F,) float
        The quantity's value in the model the replicates were simulated from.
    replicates : (R,) or (R, F) float
        Its estimate in each replicate (NaN for a failed one, left out).

    Returns
    -------
    dict
        ``lower``, ``upper``, ``lower_mc_se``, ``upper_mc_se`` (same units as ``estimate``),
        ``bias_log`` (mean of ``log q* - log q_sim``) and ``n`` (replicates used), each a float or list.
    """
    a = (1.0 - level) / 2.0

    def bounds(j, est, d, _):
        q_hi, q_lo = np.quantile(d, [1.0 - a, a])
        lower, upper = est * math.exp(-q_hi), est * math.exp(-q_lo)
        return lower, upper, lower * _order_stat_se(d, 1.0 - a), upper * _order_stat_se(d, a), d.size

    return _by_column(estimate, simulated, replicates, bounds)


def percentile_interval(estimate, simulated, replicates, *, level: float = 0.95, bias_corrected: bool = False) -> dict:
    """Percentile interval (optionally bias-corrected, "BC") of a positive quantity, shifted to the estimate.

    The quantiles of ``ln q*`` (at ``a`` and ``1 - a``; BC: at ``Phi(2 z0 +- z)`` with
    ``z0 = Phi^-1(P(q* < q_sim))``), moved by ``ln q_hat - ln q_sim`` (0 where the replicates were
    simulated at the estimate).  It keeps the skew of the replicates where :func:`basic_interval`
    mirrors it: near a bound of the quantity's range (a masking curve that cannot fall below 1) the
    replicates pile up against the bound with a tail away from it, and the mirrored interval points
    away from the truth.  For a bias that is a pure shift in log units, BC equals the basic interval.

    Returns the keys of :func:`basic_interval` (``bias_log`` is the mean of ``ln q* - ln q_sim``).
    """
    from scipy.stats import norm

    a = (1.0 - level) / 2.0

    def bounds(j, est, d, _):
        p_lo, p_hi = a, 1.0 - a
        if bias_corrected:
            frac = np.clip(np.mean(d < 0) + 0.5 * np.mean(d == 0), 0.5 / d.size, 1 - 0.5 / d.size)
            z0 = norm.ppf(frac)
            p_lo, p_hi = norm.cdf(2 * z0 + norm.ppf(a)), norm.cdf(2 * z0 + norm.ppf(1 - a))
        q_lo, q_hi = np.quantile(d, [p_lo, p_hi])
        lower, upper = est * math.exp(q_lo), est * math.exp(q_hi)
        return lower, upper, lower * _order_stat_se(d, p_lo), upper * _order_stat_se(d, p_hi), d.size

    return _by_column(estimate, simulated, replicates, bounds)


def studentized_interval(estimate, estimate_se, simulated, replicates, replicate_se, *, level: float = 0.95) -> dict:
    """Studentized (bootstrap-t) interval of a positive quantity in log units, with the Monte Carlo SE of each bound.

    Parameters
    ----------
    estimate, estimate_se : float or (F,) float
        The data's estimate and the SE of its natural log (:mod:`analysis.fit_se`).
    simulated : float or (F,) float
        The quantity's value in the model the replicates were simulated from.
    replicates, replicate_se : (R,) or (R, F) float
        Each replicate's estimate and the SE of its log, computed as the data's (NaN for a failed
        replicate, left out; a replicate with a zero SE has an infinite ``t`` and stays in).

    Returns
    -------
    dict
        ``lower``, ``upper``, ``lower_mc_se``, ``upper_mc_se``, ``bias_log`` (mean of
        ``ln q* - ln q_sim``, as :func:`basic_interval`) and ``n`` (replicates used).  Where the
        data's own SE is not a positive finite number the bounds are NaN.
    """
    n_col = np.size(estimate)
    est_se = np.atleast_1d(np.asarray(estimate_se, float))
    rep_se = np.asarray(replicate_se, float).reshape(-1, n_col)
    a = (1.0 - level) / 2.0

    def bounds(j, est, d, kept):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = d / rep_se[kept, j]
        t = t[~np.isnan(t)]
        if t.size < 10 or not (np.isfinite(est_se[j]) and est_se[j] > 0):
            return t.size  # no interval: n replicates
        s = np.sort(t)
        t_hi, t_lo = _quantile_sorted(s, 1.0 - a), _quantile_sorted(s, a)
        lower, upper = _exp(math.log(est) - t_hi * est_se[j]), _exp(math.log(est) - t_lo * est_se[j])
        return (lower, upper, _product(lower, est_se[j], _order_stat_se(t, 1.0 - a)),
                _product(upper, est_se[j], _order_stat_se(t, a)), t.size)

    return _by_column(estimate, simulated, replicates, bounds, keep=np.isfinite(rep_se) & (rep_se >= 0))


def _by_column(estimate, simulated, replicates, bounds, *, keep=None) -> dict:
    """An interval per column: ``bounds`` applied to each column's log errors, gathered as ``basic_interval`` returns.

    ``d = ln q* - ln q_sim`` of the column's finite positive replicates (and ``keep`` (R, F), if given);
    ``bounds(j, estimate_j, d, kept) -> (lower, upper, lower_mc_se, upper_mc_se, n)``, or
    an int ``n`` for no interval (NaN bounds).  Fewer than 10 replicates give no interval.
    """
    est = np.atleast_1d(np.asarray(estimate, float))
    sim = np.atleast_1d(np.asarray(simulated, float))
    rep = np.asarray(replicates, float).reshape(-1, est.size)
    out = {k: [] for k in ("lower", "upper", "lower_mc_se", "upper_mc_se", "bias_log", "n")}
    for j in range(est.size):
        kept = np.isfinite(rep[:, j]) & (rep[:, j] > 0) & (keep[:, j] if keep is not None else True)
        d = np.log(rep[kept, j]) - math.log(sim[j])
        got = bounds(j, est[j], d, kept) if d.size >= 10 else d.size
        if isinstance(got, int):
            values = (math.nan,) * 5 + (got,)
        else:
            values = (*(float(v) for v in got[:4]), float(np.mean(d)), got[4])
        for k, v in zip(out, values):
            out[k].append(int(v) if k == "n" else v)
    if np.ndim(estimate) == 0:
        return {k: v[0] for k, v in out.items()}
    return out


def _product(bound: float, se: float, t_se: float) -> float:
    """MC error of a bound, ``bound * se * t_se``, with 0 for a bound at 0 and inf for one at inf."""
    if bound == 0.0:
        return 0.0
    return math.inf if math.isinf(bound) or math.isinf(t_se) else float(bound * se * t_se)


def _exp(x: float) -> float:
    """``exp`` that gives 0 or inf instead of raising (a bound from an infinite ``t``)."""
    return 0.0 if x < -745.0 else (math.inf if x > 709.0 else math.exp(x))


def _quantile_sorted(s: np.ndarray, p: float) -> float:
    """``np.quantile``'s linear interpolation on sorted values that may hold +-inf at their ends."""
    h = (s.size - 1) * p
    lo = int(math.floor(h))
    hi = min(lo + 1, s.size - 1)
    if s[lo] == s[hi] or h == lo or np.isinf(s[lo]):
        return float(s[lo])
    if np.isinf(s[hi]):
        return float(s[hi])  # between a finite value and +inf
    return float(s[lo] + (h - lo) * (s[hi] - s[lo]))
