"""Converting a data folder of jndlab's first layout (``schema_version`` 1, before BIDS) in place: ``jndlab upgrade-data``.

The first layout kept each session's ``_beh.tsv`` and ``_beh.json`` directly in ``sub-<id>/ses-<n>/``,
the column descriptions under the sidecar's ``columns`` and jndlab's fields at its top level.  The
conversion, for every session (checked all first: nothing is written if one cannot be converted):

1. the original sidecar is copied, byte for byte, to ``sourcedata/jndlab-layout-1/sub-<id>/ses-<n>/``
   (BIDS ignores ``sourcedata/``): nothing it held is lost;
2. the new sidecar is written to ``sub-<id>/ses-<n>/beh/``: the BIDS task keys and column descriptions
   of :mod:`analysis.log_format`, and under ``"jndlab"`` the original fields (``columns`` aside, which
   the column descriptions replace), ``schema_version`` 2, an ``upgraded`` event in the history, sealed
   over the TSV's complete lines (:func:`analysis.log_format.seal`);
3. the TSV (and any ``.truncated-<k>`` fragment beside it) is moved, unchanged, into ``beh/`` (a
   rename: atomic);
4. the original sidecar is removed from the session folder.

Every file is written atomically and the folder fsynced; a conversion interrupted at any point is
completed by running the command again.  The dataset's own files (``dataset_description.json``,
``README``, ``participants.tsv``, ...) are then written (:func:`experiments.dataset.ensure_dataset`).
A session folder locked by a running session is refused.

``TaskDescription`` and ``Instructions`` come from the protocol file the session ran when it is found
with the SHA-256 the sidecar recorded (at its recorded path, or among the files given as
``protocols``); without it ``Instructions`` is left out (the BIDS validator then warns: the text
shown to the participant is not known) and the conversion says so.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from analysis.log_format import (DATATYPE, LOG_NAME, METADATA_KEY, OLD_LAYOUT_GLOBS, SCHEMA_VERSION, TASK_METHOD,
                                 LogError, check_metadata, iso_utc, seal, sidecar_document, task_fields, utc_now)

from .dataset import ensure_dataset, jndlab_version
from .logs import COLUMNS_BY_METHOD, fsync_dir, read_json
from .outputs import atomic_write_bytes, atomic_write_text
from .screens import fill

#: Where the original sidecars are kept, relative to the data folder.
ORIGINALS = Path("sourcedata") / "jndlab-layout-1"


@dataclass(frozen=True)
class OldSession:
    """One session of the first layout, as found (and checked) before anything is converted."""

    folder: Path        # sub-<id>/ses-<n>
    stem: str
    sidecar: dict       # the original sidecar
    sidecar_bytes: bytes
    tsv: Path | None    # where the TSV is now (None: none was written)
    fragments: tuple[Path, ...]

    @property
    def target(self) -> Path:
        return self.folder / DATATYPE


@dataclass(frozen=True)
class UpgradeReport:
    """What :func:`upgrade` did."""

    data_dir: Path
    converted: tuple[Path, ...]            # the new sidecars
    without_instructions: tuple[Path, ...]  # their protocol file was not found

    def summary(self) -> str:
        if not self.converted:
            return f"{self.data_dir}: no logs of jndlab's first layout; nothing to convert"
        out = (f"{self.data_dir}: converted {len(self.converted)} session(s) to the BIDS layout (sub-*/ses-*/beh/); "
               f"the original sidecars are in {self.data_dir / ORIGINALS}")
        if self.without_instructions:
            out += (f"; {len(self.without_instructions)} sidecar(s) have no Instructions (their protocol file was not "
                    "found with the SHA-256 they recorded: pass it with --protocol)")
        return out


def _lock(folder: Path) -> int:
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise LogError(f"{folder}: a session is running in this folder; convert the data folder when it has ended") \
            from None
    return fd


def find_old_sessions(data_dir) -> list[OldSession]:
    """Every session of the first layout under ``data_dir``, checked (a LogError names the first that cannot be converted)."""
    root = Path(data_dir)
    stems: dict[tuple[Path, str], None] = {}
    for pattern in OLD_LAYOUT_GLOBS:
        for path in sorted(root.glob(pattern)):
            stems[(path.parent, path.name[: -len(path.suffix)])] = None
    out = []
    for folder, stem in stems:
        js, tsv = folder / f"{stem}.json", folder / f"{stem}.tsv"
        m = LOG_NAME.match(f"{stem}.tsv")
        if m is None:
            raise LogError(f"{tsv}: not a jndlab log name (sub-<id>_ses-<n>_task-<task>_beh); nothing was converted")
        if folder.parts[-2:] != (f"sub-{m.group('sub')}", f"ses-{m.group('ses')}"):
            raise LogError(f"{js}: its name does not match its folder {folder}; nothing was converted")
        new_json = folder / DATATYPE / f"{stem}.json"
        if not js.exists():
            raise LogError(f"{tsv}: a log without its sidecar {js.name}; nothing was converted (move it away)")
        for p in (js, tsv):
            if p.is_symlink() or (p.exists() and not p.is_file()):
                raise LogError(f"{p}: not a regular file; nothing was converted")
        sidecar_bytes = js.read_bytes()
        sidecar = read_json(js)
        version = sidecar.get("schema_version")
        if type(version) is not int or version != 1:
            raise LogError(f"{js}: schema_version={version!r}: not a sidecar of jndlab's first layout (1); nothing was "
                           "converted")
        task, method = sidecar.get("task"), sidecar.get("method")
        if (sidecar.get("participant"), sidecar.get("session"), task) != \
                (m.group("sub"), int(m.group("ses")) if m.group("ses").isdigit() else m.group("ses"), m.group("task")):
            raise LogError(f"{js}: its participant, session and task are not its file name's; nothing was converted")
        if method not in COLUMNS_BY_METHOD or sidecar.get("kind") not in TASK_METHOD:
            raise LogError(f"{js}: method={method!r}, kind={sidecar.get('kind')!r}: not a jndlab session; nothing "
                           "was converted")
        moved_tsv = folder / DATATYPE / f"{stem}.tsv"
        if tsv.exists():
            if moved_tsv.exists() or moved_tsv.is_symlink():
                raise LogError(f"{moved_tsv}: already exists beside the log to move there, {tsv}; nothing was converted")
            current = tsv
        else:
            current = moved_tsv if moved_tsv.exists() else None  # moved by an interrupted conversion, or never written
        if new_json.is_symlink() or (new_json.exists() and not new_json.is_file()):
            raise LogError(f"{new_json}: not a regular file; nothing was converted")
        if new_json.exists() and not _written_by_this_conversion(new_json, root, folder, stem):
            raise LogError(f"{new_json}: already exists beside the sidecar to convert there, {js}; nothing was "
                           "converted (move it away)")
        fragments = tuple(sorted(folder.glob(f"{stem}.tsv.truncated-*")))
        out.append(OldSession(folder, stem, sidecar, sidecar_bytes, current, fragments))
    return out


def _written_by_this_conversion(new_json: Path, root: Path, folder: Path, stem: str) -> bool:
    """Whether ``new_json`` is the new sidecar an interrupted conversion of this same session wrote (its history
    ends with the ``upgraded`` event naming this session's original sidecar), which a new run may replace."""
    try:
        history = json.loads(new_json.read_bytes())[METADATA_KEY]["history"]
        last = history[-1]
    except (OSError, ValueError, KeyError, IndexError, TypeError):
        return False
    return isinstance(last, dict) and last.get("event") == "upgraded" and \
        last.get("original_sidecar") == str(_original(root, folder, stem).relative_to(root))


def _original(root: Path, folder: Path, stem: str) -> Path:
    """Where a session's original sidecar is kept: ``sourcedata/jndlab-layout-1/sub-<id>/ses-<n>/<stem>.json``."""
    return root / ORIGINALS / folder.relative_to(root) / f"{stem}.json"


def _protocol_texts(paths) -> dict[str, bytes]:
    texts = {}
    for p in paths:
        try:
            raw = Path(p).read_bytes()
        except OSError as exc:
            raise LogError(f"--protocol {p}: cannot read ({exc.strerror or exc})") from None
        texts[hashlib.sha256(raw).hexdigest()] = raw
    return texts


def _protocol_of(sidecar: dict, texts: dict[str, bytes]):
    """The protocol the session ran (parsed, its stimulus list not read), if its file is found with the recorded hash."""
    from .protocol import ProtocolError, protocol_from_dict

    sha = sidecar.get("protocol_sha256")
    raw = texts.get(sha)
    if raw is None:
        try:
            candidate = Path(sidecar.get("protocol_file", "")).read_bytes()
        except (OSError, TypeError, ValueError):
            candidate = None
        if candidate is not None and hashlib.sha256(candidate).hexdigest() == sha:
            raw = candidate
    if raw is None:
        return None
    try:
        return protocol_from_dict(tomllib.loads(raw.decode("utf-8")), source=str(sidecar.get("protocol_file")))
    except (ProtocolError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None


def new_document(old: OldSession, protocol, *, original: Path) -> dict:
    """The new sidecar of an old session (module docstring, step 2), not sealed yet."""
    sidecar = old.sidecar
    meta = {k: v for k, v in sidecar.items() if k != "columns"}
    meta["schema_version"] = SCHEMA_VERSION
    meta["history"] = list(meta.get("history", [])) + [{
        "event": "upgraded", "utc": iso_utc(utc_now()), "from_schema_version": 1,
        "software_version": jndlab_version(), "original_sidecar": str(original)}]
    method = sidecar["method"]
    if protocol is not None:
        tasks = task_fields(task=sidecar["task"], kind=sidecar["kind"], description=protocol.description,
                            instructions=fill(protocol.instructions.text, protocol.keys.names()),
                            lab=protocol.bids.sidecar_keys())
    else:
        tasks = task_fields(task=sidecar["task"], kind=sidecar["kind"], description="", instructions="")
        del tasks["Instructions"]
    return sidecar_document(meta, columns=COLUMNS_BY_METHOD[method], tasks=tasks)


def prepare(root: Path, old: OldSession, protocol) -> tuple[Path, dict]:
    """Where the original sidecar goes, and the new sidecar (sealed over the TSV's complete lines and checked)."""
    original = _original(root, old.folder, old.stem)
    if original.exists() and original.read_bytes() != old.sidecar_bytes:
        raise LogError(f"{original}: already exists with other bytes than {old.folder / (old.stem + '.json')}; "
                       "nothing was converted")
    data = old.tsv.read_bytes() if old.tsv is not None else b""
    complete = data[: data.rfind(b"\n") + 1]  # a cut last line is resume's to set aside, not sealed
    document = new_document(old, protocol, original=original.relative_to(root))
    seal(document[METADATA_KEY], complete)
    check_metadata(document[METADATA_KEY], method=old.sidecar["method"], where=old.folder / f"{old.stem}.json")
    return original, document


def _convert(old: OldSession, original: Path, document: dict) -> Path:
    target = old.target
    target.mkdir(exist_ok=True)
    original.parent.mkdir(parents=True, exist_ok=True)
    if not original.exists():
        atomic_write_bytes(original, old.sidecar_bytes)
    new_json = target / f"{old.stem}.json"
    atomic_write_text(new_json, json.dumps(document, indent=2, allow_nan=False) + "\n", overwrite=True)
    if old.tsv is not None and old.tsv.parent != target:
        os.rename(old.tsv, target / old.tsv.name)
    for fragment in old.fragments:
        os.rename(fragment, target / fragment.name)
    fsync_dir(target)
    (old.folder / f"{old.stem}.json").unlink()
    fsync_dir(old.folder)
    return new_json


def upgrade(data_dir, *, protocols=()) -> UpgradeReport:
    """Convert every session of the first layout under ``data_dir`` in place (module docstring)."""
    root = Path(data_dir)
    if not root.is_dir():
        raise LogError(f"{root}: {'not a folder' if root.exists() else 'no such data folder'} (a data folder "
                       "holds sub-*/ses-*/beh/ logs)")
    sessions = find_old_sessions(root)
    texts = _protocol_texts(protocols)
    locks = []
    try:
        for folder in dict.fromkeys(old.folder for old in sessions):
            locks.append(_lock(folder))  # no session may run in a folder being converted
        found = [(old, _protocol_of(old.sidecar, texts)) for old in sessions]
        prepared = [prepare(root, old, protocol) for old, protocol in found]  # every check before any write
        converted, without = [], []
        for (old, protocol), (original, document) in zip(found, prepared):
            converted.append(_convert(old, original, document))
            if protocol is None:
                without.append(converted[-1])
    finally:
        for fd in locks:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
    for old, protocol in found:
        observer = old.sidecar.get("observer") or {}
        ensure_dataset(root, bids=protocol.bids if protocol is not None else None,
                       participant=old.sidecar["participant"],
                       observer="human" if observer.get("kind") == "human" else "simulated")
    return UpgradeReport(root, tuple(converted), tuple(without))
