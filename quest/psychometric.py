"""The Yes/No Weibull of this project, with false-alarm and lapse rates (QUEST+ and the observer).

    p_yes = gamma + (1 - gamma - lapse) * (1 - exp(-(c / T)**beta))          (linear contrast)
          = 1 - lapse - (1 - gamma - lapse) * exp(-10**(beta * (x - t)))      (x = log10 c, t = log10 T)

It is the paper's ``p = 1 - exp(-(dc/T)**beta)`` (DESIGN.md) with a false-alarm rate ``gamma``
(the Yes rate at zero contrast) and a lapse rate ``lapse`` (1 - the Yes rate at high contrast),
and it is the ``questplus`` package's ``weibull`` (lower asymptote ``gamma``, lapse rate ``lapse``),
written with the same operations so that both tabulate the same numbers.

It is also QUEST's Weibull (:func:`quest.weibull.weibull_log10`) with QUEST's ``delta`` equal to
``lapse / (1 - gamma)`` and its threshold defined at ``p_threshold = p_yes(T)``
(:func:`p_yes_at_threshold`).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

#: Stimulus scales: ``log10`` (x = log10 contrast, thresholds in log10) or ``linear`` (contrast).
Scale = Literal["log10", "linear"]
SCALES: tuple[str, ...] = ("log10", "linear")


def p_yes(stimulus, *, threshold, slope, false_alarm_rate, lapse_rate, scale: Scale = "log10"):
    """Probability of a "yes" answer.

    Parameters
    ----------
    stimulus : float or array, log10 contrast (``scale="log10"``) or contrast (``"linear"``)
    threshold : float or array, same unit as ``stimulus``
        ``T`` (linear, > 0) or ``log10 T``.
    slope : float or array
        ``beta`` (> 0).
    false_alarm_rate : float or array, probability
        ``gamma``: the Yes rate at zero contrast.
    lapse_rate : float or array, probability
        ``lapse``: the upper asymptote is ``1 - lapse``.
    scale : {"log10", "linear"}

    Returns
    -------
    float64 array broadcast from the arguments, probability
    """
    x, t, b = np.asarray(stimulus, float), np.asarray(threshold, float), np.asarray(slope, float)
    g, d = np.asarray(false_alarm_rate, float), np.asarray(lapse_rate, float)
    with np.errstate(over="ignore"):  # 10**big = inf -> exp(-inf) = 0, the right limit
        if scale == "log10":
            return 1 - d - (1 - g - d) * np.exp(-(10 ** (b * (x - t))))
        if scale == "linear":
            return 1 - d - (1 - g - d) * np.exp(-((x / t) ** b))
    raise ValueError(f"scale={scale!r}: must be one of {', '.join(map(repr, SCALES))}")


def p_yes_at_threshold(*, false_alarm_rate: float, lapse_rate: float) -> float:
    """``p_yes`` at ``c = T``: ``gamma + (1 - gamma - lapse) * (1 - 1/e)``.

    The ``p_threshold`` to give :class:`quest.Quest` so that its threshold is this ``T``.
    """
    return float(false_alarm_rate + (1 - false_alarm_rate - lapse_rate) * (1 - np.exp(-1.0)))
