"""Who answers: a human at the keyboard, a simulated Yes/No observer, or a simulated rater.

:class:`SimulatedObserver` answers a Yes/No trial through Eq. (11) of the paper with false alarms
and lapses::

    p_yes = gamma + (1 - gamma - lapse) * (1 - exp(-(dc / T)**beta))

where ``dc`` is the stimulus' *achieved* contrast (CSF: the displaced pair's contrast; masking: the
increment over the mask), ``T`` is Eq. (8) of its perceptual model at the achieved mask contrast
(0 for the CSF plane) and achieved frequency, and ``beta`` is the model's psychometric slope.  One
uniform draw from the trial's own generator decides the answer (:meth:`SimulatedObserver.respond`).

:class:`SimulatedRater` rates the visibility of a noisy mesh from its JND score ``S`` (Eq. 19: the
mean over vertices of the displacement over the vertex's JND in that direction; ``S < 1`` means
below threshold on average).  The rule (our choice, documented and monotone in ``S``)::

    expected = 5 * S**k / (S**k + s50**k)            (Naka-Rushton: 0 at S = 0, 2.5 at S = s50, -> 5)
    rating = clip(round(expected + noise_sd * z), 0, 5),   z ~ N(0, 1) from the trial's generator

With the defaults (``s50 = 1.5``, ``k = 2``, ``noise_sd = 0.5``) noise at the JND (``S = 1``) is rated
1.5 on average and twice the JND (``S = 2``) 3.2.
"""

from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass, field

import numpy as np

from jnd.perception import PerceptualModel
from quest import SimulatedYesNoObserver


@dataclass(frozen=True)
class HumanObserver:
    """A person at the keyboard (the glfw window runner)."""

    kind = "human"

    def to_dict(self) -> dict:
        return {"kind": "human"}


def _prob(name: str, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and 0.0 <= v < 1.0):
        raise ValueError(f"{name}={value!r}: must be a probability in [0, 1)")
    return v


@dataclass(frozen=True)
class SimulatedObserver:
    """A model observer for Yes/No sessions (module docstring).

    Parameters
    ----------
    model : jnd.perception.PerceptualModel
        CSF, masking and slope (default: the paper's).
    false_alarm_rate : float, probability
        ``gamma``: the Yes rate at zero contrast.
    lapse_rate : float, probability
        ``lapse``: 1 - the Yes rate at high contrast.
    params_file : str, optional
        Where ``model`` came from, for the sidecar (``None``: the paper's parameters).

    Examples
    --------
    >>> obs = SimulatedObserver(false_alarm_rate=0.0, lapse_rate=0.0)
    >>> round(obs.threshold(mask_contrast=0.0, frequency_cpd=2.0), 4)
    0.0212
    """

    model: PerceptualModel = field(default_factory=PerceptualModel)
    _: KW_ONLY
    false_alarm_rate: float = 0.03
    lapse_rate: float = 0.01
    params_file: str | None = None

    kind = "simulated"

    def __post_init__(self) -> None:
        if not isinstance(self.model, PerceptualModel):
            raise ValueError(f"model={self.model!r}: must be a jnd.perception.PerceptualModel")
        object.__setattr__(self, "false_alarm_rate", _prob("false_alarm_rate", self.false_alarm_rate))
        object.__setattr__(self, "lapse_rate", _prob("lapse_rate", self.lapse_rate))
        if self.false_alarm_rate + self.lapse_rate >= 1.0:
            raise ValueError(f"false_alarm_rate={self.false_alarm_rate!r}, lapse_rate={self.lapse_rate!r}: "
                             "their sum must be < 1")

    def threshold(self, *, mask_contrast: float, frequency_cpd: float) -> float:
        """``T`` of Eq. (8) at this mask contrast (Michelson; 0 = none) and frequency (cpd)."""
        return float(self.model.threshold(float(mask_contrast), float(frequency_cpd)))

    def _observer(self, threshold: float) -> SimulatedYesNoObserver:
        return SimulatedYesNoObserver(threshold, beta=self.model.psychometric.beta, gamma=self.false_alarm_rate,
                                      lapse=self.lapse_rate)

    def p_yes(self, delta_contrast: float, *, mask_contrast: float, frequency_cpd: float) -> float:
        """Probability of "yes" for a contrast (increment) ``delta_contrast``."""
        t = self.threshold(mask_contrast=mask_contrast, frequency_cpd=frequency_cpd)
        return float(self._observer(t).p_yes(float(delta_contrast)))

    def respond(self, delta_contrast: float, *, mask_contrast: float, frequency_cpd: float,
                rng: np.random.Generator) -> bool:
        """One answer (True = yes); one ``rng.random()`` draw."""
        t = self.threshold(mask_contrast=mask_contrast, frequency_cpd=frequency_cpd)
        return self._observer(t).respond(float(delta_contrast), rng)

    def to_dict(self) -> dict:
        return {"kind": "simulated", "model": self.model.to_dict(), "false_alarm_rate": self.false_alarm_rate,
                "lapse_rate": self.lapse_rate, "params_file": self.params_file,
                "rule": "p_yes = gamma + (1 - gamma - lapse) * (1 - exp(-(dc/T)**beta)), T = Eq. 8 at the achieved "
                        "mask contrast and frequency"}


