"""Yes/No QUEST sessions (the paper's CSF and masking experiments, §3.3): conditions, stimuli, the trial loop, and who answers.

One trial::

    x = quest.next_intensity(method)              # log10 contrast, clamped to [min, max]_contrast
    stimulus = build(condition, 10**x)           # stimuli.csf / stimuli.masking, for this viewport
    dc = achieved contrast                        # csf: stimulus.contrast; masking: stimulus.delta_contrast
    answer = presenter.trial(stimulus)            # a person at a glfw window, or a model observer
    used = quest.update(log10(dc), answer)        # QUEST learns from what was shown, not what was asked
    log.append(row)                               # flushed and fsynced before the next trial

Conditions.  CSF: one per ``[[conditions]]`` frequency, ``t_guess`` from the protocol.  Masking: the
protocol lists normalised mask contrasts ``c~`` and ``t_guess_norm``; with the CSF threshold
``T_csf`` at the condition's frequency (:mod:`experiments.csf_threshold`; the stimulus frequency, or the
condition's own in the preliminary check at several frequencies) the mask contrast is
``c~ * T_csf`` and ``t_guess = t_guess_norm + log10(T_csf)``.  The resolved conditions are written to
the sidecar at the start and read back from it on resume (a CSF session added meanwhile does not
change a running masking session).

Before the first trial every condition's stimulus is built once at ``quest.max_contrast`` (and the
masking mask contrasts checked), so an unreachable setting is an error before anyone sits down.

Presenters.  :class:`WindowPresenter` (human): a glfw window, full screen by default, with the
instruction, pause and end screens drawn by Pillow; each trial is a blank ``intertrial_s``, then the
pair (reference left, test right) until a yes/no key (or for ``stimulus_duration_s``, then blank);
Esc pauses (resume, or abort: the log stays resumable and the sidecar says ``aborted``).  Keys
pressed before the pair appeared are discarded.  The response time is the glfw time of the key
event minus the time the swap that showed the pair returned (no vsync is assumed: Xvfb ignores it).

:class:`SimulatedPresenter`: the same trials rendered offscreen (EGL) into a small viewport
(``simulation.viewport_px`` per stimulus, 160x180 by default), the answer from a
:class:`experiments.observers.SimulatedObserver` fed with the stimulus' achieved metadata.  Its
camera has the lab screen's focal length in pixels, so the stimuli have the lab's frequencies; the
CSF plane is built only a few lattice rings wide (``simulation.compact``: the displaced pair's
contrast, frequency and displacement are those of the full plane, checked in the tests).  Measured
on the project's 2-core llvmpipe machine, a CSF trial at 16 cpd costs 84 ms to build and 134 ms to
render at 1920x1080 with the full 8-degree plane, against about 13 ms and 1.5 ms compact at 320x180
(see ``benchmarks/bench_sessions.py``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from datetime import timedelta

from jnd.errors import JndlabError
from quest import Quest, QuestRangeWarning

from .design import STREAM_OBSERVER, STREAM_ORDER, rng_for, trial_rng, yesno_schedule
from .lifecycle import base_sidecar, check_same_display, new_sidecar, read_logged, run_trials
from .logs import YESNO_COLUMNS, LogError, iso_utc, utc_now
from .observers import HumanObserver, SimulatedObserver
from .protocol import CsfProtocol, MaskingProtocol, transfer_of
from .screens import WindowSession, offscreen_renderer

#: Lattice rings kept around the displaced vertex by the compact CSF plane (the builder needs >= 3).
COMPACT_RINGS = 4.0


# --------------------------------------------------------------------------- conditions


@dataclass(frozen=True)
class ConditionPlan:
    """A condition as the session runs it (the sidecar's ``conditions`` entries).

    Attributes
    ----------
    id : str
    dummy : bool
    frequency_cpd : float, cycles per degree
        Commanded frequency (masking: the stimulus frequency).
    mask_contrast : float or None, Michelson
        Commanded mask contrast (masking), None for csf.
    mask_contrast_norm : float or None
        ``mask_contrast / T_csf`` (masking).
    t_guess : float, log10 contrast
        QUEST's prior mean.
    t_guess_norm : float or None
        Masking: ``t_guess - log10(T_csf)``.
    n_trials : int
    max_contrast : float, Michelson
        Upper bound of the commanded contrast (QUEST's ``max_intensity`` is its log10):
        ``quest.max_contrast``, lowered for a masking condition whose stimulus cannot reach it
        (:meth:`StimulusFactory.preflight`).
    """

    id: str
    dummy: bool
    frequency_cpd: float
    mask_contrast: float | None
    mask_contrast_norm: float | None
    t_guess: float
    t_guess_norm: float | None
    n_trials: int
    max_contrast: float

    def to_dict(self) -> dict:
        return {"id": self.id, "dummy": self.dummy, "frequency_cpd": self.frequency_cpd,
                "mask_contrast": self.mask_contrast, "mask_contrast_norm": self.mask_contrast_norm,
                "t_guess": self.t_guess, "t_guess_norm": self.t_guess_norm, "n_trials": self.n_trials,
                "max_contrast": self.max_contrast}

    def quest_params(self, quest_spec):
        """This condition's :class:`quest.QuestParams`: the protocol's, its ``t_guess`` and ``max_contrast``."""
        from dataclasses import replace

        return replace(quest_spec.quest_params(self.t_guess), max_intensity=math.log10(self.max_contrast))

    @classmethod
    def from_dict(cls, data: dict, *, source: str) -> "ConditionPlan":
        try:
            return cls(id=str(data["id"]), dummy=bool(data["dummy"]), frequency_cpd=float(data["frequency_cpd"]),
                       mask_contrast=None if data["mask_contrast"] is None else float(data["mask_contrast"]),
                       mask_contrast_norm=None if data["mask_contrast_norm"] is None else float(data["mask_contrast_norm"]),
                       t_guess=float(data["t_guess"]),
                       t_guess_norm=None if data["t_guess_norm"] is None else float(data["t_guess_norm"]),
                       n_trials=int(data["n_trials"]), max_contrast=float(data["max_contrast"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise LogError(f"{source}: a 'conditions' entry is incomplete ({exc!r})") from None


def plan_conditions(protocol, *, csf_thresholds: dict | None = None) -> list[ConditionPlan]:
    """The conditions of a session (module docstring).

    Masking needs ``csf_thresholds``: ``{frequency_cpd: threshold}`` with a threshold dict (its
    ``value``, linear contrast) at each of the protocol's frequencies (:func:`masking_csf_thresholds`);
    each condition is scaled by the CSF threshold at its own frequency.
    """
    ids = protocol.condition_ids
    out = []
    if isinstance(protocol, CsfProtocol):
        for cid, c in zip(ids, protocol.conditions):
            out.append(ConditionPlan(cid, c.dummy, c.frequency_cpd, None, None, c.t_guess, None,
                                     protocol.n_trials_of(c), protocol.quest.max_contrast))
        return out
    for cid, c in zip(ids, protocol.conditions):
        f = protocol.frequency_of(c)
        t_csf = float(csf_thresholds[f]["value"])
        out.append(ConditionPlan(cid, c.dummy, f, c.mask_contrast_norm * t_csf,
                                 c.mask_contrast_norm, c.t_guess_norm + math.log10(t_csf), c.t_guess_norm,
                                 protocol.n_trials_of(c), protocol.quest.max_contrast))
    return out


def masking_csf_thresholds(protocol, threshold_at) -> dict[float, dict]:
    """``{frequency_cpd: threshold_at(frequency_cpd)}`` over the masking protocol's distinct frequencies."""
    return {f: threshold_at(f) for f in protocol.frequencies_cpd}


def csf_threshold_metadata(csf_thresholds: dict | None) -> dict:
    """The sidecar's record of the CSF thresholds that scaled the mask contrasts.

    One frequency (the paper's protocol): ``{"csf_threshold_at_stimulus": {...}}``, as before;
    several (the preliminary check): ``{"csf_thresholds_at_stimulus": [{...}, ...]}``, one entry per
    frequency, ascending (each has its ``frequency_cpd``).
    """
    if not csf_thresholds:
        return {}
    if len(csf_thresholds) == 1:
        return {"csf_threshold_at_stimulus": next(iter(csf_thresholds.values()))}
    return {"csf_thresholds_at_stimulus": [csf_thresholds[f] for f in sorted(csf_thresholds)]}


def compact_extent_deg(display, frequency_cpd: float, extent_deg: float) -> float:
    """Visual angle of a CSF plane :data:`COMPACT_RINGS` lattice edges in half-width, at most ``extent_deg``.

    The lattice edge is about ``cycle / sqrt(3)`` with ``cycle`` the on-screen length of one cycle
    at the plane's distance (the viewing distance).
    """
    cycle_cm = float(display.cycle_px(frequency_cpd)) / display.pixels_per_cm
    half = COMPACT_RINGS * cycle_cm / math.sqrt(3.0)
    return min(float(extent_deg), math.degrees(2.0 * math.atan(half / display.viewing_distance_cm)))


class StimulusCache:
    """Built stimuli kept for reuse, least recently used first out (simulated sessions only).

    A stimulus is a pure function of its builder's arguments, so a cached one is the one that
    would be built again; keys hold every argument.  ``max_items`` bounds the memory (a masking
    stimulus holds two 642-vertex meshes, about 100 kB).
    """

    def __init__(self, max_items: int = 1024) -> None:
        if isinstance(max_items, bool) or int(max_items) != max_items or max_items < 1:
            raise ValueError(f"max_items={max_items!r}: must be a whole number >= 1")
        from collections import OrderedDict

        self.max_items = int(max_items)
        self._items = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, key, build):
        item = self._items.get(key)
        if item is not None:
            self._items.move_to_end(key)
            self.hits += 1
            return item
        self.misses += 1
        item = build()
        self._items[key] = item
        while len(self._items) > self.max_items:
            self._items.popitem(last=False)
        return item


class StimulusFactory:
    """Builds a condition's stimulus at a commanded contrast, for one viewport.

    Parameters
    ----------
    protocol : CsfProtocol or MaskingProtocol
    display : jnd.display.Display
    viewport_px : (int, int)
        Each of the two side-by-side viewports.
    compact : bool
        CSF only: the compact plane (:func:`compact_extent_deg`).
    cache : StimulusCache, optional
        Reuse stimuli built before with the same arguments.
    """

    def __init__(self, protocol, display, *, viewport_px: tuple[int, int], compact: bool,
                 cache: StimulusCache | None = None) -> None:
        self.protocol = protocol
        self.display = display
        self.viewport_px = tuple(viewport_px)
        self.compact = bool(compact) and isinstance(protocol, CsfProtocol)
        self.cache = cache

    def build(self, plan: ConditionPlan, contrast: float):
        if self.cache is None:
            return self._build(plan, contrast)
        p = self.protocol
        key = (p.kind, repr(p.stimulus), repr(self.display), self.viewport_px, self.compact, plan.frequency_cpd,
               plan.mask_contrast, float(contrast))
        return self.cache.get(key, lambda: self._build(plan, contrast))

    def _build(self, plan: ConditionPlan, contrast: float):
        p = self.protocol
        if isinstance(p, CsfProtocol):
            from stimuli.csf import csf_stimulus

            s = p.stimulus
            extent = compact_extent_deg(self.display, plan.frequency_cpd, s.extent_deg) if self.compact else s.extent_deg
            return csf_stimulus(plan.frequency_cpd, contrast, display=self.display, viewport_px=self.viewport_px,
                                tilt_deg=s.tilt_deg, light_polar_deg=s.light_polar_deg, extent_deg=extent)
        from stimuli.masking import masking_stimulus

        return masking_stimulus(plan.mask_contrast, contrast, display=self.display, frequency_cpd=plan.frequency_cpd,
                                viewport_px=self.viewport_px, subdivisions=p.stimulus.subdivisions)

    @staticmethod
    def achieved(stimulus) -> float:
        """The contrast QUEST is updated with: the CSF pair's contrast, or the masking increment."""
        return float(stimulus.delta_contrast if stimulus.kind == "masking" else stimulus.contrast)

    def preflight(self, plans, *, adjust: bool = False) -> list[ConditionPlan]:
        """Build every condition at its ``max_contrast`` before the first trial.

        With ``adjust`` (a new session), a masking condition whose stimulus cannot reach
        ``quest.max_contrast`` gets a lower bound instead: ``0.99 - mask_contrast`` if that is lower,
        then halved until the stimulus builds (the largest increment a vertex of the target pair can
        give shrinks with the mask contrast, about 40 times it: see ``stimuli.masking``).  Without
        ``adjust`` (a resumed session, whose bounds the sidecar holds) a bound that cannot be
        built is a JndlabError naming the condition.

        Returns
        -------
        list of ConditionPlan
            ``plans`` with their (possibly lowered) ``max_contrast``.
        """
        from dataclasses import replace

        p = self.protocol
        out = []
        for plan in plans:
            top = plan.max_contrast
            if plan.mask_contrast is not None:
                if not plan.mask_contrast < 0.99:
                    raise JndlabError(f"{p.source}: condition {plan.id}: mask contrast {plan.mask_contrast:.4g} must be "
                                      "below 0.99 (a lower mask_contrast_norm, or a lower CSF threshold)")
                if adjust:
                    top = min(top, 0.99 - plan.mask_contrast)
            while True:
                try:
                    self.build(plan, top)
                    break
                except ValueError as exc:
                    if not adjust or plan.mask_contrast is None or top / 2 < 10 * p.quest.min_contrast:
                        raise JndlabError(f"{p.source}: condition {plan.id}: a contrast of {top:.4g} cannot be shown "
                                          f"({str(exc).splitlines()[0]}); lower quest.max_contrast") from None
                    top /= 2
            out.append(replace(plan, max_contrast=float(top)))
        return out


# --------------------------------------------------------------------------- answers and presenters


@dataclass(frozen=True)
class Answer:
    """One answer: ``response`` 1 (yes) or 0, the key, the response time (s, None if simulated), times, model p."""

    response: int
    key: str
    rt_s: float | None
    onset_utc: str
    response_utc: str
    p_yes: float | None = None


@dataclass(frozen=True)
class TrialInfo:
    trial: int
    n_trials: int
    condition: ConditionPlan


def simulation_renderer(protocol):
    """An offscreen renderer for the protocol's simulated sessions (two ``simulation.viewport_px`` side by side),
    checked against the GL driver's limits (:func:`experiments.screens.offscreen_renderer`)."""
    transfer, _ = transfer_of(protocol)
    return offscreen_renderer(protocol, transfer)


class SimulatedPresenter:
    """Renders each trial offscreen and answers with a :class:`SimulatedObserver` (module docstring)."""

    def __init__(self, protocol, observer: SimulatedObserver, *, key: str, seed: int, renderer=None) -> None:
        self.protocol = protocol
        self.observer = observer
        self.key, self.seed = key, seed
        vw, vh = protocol.simulation.viewport_px
        self.viewport_px = (vw, vh)
        self.compact = protocol.simulation.compact
        self.snap_to_grid = protocol.simulation.snap_to_grid
        self._own = renderer is None
        self.renderer = simulation_renderer(protocol) if renderer is None else renderer
        if tuple(self.renderer.size_px) != (2 * vw, vh):
            raise ValueError(f"renderer.size_px={self.renderer.size_px!r}: must be {(2 * vw, vh)} for this protocol's "
                             "simulation.viewport_px")

    def rendering_info(self) -> dict:
        return {"target": "offscreen", "frame_px": list(self.renderer.size_px), "viewport_px": list(self.viewport_px),
                "compact_csf_plane": self.compact, "snap_to_grid": self.snap_to_grid,
                "gl_renderer": self.renderer.ctx.info.get("GL_RENDERER")}

    def begin(self, **_) -> bool:
        return True

    def trial(self, stimulus, info: TrialInfo) -> Answer:
        onset = utc_now()
        self.renderer.draw_stimulus(stimulus)
        self.renderer.finish()
        rng = trial_rng(self.key, self.seed, STREAM_OBSERVER, info.trial)
        yes, p = self.observer.answer_to(stimulus, rng=rng)  # masking: the JND model's pooling over every changed pair
        return Answer(int(yes), "simulated", None, iso_utc(onset), iso_utc(utc_now()), p)

    def end(self, state: str) -> None:
        pass

    def close(self) -> None:
        if self._own:
            self.renderer.release()


class WindowPresenter(WindowSession):
    """A person at a glfw window (module docstring); see :class:`experiments.screens.WindowSession`.

    Parameters
    ----------
    protocol : CsfProtocol or MaskingProtocol
    transfer : GammaTransfer or Calibration
    windowed : bool
        A window of the protocol's resolution instead of full screen.
    progress : callable(event, info)
    hooks : object with ``pause()`` and ``resume()``
    """

    compact = False
    snap_to_grid = False

    def trial(self, stimulus, info: TrialInfo) -> Answer | None:
        s = self.protocol.session
        answer_keys = set(self.keys.yes) | set(self.keys.no)
        pause_keys = set(self.keys.pause)
        while True:
            # Blank inter-trial interval (counted from when the blank appeared).
            paused = False
            while True:
                left = s.intertrial_s - (time.monotonic() - self._blank_since)
                events = self.window.wait_events(max(0.0, min(left, 0.05)))
                if any(e.action == "press" and e.key in pause_keys for e in events):
                    paused = True
                    break
                if left <= 0 or self.window.should_close:
                    break
            if self.window.should_close:
                return None
            if paused:
                if not self._pause():
                    return None
                self._blank()
                continue
            self.renderer.draw_stimulus(stimulus)
            self.window.poll_events()  # discard keys pressed before the pair appears
            onset_s = self.window.swap()
            onset = utc_now()
            self.progress("shown", {"trial": info.trial, "condition": info.condition.id})
            blanked = False
            while True:
                events = self.window.wait_events(0.01)
                if s.stimulus_duration_s > 0 and not blanked and self.window.time_s() - onset_s >= s.stimulus_duration_s:
                    self._blank()
                    blanked = True
                for e in events:
                    if e.action != "press" or e.time_s < onset_s:
                        continue
                    if e.key in answer_keys:
                        rt = e.time_s - onset_s
                        self._blank()
                        return Answer(int(e.key in self.keys.yes), e.key, rt, iso_utc(onset),
                                      iso_utc(onset + timedelta(seconds=rt)))
                    if e.key in pause_keys:
                        paused = True
                        break
                if paused or self.window.should_close:
                    break
            if self.window.should_close or not self._pause():
                return None
            self._blank()


# --------------------------------------------------------------------------- the engine


def check_rows(rows, schedule, source) -> None:
    """Every logged row must be the trial the session's schedule puts there (trial numbers 1, 2, ...)."""
    if len(rows) > len(schedule):
        raise LogError(f"{source}: {len(rows)} trials logged but the session has {len(schedule)}")
    for k, row in enumerate(rows, start=1):
        if row["trial"] != k:
            raise LogError(f"{source}: line {k + 1}: trial {row['trial']!r} where {k} was expected "
                           "(a trial is missing or repeated)")
        if row["condition"] != schedule[k - 1]:
            raise LogError(f"{source}: line {k + 1}: condition {row['condition']!r} where the session's schedule has "
                           f"{schedule[k - 1]!r} (the log does not belong to this protocol, participant and seed)")
        if row["response"] not in (0, 1) or row["intensity_used"] is None:
            raise LogError(f"{source}: line {k + 1}: response and intensity_used are needed to replay QUEST")


def replay_staircases(plans, quest_spec, rows, *, source: str, check: bool = True) -> dict[str, Quest]:
    """Every condition's staircase rebuilt with :meth:`quest.Quest.replay` semantics from the logged trials.

    ``check`` compares the logged ``quest_mean``/``quest_sd`` with the replay's (a LogError if they
    differ by more than 1e-9: the log was edited, or written by another QUEST).
    """
    quests = {p.id: Quest.from_params(p.quest_params(quest_spec)) for p in plans}
    for k, row in enumerate(rows, start=1):
        q = quests[row["condition"]]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QuestRangeWarning)
            q.update(row["intensity_used"], row["response"])
        if check:
            for name, value in (("quest_mean", q.mean()), ("quest_sd", q.sd())):
                logged = row[name]
                if logged is None or not abs(logged - value) <= 1e-9 * max(1.0, abs(value)):
                    raise LogError(f"{source}: line {k + 1}: {name}={logged!r} in the log but replaying the trials "
                                   f"gives {value!r} (was the log edited?)")
    return quests


