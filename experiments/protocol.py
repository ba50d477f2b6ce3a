"""Protocol files: the TOML description of one experiment (``protocols/*.toml``), parsed and validated.

A protocol is data, not code: the display, the keys, QUEST's settings, the conditions, the number of
sessions, what simulated observers assume.  :func:`load_protocol` reads one file into a frozen
dataclass (:class:`CsfProtocol`, :class:`MaskingProtocol` or :class:`RatingProtocol`); every
unknown key, wrong type, missing key or out-of-range value is a :class:`ProtocolError` whose one-line
message names the file and the dotted key, e.g.::

    protocols/csf.toml: quest.beta=-3.6: must be a finite number > 0
    protocols/csf.toml: unknown key 'quest.betta' (allowed in [quest]: n_trials, t_guess_sd, ...)

The schema *is* the dataclasses below: a section is a dataclass, a key is one of its fields (type
from its annotation, default from its default, range checks in its ``__post_init__``).  The same
checks therefore apply to a protocol built in Python.

Top level (every kind)::

    schema_version = 1
    kind = "csf" | "masking" | "validation"   # which experiment of the paper (sections 3.3.1, 3.3.2, 5)
    task = "csf"                               # BIDS task label of the logs (ASCII letters and digits)
    description = "..."

Sections: ``[display]`` (:class:`DisplaySpec`), ``[session]``, ``[keys]``, ``[instructions]``,
``[simulation]``; Yes/No kinds add ``[quest]`` (:class:`QuestSpec`), ``[stimulus]`` and
``[[conditions]]``; ``validation`` adds ``[view]`` and ``[stimuli]`` (the stimulus list file,
:func:`load_stimulus_list`).  Relative paths (a calibration file, the stimulus list) are relative to
the protocol file's folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np

from jnd.display import Display
from jnd.errors import JndlabError
from quest import METHODS, QuestParams

from .ids import IdError, check_task

SCHEMA_VERSION = 1
KINDS = ("csf", "masking", "validation")

QuestMethod = Literal["quantile", "mean", "mode"]
Order = Literal["blocked", "interleaved"]
CsfSource = Literal["params", "participant"]
LightName = Literal["front", "top-left"]
LightAssignment = Literal["per-session", "crossed"]
ScoreLight = Literal["trial", "independent"]


class ProtocolError(JndlabError):
    """A protocol (or stimulus list) file with a missing, unknown, mistyped or out-of-range key."""


# --------------------------------------------------------------------------- field checks


def _finite(name: str, value, *, lo=None, hi=None, lo_open=False, hi_open=False) -> float:
    """``value`` as a finite float within the bounds, else ``ValueError("name=value: must be ...")``."""
    v = float(value)
    ok = math.isfinite(v)
    if ok and lo is not None:
        ok = v > lo if lo_open else v >= lo
    if ok and hi is not None:
        ok = v < hi if hi_open else v <= hi
    if not ok:
        if lo is not None and hi is not None:
            rng = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        elif lo is not None:
            rng = f"{'>' if lo_open else '>='} {lo:g}"
        elif hi is not None:
            rng = f"{'<' if hi_open else '<='} {hi:g}"
        else:
            rng = "finite"
        raise ValueError(f"{name}={value!r}: must be a finite number {rng}")
    return v


def _int_in(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or int(value) != value or not lo <= int(value) <= hi:
        raise ValueError(f"{name}={value!r}: must be a whole number from {lo} to {hi}")
    return int(value)


def _size(name: str, value, *, even_width: bool = False) -> tuple[int, int]:
    w, h = value
    if int(w) != w or int(h) != h or not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise ValueError(f"{name}={list(value)!r}: must be two whole numbers of pixels from 1 to 16384 (width, height)")
    if even_width and int(w) % 2:
        raise ValueError(f"{name}={list(value)!r}: the width must be even (two stimuli side by side)")
    return int(w), int(h)


_KEY_NAME = re.compile(r"[a-z0-9_]+", re.ASCII)


@lru_cache(maxsize=1)
def _glfw_key_names() -> frozenset[str] | None:
    try:
        from stimuli.window import KEY_NAMES
    except Exception:  # pragma: no cover  (glfw missing: fall back to the syntax check)
        return None
    return frozenset(KEY_NAMES.values())


def _keys(name: str, value) -> tuple[str, ...]:
    keys = tuple(value)
    if not keys:
        raise ValueError(f"{name}=[]: must list at least one key")
    known = _glfw_key_names()
    for k in keys:
        if _KEY_NAME.fullmatch(k) is None or (known is not None and k not in known):
            raise ValueError(f"{name}={list(keys)!r}: {k!r} is not a key name (glfw names in lower case: "
                             "'y', 'n', 'space', 'escape', 'left', 'kp_1', ...)")
    if len(set(keys)) != len(keys):
        raise ValueError(f"{name}={list(keys)!r}: lists a key twice")
    return keys


def _disjoint(groups: dict[str, tuple[str, ...]]) -> None:
    names = list(groups)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            both = sorted(set(groups[a]) & set(groups[b]))
            if both:
                raise ValueError(f"{b}={list(groups[b])!r}: key {both[0]!r} is also in {a} (each key has one meaning)")


def _put(obj, name, value) -> None:
    object.__setattr__(obj, name, value)


# --------------------------------------------------------------------------- sections shared by every kind


@dataclass(frozen=True)
class DisplaySpec:
    """``[display]``: the screen, the observer's distance, and how linear light becomes display codes.

    Parameters
    ----------
    resolution_px : (int, int)
        Screen resolution; a full-screen window must have exactly this size.  Width even.
    diagonal_in : float, inches
        Screen diagonal.
    viewing_distance_cm : float, cm
        Observer to screen.
    gamma : float, optional
        Display gamma (``GammaTransfer``); default 2.2 when no calibration is given.
    calibration : str, optional
        Measured grey ramp (JSON, ``stimuli.transfer`` format), relative to the protocol file.
        Exclusive with ``gamma``.
    bits_per_channel : {8, 10}
    dither : bool
        Ordered dithering below one code step (sub-LSB contrast).
    background : float, linear luminance in [0, 1]
        Around the stimuli and on the blank screen between trials.
    """

    resolution_px: tuple[int, int] = (1920, 1080)
    diagonal_in: float = 23.0
    viewing_distance_cm: float = 100.0
    gamma: float | None = None
    calibration: str | None = None
    bits_per_channel: int = 8
    dither: bool = True
    background: float = 0.0

    def __post_init__(self) -> None:
        _put(self, "resolution_px", _size("resolution_px", self.resolution_px, even_width=True))
        _put(self, "diagonal_in", _finite("diagonal_in", self.diagonal_in, lo=1.0, hi=1000.0))
        _put(self, "viewing_distance_cm", _finite("viewing_distance_cm", self.viewing_distance_cm, lo=1.0, hi=10000.0))
        if self.gamma is not None:
            _put(self, "gamma", _finite("gamma", self.gamma, lo=0.1, hi=10.0))
        if self.calibration is not None:
            if not str(self.calibration).strip():
                raise ValueError(f"calibration={self.calibration!r}: must be a file path")
            if self.gamma is not None:
                raise ValueError(f"calibration={self.calibration!r}: give either gamma or calibration, not both")
        if self.bits_per_channel not in (8, 10) or isinstance(self.bits_per_channel, bool):
            raise ValueError(f"bits_per_channel={self.bits_per_channel!r}: must be 8 or 10")
        _put(self, "background", _finite("background", self.background, lo=0.0, hi=1.0))

    @property
    def transfer_gamma(self) -> float | None:
        """The gamma used (2.2 by default), or None with a calibration file."""
        if self.calibration is not None:
            return None
        return 2.2 if self.gamma is None else self.gamma

    def display(self) -> Display:
        """The :class:`jnd.display.Display` of this screen and observer."""
        return Display.from_diagonal_in(self.diagonal_in, resolution_px=self.resolution_px,
                                        viewing_distance_cm=self.viewing_distance_cm)


@dataclass(frozen=True)
class InstructionsSpec:
    """``[instructions]``: the texts of the screens (drawn with Pillow), and their size and luminance.

    ``{yes}``, ``{no}``, ``{start}``, ``{pause}``, ``{resume}``, ``{abort}`` and ``{ratings}`` in a
    text are replaced by the configured key names.
    """

    text: str = ("Two images will appear side by side.\n"
                 "Press {yes} if you see any difference between them, {no} if you do not.\n"
                 "Press {pause} at any time to pause.\n\nPress {start} to begin.")
    pause_text: str = "Paused.\n\nPress {resume} to continue, {abort} to stop (the session can be resumed later)."
    end_text: str = "Thank you: the session is complete."
    font_px: int = 36
    luminance: float = 0.8

    def __post_init__(self) -> None:
        for name in ("text", "pause_text", "end_text"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name}={getattr(self, name)!r}: must be a string")
        _put(self, "font_px", _int_in("font_px", self.font_px, 8, 200))
        _put(self, "luminance", _finite("luminance", self.luminance, lo=0.0, hi=1.0))


# --------------------------------------------------------------------------- Yes/No sections


@dataclass(frozen=True)
class QuestSpec:
    """``[quest]``: the settings shared by every staircase of a Yes/No session (Psychtoolbox's QuestCreate).

    Intensities are log10 of the stimulus contrast (CSF: the displaced pair's Michelson contrast;
    masking: the increment ``delta_c`` over the mask).  ``t_guess`` is per condition.

    Parameters
    ----------
    n_trials : int
        Trials per condition (the paper: 20), unless a condition sets its own.
    t_guess_sd : float, log10 units
        Prior SD.
    p_threshold, beta, delta, gamma, grain, range
        As :class:`quest.QuestParams`; ``gamma`` is the false-alarm rate QUEST assumes, ``delta`` its
        lapse fraction (lapse rate = ``delta * (1 - gamma)``).  With ``p_threshold = gamma + (1 -
        gamma - lapse) * (1 - 1/e)`` QUEST's threshold is the ``T`` of Eq. (11).
    method : {"quantile", "mean", "mode"}
        Placement rule.
    min_contrast, max_contrast : float, linear contrast
        Hardware bounds of the commanded contrast: QUEST's suggestion is clamped into
        ``[log10 min_contrast, log10 max_contrast]`` (``min_intensity``, ``max_intensity``).
    """

    n_trials: int
    t_guess_sd: float
    p_threshold: float
    beta: float
    delta: float
    gamma: float
    grain: float = 0.01
    range: float = 5.0
    method: QuestMethod = "quantile"
    min_contrast: float = 1e-4
    max_contrast: float = 0.9

    def __post_init__(self) -> None:
        _put(self, "n_trials", _int_in("n_trials", self.n_trials, 1, 10000))
        _put(self, "t_guess_sd", _finite("t_guess_sd", self.t_guess_sd, lo=0.0, lo_open=True, hi=10.0))
        _put(self, "p_threshold", _finite("p_threshold", self.p_threshold, lo=0.0, hi=1.0, lo_open=True, hi_open=True))
        _put(self, "beta", _finite("beta", self.beta, lo=0.0, lo_open=True, hi=100.0))
        _put(self, "delta", _finite("delta", self.delta, lo=0.0, hi=0.5))
        _put(self, "gamma", _finite("gamma", self.gamma, lo=0.0, hi=0.5))
        _put(self, "grain", _finite("grain", self.grain, lo=0.0, lo_open=True, hi=0.1))
        _put(self, "range", _finite("range", self.range, lo=0.0, lo_open=True, hi=20.0))
        if self.method not in METHODS:
            raise ValueError(f"method={self.method!r}: must be one of {', '.join(METHODS)}")
        _put(self, "min_contrast", _finite("min_contrast", self.min_contrast, lo=0.0, lo_open=True, hi=1.0, hi_open=True))
        _put(self, "max_contrast", _finite("max_contrast", self.max_contrast, lo=0.0, lo_open=True, hi=1.0, hi_open=True))
        if self.min_contrast >= self.max_contrast:
            raise ValueError(f"min_contrast={self.min_contrast!r}: must be < max_contrast={self.max_contrast!r}")
        self.quest_params(0.0)  # composite checks (gamma < p_threshold, ...), in QUEST's own words

    @property
    def min_intensity(self) -> float:
        """``log10(min_contrast)``."""
        return math.log10(self.min_contrast)

    @property
    def max_intensity(self) -> float:
        """``log10(max_contrast)``."""
        return math.log10(self.max_contrast)

    def quest_params(self, t_guess: float) -> QuestParams:
        """The :class:`quest.QuestParams` of a staircase whose prior is centred on ``t_guess`` (log10)."""
        return QuestParams(t_guess, self.t_guess_sd, p_threshold=self.p_threshold, beta=self.beta, delta=self.delta,
                           gamma=self.gamma, grain=self.grain, range=self.range, min_intensity=self.min_intensity,
                           max_intensity=self.max_intensity)

    def to_dict(self) -> dict:
        """The sidecar's ``quest`` object: everything but ``t_guess`` (per condition) to replay a staircase."""
        return {
            "p_threshold": self.p_threshold, "beta": self.beta, "delta": self.delta, "gamma": self.gamma,
            "grain": self.grain, "range": self.range, "t_guess_sd": self.t_guess_sd, "method": self.method,
            "min_intensity": self.min_intensity, "max_intensity": self.max_intensity, "n_trials": self.n_trials,
            "intensity_units": "log10 contrast (csf: stimulus contrast; masking: increment delta_c)",
        }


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
        _put(self, "sessions_per_participant", _int_in("sessions_per_participant", self.sessions_per_participant, 1, 9999))
        if self.order not in typing.get_args(Order):
            raise ValueError(f"order={self.order!r}: must be one of {', '.join(typing.get_args(Order))}")
        _put(self, "intertrial_s", _finite("intertrial_s", self.intertrial_s, lo=0.0, hi=60.0))
        _put(self, "stimulus_duration_s", _finite("stimulus_duration_s", self.stimulus_duration_s, lo=0.0, hi=600.0))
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
            _put(self, name, _keys(name, getattr(self, name)))
        _disjoint({"yes": self.yes, "no": self.no, "pause": self.pause})
        _disjoint({"resume": self.resume, "abort": self.abort})
        _disjoint({"start": self.start, "pause": self.pause})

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
        _put(self, "tilt_deg", _finite("tilt_deg", self.tilt_deg, lo=0.0, hi=80.0))
        _put(self, "light_polar_deg", _finite("light_polar_deg", self.light_polar_deg, lo=0.0, hi=90.0,
                                              lo_open=True, hi_open=True))
        _put(self, "extent_deg", _finite("extent_deg", self.extent_deg, lo=0.0, lo_open=True, hi=60.0))


@dataclass(frozen=True)
class MaskingStimulusSpec:
    """``[stimulus]`` of the masking experiment.

    Parameters
    ----------
    frequency_cpd : float, cycles per degree
        Frequency of the target pair (the paper: about 2).
    subdivisions : int
        Of the icosahedron (the paper: 3).
    csf_threshold_source : {"params", "participant"}
        Where the CSF threshold at ``frequency_cpd`` that scales the mask contrasts comes from:
        ``params`` = the perceptual model (``--params`` file, else the paper's Eq. 6);
        ``participant`` = the participant's own completed CSF sessions in the same data folder
        (:mod:`experiments.csf_threshold`).
    csf_task : str
        Task label of those CSF logs.
    """

    frequency_cpd: float = 2.0
    subdivisions: int = 3
    csf_threshold_source: CsfSource = "participant"
    csf_task: str = "csf"

    def __post_init__(self) -> None:
        _put(self, "frequency_cpd", _finite("frequency_cpd", self.frequency_cpd, lo=0.0, lo_open=True, hi=64.0))
        _put(self, "subdivisions", _int_in("subdivisions", self.subdivisions, 1, 6))
        if self.csf_threshold_source not in typing.get_args(CsfSource):
            raise ValueError(f"csf_threshold_source={self.csf_threshold_source!r}: must be one of "
                             f"{', '.join(typing.get_args(CsfSource))}")
        try:
            check_task(self.csf_task)
        except IdError as exc:
            raise ValueError(f"csf_task={self.csf_task!r}: {str(exc).split(': ', 1)[1]}") from None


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
        _put(self, "frequency_cpd", _finite("frequency_cpd", self.frequency_cpd, lo=0.0, lo_open=True, hi=64.0))
        _put(self, "t_guess", _finite("t_guess", self.t_guess, lo=-6.0, hi=0.0))
        if self.n_trials is not None:
            _put(self, "n_trials", _int_in("n_trials", self.n_trials, 1, 10000))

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
        Mask contrast over the CSF threshold at the stimulus frequency (the paper: 0.6 to 4).
    t_guess_norm : float, log10
        QUEST's prior mean of ``delta_c`` over that CSF threshold, log10 (the paper's masking:
        ``log10(masking(mask_contrast_norm))``, Eq. 7); ``t_guess = t_guess_norm + log10(T_csf)``.
    dummy : bool
    n_trials : int, optional
    """

    mask_contrast_norm: float
    t_guess_norm: float
    dummy: bool = False
    n_trials: int | None = None

    def __post_init__(self) -> None:
        _put(self, "mask_contrast_norm", _finite("mask_contrast_norm", self.mask_contrast_norm, lo=0.0, lo_open=True,
                                                 hi=1000.0))
        _put(self, "t_guess_norm", _finite("t_guess_norm", self.t_guess_norm, lo=-3.0, hi=3.0))
        if self.n_trials is not None:
            _put(self, "n_trials", _int_in("n_trials", self.n_trials, 1, 10000))

    @property
    def base_id(self) -> str:
        """``m0.600``: ``m`` and the normalised mask contrast with three decimals."""
        return f"m{self.mask_contrast_norm:.3f}"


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
        _put(self, "false_alarm_rate", _finite("false_alarm_rate", self.false_alarm_rate, lo=0.0, hi=1.0, hi_open=True))
        _put(self, "lapse_rate", _finite("lapse_rate", self.lapse_rate, lo=0.0, hi=1.0, hi_open=True))
        if self.false_alarm_rate + self.lapse_rate >= 1.0:
            raise ValueError(f"lapse_rate={self.lapse_rate!r}: false_alarm_rate + lapse_rate must be < 1")
        _put(self, "viewport_px", _size("viewport_px", self.viewport_px))


def _condition_ids(conditions) -> tuple[str, ...]:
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
class _YesNoProtocol:
    """Fields shared by the CSF and masking protocols (see :func:`load_protocol`)."""

    schema_version: int
    kind: str
    task: str
    description: str = ""
    display: DisplaySpec = field(default_factory=DisplaySpec)
    session: YesNoSessionSpec = field(default_factory=YesNoSessionSpec)
    keys: YesNoKeys = field(default_factory=YesNoKeys)
    quest: QuestSpec
    simulation: YesNoSimulationSpec = field(default_factory=YesNoSimulationSpec)
    instructions: InstructionsSpec = field(default_factory=InstructionsSpec)
    source: Path | None = field(default=None, metadata={"toml": False})
    sha256: str | None = field(default=None, metadata={"toml": False})

    method = "yesno"

    def __post_init__(self) -> None:
        if self.schema_version != SCHEMA_VERSION:
            raise ValueError(f"schema_version={self.schema_version!r}: this jndlab reads schema_version {SCHEMA_VERSION}")
        try:
            check_task(self.task)
        except IdError as exc:
            raise ValueError(f"task={self.task!r}: {str(exc).split(': ', 1)[1]}") from None
        if not self.conditions:
            raise ValueError("conditions=[]: must list at least one condition")
        if all(c.dummy for c in self.conditions):
            raise ValueError("conditions: every condition is a dummy; at least one must be measured")
        _condition_ids(self.conditions)

    @property
    def condition_ids(self) -> tuple[str, ...]:
        return _condition_ids(self.conditions)

    def n_trials_of(self, condition) -> int:
        return self.quest.n_trials if condition.n_trials is None else condition.n_trials

    def resolve(self, path: str) -> Path:
        """A path of the protocol (calibration, ...) relative to the protocol file's folder."""
        p = Path(path)
        if p.is_absolute() or self.source is None:
            return p
        return self.source.parent / p


