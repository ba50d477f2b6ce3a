"""The Yes/No protocols (the paper's CSF and masking experiments, §3.3): their sections and conditions."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from .common import DisplaySpec, InstructionsSpec, ProtocolBase
from .fields import choice, disjoint, finite, keys, label, put, size, whole
from .quest_spec import QuestSpec

Order = Literal["blocked", "interleaved"]
CsfSource = Literal["params", "participant"]


@dataclass(frozen=True)
class YesNoSessionSpec:
    """``[session]`` of a Yes/No experiment.

    Parameters
    ----------
    sessions_per_participant : int
        The paper: 4 (each on a different day).  A session number above it is refused.
    order : {"blocked", "interleaved"}
        ``blocked`` (the paper: "frequency order was randomized"): each condition's trials in one
        block, the blocks in a random order per session, dummy conditions first.  ``interleaved``:
        after the dummy blocks, every condition's trials shuffled together.
    intertrial_s : float, seconds
        Blank screen before each stimulus.
    stimulus_duration_s : float, seconds
        How long the pair stays on screen; 0 = until the answer.
    interaction : bool
        Must be false: no interaction in the Yes/No experiments (§3.3.1).
    """

    sessions_per_participant: int = 1
    order: Order = "blocked"
    intertrial_s: float = 0.5
    stimulus_duration_s: float = 0.0
    interaction: bool = False

    def __post_init__(self) -> None:
        put(self, "sessions_per_participant", whole("sessions_per_participant", self.sessions_per_participant, 1, 9999))
        choice("order", self.order, Order)
        put(self, "intertrial_s", finite("intertrial_s", self.intertrial_s, lo=0.0, hi=60.0))
        put(self, "stimulus_duration_s", finite("stimulus_duration_s", self.stimulus_duration_s, lo=0.0, hi=600.0))
        if self.interaction:
            raise ValueError("interaction=True: Yes/No sessions allow no interaction (paper §3.3.1); must be false")


@dataclass(frozen=True)
class YesNoKeys:
    """``[keys]`` of a Yes/No experiment: glfw key names (lower case, e.g. ``"y"``, ``"space"``, ``"kp_1"``)."""

    yes: tuple[str, ...] = ("y",)
    no: tuple[str, ...] = ("n",)
    start: tuple[str, ...] = ("space",)
    pause: tuple[str, ...] = ("escape",)
    resume: tuple[str, ...] = ("space",)
    abort: tuple[str, ...] = ("q",)

    def __post_init__(self) -> None:
        for name in ("yes", "no", "start", "pause", "resume", "abort"):
            put(self, name, keys(name, getattr(self, name)))
        disjoint({"yes": self.yes, "no": self.no, "pause": self.pause})
        disjoint({"resume": self.resume, "abort": self.abort})
        disjoint({"start": self.start, "pause": self.pause})

    def names(self) -> dict[str, str]:
        """Text for the instruction screens: ``{"yes": "Y", ...}``."""
        return {k: " or ".join(n.upper() for n in getattr(self, k)) for k in
                ("yes", "no", "start", "pause", "resume", "abort")}


@dataclass(frozen=True)
class CsfStimulusSpec:
    """``[stimulus]`` of the CSF experiment: :func:`stimuli.csf.csf_stimulus`'s geometry options.

    Parameters
    ----------
    tilt_deg : float, degrees
        Plane tilt (the paper: 20).
    light_polar_deg : float, degrees
        Light to plane normal (``stimuli.csf``'s choice: 60).
    extent_deg : float, degrees
        Visual angle of the plane's side.
    """

    tilt_deg: float = 20.0
    light_polar_deg: float = 60.0
    extent_deg: float = 8.0

    def __post_init__(self) -> None:
        put(self, "tilt_deg", finite("tilt_deg", self.tilt_deg, lo=0.0, hi=80.0))
        put(self, "light_polar_deg", finite("light_polar_deg", self.light_polar_deg, lo=0.0, hi=90.0,
                                              lo_open=True, hi_open=True))
        put(self, "extent_deg", finite("extent_deg", self.extent_deg, lo=0.0, lo_open=True, hi=60.0))


@dataclass(frozen=True)
class MaskingStimulusSpec:
    """``[stimulus]`` of the masking experiment.

    Parameters
    ----------
    frequency_cpd : float, cycles per degree, optional
        Frequency of the target pair for every condition (the paper: about 2; default
        :data:`stimuli.lab.PAPER_MASKING_FREQUENCY_CPD`).  Not given when the conditions set their own
        (``conditions[].frequency_cpd``, the preliminary check at several frequencies): a frequency is
        given in one place.
    subdivisions : int
        Of the icosahedron (the paper: 3).
    csf_threshold_source : {"params", "participant"}
        Where the CSF threshold at each condition's frequency that scales its mask contrast comes from:
        ``params`` = the perceptual model (``--params`` file, else the paper's Eq. 6);
        ``participant`` = the participant's own completed CSF sessions in the same data folder
        (:mod:`experiments.csf_threshold`).
    csf_task : str
        Task label of those CSF logs.
    """

    frequency_cpd: float | None = None
    subdivisions: int = 3
    csf_threshold_source: CsfSource = "participant"
    csf_task: str = "csf"

    def __post_init__(self) -> None:
        if self.frequency_cpd is not None:
            put(self, "frequency_cpd", finite("frequency_cpd", self.frequency_cpd, lo=0.0, lo_open=True, hi=64.0))
        put(self, "subdivisions", whole("subdivisions", self.subdivisions, 1, 6))
        choice("csf_threshold_source", self.csf_threshold_source, CsfSource)
        label("csf_task", self.csf_task)


@dataclass(frozen=True)
class CsfCondition:
    """One ``[[conditions]]`` entry of the CSF experiment.

    Parameters
    ----------
    frequency_cpd : float, cycles per degree
        Commanded frequency of the displaced pair.
    t_guess : float, log10 contrast
        QUEST's prior mean (the paper's CSF: ``log10(1 / csf(f))``).
    dummy : bool
        A dummy condition: run first, its data kept but marked (``dummy = 1``).
    n_trials : int, optional
        Overrides ``quest.n_trials``.
    """

    frequency_cpd: float
    t_guess: float
    dummy: bool = False
    n_trials: int | None = None

    def __post_init__(self) -> None:
        put(self, "frequency_cpd", finite("frequency_cpd", self.frequency_cpd, lo=0.0, lo_open=True, hi=64.0))
        put(self, "t_guess", finite("t_guess", self.t_guess, lo=-6.0, hi=0.0))
        if self.n_trials is not None:
            put(self, "n_trials", whole("n_trials", self.n_trials, 1, 10000))

    @property
    def base_id(self) -> str:
        """``f02.00``: ``f`` and the frequency with two decimals."""
        return f"f{self.frequency_cpd:05.2f}"


@dataclass(frozen=True)
class MaskingCondition:
    """One ``[[conditions]]`` entry of the masking experiment.

    Parameters
    ----------
    mask_contrast_norm : float
        Mask contrast over the CSF threshold at the condition's frequency (the paper: 0.6 to 4).
    t_guess_norm : float, log10
        QUEST's prior mean of ``delta_c`` over that CSF threshold, log10 (the paper's masking:
        ``log10(masking(mask_contrast_norm))``, Eq. 7); ``t_guess = t_guess_norm + log10(T_csf)``.
    dummy : bool
    n_trials : int, optional
    frequency_cpd : float, cycles per degree, optional
        The condition's own target-pair frequency (the preliminary check of §3.3.2 at several
        frequencies); then every condition gives one and ``[stimulus]`` none
        (:class:`MaskingProtocol`).  Default: ``stimulus.frequency_cpd``.
    """

    mask_contrast_norm: float
    t_guess_norm: float
    dummy: bool = False
    n_trials: int | None = None
    frequency_cpd: float | None = None

    def __post_init__(self) -> None:
        put(self, "mask_contrast_norm", finite("mask_contrast_norm", self.mask_contrast_norm, lo=0.0, lo_open=True,
                                                 hi=1000.0))
        put(self, "t_guess_norm", finite("t_guess_norm", self.t_guess_norm, lo=-3.0, hi=3.0))
        if self.n_trials is not None:
            put(self, "n_trials", whole("n_trials", self.n_trials, 1, 10000))
        if self.frequency_cpd is not None:
            put(self, "frequency_cpd", finite("frequency_cpd", self.frequency_cpd, lo=0.0, lo_open=True, hi=64.0))

    @property
    def base_id(self) -> str:
        """``m0.600``: ``m`` and the normalised mask contrast with three decimals; with its own frequency
        ``f04.00m0.600`` (the frequency with two decimals first, as the CSF's ids): unique by frequency and mask."""
        mask = f"m{self.mask_contrast_norm:.3f}"
        return mask if self.frequency_cpd is None else f"f{self.frequency_cpd:05.2f}{mask}"


@dataclass(frozen=True)
class YesNoSimulationSpec:
    """``[simulation]``: what ``--observer simulated`` assumes, and how it renders.

    Parameters
    ----------
    false_alarm_rate, lapse_rate : float, probability
        Of the model observer (``p_yes = gamma + (1 - gamma - lapse) * (1 - exp(-(dc/T)**beta))``).
    viewport_px : (int, int)
        Size of *each* of the two offscreen viewports the simulated session renders into (the
        frame is twice as wide).  The stimuli are built for this viewport: the camera's focal
        length in pixels is the lab screen's, so frequencies and contrasts are those of the lab.
    compact : bool
        Build the CSF plane only as large as its metadata need (a few lattice rings around the
        displaced vertex) instead of ``extent_deg``: the displaced pair, its contrast and its
        frequency are the same (checked by a test), the build is up to 100 times faster at 16 cpd.
    snap_to_grid : bool
        Build each stimulus at the point of QUEST's grid nearest its suggestion (QUEST's likelihood
        rounds to that grid anyway: its posterior is unchanged), so that stimuli repeat and are
        reused from a cache instead of rebuilt (:func:`experiments.yesno.snap_to_grid`).
    """

    false_alarm_rate: float = 0.03
    lapse_rate: float = 0.01
    viewport_px: tuple[int, int] = (160, 180)
    compact: bool = True
    snap_to_grid: bool = True

    def __post_init__(self) -> None:
        put(self, "false_alarm_rate", finite("false_alarm_rate", self.false_alarm_rate, lo=0.0, hi=1.0, hi_open=True))
        put(self, "lapse_rate", finite("lapse_rate", self.lapse_rate, lo=0.0, hi=1.0, hi_open=True))
        if self.false_alarm_rate + self.lapse_rate >= 1.0:
            raise ValueError(f"lapse_rate={self.lapse_rate!r}: false_alarm_rate + lapse_rate must be < 1")
        put(self, "viewport_px", size("viewport_px", self.viewport_px))


def condition_ids(conditions) -> tuple[str, ...]:
    """Unique ids: the base id, with ``d`` appended for a dummy that shares it with a test condition."""
    ids = []
    for c in conditions:
        cid = c.base_id
        if c.dummy and any(o.base_id == cid and not o.dummy for o in conditions):
            cid += "d"
        ids.append(cid)
    seen = set()
    for k, cid in enumerate(ids):
        if cid in seen:
            raise ValueError(f"conditions[{k}]={cid!r}: the same condition is listed twice")
        seen.add(cid)
    return tuple(ids)


@dataclass(frozen=True, kw_only=True)
class YesNoProtocol(ProtocolBase):
    """Fields shared by the CSF and masking protocols (see :func:`experiments.protocol.load_protocol`)."""

    display: DisplaySpec = field(default_factory=DisplaySpec)
    session: YesNoSessionSpec = field(default_factory=YesNoSessionSpec)
    keys: YesNoKeys = field(default_factory=YesNoKeys)
    quest: QuestSpec
    simulation: YesNoSimulationSpec = field(default_factory=YesNoSimulationSpec)
    instructions: InstructionsSpec = field(default_factory=InstructionsSpec)

    method = "yesno"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.conditions:
            raise ValueError("conditions=[]: must list at least one condition")
        if all(c.dummy for c in self.conditions):
            raise ValueError("conditions: every condition is a dummy; at least one must be measured")
        condition_ids(self.conditions)

    @property
    def condition_ids(self) -> tuple[str, ...]:
        return condition_ids(self.conditions)

    def n_trials_of(self, condition) -> int:
        return self.quest.n_trials if condition.n_trials is None else condition.n_trials


@dataclass(frozen=True, kw_only=True)
class CsfProtocol(YesNoProtocol):
    """The CSF experiment (§3.3.1): a plane with one displaced vertex, one staircase per frequency."""

    stimulus: CsfStimulusSpec = field(default_factory=CsfStimulusSpec)
    conditions: tuple[CsfCondition, ...]

    expected_kind = "csf"


@dataclass(frozen=True, kw_only=True)
class MaskingProtocol(YesNoProtocol):
    """The masking experiment (§3.3.2): a subdivided icosahedron, one staircase per mask contrast."""

    stimulus: MaskingStimulusSpec = field(default_factory=MaskingStimulusSpec)
    conditions: tuple[MaskingCondition, ...]

    expected_kind = "masking"

    def __post_init__(self) -> None:
        own = [c.frequency_cpd is not None for c in self.conditions]
        if any(own):
            if self.stimulus.frequency_cpd is not None:
                raise ValueError(f"stimulus.frequency_cpd={self.stimulus.frequency_cpd!r}: the conditions set their own "
                                 "frequency_cpd; give the frequency in one place (remove it from [stimulus])")
            k = own.index(False) if not all(own) else None
            if k is not None:
                raise ValueError(f"conditions[{k}].frequency_cpd is missing: the other conditions set their own "
                                 "frequency, so each must (a number of cycles per degree > 0)")
        super().__post_init__()

    def frequency_of(self, condition: MaskingCondition) -> float:
        """The target-pair frequency (cpd) of a condition: its own, else ``stimulus.frequency_cpd``, else the paper's."""
        from stimuli.lab import PAPER_MASKING_FREQUENCY_CPD

        if condition.frequency_cpd is not None:
            return condition.frequency_cpd
        return PAPER_MASKING_FREQUENCY_CPD if self.stimulus.frequency_cpd is None else self.stimulus.frequency_cpd

    @property
    def frequencies_cpd(self) -> tuple[float, ...]:
        """The distinct frequencies of the conditions, ascending."""
        return tuple(sorted({self.frequency_of(c) for c in self.conditions}))