def snap_to_grid(x: float, quest: Quest) -> float:
    """The point of QUEST's grid nearest ``x`` (log10), kept within the hardware bounds.

    QUEST's likelihood rounds a tested intensity to its grid anyway (``quest.grid.grid_step``), so
    a stimulus built at the grid point is one QUEST accounts for exactly, and one that repeats
    (:class:`StimulusCache`).  Used by simulated sessions with ``simulation.snap_to_grid``.
    """
    from quest.grid import matlab_round

    p = quest.params
    k = matlab_round((x - p.t_guess) / p.grain)
    half = p.dim // 2
    k = max(-half, min(half, k))
    value = p.t_guess + k * p.grain
    if p.max_intensity is not None and value > p.max_intensity:
        value = p.t_guess + math.floor((p.max_intensity - p.t_guess) / p.grain) * p.grain
    if p.min_intensity is not None and value < p.min_intensity:
        value = p.t_guess + math.ceil((p.min_intensity - p.t_guess) / p.grain) * p.grain
    return float(value)


def yesno_row(k, plan, x_cmd, c_cmd, dc, used, clamped, q, stim, answer) -> dict:
    """The TSV row of trial ``k`` (:data:`analysis.log_format.YESNO_COLUMNS`)."""
    masking = stim.kind == "masking"
    return {
        "trial": k, "condition": plan.id, "dummy": int(plan.dummy), "frequency_cpd": plan.frequency_cpd,
        "mask_contrast": plan.mask_contrast, "intensity_commanded": x_cmd, "contrast_commanded": c_cmd,
        "contrast_achieved": dc, "intensity_used": used, "response": answer.response,
        "response_key": answer.key, "rt_s": answer.rt_s, "onset_utc": answer.onset_utc,
        "response_utc": answer.response_utc, "quest_mean": q.mean(), "quest_sd": q.sd(),
        "frequency_achieved_cpd": stim.frequency_cpd,
        "mask_contrast_achieved": stim.mask_contrast if masking else None,
        "displacement": stim.displacement, "light_x": float(stim.light[0]), "light_y": float(stim.light[1]),
        "light_z": float(stim.light[2]), "stimulus_contrast": stim.contrast,
        "max_delta_contrast": stim.max_delta_contrast if masking else None,
        "neighbour_contrast_ratio": stim.neighbour_contrast_ratio if masking else None,
        "quest_clamped": int(clamped), "p_yes_model": answer.p_yes,
    }


