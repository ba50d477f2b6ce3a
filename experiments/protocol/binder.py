"""The TOML -> dataclass binder: a section is a frozen dataclass, a key one of its fields.

:func:`bind` builds a dataclass from a parsed TOML table: unknown and missing keys, then each value
against its field's annotation (:func:`coerce`: ``bool``, ``int``, ``float``, ``str``, ``Literal``,
``X | None``, fixed and variable tuples, nested dataclasses), then the dataclass' own
``__post_init__`` checks.  Every failure is one :class:`ProtocolError` line naming the file and the
dotted key.  Fields with ``metadata={"toml": False}`` are not read from the file.  Nothing here
knows a protocol kind.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from typing import Literal

from jnd.errors import JndlabError

__all__ = ["ProtocolError", "bind", "coerce", "type_name"]


class ProtocolError(JndlabError):
    """A protocol (or stimulus list) file with a missing, unknown, mistyped or out-of-range key."""


PLURALS = {bool: "booleans", int: "whole numbers", float: "numbers", str: "strings"}


def type_name(hint, *, plural: bool = False) -> str:
    """How an annotation reads in a message: ``a whole number``, ``one of 'a', 'b'``, ``a list of 2 numbers``."""
    origin = typing.get_origin(hint)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(hint))
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return type_name(args[0])
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            inner = args[0]
            if dataclasses.is_dataclass(inner):
                return "an array of tables"
            return f"a list of {type_name(inner, plural=True)}"
        return f"a list of {len(args)} {type_name(args[0], plural=True)}"
    if dataclasses.is_dataclass(hint):
        return "tables" if plural else "a table"
    if plural:
        return PLURALS.get(hint, str(hint))
    return {bool: "true or false", int: "a whole number", float: "a number", str: "a string"}.get(hint, str(hint))


def coerce(value, hint, *, key: str, source: str):
    """``value`` (as TOML parsed it) checked against the annotation ``hint``; ProtocolError on a wrong type."""
    origin = typing.get_origin(hint)
    bad = ProtocolError(f"{source}: {key}={value!r}: expected {type_name(hint)}")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return coerce(value, args[0], key=key, source=source)
    if origin is Literal:
        if value not in typing.get_args(hint) or not isinstance(value, type(typing.get_args(hint)[0])):
            raise bad
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise bad
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], key=f"{key}[{k}]", source=source) for k, v in enumerate(value))
        if len(value) != len(args):
            raise bad
        return tuple(coerce(v, a, key=f"{key}[{k}]", source=source) for k, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(hint):
        return bind(hint, value, where=key, source=source)
    if hint is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise bad
        return value
    raise TypeError(f"protocol schema: unsupported annotation {hint!r}")  # pragma: no cover


_FIELD_MESSAGE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(\[\d+\])?(\.[A-Za-z_][A-Za-z0-9_]*)?(=| is missing)")


def bind(cls, table, *, where: str, source: str):
    """Construct dataclass ``cls`` from a TOML table: unknown/missing keys, types, then its own checks."""
    if not isinstance(table, dict):
        raise ProtocolError(f"{source}: {where or 'the file'}={table!r}: expected a table")
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init and f.metadata.get("toml", True)]
    names = [f.name for f in fields]
    prefix = f"{where}." if where else ""
    unknown = [k for k in table if k not in names]
    if unknown:
        section = f"[{where}]" if where else "the top level"
        raise ProtocolError(f"{source}: unknown key {prefix + unknown[0]!r} (allowed in {section}: {', '.join(names)})")
    kwargs = {}
    for f in fields:
        if f.name in table:
            kwargs[f.name] = coerce(table[f.name], hints[f.name], key=prefix + f.name, source=source)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ProtocolError(f"{source}: missing key {prefix + f.name!r} ({type_name(hints[f.name])})")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        message = str(exc).strip().splitlines()[0]
        if _FIELD_MESSAGE.match(message):
            raise ProtocolError(f"{source}: {prefix}{message}") from None
        raise ProtocolError(f"{source}: [{where or 'top level'}] {message}") from None

