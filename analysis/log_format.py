"""The log format, written down once: the data folder's layout, the TSV columns and cells, the sidecar's keys.

The session writer (:mod:`experiments.logs`, :mod:`experiments.lifecycle`, :mod:`experiments.dataset`)
imports this module to write the logs and the reader (:mod:`analysis.logs`) imports it to check
them; nothing else spells a column, a unit, a key or a path.  (``experiments`` may import
``analysis``, never the reverse.)

The data folder is a BIDS dataset (BIDS 1.11, behavioural data; checked by the official validator,
``bids-validator-deno``, in the tests)::

    DATA_DIR/dataset_description.json      Name, BIDSVersion, DatasetType, GeneratedBy (jndlab), ...
    DATA_DIR/README                        what the folder holds and how it is laid out
    DATA_DIR/participants.tsv, .json      one row per participant (participant_id, observer)
    DATA_DIR/.bidsignore                   the crash fragments (*.truncated-<k>) jndlab keeps beside a log
    DATA_DIR/sub-<id>/ses-<n>/beh/sub-<id>_ses-<n>_task-<task>_beh.tsv    one row per trial
    DATA_DIR/sub-<id>/ses-<n>/beh/sub-<id>_ses-<n>_task-<task>_beh.json   its sidecar

TSV.  UTF-8, tab-separated, a header line with the column names, then one line per trial, ``n/a``
for a missing value.  Integers are written in decimal, floats with ``repr`` (17 significant digits:
a float read back is bitwise the one written, which is what makes replaying QUEST from the log
exact), flags as 0/1, times as ISO 8601 UTC (``2026-01-31T14:03:07.123456Z``, BIDS ``datetime``).
:data:`YESNO_COLUMNS` and :data:`RATING_COLUMNS` describe every column.

Sidecar (``_beh.json``).  At its top level, as BIDS asks: ``TaskName``, ``TaskDescription``,
``Instructions`` (and the lab's ``InstitutionName``, ... when the protocol's ``[bids]`` gives them),
then one object per TSV column (``LongName``, ``Description``, ``Units``, ``Levels``, ``Format``,
``HED`` for some).  jndlab's own metadata (protocol hash, display, QUEST, observer, software, the
session's history, ...: :data:`METADATA_KEYS`) is one object under the key ``"jndlab"``
(:data:`METADATA_KEY`), which no BIDS key and no column can be.  It ends with ``integrity``: the
SHA-256 of the metadata's canonical JSON and of the first ``tsv_bytes`` bytes of the TSV (all of
it once the session has ended), so that an edited sidecar or an edited, cut, reordered or
copied log is refused by resume and by the analysis instead of read (:func:`check_integrity`).

Adding a column is one line in the tuple of its method (and its value in the row the runner
builds: ``experiments.yesno.yesno_row`` or ``experiments.rating.rating_row``).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from types import MappingProxyType

from jnd.errors import JndlabError

#: Version of the format (the sidecar's ``jndlab.schema_version``); 1 was the layout before BIDS (no ``beh/``).
SCHEMA_VERSION = 2
#: The BIDS version the dataset follows, and the HED schema of its ``HED`` annotations (both bundled with
#: the validator: checked offline).
BIDS_VERSION = "1.11.1"
HED_VERSION = "8.4.0"
#: Where jndlab's own metadata lives in a sidecar.
METADATA_KEY = "jndlab"
NA = "n/a"
DTYPES = ("int", "float", "str", "bool", "datetime")
#: BIDS ``Format`` of each dtype.
BIDS_FORMATS = MappingProxyType({"int": "integer", "float": "number", "str": "string", "bool": "integer",
                                 "datetime": "datetime"})


class LogError(JndlabError):
    """A log that cannot be read, resumed or analysed; the message names the file (and line)."""


@dataclass(frozen=True)
class Column:
    """One TSV column: its BIDS description, dtype, units and levels.

    Parameters
    ----------
    name : str
        Column name in the header (lower case, ASCII, ``_`` between words).
    description : str
    dtype : {"int", "float", "str", "bool", "datetime"}
        ``datetime`` is text in ISO 8601 UTC (:func:`iso_utc`).
    units : str, optional
    levels : dict of str to str, optional
        For categorical columns: value -> meaning (BIDS ``Levels``).
    long_name : str, optional
        BIDS ``LongName`` (default: the name with spaces).
    hed : str or dict, optional
        BIDS ``HED`` annotation (HED :data:`HED_VERSION`): a string with ``#`` for a value column, or
        value -> tags for a categorical one.
    """

    name: str
    description: str
    dtype: str
    units: str | None = None
    levels: dict | None = None
    long_name: str | None = None
    hed: str | dict | None = None

    def __post_init__(self) -> None:
        if re.fullmatch(r"[a-z][a-z0-9_]*", self.name, re.ASCII) is None or self.name == METADATA_KEY:
            raise ValueError(f"name={self.name!r}: a column name is lower-case ASCII letters, digits and '_' "
                             f"(and not {METADATA_KEY!r})")
        if self.dtype not in DTYPES:
            raise ValueError(f"dtype={self.dtype!r}: must be one of {', '.join(DTYPES)}")
        if self.levels is not None:
            object.__setattr__(self, "levels", MappingProxyType(dict(self.levels)))
        if isinstance(self.hed, dict):
            object.__setattr__(self, "hed", MappingProxyType(dict(self.hed)))

    @property
    def is_flag(self) -> bool:
        """A 0/1 column (``levels`` exactly ``"0"`` and ``"1"``): read as a bool by the analysis."""
        return self.dtype == "int" and self.levels is not None and set(self.levels) == {"0", "1"}

    def to_dict(self) -> dict:
        """The column's BIDS description: ``LongName``, ``Description``, ``Format``, and ``Units``, ``Levels``,
        ``HED`` when it has them."""
        out = {"LongName": self.long_name or self.name.replace("_", " "), "Description": self.description,
               "Format": BIDS_FORMATS[self.dtype]}
        if self.units is not None:
            out["Units"] = self.units
        if self.levels is not None:
            out["Levels"] = dict(self.levels)
        if self.hed is not None:
            out["HED"] = self.hed if isinstance(self.hed, str) else dict(self.hed)
        return out


def _c(name, description, dtype, units=None, levels=None, *, long_name=None, hed=None) -> Column:
    return Column(name, description, dtype, units, levels, long_name, hed)


_KEY_PRESS = "Participant-response, (Press, Keyboard-key)"

#: Columns of the Yes/No tasks (csf, masking), in file order.
YESNO_COLUMNS: tuple[Column, ...] = (
    _c("trial", "Trial number in session order, from 1", "int", long_name="Trial number", hed="Experimental-trial/#"),
    _c("condition", "Condition id (sidecar 'conditions'): f<frequency cpd> for csf, m<mask contrast / CSF threshold> "
       "for masking", "str", long_name="Condition"),
    _c("dummy", "1 for a dummy condition (run first to stabilise the answers; kept but not to be fitted)", "int",
       levels={"0": "measured", "1": "dummy"}),
    _c("frequency_cpd", "Commanded spatial frequency of the displaced face pair", "float", "cycles per degree"),
    _c("mask_contrast", "Commanded mask contrast (Michelson, Eq. 2) of the target pair in the reference; n/a for csf",
       "float", "Michelson contrast"),
    _c("intensity_commanded", "Intensity QUEST suggested (its next_intensity, within the hardware bounds)", "float",
       "log10 contrast"),
    _c("contrast_commanded", "The contrast the stimulus was built for: 10**intensity_commanded (in a simulated session "
       "with simulation.snap_to_grid, 10 to intensity_commanded rounded onto QUEST's grid)", "float",
       "Michelson contrast"),
    _c("contrast_achieved", "Contrast the stimulus achieved: csf, the displaced pair's contrast; masking, the "
       "increment delta_c of the target pair over the mask", "float", "Michelson contrast"),
    _c("intensity_used", "Intensity QUEST was updated with: log10(contrast_achieved), clamped onto QUEST's grid if "
       "off it (see quest_clamped)", "float", "log10 contrast"),
    _c("response", "Answer: 1 = yes, I see a difference; 0 = no", "int", levels={"0": "no", "1": "yes"},
       long_name="Response", hed={"0": f"{_KEY_PRESS}, Label/no", "1": f"{_KEY_PRESS}, Label/yes"}),
    _c("response_key", "Key pressed (glfw name); 'simulated' for a simulated observer", "str"),
    _c("rt_s", "Response time from the swap that showed the stimulus to the key press; n/a for a simulated observer",
       "float", "s"),
    _c("onset_utc", "When the stimulus was shown (ISO 8601, UTC)", "datetime", long_name="Stimulus onset"),
    _c("response_utc", "When the answer was given (ISO 8601, UTC)", "datetime", long_name="Response time of day"),
    _c("quest_mean", "QUEST posterior mean of the condition's threshold after this trial (QuestMean)", "float",
       "log10 contrast"),
    _c("quest_sd", "QUEST posterior SD after this trial (QuestSd)", "float", "log10 units"),
    _c("frequency_achieved_cpd", "Achieved frequency of the displaced (csf) or target (masking) pair in the test mesh",
       "float", "cycles per degree"),
    _c("mask_contrast_achieved", "Achieved mask contrast of the target pair in the reference (masking); n/a for csf "
       "(the reference plane is flat: contrast 0)", "float", "Michelson contrast"),
    _c("displacement", "Displacement of the displaced vertex", "float", "model units (cm)"),
    _c("light_x", "Light direction (unit vector towards the light, model space = camera space), x", "float"),
    _c("light_y", "Light direction, y", "float"),
    _c("light_z", "Light direction, z", "float"),
    _c("stimulus_contrast", "Contrast of the target pair in the test mesh (masking: mask + delta_c; csf: as "
       "contrast_achieved)", "float", "Michelson contrast"),
    _c("max_delta_contrast", "Largest contrast change over every pair the displacement changed (masking; csf: n/a)",
       "float", "Michelson contrast"),
    _c("quest_clamped", "1 if intensity_used was clamped onto QUEST's grid (a QuestRangeWarning)", "int",
       levels={"0": "no", "1": "yes"}),
    _c("p_yes_model", "Simulated observer: its probability of answering yes (Eq. 11 with false alarms and lapses); "
       "n/a for a human", "float", "probability"),
    _c("neighbour_contrast_ratio", "Masking: largest contrast change among the other face pairs the displacement "
       "changed, over the target pair's (contrast_achieved); below 1 when the target pair dominates "
       "(stimuli.masking); n/a for csf", "float", "ratio"),
)

#: Columns added at the end of a log's columns after logs of this schema version were first written: a log
#: without them (an older jndlab's) is still read and resumed, and reads them as n/a.
LATER_COLUMNS: frozenset[str] = frozenset({"neighbour_contrast_ratio"})

#: Columns of the rating task (validation), in file order.
RATING_COLUMNS: tuple[Column, ...] = (
    _c("trial", "Trial number in session order, from 1", "int", long_name="Trial number", hed="Experimental-trial/#"),
    _c("dummy", "1 for a dummy trial (shown first to stabilise the scores; not to be analysed)", "int",
       levels={"0": "measured", "1": "dummy"}),
    _c("model", "Name of the reference model", "str"),
    _c("reference", "Reference mesh (left), as in the stimulus list", "str"),
    _c("stimulus", "Noisy mesh (right), as in the stimulus list", "str"),
    _c("noise_method", "How the noise was made (e.g. jnd, roughness, uniform)", "str"),
    _c("noise_level", "Noise level (the paper's beta)", "float"),
    _c("direction", "Noise direction (normal or random)", "str"),
    _c("light", "Light fixed to the camera: front or top-left", "str"),
    _c("rating", "Visibility of the noise, 0 (invisible) to 5 (clearly visible)", "int",
       levels={"0": "invisible", **{str(k): f"score {k} of 5, between invisible (0) and clearly visible (5)"
                                    for k in range(1, 5)}, "5": "clearly visible"},
       long_name="Rating", hed={str(k): f"{_KEY_PRESS}, Label/rating-{k}" for k in range(6)}),
    _c("response_key", "Key pressed (glfw name); 'simulated' for a simulated rater", "str"),
    _c("interaction_s", "Time from the pair's appearance to the accepted rating (>= the protocol's "
       "min_interaction_s)", "float", "s"),
    _c("n_early_keys", "Rating keys pressed before min_interaction_s (refused)", "int"),
    _c("rotation_s", "Time spent rotating the view", "float", "s"),
    _c("yaw_deg", "View rotation about the vertical axis when the rating was given", "float", "degrees"),
    _c("pitch_deg", "View elevation when the rating was given", "float", "degrees"),
    _c("onset_utc", "When the pair was shown (ISO 8601, UTC; for a simulated rater, on the simulation's clock, which "
       "advances by the simulated viewing times from the session's start)", "datetime", long_name="Stimulus onset"),
    _c("response_utc", "When the rating was accepted (ISO 8601, UTC; for a simulated rater, on the simulation's "
       "clock)", "datetime", long_name="Response time of day"),
    _c("mrms", "MRMS of the stimulus against its reference, relative to the bounding-box diagonal, from the "
       "stimulus list; n/a if not listed", "float"),
    _c("jnd_score", "JND score S of the noise (Eq. 19): from the stimulus list, or computed by the simulated "
       "rater; n/a otherwise", "float"),
)

COLUMNS_BY_METHOD = MappingProxyType({"yesno": YESNO_COLUMNS, "rating": RATING_COLUMNS})

#: The tasks the analysis knows, and the columns it reads from each (the runner writes all of its method's).
ANALYSIS_COLUMNS = MappingProxyType({
    "csf": ("trial", "condition", "dummy", "frequency_cpd", "contrast_achieved", "intensity_used", "response"),
    "masking": ("trial", "condition", "dummy", "frequency_cpd", "contrast_achieved", "intensity_used", "response",
                "mask_contrast"),
    "validation": ("trial", "dummy", "reference", "noise_method", "noise_level", "direction", "light", "rating"),
})
TASK_METHOD = MappingProxyType({"csf": "yesno", "masking": "yesno", "validation": "rating"})


def column(method: str, name: str) -> Column:
    """The :class:`Column` ``name`` of a method's log."""
    for c in COLUMNS_BY_METHOD[method]:
        if c.name == name:
            return c
    raise KeyError(f"{method} logs have no column {name!r}")