@dataclass
class YesNoTrial:
    """One Yes/No trial (module docstring): QUEST's next intensity, the stimulus, the answer, QUEST's update, the row.

    Called by :func:`experiments.lifecycle.run_trials` as ``trial(presenter, k)``.
    """

    protocol: object
    factory: StimulusFactory
    plans: dict
    quests: dict
    schedule: list

    def __call__(self, presenter, k: int):
        plan = self.plans[self.schedule[k - 1]]
        q = self.quests[plan.id]
        x_cmd = q.next_intensity(self.protocol.quest.method)
        c_cmd = 10.0 ** (snap_to_grid(x_cmd, q) if presenter.snap_to_grid else x_cmd)
        stim = self.factory.build(plan, c_cmd)
        dc = self.factory.achieved(stim)
        if not dc > 0:
            raise JndlabError(f"trial {k}: the stimulus achieved contrast {dc!r} for a commanded {c_cmd!r}")
        answer = presenter.trial(stim, TrialInfo(k, len(self.schedule), plan))
        if answer is None:
            return None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", QuestRangeWarning)
            used = q.update(math.log10(dc), answer.response)
        clamped = any(issubclass(w.category, QuestRangeWarning) for w in caught)
        row = yesno_row(k, plan, x_cmd, c_cmd, dc, used, clamped, q, stim, answer)
        return row, {"condition": plan.id, "response": answer.response, "key": answer.key, "rt_s": answer.rt_s}


