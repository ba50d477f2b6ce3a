"""QUEST's grid of candidate thresholds: mapping a tested intensity onto it, and the likelihood row.

The grid is ``t_guess + (-dim/2..dim/2) * grain`` (``dim + 1`` points).  A tested intensity is
rounded to a whole number of grid steps from ``t_guess`` (MATLAB's ``round``: halves away from
zero), and the likelihood of each candidate threshold is the tabulated psychometric function at
``intensity - threshold``: a slice of the ``2*dim + 1`` table, which is why the table is twice the
prior's width.  An intensity more than ``dim/2`` steps from ``t_guess`` has no slice; Psychtoolbox
then uses the slice at the nearest end, i.e. it clamps the intensity onto the grid, and so do we,
with a :class:`QuestRangeWarning`.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from quest.weibull import PsychometricTable


class QuestRangeWarning(UserWarning):
    """A tested intensity was off QUEST's grid and was clamped onto its nearest end.

    The pdf is then inexact for that trial, as in Psychtoolbox ("Pdf will be inexact"); the
    clamped value is what the staircase records.  Frequent warnings mean the grid's ``range``
    (or ``t_guess``) is too narrow for this observer.
    """


def matlab_round(value: float) -> int:
    """Round to the nearest integer, halves away from zero (MATLAB's ``round``, not numpy's).

    Exact for any double: ``floor(v + 0.5)`` would round 0.49999999999999994 up.
    """
    a = abs(value)
    n = math.floor(a)
    if a - n >= 0.5:
        n += 1
    return int(math.copysign(n, value)) if n else 0


def grid_step(intensity: float, *, t_guess: float, grain: float, half: int) -> tuple[int, bool]:
    """Whole grid steps from ``t_guess`` to ``intensity``, clamped to ``[-half, half]``.

    Parameters
    ----------
    intensity : float, log10 intensity
        Not NaN; ``+-inf`` clamp to the ends.
    t_guess : float, log10 intensity
        Grid centre.
    grain : float, log10 units
        Grid step.
    half : int
        ``dim // 2``.

    Returns
    -------
    step : int
        In ``[-half, half]``.
    clamped : bool
        Whether ``intensity`` was more than ``half`` steps (after rounding) from ``t_guess``.
    """
    steps = (intensity - t_guess) / grain
    if not abs(steps) <= half + 1:  # also +-inf; rounding cannot bring it back
        return (half if steps > 0 else -half), True
    step = matlab_round(steps)
    if step > half:
        return half, True
    if step < -half:
        return -half, True
    return step, False


def likelihood(table: PsychometricTable, response: int, step: int, half: int) -> np.ndarray:
    """Likelihood of ``response`` at ``t_guess + step*grain`` for every candidate threshold.

    Candidate ``j`` (``0..dim``) is ``t_guess + (j - half)*grain``, so ``intensity - threshold``
    is ``(step - j + half)*grain``: table index ``step - j + 3*half``.

    Returns
    -------
    (dim + 1,) float64 view, probability
        Read-only; from the table's ``p_yes`` (response 1) or ``p_no`` (response 0).
    """
    row = table.p_yes if response else table.p_no
    return row[step + half : step + 3 * half + 1][::-1]


def warn_clamped(intensity: float, used: float, lo: float, hi: float, *, what: str, stacklevel: int) -> None:
    """Issue the :class:`QuestRangeWarning` for an intensity clamped onto a grid."""
    warnings.warn(
        f"intensity={intensity!r} is off the {what} grid [{lo:.4g}, {hi:.4g}] "
        f"(t_guess +- range/2); using {used!r} (recorded as the intensity used). "
        f"The pdf is inexact for this trial: increase range if thresholds out there are plausible.",
        QuestRangeWarning,
        stacklevel=stacklevel + 1,
    )