def columns_dict(columns) -> dict:
    """The sidecar's column descriptions: ``{name: {"LongName", "Description", "Format", "Units", "Levels", "HED"}}``."""
    return {c.name: c.to_dict() for c in columns}


def _check_schema() -> None:
    for method, columns in COLUMNS_BY_METHOD.items():
        names = [c.name for c in columns]
        if len(set(names)) != len(names):
            raise AssertionError(f"{method}: a column is listed twice")
    for task, names in ANALYSIS_COLUMNS.items():
        for name in names:
            column(TASK_METHOD[task], name)


_check_schema()


# --------------------------------------------------------------------------- cells


def utc_now() -> datetime:
    return datetime.now(timezone.utc)


def iso_utc(t: datetime) -> str:
    """ISO 8601 in UTC with microseconds and a ``Z``."""
    return t.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def format_value(value, dtype: str) -> str:
    """One TSV cell: ``n/a`` for None/NaN, ``repr`` for floats, decimal for ints, text for strings."""
    if value is None:
        return NA
    if dtype in ("int", "bool"):
        if isinstance(value, float) and not math.isfinite(value):
            return NA
        return str(int(value))
    if dtype == "float":
        v = float(value)
        return NA if not math.isfinite(v) else repr(v)
    text = str(value)
    if "\t" in text or "\n" in text or "\r" in text:
        raise ValueError(f"value={text!r}: a TSV cell must not contain tabs or newlines")
    return text if text else NA


