"""Fitting the Mannos-Sakrison CSF (Eq. 6) to measured sensitivities (paper §3.3.1, Fig. 5).

Sensitivity is ``1 / T`` with ``T`` the Eq. (11) threshold of each staircase.  Thresholds are
averaged in log10 units (QUEST estimates are Gaussian-ish in log intensity): per participant over
sessions, and for the pooled fit over the participants' means (each participant counts once).
The fit is weighted least squares in log10 sensitivity, with weights ``1 / se**2`` of each mean;
the standard errors are floored at :data:`SE_FLOOR` so that a frequency whose sessions agree by
chance does not get an unbounded weight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from jnd.perception import CSF, csf_formula

#: Smallest standard error (log10 units) used for a weight.
SE_FLOOR = 0.01


def weights(se, n: int) -> np.ndarray:
    """Least-squares weights ``1 / max(se, SE_FLOOR)`` of ``n`` points ((n,) float64).

    ``se`` None gives equal weights; a standard error that is NaN (a mean of one session whose
    staircase had no spread to report) is floored like a small one, to ``SE_FLOOR``; an infinite one
    (no information) gets weight 0.  Used by both the CSF and the masking fit.
    """
    if se is None:
        return np.ones(n)
    s = np.asarray(se, dtype=np.float64)
    if s.shape != (n,):
        raise ValueError(f"se: expected {n} standard errors, got shape {s.shape}")
    w = 1.0 / np.maximum(np.where(np.isnan(s), SE_FLOOR, s), SE_FLOOR)  # 1 / inf = 0
    if n and not np.any(w > 0):
        raise ValueError(f"se: all {n} standard errors are infinite; there is nothing to fit")
    return w


@dataclass(frozen=True, eq=False)
class CSFFit:
    """A fitted CSF and the points it was fitted to.

    Attributes
    ----------
    csf : CSF
    frequency_cpd, log10_sensitivity, se : (k,) float64
        The fitted points and their standard errors (log10 units).
    rms_residual : float
        Root-mean-square residual in log10 sensitivity.
    at_bound : tuple of str
        Parameters whose fit ended on the search box (:data:`BOUNDS`): the data do not pin them down.
    """

    csf: CSF
    frequency_cpd: np.ndarray
    log10_sensitivity: np.ndarray
    se: np.ndarray
    rms_residual: float
    at_bound: tuple = ()


#: Search box in the fitted coordinates (log(1 - a), log f0, log p): 1 - a in [1e-3, 1e4],
#: f0 in [1e-6, 10] cpd, p in [0.05, 5].  Wide enough for any plausible CSF; it keeps a < 1 when the
#: data prefer a CSF with (almost) no sensitivity at 0 cpd, where 1 - a -> 0.
BOUNDS = (np.log([1e-3, 1e-6, 0.05]), np.log([1e4, 10.0, 5.0]))


def _unpack(theta: np.ndarray) -> tuple[float, float, float]:
    # a < 1 via 1 - a = exp(theta0); f0, p > 0 via logs
    return 1.0 - np.exp(theta[0]), np.exp(theta[1]), np.exp(theta[2])


def fit_csf(frequency_cpd, log10_sensitivity, se=None, *, start: CSF | None = None, multistart: bool = True) -> CSFFit:
    """Weighted least squares of ``log10 csf(f; a, f0, p)`` to measured log10 sensitivities.

    Parameters
    ----------
    frequency_cpd : (k,) float, cycles per degree
    log10_sensitivity : (k,) float
    se : (k,) float, optional
        Standard errors of the points (log10 units); equal weights when omitted.
    start : CSF, optional
        Starting point (default: the paper's parameters).
    multistart : bool
        Also start from four points around ``start`` and keep the best (the parameters trade off
        along a ridge); False starts from ``start`` only (a bootstrap replicate, started at the fit
        of the data it was simulated from).
    """
    f = np.asarray(frequency_cpd, dtype=np.float64)
    y = np.asarray(log10_sensitivity, dtype=np.float64)
    if f.shape != y.shape or f.ndim != 1 or f.size < 3:
        raise ValueError(f"fit_csf: need at least 3 (frequency, sensitivity) points, got {f.size}")
    if np.any(~np.isfinite(f)) or np.any(f <= 0) or np.any(~np.isfinite(y)):
        raise ValueError("fit_csf: frequencies must be finite and > 0, sensitivities finite")
    w = weights(se, y.size)
    s0 = start or CSF()

    def residuals(theta):
        a, f0, p = _unpack(theta)
        model = csf_formula(f, a, f0, p)
        return w * (np.log10(np.maximum(model, 1e-300)) - y)

    best = None
    # A few starts around the paper's values: the three parameters trade off along a ridge.
    starts = ((1.0, s0.p), (3.0, s0.p), (0.3, s0.p), (1.0, s0.p * 1.3), (1.0, s0.p * 0.75))
    for scale_f0, p0 in starts if multistart else starts[:1]:
        theta0 = np.array([np.log(1.0 - s0.a), np.log(s0.f0 * scale_f0), np.log(p0)])
        res = least_squares(residuals, theta0, method="trf", x_scale="jac", max_nfev=2000, bounds=BOUNDS)
        if best is None or res.cost < best.cost:
            best = res
    a, f0, p = _unpack(best.x)
    csf = CSF(a=a, f0=f0, p=p)
    resid = np.log10(csf(f)) - y
    at_bound = tuple(name for name, active in zip(("a", "f0", "p"), best.active_mask) if active != 0)
    return CSFFit(csf=csf, frequency_cpd=f, log10_sensitivity=y, se=np.asarray(se if se is not None else np.full_like(y, np.nan), float),
                  rms_residual=float(np.sqrt(np.mean(resid**2))), at_bound=at_bound)


def csf_points(thresholds: pd.DataFrame) -> pd.DataFrame:
    """Per participant x frequency condition: mean log10 sensitivity over sessions and its SE.

    ``thresholds``: rows of :func:`analysis.thresholds.all_thresholds` for the ``csf`` task; dummy
    conditions are excluded here.
    """
    t = thresholds[(thresholds["task"] == "csf") & (~thresholds["dummy"].astype(bool))].copy()
    t["log10_sensitivity"] = -t["log10_threshold"]
    g = t.groupby(["participant", "condition"], sort=True)
    out = g.agg(frequency_cpd=("frequency_cpd", "mean"), log10_sensitivity=("log10_sensitivity", "mean"),
                sd=("log10_sensitivity", "std"), n=("log10_sensitivity", "size"),
                quest_sd=("log10_threshold_sd", "mean")).reset_index()
    # SE of the mean over sessions; with one session, the staircase's own posterior SD.
    out["se"] = np.where(out["n"] > 1, out["sd"] / np.sqrt(out["n"]), out["quest_sd"])
    return out.drop(columns=["quest_sd"])


def pooled_points(points: pd.DataFrame) -> pd.DataFrame:
    """Mean over participants of their per-condition means, with the SE across participants."""
    g = points.groupby("condition", sort=True)
    out = g.agg(frequency_cpd=("frequency_cpd", "mean"), log10_sensitivity=("log10_sensitivity", "mean"),
                sd=("log10_sensitivity", "std"), n=("log10_sensitivity", "size"),
                se_within=("se", "mean")).reset_index()
    out["se"] = np.where(out["n"] > 1, out["sd"] / np.sqrt(out["n"]), out["se_within"])
    return out.drop(columns=["se_within"]).sort_values("frequency_cpd").reset_index(drop=True)
