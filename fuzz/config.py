"""The ``config`` target: the host's and the emulator's config loaders on mutated scenario files."""

from __future__ import annotations

import collections
import copy
import dataclasses
import datetime
import enum
import functools
import json
import math
import re
import time
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal

import numpy as np

from emulator.config import EmulatorConfig, load_emulator_config
from emulator.errors import EmulatorError
from fuzz.core import REPO, check, mutate_bytes, one_line
from orchard_hil.config import HostConfig, host_config_from_dict, load_host_config
from orchard_hil.errors import USER_ERRORS
from protocols.configfile import ConfigError, from_dict, to_dict

TOML_VALUES: list[Any] = [
    0,
    -1,
    1,
    2,
    0.5,
    1e-300,
    1e300,
    2**63 - 1,
    -(2**63),
    2**64,
    10**400,
    float("nan"),
    float("inf"),
    float("-inf"),
    -0.0,
    True,
    False,
    "",
    "x",
    "tvitsm",
    "1.0",
    "\u00e9",
    [],
    [1],
    [1.0, 2.0],
    [0.1, 0.2, 0.3],
    [1, 2, 3, 4],
    ["a"],
    [[1]],
    {},
    {"a": 1},
    {"k": [1, 2, 3]},
    [True, False, True],
    "0001-01-01T00:00:00+05:00",
    "9999-12-31T23:59:59",
    "2025-02-30T00:00:00",
    "GP",
    "gn",
    "G1",
]
TOML_LITERALS = [
    b"1979-05-27T07:32:00Z",
    b"1979-05-27",
    b"07:32:00",
    b"0x7fffffffffffffff",
    b"0o777",
    b"1e400",
    b"-1e400",
    b'"""multi\nline"""',
    b"'lit'",
    b"[[1], [2]]",
    b"{}",
    b"nan",
    b"+inf",
    b"9" * 400,
    b"[" * 2000 + b"]" * 2000,
    b"{a={b={c=1}}}",
    b"'0001-01-01T00:00:00+05:00'",
    b"'9999-12-31T23:59:59'",
    b"'2025-13-01'",
    b"9" * 5000,
]


def toml_value(v: Any) -> str:
    """``v`` as a TOML value (inline tables and arrays; keys always quoted)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v))


def toml_document(data: dict[str, Any]) -> str:
    """A whole document: top-level scalars first, then one ``[table]`` per top-level table."""
    head = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    tables = [
        f"[{json.dumps(k)}]\n"
        + "\n".join(f"{json.dumps(str(kk))} = {toml_value(vv)}" for kk, vv in v.items())
        for k, v in data.items()
        if isinstance(v, dict)
    ]
    return "\n".join(head + tables) + "\n"


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def typed(value: Any, tp: Any) -> bool:
    """Whether ``value`` is of the annotated type exactly (bool is no int, int no float, 1 no True)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return True
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        hints = _hints(tp)
        return type(value) is tp and all(
            typed(getattr(value, f.name), hints[f.name]) for f in dataclasses.fields(tp)
        )
    if origin in (typing.Union, types.UnionType):
        return any(value is None if a is type(None) else typed(value, a) for a in args)
    if origin is Literal:
        return any(type(value) is type(a) and value == a for a in args)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return isinstance(value, tp)
    if origin is tuple:
        item_types = args if not args or args[-1] is not Ellipsis else (args[0],) * len(value)
        return type(value) is tuple and len(value) == len(item_types) and all(map(typed, value, item_types))
    if origin is list:
        return type(value) is list and all(typed(v, args[0] if args else Any) for v in value)
    if origin is dict:
        return type(value) is dict and all(typed(v, args[1] if args else Any) for v in value.values())
    return isinstance(value, Path) if tp is Path else type(value) is tp