def parse_value(text: str, dtype: str, *, where: str):
    """Inverse of :func:`format_value` (``n/a`` -> None)."""
    if text == NA:
        return None
    try:
        if dtype in ("int", "bool"):
            return int(text)
        if dtype == "float":
            return float(text)
    except ValueError:
        raise LogError(f"{where}: {text!r} is not {'a whole number' if dtype != 'float' else 'a number'}") from None
    return text


def split_rows(lines: list[str], where) -> list[list[str]]:
    """The cells of each non-blank line of a TSV after its header ``lines[0]``, each as many as the header's.

    ``where`` (the file) starts the message of a row with another number of fields, which names its line.
    """
    n = len(lines[0].split("\t"))
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) != n:
            raise LogError(f"{where}: line {k}: {len(cells)} fields where the header has {n}")
        rows.append(cells)
    return rows


# --------------------------------------------------------------------------- names and folders

#: A BIDS label: ASCII letters and digits.
LABEL = re.compile(r"[A-Za-z0-9]+", re.ASCII)
#: A log's file name; groups ``sub``, ``ses``, ``task``.
LOG_NAME = re.compile(r"^sub-(?P<sub>[A-Za-z0-9]+)_ses-(?P<ses>[A-Za-z0-9]+)_task-(?P<task>[A-Za-z0-9]+)_beh\.tsv$")
#: Where the logs and their sidecars are, relative to the data folder.
LOG_GLOB = "sub-*/ses-*/beh/*_beh.tsv"
SIDECAR_GLOB = "sub-*/ses-*/beh/*_beh.json"
#: Where the first layout (``schema_version`` 1) put them: directly in the session folder.
OLD_LAYOUT_GLOBS = ("sub-*/ses-*/*_beh.tsv", "sub-*/ses-*/*_beh.json")
#: The command that converts a folder of the first layout in place.
UPGRADE_COMMAND = "jndlab upgrade-data"
#: The data type folder of behavioural logs.
DATATYPE = "beh"


