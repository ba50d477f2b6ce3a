"""The parameters of one QUEST staircase (QuestCreate's arguments), validated at construction."""

from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass
from functools import cached_property

from checks import real
from quest.weibull import PsychometricTable, psychometric_table

#: Psychtoolbox's number of grid steps when ``range`` is not given (QuestCreate: ``dim=500``).
DEFAULT_DIM = 500
#: Largest grid we build (``range / grain`` steps); beyond it the arrays stop being cheap.
MAX_DIM = 2_000_000


@dataclass(frozen=True)
class QuestParams:
    """QUEST's prior and psychometric function, in log10 intensity (Psychtoolbox's QuestCreate).

    Parameters
    ----------
    t_guess : float, log10 intensity
        Prior guess of threshold; the centre of the grid.
    t_guess_sd : float, log10 units
        Standard deviation of the Gaussian prior (> 0).  Be generous (Psychtoolbox suggests 3).
    p_threshold : float, probability
        Probability of response 1 that defines threshold, strictly between ``gamma`` and the
        upper asymptote ``delta*gamma + 1 - delta``.
    beta : float
        Weibull steepness (> 0); for ``(c/T)**beta`` on linear contrast, the same number.
    delta : float, probability
        Fraction of blind answers (lapses), in [0, 1).
    gamma : float, probability
        Probability of response 1 at -inf: the false-alarm rate in Yes/No; in [0, p_threshold).
        (Psychtoolbox silently resets ``gamma > p_threshold`` to 0.5; we refuse it.)
    grain : float, log10 units
        Grid step (> 0).  Default 0.01.
    range : float or None, log10 units
        Width of the grid of candidate thresholds, centred on ``t_guess``; ``dim`` is
        ``range/grain`` rounded up to an even integer.  ``None``: ``dim = 500`` (Psychtoolbox).
    min_intensity, max_intensity : float or None, log10 intensity
        Hardware bounds: the suggested next intensity is clamped into them.  They do not restrict
        the grid (Psychtoolbox's advice: keep the prior open-minded, clamp the suggestion).
    """

    t_guess: float
    t_guess_sd: float
    _: KW_ONLY
    p_threshold: float
    beta: float
    delta: float
    gamma: float
    grain: float = 0.01
    range: float | None = None
    min_intensity: float | None = None
    max_intensity: float | None = None

    def __post_init__(self) -> None:
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        for name in ("t_guess", "t_guess_sd", "p_threshold", "beta", "delta", "gamma", "grain"):
            put(name, real(name, getattr(self, name), finite=True))
        for name in ("range", "min_intensity", "max_intensity"):
            put(name, real(name, getattr(self, name), finite=True, allow_none=True))
        if self.t_guess_sd <= 0:
            raise ValueError(f"t_guess_sd={self.t_guess_sd!r}: must be > 0")
        if self.beta <= 0:
            raise ValueError(f"beta={self.beta!r}: must be > 0")
        if not 0 <= self.delta < 1:
            raise ValueError(f"delta={self.delta!r}: must be in [0, 1)")
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma={self.gamma!r}: must be in [0, 1)")
        if not 0 < self.p_threshold < 1:
            raise ValueError(f"p_threshold={self.p_threshold!r}: must be in (0, 1)")
        if self.gamma >= self.p_threshold:
            raise ValueError(
                f"gamma={self.gamma!r}: must be < p_threshold={self.p_threshold!r} "
                f"(gamma is the response-1 rate far below threshold)"
            )
        if self.grain <= 0:
            raise ValueError(f"grain={self.grain!r}: must be > 0")
        if self.range is not None and self.range <= 0:
            raise ValueError(f"range={self.range!r}: must be > 0 (or None for 500 grid steps)")
        if self.dim > MAX_DIM:
            raise ValueError(
                f"range={self.range!r}, grain={self.grain!r}: range/grain gives {self.dim} grid "
                f"steps; must be at most {MAX_DIM}"
            )
        lo, hi = self.min_intensity, self.max_intensity
        if lo is not None and hi is not None and lo > hi:
            raise ValueError(f"min_intensity={lo!r}: must be <= max_intensity={hi!r}")
        # The composite checks (p_threshold inside the function's range, enough distinct table
        # values) need the table: build it now (2*dim + 1 points) and keep it.
        self.table  # noqa: B018

    @cached_property
    def table(self) -> PsychometricTable:
        """The tabulated psychometric function (built once, at construction)."""
        return psychometric_table(
            p_threshold=self.p_threshold,
            beta=self.beta,
            delta=self.delta,
            gamma=self.gamma,
            grain=self.grain,
            dim=self.dim,
        )

    @property
    def dim(self) -> int:
        """Number of grid steps (even); the grid has ``dim + 1`` points (QuestCreate's ``dim``)."""
        if self.range is None:
            return DEFAULT_DIM
        return 2 * math.ceil(self.range / self.grain / 2)

    def to_dict(self) -> dict:
        """The fields as a JSON-able dict (floats and ``None``)."""
        return {
            "t_guess": self.t_guess,
            "t_guess_sd": self.t_guess_sd,
            "p_threshold": self.p_threshold,
            "beta": self.beta,
            "delta": self.delta,
            "gamma": self.gamma,
            "grain": self.grain,
            "range": self.range,
            "min_intensity": self.min_intensity,
            "max_intensity": self.max_intensity,
        }