def session_conditions(ctx) -> tuple[list[ConditionPlan], dict | None]:
    """The conditions of the session and the CSF thresholds that scaled them (masking: ``{frequency_cpd: threshold}``):
    from the sidecar when resuming (a CSF session added meanwhile does not change them), else from the protocol."""
    from .csf_threshold import model_csf_threshold, participant_csf_threshold

    p, files = ctx.protocol, ctx.files
    existing = ctx.existing.meta if ctx.resumed else None
    if existing is not None:
        plans = [ConditionPlan.from_dict(d, source=str(files.json)) for d in existing.get("conditions", [])]
        if [c.id for c in plans] != list(p.condition_ids):
            raise LogError(f"{files.json}: its conditions {[c.id for c in plans]} are not the protocol's "
                           f"{list(p.condition_ids)}")
        return plans, None
    csf_thr = None
    if isinstance(p, MaskingProtocol):
        s = p.stimulus
        if s.csf_threshold_source == "participant":
            csf_thr = masking_csf_thresholds(p, lambda f: participant_csf_threshold(
                files.data_dir, ctx.participant, f, csf_task=s.csf_task))
        else:
            csf_thr = masking_csf_thresholds(p, lambda f: model_csf_threshold(ctx.model, f,
                                                                             params_file=ctx.params_file))
    return plan_conditions(p, csf_thresholds=csf_thr), csf_thr


