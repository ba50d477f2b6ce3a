"""A session's life, the same for every task: its files and lock, its sidecar and events, the trial loop, how it ends.

Where things happen (both runners, :mod:`experiments.yesno` and :mod:`experiments.rating`)::

    files = SessionFiles.of(data_dir, participant, session, task)   # folder, TSV, sidecar
    with files.locked():                                             # one process per session folder
        rows, recovered = read_logged(files, columns)                # the log so far (a cut last line saved aside)
        ... the runner checks the rows against its schedule and rebuilds its state ...
        run_trials(ctx, make_presenter, sidecar=..., columns=..., n_logged=len(rows), n_planned=...,
                   recovered=recovered, trial=trial)

:func:`run_trials` is the one trial loop: it opens the presenter (a window, or an offscreen
simulation), marks the session running in its sidecar (:func:`start_session`), shows the
instructions, then for each trial calls the runner's ``trial(presenter, k)`` (which shows the
trial and returns its row) and appends the row to the TSV (one write, flush and fsync per row,
:class:`experiments.logs.TsvLog`).  A trial that returns None (the participant aborted from the
pause screen) ends the loop.  The session then ends through :func:`end_session` (completed or
aborted: sidecar, progress event, end screen) or, on an exception, :func:`fail_session` (Ctrl-C
leaves an aborted, resumable session; any other error is recorded in the sidecar's history).

Sidecar events (``history``): ``start``/``resume`` (with how it is rendered and any truncated line
saved aside), ``pause``, ``continue``, ``abort``, ``interrupted``, ``error``, ``end``.  Every write
seals the sidecar (:func:`analysis.log_format.seal`: the metadata's SHA-256 and the TSV's so far).

Resume checks (:func:`existing_session`), before anything on disk is changed: the sidecar is of this
format and has every key of its kind with a value of its type; its metadata and the TSV are those
it sealed (an edited field, a TSV deleted, cut or edited is refused in one line); a completed
session is never run again; the protocol file, seed and observer are the session's, and so are the files
recorded by their SHA-256 (the display calibration; a rating session's meshes).  The runner then checks
the rows against the session's schedule and replays them (:mod:`experiments.yesno`, :mod:`experiments.rating`).
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from analysis.log_format import (DATATYPE, METADATA_KEY, SCHEMA_VERSION, check_integrity, check_metadata,
                                 sidecar_document, split_document, task_fields)
from jnd.errors import JndlabError
from jnd.perception import PerceptualModel

from .dataset import ensure_dataset
from .ids import log_stem, session_dir
from .logs import LogError, TsvLog, iso_utc, read_json, read_rows, recover_truncated, utc_now, write_sidecar
from .screens import fill

Progress = Callable[[str, dict], None]


@dataclass
class SessionFiles:
    """The two files of one session (``DATA/sub-<id>/ses-<n>/beh/``), and its folder's lock."""

    data_dir: Path
    folder: Path
    tsv: Path
    json: Path

    @classmethod
    def of(cls, data_dir, participant: str, session: int, task: str) -> "SessionFiles":
        folder = session_dir(data_dir, participant, session) / DATATYPE
        stem = log_stem(participant, session, task)
        return cls(Path(data_dir), folder, folder / f"{stem}.tsv", folder / f"{stem}.json")

    def exists(self) -> bool:
        return any(p.exists() or p.is_symlink() for p in (self.tsv, self.json))

    def check_regular(self) -> None:
        """Refuse a symbolic link (dangling or not) or a non-regular file where the session's files go."""
        for p in (self.folder, self.tsv, self.json):
            if p.is_symlink():
                target = os.readlink(p)
                dangling = "" if p.exists() else ", which does not exist"
                raise LogError(f"{p}: is a symbolic link to {target!r}{dangling}; a session's files are regular files "
                               "that jndlab writes itself (move the link away)")
            if p.exists() and p is not self.folder and not p.is_file():
                raise LogError(f"{p}: is not a regular file (move it away)")

    @contextmanager
    def locked(self):
        """Create the folder and hold an exclusive lock on it for the block.

        Folders created here are removed again at the end of the block if they are still empty (a run
        refused before its first write leaves no ``sub-*/ses-*/beh/`` behind: the BIDS validator counts
        an empty participant folder missing from ``participants.tsv`` as an error).
        """
        created = [p for p in (self.folder, *self.folder.parents) if not p.exists()]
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
            for p in created:  # deepest first; a folder holding anything stays
                try:
                    p.rmdir()
                except OSError:
                    break
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


