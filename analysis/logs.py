"""Reading a data folder of BIDS behavioural logs written by the session runner, and checking them first.

Layout and format: :mod:`analysis.log_format`
(``DIR/sub-<id>/ses-<n>/beh/sub-<id>_ses-<n>_task-<task>_beh.tsv`` with a ``_beh.json`` sidecar).
Only the columns the analysis needs are required (the runner writes more).  A log is used only when
it is what it says it is; each of these is a one-line :class:`LogError` naming the file (and, for a
row, its line), or with ``skip_bad=True`` a listed exclusion, never a silent drop:

- identity: the file lies in ``sub-<id>/ses-<n>/beh/``, its name's participant, session and task are
  the sidecar's, and the sidecar's randomisation key is the one they and its protocol hash give;
- format: the sidecar is of this format (a folder of the first layout is refused with the line that
  names ``jndlab upgrade-data``; an unknown ``schema_version`` too) and has every key of its kind;
- integrity: the sidecar's metadata and the TSV are those the session sealed
  (:func:`analysis.log_format.check_integrity`: an edited field, an edited, cut, reordered or
  replaced TSV is refused);
- rows: trial numbers 1, 2, ... in order, each row's condition (or stimulus) one of the sidecar's, as
  many rows as the sidecar says were logged (a session still ``running`` may have more: its process
  died; a last line cut by that crash is not a trial and is left out);
- the folder: no sidecar without its TSV, no TSV without its sidecar, no log twice (the same
  randomisation key, or the same trials, in two places).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pandas as pd

from .log_format import (ANALYSIS_COLUMNS, DATATYPE, LOG_GLOB, LOG_NAME, SIDECAR_GLOB, TASK_METHOD, LogError,
                         check_integrity, check_metadata, column, old_layout_files, old_layout_message,
                         randomisation_key, split_document, split_rows)


def _kind(task: str, name: str) -> str:
    """How the analysis reads a column: ``bool`` for a 0/1 flag, else its dtype."""
    c = column(TASK_METHOD[task], name)
    return "bool" if c.is_flag else c.dtype


#: Columns the analysis reads, by task, with the kind of value each must hold (from :mod:`analysis.log_format`).
TASK_COLUMNS = MappingProxyType({task: MappingProxyType({name: _kind(task, name) for name in names})
                                 for task, names in ANALYSIS_COLUMNS.items()})


@dataclass(frozen=True, eq=False)
class SessionLog:
    """One session's trials and sidecar.

    Attributes
    ----------
    tsv : Path
    participant, session, task : str
        From the file name (checked against the sidecar).
    sidecar : dict
        jndlab's metadata of the sidecar (its ``"jndlab"`` object: ``quest``, ``conditions``, ``state``, ...).
    trials : pandas.DataFrame
        One row per trial, the required columns converted to their kinds (``dummy`` and
        ``response`` as bool, ``mask_contrast`` NaN where ``n/a``).
    bids : dict
        The sidecar's BIDS keys (``TaskName``, ..., the column descriptions).
    """

    tsv: Path
    participant: str
    session: str
    task: str
    sidecar: dict
    trials: pd.DataFrame = field(repr=False)
    bids: dict = field(default_factory=dict, repr=False)
    #: SHA-256 of the TSV's trial rows (everything after the header), when they hold their onset times: the same
    #: trials in two places are one log copied.  Empty for a log without times (nothing to tell copies apart).
    rows_sha256: str = field(default="", repr=False)

    @property
    def completed(self) -> bool:
        return bool(self.sidecar.get("completed", False))


def find_logs(data_dir) -> list[Path]:
    """Every ``*_beh.tsv`` under ``data_dir/sub-*/ses-*/beh/``, sorted."""
    root = Path(data_dir)
    if not root.is_dir():
        raise LogError(f"{root}: {'not a folder' if root.exists() else 'no such data folder'} (a data folder "
                       "holds sub-*/ses-*/beh/ logs)")
    return sorted(root.glob(LOG_GLOB))


def _convert(values: pd.Series, kind: str, path: Path, column: str) -> pd.Series:
    """Convert a column of strings; raise naming the first bad row (its line number in the file)."""
    s = values.astype(str).str.strip()
    missing = s.isin(["n/a", "nan", "NaN", ""])
    if kind == "str":
        bad = missing
    elif kind == "bool":
        bad = ~s.isin(["0", "1", "True", "False", "true", "false"])
    else:
        num = pd.to_numeric(s.where(~missing), errors="coerce")
        if kind == "float":
            bad = num.isna() & ~missing  # n/a is allowed (NaN), text is not
        else:
            bad = num.isna() | (num != np.round(num))
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        expected = {"str": "a value", "bool": "0 or 1", "int": "a whole number", "float": "a number or n/a"}[kind]
        raise LogError(f"{path}: line {row + 2}: column {column!r} is {values.iloc[row]!r}, expected {expected}")
    if kind == "str":
        return s
    if kind == "bool":
        return s.isin(["1", "True", "true"])
    if kind == "int":
        return num.round().astype(np.int64)
    return num.astype(float)


def _identity(tsv: Path, match) -> None:
    sub, ses = match.group("sub"), match.group("ses")
    parts = tsv.parent.parts[-3:]
    if parts != (f"sub-{sub}", f"ses-{ses}", DATATYPE):
        raise LogError(f"{tsv}: a log of sub-{sub} ses-{ses} must be in sub-{sub}/ses-{ses}/{DATATYPE}/, not in "
                       f"{'/'.join(parts)}/ (was it moved or copied?)")


def _check_sidecar_identity(meta: dict, where: Path, *, participant: str, session: str, task: str, kind: str) -> None:
    checks = (("participant", participant), ("session", int(session) if session.isdigit() else session),
              ("task", task), ("kind", kind), ("method", TASK_METHOD[kind]))
    for name, value in checks:
        if meta[name] != value:
            raise LogError(f"{where}: its {name} is {meta[name]!r} but the file name says {value!r} (a log moved, "
                           "copied or renamed is not used)")
    key = randomisation_key(protocol_sha256=meta["protocol_sha256"], task=task, participant=participant,
                            session=meta["session"])
    if meta["randomisation_key"] != key:
        raise LogError(f"{where}: its randomisation_key is not the one its protocol, task, participant and session "
                       "give (the sidecar was edited or copied)")


def _split_lines(data: bytes, tsv: Path) -> list[str]:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise LogError(f"{tsv}: not UTF-8 text ({exc})") from None
    return text.splitlines()


def _check_rows(trials: pd.DataFrame, meta: dict, tsv: Path, *, method: str) -> None:
    numbers = trials["trial"].to_numpy()
    expected = np.arange(1, len(numbers) + 1)
    if len(numbers) and not np.array_equal(numbers, expected):
        k = int(np.flatnonzero(numbers != expected)[0])
        seen = int(numbers[k]) in set(numbers[:k].tolist())
        raise LogError(f"{tsv}: line {k + 2}: trial {int(numbers[k])} where {k + 1} was expected (trial numbers "
                       f"{'repeated' if seen else 'out of order or missing'}: the log was edited)")
    if method == "yesno":
        ids = {c.get("id") for c in meta["conditions"] if isinstance(c, dict)}
        bad = ~trials["condition"].isin(ids)
        what = "condition"
    else:
        ids = {e.get("stimulus") for e in meta["stimuli"] if isinstance(e, dict)}
        bad = ~trials["stimulus"].isin(ids) if "stimulus" in trials else pd.Series(False, index=trials.index)
        what = "stimulus"
    if bad.any():
        k = int(np.flatnonzero(bad.to_numpy())[0])
        raise LogError(f"{tsv}: line {k + 2}: {what} {trials[what].iloc[k]!r} is not one of its sidecar's")
    logged, state = meta["n_trials_logged"], meta["state"]
    if state in ("completed", "aborted") and logged != len(trials):
        raise LogError(f"{tsv}: {len(trials)} trial rows, but its sidecar ({state}) says {logged} were "
                       "logged: the file was truncated or edited")
    if state == "running" and len(trials) < logged:
        raise LogError(f"{tsv}: {len(trials)} trial rows, fewer than the {logged} its sidecar says were logged: the "
                       "file was truncated")


def read_log(tsv, *, kind: str | None = None) -> SessionLog:
    """Read and check one ``_beh.tsv`` and its sidecar (module docstring).

    Parameters
    ----------
    tsv : path
    kind : {"csf", "masking", "validation"}, optional
        The experiment the log must be; default: the one its task label names (``csf``, ``masking``,
        ``validation``).  Give it to read a log whose task has another label.
    """
    tsv = Path(tsv)
    m = LOG_NAME.match(tsv.name)
    if not m:
        raise LogError(f"{tsv}: not a BIDS behavioural log name (sub-<id>_ses-<n>_task-<name>_beh.tsv)")
    task = m.group("task")
    kind = task if kind is None else kind
    if kind not in TASK_COLUMNS:
        raise LogError(f"{tsv}: unknown task {task!r} (expected one of {', '.join(TASK_COLUMNS)})")
    _identity(tsv, m)
    method = TASK_METHOD[kind]
    sidecar_path = tsv.with_suffix(".json")
    try:
        document = json.loads(sidecar_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LogError(f"{tsv}: missing sidecar {sidecar_path.name}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LogError(f"{sidecar_path}: unreadable sidecar ({exc})") from None
    meta, bids = split_document(document, where=sidecar_path)
    check_metadata(meta, method=method, where=sidecar_path, read_only=True)
    _check_sidecar_identity(meta, sidecar_path, participant=m.group("sub"), session=m.group("ses"), task=task,
                            kind=kind)
    try:
        data = tsv.read_bytes()
    except OSError as exc:
        raise LogError(f"{tsv}: unreadable ({exc.strerror or exc})") from None
    if meta["state"] == "running" and data and not data.endswith(b"\n"):
        # The process died in the middle of writing a row: that trial was not logged (resume sets the
        # fragment aside and runs it again); the complete rows before it are.
        data = data[: data.rfind(b"\n") + 1]
    lines = _split_lines(data, tsv)
    if not lines:
        raise LogError(f"{tsv}: empty file (no header)")
    header = lines[0].split("\t")
    columns = TASK_COLUMNS[kind]
    missing = [c for c in columns if c not in header]
    if missing:
        raise LogError(f"{tsv}: missing column {missing[0]!r} (a {kind} log needs {', '.join(columns)})")
    raw = pd.DataFrame(split_rows(lines, tsv), columns=header, dtype=str)
    trials = raw.copy()
    for name, how in columns.items():
        trials[name] = _convert(raw[name], how, tsv, name) if len(raw) else pd.Series(dtype=object)
    if method == "rating" and "stimulus" in header:
        trials["stimulus"] = raw["stimulus"].str.strip() if len(raw) else pd.Series(dtype=object)
    _check_rows(trials, meta, tsv, method=method)
    if method == "yesno" and len(trials):
        if (trials["contrast_achieved"] <= 0).any():
            row = int(np.flatnonzero((trials["contrast_achieved"] <= 0).to_numpy())[0])
            raise LogError(f"{tsv}: line {row + 2}: column 'contrast_achieved' must be > 0")
    # Last, what the checks above cannot see: any other change to the TSV or to jndlab's metadata.
    check_integrity(meta, data, where=sidecar_path, tsv_where=tsv)
    # Rows with their onset times to the microsecond cannot be another session's: their digest finds a copy.
    body = data[data.find(b"\n") + 1:] if b"\n" in data else b""
    digest = hashlib.sha256(body).hexdigest() if "onset_utc" in header and body else ""
    return SessionLog(tsv=tsv, participant=m.group("sub"), session=m.group("ses"), task=task, sidecar=meta,
                      trials=trials.reset_index(drop=True), bids=bids, rows_sha256=digest)


@dataclass(frozen=True)
class Folder:
    """The usable logs of a data folder and the files that were skipped (with why)."""

    logs: tuple[SessionLog, ...]
    skipped: tuple[tuple[Path, str], ...] = ()
    #: The data folder they were read from (None for logs made in memory).
    root: Path | None = None

    def of_task(self, task: str) -> list[SessionLog]:
        return [log for log in self.logs if log.task == task]

    @property
    def files(self) -> list[str]:
        return [str(log.tsv) for log in self.logs]


def _duplicate(log: SessionLog, seen_keys: dict, seen_rows: dict) -> str | None:
    key = log.sidecar["randomisation_key"]
    if key in seen_keys:
        return (f"{log.tsv}: the same session (randomisation key) as {seen_keys[key]}: a log that appears twice is "
                "used once (this copy is not)")
    if log.rows_sha256 and log.rows_sha256 in seen_rows:
        return f"{log.tsv}: the same trials as {seen_rows[log.rows_sha256]}: a copied log is not used twice"
    seen_keys[key] = log.tsv
    seen_rows[log.rows_sha256] = log.tsv
    return None


def read_folder(data_dir, *, skip_bad: bool = False, tasks=None) -> Folder:
    """Read every log of a data folder (module docstring).

    Parameters
    ----------
    skip_bad : bool
        If False (default) the first unusable file raises :class:`LogError`; if True it is listed in
        :attr:`Folder.skipped` and the others are kept.
    tasks : iterable of str, optional
        Keep only these tasks (others are not read at all).
    """
    root = Path(data_dir)
    paths = find_logs(root)
    old = old_layout_files(root)
    wanted = set(tasks) if tasks is not None else None

    def task_of(path: Path) -> str | None:
        m = LOG_NAME.match(path.with_suffix(".tsv").name)
        return m.group("task") if m else None

    old_layout = [(p, old_layout_message(root, p)) for p in old if wanted is None or task_of(p) in wanted]
    orphans = [(j, f"{j}: a sidecar without its log {j.with_suffix('.tsv').name}")
               for j in sorted(root.glob(SIDECAR_GLOB)) if not j.with_suffix(".tsv").exists()
               and (wanted is None or task_of(j) in wanted)]
    if not paths and not old_layout and not orphans:
        raise LogError(f"{data_dir}: no sub-*/ses-*/beh/*_beh.tsv logs found")
    logs, skipped = [], []

    def bad(path: Path, why: str) -> None:
        if not skip_bad:
            raise LogError(why)
        skipped.append((path, why))

    for path, why in old_layout:  # the folder must be converted first: say so before anything else
        bad(path, why)
    seen_keys: dict = {}
    seen_rows: dict = {}
    for path in paths:
        if wanted is not None and task_of(path) not in wanted:
            continue
        try:
            log = read_log(path)
        except LogError as exc:
            bad(path, str(exc))
            continue
        why = _duplicate(log, seen_keys, seen_rows)
        if why is not None:
            bad(path, why)
            continue
        logs.append(log)
    for path, why in orphans:
        bad(path, why)
    return Folder(tuple(logs), tuple(skipped), root)
