"""One QUEST staircase (Watson & Pelli 1983) with Psychtoolbox's semantics, in log10 intensity.

Psychtoolbox function -> method: QuestCreate -> :class:`Quest`, QuestUpdate -> :meth:`Quest.update`,
QuestQuantile -> :meth:`Quest.quantile`, QuestMean -> :meth:`Quest.mean`, QuestSd -> :meth:`Quest.sd`,
QuestMode -> :meth:`Quest.mode`, QuestPdf -> :meth:`Quest.pdf_at`, QuestP -> :meth:`Quest.p_yes`,
QuestRecompute -> :meth:`Quest.recompute`, QuestBetaAnalysis -> :func:`quest.beta_analysis`.

Where we depart from Psychtoolbox, on purpose:

- Invalid input is an error, never a silent fix: ``gamma >= p_threshold`` (Psychtoolbox resets
  gamma to 0.5 with a warning), a response other than 0/1/bool, a NaN intensity.
- The intensity recorded for a trial is the one the likelihood used: an intensity off the grid is
  clamped onto its end (as Psychtoolbox's likelihood does) and the clamped value is recorded
  (Psychtoolbox records the raw one), so that replaying the record rebuilds the same pdf.
- Replay (and :meth:`Quest.recompute`) repeats the live updates, normalising after every trial;
  Psychtoolbox's QuestRecompute normalises every 100 trials, which differs in the last bits.
- :meth:`Quest.quantile` interpolates only over grid points that carry probability.  Psychtoolbox
  also keeps the first grid point when its probability is 0, which is the same answer whenever the
  pdf is positive there (the usual case: a Gaussian prior) and a spurious one when the mass has
  collapsed onto a few points.
- :meth:`Quest.sd` clips a rounding-negative variance to 0 (Psychtoolbox would return a complex
  number).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import replace
from typing import Iterable, Literal

import numpy as np

from checks import real
from quest.grid import grid_step, likelihood, warn_clamped
from quest.params import QuestParams

#: Placement rules of :meth:`Quest.next_intensity`: Pelli 1987 (quantile, Psychtoolbox's
#: favourite), King-Smith et al. 1994 (mean), Watson & Pelli 1983 (mode).
Method = Literal["quantile", "mean", "mode"]
METHODS: tuple[str, ...] = ("quantile", "mean", "mode")

#: Version of the dict written by :meth:`Quest.to_dict`.
SCHEMA_VERSION = 1


def check_response(response) -> int:
    """``response`` as 0 or 1; ValueError naming it unless it is 0, 1, True or False."""
    if isinstance(response, (bool, np.bool_)):
        return int(response)
    if isinstance(response, numbers.Integral) and response in (0, 1):
        return int(response)
    raise ValueError(f"response={response!r}: must be 0, 1, True or False")


def check_method(method) -> str:
    """``method`` if it is one of :data:`METHODS`, else a ValueError naming it."""
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method={method!r}: must be one of {', '.join(map(repr, METHODS))}")
    return method


class Quest:
    """A QUEST staircase: Gaussian prior on log10 threshold, Weibull likelihood, Bayesian updates.

    Parameters
    ----------
    t_guess : float, log10 intensity
        Prior guess of threshold.
    t_guess_sd : float, log10 units
        Prior standard deviation.
    p_threshold, beta, delta, gamma, grain, range, min_intensity, max_intensity
        See :class:`quest.QuestParams` (Psychtoolbox's QuestCreate arguments, plus hardware bounds
        that clamp :meth:`next_intensity`).

    Notes
    -----
    The psychometric function is ``p(x) = delta*gamma + (1-delta)*(1-(1-gamma)*exp(-10**(beta*(x +
    x_threshold))))`` with ``x`` the intensity minus the candidate threshold, tabulated on
    ``2*dim + 1`` points (twice the grid of candidates).  The pdf over the ``dim + 1`` candidates
    starts Gaussian and normalised, and is multiplied by the likelihood of each answer and
    normalised again after every trial.

    Examples
    --------
    >>> q = Quest(-1.5, 0.5, p_threshold=0.63, beta=3.6, delta=0.01, gamma=0.02)
    >>> x = q.next_intensity()
    >>> round(x, 3), q.update(x, True) == x
    (-1.497, True)
    >>> round(q.mean(), 3), round(q.sd(), 3)
    (-1.832, 0.348)
    """

    def __init__(
        self,
        t_guess: float,
        t_guess_sd: float,
        *,
        p_threshold: float,
        beta: float,
        delta: float,
        gamma: float,
        grain: float = 0.01,
        range: float | None = None,  # noqa: A002  (Psychtoolbox's name)
        min_intensity: float | None = None,
        max_intensity: float | None = None,
    ) -> None:
        self._setup(
            QuestParams(
                t_guess=t_guess,
                t_guess_sd=t_guess_sd,
                p_threshold=p_threshold,
                beta=beta,
                delta=delta,
                gamma=gamma,
                grain=grain,
                range=range,
                min_intensity=min_intensity,
                max_intensity=max_intensity,
            )
        )

    def _setup(self, params: QuestParams) -> None:
        self._params = params
        self._half = params.dim // 2
        # Offsets from t_guess of the candidate thresholds: integer steps times grain, as q.x.
        self._x = np.arange(-self._half, self._half + 1, dtype=float) * params.grain
        self._x.setflags(write=False)
        pdf = np.exp(-0.5 * (self._x / params.t_guess_sd) ** 2)
        self._pdf = pdf / pdf.sum()
        self._trials: list[tuple[float, int]] = []

    @classmethod
    def from_params(cls, params: QuestParams) -> Quest:
        """A fresh staircase (no trials) with these parameters."""
        if not isinstance(params, QuestParams):
            raise TypeError(f"params={params!r}: must be a quest.QuestParams")
        quest = cls.__new__(cls)
        quest._setup(params)
        return quest

    # ------------------------------------------------------------------ state
    @property
    def params(self) -> QuestParams:
        """The (frozen) parameters."""
        return self._params

    @property
    def intensities(self) -> np.ndarray:
        """(dim + 1,) float64, log10 intensity: the candidate thresholds ``t_guess + x``."""
        return self._params.t_guess + self._x

    @property
    def pdf(self) -> np.ndarray:
        """(dim + 1,) float64: the posterior over :attr:`intensities` (a copy; sums to 1)."""
        return self._pdf.copy()

    @property
    def x_threshold(self) -> float:
        """The table offset that puts ``p_threshold`` at threshold (QuestRecompute's xThreshold)."""
        return self._params.table.x_threshold

    @property
    def quantile_order(self) -> float:
        """Psychtoolbox's best quantile order for placement, from the ends of the table."""
        return self._params.table.quantile_order

    @property
    def trials(self) -> list[tuple[float, int]]:
        """``[(intensity_used, response), ...]`` in order: log10 intensity, 0 or 1 (a copy)."""
        return list(self._trials)

    @property
    def n_trials(self) -> int:
        """Number of trials so far."""
        return len(self._trials)

    # ------------------------------------------------------------------ update
    def update(self, intensity: float, response) -> float:
        """Add one trial: multiply the pdf by the likelihood of ``response`` and normalise.

        Parameters
        ----------
        intensity : float, log10 intensity
            The intensity actually tested.  Off the grid (more than ``dim/2`` steps from
            ``t_guess`` after rounding, ``+-inf`` included) it is clamped onto the grid's end with
            a :class:`quest.QuestRangeWarning`.
        response : 0, 1 or bool
            1 / True for "yes" (seen).

        Returns
        -------
        float, log10 intensity
            The intensity recorded (``intensity``, or the clamped end).

        Raises
        ------
        ValueError
            If ``response`` is not 0/1/bool, ``intensity`` is not a real number or is NaN, or the
            answer is impossible under the model (pdf zero everywhere; only with delta = 0 or
            gamma = 0).  The state is left unchanged.
        """
        r = check_response(response)
        value = real("intensity", intensity)
        if math.isnan(value):
            raise ValueError(f"intensity={intensity!r}: must not be NaN")
        p = self._params
        step, clamped = grid_step(value, t_guess=p.t_guess, grain=p.grain, half=self._half)
        used = value
        if clamped:
            used = float(p.t_guess + self._x[step + self._half])
            warn_clamped(
                value, used, p.t_guess + self._x[0], p.t_guess + self._x[-1], what="QUEST", stacklevel=2
            )
        pdf = self._pdf * likelihood(p.table, r, step, self._half)
        total = pdf.sum()
        if not total > 0:
            raise ValueError(
                f"response={r} at intensity={used!r} has probability 0 for every candidate "
                f"threshold (delta={p.delta!r}, gamma={p.gamma!r}); use delta > 0 and gamma > 0"
            )
        self._pdf = pdf / total
        self._trials.append((used, r))
        return used

    # ------------------------------------------------------------------ estimates
    def quantile(self, q: float | None = None) -> float:
        """Intensity at posterior quantile ``q`` (QuestQuantile).

        Parameters
        ----------
        q : float in [0, 1] or None
            Quantile order; ``None`` uses :attr:`quantile_order` (the placement rule).

        Returns
        -------
        float, log10 intensity
            Linear interpolation of the cumulative pdf over the grid points where it still grows
            (nonzero probability, above the sum's rounding, as Psychtoolbox's QuestQuantile); clamped
            to the first/last such point.  As in Psychtoolbox the cumulative
            sum up to and including a grid point is placed *at* that point, so the result sits
            about half a grain below the continuous quantile (the median of a symmetric pdf is
            ``centre - grain/2``).
        """
        if q is None:
            q = self.quantile_order
        q = real("q", q)
        if not 0 <= q <= 1:
            raise ValueError(f"q={q!r}: must be in [0, 1]")
        cdf = np.cumsum(self._pdf)
        # Psychtoolbox keeps the points where the cumulative sum still grows (``find(diff([-1 p]) > 0)``): a tail
        # point of nonzero pdf below the sum's rounding would otherwise carry q = 1 to the grid's end.
        keep = np.flatnonzero((self._pdf > 0) & (np.diff(cdf, prepend=-1.0) > 0))
        if keep.size == 1:
            return float(self._params.t_guess + self._x[keep[0]])
        return float(self._params.t_guess + np.interp(q * cdf[-1], cdf[keep], self._x[keep]))

    def interval(self, lo: float, hi: float) -> tuple[float, float]:
        """Credible interval: the intensities at posterior quantiles ``lo`` and ``hi``.

        Parameters
        ----------
        lo, hi : float, ``0 <= lo <= hi <= 1``
            E.g. 0.025 and 0.975 for a 95% interval.

        Returns
        -------
        (float, float), log10 intensity
        """
        lo_f, hi_f = real("lo", lo), real("hi", hi)
        if not 0 <= lo_f <= 1:
            raise ValueError(f"lo={lo!r}: must be in [0, 1]")
        if not 0 <= hi_f <= 1:
            raise ValueError(f"hi={hi!r}: must be in [0, 1]")
        if lo_f > hi_f:
            raise ValueError(f"lo={lo!r}: must be <= hi={hi!r}")
        return self.quantile(lo_f), self.quantile(hi_f)

    def mean(self) -> float:
        """Posterior mean of threshold (QuestMean), log10 intensity."""
        pdf = self._pdf
        return float(self._params.t_guess + np.sum(pdf * self._x) / np.sum(pdf))

    def sd(self) -> float:
        """Posterior standard deviation of threshold (QuestSd), log10 units."""
        pdf = self._pdf
        total = np.sum(pdf)
        var = np.sum(pdf * self._x**2) / total - (np.sum(pdf * self._x) / total) ** 2
        return float(math.sqrt(max(var, 0.0)))

    def mode(self) -> float:
        """Posterior mode of threshold (QuestMode: the first maximum), log10 intensity."""
        return float(self._params.t_guess + self._x[int(np.argmax(self._pdf))])

    def pdf_at(self, t: float) -> float:
        """Posterior probability of the grid point nearest ``t`` (QuestPdf; clamped to the grid)."""
        t = real("t", t)
        if math.isnan(t):
            raise ValueError(f"t={t!r}: must not be NaN")
        step, _ = grid_step(t, t_guess=self._params.t_guess, grain=self._params.grain, half=self._half)
        return float(self._pdf[step + self._half])

    def p_yes(self, x):
        """Probability of response 1 at ``x`` log10 units above threshold (QuestP).

        Parameters
        ----------
        x : float or (n,) float array, log10 units relative to threshold
            Clamped to the table, ``[-dim*grain, dim*grain]``.

        Returns
        -------
        float or (n,) float64, probability
        """
        table = self._params.table
        out = np.interp(np.asarray(x, dtype=float), table.x, table.p_yes)
        return float(out) if np.ndim(out) == 0 else out

    def next_intensity(self, method: Method = "quantile") -> float:
        """Suggested intensity of the next trial, clamped into the hardware bounds.

        Parameters
        ----------
        method : {"quantile", "mean", "mode"}
            Posterior quantile at :attr:`quantile_order` (Pelli 1987), mean (King-Smith 1994) or
            mode (Watson & Pelli 1983).

        Returns
        -------
        float, log10 intensity
        """
        method = check_method(method)
        x = {"quantile": self.quantile, "mean": self.mean, "mode": self.mode}[method]()
        lo, hi = self._params.min_intensity, self._params.max_intensity
        if lo is not None:
            x = max(x, lo)
        if hi is not None:
            x = min(x, hi)
        return float(x)

    # ------------------------------------------------------------------ replay and records
    @classmethod
    def replay(cls, trials: Iterable[tuple[float, int]], /, t_guess: float, t_guess_sd: float, **params) -> Quest:
        """Rebuild a staircase from logged ``(intensity, response)`` pairs.

        ``Quest.replay(q.trials, **q.params.to_dict())`` equals ``q`` exactly (bitwise-equal pdf):
        the same updates run in the same order.

        Parameters
        ----------
        trials : iterable of (float, 0/1/bool)
            Log10 intensities used and responses, in order.
        t_guess, t_guess_sd, **params
            As for :class:`Quest`.
        """
        quest = cls(t_guess, t_guess_sd, **params)
        quest._replay(trials)
        return quest

    def _replay(self, trials: Iterable[tuple[float, int]]) -> None:
        for k, trial in enumerate(trials):
            try:
                intensity, response = trial
            except (TypeError, ValueError):
                raise ValueError(f"trials[{k}]={trial!r}: must be an (intensity, response) pair") from None
            self.update(intensity, response)

    def recompute(self, **changes) -> Quest:
        """A new staircase with some parameters changed and the same trials replayed.

        What Psychtoolbox's QuestRecompute does after a field of ``q`` is edited, without editing
        anything: e.g. ``q.recompute(beta=2.5)``.
        """
        quest = Quest.from_params(replace(self._params, **changes))
        quest._replay(self._trials)
        return quest

    def to_dict(self) -> dict:
        """JSON-able record: ``{"schema_version", "type", "params", "trials": [[x, r], ...]}``."""
        return {
            "schema_version": SCHEMA_VERSION,
            "type": "quest.Quest",
            "params": self._params.to_dict(),
            "trials": [[x, r] for x, r in self._trials],
        }

    @classmethod
    def from_dict(cls, data: dict) -> Quest:
        """Rebuild from :meth:`to_dict`'s output by replaying its trials."""
        params, trials = record_parts(data, kind="Quest", version=SCHEMA_VERSION, body="params", pair="intensity")
        try:
            quest = cls.from_params(QuestParams(**params))
        except TypeError as exc:
            raise ValueError(f"params: {exc}") from None
        quest._replay(trials)
        return quest

    # ------------------------------------------------------------------ dunder
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Quest):
            return NotImplemented
        return (
            self._params == other._params
            and self._trials == other._trials
            and np.array_equal(self._pdf, other._pdf)
        )

    __hash__ = None  # mutable

    def __repr__(self) -> str:
        return (
            f"Quest(t_guess={self._params.t_guess!r}, t_guess_sd={self._params.t_guess_sd!r}, "
            f"n_trials={self.n_trials}, mean={self.mean():.4f}, sd={self.sd():.4f})"
        )