@dataclass
class SessionContext:
    """Everything a runner needs, resolved by :func:`experiments.session.run_session`.

    Attributes
    ----------
    protocol : CsfProtocol, MaskingProtocol or RatingProtocol
    participant : str
    session : int
    seed : int
    key : str
        The randomisation key (:func:`experiments.design.randomisation_key`).
    files : SessionFiles
    observer : HumanObserver, SimulatedObserver or SimulatedRater
    model : PerceptualModel
    params_file : str or None
    existing : Sidecar or None
        The sidecar of the session being resumed (None for a new session), checked (:func:`existing_session`).
    windowed : bool
    progress : callable(event, info)
    renderer, clock, stimulus_cache
        Optional shared resources (see :func:`experiments.session.run_session`).
    """

    protocol: object
    participant: str
    session: int
    seed: int
    key: str
    files: SessionFiles
    observer: object
    model: PerceptualModel
    params_file: str | None
    existing: "Sidecar | None"
    windowed: bool
    progress: Progress
    renderer: object | None = None
    clock: Callable[[], float] | None = None
    stimulus_cache: object | None = None

    @property
    def resumed(self) -> bool:
        return self.existing is not None


# --------------------------------------------------------------------------- the sidecar


@dataclass
class Sidecar:
    """A session's sidecar as the runner holds it: the whole document, jndlab's metadata in it (:attr:`meta`,
    what the events change), written (sealed) by :meth:`write`."""

    path: Path
    document: dict

    @property
    def meta(self) -> dict:
        return self.document[METADATA_KEY]

    def write(self) -> None:
        write_sidecar(self.path, self.document)


def new_sidecar(ctx: "SessionContext", meta: dict, *, columns) -> Sidecar:
    """The sidecar of a new session: the BIDS task keys and column descriptions, and ``meta`` under ``"jndlab"``."""
    p = ctx.protocol
    tasks = task_fields(task=p.task, kind=p.kind, description=p.description,
                        instructions=fill(p.instructions.text, p.keys.names()), lab=p.bids.sidecar_keys())
    return Sidecar(ctx.files.json, sidecar_document(meta, columns=columns, tasks=tasks))


def existing_session(files: SessionFiles, protocol, *, participant: str, session: int) -> Sidecar | None:
    """The sidecar of the session to resume (None for a new session), checked before anything changes (module docstring)."""
    files.check_regular()
    if not files.json.exists():
        if files.tsv.exists():
            raise LogError(f"{files.tsv}: exists without its sidecar {files.json.name}; refusing to guess how it was "
                           "made (move it away, or pass --new-session)")
        return None
    document = read_json(files.json)
    try:
        meta, _ = split_document(document, where=files.json)
        check_metadata(meta, method=protocol.method, where=files.json)
        try:
            data = files.tsv.read_bytes()
        except FileNotFoundError:
            data = None
        check_integrity(meta, data, where=files.json, tsv_where=files.tsv)
    except LogError as exc:
        raise LogError(f"{exc}; nothing was changed (or start the next session with --new-session)") from None
    if meta["completed"] or meta["state"] == "completed":
        raise LogError(f"{files.json}: sub-{participant} ses-{session} task-{protocol.task} is already "
                       "completed; nothing is overwritten (pass --new-session for the next free session)")
    return Sidecar(files.json, document)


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