def session_folder_parts(participant: str, session: int) -> tuple[str, ...]:
    """A session's log folder relative to the data folder: ``("sub-<id>", "ses-<n>", "beh")``."""
    return (f"sub-{participant}", f"ses-{session}", DATATYPE)


def log_stem(participant: str, session: int, task: str) -> str:
    """``sub-<participant>_ses-<session>_task-<task>_beh`` (labels not checked here)."""
    return f"sub-{participant}_ses-{session}_task-{task}_beh"


def old_layout_files(data_dir) -> list:
    """The logs and sidecars of the first layout under ``data_dir`` (:data:`OLD_LAYOUT_GLOBS`), sorted."""
    from pathlib import Path

    root = Path(data_dir)
    return sorted(p for pattern in OLD_LAYOUT_GLOBS for p in root.glob(pattern))


def old_layout_message(data_dir, example) -> str:
    """The one line that refuses a folder holding logs of the first layout, and names the command converting it."""
    return (f"{example}: a log in jndlab's first layout (before BIDS: no beh/ folder); convert the data folder in "
            f"place with `{UPGRADE_COMMAND} {data_dir}` (nothing is lost)")


def randomisation_key(*, protocol_sha256: str, task: str, participant: str, session: int) -> str:
    """The key everything random in a session derives from (:mod:`experiments.design`): hex SHA-256 of
    ``"jndlab-session\\n{protocol_sha256}\\n{task}\\n{participant}\\n{session}"``.  The sidecar records it;
    the reader recomputes it to check the log's identity."""
    text = f"jndlab-session\n{protocol_sha256}\n{task}\n{participant}\n{int(session)}"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------- the sidecar's keys


