"""The ratings of a validation study as one table, checked row by row.

Each non-dummy row of a ``validation`` log names its reference mesh, the noise method (``jnd``,
``roughness``, ``uniform``), level (the paper's beta), direction (``normal`` or ``random``) and
light, the rating (0: invisible to 5: clearly visible) and, when the stimulus list gave them, the
stimulus's objective measures (``mrms``, ``jnd_score``; any other numeric column of
:data:`MEASURE_COLUMNS` too).  Logs are read only through :func:`analysis.logs.read_folder`.

Every value the statistics use is checked here, with the file and line of the first bad one: a
rating outside 0-5 (or one too large to be stored as a whole number), a noise level that is not a
finite number >= 0, a measure that is negative or infinite.

Hidden references.  A row whose ``noise_method`` is ``none`` or ``reference`` (or whose stimulus
is its reference) shows the reference against itself.  When a study has them, each rating is
turned into a difference score (DMOS, ITU-T P.910's ACR-HR idea on a visibility scale): the
participant's rating of the stimulus minus their rating of the hidden reference of the same mesh
under the same light in the same session.  The validation protocol shipped with jndlab has none:
its rating already judges the noisy mesh against the reference shown beside it, and the scores are
MOS.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from checks import CheckError, number
from jnd.errors import JndlabError

from ..logs import Folder, LogError

#: Per-stimulus objective measures the table reads when a log has them (numbers >= 0 or n/a).
MEASURE_COLUMNS = ("jnd_score", "mrms", "fmpd")
#: ``noise_method`` values of a hidden reference (the reference shown against itself).
HIDDEN_REFERENCE_METHODS = ("none", "reference")
METHOD_LABELS = {"jnd": "JND", "roughness": "Rough", "uniform": "Unif"}
_INT64_MIN = np.iinfo(np.int64).min


def _check_column(values: pd.Series, column: str, tsv, *, allow_na: bool) -> pd.Series:
    """``values`` as floats; every one a finite number >= 0 (or n/a when ``allow_na``)."""
    text = values.astype(str).str.strip()
    na = text.isin(["n/a", "nan", "NaN", ""]) if allow_na else pd.Series(False, index=values.index)
    out = np.full(len(values), np.nan)
    for k, (v, missing) in enumerate(zip(text, na)):
        if missing:
            continue
        try:
            out[k] = number(column, v, lo=0)
        except CheckError:
            expected = "a finite number >= 0" + (" or n/a" if allow_na else "")
            raise LogError(f"{tsv}: line {_line(values, k)}: column {column!r} is {v!r}, expected {expected}") \
                from None
    return pd.Series(out, index=values.index)


def _line(values: pd.Series, k: int) -> int:
    """The file line of the ``k``-th value: the trials' index is their row in the file (header = line 1)."""
    return int(values.index[k]) + 2


def _check_ratings(ratings: pd.Series, tsv) -> None:
    bad = ~ratings.between(0, 5)
    if bad.any():
        k = int(np.flatnonzero(bad.to_numpy())[0])
        value = int(ratings.iloc[k])
        if value == _INT64_MIN:  # the reader's int64 conversion of a number too large to store
            raise LogError(f"{tsv}: line {_line(ratings, k)}: column 'rating' holds a number too large to be a rating "
                           "(expected a whole number from 0 to 5)")
        raise LogError(f"{tsv}: line {_line(ratings, k)}: rating {value} is outside 0-5 "
                       "(expected a whole number from 0 to 5)")


def level_label(method: str, level: float) -> str:
    """``JND1``, ``Rough2``, ``Unif1.5``: the paper's Fig. 12 labels."""
    lv = float(level)
    return f"{METHOD_LABELS.get(method, method)}{int(lv) if lv.is_integer() else f'{lv:g}'}"


