"""Are the normalised masking curves the same at every frequency?  The preliminary check of §3.3.2.

The paper: "if we normalize the threshold values by the mask's CSF value, then the resulting
threshold will be independent of the stimulus's spatial frequency [31] ... in our preliminary
tests, we measured the normalized contrast masking effects for 3 different frequencies and found
that the results were indeed the same".  ``protocols/masking-frequencies.toml`` measures it (the 7
masks of the main experiment at 1.12, 2 and 4 cpd); :func:`compare_frequencies` answers it from the
pooled normalised points (:func:`analysis.masking_fit.pooled_masking_points`: each staircase
normalised by the CSF at its own frequency, means over sessions then participants, with their SE).

Fits.  Eq. (7) per frequency (its own gain ``k1 * k2**s``, ``s`` and ``b``: the "separate" model,
``3 M`` parameters for ``M`` frequencies), and one curve for all points (the "common" model, 3
parameters: the pooled fit ``jndlab fit`` writes), both weighted least squares in log10 normalised
threshold with the weights of :func:`analysis.masking_fit.fit_masking` (``1 / se``).  Each
frequency's fit starts from the common curve, so its residual sum of squares is never above the
common curve's on its points.

The test: the extra-sum-of-squares F test of the nested models,
``F = ((RSS_common - RSS_separate) / (3 M - 3)) / (RSS_separate / (N - 3 M))`` on ``(3 M - 3,
N - 3 M)`` degrees of freedom, ``N`` the number of points (21 for the protocol).  Why this test:

- the two questions "one curve or one per frequency" are nested models of the same data, and the
  normalised log thresholds are close to Gaussian (QUEST's posterior in log units, averaged over
  sessions and participants), which is what the F test assumes;
- it estimates the error level from the separate fits' residuals instead of trusting the points'
  standard errors, which rest on 5 participants (the SE of a mean of 5 has itself about 35 %
  relative error): the SEs enter only as relative weights.  A likelihood-ratio chi-square test
  would take them at face value;
- comparing per-frequency bootstrap intervals by their overlap is not a test (its error rate
  depends on the number of frequencies and on how the intervals are correlated), and the
  parametric bootstrap of ``jndlab fit`` simulates the *common* model, so its intervals cannot say
  whether the curves differ.
Eq. (7) is non-linear in its parameters, so the F distribution is an approximation (exact for
linear models); its false-positive rate on simulated panels where the curves are the same by
construction is measured by ``benchmarks/bench_masking_frequencies.py``: 1 of 40 panels of 5
observers x 4 sessions (2.5 %, Clopper-Pearson 95 % 0.1-13 %; target 5 %).

The verdict: the curves agree when ``p > alpha`` (0.05): the data show no difference between the
frequencies' normalised curves, which is all a test can say (not that they are equal).

Each frequency's gain is reported twice.  Its own curve's gain is poorly determined on its own: with
7 points, the gain trades off against ``s`` and ``b`` (on simulated panels of the paper's model
the per-frequency gains spread over 0.43-0.81 around the true 0.689, 5 observers x 4 sessions).
So the line also gives the gain of the common curve's shape refitted to that frequency alone
(``s`` and ``b`` held at the common fit's, one parameter): the horizontal position of that
frequency's curve, directly comparable between frequencies.  Both have an approximate 95 %
interval from the linearised fit (``t`` quantile with ``n - k`` degrees of freedom on ``ln gain``,
``k`` the parameters fitted, the Gauss-Newton SE of :mod:`analysis.fit_se`; none when a parameter ends
on its bound): descriptions of the curves,
not a second test.

Frequencies are grouped by the conditions' mean achieved frequency rounded to 0.01 cpd (the
precision of the condition ids; achieved and commanded frequencies differ by less than 1e-9
relative).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats
from scipy.optimize import least_squares

from jnd.perception import masking_formula

from .csf_fit import weights
from .fit_se import masking_log_se
from .masking_fit import MaskingFit, fit_masking

#: Significance level of the verdict.
ALPHA = 0.05
#: Parameters of Eq. (7) fitted per curve (gain, s, b).
N_PARAMS = 3


@dataclass(frozen=True, eq=False)
class FrequencyCurve:
    """Eq. (7) fitted to one frequency's normalised points.

    Attributes
    ----------
    frequency_cpd : float, cycles per degree
    fit : MaskingFit
    gain_ci95 : (float, float) or None
        Approximate 95 % interval of the gain ``k1 * k2**s`` of its own curve (module docstring).
    gain_common_shape, gain_common_shape_ci95 : float, (float, float) or None
        The gain with ``s`` and ``b`` held at the common curve's, and its approximate 95 % interval.
    rss : float
        Weighted residual sum of squares of this frequency's points under its own curve.
    rss_common : float
        The same points under the common curve.
    """

    frequency_cpd: float
    fit: MaskingFit
    gain_ci95: tuple | None
    gain_common_shape: float
    gain_common_shape_ci95: tuple | None
    rss: float
    rss_common: float

    @property
    def n_points(self) -> int:
        return int(self.fit.mask_norm.size)


@dataclass(frozen=True, eq=False)
class MaskingFrequencies:
    """The per-frequency and common fits and the F test (module docstring)."""

    curves: tuple
    common: MaskingFit
    rss_common: float
    rss_separate: float
    df_num: int
    df_den: int
    f_statistic: float
    p_value: float
    alpha: float = ALPHA

    @property
    def agree(self) -> bool:
        """No evidence that the normalised curves differ between frequencies (``p > alpha``)."""
        return bool(self.p_value > self.alpha)

    @property
    def verdict(self) -> str:
        stat = f"F({self.df_num}, {self.df_den}) = {self.f_statistic:.2f}, p = {self.p_value:.3g}"
        if self.agree:
            return f"the normalised masking curves agree across frequencies ({stat} > {self.alpha:g}; the paper found them the same)"
        return f"the normalised masking curves DIFFER between frequencies ({stat} <= {self.alpha:g}; the paper found them the same)"

    def lines(self) -> list[str]:
        """The summary lines ``jndlab fit`` prints: one per frequency, the common curve, the verdict."""
        out = []
        def ci(iv):
            if not iv:
                return ""
            return " [95 % ~undetermined]" if iv[1] > 10 * iv[0] else f" [95 % ~{iv[0]:.3f}, {iv[1]:.3f}]"

        for c in self.curves:
            m = c.fit.masking
            out.append(f"  {c.frequency_cpd:5.2f} cpd: k1*k2^s = {c.gain_common_shape:.4f}{ci(c.gain_common_shape_ci95)} "
                       f"with the common s, b; own curve k1*k2^s = {c.fit.gain:.4f}{ci(c.gain_ci95)}, s = {m.s:.3f}, "
                       f"b = {m.b:.3f} ({c.n_points} points, rms {c.fit.rms_residual:.3f} log10)")
        m = self.common.masking
        out.append(f"  common: k1*k2^s = {self.common.gain:.4f}, s = {m.s:.3f}, b = {m.b:.3f} "
                   f"({self.common.mask_norm.size} points)")
        out.append(f"  {self.verdict}")
        return out

    def to_dict(self) -> dict:
        """Plain JSON/TOML values: per-frequency lists, the common curve, the test."""
        cs = self.curves
        return {
            "frequency_cpd": [c.frequency_cpd for c in cs],
            "gain_k1_k2s": [c.fit.gain for c in cs],
            "gain_ci95_lower": [c.gain_ci95[0] if c.gain_ci95 else float("nan") for c in cs],
            "gain_ci95_upper": [c.gain_ci95[1] if c.gain_ci95 else float("nan") for c in cs],
            "gain_common_shape": [c.gain_common_shape for c in cs],
            "gain_common_shape_ci95_lower": [c.gain_common_shape_ci95[0] if c.gain_common_shape_ci95 else float("nan")
                                             for c in cs],
            "gain_common_shape_ci95_upper": [c.gain_common_shape_ci95[1] if c.gain_common_shape_ci95 else float("nan")
                                             for c in cs],
            "s": [c.fit.masking.s for c in cs],
            "b": [c.fit.masking.b for c in cs],
            "n_points": [c.n_points for c in cs],
            "rms_residual_log10": [c.fit.rms_residual for c in cs],
            "common_gain_k1_k2s": self.common.gain,
            "common_s": self.common.masking.s,
            "common_b": self.common.masking.b,
            "test": "extra-sum-of-squares F test, one common Eq. 7 curve against one per frequency, weighted least "
                    "squares in log10 normalised threshold (analysis/masking_frequencies.py)",
            "rss_common": self.rss_common,
            "rss_separate": self.rss_separate,
            "df_num": self.df_num,
            "df_den": self.df_den,
            "f_statistic": self.f_statistic,
            "p_value": self.p_value,
            "alpha": self.alpha,
            "agree": self.agree,
            "verdict": self.verdict,
        }


def _t_interval(gain: float, ln_se: float, dof: int):
    if dof < 1 or not np.isfinite(ln_se):
        return None
    half = float(stats.t.ppf(0.975, dof)) * ln_se
    return float(gain * np.exp(-half)), float(gain * np.exp(half))


def gain_with_shape(mask_norm, log10_threshold_norm, se, *, s: float, b: float, start_gain: float):
    """The gain of Eq. (7) with ``s`` and ``b`` fixed, weighted least squares in log10; with its approximate 95 % interval.

    Returns
    -------
    (gain, (lower, upper) or None)
    """
    c = np.asarray(mask_norm, float)
    y = np.asarray(log10_threshold_norm, float)
    w = weights(np.asarray(se, float), y.size)
    lo, hi = np.log(1e-4), np.log(1e3)  # the search box of analysis.masking_fit
    res = least_squares(lambda th: w * (np.log10(masking_formula(c, np.exp(th[0]), 1.0, s, b)) - y),
                        [np.clip(np.log(start_gain), lo, hi)], method="trf", bounds=([lo], [hi]))
    g = float(np.exp(res.x[0]))
    if res.active_mask[0] != 0:
        return g, None
    dof = y.size - 1
    jtj = float(res.jac[:, 0] @ res.jac[:, 0])
    ln_se = float(np.sqrt(2.0 * res.cost / dof / jtj)) if dof >= 1 and jtj > 0 else float("nan")
    return g, _t_interval(g, ln_se, dof)


def _rss(fit: MaskingFit, mask_norm, log10_threshold_norm, w) -> float:
    r = w * (np.log10(fit.masking(mask_norm)) - log10_threshold_norm)
    return float(r @ r)


def compare_frequencies(points: pd.DataFrame, *, alpha: float = ALPHA) -> MaskingFrequencies | None:
    """Fit Eq. (7) per frequency and in common to pooled normalised points, and test whether they agree.

    Parameters
    ----------
    points : DataFrame
        :func:`analysis.masking_fit.pooled_masking_points`: columns ``frequency_cpd`` (cpd),
        ``mask_norm``, ``log10_threshold_norm`` and ``se`` (log10 units), one row per condition.
    alpha : float
        Significance level of the verdict.

    Returns
    -------
    MaskingFrequencies, or None
        None when the points do not allow the test: fewer than 2 frequencies with at least
        :data:`N_PARAMS` points each, or no residual degree of freedom left for the separate fits.
        A frequency with fewer than :data:`N_PARAMS` points (no curve of its own) is left out of the
        test and of the common fit here (``jndlab fit``'s pooled curve still uses it).
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha={alpha!r}: must be in (0, 1)")
    if points.empty or "frequency_cpd" not in points:
        return None
    pts = points.assign(group=np.round(points["frequency_cpd"].to_numpy(float), 2))
    groups = [(f, g) for f, g in pts.groupby("group", sort=True) if len(g) >= N_PARAMS]
    n = sum(len(g) for _, g in groups)
    n_sep = N_PARAMS * len(groups)
    if len(groups) < 2 or n - n_sep < 1:
        return None
    used = pd.concat([g for _, g in groups])
    common = fit_masking(used["mask_norm"], used["log10_threshold_norm"], used["se"])
    curves = []
    for f, g in groups:
        c, y = g["mask_norm"].to_numpy(float), g["log10_threshold_norm"].to_numpy(float)
        w = weights(g["se"].to_numpy(float), len(g))
        fit = fit_masking(c, y, g["se"], start=common.masking)
        rss, rss_c = _rss(fit, c, y, w), _rss(common, c, y, w)
        ci = None
        if not fit.at_bound:  # Gauss-Newton SE of ln gain (analysis.fit_se, the intervals' own delta method)
            m = fit.masking
            ln_se = masking_log_se([[fit.gain, m.s, m.b]], c[None], y[None], g["se"].to_numpy(float)[None],
                                   at_mask_norm=c)["gain"][0]
            ci = _t_interval(fit.gain, float(ln_se), len(g) - N_PARAMS)
        g_shape, ci_shape = gain_with_shape(c, y, g["se"], s=common.masking.s, b=common.masking.b,
                                            start_gain=common.gain)
        curves.append(FrequencyCurve(float(f), fit, ci, g_shape, ci_shape, rss, rss_c))
    rss_common = sum(c.rss_common for c in curves)
    rss_separate = sum(min(c.rss, c.rss_common) for c in curves)
    df_num, df_den = n_sep - N_PARAMS, n - n_sep
    if rss_separate <= 0.0:
        f_stat = float("inf") if rss_common > 0 else 0.0
    else:
        f_stat = max(0.0, (rss_common - rss_separate) / df_num) / (rss_separate / df_den)
    p = float(stats.f.sf(f_stat, df_num, df_den)) if np.isfinite(f_stat) else 0.0
    return MaskingFrequencies(curves=tuple(curves), common=common, rss_common=float(rss_common),
                              rss_separate=float(rss_separate), df_num=int(df_num), df_den=int(df_den),
                              f_statistic=float(f_stat), p_value=p, alpha=float(alpha))
