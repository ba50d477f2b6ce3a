"""Running a session: choosing and locking its files, starting or resuming it, and the Python API.

:func:`run_session` is what ``jndlab run`` calls; :func:`simulate_panel` runs simulated observers
through whole protocols.  Both return the paths they wrote.

Session files and states.  ``DATA_DIR/sub-<id>/ses-<n>/sub-<id>_ses-<n>_task-<task>_beh.{tsv,json}``
(:mod:`experiments.logs`).  The sidecar's ``state`` is ``running`` while trials are being run (and
stays so if the process dies), ``aborted`` after the participant stopped from the pause screen,
``completed`` once every trial is logged.

Resume.  Running the same command again (same protocol file, participant, session, task, seed and
observer) on a ``running`` or ``aborted`` session continues with its next trial:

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

import fcntl
import json
import math
import os
import subprocess
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from jnd.errors import JndlabError
from jnd.params import load_params
from jnd.perception import PerceptualModel

from .design import randomisation_key
from .ids import check_participant, check_session, log_stem, session_dir
from .logs import LogError, iso_utc, read_sidecar, utc_now, write_sidecar
from .observers import HumanObserver, SimulatedObserver, SimulatedRater
from .protocol import CsfProtocol, MaskingProtocol, ProtocolError, RatingProtocol, load_protocol

Progress = Callable[[str, dict], None]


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


@dataclass
class SessionFiles:
    """The two files of one session, and its folder's lock."""

    folder: Path
    tsv: Path
    json: Path
    _lock_fd: int | None = field(default=None, repr=False)

    @classmethod
    def of(cls, data_dir, participant: str, session: int, task: str) -> "SessionFiles":
        folder = session_dir(data_dir, participant, session)
        stem = log_stem(participant, session, task)
        return cls(folder, folder / f"{stem}.tsv", folder / f"{stem}.json")

    def exists(self) -> bool:
        return self.tsv.exists() or self.json.exists()

    @contextmanager
    def locked(self):
        """Create the folder and hold an exclusive lock on it for the block."""
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.folder, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise LogError(f"{self.folder}: another process is running a session in this folder") from None
        try:
            yield self
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


@dataclass
class SessionContext:
    """Everything a runner needs, resolved: passed to :func:`experiments.yesno.run_yesno` / ``rating.run_rating``."""

    protocol: object
    participant: str
    session: int
    seed: int
    key: str
    files: SessionFiles
    observer: object
    model: PerceptualModel
    params_file: str | None
    existing: dict | None
    windowed: bool
    progress: Progress
    renderer: object | None = None
    clock: Callable[[], float] | None = None
    stimulus_cache: object | None = None


def software_info() -> dict:
    """jndlab's version (and git commit when run from a checkout) and the versions of its main dependencies."""
    from importlib import metadata

    info = {}
    for dist in ("jndlab", "numpy", "scipy", "moderngl", "glfw", "pillow"):
        try:
            info[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            info[dist] = None
    repo = Path(__file__).resolve().parents[1]
    info["git_commit"] = None
    if (repo / ".git").exists():
        try:
            out = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True,
                                 timeout=5)
            if out.returncode == 0:
                info["git_commit"] = out.stdout.strip()
        except (OSError, subprocess.SubprocessError):
            pass
    return info


def transfer_of(protocol):
    """The display transfer of a protocol and its sidecar description (reads a calibration file)."""
    from stimuli.transfer import Calibration, GammaTransfer

    spec = protocol.display
    if spec.calibration is None:
        transfer = GammaTransfer(spec.transfer_gamma)
        return transfer, transfer.to_dict()
    from .protocol import file_sha256

    path = protocol.resolve(spec.calibration)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ProtocolError(f"{protocol.source}: display.calibration={spec.calibration!r}: cannot read {path} "
                            f"({exc.strerror or exc})") from None
    transfer = Calibration.from_json(text, source=str(path))
    if transfer.bits != spec.bits_per_channel:
        raise ProtocolError(f"{protocol.source}: display.calibration={spec.calibration!r} was measured at "
                            f"{transfer.bits} bits per channel; display.bits_per_channel={spec.bits_per_channel}")
    return transfer, {**transfer.to_dict(), "file": str(path), "sha256": file_sha256(path)}


def display_dict(protocol, transfer_dict: dict) -> dict:
    spec = protocol.display
    return {"resolution_px": list(spec.resolution_px), "diagonal_in": spec.diagonal_in,
            "viewing_distance_cm": spec.viewing_distance_cm, "bits_per_channel": spec.bits_per_channel,
            "dither": spec.dither, "background": spec.background, "transfer": transfer_dict,
            "model": spec.display().to_dict()}