@dataclass(frozen=True, kw_only=True)
class CsfProtocol(_YesNoProtocol):
    """The CSF experiment (§3.3.1): a plane with one displaced vertex, one staircase per frequency."""

    stimulus: CsfStimulusSpec = field(default_factory=CsfStimulusSpec)
    conditions: tuple[CsfCondition, ...]

    def __post_init__(self) -> None:
        if self.kind != "csf":
            raise ValueError(f"kind={self.kind!r}: must be 'csf' for a CsfProtocol")
        super().__post_init__()


@dataclass(frozen=True, kw_only=True)
class MaskingProtocol(_YesNoProtocol):
    """The masking experiment (§3.3.2): a subdivided icosahedron, one staircase per mask contrast."""

    stimulus: MaskingStimulusSpec = field(default_factory=MaskingStimulusSpec)
    conditions: tuple[MaskingCondition, ...]

    def __post_init__(self) -> None:
        if self.kind != "masking":
            raise ValueError(f"kind={self.kind!r}: must be 'masking' for a MaskingProtocol")
        super().__post_init__()


# --------------------------------------------------------------------------- rating (validation) sections


@dataclass(frozen=True)
class RatingSessionSpec:
    """``[session]`` of the rating experiment (§5.2).

    Parameters
    ----------
    sessions_per_participant : int
    n_dummy_trials : int
        Trials shown first and marked ``dummy = 1`` (the paper: 5); drawn at random from the
        stimulus list (they are shown again later as measured trials).
    min_interaction_s : float, seconds
        A rating is accepted only this long after the pair appeared (the paper: 10 s of
        interaction); earlier rating keys are ignored and counted (``n_early_keys``).
    lights : list of {"front", "top-left"}
        Lights fixed to the camera.
    light_assignment : {"per-session", "crossed"}
        ``per-session`` (the paper ran the experiment twice, once per light): session ``n`` uses
        ``lights[(n - 1) % len(lights)]``; ``crossed``: every stimulus under every light in each session.
    intertrial_s : float, seconds
    """

    sessions_per_participant: int = 2
    n_dummy_trials: int = 5
    min_interaction_s: float = 10.0
    lights: tuple[LightName, ...] = ("front", "top-left")
    light_assignment: LightAssignment = "per-session"
    intertrial_s: float = 0.5

    def __post_init__(self) -> None:
        _put(self, "sessions_per_participant", _int_in("sessions_per_participant", self.sessions_per_participant, 1, 9999))
        _put(self, "n_dummy_trials", _int_in("n_dummy_trials", self.n_dummy_trials, 0, 1000))
        _put(self, "min_interaction_s", _finite("min_interaction_s", self.min_interaction_s, lo=0.0, hi=3600.0))
        lights = tuple(self.lights)
        if not lights or any(x not in typing.get_args(LightName) for x in lights) or len(set(lights)) != len(lights):
            raise ValueError(f"lights={list(lights)!r}: must list distinct lights among "
                             f"{', '.join(typing.get_args(LightName))}")
        _put(self, "lights", lights)
        if self.light_assignment not in typing.get_args(LightAssignment):
            raise ValueError(f"light_assignment={self.light_assignment!r}: must be one of "
                             f"{', '.join(typing.get_args(LightAssignment))}")
        _put(self, "intertrial_s", _finite("intertrial_s", self.intertrial_s, lo=0.0, hi=60.0))

    def lights_of(self, session: int) -> tuple[str, ...]:
        """The lights of session number ``session``."""
        if self.light_assignment == "crossed":
            return self.lights
        return (self.lights[(session - 1) % len(self.lights)],)