@dataclass(frozen=True)
class SimulatedRater:
    """A simulated participant of the rating experiment (module docstring).

    Parameters
    ----------
    model : jnd.perception.PerceptualModel
        For the JND of the score.
    s50 : float
        Score rated 2.5 on average.
    exponent : float
        ``k``.
    noise_sd : float, rating units
    response_time_s : float, seconds
        When the rater first presses a key after the pair appears.
    score_light : {"trial", "independent"}
        JND under the trial's light, or light-independent.
    params_file : str, optional
    """

    model: PerceptualModel = field(default_factory=PerceptualModel)
    _: KW_ONLY
    s50: float = 1.5
    exponent: float = 2.0
    noise_sd: float = 0.5
    response_time_s: float = 12.0
    score_light: str = "trial"
    params_file: str | None = None

    kind = "simulated-rater"

    def __post_init__(self) -> None:
        for name in ("s50", "exponent"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={getattr(self, name)!r}: must be a finite number > 0")
            object.__setattr__(self, name, v)
        for name in ("noise_sd", "response_time_s"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}={getattr(self, name)!r}: must be a finite number >= 0")
            object.__setattr__(self, name, v)
        if self.score_light not in ("trial", "independent"):
            raise ValueError(f"score_light={self.score_light!r}: must be 'trial' or 'independent'")

    def expected_rating(self, score: float) -> float:
        """``5 * S**k / (S**k + s50**k)`` (0 for ``S = 0``)."""
        s = float(score)
        if not (math.isfinite(s) and s >= 0):
            raise ValueError(f"score={score!r}: must be a finite JND score >= 0")
        if s == 0.0:
            return 0.0
        r = (s / self.s50) ** self.exponent
        return 5.0 * r / (1.0 + r)

    def rate(self, score: float, rng: np.random.Generator) -> int:
        """A rating 0..5 for JND score ``score``; one ``rng.standard_normal()`` draw."""
        value = self.expected_rating(score) + self.noise_sd * float(rng.standard_normal())
        return int(min(5, max(0, round(value))))

    def to_dict(self) -> dict:
        return {"kind": "simulated", "role": "rater", "model": self.model.to_dict(), "s50": self.s50,
                "exponent": self.exponent, "noise_sd": self.noise_sd, "response_time_s": self.response_time_s,
                "score_light": self.score_light, "params_file": self.params_file,
                "rule": "rating = clip(round(5 * S**k / (S**k + s50**k) + noise_sd * z), 0, 5), S = Eq. 19 JND score"}