def record_parts(data, *, kind: str, version: int, body: str, pair: str) -> tuple[dict, list]:
    """``(data[body], data["trials"])`` of a record written by ``kind.to_dict``, its envelope checked.

    The envelope is ``{"schema_version": version, "type": "quest.<kind>", body: {...}, "trials": [...]}``
    (exactly these keys); ``pair`` names the first item of a trial in the message (``intensity``).
    """
    if not isinstance(data, dict):
        raise ValueError(f"data={data!r}: must be a dict written by {kind}.to_dict")
    if data.get("schema_version") != version:
        raise ValueError(f"schema_version={data.get('schema_version')!r}: must be {version}")
    if data.get("type") != f"quest.{kind}":
        raise ValueError(f"type={data.get('type')!r}: must be 'quest.{kind}'")
    expected = {"schema_version", "type", body, "trials"}
    if set(data) != expected:
        raise ValueError(f"keys={sorted(data)!r}: must be exactly {sorted(expected)!r}")
    inner, trials = data[body], data["trials"]
    if not isinstance(inner, dict):
        raise ValueError(f"{body}={inner!r}: must be a dict")
    if not isinstance(trials, list):
        raise ValueError(f"trials={trials!r}: must be a list of [{pair}, response] pairs")
    return inner, trials


__all__ = ["Quest", "Method", "METHODS", "SCHEMA_VERSION", "check_response", "check_method"]