def session_factory(ctx) -> StimulusFactory:
    """The stimulus builder for the viewport the presenter will use: the window's half, or ``simulation.viewport_px``."""
    p = ctx.protocol
    if isinstance(ctx.observer, HumanObserver):
        res = p.display.resolution_px
        return StimulusFactory(p, p.display.display(), viewport_px=(res[0] // 2, res[1]), compact=False)
    cache = ctx.stimulus_cache if ctx.stimulus_cache is not None else (
        StimulusCache() if p.simulation.snap_to_grid else None)
    return StimulusFactory(p, p.display.display(), viewport_px=p.simulation.viewport_px,
                           compact=p.simulation.compact, cache=cache)


def new_metadata(ctx, *, plans, schedule, csf_threshold, transfer_dict) -> dict:
    """jndlab's metadata of a new Yes/No session (what :func:`experiments.lifecycle.base_sidecar` has, and the design)."""
    p = ctx.protocol
    sidecar = base_sidecar(ctx, transfer_dict=transfer_dict)
    sidecar.update({
        "quest": p.quest.to_dict(),
        "conditions": [c.to_dict() for c in plans],
        "condition_order": schedule,
        "n_trials_planned": len(schedule),
        "n_trials_logged": 0,
        "stimulus": {"kind": p.kind, **stimulus_dict(p)},
        "session_design": {"order": p.session.order, "intertrial_s": p.session.intertrial_s,
                           "stimulus_duration_s": p.session.stimulus_duration_s,
                           "sessions_per_participant": p.session.sessions_per_participant},
        "keys": {k: list(getattr(p.keys, k)) for k in ("yes", "no", "start", "pause", "resume", "abort")},
    })
    sidecar.update(csf_threshold_metadata(csf_threshold))
    sidecar["history"] = []
    return sidecar


def run_yesno(ctx) -> tuple[str, int, int, int]:
    """Run or resume a Yes/No session (see :mod:`experiments.session`); returns ``(state, n_logged, n_planned, n_run)``."""
    p, files = ctx.protocol, ctx.files
    transfer, transfer_dict = transfer_of(p)
    if ctx.resumed:
        check_same_display(files.json, ctx.existing.meta, transfer_dict)
    plans, csf_thr = session_conditions(ctx)
    schedule = yesno_schedule([c.id for c in plans], [c.dummy for c in plans], [c.n_trials for c in plans],
                              order=p.session.order, rng=rng_for(ctx.key, ctx.seed, STREAM_ORDER))
    if ctx.resumed and ctx.existing.meta.get("condition_order") != schedule:
        raise LogError(f"{files.json}: its condition_order is not the one this protocol, participant, session and "
                       "seed give (the sidecar was edited, or written by another jndlab)")
    rows, recovered = read_logged(files, YESNO_COLUMNS)
    check_rows(rows, schedule, str(files.tsv))
    # Every condition built once at its largest contrast, before a window opens (for the viewport the
    # presenter will use); a new session lowers an unreachable masking bound (StimulusFactory.preflight).
    factory = session_factory(ctx)
    plans = factory.preflight(plans, adjust=not ctx.resumed)
    quests = replay_staircases(plans, p.quest, rows, source=str(files.tsv))
    sidecar = ctx.existing if ctx.resumed else new_sidecar(
        ctx, new_metadata(ctx, plans=plans, schedule=schedule, csf_threshold=csf_thr, transfer_dict=transfer_dict),
        columns=YESNO_COLUMNS)

    def make_presenter(hooks):
        if isinstance(ctx.observer, HumanObserver):
            presenter = WindowPresenter(p, transfer, windowed=ctx.windowed, progress=ctx.progress, hooks=hooks)
        else:
            presenter = SimulatedPresenter(p, ctx.observer, key=ctx.key, seed=ctx.seed, renderer=ctx.renderer)
        assert tuple(presenter.viewport_px) == factory.viewport_px
        return presenter

    trial = YesNoTrial(p, factory, {c.id: c for c in plans}, quests, schedule)
    state, n_logged, n_run = run_trials(ctx, make_presenter, sidecar=sidecar, columns=YESNO_COLUMNS,
                                        n_logged=len(rows), n_planned=len(schedule), recovered=recovered, trial=trial)
    return state, n_logged, len(schedule), n_run


def stimulus_dict(p) -> dict:
    """The sidecar's ``stimulus``: the builder and its geometry options."""
    if isinstance(p, CsfProtocol):
        s = p.stimulus
        return {"builder": "stimuli.csf.csf_stimulus", "tilt_deg": s.tilt_deg, "light_polar_deg": s.light_polar_deg,
                "extent_deg": s.extent_deg,
                "contrast": "largest Eq. 2 contrast over the pairs the displaced vertex changes (stimuli.csf)"}
    s = p.stimulus
    return {"builder": "stimuli.masking.masking_stimulus",
            "frequency_cpd": p.frequencies_cpd[0] if len(p.frequencies_cpd) == 1 else list(p.frequencies_cpd),
            "subdivisions": s.subdivisions, "csf_threshold_source": s.csf_threshold_source, "csf_task": s.csf_task,
            "contrast": "delta_c: rise of the target pair's Eq. 2 contrast over the mask (stimuli.masking)"}
