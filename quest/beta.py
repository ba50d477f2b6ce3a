"""Re-analysis of a QUEST run with beta free (Psychtoolbox's QuestBetaAnalysis).

For each beta in ``2**(i/4)``, ``i = 1..16`` (1.19 to 16), the run's trials are replayed on a
coarser grid (grain 0.02, 250 steps: range 5, centred on ``t_guess``), with the pdf left
unnormalised so that its total is the likelihood of that beta.  Each beta is then weighted by the
pdf at its own posterior-mean threshold, and the estimate is ``1 / mean(1/beta)`` (``1/beta`` is
closer to normal than the long-tailed beta), reported with the SD of beta.

QUEST-placed trials barely constrain beta (Psychtoolbox's own warning, DESIGN.md): use
:class:`quest.QuestPlus`, or constant stimuli, to measure it.

Departure from Psychtoolbox: its unnormalised pdfs underflow after about 1000 trials (it then
drops betas "because they had zero probability").  We divide all 16 pdfs by one common factor after
every trial, which leaves every ratio, hence every result, unchanged up to rounding and never
underflows as a whole; a beta is omitted only if its likelihood is 0 or below ~1e-308 of the most
likely beta's (its weight would round to 0 anyway).  And the trials enter with the intensities the
run recorded: a trial that was off the run's grid enters at the clamped value, where Psychtoolbox
(which records the raw intensity) re-clamps the raw one onto the re-analysis grid.  The two agree
unless the run's grid is narrower than the re-analysis grid and trials fell off it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from checks import real
from quest.grid import grid_step, likelihood, warn_clamped
from quest.quest import Quest

#: Psychtoolbox's beta grid: ``2**(i/4)`` for ``i = 1..16``.
BETA_GRID: tuple[float, ...] = tuple(2 ** (i / 4) for i in range(1, 17))


@dataclass(frozen=True)
class BetaAnalysis:
    """Result of :func:`beta_analysis`.

    Attributes
    ----------
    beta : float
        ``1 / mean(1/beta)`` under the beta weights (Psychtoolbox's ``betaEstimate``).
    beta_sd : float
        SD of beta under the weights (the spread Psychtoolbox prints).
    beta_mean : float
        Mean of beta under the weights.
    inverse_beta_sd : float
        SD of ``1/beta`` under the weights.
    threshold : float, log10 intensity
        Posterior-mean threshold at the most probable (threshold, beta) pair.
    threshold_sd : float, log10 units
        Posterior SD of threshold at that beta.
    betas : tuple of float
        The betas kept (nonzero likelihood).
    weights : tuple of float
        Their normalised weights (sum 1).
    omitted_betas : tuple of float
        Betas dropped because the answers have probability 0 under them (or below ~1e-308 of
        the most likely beta's).
    """

    beta: float
    beta_sd: float
    beta_mean: float
    inverse_beta_sd: float
    threshold: float
    threshold_sd: float
    betas: tuple[float, ...]
    weights: tuple[float, ...]
    omitted_betas: tuple[float, ...]


def _weighted_sd(values: np.ndarray, weights: np.ndarray) -> float:
    total = weights.sum()
    var = np.sum(weights * values**2) / total - (np.sum(weights * values) / total) ** 2
    return float(math.sqrt(max(float(var), 0.0)))


def beta_analysis(quest: Quest, *, grain: float = 0.02, range: float = 5.0) -> BetaAnalysis:  # noqa: A002
    """Refit the run's trials with beta free over :data:`BETA_GRID` (QuestBetaAnalysis).

    Parameters
    ----------
    quest : Quest
        The run; its prior (``t_guess``, ``t_guess_sd``), ``p_threshold``, ``delta``, ``gamma`` and
        trials are used, its beta, grain and range are not.
    grain : float, log10 units
        Grid step of the re-analysis (Psychtoolbox: 0.02).
    range : float, log10 units
        Grid width of the re-analysis (Psychtoolbox: 250 steps of 0.02, i.e. 5).  Trials off
        this grid are clamped onto it with a :class:`quest.QuestRangeWarning`.

    Returns
    -------
    BetaAnalysis

    Raises
    ------
    ValueError
        If the answers have probability 0 under every beta (only possible with delta = 0).
    """
    if not isinstance(quest, Quest):
        raise TypeError(f"quest={quest!r}: must be a quest.Quest")
    grain = real("grain", grain, finite=True)
    range_ = real("range", range, finite=True)
    base = replace(quest.params, grain=grain, range=range_, min_intensity=None, max_intensity=None)
    params = [replace(base, beta=b) for b in BETA_GRID]
    t_guess, half = base.t_guess, base.dim // 2
    x = np.arange(-half, half + 1, dtype=float) * grain
    prior = np.exp(-0.5 * (x / base.t_guess_sd) ** 2)
    pdfs = np.tile(prior / prior.sum(), (len(BETA_GRID), 1))
    for intensity, response in quest.trials:
        step, clamped = grid_step(intensity, t_guess=t_guess, grain=grain, half=half)
        if clamped:
            used = float(t_guess + x[step + half])
            warn_clamped(intensity, used, t_guess + x[0], t_guess + x[-1], what="beta-analysis", stacklevel=2)
        pdfs *= np.stack([likelihood(p.table, response, step, half) for p in params])
        top = pdfs.max()
        if not top > 0:
            raise ValueError(
                f"the {quest.n_trials} answers have probability 0 under every beta in "
                f"2**(i/4), i=1..16 (delta={base.delta!r}); use delta > 0"
            )
        pdfs /= top
    totals = pdfs.sum(axis=1)
    kept = np.flatnonzero(totals > 0)
    betas = np.array(BETA_GRID)[kept]
    pdfs = pdfs[kept]
    # Mean threshold for each beta, and the pdf at it (QuestMean, then QuestPdf).
    t2 = t_guess + np.sum(pdfs * x, axis=1) / pdfs.sum(axis=1)
    at = [grid_step(float(t), t_guess=t_guess, grain=grain, half=half)[0] + half for t in t2]
    p2 = pdfs[np.arange(len(kept)), at]
    # sum(p2) > 0: the zeros of a likelihood row lie at one end of the grid, so the support of the
    # most likely beta's pdf (whose maximum is 1 after the rescaling) is a run of grid points,
    # and the point nearest its mean lies inside it.
    best = int(np.argmax(p2))
    total = p2.sum()
    return BetaAnalysis(
        beta=float(1 / (np.sum(p2 / betas) / total)),
        beta_sd=_weighted_sd(betas, p2),
        beta_mean=float(np.sum(p2 * betas) / total),
        inverse_beta_sd=_weighted_sd(1 / betas, p2),
        threshold=float(t2[best]),
        threshold_sd=_weighted_sd(x, pdfs[best]),
        betas=tuple(float(b) for b in betas),
        weights=tuple(float(w) for w in p2 / total),
        omitted_betas=tuple(float(b) for b in np.delete(np.array(BETA_GRID), kept)),
    )
