"""Typed TOML configuration: a table in, a validated frozen dataclass out.

The host (``orchard_hil``) and the chassis emulator (``emulator``) read the same scenario files, so
the file format is part of the contract between the two processes, like the wire protocol; this
module is the one loader both use.

Why it lives in ``protocols`` and not in a neutral package of its own: ``protocols`` is already the
one package both processes may import (and it imports neither), and it needs the loader itself:
the ``[link]`` table both sides read (``protocols.link.config.LinkConfig``) is one of these
dataclasses, and :mod:`protocols.errors` exports :class:`ConfigError` with its own errors. A fourth
top-level package holding this module alone would add a layer to the import rules
(docs/ARCHITECTURE.md) without separating anything. It knows nothing of frames or messages: were
``protocols`` ever split, this module goes with the part both processes import.

A config section is a frozen dataclass. Each field may carry metadata:

``unit``   the SI unit, shown in error messages and in the README (``"m"``, ``"rad/s"``);
``check``  a predicate the value must satisfy;
``rule``   the human-readable form of ``check`` (``"> 0"``, ``"in (0, 1)"``).

Unknown keys, missing required keys, wrong types and failed checks raise :class:`ConfigError` whose
message names the dotted key, e.g. ``controller.outer.k: must be > 0 [1/s], got -3``.

>>> from dataclasses import dataclass, field
>>> @dataclass(frozen=True)
... class Wheel:
...     radius: float = field(default=0.1, metadata=dict(unit="m", check=lambda r: r > 0, rule="> 0"))
>>> from_dict(Wheel, {"radius": 0.2})
Wheel(radius=0.2)
>>> from_dict(Wheel, {"radius": -1}, where="wheel")
Traceback (most recent call last):
...
protocols.configfile.ConfigError: wheel.radius: must be > 0 [m], got -1
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import tomllib
import types
import typing
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")

#: TOML integers are 64-bit signed; tomllib reads longer ones, which then overflow float() or C code
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


class ConfigError(ValueError):
    """A config file or value is invalid. The message is one line naming the key.

    Examples: an unknown key (a typo), a string where a number is expected, a gain outside the
    conditions of docs/CONTROL_LAW.md, a file that is not TOML.
    """


def spec(
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "",
    check: Callable[[Any], bool] | None = None,
    rule: str = "",
    doc: str = "",
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with a unit, an optional check and a one-line description."""
    meta = {"unit": unit, "check": check, "rule": rule, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def positive(unit: str = "", default: Any = dataclasses.MISSING, doc: str = "") -> Any:
    """A field that must be finite and > 0."""
    return spec(default, unit=unit, check=lambda v: math.isfinite(v) and v > 0, rule="> 0", doc=doc)


def non_negative(unit: str = "", default: Any = dataclasses.MISSING, doc: str = "") -> Any:
    """A field that must be finite and >= 0."""
    return spec(default, unit=unit, check=lambda v: math.isfinite(v) and v >= 0, rule=">= 0", doc=doc)


def open_interval(
    lo: float, hi: float, unit: str = "", default: Any = dataclasses.MISSING, doc: str = ""
) -> Any:
    """A field that must lie strictly inside (lo, hi)."""
    return spec(default, unit=unit, check=lambda v: lo < v < hi, rule=f"in ({lo:g}, {hi:g})", doc=doc)


def closed_interval(
    lo: float, hi: float, unit: str = "", default: Any = dataclasses.MISSING, doc: str = ""
) -> Any:
    """A field that must lie inside [lo, hi]."""
    return spec(default, unit=unit, check=lambda v: lo <= v <= hi, rule=f"in [{lo:g}, {hi:g}]", doc=doc)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file raises ConfigError with one line."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a config file") from None
    except PermissionError:
        raise ConfigError(f"{p}: permission denied") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML ({err})") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{p}: not a text file ({err.reason})") from err
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise ConfigError(f"{p}: not valid TOML (arrays or tables nested too deeply)") from None
    except ValueError as err:  # tomllib lets int()'s digit limit through, e.g. a 5000-digit integer
        raise ConfigError(f"{p}: not valid TOML ({err})") from err


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _describe(value: Any, limit: int = 60) -> str:
    """A value as quoted in an error message, cut to ``limit`` characters (a 5000-character string or
    a 400-digit number in the wrong place must still give a readable line)."""
    text = repr(value) if isinstance(value, str) else str(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _convert(tp: Any, value: Any, where: str, unit: str) -> Any:
    """Convert a TOML value to the annotated type, or raise ConfigError naming ``where``."""
    origin = typing.get_origin(tp)
    unit_s = f" [{unit}]" if unit else ""
    if tp is Any:
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {_describe(value)}")
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, where, unit)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(
            errors[0] if len(errors) == 1 else f"{where}: {_describe(value)} fits none of the allowed types"
        )
    if origin is Literal:
        allowed = typing.get_args(tp)
        if not any(type(value) is type(a) and value == a for a in allowed):  # true is no 1, 4.0 no 4
            raise ConfigError(
                f"{where}: must be one of {', '.join(map(repr, allowed))}, got {_describe(value)}"
            )
        return value
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        names = {m.value: m for m in tp} | {m.name.lower(): m for m in tp}
        key = value.lower() if isinstance(value, str) else value
        if not isinstance(key, Hashable) or key not in names:  # a TOML array or table is no name
            raise ConfigError(
                f"{where}: must be one of {', '.join(repr(m.value) for m in tp)}, got {_describe(value)}"
            )
        return names[key]
    if origin in (tuple, list):
        args = typing.get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list, got {_describe(value)}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected a list of {len(args)} values, got {len(value)}")
            items = [_convert(a, v, f"{where}[{i}]", unit) for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, f"{where}[{i}]", unit) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {_describe(value)}")
        _, val_tp = typing.get_args(tp) or (str, Any)
        return {k: _convert(val_tp, v, _join(where, k), unit) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_describe(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number{unit_s}, got {_describe(value)}")
        if isinstance(value, int) and not INT64_MIN <= value <= INT64_MAX:
            raise ConfigError(
                f"{where}: must be finite{unit_s}, got an integer of {len(str(abs(value)))} digits"
            )
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be finite{unit_s}, got {_describe(value)}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected a whole number{unit_s}, got {_describe(value)}")
        if not INT64_MIN <= value <= INT64_MAX:
            raise ConfigError(
                f"{where}: must fit in 64 bits (TOML's integers){unit_s}, "
                f"got an integer of {len(str(abs(value)))} digits"
            )
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {_describe(value)}")
        return value
    if tp is Path:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a path string, got {_describe(value)}")
        return Path(value)
    raise TypeError(f"{where}: unsupported config type {tp!r}")


@functools.cache
def type_hints(cls: type) -> dict[str, Any]:
    """``typing.get_type_hints(cls)``, once per class: resolving the string annotations was half of
    every load (each table of each file asked again); a class's annotations do not change."""
    return typing.get_type_hints(cls)


def from_dict(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a TOML table, validating every key.

    Rejects unknown keys (a typo must not be silently ignored on a robot), converts ints to floats
    where a float is declared, and runs each field's ``check``. Cross-field conditions belong in the
    dataclass's ``__post_init__``, raising ConfigError.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'}: expected a table, got {_describe(data)}")
    hints = type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(f"{_join(where, unknown[0])}: unknown key (known keys: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = _join(where, name)
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key}: required key is missing")
            continue
        unit = f.metadata.get("unit", "")
        value = _convert(hints[name], data[name], key, unit)
        _check_rule(f, value, key, data[name])
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError as err:
        msg = str(err)
        raise ConfigError(msg if not where or msg.startswith(where) else f"{where}.{msg}") from None


def _check_rule(f: dataclasses.Field[Any], value: Any, key: str, shown: Any) -> None:
    """ConfigError ``key: must be <rule> [unit], got <shown>`` unless ``value`` (each item of a
    tuple or list) passes the field's ``check``. None is "not set", where the type allows it."""
    check = f.metadata.get("check")
    if check is None or value is None:
        return
    for v in value if isinstance(value, (tuple, list)) else (value,):
        if not check(v):
            unit = f.metadata.get("unit", "")
            unit_s = f" [{unit}]" if unit else ""
            raise ConfigError(
                f"{key}: must be {f.metadata.get('rule') or 'valid'}{unit_s}, got {_describe(shown)}"
            )


def check_fields(obj: Any) -> None:
    """Run each field's ``check`` on a built dataclass, as :func:`from_dict` does on a file's values.

    For ``__post_init__``: a config made in code (``dataclasses.replace``, a tuner's trial) is held to
    the same rules as one read from a file. ConfigError names the first field that breaks its rule.
    """
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        _check_rule(f, value, f.name, value)


def to_dict(obj: Any) -> Any:
    """The inverse of :func:`from_dict`: a dataclass as plain TOML/JSON-able values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    return obj


def section(data: dict[str, Any], name: str) -> dict[str, Any]:
    """The sub-table ``name`` of a loaded file (empty when absent), checked to be a table."""
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{name}: expected a table, got {_describe(value)}")
    return value


def describe(cls: type, prefix: str = "") -> list[dict[str, str]]:
    """Every key of the config dataclass ``cls`` (recursively), as rows for documentation:
    ``key`` (dotted), ``default``, ``unit``, ``rule`` and ``doc``. The README's key tables and
    ``orchard-hil config`` are generated from this, so they cannot drift from the code."""
    rows: list[dict[str, str]] = []
    hints = type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        key = _join(prefix, f.name)
        tp = hints[f.name]
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = f.default
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            rows.extend(describe(tp, key))
            continue
        if default is dataclasses.MISSING:
            shown = "(required)"
        else:
            value = to_dict(default)
            shown = (
                "none" if value is None else (repr(value) if isinstance(value, str) else _toml_value(value))
            )
        choices = ""
        origin = typing.get_origin(tp)
        if origin is Literal:
            choices = " | ".join(map(str, typing.get_args(tp)))
        elif isinstance(tp, type) and issubclass(tp, enum.Enum):
            choices = " | ".join(str(m.value) for m in tp)
        rows.append(
            {
                "key": key,
                "default": shown,
                "unit": f.metadata.get("unit", ""),
                "rule": f.metadata.get("rule", "") or choices,
                "doc": f.metadata.get("doc", ""),
            }
        )
    return rows


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def markdown_table(rows: list[dict[str, str]]) -> str:
    """``describe`` rows as a Markdown table."""
    lines = ["| key | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
    for r in rows:
        cells = [
            f"`{r['key']}`",
            r["default"].replace("|", "\\|"),
            r["unit"],
            r["rule"].replace("|", "\\|"),
            r["doc"].replace("|", "\\|"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