def display_dict(protocol, transfer_dict: dict) -> dict:
    """The sidecar's ``display``: the protocol's screen, its transfer and the display model."""
    spec = protocol.display
    return {"resolution_px": list(spec.resolution_px), "diagonal_in": spec.diagonal_in,
            "viewing_distance_cm": spec.viewing_distance_cm, "bits_per_channel": spec.bits_per_channel,
            "dither": spec.dither, "background": spec.background, "transfer": transfer_dict,
            "model": spec.display().to_dict()}


def base_sidecar(ctx: SessionContext, *, transfer_dict: dict) -> dict:
    """jndlab's metadata every task has (a new session): :data:`analysis.log_format.METADATA_KEYS`."""
    p = ctx.protocol
    software = software_info()
    return {
        "schema_version": SCHEMA_VERSION,
        "task": p.task,
        "kind": p.kind,
        "method": p.method,
        "participant": ctx.participant,
        "session": ctx.session,
        "protocol_file": str(p.source),
        "protocol_sha256": p.sha256,
        "software_version": software.get("jndlab"),
        "software": software,
        "seed": ctx.seed,
        "randomisation_key": ctx.key,
        "start_utc": iso_utc(utc_now()),
        "end_utc": None,
        "completed": False,
        "state": "running",
        "display": display_dict(p, transfer_dict),
        "observer": ctx.observer.to_dict(),
    }


def check_resumable(ctx: SessionContext, sidecar: dict) -> None:
    """Refuse to continue a session recorded with another protocol file, seed or observer (``sidecar``: its metadata)."""
    p = ctx.protocol
    path = ctx.files.json
    expected = [("task", p.task), ("participant", ctx.participant), ("session", ctx.session),
                ("protocol_sha256", p.sha256), ("seed", ctx.seed), ("randomisation_key", ctx.key)]
    for name, value in expected:
        if sidecar.get(name) != value:
            hint = ""
            if name == "protocol_sha256":
                hint = " (the protocol file changed since the session started: restore it, or pass --new-session)"
            elif name == "seed":
                hint = " (rerun with the session's --seed)"
            raise LogError(f"{path}: {name}={sidecar.get(name)!r} in the sidecar, {value!r} now{hint}")
    now = json.loads(json.dumps(ctx.observer.to_dict()))
    then = sidecar.get("observer")
    if then != now:
        differ = "; ".join(f"{k}={a!r} then, {b!r} now" for k, a, b in _differences(then, now, "observer")[:3])
        raise LogError(f"{path}: the session was started with another observer ({differ}); resume it with the same "
                       "--observer and --params")


