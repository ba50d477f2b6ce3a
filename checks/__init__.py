"""Input checks shared by every package: numbers, whole numbers, choices, input files, output paths.

Every check returns the value in its canonical type or raises :class:`CheckError` (a ``ValueError``)
whose message names the option, field or parameter, the value, and what is allowed::

    >>> number("--upper-bound", "1e308", lo=0, lo_open=True, hi=1e6)
    Traceback (most recent call last):
    ...
    checks.CheckError: --upper-bound '1e308': must be a finite number in (0, 1e+06]
    >>> integer("n_lights", True, lo=1)
    Traceback (most recent call last):
    ...
    checks.CheckError: n_lights=True: must be a whole number >= 1 (not a bool)

A name that starts with ``-`` is a command-line option and is written ``--opt 'value'``; any other
name is a parameter or field and is written ``name=value``.  Strings are parsed (a command line
gives text); booleans are never numbers.

This package imports only the standard library and numpy, so that ``quest`` (numpy only) and ``jnd``
can use it without depending on each other.  It sits below every other package.
"""

from __future__ import annotations

import math
import numbers
import os
import stat
from pathlib import Path

__all__ = ["CheckError", "number", "real", "integer", "one_of", "input_file", "output_path", "memory_budget",
           "describe"]


class CheckError(ValueError):
    """A value that is not what was expected; the message names it and says what is allowed."""


def describe(name: str, value) -> str:
    """``--opt 'value'`` for a command-line option, ``name=value`` for a parameter or field."""
    return f"{name} {value!r}" if name.startswith("-") else f"{name}={value!r}"


def _number_text(x) -> str:
    """A bound as the message shows it: integers exactly (``9223372036854775807``, not ``9.22337e+18``)."""
    return str(int(x)) if isinstance(x, numbers.Integral) else f"{x:g}"


def _range_text(lo, hi, lo_open: bool, hi_open: bool) -> str:
    lo_t, hi_t = (None if b is None else _number_text(b) for b in (lo, hi))
    if lo is not None and hi is not None:
        return f" in {'(' if lo_open else '['}{lo_t}, {hi_t}{')' if hi_open else ']'}"
    if lo is not None:
        return f" {'>' if lo_open else '>='} {lo_t}"
    if hi is not None:
        return f" {'<' if hi_open else '<='} {hi_t}"
    return ""


def _in_range(v, lo, hi, lo_open: bool, hi_open: bool) -> bool:
    if lo is not None and not (v > lo if lo_open else v >= lo):
        return False
    if hi is not None and not (v < hi if hi_open else v <= hi):
        return False
    return True


def number(name: str, value, *, lo=None, hi=None, lo_open: bool = False, hi_open: bool = False,
           finite: bool = True, allow_none: bool = False, text: bool = True) -> float | None:
    """``value`` as a float: a real number (or its text), finite unless ``finite=False``, within the bounds.

    Parameters
    ----------
    name : str
        Option (``--level``), field (``quest.grain``) or parameter (``threshold``) name.
    value : real number or str
    lo, hi : float, optional
        Bounds, closed unless ``lo_open`` / ``hi_open``.
    finite : bool
        Refuse NaN and infinities (default).  With ``finite=False`` NaN is still refused.
    allow_none : bool
        Return None for None (an absent optional value).
    text : bool
        Parse text (a command line, a TSV cell); ``False`` refuses it (a library's arguments).
    """
    if value is None and allow_none:
        return None
    what = "a finite number" if finite else "a number"
    if isinstance(value, str) and text:
        try:
            v = float(value.strip())
        except ValueError:
            raise CheckError(f"{describe(name, value)}: must be {what}{_range_text(lo, hi, lo_open, hi_open)}") from None
    elif isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise CheckError(f"{describe(name, value)}: must be {what}{_range_text(lo, hi, lo_open, hi_open)}"
                         + (" (not a bool)" if isinstance(value, bool) else ""))
    else:
        v = float(value)
    if math.isnan(v) or (finite and not math.isfinite(v)) or not _in_range(v, lo, hi, lo_open, hi_open):
        raise CheckError(f"{describe(name, value)}: must be {what}{_range_text(lo, hi, lo_open, hi_open)}")
    return v


def real(name: str, value, *, finite: bool = False, allow_none: bool = False) -> float | None:
    """``value`` as a float, for a library's arguments: a real number object (int, float, numpy scalar).

    Unlike :func:`number`, text is refused (``"0.5"`` is not an intensity) and NaN passes unless
    ``finite`` (the caller says what NaN means); booleans are refused.  The messages are
    ``name=value: must be a real number`` and ``name=value: must be finite``.
    """
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise CheckError(f"{describe(name, value)}: must be a real number")
    v = float(value)
    if finite and not math.isfinite(v):
        raise CheckError(f"{describe(name, value)}: must be finite")
    return v


