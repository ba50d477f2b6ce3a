"""What every protocol kind has: the top-level keys, ``[display]``, ``[instructions]``, and the display transfer.

:class:`ProtocolBase` holds the top-level keys (``schema_version``, ``kind``, ``task``,
``description``) and the file the protocol was read from; :func:`transfer_of` turns ``[display]``
into the renderer's transfer (gamma, or a measured calibration file) and its sidecar description.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

from jnd.display import Display

from .binder import ProtocolError
from .fields import finite, label, put, size, whole

#: Version of the protocol files' keys.
SCHEMA_VERSION = 1
#: Which experiment of the paper (sections 3.3.1, 3.3.2, 5).
KINDS = ("csf", "masking", "validation")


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
        put(self, "resolution_px", size("resolution_px", self.resolution_px, even_width=True))
        put(self, "diagonal_in", finite("diagonal_in", self.diagonal_in, lo=1.0, hi=1000.0))
        put(self, "viewing_distance_cm", finite("viewing_distance_cm", self.viewing_distance_cm, lo=1.0, hi=10000.0))
        if self.gamma is not None:
            put(self, "gamma", finite("gamma", self.gamma, lo=0.1, hi=10.0))
        if self.calibration is not None:
            if not str(self.calibration).strip():
                raise ValueError(f"calibration={self.calibration!r}: must be a file path")
            if self.gamma is not None:
                raise ValueError(f"calibration={self.calibration!r}: give either gamma or calibration, not both")
        if self.bits_per_channel not in (8, 10) or isinstance(self.bits_per_channel, bool):
            raise ValueError(f"bits_per_channel={self.bits_per_channel!r}: must be 8 or 10")
        put(self, "background", finite("background", self.background, lo=0.0, hi=1.0))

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
        put(self, "font_px", whole("font_px", self.font_px, 8, 200))
        put(self, "luminance", finite("luminance", self.luminance, lo=0.0, hi=1.0))


def check_placeholders(instructions: InstructionsSpec, names: dict[str, str]) -> None:
    """Every ``{name}`` of the instruction texts must be one of the protocol's keys (``names``), and every brace
    part of one: a typo would otherwise be shown to the participant as typed."""
    for field_name in ("text", "pause_text", "end_text"):
        text = getattr(instructions, field_name)
        for m in re.finditer(r"\{([^{}]*)\}", text):
            if m.group(1) not in names:
                raise ValueError(f"instructions.{field_name}: unknown placeholder {{{m.group(1)}}} (the keys it can "
                                 f"name: {', '.join('{' + k + '}' for k in names)})")
        rest = re.sub(r"\{[^{}]*\}", "", text)
        if "{" in rest or "}" in rest:
            raise ValueError(f"instructions.{field_name}: a brace without its pair in {text!r} (placeholders are "
                             "written {name})")


def _text(name: str, value, *, single_line: bool = True) -> str:
    if not isinstance(value, str) or (single_line and ("\n" in value or "\r" in value)):
        raise ValueError(f"{name}={value!r}: must be {'one line of ' if single_line else ''}text")
    return value.strip()


@dataclass(frozen=True)
class BidsSpec:
    """``[bids]``: facts about the study that only the lab knows, for the BIDS dataset the sessions write.

    BIDS recommends them; without them the official validator warns (one warning per missing key),
    the data are still valid.  The dataset keys go into ``dataset_description.json`` when the data
    folder is created (a key missing from an existing one is added; nothing in it is changed); the
    sidecar keys into every session's ``_beh.json``.

    Parameters
    ----------
    name : str
        The dataset's ``Name`` (default ``"jndlab sessions"``).
    authors : list of str
        ``Authors``, one person per entry.
    license : str
        ``License`` of the data (an SPDX identifier, e.g. ``"CC0-1.0"``, ``"CC-BY-4.0"``).
    institution_name, institution_address, institutional_department_name : str
        Where the sessions ran (``InstitutionName``, ...).
    cog_atlas_id, cogpo_id : str
        URIs of the task's Cognitive Atlas and CogPO terms (``CogAtlasID``, ``CogPOID``).
    """

    name: str = ""
    authors: tuple[str, ...] = ()
    license: str = ""
    institution_name: str = ""
    institution_address: str = ""
    institutional_department_name: str = ""
    cog_atlas_id: str = ""
    cogpo_id: str = ""

    def __post_init__(self) -> None:
        for name in ("name", "license", "institution_name", "institution_address", "institutional_department_name",
                     "cog_atlas_id", "cogpo_id"):
            put(self, name, _text(name, getattr(self, name)))
        authors = tuple(_text(f"authors[{k}]", a) for k, a in enumerate(self.authors))
        if any(not a for a in authors):
            raise ValueError(f"authors={list(self.authors)!r}: an author is empty")
        put(self, "authors", authors)
        for name in ("cog_atlas_id", "cogpo_id"):
            value = getattr(self, name)
            if value and not value.startswith(("https://", "http://")):
                raise ValueError(f"{name}={value!r}: must be a URI (https://...)")

    def sidecar_keys(self) -> dict:
        """The BIDS sidecar keys given (``InstitutionName``, ..., ``CogAtlasID``, ``CogPOID``)."""
        keys = {"InstitutionName": self.institution_name, "InstitutionAddress": self.institution_address,
                "InstitutionalDepartmentName": self.institutional_department_name,
                "CogAtlasID": self.cog_atlas_id, "CogPOID": self.cogpo_id}
        return {k: v for k, v in keys.items() if v}


@dataclass(frozen=True, kw_only=True)
class ProtocolBase:
    """The top-level keys of every protocol, and where it was read from.

    Parameters
    ----------
    schema_version : int
        Must be :data:`SCHEMA_VERSION`.
    kind : {"csf", "masking", "validation"}
    task : str
        BIDS task label of the logs (ASCII letters and digits).
    description : str
        What the protocol measures (the first sentence of the logs' ``TaskDescription``).
    bids : BidsSpec
        ``[bids]``: the lab's facts for the BIDS dataset.
    source, sha256
        The file and the SHA-256 of its bytes (set by :func:`experiments.protocol.load_protocol`).
    """

    schema_version: int
    kind: str
    task: str
    description: str = ""
    bids: BidsSpec = field(default_factory=BidsSpec)
    source: Path | None = field(default=None, metadata={"toml": False})
    sha256: str | None = field(default=None, metadata={"toml": False})

    #: The kind this class describes (set by each subclass).
    expected_kind = None

    def __post_init__(self) -> None:
        if isinstance(self.schema_version, bool) or self.schema_version != SCHEMA_VERSION:
            raise ValueError(f"schema_version={self.schema_version!r}: this jndlab reads schema_version {SCHEMA_VERSION}")
        if self.kind != self.expected_kind:
            raise ValueError(f"kind={self.kind!r}: must be {self.expected_kind!r} for a {type(self).__name__}")
        label("task", self.task)
        put(self, "description", _text("description", self.description, single_line=False))
        if hasattr(self, "instructions") and hasattr(self, "keys"):
            check_placeholders(self.instructions, self.keys.names())

    def resolve(self, path: str) -> Path:
        """A path of the protocol (calibration, stimulus list) relative to the protocol file's folder."""
        p = Path(path)
        if p.is_absolute() or self.source is None:
            return p
        return self.source.parent / p


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def transfer_of(protocol):
    """The display transfer of a protocol and its sidecar description (reads a calibration file).

    Returns
    -------
    (stimuli.transfer.GammaTransfer or Calibration, dict)
    """
    from stimuli.transfer import Calibration, GammaTransfer

    spec = protocol.display
    if spec.calibration is None:
        transfer = GammaTransfer(spec.transfer_gamma)
        return transfer, transfer.to_dict()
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