@dataclass(frozen=True)
class Key:
    """One key of jndlab's metadata in a sidecar.

    ``types`` are JSON types: ``int``, ``number`` (int or float), ``str``, ``bool``, ``object``,
    ``array``, ``null``.  ``methods``: the logs that have it (``yesno``, ``rating``).
    """

    name: str
    types: tuple[str, ...]
    description: str
    methods: tuple[str, ...] = ("yesno", "rating")
    #: The analysis needs it (the session runner needs every key to resume).
    read: bool = False


def _k(name, types, description, methods=("yesno", "rating"), *, read=False) -> Key:
    return Key(name, tuple(types.split("|")), description, tuple(methods), read)


#: jndlab's metadata (the sidecar's ``"jndlab"`` object): every key a log of its method has.
METADATA_KEYS: tuple[Key, ...] = (
    _k("schema_version", "int", f"Version of this format ({SCHEMA_VERSION})", read=True),
    _k("task", "str", "BIDS task label (as in the file name)", read=True),
    _k("kind", "str", "Experiment of the paper: csf, masking or validation", read=True),
    _k("method", "str", "yesno (QUEST staircases) or rating", read=True),
    _k("participant", "str", "Participant label (as in the file name)", read=True),
    _k("session", "int", "Session number (as in the folder name)", read=True),
    _k("protocol_file", "str", "The protocol file the session ran"),
    _k("protocol_sha256", "str", "SHA-256 of its bytes", read=True),
    _k("software_version", "str|null", "jndlab's version"),
    _k("software", "object", "Versions of jndlab (and its git commit) and of its main dependencies"),
    _k("seed", "int", "The --seed mixed into the randomisation"),
    _k("randomisation_key", "str", "The session's randomisation key (randomisation_key())", read=True),
    _k("start_utc", "str", "When the session started (ISO 8601, UTC)"),
    _k("end_utc", "str|null", "When it was completed"),
    _k("completed", "bool", "Whether every trial is logged", read=True),
    _k("state", "str", "running (trials being run, or the process died), aborted (stopped from the pause screen) or "
                      "completed", read=True),
    _k("display", "object", "The screen, its transfer (gamma or calibration) and the display model"),
    _k("observer", "object", "Who answered: a person, or the simulated observer's parameters"),
    _k("n_trials_planned", "int", "Trials of the whole session"),
    _k("n_trials_logged", "int", "Rows in the TSV when the sidecar was last written", read=True),
    _k("keys", "object", "The keys of each answer and command"),
    _k("history", "array", "Events: start, resume, pause, continue, abort, interrupted, error, end, upgraded"),
    _k("quest", "object", "QUEST's settings shared by the staircases (t_guess per condition)", ("yesno",), read=True),
    _k("conditions", "array", "The conditions as run: id, dummy, frequency, mask contrast, t_guess, trials, bound",
       ("yesno",), read=True),
    _k("condition_order", "array", "The condition of every trial, in order", ("yesno",)),
    _k("stimulus", "object", "The stimulus builder and its options", ("yesno",)),
    _k("session_design", "object", "Order, inter-trial interval, stimulus duration, sessions per participant",
       ("yesno",)),
    _k("stimulus_list_file", "str", "The stimulus list", ("rating",)),
    _k("stimulus_list_sha256", "str", "SHA-256 of its bytes", ("rating",)),
    _k("stimuli", "array", "Every stimulus of the list, with the SHA-256 of its meshes", ("rating",), read=True),
    _k("lights", "array", "The session's lights", ("rating",)),
    _k("min_interaction_s", "number", "A rating is accepted only this long after the pair appeared", ("rating",)),
    _k("n_dummy_trials", "int", "Dummy trials shown first", ("rating",)),
    _k("trial_order", "array", "[stimulus index, light, dummy] of every trial, in order", ("rating",)),
    _k("view", "object", "The camera and how it rotates", ("rating",)),
    _k("integrity", "object", "SHA-256 of the metadata and of the TSV's first tsv_bytes bytes (check_integrity)", read=True),
)
#: Optional keys: the CSF threshold(s) that scaled a masking session's mask contrasts (one stimulus frequency: the
#: object; several, the preliminary check of section 3.3.2: the array, one object per frequency).
OPTIONAL_METADATA_KEYS: tuple[Key, ...] = (
    _k("csf_threshold_at_stimulus", "object", "masking: the CSF threshold at the stimulus frequency, and where from",
       ("yesno",)),
    _k("csf_thresholds_at_stimulus", "array", "masking at several frequencies: the CSF threshold at each (with its "
       "frequency_cpd), and where from", ("yesno",)),
)
STATES = ("running", "aborted", "completed")
_JSON_TYPES = {"int": int, "number": (int, float), "str": str, "bool": bool, "object": dict, "array": list,
               "null": type(None)}


