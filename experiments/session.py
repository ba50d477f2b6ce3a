"""Running a session: choosing and locking its files, starting or resuming it, and the Python API.

:func:`run_session` is what ``jndlab run`` calls; :func:`simulate_panel` runs simulated observers
through whole protocols.  Both return the paths they wrote.

Session files and states.  ``DATA_DIR/sub-<id>/ses-<n>/beh/sub-<id>_ses-<n>_task-<task>_beh.{tsv,json}``
(:mod:`analysis.log_format`), in a BIDS dataset (:mod:`experiments.dataset`).  The sidecar's ``state`` is ``running`` while trials are being run (and
stays so if the process dies), ``aborted`` after the participant stopped from the pause screen,
``completed`` once every trial is logged.

Resume.  Running the same command again (same protocol file, participant, session, task, seed and
observer) on a ``running`` or ``aborted`` session continues with its next trial:

0. the sidecar must be of this format, complete, and sealed over the metadata and the TSV as they
   are (:func:`experiments.lifecycle.existing_session`); nothing on disk changes when it is not;
1. the TSV is read; a truncated last line (crash mid-write) is moved to ``<tsv>.truncated-<k>`` and
   cut off (:func:`experiments.logs.recover_truncated`), that trial is run again;
2. every row must be the trial the session's schedule puts there (same condition, trial numbers
   1, 2, ...), else the log is refused, not repaired;
3. every staircase is rebuilt with :meth:`quest.Quest.replay` from the logged ``intensity_used`` and
   ``response`` of its trials, with the QUEST parameters and ``t_guess`` of the sidecar; the
   ``quest_mean`` column is only compared with the replay (a mismatch means the log was edited);
4. the sidecar gets a ``resume`` event in its ``history``.

A ``completed`` session is never run again or overwritten: a clear error, and ``new_session=True``
(``--new-session``) starts the next free session number of that participant and task instead.
A session number above the protocol's ``sessions_per_participant`` is refused.  Two processes
cannot run the same participant's session folder at once (an exclusive ``flock`` on it, released
by the kernel even on SIGKILL).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

import checks
from analysis.log_format import old_layout_files, old_layout_message
from jnd.errors import JndlabError
from jnd.params import load_params
from jnd.perception import PerceptualModel

from .design import randomisation_key
from .ids import check_participant, check_session
from .lifecycle import Progress, SessionContext, SessionFiles, check_resumable, existing_session
from .logs import LogError
from .observers import HumanObserver, SimulatedObserver, SimulatedRater
from .protocol import CsfProtocol, MaskingProtocol, RatingProtocol, load_protocol
from .rating import run_rating
from .screens import check_offscreen_frame
from .workers import run_in_processes
from .yesno import StimulusCache, run_yesno, simulation_renderer

PROTOCOL_TYPES = (CsfProtocol, MaskingProtocol, RatingProtocol)


@dataclass(frozen=True)
class SessionResult:
    """What a session run wrote.

    Attributes
    ----------
    tsv, json : Path
        The log and its sidecar.
    participant, task : str
    session : int
        The session number used (the next free one with ``new_session``).
    state : {"completed", "aborted"}
    n_logged : int
        Rows in the log now.
    n_planned : int
        Trials of the whole session.
    n_run : int
        Trials run by this call.
    resumed : bool
        Whether this call continued an earlier run.
    seconds : float
        Wall time of this call.
    """

    tsv: Path
    json: Path
    participant: str
    task: str
    session: int
    state: str
    n_logged: int
    n_planned: int
    n_run: int
    resumed: bool
    seconds: float

    @property
    def paths(self) -> tuple[Path, Path]:
        return (self.tsv, self.json)


def observer_of(protocol, observer, model: PerceptualModel, params_file: str | None):
    """The observer object of a session: ``"human"``, ``"simulated"`` (the protocol's ``[simulation]``) or one given."""
    if isinstance(observer, str):
        if observer == "human":
            return HumanObserver()
        if observer != "simulated":
            raise ValueError(f"observer={observer!r}: must be 'human' or 'simulated' (or an observer object)")
        sim = protocol.simulation
        if isinstance(protocol, RatingProtocol):
            return SimulatedRater(model, s50=sim.s50, exponent=sim.exponent, noise_sd=sim.noise_sd,
                                  response_time_s=sim.response_time_s, score_light=sim.score_light,
                                  params_file=params_file)
        return SimulatedObserver(model, false_alarm_rate=sim.false_alarm_rate, lapse_rate=sim.lapse_rate,
                                 params_file=params_file)
    if isinstance(protocol, RatingProtocol):
        if not isinstance(observer, (HumanObserver, SimulatedRater)):
            raise ValueError(f"observer={observer!r}: a rating session needs a HumanObserver or a SimulatedRater")
    elif not isinstance(observer, (HumanObserver, SimulatedObserver)):
        raise ValueError(f"observer={observer!r}: a Yes/No session needs a HumanObserver or a SimulatedObserver")
    return observer


def next_free_session(data_dir, participant: str, task: str, start: int) -> int:
    n = start
    while SessionFiles.of(data_dir, participant, n, task).exists():
        n += 1
    return n


def _silent(event: str, info: dict) -> None:  # the default progress: nothing
    return None


def run_session(protocol, *, participant: str, data_dir, observer, session: int = 1, seed: int = 0, params=None,
                new_session: bool = False, windowed: bool = False, renderer=None, stimulus_cache=None,
                progress: Progress | None = None, clock: Callable[[], float] | None = None) -> SessionResult:
    """Run (or resume) one session of a protocol and log it.

    Parameters
    ----------
    protocol : path or a protocol loaded by :func:`experiments.protocol.load_protocol`
    participant : str
        BIDS label (ASCII letters and digits).
    data_dir : path
        Root of the BIDS data folder (created if missing).
    observer : "human", "simulated", HumanObserver, SimulatedObserver or SimulatedRater
        ``"simulated"`` builds the protocol's ``[simulation]`` observer with the model of ``params``.
    session : int
        Session number (from 1).
    seed : int
        Mixed into the randomisation (:mod:`experiments.design`).
    params : path or PerceptualModel, optional
        The perceptual model: of ``observer="simulated"``, and of the masking protocol's CSF
        threshold when its ``csf_threshold_source`` is ``params``.  Default: the paper's.
    new_session : bool
        Start the next free session number (from ``session``) instead of resuming.
    windowed : bool
        Human sessions: a window of the protocol's resolution instead of full screen.
    renderer : stimuli.render.Renderer, optional
        Simulated sessions: an offscreen renderer to reuse (its size must fit the protocol's
        ``simulation.viewport_px``); default: one created and released here.
    stimulus_cache : experiments.yesno.StimulusCache, optional
        Simulated sessions with ``simulation.snap_to_grid``: stimuli to reuse across sessions
        (default: a cache for this session only).
    progress : callable(event, info), optional
        Called with ``start`` or ``resume`` (the session), ``instructions``, ``shown`` (a stimulus is on
        screen), ``logged`` (a row was written), ``pause``, ``continue`` (after a pause), ``abort``, ``end``.
    clock : callable() -> seconds, optional
        Rating sessions: the clock of the 10-second rule (default: the window's; a simulated rater
        uses a virtual clock).

    Returns
    -------
    SessionResult
    """
    start = time.perf_counter()
    protocol = protocol if isinstance(protocol, PROTOCOL_TYPES) else load_protocol(protocol)
    if protocol.source is None or protocol.sha256 is None:
        raise ValueError("protocol: must be read from a file with load_protocol (its path and sha256 are logged)")
    participant = check_participant(participant)
    session = check_session(session)
    seed = check_seed(seed)
    model, params_file = model_of(params)
    observer = observer_of(protocol, observer, model, params_file)
    if not isinstance(observer, HumanObserver) and renderer is None:
        check_offscreen_frame(protocol)  # before anything is built or written
    files, session = _session_files(protocol, data_dir, participant=participant, session=session,
                                    new_session=new_session)
    with files.locked():
        existing = existing_session(files, protocol, participant=participant, session=session)
        key = randomisation_key(protocol_sha256=protocol.sha256, task=protocol.task, participant=participant,
                                session=session)
        ctx = SessionContext(protocol=protocol, participant=participant, session=session, seed=seed, key=key,
                             files=files, observer=observer, model=model, params_file=params_file, existing=existing,
                             windowed=windowed, progress=progress or _silent, renderer=renderer, clock=clock,
                             stimulus_cache=stimulus_cache)
        if existing is not None:
            check_resumable(ctx, existing.meta)
        runner = run_rating if isinstance(protocol, RatingProtocol) else run_yesno
        state, n_logged, n_planned, n_run = runner(ctx)
    return SessionResult(tsv=files.tsv, json=files.json, participant=participant, task=protocol.task, session=session,
                         state=state, n_logged=n_logged, n_planned=n_planned, n_run=n_run,
                         resumed=existing is not None, seconds=time.perf_counter() - start)


def _session_files(protocol, data_dir, *, participant: str, session: int,
                   new_session: bool) -> tuple[SessionFiles, int]:
    """The files and number of the session to run: ``data_dir`` checked (:meth:`SessionFiles.locked` creates
    it), a folder of the old layout refused, the next free session number with ``new_session``, within the
    protocol's sessions."""
    data_dir = check_data_dir(data_dir)
    old = old_layout_files(data_dir)
    if old:
        raise LogError(old_layout_message(data_dir, old[0]))
    if new_session:
        session = next_free_session(data_dir, participant, protocol.task, session)
    limit = protocol.session.sessions_per_participant
    if session > limit:
        raise JndlabError(f"session={session}: {protocol.source} has sessions_per_participant = {limit}")
    files = SessionFiles.of(data_dir, participant, session, protocol.task)
    files.check_regular()
    return files, session


def check_data_dir(data_dir) -> Path:
    """The data folder: a non-empty path that is not a file."""
    text = data_dir if isinstance(data_dir, str) else str(Path(data_dir)) if data_dir is not None else ""
    if not text or not text.strip():
        raise ValueError(f"data_dir={text!r}: must name a folder (the path is empty)")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise ValueError(f"data_dir={text!r}: is not a folder")
    return path


def check_seed(seed) -> int:
    """A session's seed: a whole number from 0 to 2**63 - 1."""
    try:
        return checks.integer("seed", seed, lo=0, hi=2**63 - 1, strict=True)
    except checks.CheckError:
        raise ValueError(f"seed={seed!r}: must be a whole number from 0 to 2**63 - 1") from None


def model_of(params) -> tuple[PerceptualModel, str | None]:
    """The perceptual model of ``params`` (None: the paper's; a PerceptualModel; or a params.toml path) and its file."""
    if params is None:
        return PerceptualModel(), None
    if isinstance(params, PerceptualModel):
        return params, None
    return load_params(params), str(params)


# --------------------------------------------------------------------------- panels of simulated observers


def _panel_worker(job):
    """Run every session of ``participants`` in this process, sharing one renderer per size and one stimulus cache."""
    protocols, participants, observers, sessions, data_dir, seed, params = job
    results = []
    cache = StimulusCache()
    loaded = [p if isinstance(p, PROTOCOL_TYPES) else load_protocol(p) for p in protocols]
    renderers = {}
    try:
        for participant, observer in zip(participants, observers):
            for protocol in loaded:
                n_sessions = protocol.session.sessions_per_participant if sessions is None else sessions
                for s in range(1, n_sessions + 1):
                    renderer = None
                    if not isinstance(protocol, RatingProtocol):
                        size = protocol.simulation.viewport_px
                        if size not in renderers:
                            renderers[size] = simulation_renderer(protocol)
                        renderer = renderers[size]
                    results.append(run_session(protocol, participant=participant, data_dir=data_dir,
                                               observer=observer, session=s, seed=seed, params=params,
                                               renderer=renderer, stimulus_cache=cache))
    finally:
        for r in renderers.values():
            r.release()
    return results


def simulate_panel(
    protocols,
    *,
    data_dir,
    participants=5,
    observers=None,
    sessions: int | None = None,
    seed: int = 0,
    params=None,
    processes: int = 1,
) -> list[SessionResult]:
    """Run simulated observers through one or more protocols, every session of each.

    Parameters
    ----------
    protocols : sequence of paths or protocols
        Run in this order for each participant (e.g. csf before masking, whose mask contrasts may
        come from the participant's CSF).
    data_dir : path
    participants : int or sequence of str
        ``n`` gives ``sim01 .. simNN``.
    observers : observer, sequence of observers (one per participant), or None
        Default: ``"simulated"`` (each protocol's ``[simulation]`` observer with the model of ``params``).
    sessions : int, optional
        Sessions per participant (default: each protocol's ``sessions_per_participant``).
    seed : int
    params : path or PerceptualModel, optional
        As in :func:`run_session`.
    processes : int
        Participants are split over this many processes ("spawn"; 1: all in this process).  The
        logs are the same whatever the number: each session's randomness depends only on its
        own key, and a cached stimulus is the one that would be built.

    Returns
    -------
    list of SessionResult, participant by participant, in run order.
    """
    if isinstance(participants, (int, np.integer)) and not isinstance(participants, bool):
        if participants < 1:
            raise ValueError(f"participants={participants!r}: must be >= 1")
        width = max(2, len(str(int(participants))))
        participants = [f"sim{k:0{width}d}" for k in range(1, int(participants) + 1)]
    participants = [check_participant(p) for p in participants]
    if observers is None or isinstance(observers, str) or not isinstance(observers, (list, tuple)):
        observers = [observers if observers is not None else "simulated"] * len(participants)
    if len(observers) != len(participants):
        raise ValueError(f"observers: {len(observers)} given for {len(participants)} participants")
    if isinstance(processes, bool) or int(processes) != processes or processes < 1:
        raise ValueError(f"processes={processes!r}: must be a whole number >= 1")
    protocols = [p if isinstance(p, PROTOCOL_TYPES) else Path(p) for p in protocols]
    n = min(int(processes), len(participants))
    chunks = [(participants[k::n], observers[k::n]) for k in range(n)]
    jobs = [(protocols, ps, os_, sessions, Path(data_dir), seed, params) for ps, os_ in chunks]
    if n == 1:
        return _panel_worker(jobs[0])
    parts = run_in_processes(_panel_worker, jobs)
    # Back to participant order (chunk k holds participants k, k + n, ...).
    by_participant = {}
    for part in parts:
        for r in part:
            by_participant.setdefault(r.participant, []).append(r)
    return [r for p in participants for r in by_participant.get(p, [])]


def summary_line(result: SessionResult) -> str:
    """One line for the terminal."""
    rate = result.n_run / result.seconds if result.seconds > 0 and result.n_run else math.nan
    what = "resumed and " if result.resumed else ""
    return (f"sub-{result.participant} ses-{result.session} task-{result.task}: {what}{result.state}, "
            f"{result.n_logged}/{result.n_planned} trials logged ({result.n_run} now, {result.seconds:.1f} s"
            + (f", {rate:.0f} trials/s" if math.isfinite(rate) else "") + f") -> {result.tsv}")