def ratings_table(folder: Folder) -> pd.DataFrame:
    """All non-dummy ratings of the folder's ``validation`` logs, checked.

    Returns
    -------
    pandas.DataFrame
        One row per rating: ``participant``, ``session``, ``trial``, ``reference``, ``model``,
        ``stimulus`` (the stimulus list's path, or ``reference:method:level:direction`` when the log
        has no ``stimulus`` column), ``noise_method``, ``noise_level`` (float), ``direction``,
        ``light``, ``rating`` (int 0..5), ``hidden_reference`` (bool), ``label`` (``JND1`` ...) and
        the measure columns of :data:`MEASURE_COLUMNS` (float, NaN where n/a or absent).

    Raises
    ------
    analysis.logs.LogError
        Naming the file, line and column of the first bad value, or when there is no rating at all.
    """
    frames = []
    for log in folder.of_task("validation"):
        t = log.trials[~log.trials["dummy"].astype(bool)].copy()
        _check_ratings(t["rating"], log.tsv)
        t["noise_level"] = _check_column(t["noise_level"], "noise_level", log.tsv, allow_na=False)
        for column in MEASURE_COLUMNS:
            t[column] = _check_column(t[column], column, log.tsv, allow_na=True) if column in t else np.nan
        t["participant"] = log.participant
        t["session"] = log.session
        if "model" not in t:
            t["model"] = t["reference"]
        if "stimulus" not in t:
            t["stimulus"] = [f"{r}:{m}:{lv:g}:{d}" for r, m, lv, d in
                             zip(t["reference"], t["noise_method"], t["noise_level"], t["direction"])]
        frames.append(t)
    if not frames or not sum(len(f) for f in frames):
        raise LogError((f"{folder.root}: " if folder.root is not None else "")
                       + "no validation logs (task-validation) with ratings found")
    keep = ["participant", "session", "trial", "reference", "model", "stimulus", "noise_method", "noise_level",
            "direction", "light", "rating", *MEASURE_COLUMNS]
    out = pd.concat([f[keep] for f in frames], ignore_index=True)
    out["rating"] = out["rating"].astype(np.int64)
    out["hidden_reference"] = out["noise_method"].str.lower().isin(HIDDEN_REFERENCE_METHODS) | \
        (out["stimulus"] == out["reference"])
    out["label"] = [level_label(m, lv) for m, lv in zip(out["noise_method"], out["noise_level"])]
    _check_stimuli(out)
    return out


def _check_stimuli(table: pd.DataFrame) -> None:
    """A stimulus is one noisy mesh: its reference, method, level and direction never vary."""
    g = table.groupby("stimulus")[["reference", "noise_method", "noise_level", "direction"]].nunique()
    bad = g[(g > 1).any(axis=1)]
    if len(bad):
        s = bad.index[0]
        column = bad.columns[(bad.loc[s] > 1).to_numpy()][0]
        values = sorted(map(str, table.loc[table["stimulus"] == s, column].unique()))
        raise LogError(f"stimulus {s!r} is logged with different {column} values ({', '.join(values)}): "
                       "the logs do not come from one stimulus list")


def zscore_by_participant(table: pd.DataFrame, column: str = "score") -> tuple[pd.DataFrame, list[str]]:
    """Each participant's ``column`` as z-scores over all their ratings (mean 0, SD 1, ddof = 1).

    The usual step before pooling raters who use the scale differently.
    A participant who gave one rating only, or the same rating to everything, cannot be z-scored:
    they are left out and named in the second return value.
    """
    g = table.groupby("participant")[column]
    mean, sd = g.transform("mean"), g.transform("std")
    constant = sorted(table.loc[~(sd > 0), "participant"].unique())
    keep = ~table["participant"].isin(constant)
    out = table[keep].copy()
    out[column] = (out[column] - mean[keep]) / sd[keep]
    return out, constant