def metadata_keys(method: str, *, read_only: bool = False) -> tuple[Key, ...]:
    """The keys of a method's metadata (``read_only``: those the analysis needs)."""
    return tuple(k for k in METADATA_KEYS if method in k.methods and (k.read or not read_only))


def check_metadata(meta, *, method: str, where, read_only: bool = False) -> dict:
    """``meta`` if it has every key of its method (``read_only``: every key the analysis reads) with a value of
    its type (bools are not numbers), else a LogError naming the key."""
    if not isinstance(meta, dict):
        raise LogError(f"{where}: the sidecar has no {METADATA_KEY!r} object (jndlab's metadata)")
    for key in metadata_keys(method, read_only=read_only) + tuple(k for k in OPTIONAL_METADATA_KEYS if k.name in meta):
        if key.name not in meta:
            raise LogError(f"{where}: {METADATA_KEY}.{key.name} is missing ({key.description})")
        value = meta[key.name]
        ok = any(isinstance(value, _JSON_TYPES[t]) and not (isinstance(value, bool) and t in ("int", "number"))
                 for t in key.types)
        if not ok:
            raise LogError(f"{where}: {METADATA_KEY}.{key.name}={value!r}: expected {' or '.join(key.types)}")
    if meta["state"] not in STATES:
        raise LogError(f"{where}: {METADATA_KEY}.state={meta['state']!r}: expected one of {', '.join(STATES)}")
    if meta["completed"] != (meta["state"] == "completed"):
        raise LogError(f"{where}: {METADATA_KEY}.completed={meta['completed']!r} with state={meta['state']!r}")
    return meta


# --------------------------------------------------------------------------- integrity


def canonical_json(value) -> bytes:
    """The canonical JSON of a value: sorted keys, no spaces, UTF-8, no NaN (a float reads back bitwise)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode()


def metadata_sha256(meta: dict) -> str:
    """SHA-256 of the metadata's canonical JSON, ``integrity`` left out."""
    return hashlib.sha256(canonical_json({k: v for k, v in meta.items() if k != "integrity"})).hexdigest()


def seal(meta: dict, tsv_prefix: bytes) -> dict:
    """Set ``meta["integrity"]``: the metadata's SHA-256 and the TSV's first ``len(tsv_prefix)`` bytes' (returns ``meta``)."""
    meta["integrity"] = {"metadata_sha256": metadata_sha256(meta), "tsv_bytes": len(tsv_prefix),
                         "tsv_sha256": hashlib.sha256(tsv_prefix).hexdigest()}
    return meta


