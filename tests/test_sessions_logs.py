"""The BIDS TSV writer and reader: exact float round trip, n/a, fsynced appends, truncated lines, dtypes; the sidecar."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from experiments.logs import (RATING_COLUMNS, YESNO_COLUMNS, Column, LogError, TsvLog, columns_dict, format_value,
                              parse_value, read_rows, read_sidecar, read_tsv, recover_truncated, write_sidecar)

COLS = (Column("trial", "t", "int"), Column("x", "x", "float"), Column("name", "n", "str"))


def test_floats_round_trip_bitwise(rng):
    values = np.concatenate([rng.normal(size=200), 10.0 ** rng.uniform(-300, 300, 100), [0.1, 1 / 3, -0.0, 5e-324]])
    for v in values:
        assert parse_value(format_value(float(v), "float"), "float", where="x") == float(v)


def test_missing_values_are_n_a():
    assert format_value(None, "float") == "n/a" and format_value(math.nan, "float") == "n/a"
    assert format_value(None, "str") == "n/a" and format_value("", "str") == "n/a"
    assert parse_value("n/a", "int", where="x") is None
    with pytest.raises(ValueError, match=r"must not contain tabs or newlines"):
        format_value("a\tb", "str")
    with pytest.raises(LogError, match=r"where: 'x' is not a whole number"):
        parse_value("x", "int", where="where")


def test_append_reads_back(tmp_path):
    path = tmp_path / "log.tsv"
    with TsvLog(path, COLS) as log:
        log.append({"trial": 1, "x": 0.1, "name": "a"})
        log.append({"trial": 2, "x": None, "name": "b"})
    assert path.read_text() == "trial\tx\tname\n1\t0.1\ta\n2\tn/a\tb\n"
    contents = read_rows(path, COLS)
    assert contents.rows == [{"trial": 1, "x": 0.1, "name": "a"}, {"trial": 2, "x": None, "name": "b"}]
    assert contents.truncated == b""
    with TsvLog(path, COLS) as log:  # reopening appends
        log.append({"trial": 3, "x": 2.0, "name": "c"})
    assert len(read_rows(path, COLS).rows) == 3
    with pytest.raises(ValueError, match=r"missing columns \['name'\]"):
        TsvLog(path, COLS).append({"trial": 4, "x": 1.0})


def test_refuses_to_append_to_a_file_with_other_columns(tmp_path):
    path = tmp_path / "log.tsv"
    path.write_text("trial\ty\n")
    with pytest.raises(LogError, match=r"its header is not this jndlab's columns"):
        TsvLog(path, COLS)


def test_truncated_last_line_is_saved_aside_then_cut(tmp_path):
    path = tmp_path / "log.tsv"
    with TsvLog(path, COLS) as log:
        log.append({"trial": 1, "x": 0.5, "name": "a"})
    with open(path, "ab") as fh:
        fh.write(b"2\t0.2")  # a crash in the middle of a write
    contents = read_rows(path, COLS)
    assert len(contents.rows) == 1 and contents.truncated == b"2\t0.2"
    saved = recover_truncated(path, contents)
    assert saved == tmp_path / "log.tsv.truncated-1" and saved.read_bytes() == b"2\t0.2"
    assert path.read_text() == "trial\tx\tname\n1\t0.5\ta\n"
    with open(path, "ab") as fh:
        fh.write(b"2\t")
    saved2 = recover_truncated(path, read_rows(path, COLS))
    assert saved2.name == "log.tsv.truncated-2" and saved.read_bytes() == b"2\t0.2"  # never overwritten


def test_a_bad_complete_line_is_an_error_not_repaired(tmp_path):
    path = tmp_path / "log.tsv"
    path.write_text("trial\tx\tname\n1\t0.5\n2\t0.1\tb\n")
    with pytest.raises(LogError, match=r"log.tsv: line 2: 2 fields where the header has 3"):
        read_rows(path, COLS)
    path.write_text("trial\tx\tname\n1\tabc\ta\n")
    with pytest.raises(LogError, match=r"line 2: column 'x': 'abc' is not a number"):
        read_rows(path, COLS)


def test_read_tsv_dtypes(tmp_path):
    path = tmp_path / "sub-a_ses-1_task-csf_beh.tsv"
    row = {c.name: {"int": 1, "float": 0.25, "str": "x"}[c.dtype] for c in YESNO_COLUMNS}
    row["mask_contrast"] = None
    with TsvLog(path, YESNO_COLUMNS) as log:
        log.append(row)
        log.append({**row, "trial": 2})
    frame = read_tsv(path)
    for c in YESNO_COLUMNS:
        assert frame[c.name].dtype == {"int": np.int64, "float": np.float64, "str": object}[c.dtype], c.name
    assert frame["mask_contrast"].isna().all()
    plain = pd.read_csv(path, sep="\t")  # pandas' defaults read n/a as missing too
    assert plain["mask_contrast"].isna().all() and plain["trial"].dtype == np.int64


def test_column_descriptions_have_dtypes_and_units():
    for columns in (YESNO_COLUMNS, RATING_COLUMNS):
        d = columns_dict(columns)
        assert list(d) == [c.name for c in columns]
        assert all(v["dtype"] in ("int", "float", "str") and v["Description"] for v in d.values())
    assert columns_dict(YESNO_COLUMNS)["rt_s"]["Units"] == "s"
    names = [c.name for c in YESNO_COLUMNS]
    for required in ("trial", "condition", "dummy", "frequency_cpd", "mask_contrast", "intensity_commanded",
                     "contrast_commanded", "contrast_achieved", "intensity_used", "response", "response_key", "rt_s",
                     "onset_utc", "response_utc", "quest_mean", "quest_sd", "frequency_achieved_cpd",
                     "mask_contrast_achieved", "displacement", "light_x", "light_y", "light_z"):
        assert required in names
    names = [c.name for c in RATING_COLUMNS]
    for required in ("trial", "dummy", "reference", "stimulus", "noise_method", "noise_level", "direction", "light",
                     "rating", "interaction_s", "onset_utc", "response_utc", "mrms"):
        assert required in names


def test_sidecar_is_rewritten_atomically(tmp_path):
    path = tmp_path / "s.json"
    write_sidecar(path, {"schema_version": 1, "state": "running"})
    write_sidecar(path, {"schema_version": 1, "state": "completed"})
    assert read_sidecar(path)["state"] == "completed"
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]  # no temporary file left
    with pytest.raises(ValueError):
        write_sidecar(path, {"schema_version": 1, "x": math.nan})  # not JSON: refused, old file intact
    assert json.loads(path.read_text())["state"] == "completed"
    path.write_text("{")
    with pytest.raises(LogError, match=r"s.json: unreadable sidecar"):
        read_sidecar(path)
