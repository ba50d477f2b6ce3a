"""QUEST+ (Watson 2017) for the Yes/No Weibull: threshold, slope, false-alarm and lapse rates.

A posterior over a grid of (threshold, slope, false-alarm rate, lapse rate) and a grid of
stimuli; each trial goes to the stimulus that minimises the expected entropy of the next
posterior.  The psychometric function is :func:`quest.psychometric.p_yes` (the ``questplus``
package's ``weibull``), so on the same grids, prior and answers this class and
``questplus.QuestPlus(func="weibull", stim_scale=...)`` choose the same stimuli and reach the same
posterior (tested).  Natural logarithms; ties go to the first stimulus of the grid, as in
``questplus``.  A grid of one value fixes that parameter.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from quest.psychometric import SCALES, Scale, p_yes
from quest.quest import check_response, record_parts

#: Parameter axes of the posterior, in order.
PARAMETERS: tuple[str, ...] = ("threshold", "slope", "false_alarm_rate", "lapse_rate")
#: Version of the dict written by :meth:`QuestPlus.to_dict`.
SCHEMA_VERSION = 1
#: Largest (stimuli x parameter points) block evaluated at once by the entropy computation.
_BLOCK = 1 << 21


@dataclass(frozen=True)
class QuestPlusEstimate:
    """One number per parameter (posterior mean, mode or SD).

    Attributes
    ----------
    threshold : float, stimulus unit (log10 contrast or contrast)
    slope : float
    false_alarm_rate : float, probability
    lapse_rate : float, probability
    """

    threshold: float
    slope: float
    false_alarm_rate: float
    lapse_rate: float


def _grid(name: str, values, *, positive: bool = False, unit_interval: bool = False) -> np.ndarray:
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={values!r}: must be a 1-D sequence of real numbers") from None
    arr = np.atleast_1d(arr)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name}={values!r}: must be a non-empty 1-D sequence")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}={values!r}: must be finite")
    if np.unique(arr).size != arr.size:
        raise ValueError(f"{name}={values!r}: must not contain duplicates")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name}={values!r}: must be > 0")
    if unit_interval and np.any((arr < 0) | (arr >= 1)):
        raise ValueError(f"{name}={values!r}: must be in [0, 1)")
    arr.setflags(write=False)
    return arr


def _weights(name: str, values, size: int) -> np.ndarray:
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"prior[{name!r}]={values!r}: must be real numbers") from None
    if arr.shape != (size,):
        raise ValueError(f"prior[{name!r}]: shape {arr.shape} must be ({size},), one weight per grid value")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"prior[{name!r}]={values!r}: must be finite and >= 0")
    return arr


class QuestPlus:
    """QUEST+ over threshold, slope, false-alarm and lapse rates of the Yes/No Weibull.

    Parameters
    ----------
    stimuli : (S,) float sequence, log10 contrast (``scale="log10"``) or contrast (``"linear"``)
        The stimuli the run may test.
    thresholds : (T,) float sequence, same unit as ``stimuli``
        Candidate thresholds (> 0 when linear).
    slopes : (B,) float sequence
        Candidate betas (> 0).
    false_alarm_rates : (G,) float sequence, probability in [0, 1)
        Candidate Yes rates at zero contrast; one value fixes it.
    lapse_rates : (L,) float sequence, probability in [0, 1)
        Candidate lapse rates; one value fixes it.  ``max(G) + max(L)`` must be < 1.
    prior : None, dict or (T, B, G, L) array
        ``None``: uniform.  A dict maps some of ``"threshold"``, ``"slope"``,
        ``"false_alarm_rate"``, ``"lapse_rate"`` to 1-D weights over that grid (the prior is their
        product, uniform over the missing ones, as in ``questplus``).  An array gives the joint
        prior.  Weights are normalised.
    scale : {"log10", "linear"}
        How stimuli and thresholds are expressed (see :func:`quest.psychometric.p_yes`).
    """

    def __init__(
        self,
        stimuli: Iterable[float],
        *,
        thresholds: Iterable[float],
        slopes: Iterable[float],
        false_alarm_rates: Iterable[float],
        lapse_rates: Iterable[float],
        prior=None,
        scale: Scale = "log10",
    ) -> None:
        if not isinstance(scale, str) or scale not in SCALES:
            raise ValueError(f"scale={scale!r}: must be one of {', '.join(map(repr, SCALES))}")
        linear = scale == "linear"
        self._scale = scale
        self._stimuli = _grid("stimuli", stimuli)
        if linear and np.any(self._stimuli < 0):
            raise ValueError(f"stimuli={stimuli!r}: must be >= 0 with scale='linear'")
        self._grids = {
            "threshold": _grid("thresholds", thresholds, positive=linear),
            "slope": _grid("slopes", slopes, positive=True),
            "false_alarm_rate": _grid("false_alarm_rates", false_alarm_rates, unit_interval=True),
            "lapse_rate": _grid("lapse_rates", lapse_rates, unit_interval=True),
        }
        top = self._grids["false_alarm_rate"].max() + self._grids["lapse_rate"].max()
        if top >= 1:
            raise ValueError(
                f"false_alarm_rates={false_alarm_rates!r}, lapse_rates={lapse_rates!r}: "
                f"max false-alarm rate + max lapse rate must be < 1"
            )
        self._shape = tuple(g.size for g in self._grids.values())
        self._prior = self._make_prior(prior)
        self._prior.setflags(write=False)
        self._posterior = self._prior.copy()
        t, b, g, d = np.meshgrid(*self._grids.values(), indexing="ij", sparse=True)
        # (S, T*B*G*L): p_yes for every stimulus and parameter point.
        x = self._stimuli.reshape(-1, 1, 1, 1, 1)
        table = p_yes(x, threshold=t, slope=b, false_alarm_rate=g, lapse_rate=d, scale=scale)
        self._p_yes = np.ascontiguousarray(table.reshape(self._stimuli.size, -1))
        self._p_no = 1 - self._p_yes
        self._p_yes.setflags(write=False)
        self._p_no.setflags(write=False)
        self._trials: list[tuple[float, int]] = []

    def _make_prior(self, prior) -> np.ndarray:
        if prior is None:
            weights = np.ones(self._shape)
        elif isinstance(prior, dict):
            unknown = set(prior) - set(PARAMETERS)
            if unknown:
                raise ValueError(
                    f"prior keys {sorted(unknown)!r}: must be among {', '.join(map(repr, PARAMETERS))}"
                )
            marginals = [
                _weights(name, prior[name], grid.size) if name in prior else np.ones(grid.size)
                for name, grid in self._grids.items()
            ]
            weights = marginals[0].reshape(-1, 1, 1, 1)
            for axis, m in enumerate(marginals[1:], start=1):
                shape = [1, 1, 1, 1]
                shape[axis] = -1
                weights = weights * m.reshape(shape)
        else:
            try:
                weights = np.array(prior, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"prior={prior!r}: must be None, a dict or an array") from None
            if weights.shape != self._shape:
                raise ValueError(
                    f"prior: shape {weights.shape} must be {self._shape} "
                    f"(thresholds, slopes, false_alarm_rates, lapse_rates)"
                )
            if not np.all(np.isfinite(weights)) or np.any(weights < 0):
                raise ValueError("prior: weights must be finite and >= 0")
        total = weights.sum()
        if not total > 0:
            raise ValueError("prior: weights must not all be 0")
        # Kept as given so that to_dict/from_dict normalise the very same numbers again.
        self._weights = weights
        return (weights / total).reshape(-1)

    # ------------------------------------------------------------------ state
    @property
    def scale(self) -> str:
        """``"log10"`` or ``"linear"``."""
        return self._scale

    @property
    def stimuli(self) -> np.ndarray:
        """(S,) float64: the stimulus grid (read-only)."""
        return self._stimuli

    def grid(self, name: str) -> np.ndarray:
        """The grid of parameter ``name`` (one of :data:`PARAMETERS`), read-only."""
        self._check_name(name)
        return self._grids[name]

    @property
    def prior(self) -> np.ndarray:
        """(T, B, G, L) float64: the normalised prior (a copy)."""
        return self._prior.reshape(self._shape).copy()

    @property
    def posterior(self) -> np.ndarray:
        """(T, B, G, L) float64: the posterior (a copy; sums to 1)."""
        return self._posterior.reshape(self._shape).copy()

    @property
    def trials(self) -> list[tuple[float, int]]:
        """``[(stimulus, response), ...]`` so far (a copy)."""
        return list(self._trials)

    @property
    def n_trials(self) -> int:
        """Number of trials so far."""
        return len(self._trials)

    # ------------------------------------------------------------------ placement and update
    def expected_entropies(self) -> np.ndarray:
        """(S,) float64, nats: expected entropy of the posterior after testing each stimulus."""
        post = self._posterior
        n_stim = self._stimuli.size
        per_block = max(1, _BLOCK // post.size)
        out = np.zeros(n_stim)
        for start in range(0, n_stim, per_block):
            rows = slice(start, min(start + per_block, n_stim))
            total = np.zeros(rows.stop - rows.start)
            for table in (self._p_yes, self._p_no):
                joint = post * table[rows]
                pk = joint.sum(axis=1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    q = joint / pk[:, None]
                    terms = np.where(q > 0, q * np.log(q), 0.0)
                h = np.where(pk > 0, -terms.sum(axis=1), 0.0)
                total = total + pk * h
            out[rows] = total
        return out

    def next_stimulus(self) -> float:
        """The stimulus with the least expected entropy (the first on ties)."""
        return float(self._stimuli[int(np.argmin(self.expected_entropies()))])

    def _stimulus_index(self, stimulus) -> int:
        if isinstance(stimulus, bool) or not isinstance(stimulus, numbers.Real) or math.isnan(stimulus):
            raise ValueError(f"stimulus={stimulus!r}: must be a real number on the stimulus grid")
        exact = np.flatnonzero(self._stimuli == stimulus)
        if exact.size:
            return int(exact[0])
        close = np.flatnonzero(np.isclose(self._stimuli, stimulus, rtol=1e-12, atol=1e-12))
        if close.size:
            return int(close[0])
        raise ValueError(
            f"stimulus={stimulus!r}: must be one of the stimulus grid's values "
            f"({self._stimuli.size} from {self._stimuli.min():.6g} to {self._stimuli.max():.6g})"
        )

    def update(self, stimulus: float, response) -> None:
        """Multiply the posterior by the likelihood of ``response`` at ``stimulus``; normalise.

        Parameters
        ----------
        stimulus : float
            A value of the stimulus grid (matched exactly, or within 1e-12).
        response : 0, 1 or bool
            1 / True for "yes".

        Raises
        ------
        ValueError
            For a stimulus off the grid, a response other than 0/1/bool, or an answer of
            probability 0 under every parameter point (state unchanged).
        """
        r = check_response(response)
        k = self._stimulus_index(stimulus)
        post = self._posterior * (self._p_yes[k] if r else self._p_no[k])
        total = post.sum()
        if not total > 0:
            raise ValueError(
                f"response={r} at stimulus={stimulus!r} has probability 0 under every parameter "
                f"point; allow nonzero false-alarm and lapse rates"
            )
        self._posterior = post / total
        self._trials.append((float(self._stimuli[k]), r))

    # ------------------------------------------------------------------ estimates
    @staticmethod
    def _check_name(name: str) -> None:
        if name not in PARAMETERS:
            raise ValueError(f"name={name!r}: must be one of {', '.join(map(repr, PARAMETERS))}")

    def marginal(self, name: str) -> np.ndarray:
        """Posterior marginal of parameter ``name`` over its grid (sums to 1)."""
        self._check_name(name)
        axis = PARAMETERS.index(name)
        others = tuple(a for a in range(4) if a != axis)
        return self._posterior.reshape(self._shape).sum(axis=others)

    def mean(self) -> QuestPlusEstimate:
        """Posterior mean of each parameter."""
        return QuestPlusEstimate(
            **{n: float(np.sum(self.marginal(n) * self._grids[n])) for n in PARAMETERS}
        )

    def sd(self) -> QuestPlusEstimate:
        """Posterior SD of each parameter."""
        out = {}
        for n in PARAMETERS:
            m, g = self.marginal(n), self._grids[n]
            if g.size == 1:  # a fixed parameter: no spread, not the rounding of 1 - sum(m)
                out[n] = 0.0
                continue
            mu = np.sum(m * g) / np.sum(m)
            out[n] = float(math.sqrt(max(float(np.sum(m * (g - mu) ** 2) / np.sum(m)), 0.0)))
        return QuestPlusEstimate(**out)

    def mode(self) -> QuestPlusEstimate:
        """Parameters at the joint posterior's maximum (the first one on ties)."""
        idx = np.unravel_index(int(np.argmax(self._posterior)), self._shape)
        return QuestPlusEstimate(**{n: float(self._grids[n][i]) for n, i in zip(PARAMETERS, idx)})

    # ------------------------------------------------------------------ records
    def _settings(self) -> dict:
        return {
            "stimuli": self._stimuli.tolist(),
            "thresholds": self._grids["threshold"].tolist(),
            "slopes": self._grids["slope"].tolist(),
            "false_alarm_rates": self._grids["false_alarm_rate"].tolist(),
            "lapse_rates": self._grids["lapse_rate"].tolist(),
            "prior": self._weights.tolist(),
            "scale": self._scale,
        }

    @classmethod
    def replay(cls, trials: Iterable[tuple[float, int]], /, stimuli, **settings) -> QuestPlus:
        """Rebuild from logged ``(stimulus, response)`` pairs (same arguments as the constructor)."""
        qp = cls(stimuli, **settings)
        qp._replay(trials)
        return qp

    def _replay(self, trials) -> None:
        for k, trial in enumerate(trials):
            try:
                stimulus, response = trial
            except (TypeError, ValueError):
                raise ValueError(f"trials[{k}]={trial!r}: must be a (stimulus, response) pair") from None
            self.update(stimulus, response)

    def to_dict(self) -> dict:
        """JSON-able record: grids, prior weights (as given), scale and trials, with ``schema_version``."""
        return {
            "schema_version": SCHEMA_VERSION,
            "type": "quest.QuestPlus",
            "settings": self._settings(),
            "trials": [[s, r] for s, r in self._trials],
        }

    @classmethod
    def from_dict(cls, data: dict) -> QuestPlus:
        """Rebuild from :meth:`to_dict`'s output by replaying its trials."""
        settings, trials = record_parts(data, kind="QuestPlus", version=SCHEMA_VERSION, body="settings",
                                        pair="stimulus")
        try:
            return cls.replay(trials, **settings)
        except TypeError as exc:
            raise ValueError(f"settings: {exc}") from None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, QuestPlus):
            return NotImplemented
        return (
            self._scale == other._scale
            and self._shape == other._shape
            and np.array_equal(self._stimuli, other._stimuli)
            and all(np.array_equal(self._grids[n], other._grids[n]) for n in PARAMETERS)
            and np.array_equal(self._prior, other._prior)
            and np.array_equal(self._posterior, other._posterior)
            and self._trials == other._trials
        )

    __hash__ = None  # mutable

    def __repr__(self) -> str:
        return f"QuestPlus(stimuli={self._stimuli.size}, grid={self._shape}, n_trials={self.n_trials})"