def check_integrity(meta: dict, tsv_data: bytes | None, *, where, tsv_where) -> None:
    """Refuse, in one line, a sidecar whose metadata were edited, or a TSV that is not the one it sealed.

    ``tsv_data`` is the TSV's bytes (None if it does not exist).  The TSV must begin with the sealed
    ``tsv_bytes`` bytes; once the session has ended (``aborted`` or ``completed``) it must be exactly
    them.  A running session (its process died) may have rows after them: the trials logged after the
    sidecar was last written, which resume checks by replaying them.
    """
    seal_ = meta.get("integrity")
    if not (isinstance(seal_, dict) and isinstance(seal_.get("metadata_sha256"), str)
            and isinstance(seal_.get("tsv_sha256"), str) and type(seal_.get("tsv_bytes")) is int):
        raise LogError(f"{where}: {METADATA_KEY}.integrity is missing or incomplete (not a log this jndlab wrote)")
    if metadata_sha256(meta) != seal_["metadata_sha256"]:
        raise LogError(f"{where}: jndlab's metadata in this sidecar were changed after the session wrote them (their "
                       "SHA-256 differs from the one recorded); restore the file from a backup")
    n = seal_["tsv_bytes"]
    if tsv_data is None:
        if n:
            raise LogError(f"{tsv_where}: missing, but its sidecar sealed {n} bytes of it; restore it from a backup")
        return
    ended = meta.get("state") in ("aborted", "completed")
    if len(tsv_data) < n:
        why = f"{len(tsv_data)} bytes, shorter than the {n} its sidecar sealed: the log was cut or edited"
    elif ended and len(tsv_data) > n:
        why = f"{len(tsv_data)} bytes, longer than the {n} its sidecar sealed when the session ended: the log was edited"
    elif hashlib.sha256(tsv_data[:n]).hexdigest() != seal_["tsv_sha256"]:
        why = f"its first {n} bytes are not those its sidecar sealed (another SHA-256): the log was edited or replaced"
    else:
        return
    raise LogError(f"{tsv_where}: {why} after the session wrote it; restore it from a backup")


# --------------------------------------------------------------------------- the sidecar document

#: What each task is, for the sidecar's ``TaskDescription`` (after the protocol's own description).
TASK_DESCRIPTIONS = MappingProxyType({
    "csf": "Yes/No detection of vertex displacement (Nader et al., IEEE TVCG 2016, section 3.3.1): a flat-shaded "
           "tilted plane, the reference on the left and a copy with one displaced vertex on the right; the "
           "participant answers whether they see a difference. One QUEST staircase per spatial frequency of the "
           "displaced face pair, on the log10 Michelson contrast of the pair.",
    "masking": "Yes/No detection of vertex displacement under contrast masking (Nader et al., IEEE TVCG 2016, "
               "section 3.3.2): a flat-shaded subdivided icosahedron, the reference on the left and a copy with "
               "one displaced vertex on the right; the participant answers whether they see a difference. One "
               "QUEST staircase per mask contrast, on the log10 contrast increment of the target face pair.",
    "validation": "Rating of noise visibility on 3D meshes (Nader et al., IEEE TVCG 2016, section 5.2): the "
                  "reference mesh on the left and a noisy copy on the right, seen through one camera that the "
                  "participant may rotate; the participant rates the visibility of the noise from 0 (invisible) "
                  "to 5 (clearly visible), accepted after a minimum interaction time.",
})
#: Recommended BIDS keys of a behavioural sidecar that only the lab can give (the protocol's ``[bids]``).
LAB_SIDECAR_KEYS = ("InstitutionName", "InstitutionAddress", "InstitutionalDepartmentName", "CogAtlasID", "CogPOID")


def task_fields(*, task: str, kind: str, description: str, instructions: str, lab: dict | None = None) -> dict:
    """The sidecar's BIDS task keys: ``TaskName``, ``TaskDescription``, ``Instructions`` and the lab's keys given."""
    text = TASK_DESCRIPTIONS[kind]
    out = {"TaskName": task, "TaskDescription": f"{description.rstrip('.')}. {text}" if description else text,
           "Instructions": instructions}
    for key, value in (lab or {}).items():
        if key not in LAB_SIDECAR_KEYS:
            raise ValueError(f"lab key {key!r}: expected one of {', '.join(LAB_SIDECAR_KEYS)}")
        if value:
            out[key] = value
    return out


def sidecar_document(meta: dict, *, columns, tasks: dict) -> dict:
    """The whole ``_beh.json``: the task keys, one description per column, then jndlab's metadata."""
    return {**tasks, **columns_dict(columns), METADATA_KEY: meta}