def key_paths(d: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for k, v in d.items():
        out.append(prefix + (k,))
        if isinstance(v, dict):
            out += key_paths(v, prefix + (k,))
    return out


class ConfigTarget:
    """The host's and the emulator's config loaders on one mutated scenario file."""

    name, suffix = "config", ".toml"

    def __init__(self, workdir: Path, config_dir: Path = REPO / "configs") -> None:
        self.texts = [p.read_bytes() for p in sorted(config_dir.glob("*.toml"))]
        self.tables = [tomllib.loads(t.decode()) for t in self.texts]
        self.path = workdir / "input.toml"

    def generate(self, rng: np.random.Generator) -> bytes:
        i = int(rng.integers(len(self.texts)))
        if rng.random() < 0.5:  # value level: one key changed, written back
            data = json.loads(json.dumps(self.tables[i]))
            for _ in range(int(rng.integers(1, 4))):
                paths = key_paths(data)
                if not paths:
                    break
                *parents, leaf = paths[int(rng.integers(len(paths)))]
                node = data
                for p in parents:
                    node = node[p]
                op = rng.random()
                if op < 0.15:
                    del node[leaf]
                elif op < 0.25:
                    node[leaf + "x" if rng.integers(2) else "extra"] = 1.0
                else:  # a copy: a later step may change inside it, and the palette must stay as it is
                    node[leaf] = copy.deepcopy(TOML_VALUES[int(rng.integers(len(TOML_VALUES)))])
            return toml_document(data).encode()
        text = self.texts[i]
        lines = text.split(b"\n")
        assignments = [j for j, line in enumerate(lines) if re.match(rb"\s*[\w.\"-]+\s*=", line)]
        op = rng.random()
        if op < 0.5 and assignments:  # text level: one value replaced
            j = assignments[int(rng.integers(len(assignments)))]
            key = lines[j].split(b"=", 1)[0]
            value = (
                TOML_LITERALS[int(rng.integers(len(TOML_LITERALS)))]
                if rng.random() < 0.5
                else toml_value(TOML_VALUES[int(rng.integers(len(TOML_VALUES)))]).encode()
            )
            lines[j] = key + b"= " + value
        elif op < 0.7 and lines:  # a line dropped or repeated
            j = int(rng.integers(len(lines)))
            lines[j : j + 1] = [] if rng.integers(2) else [lines[j], lines[j]]
        else:
            return mutate_bytes(rng, text, self.texts[int(rng.integers(len(self.texts)))])
        return b"\n".join(lines)

    def keep(self, data: bytes) -> int:
        """Shrinking may cut anywhere."""
        return 0

    def check(self, data: bytes) -> tuple[collections.Counter, float]:
        stats: collections.Counter = collections.Counter()
        self.path.write_bytes(data)
        t0 = time.perf_counter()
        errors: list[Exception] = []
        host: HostConfig | None
        emulator: EmulatorConfig | None
        try:
            host, resolved = load_host_config(self.path)
        except USER_ERRORS as err:
            host = None
            errors.append(err)
        try:
            emulator = load_emulator_config(self.path)
        except (ConfigError, EmulatorError) as err:
            emulator = None
            errors.append(err)
        elapsed = time.perf_counter() - t0
        for e in errors:
            one_line(e)
        stats["accepted" if host or emulator else "rejected"] += 1
        for name, cfg, cls in (("host", host, HostConfig), ("emulator", emulator, EmulatorConfig)):
            check(cfg is None or typed(cfg, cls), f"a {name} config value of the wrong type: {cfg}")
        if host is not None:  # what the session log stores reloads the same
            logged = json.loads(json.dumps(resolved, sort_keys=True, default=str))
            check(host_config_from_dict(logged) == host, "the logged config reloads differently")
        if emulator is not None:
            check(
                emulator.gnss.utc_epoch + datetime.timedelta(days=1) > emulator.gnss.utc_epoch, "no UTC epoch"
            )
            check(math.isfinite(emulator.encoders.counts_per_metre), "counts_per_metre is not finite")
            logged = json.loads(json.dumps(to_dict(emulator)))
            check(
                from_dict(EmulatorConfig, logged, "emulator") == emulator,
                "the emulator config reloads differently",
            )
        return stats, elapsed