def _differences(a, b, prefix: str) -> list[tuple[str, object, object]]:
    """The dotted keys where two JSON values differ, with both values (dicts compared key by key, lists whole)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            out += _differences(a.get(k), b.get(k), f"{prefix}.{k}")
        return out
    return [] if a == b else [(prefix, a, b)]


def check_same_display(path, sidecar: dict, transfer_dict: dict) -> None:
    """Refuse to continue a session whose display calibration file changed since it started.

    The protocol's hash covers everything else of the display; the calibration is a file of its own, recorded
    by its SHA-256 (``display.transfer.sha256``; ``sidecar``: the session's metadata).
    """
    then = (sidecar.get("display") or {}).get("transfer", {}).get("sha256")
    now = transfer_dict.get("sha256")
    if then != now:
        file = transfer_dict.get("file") or (sidecar.get("display") or {}).get("transfer", {}).get("file")
        raise LogError(f"{path}: display.transfer.sha256={then!r} in the sidecar, {now!r} now (the display "
                       f"calibration {file or ''} changed since the session started: restore it, or pass --new-session)")


def add_event(sidecar: dict, event: str, **info) -> None:
    """Append an event to the sidecar's ``history`` (not written: the caller writes the sidecar)."""
    sidecar.setdefault("history", []).append({"event": event, "utc": iso_utc(utc_now()), **info})


@dataclass
class SessionHooks:
    """What the window presenters call when the participant pauses and continues: an event in the sidecar, written.

    ``n_logged`` is kept up to date by :func:`run_trials`.
    """

    sidecar: Sidecar
    n_logged: int = 0

    def pause(self) -> None:
        self._event("pause")

    def resume(self) -> None:
        self._event("continue")

    def _event(self, event: str) -> None:
        add_event(self.sidecar.meta, event, trials_logged=self.n_logged)
        self.sidecar.meta["n_trials_logged"] = self.n_logged
        self.sidecar.write()


# --------------------------------------------------------------------------- the log so far


def read_logged(files: SessionFiles, columns) -> tuple[list[dict], Path | None]:
    """The rows logged so far, and where a truncated last line was saved (None if the log ended cleanly).

    A last line cut by a crash is moved to ``<tsv>.truncated-<k>`` (:func:`experiments.logs.recover_truncated`);
    a log whose header never got written is removed (nothing in it to keep).
    """
    if not files.tsv.exists():
        return [], None
    contents = read_rows(files.tsv, columns)
    recovered = recover_truncated(files.tsv, contents) if contents.truncated else None
    if files.tsv.stat().st_size == 0:
        files.tsv.unlink()  # created but its header never written: nothing to keep
    return contents.rows, recovered


def rows_on_disk(tsv: Path, counted: int) -> int:
    """The complete rows in a session's log (its lines after the header), or ``counted`` if it cannot be read.

    What an interrupted session's sidecar records: SIGTERM (or Ctrl-C) can land after a row is written and
    before the loop counts it, and the row on disk is logged all the same.  A line cut short is not counted.
    """
    try:
        return max(tsv.read_bytes().count(b"\n") - 1, 0)
    except OSError:
        return counted


# --------------------------------------------------------------------------- start, loop, end


def start_session(ctx, presenter, *, sidecar: Sidecar, recovered, n_logged: int, n_planned: int) -> None:
    """Mark a session running in its sidecar (a start or resume event, with how it is rendered and any
    truncated line saved aside) before its first trial, and say so.  The data folder's BIDS files
    (:func:`experiments.dataset.ensure_dataset`) are written first."""
    p = ctx.protocol
    ensure_dataset(ctx.files.data_dir, bids=p.bids, participant=ctx.participant,
                   observer="human" if ctx.observer.to_dict().get("kind") == "human" else "simulated")
    event = "resume" if ctx.resumed else "start"
    info = {"next_trial": n_logged + 1, "rendering": presenter.rendering_info()}
    if recovered is not None:
        info["truncated_line_saved_to"] = str(recovered)
    meta = sidecar.meta
    add_event(meta, event, **info)
    meta["state"] = "running"
    meta["n_trials_logged"] = n_logged
    sidecar.write()
    ctx.progress(event, {"next_trial": n_logged + 1, "n_trials": n_planned, "tsv": str(ctx.files.tsv)})


def finish_sidecar(sidecar: Sidecar, state: str, n_logged: int, *, interrupted: bool = False) -> None:
    """Record how a session ended (completed, aborted, interrupted) and rewrite its sidecar."""
    meta = sidecar.meta
    meta["state"] = state
    meta["completed"] = state == "completed"
    meta["n_trials_logged"] = n_logged
    if state == "completed":
        meta["end_utc"] = iso_utc(utc_now())
    add_event(meta, "end" if state == "completed" else ("interrupted" if interrupted else "abort"),
              trials_logged=n_logged)
    sidecar.write()


def fail_session(exc: BaseException, presenter, *, sidecar: Sidecar, n_logged: int, written: bool) -> None:
    """After an exception in a session's trial loop: Ctrl-C leaves an aborted, resumable session; any
    other error is recorded in the sidecar's history.  The presenter (window, renderer) is closed."""
    try:
        if written and isinstance(exc, KeyboardInterrupt):
            finish_sidecar(sidecar, "aborted", n_logged, interrupted=True)
        elif written:
            add_event(sidecar.meta, "error", message=str(exc).splitlines()[0] if str(exc) else type(exc).__name__,
                      trials_logged=n_logged)
            sidecar.meta["n_trials_logged"] = n_logged
            sidecar.write()
    finally:
        presenter.close()


def end_session(ctx, presenter, *, sidecar: Sidecar, state: str, n_logged: int, n_planned: int) -> None:
    """A session loop that ended normally (completed or aborted): sidecar, progress event, end screen."""
    try:
        finish_sidecar(sidecar, state, n_logged)
        ctx.progress("abort" if state == "aborted" else "end", {"trials_logged": n_logged, "n_trials": n_planned})
        presenter.end(state)
    finally:
        presenter.close()


def open_presenter(make_presenter: Callable[[SessionHooks], object], hooks: SessionHooks):
    """``make_presenter(hooks)``; a window that cannot open (no display, ...) is one JndlabError line, nothing written."""
    try:
        return make_presenter(hooks)
    except RuntimeError as exc:  # glfw could not open a window
        raise JndlabError(str(exc).splitlines()[0]) from None


#: A runner's trial: ``trial(presenter, k)`` shows trial ``k`` and returns its TSV row and the
#: ``logged`` progress event's info, or None if the participant aborted.
Trial = Callable[[object, int], "tuple[dict, dict] | None"]


def run_trials(ctx: SessionContext, make_presenter, *, sidecar: Sidecar, columns, n_logged: int, n_planned: int,
               recovered, trial: Trial) -> tuple[str, int, int]:
    """The trial loop of every session (module docstring).

    Parameters
    ----------
    ctx : SessionContext
    make_presenter : callable(SessionHooks) -> presenter
        The presenter has ``rendering_info()``, ``begin(next_trial=, n_trials=)``, ``end(state)``, ``close()``.
    sidecar : Sidecar
        The session's sidecar (new, or the one resumed), rewritten at every event.
    columns : sequence of Column
        The TSV's columns.
    n_logged : int
        Rows already in the log (a resumed session continues with trial ``n_logged + 1``).
    n_planned : int
        Trials of the whole session.
    recovered : Path or None
        Where a truncated last line was saved (:func:`read_logged`).
    trial : callable(presenter, k) -> (row, info) or None

    Returns
    -------
    (state, n_logged, n_run) : ("completed" or "aborted", int, int)
    """
    files = ctx.files
    hooks = SessionHooks(sidecar, n_logged)
    presenter = open_presenter(make_presenter, hooks)
    n_run = 0
    state = "running"
    written = False
    try:
        start_session(ctx, presenter, sidecar=sidecar, recovered=recovered, n_logged=n_logged, n_planned=n_planned)
        written = True
        with TsvLog(files.tsv, columns) as log:
            if log.created:
                sidecar.write()  # seal the header too: a TSV deleted from now on is noticed, not started afresh
            if n_logged < n_planned and not presenter.begin(next_trial=n_logged + 1, n_trials=n_planned):
                state = "aborted"
            for k in range(n_logged + 1, n_planned + 1):
                if state == "aborted":
                    break
                done = trial(presenter, k)
                if done is None:
                    state = "aborted"
                    break
                row, info = done
                log.append(row)
                n_logged, n_run = k, n_run + 1
                hooks.n_logged = n_logged
                ctx.progress("logged", {"trial": k, "n_trials": n_planned, **info})
        if state != "aborted":
            state = "completed"
    except BaseException as exc:
        if written:
            n_logged = rows_on_disk(files.tsv, n_logged)  # a signal between a row's write and its count
        fail_session(exc, presenter, sidecar=sidecar, n_logged=n_logged, written=written)
        raise
    end_session(ctx, presenter, sidecar=sidecar, state=state, n_logged=n_logged, n_planned=n_planned)
    return state, n_logged, n_run