@dataclass(frozen=True)
class RatingKeys:
    """``[keys]`` of the rating experiment: the six rating keys (0 to 5), rotation, start/pause/resume/abort.

    ``ratings_keypad = true`` also accepts the keypad's ``kp_0`` to ``kp_5``.
    """

    ratings: tuple[str, ...] = ("0", "1", "2", "3", "4", "5")
    ratings_keypad: bool = True
    rotate_left: tuple[str, ...] = ("left",)
    rotate_right: tuple[str, ...] = ("right",)
    rotate_up: tuple[str, ...] = ("up",)
    rotate_down: tuple[str, ...] = ("down",)
    start: tuple[str, ...] = ("space",)
    pause: tuple[str, ...] = ("escape",)
    resume: tuple[str, ...] = ("space",)
    abort: tuple[str, ...] = ("q",)

    def __post_init__(self) -> None:
        names = ("ratings", "rotate_left", "rotate_right", "rotate_up", "rotate_down", "start", "pause", "resume",
                 "abort")
        for name in names:
            _put(self, name, _keys(name, getattr(self, name)))
        if len(self.ratings) != 6:
            raise ValueError(f"ratings={list(self.ratings)!r}: must list 6 keys, for the ratings 0 to 5")
        _disjoint({"ratings": self.rating_keys(), "rotate_left": self.rotate_left, "rotate_right": self.rotate_right,
                   "rotate_up": self.rotate_up, "rotate_down": self.rotate_down, "pause": self.pause})
        _disjoint({"resume": self.resume, "abort": self.abort})

    def rating_keys(self) -> tuple[str, ...]:
        keys = self.ratings
        if self.ratings_keypad:
            keys = keys + tuple(f"kp_{k}" for k in range(6) if f"kp_{k}" not in keys)
        return keys

    def rating_of(self, key: str) -> int | None:
        """The rating (0 to 5) a key gives, or None."""
        if key in self.ratings:
            return self.ratings.index(key)
        if self.ratings_keypad and re.fullmatch(r"kp_[0-5]", key):
            return int(key[3])
        return None

    def names(self) -> dict[str, str]:
        out = {k: " or ".join(n.upper() for n in getattr(self, k)) for k in ("start", "pause", "resume", "abort")}
        out["ratings"] = ", ".join(n.upper() for n in self.ratings)
        return out


