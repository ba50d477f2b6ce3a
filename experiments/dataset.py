"""The data folder's own files, which make it a BIDS dataset: ``dataset_description.json``, ``README``,
``participants.tsv`` and ``participants.json``, ``.bidsignore`` (their content: :mod:`analysis.log_format`).

:func:`ensure_dataset` is called when a session starts (before its sidecar is first written) and
by ``jndlab upgrade-data``.  It holds an exclusive lock on the data folder while it reads and
rewrites these files (two sessions of two participants may start at once, from two processes), and
writes each through a temporary file and an atomic rename: a crash leaves the old file or the new
one, never half of one.  It never removes anything: a file the lab edited keeps its content (a key
missing from ``dataset_description.json`` is added, a participant missing from ``participants.tsv``
gets a row, the ``.bidsignore`` pattern is appended if absent).
"""

from __future__ import annotations

import fcntl
import json
import os
from contextlib import contextmanager
from pathlib import Path

from analysis.log_format import (BIDSIGNORE, NA, PARTICIPANTS_COLUMNS, LogError, columns_dict, dataset_description,
                                 readme_text, split_rows)

from .outputs import atomic_write_text

DESCRIPTION = "dataset_description.json"
README = "README"
PARTICIPANTS_TSV = "participants.tsv"
PARTICIPANTS_JSON = "participants.json"
IGNORE = ".bidsignore"


@contextmanager
def locked(data_dir: Path):
    """An exclusive lock on the data folder (waits for another process's short update to finish)."""
    fd = os.open(data_dir, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def jndlab_version() -> str | None:
    from importlib import metadata

    try:
        return metadata.version("jndlab")
    except metadata.PackageNotFoundError:  # pragma: no cover  (running from an uninstalled checkout)
        return None


def ensure_dataset(data_dir, *, bids=None, participant: str | None = None, observer: str | None = None) -> None:
    """Create or complete the dataset files of ``data_dir`` (module docstring).

    Parameters
    ----------
    data_dir : path
        An existing folder.
    bids : experiments.protocol.BidsSpec, optional
        The lab's facts (name, authors, license) for ``dataset_description.json``.
    participant : str, optional
        Add this participant to ``participants.tsv`` (if not there yet).
    observer : {"human", "simulated"}, optional
        Who answers this participant's session (``participants.tsv``'s ``observer``).
    """
    root = Path(data_dir)
    with locked(root):
        _description(root, bids)
        if not (root / README).exists():
            atomic_write_text(root / README, readme_text(jndlab_version()))
        _ignore(root)
        if participant is not None:
            _participants(root, participant, observer)


def _description(root: Path, bids) -> None:
    version = jndlab_version()
    wanted = dataset_description(name=bids.name if bids else "", authors=bids.authors if bids else (),
                                 license=bids.license if bids else "", version=version)
    path = root / DESCRIPTION
    if not path.exists():
        atomic_write_text(path, json.dumps(wanted, indent=2) + "\n")
        return
    try:
        current = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LogError(f"{path}: unreadable ({exc}); fix it or move it away (the data folder is a BIDS dataset)") \
            from None
    if not isinstance(current, dict):
        raise LogError(f"{path}: must be a JSON object (the data folder is a BIDS dataset)")
    missing = {k: v for k, v in wanted.items() if k not in current}
    if missing:
        atomic_write_text(path, json.dumps({**current, **missing}, indent=2) + "\n", overwrite=True)


def _ignore(root: Path) -> None:
    path = root / IGNORE
    if not path.exists():
        atomic_write_text(path, BIDSIGNORE)
        return
    text = path.read_text(encoding="utf-8")
    patterns = [line.strip() for line in BIDSIGNORE.splitlines() if line.strip() and not line.startswith("#")]
    absent = [p for p in patterns if p not in {line.strip() for line in text.splitlines()}]
    if absent:
        atomic_write_text(path, text + ("" if text.endswith("\n") or not text else "\n") + "\n".join(absent) + "\n",
                          overwrite=True)


def read_participants(path: Path) -> tuple[list[str], list[dict]]:
    """The header and rows of a ``participants.tsv``."""
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines:
        return [c.name for c in PARTICIPANTS_COLUMNS], []
    header = lines[0].split("\t")
    if "participant_id" not in header:
        raise LogError(f"{path}: has no participant_id column (a BIDS participants.tsv)")
    return header, [dict(zip(header, cells)) for cells in split_rows(lines, path)]


def _participants(root: Path, participant: str, observer: str | None) -> None:
    tsv, side = root / PARTICIPANTS_TSV, root / PARTICIPANTS_JSON
    header, rows = read_participants(tsv) if tsv.exists() else ([c.name for c in PARTICIPANTS_COLUMNS], [])
    header = header + [c.name for c in PARTICIPANTS_COLUMNS if c.name not in header]
    pid = f"sub-{participant}"
    row = next((r for r in rows if r.get("participant_id") == pid), None)
    changed = False
    if row is None:
        row = {"participant_id": pid}
        rows.append(row)
        changed = True
    if observer is not None:
        seen = {x for x in row.get("observer", NA).split("+") if x and x != NA} | {observer}
        value = "+".join(k for k in ("human", "simulated") if k in seen)
        if row.get("observer") != value:
            row["observer"] = value
            changed = True
    if changed or not tsv.exists():
        rows.sort(key=lambda r: r["participant_id"])
        text = "\t".join(header) + "\n" + "".join("\t".join(r.get(c, NA) or NA for c in header) + "\n" for r in rows)
        atomic_write_text(tsv, text, overwrite=True)
    if not side.exists():
        atomic_write_text(side, json.dumps(columns_dict(PARTICIPANTS_COLUMNS), indent=2) + "\n")
