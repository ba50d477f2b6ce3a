"""Who answers: a human at the keyboard, a simulated Yes/No observer, or a simulated rater.

:class:`SimulatedObserver` answers a Yes/No trial through Eq. (11) of the paper with false alarms
and lapses::

    p_yes = gamma + (1 - gamma - lapse) * (1 - exp(-(dc / T)**beta))

CSF trials: ``dc`` is the stimulus' achieved contrast (that of the displaced pair, the largest of
the pairs the displacement changes; the reference plane is flat), ``T = 1 / csf(f)`` (Eq. 8 with no
mask) at the achieved frequency, and ``beta`` the model's psychometric slope.

Masking trials: ``1 - exp(-(dc / T)**beta)`` is the JND model's own visibility of the displacement,
:meth:`jnd.profiler.Profiler.visibility` (Eqs. 9-12: the largest ``delta_c / T`` over every face pair
the displaced vertex belongs to, each pair's ``T`` Eq. (8) at its own mask contrast and frequency),
computed on the faces of those pairs with the stimulus' camera, display and light
(:func:`pooled_visibility`).  The stimulus is designed so that the target pair dominates
(:mod:`stimuli.masking`); where it does, this equals Eq. (11) of the target pair alone (to 1e-13
relative, tested), and the threshold is the target pair's.

One uniform draw from the trial's own generator decides the answer (:meth:`SimulatedObserver.respond_to`).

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

import checks
from jnd.mesh import Mesh
from jnd.perception import PerceptualModel
from jnd.profiler import Profiler
from quest import SimulatedYesNoObserver
from stimuli import geometry as geo


@dataclass(frozen=True)
class HumanObserver:
    """A person at the keyboard (the glfw window runner)."""

    kind = "human"

    def to_dict(self) -> dict:
        return {"kind": "human"}


def _prob(name: str, value) -> float:
    """A rate of the simulated observer: a probability in [0, 1)."""
    return checks.number(name, value, lo=0, hi=1, hi_open=True)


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

    def visibility(self, stimulus) -> float:
        """Detection probability of a built stimulus before false alarms and lapses (module docstring).

        ``stimulus``: a :class:`stimuli.csf.CSFStimulus` (Eq. 11 of its displaced pair) or a
        :class:`stimuli.masking.MaskingStimulus` (:func:`pooled_visibility`).
        """
        if stimulus.kind == "masking":
            return pooled_visibility(stimulus, self.model)
        t = self.threshold(mask_contrast=0.0, frequency_cpd=stimulus.frequency_cpd)
        return 1.0 - math.exp(-((float(stimulus.contrast) / t) ** self.model.psychometric.beta))

    def p_yes_to(self, stimulus) -> float:
        """Probability of "yes" to a built stimulus: ``gamma + (1 - gamma - lapse) * visibility``."""
        if stimulus.kind != "masking":
            return self.p_yes(stimulus.contrast, mask_contrast=0.0, frequency_cpd=stimulus.frequency_cpd)
        g, lapse = self.false_alarm_rate, self.lapse_rate
        return g + (1.0 - g - lapse) * self.visibility(stimulus)

    def respond_to(self, stimulus, *, rng: np.random.Generator) -> bool:
        """One answer to a built stimulus (True = yes); one ``rng.random()`` draw, as :meth:`respond`."""
        return self.answer_to(stimulus, rng=rng)[0]

    def answer_to(self, stimulus, *, rng: np.random.Generator) -> tuple[bool, float]:
        """One answer to a built stimulus and the probability of "yes" it was drawn with (one ``rng.random()`` draw).

        The same draw as :meth:`respond` (``rng.random() < p``), with the (masking: pooled) visibility
        computed once for both.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng={rng!r}: must be a numpy.random.Generator")
        p = self.p_yes_to(stimulus)
        return bool(rng.random() < p), p

    def to_dict(self) -> dict:
        return {"kind": "simulated", "model": self.model.to_dict(), "false_alarm_rate": self.false_alarm_rate,
                "lapse_rate": self.lapse_rate, "params_file": self.params_file,
                "rule": "p_yes = gamma + (1 - gamma - lapse) * v; csf: v = 1 - exp(-(dc/T)**beta), T = Eq. 8 at "
                        "the achieved frequency; masking: v = the JND model's visibility of the displacement "
                        "(jnd.profiler.Profiler.visibility: the largest delta_c/T over every pair it changes)"}


def changed_pairs_patch(mesh: Mesh, vertex: int) -> tuple[Mesh, int]:
    """The faces of every face pair ``vertex`` belongs to, as a mesh of their own, and the vertex's index in it.

    The JND model's visibility of displacing ``vertex`` depends on those pairs only (paper Fig. 8:
    the pairs of its 1-ring and across its 1-ring edges), so it is the same on this patch as on the
    whole mesh (tested), for a fraction of the cost.
    """
    pairs, pair_faces = geo.face_pairs(mesh.faces)
    faces = mesh.faces[np.unique(pair_faces[geo.pairs_of_vertex(pairs, vertex)])]
    used, local = np.unique(faces, return_inverse=True)
    patch = Mesh(mesh.vertices[used], local.reshape(faces.shape), source=f"{mesh.source}: pairs of vertex {vertex}")
    return patch, int(np.searchsorted(used, vertex))


def pooled_visibility(stimulus, model: PerceptualModel) -> float:
    """The JND model's visibility of a masking stimulus' displacement (Eqs. 9-12, :meth:`Profiler.visibility`).

    The largest Eq. (11) probability over every face pair the displaced vertex belongs to, under the
    stimulus' light, camera and display (the model's own pooling, not a copy of it), evaluated on
    :func:`changed_pairs_patch` of the reference.

    Returns
    -------
    float, probability (no false alarms, no lapses)
    """
    patch, k = changed_pairs_patch(stimulus.reference, stimulus.vertex)
    profiler = Profiler(patch, display=stimulus.display, camera=stimulus.camera, model=model)
    displacement = np.zeros((patch.n_vertices, 3))
    displacement[k] = stimulus.test.vertices[stimulus.vertex] - stimulus.reference.vertices[stimulus.vertex]
    return float(profiler.visibility(displacement, light=np.asarray(stimulus.light, float))[k])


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
            object.__setattr__(self, name, checks.number(name, getattr(self, name), lo=0, lo_open=True))
        for name in ("noise_sd", "response_time_s"):
            object.__setattr__(self, name, checks.number(name, getattr(self, name), lo=0))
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