@dataclass(frozen=True)
class ViewSpec:
    """``[view]``: the camera of the rating experiment (both meshes seen through it: a synchronised viewpoint).

    The initial camera is :meth:`jnd.display.Camera.framing` of the reference (the JND model's
    default camera): on its +z side at ``camera_distance_factor`` times its bounding-box diagonal.
    Dragging with the mouse (any button) orbits it around the mesh, as do the arrow keys.

    Parameters
    ----------
    fov_deg : float, degrees
    camera_distance_factor : float
        Camera distance over the bounding-box diagonal (1 as the JND model's default).
    rotation_speed_deg_s : float, degrees per second
        While a rotation key is held.
    max_pitch_deg : float, degrees
        Largest elevation above or below the initial view.
    mouse_deg_per_px : float, degrees per pixel
        Orbit per pixel of mouse drag.
    """

    fov_deg: float = 60.0
    camera_distance_factor: float = 1.0
    rotation_speed_deg_s: float = 45.0
    max_pitch_deg: float = 80.0
    mouse_deg_per_px: float = 0.3

    def __post_init__(self) -> None:
        _put(self, "fov_deg", _finite("fov_deg", self.fov_deg, lo=1.0, hi=150.0))
        _put(self, "camera_distance_factor", _finite("camera_distance_factor", self.camera_distance_factor, lo=0.1, hi=100.0))
        _put(self, "rotation_speed_deg_s", _finite("rotation_speed_deg_s", self.rotation_speed_deg_s, lo=0.0, lo_open=True,
                                                   hi=720.0))
        _put(self, "max_pitch_deg", _finite("max_pitch_deg", self.max_pitch_deg, lo=0.0, hi=89.0))
        _put(self, "mouse_deg_per_px", _finite("mouse_deg_per_px", self.mouse_deg_per_px, lo=0.0, lo_open=True, hi=10.0))