def add_scores(table: pd.DataFrame, *, zscore: bool = False) -> tuple[pd.DataFrame, str, list[str]]:
    """The table with a ``score`` column, the number every statistic uses.

    ``score`` is the rating, z-scored per participant if ``zscore`` (before any difference), and
    the DMOS difference where the study has hidden references (module docstring): the
    hidden-reference rows are then dropped, and a stimulus rated in a session without its mesh's
    hidden reference under that light is an error.

    Returns
    -------
    table : pandas.DataFrame
    kind : {"MOS", "DMOS"}
    left_out : list of str
        Participants left out because they cannot be z-scored.
    """
    out = table.copy()
    out["score"] = out["rating"].astype(float)
    left_out: list[str] = []
    if zscore:
        out, left_out = zscore_by_participant(out)
    if not out["hidden_reference"].any():
        return out, "MOS", left_out
    key = ["participant", "session", "reference", "light"]
    ref = out[out["hidden_reference"]].groupby(key)["score"].mean().rename("reference_score")
    out = out[~out["hidden_reference"]].join(ref, on=key)
    missing = out["reference_score"].isna()
    if missing.any():
        r = out[missing].iloc[0]
        raise JndlabError(f"sub-{r['participant']} ses-{r['session']}: {r['stimulus']!r} under the {r['light']} light "
                          f"has no hidden-reference rating of {r['reference']!r} in that session (needed for DMOS)")
    out["score"] = out["score"] - out.pop("reference_score")
    return out.reset_index(drop=True), "DMOS", left_out


#: Columns of a stimulus list that describe a stimulus rather than measure it.
DESCRIPTIVE_COLUMNS = ("stimulus", "reference", "model", "noise_method", "noise_level", "direction")


def read_measures_file(path) -> pd.DataFrame:
    """Per-stimulus measures from a tab-separated file (e.g. the stimulus list with an ``fmpd`` column).

    The file has a header line with a ``stimulus`` column (the stimulus as the logs name it: the
    stimulus list's path), ``#`` comment lines are skipped, and every column other than
    :data:`DESCRIPTIVE_COLUMNS` is a measure: finite numbers or ``n/a``.

    Returns
    -------
    pandas.DataFrame
        ``stimulus`` and one float column per measure.

    Raises
    ------
    JndlabError
        Naming the file, line and column of the first bad value.
    """
    from checks import input_file

    p = input_file("--measures-file", path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise JndlabError(f"{p}: unreadable ({exc})") from None
    numbered = [(k, line) for k, line in enumerate(lines, start=1) if line.strip() and not line.startswith("#")]
    if not numbered:
        raise JndlabError(f"{p}: no header line (expected tab-separated columns with 'stimulus')")
    header = numbered[0][1].split("\t")
    if "stimulus" not in header:
        raise JndlabError(f"{p}: line {numbered[0][0]}: no 'stimulus' column (the header has {', '.join(header)})")
    if len(set(header)) != len(header):
        raise JndlabError(f"{p}: line {numbered[0][0]}: a column name appears twice")
    measures = [c for c in header if c not in DESCRIPTIVE_COLUMNS]
    rows, seen = {c: [] for c in ["stimulus", *measures]}, set()
    for k, line in numbered[1:]:
        fields = line.split("\t")
        if len(fields) != len(header):
            raise JndlabError(f"{p}: line {k}: {len(fields)} fields where the header has {len(header)}")
        values = dict(zip(header, fields))
        if values["stimulus"] in seen:
            raise JndlabError(f"{p}: line {k}: stimulus {values['stimulus']!r} listed twice")
        seen.add(values["stimulus"])
        rows["stimulus"].append(values["stimulus"])
        for c in measures:
            v = values[c].strip()
            if v in ("n/a", ""):
                rows[c].append(np.nan)
                continue
            try:
                rows[c].append(number(c, v))
            except CheckError:
                raise JndlabError(f"{p}: line {k}: column {c!r} is {v!r}, expected a finite number or n/a") from None
    return pd.DataFrame(rows)