def integer(name: str, value, *, lo=None, hi=None, allow_none: bool = False, strict: bool = False) -> int | None:
    """``value`` as an int: an integral number (or its decimal text), never a bool, within ``[lo, hi]``.

    A float is accepted only if it is integral (``3.0``; TOML and JSON readers give those); text must
    be a whole number written as one (``"3"``, not ``"3.5"`` or ``"1e3"``).  With ``strict`` (a
    library's arguments) only an integer object is accepted (``int``, ``numpy.int64``), not ``3.0``
    nor text, and the message says "an integer".
    """
    if value is None and allow_none:
        return None
    expected = f"{'an integer' if strict else 'a whole number'}{_range_text(lo, hi, False, False)}"
    if isinstance(value, bool):
        raise CheckError(f"{describe(name, value)}: must be {expected} (not a bool)")
    if strict and not isinstance(value, numbers.Integral):
        raise CheckError(f"{describe(name, value)}: must be {expected}")
    if isinstance(value, str):
        try:
            v = int(value.strip())
        except ValueError:
            raise CheckError(f"{describe(name, value)}: must be {expected}") from None
    elif isinstance(value, numbers.Integral):
        v = int(value)
    elif isinstance(value, numbers.Real) and math.isfinite(float(value)) and float(value) == int(float(value)):
        v = int(float(value))
    else:
        raise CheckError(f"{describe(name, value)}: must be {expected}")
    if not _in_range(v, lo, hi, False, False):
        raise CheckError(f"{describe(name, value)}: must be {expected}")
    return v


def one_of(name: str, value, allowed):
    """``value`` if it is one of ``allowed``, else a CheckError listing them."""
    allowed = tuple(allowed)
    if isinstance(value, bool) or value not in allowed:
        raise CheckError(f"{describe(name, value)}: must be one of {', '.join(map(str, allowed))}")
    return value


def input_file(name: str, path) -> Path:
    """``path`` if it names an existing, readable regular file.

    A directory, a FIFO, a socket or a device is refused before anything opens it (opening a FIFO
    for reading blocks until a writer appears), as is a dangling symbolic link.
    """
    text = os.fspath(path) if not isinstance(path, str) else path
    if not text:
        raise CheckError(f"{describe(name, text)}: must name a file (the path is empty)")
    p = Path(text)
    try:
        st = p.stat()
    except FileNotFoundError:
        if p.is_symlink():
            raise CheckError(f"{p}: is a symbolic link to {os.readlink(p)!r}, which does not exist") from None
        raise CheckError(f"{p}: no such file") from None
    except OSError as exc:
        raise CheckError(f"{p}: cannot be read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise CheckError(f"{p}: is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise CheckError(f"{p}: is not a regular file (a FIFO, socket or device cannot be read as {name})")
    if not os.access(p, os.R_OK):
        raise CheckError(f"{p}: permission denied")
    return p


def output_path(name: str, path, *, overwrite: bool = False, suffixes=None) -> Path:
    """``path`` if a file can be written there: non-empty, its folder exists, not a directory, and (without
    ``overwrite``) nothing there yet; ``suffixes`` (e.g. ``(".ply", ".npy")``) restricts the extension.

    Checked before any computation, so a long run never ends in an unwritable output.
    """
    text = os.fspath(path) if not isinstance(path, str) else path
    if not text:
        raise CheckError(f"{describe(name, text)}: must name an output file (the path is empty)")
    p = Path(text)
    if p.is_dir():
        raise CheckError(f"{p}: is a directory; {name} must name a file")
    if suffixes is not None and p.suffix.lower() not in tuple(suffixes):
        raise CheckError(f"{describe(name, text)}: must end in {' or '.join(suffixes)}")
    parent = p.parent
    if not parent.is_dir():
        raise CheckError(f"{parent}: output folder does not exist (for {name})")
    if not os.access(parent, os.W_OK):
        raise CheckError(f"{parent}: output folder is not writable (for {name})")
    if (p.exists() or p.is_symlink()) and not overwrite:
        raise CheckError(f"{p}: already exists (pass --overwrite to replace it)")
    return p


def memory_budget(what: str, n_bytes: float, *, limit_bytes: float, hint: str = "") -> float:
    """Refuse an allocation of ``n_bytes`` above ``limit_bytes`` before making it.

    ``what`` names the option or parameter responsible (``--samples 10000000000``); ``hint`` says how
    to stay under the limit.
    """
    if not n_bytes <= limit_bytes:
        raise CheckError(f"{what}: would need about {n_bytes / 2**30:.3g} GiB, above the limit of "
                         f"{limit_bytes / 2**30:.3g} GiB" + (f" ({hint})" if hint else ""))
    return n_bytes
