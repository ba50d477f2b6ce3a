"""Figures like the paper's Fig. 5 (CSF), Fig. 7 (masking) and the psychometric fit.

Each function returns a :class:`matplotlib.figure.Figure` built with the object-oriented API (no
pyplot state, no display needed); the caller saves it (PNG and PDF).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .fit import BAND_FREQUENCIES_CPD, BAND_MASK_NORM, FitResult, _slope_data
from .slope_fit import _p_yes


def fig_csf(result: FitResult) -> Figure:
    """Fig. 5: left, mean sensitivity per participant; right, the pooled means and the fitted CSF."""
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    left, right = fig.subplots(1, 2, sharey=True)
    pts = result.csf_points
    for p, g in pts.groupby("participant"):
        g = g.sort_values("frequency_cpd")
        left.plot(g["frequency_cpd"], 10 ** g["log10_sensitivity"], "o-", ms=4, label=f"participant {p}")
    f = np.geomspace(0.8, 25, 200)
    band = result.band("csf")
    if band is not None:
        right.fill_between(BAND_FREQUENCIES_CPD, band[0], band[1], color="C0", alpha=0.2,
                           label="95 % (parametric bootstrap)")
    pooled = result.csf
    right.errorbar(pooled.frequency_cpd, 10**pooled.log10_sensitivity,
                   yerr=[10**pooled.log10_sensitivity * (1 - 10 ** -pooled.se),
                         10**pooled.log10_sensitivity * (10**pooled.se - 1)],
                   fmt="ko", ms=4, capsize=2, label="measurements")
    c = result.model.csf
    right.plot(f, c(f), "C0-", label=f"fit: a={c.a:.2f}, f0={c.f0:.4f}, p={c.p:.3f}")
    for ax, title in ((left, "per participant"), (right, "pooled")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("Frequency (cpd)")
        ax.set_title(title)
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
    left.set_ylabel("Sensitivity (1/threshold)")
    return fig


def fig_masking(result: FitResult) -> Figure:
    """Fig. 7: normalised threshold against normalised mask contrast, per participant and pooled with the fit."""
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    left, right = fig.subplots(1, 2, sharey=True)
    pts = result.masking_points
    for p, g in pts.groupby("participant"):
        g = g.sort_values("mask_norm")
        left.plot(g["mask_norm"], 10 ** g["log10_threshold_norm"], "o-", ms=4, label=f"participant {p}")
    c = np.linspace(0.05, 4.5, 200)
    band = result.band("masking")
    if band is not None:
        right.fill_between(BAND_MASK_NORM, band[0], band[1], color="C1", alpha=0.2,
                           label="95 % (parametric bootstrap)")
    if result.masking is not None:
        m = result.masking
        y = 10**m.log10_threshold_norm
        right.errorbar(m.mask_norm, y, yerr=[y * (1 - 10 ** -m.se), y * (10**m.se - 1)], fmt="ko", ms=4, capsize=2,
                       label="measurements")
        mk = result.model.masking
        right.plot(c, mk(c), "C1-", label=f"fit: k1·k2^s={mk.gain:.3f}, s={mk.s:.2f}, b={mk.b:.2f}")
    for ax, title in ((left, "per participant"), (right, "pooled")):
        ax.set_xlim(0, 4.5)
        ax.set_ylim(0, None)
        ax.set_xlabel("normalized mask contrast")
        ax.set_title(title)
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
    left.set_ylabel("normalized threshold")
    return fig


def fig_masking_frequencies(result: FitResult) -> Figure:
    """The preliminary check of §3.3.2: normalised threshold against normalised mask, one colour per frequency.

    Pooled points (normalised by the CSF at each frequency) with their SE, each frequency's own
    Eq. (7) fit (dashed) and the common curve (black); the title gives the F test
    (:mod:`analysis.masking_frequencies`).
    """
    mf = result.masking_frequencies
    fig = Figure(figsize=(5.8, 4.4), layout="constrained")
    ax = fig.subplots()
    c = np.linspace(0.05, 4.5, 200)
    for k, curve in enumerate(mf.curves):
        m = curve.fit
        y = 10**m.log10_threshold_norm
        colour = f"C{k}"
        ax.errorbar(m.mask_norm, y, yerr=[y * (1 - 10 ** -m.se), y * (10**m.se - 1)], fmt="o", color=colour, ms=4,
                    capsize=2, label=f"{curve.frequency_cpd:g} cpd: k1·k2^s = {m.gain:.3f}")
        ax.plot(c, m.masking(c), "--", color=colour, lw=1)
    ax.plot(c, mf.common.masking(c), "k-", lw=1.5, label=f"common: k1·k2^s = {mf.common.gain:.3f}")
    ax.set_title(f"{'agree' if mf.agree else 'differ'}: F({mf.df_num}, {mf.df_den}) = {mf.f_statistic:.2f}, "
                 f"p = {mf.p_value:.3g}", fontsize=9)
    ax.set_xlim(0, 4.5)
    ax.set_ylim(0, None)
    ax.set_xlabel("normalized mask contrast")
    ax.set_ylabel("normalized threshold")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return fig


def fig_psychometric(result: FitResult) -> Figure:
    """Proportion of "yes" against log10 contrast relative to each condition's fitted threshold."""
    fig = Figure(figsize=(5.5, 4.2), layout="constrained")
    ax = fig.subplots()
    data = _slope_data(result.folder) if result.folder is not None else None
    if data is not None and result.slope is not None:
        x, r, g = data
        rel = x - result.slope.thresholds[g]
        edges = np.arange(-1.0, 1.0001, 0.1)
        idx = np.digitize(rel, edges)
        centres, props, counts = [], [], []
        for k in range(1, edges.size):
            sel = idx == k
            if sel.sum() >= 5:
                centres.append(rel[sel].mean())
                props.append(r[sel].mean())
                counts.append(sel.sum())
        counts = np.asarray(counts)
        if counts.size:
            ax.scatter(centres, props, s=10 + 90 * counts / counts.max(), color="k", alpha=0.7,
                       label="trials (area ∝ count)")
        u = np.linspace(-1, 1, 300)
        s = result.slope
        p_ml, _ = _p_yes(u, 0.0, s.beta, s.gamma, s.lapse)
        ax.plot(u, p_ml, "C2--", label=f"ML fit, β = {s.beta:.2f}")
        beta = result.model.psychometric.beta
        if abs(beta - s.beta) > 1e-9:
            p_c, _ = _p_yes(u, 0.0, beta, s.gamma, s.lapse)
            ax.plot(u, p_c, "C2-", label=f"bias-corrected, β = {beta:.2f}")
        ax.set_title(f"{s.n_trials} trials, {s.n_groups} thresholds, γ = {s.gamma:.3f}, λ = {s.lapse:.3f}", fontsize=9)
    ax.set_xlabel("log10 contrast − log10 threshold of the condition")
    ax.set_ylabel('proportion "yes"')
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def all_figures(result: FitResult) -> dict[str, Figure]:
    """``{"fig5_csf": ..., "fig7_masking": ..., "psychometric": ...}``, and ``"masking_frequencies"`` with masking
    at several frequencies."""
    figs = {"fig5_csf": fig_csf(result), "psychometric": fig_psychometric(result)}
    if result.masking is not None:
        figs["fig7_masking"] = fig_masking(result)
    if result.masking_frequencies is not None:
        figs["masking_frequencies"] = fig_masking_frequencies(result)
    return figs
