"""A simulated Yes/No observer for tests and benchmarks (explicit random generator)."""

from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass

import numpy as np

from checks import real
from quest.psychometric import p_yes


@dataclass(frozen=True)
class SimulatedYesNoObserver:
    """An observer answering "yes" with ``gamma + (1 - gamma - lapse) * (1 - exp(-(c/T)**beta))``.

    Parameters
    ----------
    threshold : float, linear contrast
        ``T`` (> 0): the contrast seen with probability ``gamma + (1-gamma-lapse)*(1 - 1/e)``.
    beta : float
        Slope (> 0); the paper's 3.6.
    gamma : float, probability
        False-alarm rate (Yes rate at zero contrast), in [0, 1).
    lapse : float, probability
        Lapse rate (1 - Yes rate at high contrast), in [0, 1), with ``gamma + lapse < 1``.

    Examples
    --------
    >>> obs = SimulatedYesNoObserver(0.02, beta=3.6, gamma=0.02, lapse=0.01)
    >>> obs.respond(0.5, np.random.default_rng(0))
    True
    """

    threshold: float
    _: KW_ONLY
    beta: float
    gamma: float
    lapse: float

    def __post_init__(self) -> None:
        for name in ("threshold", "beta", "gamma", "lapse"):
            object.__setattr__(self, name, real(name, getattr(self, name), finite=True))
        if self.threshold <= 0:
            raise ValueError(f"threshold={self.threshold!r}: must be > 0 (a linear contrast)")
        if self.beta <= 0:
            raise ValueError(f"beta={self.beta!r}: must be > 0")
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma={self.gamma!r}: must be in [0, 1)")
        if not 0 <= self.lapse < 1:
            raise ValueError(f"lapse={self.lapse!r}: must be in [0, 1)")
        if self.gamma + self.lapse >= 1:
            raise ValueError(f"gamma={self.gamma!r}, lapse={self.lapse!r}: gamma + lapse must be < 1")

    @property
    def log10_threshold(self) -> float:
        """``log10(threshold)``: the true value a QUEST run in log10 contrast estimates."""
        return math.log10(self.threshold)

    def p_yes(self, contrast):
        """Probability of "yes" at ``contrast`` (float or array, linear contrast >= 0)."""
        c = np.asarray(contrast, dtype=float)
        if not np.all(np.isfinite(c)) or np.any(c < 0):
            raise ValueError(f"contrast={contrast!r}: must be finite and >= 0")
        p = p_yes(c, threshold=self.threshold, slope=self.beta, false_alarm_rate=self.gamma,
                  lapse_rate=self.lapse, scale="linear")
        return float(p) if p.ndim == 0 else p

    def respond(self, contrast: float, rng: np.random.Generator) -> bool:
        """One answer at ``contrast`` (linear contrast >= 0): True for "yes".

        ``rng`` is the only source of randomness (one ``rng.random()`` draw per call).
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng={rng!r}: must be a numpy.random.Generator")
        value = real("contrast", contrast, finite=True)
        if value < 0:
            raise ValueError(f"contrast={contrast!r}: must be >= 0")
        return bool(rng.random() < self.p_yes(value))