@dataclass(frozen=True)
class StimuliSpec:
    """``[stimuli]``: the stimulus list (TSV, :func:`load_stimulus_list`), relative to the protocol file."""

    list: str

    def __post_init__(self) -> None:
        if not isinstance(self.list, str) or not self.list.strip():
            raise ValueError(f"list={self.list!r}: must be the path of a stimulus list file")


@dataclass(frozen=True)
class RaterSimulationSpec:
    """``[simulation]`` of the rating experiment: the simulated rater (:class:`experiments.observers.SimulatedRater`).

    Parameters
    ----------
    s50 : float
        JND score (Eq. 19) rated 2.5 on average.
    exponent : float
        Steepness of the rating curve ``5 * S**k / (S**k + s50**k)``.
    noise_sd : float, rating units
        SD of the Gaussian noise added before rounding.
    response_time_s : float, seconds
        When the rater first presses a rating key (if before ``min_interaction_s``, it is refused and
        the rater presses again just after).
    score_light : {"trial", "independent"}
        The JND of the score under the trial's light, or the light-independent JND.
    viewport_px : (int, int)
        Each offscreen viewport of the simulated session.
    """

    s50: float = 1.5
    exponent: float = 2.0
    noise_sd: float = 0.5
    response_time_s: float = 12.0
    score_light: ScoreLight = "trial"
    viewport_px: tuple[int, int] = (320, 360)

    def __post_init__(self) -> None:
        _put(self, "s50", _finite("s50", self.s50, lo=0.0, lo_open=True, hi=1e6))
        _put(self, "exponent", _finite("exponent", self.exponent, lo=0.0, lo_open=True, hi=100.0))
        _put(self, "noise_sd", _finite("noise_sd", self.noise_sd, lo=0.0, hi=10.0))
        _put(self, "response_time_s", _finite("response_time_s", self.response_time_s, lo=0.0, hi=3600.0))
        if self.score_light not in typing.get_args(ScoreLight):
            raise ValueError(f"score_light={self.score_light!r}: must be one of {', '.join(typing.get_args(ScoreLight))}")
        _put(self, "viewport_px", _size("viewport_px", self.viewport_px))


