"""Fitting Daly's masking function (Eq. 7) to normalised thresholds (paper §3.3.2, Fig. 7).

Normalisation (§3.3.2): a masking threshold ``T`` (the contrast increment detected with
probability ``1 - 1/e`` of the detection term) measured on a mask of contrast ``c`` at frequency
``f`` becomes ``T~ = T * csf(f)`` and the mask ``c~ = c * csf(f)``; Eq. (8) then says
``T~ = masking(c~)``.  ``csf`` is the fitted CSF: the participant's own for the per-participant fits,
the pooled one for the pooled fit.

Identifiability: Eq. (7) is ``(1 + (k1 * (k2 * c~)**s)**b)**(1/b) = (1 + (g * c~**s)**b)**(1/b)``
with ``g = k1 * k2**s``, so ``k1`` and ``k2`` only ever enter through ``g`` (for any ``s``, not
only ``s = 1``).  We fit ``g``, ``s`` and ``b``, report ``g``, and resolve the degeneracy by fixing
``k2`` at the paper's 88.29 and setting ``k1 = g / k2**s``; curves, not raw ``k1`` and ``k2``, are what
should be compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from jnd.perception import CSF, Masking, masking_formula

from .csf_fit import weights

#: The paper's k2, held fixed to resolve the k1-k2 degeneracy.
FIXED_K2 = 88.29
#: Search box in the fitted coordinates (log gain, log s, log b): gain in [1e-4, 1e3], s in [0.05, 5], b in [0.3, 50].
BOUNDS = (np.log([1e-4, 0.05, 0.3]), np.log([1e3, 5.0, 50.0]))


@dataclass(frozen=True, eq=False)
class MaskingFit:
    masking: Masking
    gain: float
    mask_norm: np.ndarray
    log10_threshold_norm: np.ndarray
    se: np.ndarray
    rms_residual: float
    at_bound: tuple = ()  # parameters (gain, s, b) whose fit ended on the search box


def fit_masking(mask_norm, log10_threshold_norm, se=None, *, k2: float = FIXED_K2,
                start: Masking | None = None, multistart: bool = True) -> MaskingFit:
    """Weighted least squares of ``log10 masking(c~; g, s, b)`` to normalised thresholds.

    ``start``: starting point (default the paper's); ``multistart``: also start from other ``b`` and
    ``s`` and keep the best (False: ``start`` only, as a bootstrap replicate does).
    """
    c = np.asarray(mask_norm, dtype=np.float64)
    y = np.asarray(log10_threshold_norm, dtype=np.float64)
    if c.shape != y.shape or c.ndim != 1 or c.size < 3:
        raise ValueError(f"fit_masking: need at least 3 (mask, threshold) points, got {c.size}")
    if np.any(~np.isfinite(c)) or np.any(c <= 0) or np.any(~np.isfinite(y)):
        raise ValueError("fit_masking: normalised mask contrasts must be finite and > 0, thresholds finite")
    w = weights(se, y.size)
    m0 = start or Masking()

    def residuals(theta):
        g, s, b = np.exp(theta)
        return w * (np.log10(masking_formula(c, g, 1.0, s, b)) - y)

    best = None
    for b0 in (m0.b, 2.0, 8.0) if multistart else (m0.b,):
        for s0 in (m0.s, 0.7) if multistart else (m0.s,):
            theta0 = np.log([m0.gain, s0, b0])
            res = least_squares(residuals, theta0, method="trf", x_scale="jac", max_nfev=2000, bounds=BOUNDS)
            if best is None or res.cost < best.cost:
                best = res
    g, s, b = np.exp(best.x)
    masking = Masking(k1=g / k2**s, k2=k2, s=s, b=b)
    resid = np.log10(masking(c)) - y
    at_bound = tuple(name for name, active in zip(("gain", "s", "b"), best.active_mask) if active != 0)
    return MaskingFit(masking=masking, gain=float(g), mask_norm=c, log10_threshold_norm=y,
                      se=np.asarray(se if se is not None else np.full_like(y, np.nan), float),
                      rms_residual=float(np.sqrt(np.mean(resid**2))), at_bound=at_bound)


def masking_points(thresholds: pd.DataFrame, csf_of) -> pd.DataFrame:
    """Per participant x mask condition: mean normalised mask contrast and log10 normalised threshold.

    Each staircase is normalised by the CSF at its own (achieved) frequency, so conditions at several
    frequencies (the preliminary check, ``protocols/masking-frequencies.toml``) are each normalised by
    theirs; ``frequency_cpd`` is the condition's mean achieved frequency.

    Parameters
    ----------
    thresholds : DataFrame
        Rows of :func:`analysis.thresholds.all_thresholds`; the ``masking`` task's non-dummy rows are used.
    csf_of : callable ``participant -> CSF``
        The CSF that normalises each participant's data.
    """
    t = thresholds[(thresholds["task"] == "masking") & (~thresholds["dummy"].astype(bool))].copy()
    if t.empty:
        return pd.DataFrame(columns=["participant", "condition", "mask_norm", "log10_threshold_norm", "se", "n",
                                     "frequency_cpd"])
    sens = np.array([float(csf_of(p)(f)) for p, f in zip(t["participant"], t["frequency_cpd"])])
    t["log10_mask_norm"] = np.log10(t["mask_contrast"].to_numpy() * sens)
    t["log10_threshold_norm"] = t["log10_threshold"].to_numpy() + np.log10(sens)
    g = t.groupby(["participant", "condition"], sort=True)
    out = g.agg(log10_mask_norm=("log10_mask_norm", "mean"), log10_threshold_norm=("log10_threshold_norm", "mean"),
                sd=("log10_threshold_norm", "std"), n=("log10_threshold_norm", "size"),
                quest_sd=("log10_threshold_sd", "mean"), frequency_cpd=("frequency_cpd", "mean")).reset_index()
    out["se"] = np.where(out["n"] > 1, out["sd"] / np.sqrt(out["n"]), out["quest_sd"])
    out["mask_norm"] = 10 ** out["log10_mask_norm"]
    return out.drop(columns=["quest_sd", "log10_mask_norm"])


def pooled_masking_points(points: pd.DataFrame) -> pd.DataFrame:
    """Per mask condition, over participants: mean normalised mask, log10 normalised threshold, its SE, frequency."""
    g = points.assign(log10_mask_norm=np.log10(points["mask_norm"])).groupby("condition", sort=True)
    out = g.agg(log10_mask_norm=("log10_mask_norm", "mean"), log10_threshold_norm=("log10_threshold_norm", "mean"),
                sd=("log10_threshold_norm", "std"), n=("log10_threshold_norm", "size"),
                se_within=("se", "mean"), frequency_cpd=("frequency_cpd", "mean")).reset_index()
    out["se"] = np.where(out["n"] > 1, out["sd"] / np.sqrt(out["n"]), out["se_within"])
    out["mask_norm"] = 10 ** out["log10_mask_norm"]
    return out.drop(columns=["se_within", "log10_mask_norm"]).sort_values("mask_norm").reset_index(drop=True)


def normalise_with(csf: CSF):
    """``csf_of`` for :func:`masking_points` that uses one CSF for everybody."""
    return lambda participant: csf
