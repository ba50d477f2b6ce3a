"""The stimulus list of the validation protocol: a TSV of reference meshes, their noisy versions, how the noise was made."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import checks

from .binder import ProtocolError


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
    fmpd: float | None = None
    line: int = 0



#: Columns of the stimulus list: required, then optional.
STIMULUS_LIST_REQUIRED = ("reference", "stimulus", "noise_method", "noise_level", "direction")
STIMULUS_LIST_OPTIONAL = ("model", "mrms", "jnd_score", "fmpd")


def load_stimulus_list(path) -> tuple[StimulusEntry, ...]:
    """Read a stimulus list: a tab-separated file with a header line, ``#`` comment lines allowed.

    Columns: ``reference``, ``stimulus`` (mesh paths, relative to the list file), ``noise_method``,
    ``noise_level`` (a number), ``direction``, and optionally ``model`` (default: the reference
    file's stem), ``mrms``, ``jnd_score`` and ``fmpd`` (numbers or ``n/a``).  The mesh files are not read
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
        for c in ("noise_level", "mrms", "jnd_score", "fmpd"):
            if c not in row or (c != "noise_level" and row[c] == "n/a"):
                numbers[c] = None
                continue
            try:
                numbers[c] = checks.number(c, row[c], lo=0)
            except checks.CheckError:
                raise ProtocolError(f"{path}: line {k}: column {c!r} is {row[c]!r}, expected a number >= 0"
                                    + ("" if c == "noise_level" else " or n/a")) from None
        model = row.get("model") or Path(row["reference"]).stem
        entries.append(StimulusEntry(
            reference=row["reference"], stimulus=row["stimulus"], noise_method=row["noise_method"],
            noise_level=numbers["noise_level"], direction=row["direction"], model=model,
            reference_path=path.parent / row["reference"], stimulus_path=path.parent / row["stimulus"],
            mrms=numbers["mrms"], jnd_score=numbers["jnd_score"], fmpd=numbers["fmpd"], line=k,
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
    models: dict = {}
    for e in entries:  # the analysis groups ratings by model: one model, one reference
        first = models.setdefault(e.model, e)
        if first.reference != e.reference:
            raise ProtocolError(f"{path}: line {e.line}: model {e.model!r} is already the name of reference "
                                f"{first.reference!r} (line {first.line}), not of {e.reference!r}; give each reference "
                                "its own name in a model column")
    return tuple(entries)

