"""Validation of the names that become parts of file paths: participant ids, task names, session numbers.

A BIDS label is a non-empty run of ASCII letters and digits (BIDS "label": alphanumeric only), so
it can contain no path separator, no ``..``, no dot, dash or underscore (which BIDS uses between
entities), no whitespace and no control character.  Everything the session runner writes lives at
``DATA_DIR/sub-<participant>/ses-<session>/sub-<participant>_ses-<session>_task-<task>_beh.*``; with
validated labels no part of that path can escape ``DATA_DIR``, and :func:`session_dir` checks it once
more after resolving symbolic links.
"""

from __future__ import annotations

import re
from pathlib import Path

import checks
from jnd.errors import JndlabError

#: Longest label accepted (BIDS sets no limit; file systems do, and nobody types longer ids).
MAX_LABEL_LENGTH = 64
_LABEL = re.compile(r"[A-Za-z0-9]+", re.ASCII)


class IdError(JndlabError):
    """A participant id, task name or session number that cannot be used in a path."""


def check_label(value, *, what: str) -> str:
    """``value`` if it is a BIDS label (ASCII letters and digits, 1 to 64 of them), else an :class:`IdError`.

    Parameters
    ----------
    value : str
    what : str
        Name used in the message, e.g. ``"participant"`` or ``"task"``.

    Examples
    --------
    >>> check_label("sim01", what="participant")
    'sim01'
    >>> check_label("../x", what="participant")
    Traceback (most recent call last):
    ...
    experiments.ids.IdError: participant='../x': must be 1 to 64 ASCII letters or digits (a BIDS label: no '/', '.', '-', '_', spaces or control characters)
    """
    if not isinstance(value, str):
        raise IdError(f"{what}={value!r}: must be a string of ASCII letters or digits")
    if not (1 <= len(value) <= MAX_LABEL_LENGTH) or _LABEL.fullmatch(value) is None:
        raise IdError(f"{what}={value!r}: must be 1 to {MAX_LABEL_LENGTH} ASCII letters or digits "
                      "(a BIDS label: no '/', '.', '-', '_', spaces or control characters)")
    return value


def check_participant(value) -> str:
    """A validated participant id (see :func:`check_label`)."""
    return check_label(value, what="participant")


def check_task(value) -> str:
    """A validated task name (see :func:`check_label`)."""
    return check_label(value, what="task")


def check_session(value) -> int:
    """A session number: an integer >= 1 (the BIDS label is its decimal form, ``ses-1``)."""
    try:
        return checks.integer("session", value, lo=1, hi=9999, strict=True)
    except checks.CheckError:
        raise IdError(f"session={value!r}: must be a whole number from 1 to 9999") from None


def session_dir(data_dir, participant: str, session: int) -> Path:
    """``data_dir/sub-<participant>/ses-<session>``, checked to lie inside ``data_dir``.

    Raises
    ------
    IdError
        If a label is invalid, or if the folder resolves outside ``data_dir`` (a symbolic link
        pointing elsewhere).
    """
    participant = check_participant(participant)
    session = check_session(session)
    root = Path(data_dir)
    folder = root / f"sub-{participant}" / f"ses-{session}"
    resolved_root = root.resolve()
    if not folder.resolve().is_relative_to(resolved_root):
        raise IdError(f"{folder}: resolves to {folder.resolve()}, outside the data folder {resolved_root}")
    return folder


def log_stem(participant: str, session: int, task: str) -> str:
    """``sub-<participant>_ses-<session>_task-<task>_beh`` (validated)."""
    return f"sub-{check_participant(participant)}_ses-{check_session(session)}_task-{check_task(task)}_beh"
