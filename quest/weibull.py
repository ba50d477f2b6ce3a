"""QUEST's Weibull psychometric function in log10 intensity and its tabulation.

Psychtoolbox (QuestRecompute.m) tabulates

    p(x) = delta*gamma + (1 - delta) * (1 - (1 - gamma) * exp(-10**(beta * (x + x_threshold))))

on ``x = (-dim..dim) * grain``, x being log10 intensity *relative to threshold*.  The offset
``x_threshold`` is not solved in closed form: Psychtoolbox tabulates the unshifted function,
keeps the points where the table changes value, and interpolates linearly for the abscissa at
which the table reaches ``p_threshold``.  We do the same, so that ``p(0)`` differs from
``p_threshold`` by the same (grain-dependent, tiny) interpolation error as in Psychtoolbox.

The quantile order that makes QUEST's quantile placement most informative (Pelli 1987) depends
only on the two ends of the table; see :func:`best_quantile_order`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: MATLAB's ``eps`` (2**-52), which Psychtoolbox adds inside the logarithms of the quantile order.
MATLAB_EPS = float(np.finfo(np.float64).eps)


def weibull_log10(x, *, beta: float, delta: float, gamma: float):
    """Probability of response 1 ("yes") of QUEST's Weibull, threshold offset not applied.

    Parameters
    ----------
    x : float or (n,) float64 array, log10 intensity
        Abscissa; the function reaches ``delta*gamma + (1-delta)*(1-(1-gamma)/e)`` at ``x = 0``.
    beta : float
        Steepness (> 0).
    delta : float
        Fraction of trials on which the observer answers blindly (lapse), in [0, 1).
    gamma : float
        Probability of response 1 at ``x = -inf`` (the false-alarm rate in Yes/No), in [0, 1).

    Returns
    -------
    p : float or (n,) float64 array, probability
        ``delta*gamma + (1-delta)*(1-(1-gamma)*exp(-10**(beta*x)))``.  ``10**(beta*x)`` may
        overflow to ``inf`` far above threshold; ``exp(-inf) = 0`` is the right limit, so the
        overflow is not reported.
    """
    with np.errstate(over="ignore"):
        return delta * gamma + (1 - delta) * (1 - (1 - gamma) * np.exp(-(10.0 ** (beta * np.asarray(x, dtype=float)))))


def best_quantile_order(p_low: float, p_high: float) -> float:
    """Quantile order of the posterior that is the most informative next intensity.

    Psychtoolbox's rule (QuestRecompute.m, after Pelli 1987): with ``pL``, ``pH`` the lowest and
    highest tabulated probabilities of response 1 and ``h(p) = p*log(p + eps)``,
    ``pE = 1 / (1 + exp((h(pH) - h(pL) + h1(pH) - h1(pL)) / (pL - pH)))`` where
    ``h1(p) = (1 - p + eps) * log(1 - p + eps)``, and the order is ``(pE - pL) / (pH - pL)``.
    For 2AFC (pL = 0.5, pH = 1) this is 0.6; for an ideal Yes/No observer (pL = 0, pH = 1) 0.5.

    Parameters
    ----------
    p_low, p_high : float, probability
        The first and last values of the tabulated psychometric function, ``p_low < p_high``.

    Returns
    -------
    float
        The quantile order, in (0, 1).
    """
    eps = MATLAB_EPS
    pl, ph = float(p_low), float(p_high)
    pe = (
        ph * np.log(ph + eps)
        - pl * np.log(pl + eps)
        + (1 - ph + eps) * np.log(1 - ph + eps)
        - (1 - pl + eps) * np.log(1 - pl + eps)
    )
    pe = 1 / (1 + np.exp(pe / (pl - ph)))
    return float((pe - pl) / (ph - pl))


@dataclass(frozen=True, eq=False)
class PsychometricTable:
    """The tabulated psychometric function QUEST multiplies into its pdf.

    Attributes
    ----------
    x : (2*dim + 1,) float64, log10 intensity relative to threshold
        ``(-dim..dim) * grain``: twice the width of the prior's grid.
    p_yes : (2*dim + 1,) float64, probability
        Probability of response 1 at ``x`` (the offset ``x_threshold`` applied).
    p_no : (2*dim + 1,) float64, probability
        ``1 - p_yes``.
    x_threshold : float, log10 units
        The offset that puts ``p_threshold`` at ``x = 0`` (found by table interpolation).
    quantile_order : float
        :func:`best_quantile_order` of the table's ends.
    """

    x: np.ndarray
    p_yes: np.ndarray
    p_no: np.ndarray
    x_threshold: float
    quantile_order: float


def psychometric_table(
    *, p_threshold: float, beta: float, delta: float, gamma: float, grain: float, dim: int
) -> PsychometricTable:
    """Tabulate QUEST's Weibull with its threshold offset, as QuestRecompute does.

    Parameters
    ----------
    p_threshold : float, probability
        Probability of response 1 that defines threshold.
    beta, delta, gamma : float
        See :func:`weibull_log10`.
    grain : float, log10 units
        Table step.
    dim : int
        Even number of steps of the prior's grid; the table has ``2*dim + 1`` points.

    Returns
    -------
    PsychometricTable

    Raises
    ------
    ValueError
        If ``p_threshold`` lies outside the tabulated range of the function (it must lie between
        the false-alarm rate ``gamma`` and the upper asymptote ``delta*gamma + 1 - delta``), or the
        table has fewer than two distinct values.
    """
    x = np.arange(-dim, dim + 1, dtype=float) * grain
    base = weibull_log10(x, beta=beta, delta=delta, gamma=gamma)
    lo, hi = float(min(base[0], base[-1])), float(max(base[0], base[-1]))
    if not (lo <= p_threshold <= hi):
        raise ValueError(
            f"p_threshold={p_threshold!r}: must lie inside the psychometric function's range "
            f"[{lo:.6g}, {hi:.6g}] given gamma={gamma!r}, delta={delta!r} "
            f"(above the false-alarm rate gamma, below the upper asymptote delta*gamma + 1 - delta)"
        )
    # Points where the table changes value (Psychtoolbox: index=find(diff(p2))): the first point
    # of every step, so that the interpolation below sees a strictly increasing abscissa.
    changes = np.flatnonzero(np.diff(base))
    if changes.size < 2:
        raise ValueError(
            f"grain={grain!r}, beta={beta!r}: the tabulated psychometric function has only "
            f"{changes.size} strictly monotonic point(s); use a finer grain or a larger beta"
        )
    ps, xs = base[changes], x[changes]
    if not (ps[0] <= p_threshold <= ps[-1]):
        raise ValueError(
            f"p_threshold={p_threshold!r}: the tabulated psychometric function never reaches it "
            f"(its strictly monotonic part spans [{ps[0]:.6g}, {ps[-1]:.6g}]); "
            f"use a finer grain or a p_threshold further from the asymptotes"
        )
    x_threshold = float(np.interp(p_threshold, ps, xs))
    p_yes = weibull_log10(x + x_threshold, beta=beta, delta=delta, gamma=gamma)
    p_no = 1 - p_yes
    for arr in (x, p_yes, p_no):
        arr.setflags(write=False)
    return PsychometricTable(
        x=x,
        p_yes=p_yes,
        p_no=p_no,
        x_threshold=x_threshold,
        quantile_order=best_quantile_order(p_yes[0], p_yes[-1]),
    )