def split_document(doc, *, where) -> tuple[dict, dict]:
    """``(jndlab's metadata, the BIDS part)`` of a parsed sidecar; a LogError if it is not one this format writes.

    A sidecar of the first layout (``schema_version`` 1 at its top level) gets the line naming
    :data:`UPGRADE_COMMAND`; any other ``schema_version`` is refused as unknown.
    """
    if not isinstance(doc, dict):
        raise LogError(f"{where}: the sidecar must be a JSON object")
    meta = doc.get(METADATA_KEY)
    if meta is None and "schema_version" in doc:
        raise LogError(f"{where}: schema_version={doc['schema_version']!r} at the top level: a sidecar of jndlab's "
                       f"first layout; convert the data folder with `{UPGRADE_COMMAND} DIR`")
    if not isinstance(meta, dict):
        raise LogError(f"{where}: the sidecar has no {METADATA_KEY!r} object (jndlab's metadata)")
    version = meta.get("schema_version")
    if type(version) is not int:
        raise LogError(f"{where}: {METADATA_KEY}.schema_version={version!r}: must be an integer ({SCHEMA_VERSION})")
    if version != SCHEMA_VERSION:
        hint = f" (convert the data folder with `{UPGRADE_COMMAND} DIR`)" if version < SCHEMA_VERSION else \
            " (written by a newer jndlab)"
        raise LogError(f"{where}: {METADATA_KEY}.schema_version={version}: unknown to this jndlab, which reads "
                       f"{SCHEMA_VERSION}{hint}")
    return meta, {k: v for k, v in doc.items() if k != METADATA_KEY}


# --------------------------------------------------------------------------- the dataset's own files

#: ``participants.tsv`` columns and their description (``participants.json``).
PARTICIPANTS_COLUMNS: tuple[Column, ...] = (
    Column("participant_id", "Participant label, sub-<label>", "str", long_name="Participant"),
    Column("observer", "Who answered this participant's sessions: a person at the lab display, or jndlab's simulated "
           "observer (a model: its parameters are in each sidecar's jndlab.observer)", "str",
           levels={"human": "a person", "simulated": "a simulated observer (not a person)",
                   "human+simulated": "sessions of both"}, long_name="Observer"),
)
BIDSIGNORE = "# Crash fragments jndlab keeps beside a log (the cut last line of a killed session): not BIDS data\n" \
             "*.truncated-*\n"


def dataset_description(*, name: str, authors=(), license: str = "", version: str | None = None) -> dict:
    """``dataset_description.json`` of a new data folder (BIDS raw dataset generated by jndlab)."""
    out = {"Name": name or "jndlab sessions", "BIDSVersion": BIDS_VERSION, "DatasetType": "raw",
           "HEDVersion": HED_VERSION}
    if license:
        out["License"] = license
    if authors:
        out["Authors"] = list(authors)
    out["GeneratedBy"] = [{"Name": "jndlab", "Version": version or "unknown",
                           "Description": "Psychophysics sessions of the JND profile of flat-shaded meshes (Nader et "
                                          "al., IEEE TVCG 2016): logged trial by trial as they happen"}]
    out["SourceDatasets"] = []  # raw data recorded here: derived from no other dataset
    return out


def readme_text(version: str | None) -> str:
    """The data folder's ``README``."""
    return f"""\
Psychophysics sessions recorded by jndlab {version or ''}: measurements for the JND profile of
flat-shaded 3D meshes of Nader, Wang, Hetroy-Wheeler and Dupont (IEEE TVCG 22(11), 2016).

This folder is a BIDS dataset of behavioural data.  Each session of a participant is one
sub-<id>/ses-<n>/beh/sub-<id>_ses-<n>_task-<task>_beh.tsv (one row per trial, written and
flushed to disk as the trial happens) with its _beh.json sidecar, which describes every column
and the task, and holds jndlab's own record of the session under the key "jndlab": the protocol
file and its SHA-256, the display, QUEST's settings, the observer, the software versions and the
session's history (start, pauses, resumes, end).  Tasks: csf (contrast sensitivity, section
3.3.1 of the paper), masking (contrast masking, 3.3.2), validation (rating noise visibility, 5.2).
participants.tsv says for each participant whether the answers came from a person or from
jndlab's simulated observer.

Fit the perceptual model with `jndlab fit DIR`; analyse ratings with `jndlab ratings DIR`.
Files named *.truncated-<k> next to a log hold the cut last line of a session that was killed
while writing it (kept, never deleted; listed in .bidsignore).
"""
