"""The shared input checks (``checks``): each accepts what it documents and names what it refuses."""

from __future__ import annotations

import doctest
import math
import os

import numpy as np
import pytest

import checks
from checks import CheckError, input_file, integer, memory_budget, number, one_of, output_path, real


def test_docstring_examples():
    result = doctest.testmod(checks)
    assert result.failed == 0 and result.attempted >= 2  # the two examples of checks' docstrings ran


@pytest.mark.parametrize("value, expected", [(1, 1.0), (2.5, 2.5), ("3.25", 3.25), (np.float32(0.5), 0.5),
                                             (" 7 ", 7.0)])
def test_number_accepts(value, expected):
    assert number("x", value) == expected


@pytest.mark.parametrize("value", [True, None, "abc", "", float("nan"), float("inf"), "-inf", [1.0], "nan"])
def test_number_refuses(value):
    with pytest.raises(CheckError, match=r"^x=.*: must be a finite number"):
        number("x", value)


def test_number_bounds_and_option_names():
    assert number("--level", "0.5", lo=0, lo_open=True, hi=1) == 0.5
    with pytest.raises(CheckError, match=r"^--level '0': must be a finite number in \(0, 1\]$"):
        number("--level", "0", lo=0, lo_open=True, hi=1)
    with pytest.raises(CheckError, match=r"^threshold=1.0: must be a finite number < 1$"):
        number("threshold", 1.0, hi=1, hi_open=True)
    assert number("x", None, allow_none=True) is None
    assert number("x", "inf", finite=False) == math.inf
    with pytest.raises(CheckError, match="must be a number"):
        number("x", "nan", finite=False)


@pytest.mark.parametrize("value, expected", [(3, 3), ("12", 12), (np.int64(4), 4), (5.0, 5), (" 6", 6)])
def test_integer_accepts(value, expected):
    out = integer("n", value)
    assert out == expected and type(out) is int


@pytest.mark.parametrize("value", [True, False, 2.5, "2.5", "1e3", float("inf"), float("nan"), None, "x"])
def test_integer_refuses(value):
    with pytest.raises(CheckError, match=r"^n=.*: must be a whole number"):
        integer("n", value)


def test_integer_range():
    with pytest.raises(CheckError, match=r"^--seed '-1': must be a whole number in \[0, 9223372036854775807\]$"):
        integer("--seed", "-1", lo=0, hi=2**63 - 1)
    assert integer("--seed", "0", lo=0, hi=2**63 - 1) == 0


def test_one_of():
    assert one_of("--method", "jnd", ("jnd", "uniform")) == "jnd"
    with pytest.raises(CheckError, match=r"^--method 'x': must be one of jnd, uniform$"):
        one_of("--method", "x", ("jnd", "uniform"))


def test_input_file(tmp_path):
    good = tmp_path / "m.off"
    good.write_text("OFF\n")
    assert input_file("mesh", good) == good
    with pytest.raises(CheckError, match="no such file"):
        input_file("mesh", tmp_path / "missing.off")
    with pytest.raises(CheckError, match="is a directory"):
        input_file("mesh", tmp_path)
    fifo = tmp_path / "pipe.obj"
    os.mkfifo(fifo)
    with pytest.raises(CheckError, match="not a regular file"):
        input_file("mesh", fifo)  # must not block: it is never opened
    link = tmp_path / "dangling.ply"
    link.symlink_to(tmp_path / "nowhere.ply")
    with pytest.raises(CheckError, match="symbolic link .* does not exist"):
        input_file("mesh", link)
    with pytest.raises(CheckError, match="path is empty"):
        input_file("mesh", "")


def test_output_path(tmp_path):
    assert output_path("-o", tmp_path / "a.ply") == tmp_path / "a.ply"
    with pytest.raises(CheckError, match=r"^-o '': must name an output file"):
        output_path("-o", "")
    with pytest.raises(CheckError, match="output folder does not exist"):
        output_path("-o", tmp_path / "missing" / "a.ply")
    with pytest.raises(CheckError, match="is a directory"):
        output_path("-o", tmp_path)
    (tmp_path / "b.ply").write_text("x")
    with pytest.raises(CheckError, match="already exists"):
        output_path("-o", tmp_path / "b.ply")
    assert output_path("-o", tmp_path / "b.ply", overwrite=True) == tmp_path / "b.ply"
    with pytest.raises(CheckError, match=r"must end in \.ply or \.npy"):
        output_path("-o", tmp_path / "c.txt", suffixes=(".ply", ".npy"))


def test_memory_budget():
    assert memory_budget("--samples 10", 10.0, limit_bytes=100) == 10.0
    with pytest.raises(CheckError, match=r"^--samples 1e12: would need about .* GiB, above the limit of 4 GiB \(lower it\)$"):
        memory_budget("--samples 1e12", 1e12 * 24, limit_bytes=4 * 2**30, hint="lower it")


@pytest.mark.parametrize("value, expected", [(3, 3.0), (0.25, 0.25), (np.float32(0.5), 0.5), (np.int64(-2), -2.0)])
def test_real_accepts_number_objects(value, expected):
    out = real("x", value)
    assert out == expected and type(out) is float


@pytest.mark.parametrize("value", ["0.5", True, None, [1.0], 1j])
def test_real_refuses_text_bools_and_non_reals(value):
    with pytest.raises(CheckError, match=r"^x=.*: must be a real number$"):
        real("x", value)


def test_real_nan_passes_unless_finite():
    assert math.isnan(real("x", float("nan")))
    assert real("x", float("inf")) == float("inf")
    with pytest.raises(CheckError, match=r"^x=nan: must be finite$"):
        real("x", float("nan"), finite=True)
    with pytest.raises(CheckError, match=r"^x=-inf: must be finite$"):
        real("x", float("-inf"), finite=True)
    assert real("x", None, allow_none=True) is None


@pytest.mark.parametrize("value", [2.0, "2", True])
def test_integer_strict_refuses_floats_and_text(value):
    with pytest.raises(CheckError, match=r"^n=.*: must be an integer >= 1"):
        integer("n", value, lo=1, strict=True)
    assert integer("n", np.int64(2), lo=1, strict=True) == 2


def test_number_without_text_refuses_text():
    assert number("x", "2.5") == 2.5
    with pytest.raises(CheckError, match=r"^x='2.5': must be a finite number > 0$"):
        number("x", "2.5", lo=0, lo_open=True, text=False)
    assert number("x", np.float64(2.5), text=False) == 2.5