def base_sidecar(ctx: SessionContext, *, columns: dict, transfer_dict: dict) -> dict:
    """The sidecar fields every task has (a new session)."""
    p = ctx.protocol
    return {
        "schema_version": 1,
        "task": p.task,
        "kind": p.kind,
        "method": p.method,
        "participant": ctx.participant,
        "session": ctx.session,
        "protocol_file": str(p.source),
        "protocol_sha256": p.sha256,
        "software_version": software_info().get("jndlab"),
        "software": software_info(),
        "seed": ctx.seed,
        "randomisation_key": ctx.key,
        "start_utc": iso_utc(utc_now()),
        "end_utc": None,
        "completed": False,
        "state": "running",
        "display": display_dict(p, transfer_dict),
        "observer": ctx.observer.to_dict(),
        "columns": columns,
    }


def check_resumable(ctx: SessionContext, sidecar: dict) -> None:
    """Refuse to continue a session recorded with another protocol file, seed or observer."""
    p = ctx.protocol
    path = ctx.files.json
    checks = [("task", p.task), ("participant", ctx.participant), ("session", ctx.session),
              ("protocol_sha256", p.sha256), ("seed", ctx.seed), ("randomisation_key", ctx.key)]
    for name, value in checks:
        if sidecar.get(name) != value:
            hint = ""
            if name == "protocol_sha256":
                hint = " (the protocol file changed since the session started: restore it, or pass --new-session)"
            elif name == "seed":
                hint = " (rerun with the session's --seed)"
            raise LogError(f"{path}: {name}={sidecar.get(name)!r} in the sidecar, {value!r} now{hint}")
    now = json.loads(json.dumps(ctx.observer.to_dict()))
    if sidecar.get("observer") != now:
        raise LogError(f"{path}: the session was started with observer {json.dumps(sidecar.get('observer'))[:120]}, "
                       f"not {json.dumps(now)[:120]} (resume it with the same --observer and --params)")


def add_event(sidecar: dict, event: str, **info) -> None:
    sidecar.setdefault("history", []).append({"event": event, "utc": iso_utc(utc_now()), **info})


def start_session(ctx, presenter, *, sidecar: dict, files, resumed: bool, recovered, n_logged: int,
                  n_planned: int) -> None:
    """Mark a session running in its sidecar (a start or resume event, with how it is rendered and any
    truncated line saved aside) before its first trial, and say so."""
    event = "resume" if resumed else "start"
    info = {"next_trial": n_logged + 1, "rendering": presenter.rendering_info()}
    if recovered is not None:
        info["truncated_line_saved_to"] = str(recovered)
    add_event(sidecar, event, **info)
    sidecar["state"] = "running"
    sidecar["n_trials_logged"] = n_logged
    write_sidecar(files.json, sidecar)
    ctx.progress(event, {"next_trial": n_logged + 1, "n_trials": n_planned, "tsv": str(files.tsv)})


def finish_sidecar(sidecar: dict, path, state: str, n_logged: int, *, interrupted: bool = False) -> None:
    """Record how a session ended (completed, aborted, interrupted) and rewrite its sidecar."""
    sidecar["state"] = state
    sidecar["completed"] = state == "completed"
    sidecar["n_trials_logged"] = n_logged
    if state == "completed":
        sidecar["end_utc"] = iso_utc(utc_now())
    add_event(sidecar, "end" if state == "completed" else ("interrupted" if interrupted else "abort"),
              trials_logged=n_logged)
    write_sidecar(path, sidecar)


def fail_session(exc: BaseException, presenter, *, sidecar: dict, path, n_logged: int, written: bool) -> None:
    """After an exception in a session's trial loop: Ctrl-C leaves an aborted, resumable session; any
    other error is recorded in the sidecar's history.  The presenter (window, renderer) is closed."""
    try:
        if written and isinstance(exc, KeyboardInterrupt):
            finish_sidecar(sidecar, path, "aborted", n_logged, interrupted=True)
        elif written:
            add_event(sidecar, "error", message=str(exc).splitlines()[0] if str(exc) else type(exc).__name__,
                      trials_logged=n_logged)
            sidecar["n_trials_logged"] = n_logged
            write_sidecar(path, sidecar)
    finally:
        presenter.close()


def end_session(ctx, presenter, *, sidecar: dict, path, state: str, n_logged: int, n_planned: int) -> None:
    """A session loop that ended normally (completed or aborted): sidecar, progress event, end screen."""
    try:
        finish_sidecar(sidecar, path, state, n_logged)
        ctx.progress("abort" if state == "aborted" else "end", {"trials_logged": n_logged, "n_trials": n_planned})
        presenter.end(state)
    finally:
        presenter.close()


