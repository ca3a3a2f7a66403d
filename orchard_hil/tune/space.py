"""The search space of ``[tune.space]``: controller keys with bounds, read against ``ControllerConfig``.

Each entry names a key of the ``[controller]`` table (the ``controller.`` prefix is optional) and
how to draw it::

    [tune.space]
    boundary_layer = { low = 0.05, high = 1.0, log = true }        # B of Eq. (22)
    differentiator_r = { low = 10.0, high = 150.0, log = true }    # R of Eq. (13)
    "channels.k[0,1]" = { low = 0.3, high = 6.0, log = true }      # k1 = k2, one value
    "channels.k[2]" = { low = 0.5, high = 10.0 }                   # k3
    "improved_dprl.k42[2]" = { low = 1.0, high = 20.0, step = 0.5 }
    anti_windup = { choices = [true, false] }
    "pure_pursuit.lookahead_time" = { low = 0.5, high = 3.0 }

A per-channel key (a list of three, (x, y, theta)) without an index sets all three to one value;
``[i]`` or ``[i,j]`` sets those elements. Kinds: a float range (``low``, ``high``, ``log``,
``step``), an integer range (``int = true``), or ``choices``. The space is checked when the file
loads (unknown key, bounds reversed, a log range through zero, an index out of range: one line).
The loader's own conditions on a candidate (0 < lam < 1, min_lookahead <= max_lookahead...) are
checked per trial: a candidate breaking one is pruned, not an error.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from orchard_hil.control.config import ControllerConfig
from protocols.configfile import ConfigError, from_dict, spec

#: keys of an entry's table: a table holding any of these is an entry, not a nested key
ENTRY_KEYS = frozenset({"low", "high", "log", "step", "int", "choices"})
_KEY = re.compile(r"^(?P<path>[A-Za-z_][A-Za-z0-9_.]*?)(?:\[(?P<index>[0-9,\s]+)\])?$")


@dataclass(frozen=True)
class EntrySpec:
    """One entry's table, as written."""

    low: float | None = spec(None, doc="lower bound")
    high: float | None = spec(None, doc="upper bound")
    log: bool = spec(False, doc="draw on a log scale (low > 0)")
    step: float | None = spec(None, check=lambda v: math.isfinite(v) and v > 0, rule="> 0", doc="grid step")
    int: bool = spec(False, doc="whole numbers")
    choices: tuple[Any, ...] | None = spec(None, doc="draw one of these values")


class Suggester(Protocol):
    """What a parameter draws from: an Optuna trial (``suggest_float``...) is one."""

    def suggest_float(
        self, name: str, low: float, high: float, *, step: float | None = None, log: bool = False
    ) -> float: ...

    def suggest_int(self, name: str, low: int, high: int, *, step: int = 1, log: bool = False) -> int: ...

    def suggest_categorical(self, name: str, choices: Any) -> Any: ...


@dataclass(frozen=True)
class Parameter:
    """One searched value: the controller key it sets, the elements of a list key, how it is drawn."""

    name: str  # as written in [tune.space], normalised: "channels.k[0,1]"
    key: str  # dotted key under [controller]: "channels.k"
    index: tuple[int, ...] | None  # elements of a list key; None: the whole value (all elements)
    kind: Literal["float", "int", "choice"]
    low: float = 0.0
    high: float = 0.0
    log: bool = False
    step: float | None = None
    choices: tuple[Any, ...] = ()
    unit: str = ""

    def suggest(self, trial: Suggester) -> Any:
        if self.kind == "choice":
            return trial.suggest_categorical(self.name, list(self.choices))
        if self.kind == "int":
            return trial.suggest_int(
                self.name, int(self.low), int(self.high), step=int(self.step or 1), log=self.log
            )
        return trial.suggest_float(self.name, self.low, self.high, step=self.step, log=self.log)

    def describe(self) -> str:
        if self.kind == "choice":
            return f"{self.name}: one of {', '.join(map(repr, self.choices))}"
        scale = "log" if self.log else "linear"
        step = f", step {self.step:g}" if self.step else ""
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.name}: {self.kind} in [{self.low:g}, {self.high:g}]{unit}, {scale}{step}"