@dataclass(frozen=True)
class StimulusEntry:
    """One line of the stimulus list: a reference mesh, its noisy version, and how the noise was made.

    Attributes
    ----------
    reference, stimulus : str
        Paths as written in the list (relative to the list file); logged as they are.
    reference_path, stimulus_path : Path
        Resolved paths.
    noise_method : str
        E.g. ``jnd``, ``roughness``, ``uniform``.
    noise_level : float
        The noise's level (the paper's beta: 1 or 2).
    direction : str
        ``normal`` or ``random``.
    model : str
        Name of the reference model (default: the reference file's stem).
    mrms : float or None
        MRMS of the stimulus against the reference (relative to the bounding-box diagonal), if listed.
    jnd_score : float or None
        Eq. (19) score, if listed (the simulated rater computes it otherwise).
    line : int
        Line number in the list file.
    """

    reference: str
    stimulus: str
    noise_method: str
    noise_level: float
    direction: str
    model: str
    reference_path: Path
    stimulus_path: Path
    mrms: float | None = None
    jnd_score: float | None = None
    line: int = 0


@dataclass(frozen=True, kw_only=True)
class RatingProtocol:
    """The validation experiment (§5): rate the visibility of noise 0 to 5, reference left, noisy right."""

    schema_version: int
    kind: str
    task: str
    description: str = ""
    display: DisplaySpec = field(default_factory=lambda: DisplaySpec(viewing_distance_cm=50.0))
    session: RatingSessionSpec = field(default_factory=RatingSessionSpec)
    keys: RatingKeys = field(default_factory=RatingKeys)
    view: ViewSpec = field(default_factory=ViewSpec)
    stimuli: StimuliSpec
    simulation: RaterSimulationSpec = field(default_factory=RaterSimulationSpec)
    instructions: InstructionsSpec = field(default_factory=lambda: InstructionsSpec(text=(
        "Two meshes will appear side by side: the reference on the left, a noisy copy on the right.\n"
        "Rotate them with the arrow keys and rate how visible the noise is, from 0 (invisible) to 5 "
        "(clearly visible), with the keys {ratings}.\nA rating is accepted after 10 seconds.\n"
        "Press {pause} at any time to pause.\n\nPress {start} to begin.")))
    source: Path | None = field(default=None, metadata={"toml": False})
    sha256: str | None = field(default=None, metadata={"toml": False})
    entries: tuple[StimulusEntry, ...] = field(default=(), metadata={"toml": False})
    stimuli_sha256: str | None = field(default=None, metadata={"toml": False})

    method = "rating"

    def __post_init__(self) -> None:
        if self.schema_version != SCHEMA_VERSION:
            raise ValueError(f"schema_version={self.schema_version!r}: this jndlab reads schema_version {SCHEMA_VERSION}")
        if self.kind != "validation":
            raise ValueError(f"kind={self.kind!r}: must be 'validation' for a RatingProtocol")
        try:
            check_task(self.task)
        except IdError as exc:
            raise ValueError(f"task={self.task!r}: {str(exc).split(': ', 1)[1]}") from None

    def resolve(self, path: str) -> Path:
        p = Path(path)
        if p.is_absolute() or self.source is None:
            return p
        return self.source.parent / p