def _observer_of(protocol, observer, model: PerceptualModel, params_file: str | None):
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


def _next_free_session(data_dir, participant: str, task: str, start: int) -> int:
    n = start
    while SessionFiles.of(data_dir, participant, n, task).exists():
        n += 1
    return n


def _print_progress(event: str, info: dict) -> None:  # the default: silent
    return None


def run_session(
    protocol,
    *,
    participant: str,
    data_dir,
    observer,
    session: int = 1,
    seed: int = 0,
    params=None,
    new_session: bool = False,
    windowed: bool = False,
    renderer=None,
    stimulus_cache=None,
    progress: Progress | None = None,
    clock: Callable[[], float] | None = None,
) -> SessionResult:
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
    if not isinstance(protocol, (CsfProtocol, MaskingProtocol, RatingProtocol)):
        protocol = load_protocol(protocol)
    if protocol.source is None or protocol.sha256 is None:
        raise ValueError("protocol: must be read from a file with load_protocol (its path and sha256 are logged)")
    participant = check_participant(participant)
    session = check_session(session)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**63:
        raise ValueError(f"seed={seed!r}: must be a whole number from 0 to 2**63 - 1")
    seed = int(seed)
    params_file = None
    if params is None:
        model = PerceptualModel()
    elif isinstance(params, PerceptualModel):
        model = params
    else:
        params_file = str(params)
        model = load_params(params)
    observer = _observer_of(protocol, observer, model, params_file)
    data_dir = Path(data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    if new_session:
        session = _next_free_session(data_dir, participant, protocol.task, session)
    limit = protocol.session.sessions_per_participant
    if session > limit:
        raise JndlabError(f"session={session}: {protocol.source} has sessions_per_participant = {limit}")
    files = SessionFiles.of(data_dir, participant, session, protocol.task)
    report = progress or _print_progress
    with files.locked():
        existing = None
        if files.json.exists():
            existing = read_sidecar(files.json)
            if existing.get("completed") or existing.get("state") == "completed":
                raise LogError(f"{files.json}: sub-{participant} ses-{session} task-{protocol.task} is already "
                               "completed; nothing is overwritten (pass --new-session for the next free session)")
        elif files.tsv.exists():
            raise LogError(f"{files.tsv}: exists without its sidecar {files.json.name}; refusing to guess how it was "
                           "made (move it away, or pass --new-session)")
        key = randomisation_key(protocol_sha256=protocol.sha256, task=protocol.task, participant=participant,
                                session=session)
        ctx = SessionContext(protocol=protocol, participant=participant, session=session, seed=seed, key=key,
                             files=files, observer=observer, model=model, params_file=params_file, existing=existing,
                             windowed=windowed, progress=report, renderer=renderer, clock=clock,
                             stimulus_cache=stimulus_cache)
        if existing is not None:
            check_resumable(ctx, existing)
        if isinstance(protocol, RatingProtocol):
            from .rating import run_rating

            state, n_logged, n_planned, n_run = run_rating(ctx)
        else:
            from .yesno import run_yesno

            state, n_logged, n_planned, n_run = run_yesno(ctx)
    return SessionResult(tsv=files.tsv, json=files.json, participant=participant, task=protocol.task, session=session,
                         state=state, n_logged=n_logged, n_planned=n_planned, n_run=n_run,
                         resumed=existing is not None, seconds=time.perf_counter() - start)


# --------------------------------------------------------------------------- panels of simulated observers


def _panel_worker(job):
    """Run every session of ``participants`` in this process, sharing one renderer per size and one stimulus cache."""
    protocols, participants, observers, sessions, data_dir, seed, params = job
    from .yesno import StimulusCache, simulation_renderer

    results = []
    cache = StimulusCache()
    loaded = [load_protocol(p) if not isinstance(p, (CsfProtocol, MaskingProtocol, RatingProtocol)) else p
              for p in protocols]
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
    protocols = [Path(p) if not isinstance(p, (CsfProtocol, MaskingProtocol, RatingProtocol)) else p
                 for p in protocols]
    n = min(int(processes), len(participants))
    chunks = [(participants[k::n], observers[k::n]) for k in range(n)]
    jobs = [(protocols, ps, os_, sessions, Path(data_dir), seed, params) for ps, os_ in chunks]
    if n == 1:
        return _panel_worker(jobs[0])
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # "spawn": a forked child would inherit the parent's EGL/GL state, which Mesa does not support.
    # (A spawned worker imports the parent's __main__ module: run from a script or module, not stdin.)
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
        parts = list(pool.map(_panel_worker, jobs))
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