@dataclass(frozen=True)
class SearchSpace:
    """The parameters of ``[tune.space]`` and the starting config's controller table."""

    parameters: tuple[Parameter, ...]
    base: dict[str, Any]  # the starting [controller] as plain values (to_dict of ControllerConfig)

    def suggest(self, trial: Suggester) -> dict[str, Any]:
        """A candidate: parameter name -> drawn value."""
        return {p.name: p.suggest(trial) for p in self.parameters}

    def start_params(self) -> dict[str, Any] | None:
        """The starting config's values of every parameter, or None when one lies outside its range
        (then the start cannot be a trial of the study)."""
        out: dict[str, Any] = {}
        for p in self.parameters:
            value = _get(self.base, p.key)
            if isinstance(value, list):
                picked = [value[i] for i in (p.index if p.index is not None else range(len(value)))]
                if any(v != picked[0] for v in picked):
                    return None  # tied elements that differ at the start
                value = picked[0]
            if p.kind == "choice":
                if value not in p.choices:
                    return None
            elif value is None or not p.low <= value <= p.high:
                return None
            out[p.name] = value
        return out

    def overrides(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """Dotted ``controller.*`` overrides that set the candidate ``params`` on the starting config."""
        values: dict[str, Any] = {}
        for p in self.parameters:
            value = params[p.name]
            current = values.get(p.key, _get(self.base, p.key))
            if isinstance(current, list):
                new = list(current)
                for i in p.index if p.index is not None else range(len(new)):
                    new[i] = value
                value = new
            values[p.key] = value
        return {f"controller.{k}": v for k, v in values.items()}


def _get(table: Mapping[str, Any], dotted: str) -> Any:
    node: Any = table
    for part in dotted.split("."):
        node = node[part]
    return node


def _flatten(table: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``[tune.space]`` entries as (dotted key, entry); bare dotted TOML keys nest tables."""
    out: list[tuple[str, Any]] = []
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, Mapping) and not (set(value) & ENTRY_KEYS):
            out += _flatten(value, name)
        else:
            out.append((name, value))
    return out


def _resolve(path: str, where: str) -> tuple[Any, dataclasses.Field[Any]]:
    """The annotated type and field of a dotted key of ControllerConfig."""
    cls: Any = ControllerConfig
    parts = path.split(".")
    for depth, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        if part not in fields:
            known = ", ".join(sorted(fields))
            table = ".".join(["controller", *parts[:depth]])
            raise ConfigError(f"{where}: unknown key {part!r} in [{table}] (known: {known})")
        hint = typing.get_type_hints(cls)[part]
        if depth == len(parts) - 1:
            if dataclasses.is_dataclass(hint):
                raise ConfigError(f"{where}: [controller.{path}] is a table: name one of its keys")
            return hint, fields[part]
        if not dataclasses.is_dataclass(hint):
            raise ConfigError(f"{where}: {'.'.join(parts[: depth + 1])} is not a table")
        cls = hint
    raise AssertionError("unreachable")


def _numeric_kind(tp: Any) -> str:
    """'number', 'bool', 'name' (Literal of strings or an Enum), or '' for what cannot be drawn."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, type(int | None)) and len(args) == 1:
        tp = args[0]
    if typing.get_origin(tp) is tuple:
        items = set(typing.get_args(tp)) - {Ellipsis}
        tp = items.pop() if len(items) == 1 else None
    if tp in (float, int):
        return "number"
    if tp is bool:
        return "bool"
    if typing.get_origin(tp) is Literal or (isinstance(tp, type) and issubclass(tp, enum.Enum)):
        return "name"
    return ""


def parse_space(table: Mapping[str, Any], base: ControllerConfig, where: str = "tune.space") -> SearchSpace:
    """The search space of a ``[tune.space]`` table against the starting controller ``base``."""
    from protocols.configfile import to_dict

    base_raw: dict[str, Any] = to_dict(base)
    parameters: list[Parameter] = []
    seen: dict[tuple[str, int | None], str] = {}
    for raw_key, raw_entry in _flatten(table):
        entry_where = f"{where}.{raw_key}"
        m = _KEY.match(raw_key.replace(" ", ""))
        if m is None:
            raise ConfigError(f"{entry_where}: not a controller key (e.g. 'boundary_layer', 'channels.k[2]')")
        path = m["path"].removeprefix("controller.")
        tp, fld = _resolve(path, entry_where)
        if not isinstance(raw_entry, Mapping):
            raise ConfigError(
                f"{entry_where}: expected a table such as {{ low = 0.1, high = 1.0 }}, got {raw_entry!r}"
            )
        entry = from_dict(EntrySpec, dict(raw_entry), entry_where)
        current = _get(base_raw, path)
        length = (
            len(current) if isinstance(current, list) else (3 if typing.get_origin(tp) is tuple else None)
        )
        index: tuple[int, ...] | None = None
        if m["index"] is not None:
            if length is None:
                raise ConfigError(
                    f"{entry_where}: controller.{path} is one value, not a list: drop the [index]"
                )
            index = tuple(int(i) for i in m["index"].split(",") if i.strip())
            bad = [i for i in index if i >= length]
            if bad or len(set(index)) != len(index) or not index:
                raise ConfigError(
                    f"{entry_where}: index must be distinct elements of 0..{length - 1}, got [{m['index']}]"
                )
        for i in index if index is not None else (range(length) if length else (None,)):
            if (path, i) in seen:
                raise ConfigError(f"{entry_where}: controller.{path} is also set by {seen[(path, i)]!r}")
            seen[(path, i)] = raw_key
        if current is None and index is not None:
            raise ConfigError(f"{entry_where}: controller.{path} is not set in the config; search it whole")
        value_kind = _numeric_kind(tp)
        name = path + (f"[{','.join(map(str, index))}]" if index is not None else "")
        unit = fld.metadata.get("unit", "")
        if entry.choices is not None:
            if entry.low is not None or entry.high is not None:
                raise ConfigError(f"{entry_where}: give either choices or low/high, not both")
            if not entry.choices:
                raise ConfigError(f"{entry_where}: choices: at least one value")
            for c in entry.choices:
                ok = {
                    "number": isinstance(c, (int, float)) and not isinstance(c, bool),
                    "bool": isinstance(c, bool),
                    "name": isinstance(c, str),
                }.get(value_kind, False)
                if not ok:
                    raise ConfigError(f"{entry_where}: choice {c!r} does not fit controller.{path}")
            parameters.append(Parameter(name, path, index, "choice", choices=tuple(entry.choices), unit=unit))
            continue
        if value_kind != "number":
            raise ConfigError(f"{entry_where}: controller.{path} is not a number: give choices = [...]")
        if entry.low is None or entry.high is None:
            raise ConfigError(f"{entry_where}: needs low and high (or choices)")
        low, high = entry.low, entry.high
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ConfigError(f"{entry_where}: bounds must be finite, got [{low:g}, {high:g}]")
        if low >= high:
            raise ConfigError(f"{entry_where}: bounds reversed or empty: low {low:g} >= high {high:g}")
        if entry.log and low <= 0:
            raise ConfigError(f"{entry_where}: a log range needs low > 0, got {low:g}")
        if entry.log and entry.step is not None:
            raise ConfigError(f"{entry_where}: give either log or step, not both")
        if entry.int and (low != int(low) or high != int(high)):
            raise ConfigError(f"{entry_where}: int = true needs whole-number bounds, got [{low:g}, {high:g}]")
        kind: Literal["float", "int"] = "int" if entry.int else "float"
        parameters.append(Parameter(name, path, index, kind, low, high, entry.log, entry.step, unit=unit))
    if not parameters:
        raise ConfigError(f"{where}: empty: name at least one controller key to search")
    return SearchSpace(tuple(parameters), base_raw)