Protocol = CsfProtocol | MaskingProtocol | RatingProtocol
_CLASSES = {"csf": CsfProtocol, "masking": MaskingProtocol, "validation": RatingProtocol}


# --------------------------------------------------------------------------- the TOML loader


_PLURALS = {bool: "booleans", int: "whole numbers", float: "numbers", str: "strings"}


def _type_name(hint, *, plural: bool = False) -> str:
    origin = typing.get_origin(hint)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(hint))
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _type_name(args[0])
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            inner = args[0]
            if dataclasses.is_dataclass(inner):
                return "an array of tables"
            return f"a list of {_type_name(inner, plural=True)}"
        return f"a list of {len(args)} {_type_name(args[0], plural=True)}"
    if dataclasses.is_dataclass(hint):
        return "tables" if plural else "a table"
    if plural:
        return _PLURALS.get(hint, str(hint))
    return {bool: "true or false", int: "a whole number", float: "a number", str: "a string"}.get(hint, str(hint))


def _coerce(value, hint, *, key: str, source: str):
    """``value`` (as TOML parsed it) checked against the annotation ``hint``; ProtocolError on a wrong type."""
    origin = typing.get_origin(hint)
    bad = ProtocolError(f"{source}: {key}={value!r}: expected {_type_name(hint)}")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _coerce(value, args[0], key=key, source=source)
    if origin is Literal:
        if value not in typing.get_args(hint) or not isinstance(value, type(typing.get_args(hint)[0])):
            raise bad
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise bad
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], key=f"{key}[{k}]", source=source) for k, v in enumerate(value))
        if len(value) != len(args):
            raise bad
        return tuple(_coerce(v, a, key=f"{key}[{k}]", source=source) for k, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, where=key, source=source)
    if hint is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise bad
        return value
    raise TypeError(f"protocol schema: unsupported annotation {hint!r}")  # pragma: no cover


_FIELD_MESSAGE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(\[\d+\])?=")


def _build(cls, table, *, where: str, source: str):
    """Construct dataclass ``cls`` from a TOML table: unknown/missing keys, types, then its own checks."""
    if not isinstance(table, dict):
        raise ProtocolError(f"{source}: {where or 'the file'}={table!r}: expected a table")
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init and f.metadata.get("toml", True)]
    names = [f.name for f in fields]
    prefix = f"{where}." if where else ""
    unknown = [k for k in table if k not in names]
    if unknown:
        section = f"[{where}]" if where else "the top level"
        raise ProtocolError(f"{source}: unknown key {prefix + unknown[0]!r} (allowed in {section}: {', '.join(names)})")
    kwargs = {}
    for f in fields:
        if f.name in table:
            kwargs[f.name] = _coerce(table[f.name], hints[f.name], key=prefix + f.name, source=source)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ProtocolError(f"{source}: missing key {prefix + f.name!r} ({_type_name(hints[f.name])})")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        message = str(exc).strip().splitlines()[0]
        if _FIELD_MESSAGE.match(message):
            raise ProtocolError(f"{source}: {prefix}{message}") from None
        raise ProtocolError(f"{source}: [{where or 'top level'}] {message}") from None


def protocol_from_dict(data: dict, *, source: str = "protocol", path: Path | None = None, sha256: str | None = None):
    """Build the protocol dataclass of ``data`` (parsed TOML); errors name ``source`` and the key."""
    if not isinstance(data, dict):
        raise ProtocolError(f"{source}: expected a table at the top level")
    if "schema_version" not in data:
        raise ProtocolError(f"{source}: missing key 'schema_version' (expected {SCHEMA_VERSION})")
    version = data["schema_version"]
    if version != SCHEMA_VERSION or isinstance(version, bool):
        raise ProtocolError(f"{source}: schema_version={version!r}: this jndlab reads schema_version {SCHEMA_VERSION}")
    kind = data.get("kind")
    if kind is None:
        raise ProtocolError(f"{source}: missing key 'kind' (one of {', '.join(map(repr, KINDS))})")
    if kind not in _CLASSES:
        raise ProtocolError(f"{source}: kind={kind!r}: expected one of {', '.join(map(repr, KINDS))}")
    protocol = _build(_CLASSES[kind], data, where="", source=source)
    return dataclasses.replace(protocol, source=path, sha256=sha256)


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_protocol(path) -> Protocol:
    """Read and validate a protocol file (and, for ``validation``, its stimulus list).

    Returns
    -------
    CsfProtocol, MaskingProtocol or RatingProtocol
        With ``source`` (the path) and ``sha256`` (of the file's bytes) set.

    Raises
    ------
    ProtocolError
        One line naming the file and the key.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ProtocolError(f"{path}: no such protocol file") from None
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ProtocolError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{path}: not valid TOML ({exc})") from None
    protocol = protocol_from_dict(data, source=str(path), path=path, sha256=hashlib.sha256(raw).hexdigest())
    if isinstance(protocol, RatingProtocol):
        list_path = protocol.resolve(protocol.stimuli.list)
        entries = load_stimulus_list(list_path)
        protocol = dataclasses.replace(protocol, entries=entries, stimuli_sha256=file_sha256(list_path))
        from .design import check_rating_feasible

        try:
            check_rating_feasible(protocol)
        except ValueError as exc:
            raise ProtocolError(f"{path}: {exc}") from None
    return protocol


# --------------------------------------------------------------------------- the stimulus list (validation)

#: Columns of the stimulus list: required, then optional.
STIMULUS_LIST_REQUIRED = ("reference", "stimulus", "noise_method", "noise_level", "direction")
STIMULUS_LIST_OPTIONAL = ("model", "mrms", "jnd_score")


def load_stimulus_list(path) -> tuple[StimulusEntry, ...]:
    """Read a stimulus list: a tab-separated file with a header line, ``#`` comment lines allowed.

    Columns: ``reference``, ``stimulus`` (mesh paths, relative to the list file), ``noise_method``,
    ``noise_level`` (a number), ``direction``, and optionally ``model`` (default: the reference
    file's stem), ``mrms`` and ``jnd_score`` (numbers or ``n/a``).  The mesh files are not read
    here (they are checked when a session starts).

    Raises
    ------
    ProtocolError
        Naming the file, the line and the column.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProtocolError(f"{path}: no such stimulus list") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"{path}: cannot read ({exc})") from None
    header = None
    entries = []
    for k, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in line.split("\t")]
        if header is None:
            header = cells
            allowed = STIMULUS_LIST_REQUIRED + STIMULUS_LIST_OPTIONAL
            for c in header:
                if c not in allowed:
                    raise ProtocolError(f"{path}: line {k}: unknown column {c!r} (allowed: {', '.join(allowed)})")
            for c in STIMULUS_LIST_REQUIRED:
                if c not in header:
                    raise ProtocolError(f"{path}: line {k}: missing column {c!r} (required: "
                                        f"{', '.join(STIMULUS_LIST_REQUIRED)})")
            if len(set(header)) != len(header):
                raise ProtocolError(f"{path}: line {k}: a column is named twice")
            continue
        if len(cells) != len(header):
            raise ProtocolError(f"{path}: line {k}: {len(cells)} tab-separated fields where the header has {len(header)}")
        row = dict(zip(header, cells))
        for c in ("reference", "stimulus", "noise_method", "direction"):
            if not row[c] or row[c] == "n/a":
                raise ProtocolError(f"{path}: line {k}: column {c!r} is empty")
        numbers = {}
        for c in ("noise_level", "mrms", "jnd_score"):
            if c not in row or (c != "noise_level" and row[c] == "n/a"):
                numbers[c] = None
                continue
            try:
                v = float(row[c])
            except ValueError:
                v = float("nan")
            if not math.isfinite(v) or v < 0:
                raise ProtocolError(f"{path}: line {k}: column {c!r} is {row[c]!r}, expected a number >= 0"
                                    + ("" if c == "noise_level" else " or n/a"))
            numbers[c] = v
        model = row.get("model") or Path(row["reference"]).stem
        entries.append(StimulusEntry(
            reference=row["reference"], stimulus=row["stimulus"], noise_method=row["noise_method"],
            noise_level=numbers["noise_level"], direction=row["direction"], model=model,
            reference_path=path.parent / row["reference"], stimulus_path=path.parent / row["stimulus"],
            mrms=numbers["mrms"], jnd_score=numbers["jnd_score"], line=k,
        ))
    if header is None:
        raise ProtocolError(f"{path}: empty stimulus list (no header line)")
    if not entries:
        raise ProtocolError(f"{path}: the stimulus list has no stimuli")
    seen = {}
    for e in entries:
        if e.stimulus in seen:
            raise ProtocolError(f"{path}: line {e.line}: stimulus {e.stimulus!r} is already listed on line {seen[e.stimulus]}")
        seen[e.stimulus] = e.line
    return tuple(entries)


def paper_csf_t_guess(frequency_cpd: float) -> float:
    """``log10(1 / csf(f))`` with the paper's CSF (Eq. 6): the ``t_guess`` the protocols list."""
    from jnd.perception import CSF

    return float(np.log10(1.0 / CSF()(frequency_cpd)))
