"""Mutation fuzzing of every decoder and parser of the host's inputs, with oracles for each.

    python3 fuzz/fuzz_inputs.py [--inputs 1000000] [--seed 1] [--only nmea,config,...]
    python3 fuzz/fuzz_inputs.py --only nmea --seed 1 --replay 4711    # one input again, traceback shown
    python3 fuzz/fuzz_inputs.py --only mcap --file fuzz-failures/mcap-....mcap

Decoders (``--only`` names):

``serial``, ``can``  the serial FrameDecoder and the CAN codec: ``fuzz/fuzz_protocol.py``'s own
            mutators and oracles, run in blocks of :data:`PROTOCOL_BLOCK` inputs;
``nmea``    :class:`GnssInput` on windows of the real receivers' logs (``--nmea-dir``), lines mutated
            field-wise with the checksum recomputed or not, fed whole and line by line; what it yields
            goes through :meth:`PoseEstimator.update_gnss`;
``config``  ``load_host_config`` and ``load_emulator_config`` on mutated shipped configs (text-level,
            and value-level written back as TOML); a config that loads must survive its own log
            round trip (JSON of ``to_dict``, loaded again, equal) and its derived values;
``trajectory``  ``from_waypoint_file`` on mutated CSV files (parameters in the first comment line);
            an accepted trajectory must give finite samples over its finite duration;
``mcap``    ``read_session`` and ``Session.iter_messages`` on mutated real session logs (written here
            with :class:`SessionLog`), including damage behind a zeroed chunk CRC.

Every input either decodes or is rejected with the package's user-facing error (ConfigError,
OrchardHilError subclasses) or is counted and dropped (byte streams). Anything else escaping is an
*uncaught exception*; a result that breaks an oracle (a non-finite estimate, an NMEA sentence or
frame accepted with a wrong checksum, an unstable round trip) is a *violation*. For the first of
each kind the input is shrunk and written to ``--out`` with its traceback; the seed and index are
printed. Input ``i`` of decoder ``d`` is drawn from ``numpy.random.default_rng([seed, d, i])``, so
``--replay i`` regenerates it exactly. Exit code 1 when anything failed.
"""

from __future__ import annotations

import argparse
import collections
import copy
import dataclasses
import datetime
import enum
import functools
import importlib.util
import json
import math
import re
import sys
import tempfile
import time
import tomllib
import traceback
import types
import typing
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pynmeagps.nmeatypes_core import NMEA_MSGIDS, NMEA_MSGIDS_PROP

from emulator.config import EmulatorConfig, load_emulator_config
from emulator.errors import EmulatorError
from orchard_hil.config import HostConfig, host_config_from_dict, load_host_config
from orchard_hil.errors import USER_ERRORS
from orchard_hil.estimation import EstimatorConfig, GnssCourse, GnssFix, GnssHeading, GnssInput, PoseEstimator
from orchard_hil.log import LogError, SessionLog, columns_of, pose_in_frame, read_session, session_metadata
from orchard_hil.trajectory import from_waypoint_file
from protocols.configfile import ConfigError, from_dict, to_dict

REPO = Path(__file__).resolve().parents[1]
NMEA_DIR = REPO.parent / "shared" / "data" / "nmea"
PROTOCOL_BLOCK = 50_000  # protocol inputs per fuzz_protocol call (a failure is captured within one)
ANGLE_SLACK = 1e-12  # [rad] wrap tolerance of an angle in (-pi, pi]


class Violation(AssertionError):
    """A decoder returned a result that breaks its oracle."""


def _check(condition: bool, message: str) -> None:
    if not condition:
        raise Violation(message)


def _one_line(err: Exception) -> None:
    """A user-facing error is one line of at most 1000 characters (the CLI prints it whole)."""
    text = str(err)
    _check(bool(text) and "\n" not in text and len(text) <= 1000, f"not a one-line error: {text[:200]!r}...")


def _angle_ok(a: float) -> bool:
    return math.isfinite(a) and -math.pi - ANGLE_SLACK <= a <= math.pi + ANGLE_SLACK


# ---- generic byte mutations ------------------------------------------------------------------------


def mutate_bytes(rng: np.random.Generator, data: bytes, other: bytes = b"") -> bytes:
    """One of: bit flips, byte replacement, truncation, insertion, deletion, duplication, splice."""
    b = bytearray(data)
    kind = int(rng.integers(7))
    if kind == 0 and b:
        for i in rng.integers(len(b) * 8, size=int(rng.integers(1, 9))):
            b[int(i) // 8] ^= 1 << (int(i) % 8)
    elif kind == 1 and b:
        for i in rng.integers(len(b), size=int(rng.integers(1, 5))):
            b[int(i)] = int(rng.integers(256))
    elif kind == 2 and b:
        del b[int(rng.integers(len(b))) :]
    elif kind == 3:
        i = int(rng.integers(len(b) + 1))
        b[i:i] = rng.bytes(int(rng.integers(1, 17)))
    elif kind == 4 and b:
        i = int(rng.integers(len(b)))
        del b[i : i + int(rng.integers(1, 64))]
    elif kind == 5 and b:
        i = int(rng.integers(len(b)))
        j = min(len(b), i + int(rng.integers(1, 64)))
        b[j:j] = b[i:j]
    else:
        b = b[: int(rng.integers(len(b) + 1))] + bytearray(other[int(rng.integers(len(other) + 1)) :])
    return bytes(b)


def shrink(data: bytes, fails: Callable[[bytes], bool], keep: int = 0, budget: int = 2000) -> bytes:
    """A smaller input that still ``fails`` (delta debugging by deleting ever smaller pieces), its first
    ``keep`` bytes untouched."""
    head, data = data[:keep], data[keep:]
    fails_tail = fails
    fails = lambda tail: fails_tail(head + tail)  # noqa: E731
    size = max(1, len(data) // 2)
    while size >= 1 and budget > 0:
        i, smaller = 0, False
        while i < len(data) and budget > 0:
            candidate = data[:i] + data[i + size :]
            budget -= 1
            if candidate != data and fails(candidate):
                data, smaller = candidate, True
            else:
                i += size
        if not smaller:
            size //= 2
    return head + data


# ---- NMEA ------------------------------------------------------------------------------------------

NMEA_VALUES = [
    b"",
    b"0",
    b"-0",
    b"1",
    b"2",
    b"4",
    b"5",
    b"8",
    b"9",
    b"12",
    b"-1",
    b"1e308",
    b"-1e308",
    b"1e200",
    b"1e160",
    b"1e400",
    b"nan",
    b"inf",
    b"-inf",
    b"1e-320",
    b"9" * 40,
    b"1_0",
    b" 1",
    b"A",
    b"V",
    b"N",
    b"S",
    b"E",
    b"W",
    b"M",
    b"T",
    b"235960.00",
    b"240000",
    b"999999.99",
    b"4552.65403",
    b"9000.0000",
    b"18000.0000",
    b"17030.00668",
    b"360.1",
    b"-5",
    b"0x10",
    b"\xc3\xa9",
    b"\xff",
    b"*",
    b"$",
    b",",
]
#: the keys ``GnssInput.ignored`` may have: the sentence ids pynmeagps knows, "proprietary", "unknown"
KNOWN_SENTENCES = set(NMEA_MSGIDS) | set(NMEA_MSGIDS_PROP) | {"proprietary", "unknown"}
NMEA_TYPES = [
    b"GPGGA",
    b"GNGGA",
    b"GPRMC",
    b"GNRMC",
    b"GPGST",
    b"GNGST",
    b"GPHDT",
    b"GNHDT",
    b"GPVTG",
    b"GPGSV",
    b"PUBX",
    b"GPZDA",
    b"GGA",
    b"G",
    b"",
]


def nmea_checksum_ok(line: bytes) -> bool:
    """Independent NMEA 0183 check of one line (CR stripped): ``$`` data ``*`` two hex digits, with
    the XOR of the data bytes; the sentence starts at the line's last ``$``."""
    line = line[line.rfind(b"$") :]
    if not line.startswith(b"$") or line.count(b"*") != 1:
        return False
    body, _, given = line[1:].partition(b"*")
    if len(given) != 2 or not all(c in b"0123456789abcdefABCDEF" for c in given):
        return False
    x = 0
    for c in body:
        x ^= c
    return x == int(given, 16)


def _with_checksum(body: bytes) -> bytes:
    x = 0
    for c in body:
        x ^= c
    return b"$" + body + b"*%02X" % x


def mutate_nmea_line(rng: np.random.Generator, line: bytes) -> bytes:
    star = line.rfind(b"*")
    body = line[1:star] if line.startswith(b"$") and star > 0 else line
    fields = body.split(b",")
    kind = int(rng.integers(9))
    if kind <= 2:  # a field from the palette
        fields[int(rng.integers(len(fields)))] = NMEA_VALUES[int(rng.integers(len(NMEA_VALUES)))]
    elif kind == 3:  # a field's digit or letter changed
        i = int(rng.integers(len(fields)))
        f = bytearray(fields[i] or b"0")
        f[int(rng.integers(len(f)))] = int(rng.integers(32, 127))
        fields[i] = bytes(f)
    elif kind == 4 and len(fields) > 1:  # a field dropped or repeated
        i = int(rng.integers(1, len(fields)))
        if rng.integers(2):
            del fields[i]
        else:
            fields.insert(i, fields[i])
    elif kind == 5:  # another sentence type, same payload
        fields[0] = NMEA_TYPES[int(rng.integers(len(NMEA_TYPES)))]
    elif kind == 6:  # a number written in another form
        i = int(rng.integers(len(fields)))
        fields[i] = repr(float(rng.normal()) * 10.0 ** int(rng.integers(-30, 308))).encode()
    elif kind == 7:  # a non-ASCII character, the checksum taken
        i = int(rng.integers(len(fields)))  # over characters (not bytes) as a sender might
        text = fields[i].decode("latin-1") + "\u00e9\u00b0\u00c4"[int(rng.integers(3))]
        fields[i] = text.encode("utf-8")
        body = b",".join(fields).decode("utf-8", "replace")
        x = 0
        for ch in body:
            x ^= ord(ch)
        return f"${body}*{x:02X}".encode()
    else:  # raw byte damage, checksum not fixed
        return mutate_bytes(rng, line)
    body = b",".join(fields)
    return _with_checksum(body) if rng.random() < 0.85 else b"$" + body + line[star:]


class NmeaTarget:
    """GnssInput fed whole and line by line, then the PoseEstimator fed what it yields."""

    name, suffix = "nmea", ".nmea"

    def __init__(self, workdir: Path, nmea_dir: Path = NMEA_DIR) -> None:
        self.logs = [p.read_bytes().splitlines() for p in sorted(nmea_dir.glob("*.log"))]
        if not self.logs:
            raise SystemExit(f"no NMEA logs (*.log) in {nmea_dir}")
        self.estimator_config = EstimatorConfig.from_table({"init": {"heading": "config"}})

    def generate(self, rng: np.random.Generator) -> bytes:
        log = self.logs[int(rng.integers(len(self.logs)))]
        start = int(rng.integers(len(log)))
        lines = list(log[start : start + int(rng.integers(1, 13))])
        for i in range(len(lines)):
            if rng.random() < 0.5:
                lines[i] = mutate_nmea_line(rng, lines[i])
        ends = [b"\r\n", b"\n", b"\r\n", b"\r", b"\n\r", b""]
        out = b"".join(
            line + ends[int(rng.integers(len(ends)))] if rng.random() < 0.2 else line + b"\r\n"
            for line in lines
        )
        return mutate_bytes(rng, out) if rng.random() < 0.1 else out

    def check(self, data: bytes) -> tuple[collections.Counter, float]:
        stats: collections.Counter = collections.Counter()
        t0 = time.perf_counter()
        whole = GnssInput()
        pattern = (1, 2, 3, 5, 8, 13, 21, 34, 55, 89)
        observations_chunked, off, k = [], 0, 0
        while off < len(data):  # arbitrary splits (a serial read)
            n = pattern[k % len(pattern)]
            observations_chunked += whole.feed(data[off : off + n], 0.0)
            off, k = off + n, k + 1
        by_line = GnssInput()
        fed: list[tuple[float, Any]] = []
        lines = data.split(b"\n")
        for i, line in enumerate(lines):
            chunk = line + b"\n" if i < len(lines) - 1 else line
            before = sum(by_line.sentences.values()) + sum(by_line.ignored.values())
            t = 0.1 * i
            fed += [(t, o) for o in by_line.feed(chunk, t)]
            accepted = sum(by_line.sentences.values()) + sum(by_line.ignored.values()) - before
            stats["accepted"] += accepted
            if accepted and not nmea_checksum_ok(line.rstrip(b"\r")):
                stats["accepted_wrong_crc"] += 1
        estimator = PoseEstimator(self.estimator_config)
        for t, obs in fed:
            estimator.update_gnss(t, obs)
        estimate = estimator.estimate(0.1 * len(lines))
        elapsed = time.perf_counter() - t0
        stats["rejected"] += sum(by_line.rejected.values())
        stats["observations"] += len(fed)
        stats["ready"] += estimator.ready
        _check(stats["accepted_wrong_crc"] == 0, "a sentence with a wrong checksum was accepted")
        if "overlong" not in whole.rejected and "overlong" not in by_line.rejected:
            _check(
                [repr(_drop_t(o)) for o in observations_chunked] == [repr(_drop_t(o)) for _, o in fed],
                "the observations depend on how the bytes were split",
            )
        for _, obs in fed:
            _check_observation(obs)
        _check(
            set(by_line.ignored) <= KNOWN_SENTENCES, f"a counter keyed by garbage: {sorted(by_line.ignored)}"
        )
        _check(
            bool(np.isfinite(estimator.state).all() and np.isfinite(estimator.covariance).all()),
            "the estimator state or covariance went non-finite",
        )
        _check(
            _angle_ok(estimate.theta) and math.isfinite(estimate.x) and math.isfinite(estimate.y),
            f"a non-finite or unwrapped pose: {estimate}",
        )
        return stats, elapsed


def _drop_t(obs: Any) -> Any:
    """An observation without its arrival time (the two feeds stamp different times)."""
    return {k: getattr(obs, k) for k in obs.__slots__ if k != "t"} | {"type": type(obs).__name__}


def _check_observation(obs: Any) -> None:
    if isinstance(obs, GnssFix):
        _check(
            math.isfinite(obs.lat)
            and math.isfinite(obs.lon)
            and -90 <= obs.lat <= 90
            and -180 <= obs.lon <= 180,
            f"a fix outside the globe: {obs}",
        )
        for s in (obs.sigma_east, obs.sigma_north):
            _check(s is None or (math.isfinite(s) and s >= 0), f"a bad sigma: {obs}")
    elif isinstance(obs, GnssHeading):
        _check(_angle_ok(obs.yaw), f"a bad heading: {obs}")
    elif isinstance(obs, GnssCourse):
        _check(_angle_ok(obs.yaw) and math.isfinite(obs.speed), f"a bad course: {obs}")


# ---- config ------------------------------------------------------------------------------------------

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
    if dataclasses.is_dataclass(tp):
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


def _paths(d: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for k, v in d.items():
        out.append(prefix + (k,))
        if isinstance(v, dict):
            out += _paths(v, prefix + (k,))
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
                paths = _paths(data)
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

    def check(self, data: bytes) -> tuple[collections.Counter, float]:
        stats: collections.Counter = collections.Counter()
        self.path.write_bytes(data)
        t0 = time.perf_counter()
        errors = []
        try:
            host, resolved = load_host_config(self.path)
        except USER_ERRORS as err:
            host, _ = None, errors.append(err)
        try:
            emulator = load_emulator_config(self.path)
        except (ConfigError, EmulatorError) as err:
            emulator, _ = None, errors.append(err)
        elapsed = time.perf_counter() - t0
        for err in errors:
            _one_line(err)
        stats["accepted" if host or emulator else "rejected"] += 1
        for name, cfg, cls in (("host", host, HostConfig), ("emulator", emulator, EmulatorConfig)):
            _check(cfg is None or typed(cfg, cls), f"a {name} config value of the wrong type: {cfg}")
        if host is not None:  # what the session log stores reloads the same
            logged = json.loads(json.dumps(resolved, sort_keys=True, default=str))
            _check(host_config_from_dict(logged) == host, "the logged config reloads differently")
        if emulator is not None:
            _check(
                emulator.gnss.utc_epoch + datetime.timedelta(days=1) > emulator.gnss.utc_epoch, "no UTC epoch"
            )
            _check(math.isfinite(emulator.encoders.counts_per_metre), "counts_per_metre is not finite")
            logged = json.loads(json.dumps(to_dict(emulator)))
            _check(
                from_dict(EmulatorConfig, logged, "emulator") == emulator,
                "the emulator config reloads differently",
            )
        return stats, elapsed


# ---- trajectory ----------------------------------------------------------------------------------------

CSV_VALUES = [
    b"",
    b"0",
    b"-0",
    b"1e308",
    b"-1e308",
    b"1e200",
    b"1e-320",
    b"nan",
    b"inf",
    b"-inf",
    b"abc",
    b"1,2",
    b'"3"',
    b'"',
    b"90",
    b"-90.0000001",
    b"180",
    b"180.5",
    b"1e6",
    b"1e7",
    b"0x1",
    b"1_000",
    b"\x00",
    b"\xff\xfe",
    b"9" * 400,
    b'"' + b"1" * 140000 + b'"',
]
CSV_HEADERS = [
    b"x,y",
    b"lat,lon",
    b"lat,lon,alt",
    b"y,x",
    b"X , Y",
    b"x",
    b"lat",
    b"x,y,lat,lon",
    b"",
    b"\xef\xbb\xbfx,y",
    b"#x,y",
    b"x;y",
]


class TrajectoryTarget:
    """``from_waypoint_file`` on a mutated CSV; its parameters ride in the first (comment) line."""

    name, suffix = "trajectory", ".csv"

    def __init__(self, workdir: Path, example: Path = REPO / "configs" / "orchard_rows.csv") -> None:
        self.seeds = [example.read_bytes()] if example.exists() else []
        self.path = workdir / "input.csv"

    def _seed(self, rng: np.random.Generator) -> bytes:
        if self.seeds and rng.random() < 0.2:
            return self.seeds[0]
        n = int(rng.integers(2, 10))
        if rng.random() < 0.5:
            pts = np.cumsum(rng.normal(0.0, 5.0, size=(n, 2)), axis=0)
            return b"x,y\n" + b"".join(b"%r,%r\n" % (float(x), float(y)) for x, y in pts)
        lat, lon = rng.uniform(-89, 89), rng.uniform(-179, 179)
        pts = np.cumsum(rng.normal(0.0, 5e-5, size=(n, 2)), axis=0) + (lat, lon)
        if rng.integers(2):
            return b"lat,lon,alt\n" + b"".join(
                b"%r,%r,%r\n" % (float(a), float(b), float(rng.normal(100, 10))) for a, b in pts
            )
        return b"lat,lon\n" + b"".join(b"%r,%r\n" % (float(a), float(b)) for a, b in pts)

    def generate(self, rng: np.random.Generator) -> bytes:
        params = {
            "speed": float(rng.choice([0.5, 1e-6, 3.0, 1e6])),
            "corner_radius": float(rng.choice([1.0, 1e-9, 50.0, 1e9])),
            "acceleration": float(rng.choice([0.0, 0.5, 1e-9, 1e9])),
            "datum": None
            if rng.random() < 0.7
            else [float(rng.uniform(-90, 90)), float(rng.uniform(-180, 180)), float(rng.normal(0, 1e3))],
        }
        lines = self._seed(rng).split(b"\n")
        for _ in range(int(rng.integers(1, 4))):
            op = rng.random()
            lines = lines or [b""]
            j = int(rng.integers(len(lines)))
            if op < 0.4:
                fields = lines[j].split(b",")
                fields[int(rng.integers(len(fields)))] = CSV_VALUES[int(rng.integers(len(CSV_VALUES)))]
                lines[j] = b",".join(fields)
            elif op < 0.5:
                lines[0] = CSV_HEADERS[int(rng.integers(len(CSV_HEADERS)))]
            elif op < 0.7:
                lines[j : j + 1] = [] if rng.integers(2) else [lines[j], lines[j]]
            elif op < 0.8:
                lines.insert(j, b"# comment" if rng.integers(2) else b"   ")
            else:
                lines = mutate_bytes(rng, b"\n".join(lines)).split(b"\n")
        return b"# params " + json.dumps(params).encode() + b"\n" + b"\n".join(lines)

    @staticmethod
    def keep(data: bytes) -> int:
        """The parameter line is not shrunk away."""
        return data.find(b"\n") + 1

    def check(self, data: bytes) -> tuple[collections.Counter, float]:
        stats: collections.Counter = collections.Counter()
        first = data.split(b"\n", 1)[0]
        params = json.loads(first[len(b"# params ") :]) if first.startswith(b"# params ") else {"speed": 0.5}
        datum = tuple(params["datum"]) if params.get("datum") else None
        self.path.write_bytes(data)
        t0 = time.perf_counter()
        try:
            trajectory = from_waypoint_file(
                self.path,
                params["speed"],
                params.get("corner_radius", 1.0),
                params.get("acceleration", 0.0),
                datum,
            )
        except USER_ERRORS as err:
            elapsed = time.perf_counter() - t0
            _one_line(err)
            stats["rejected"] += 1
            return stats, elapsed
        elapsed = time.perf_counter() - t0
        stats["accepted"] += 1
        d = trajectory.duration
        _check(math.isfinite(d) and d > 0, f"an accepted trajectory has no finite duration: {d} s")
        for t in (0.0, 0.37 * d, 0.5 * d, d, 2 * d):
            s = trajectory.sample(t)
            _check(
                all(math.isfinite(v) for v in (s.x, s.y, s.theta, s.vx, s.vy)) and _angle_ok(s.theta),
                f"a non-finite reference: at t = {t} s, {s}",
            )
        return stats, elapsed


# ---- MCAP ----------------------------------------------------------------------------------------------


def _u64(b: bytes | bytearray, off: int) -> int:
    return int.from_bytes(b[off : off + 8], "little")


def mcap_regions(data: bytes) -> list[tuple[str, int, int]]:
    """(kind, offset, length) of the seed's top-level records, chunk fields and, for uncompressed
    chunks, inner message payloads: where the targeted mutations aim."""
    out, off = [], 8
    while off + 9 <= len(data):
        opcode, length = data[off], _u64(data, off + 1)
        body = off + 9
        out.append(("length", off + 1, 8))
        if opcode == 0x06 and body + 32 <= len(data):  # Chunk
            out += [("usize", body + 16, 8), ("crc", body + 24, 4)]
            clen = int.from_bytes(data[body + 28 : body + 32], "little")
            out.append(("compression", body + 32, clen))
            rec = body + 32 + clen + 8
            rlen = _u64(data, body + 32 + clen)
            out.append(("records", rec, rlen))
            if clen == 0:
                inner = rec
                while inner + 9 <= rec + rlen:
                    iop, ilen = data[inner], _u64(data, inner + 1)
                    if iop == 0x05 and ilen > 22:
                        out.append(("payload", inner + 9 + 22, ilen - 22))
                    out.append(("inner_length", inner + 1, 8))
                    inner += 9 + ilen
        off = body + length
    return out


MCAP_LENGTHS = [0, 1, 7, 8, 9, 2**31, 2**32 - 1, 2**63 - 1, 2**64 - 1]
JSON_PAYLOADS = [
    b"[1,2]",
    b"1",
    b"null",
    b'"s"',
    b"{",
    b"\xff",
    b"[" * 64,
    b'{"v":1e999}',
    b'{"v":"x"}',
    b"{}",
]


class McapTarget:
    """``read_session`` and ``Session.iter_messages`` on mutated session logs."""

    name, suffix = "mcap", ".mcap"

    def __init__(self, workdir: Path) -> None:
        self.path = workdir / "input.mcap"
        self.seeds = []
        for compression, close in (
            ("zstd", True),
            ("lz4", True),
            ("none", True),
            ("none", False),
            ("zstd", False),
        ):
            p = workdir / f"seed-{compression}-{close}.mcap"
            write_session(p, 24, compression=compression, close=close)
            data = p.read_bytes()
            self.seeds.append((data, mcap_regions(data)))

    def generate(self, rng: np.random.Generator) -> bytes:
        data, regions = self.seeds[int(rng.integers(len(self.seeds)))]
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            kind, off, length = (
                regions[int(rng.integers(len(regions)))] if rng.random() < 0.6 else ("bytes", 0, 0)
            )
            if off + max(length, 1) > len(b):
                kind = "bytes"
            if kind in ("length", "inner_length", "usize", "records"):
                target = off if kind != "records" else off - 8
                value = (
                    MCAP_LENGTHS[int(rng.integers(len(MCAP_LENGTHS)))]
                    if rng.random() < 0.6
                    else max(0, _u64(b, target) + int(rng.integers(-3, 4)))
                )
                b[target : target + 8] = (value % 2**64).to_bytes(8, "little")
            elif kind == "crc":
                b[off : off + 4] = bytes(4)  # no CRC: damage reaches the parser
            elif kind == "compression":
                b[off : off + length] = rng.choice([b"zstd", b"lz4 ", b"xz  ", b"\xff\xfe\xfd\xfc"])[:length]
            elif kind == "payload" and length:
                p = JSON_PAYLOADS[int(rng.integers(len(JSON_PAYLOADS)))]
                b[off : off + length] = (p * (length // len(p) + 1))[:length]
            else:
                b = bytearray(mutate_bytes(rng, bytes(b), self.seeds[int(rng.integers(len(self.seeds)))][0]))
        return bytes(b)

    def check(self, data: bytes) -> tuple[collections.Counter, float]:
        stats: collections.Counter = collections.Counter()
        self.path.write_bytes(data)
        t0 = time.perf_counter()
        try:
            session = read_session(self.path)
            messages = list(session.iter_messages())
        except LogError as err:
            elapsed = time.perf_counter() - t0
            _one_line(err)
            stats["rejected"] += 1
            return stats, elapsed
        config = session.config
        columns = {
            topic: columns_of([m for m in messages if m.topic == topic], ("v", "w", "x"))
            for topic, info in session.channels.items()
            if info.encoding == "json"
        }
        elapsed = time.perf_counter() - t0
        stats["accepted"] += 1
        stats["messages"] += len(messages)
        stats["bad_chunks"] += session.bad_chunks
        _check(config is None or isinstance(config, dict), "the config is not a table")
        _check(len(messages) <= session.message_count, "more messages than the scan counted")
        _check(
            all(m.topic in session.channels and isinstance(m.t_ns, int) for m in messages),
            "a message on a channel the scan did not report",
        )
        _check(all(len(c["t"]) == len(c["v"]) for c in columns.values()), "ragged columns")
        _check(math.isfinite(session.duration), "a non-finite duration")
        return stats, elapsed


def write_session(path: Path, ticks: int, *, compression: str = "zstd", close: bool = True) -> None:
    """A small real session log: the metadata, commands, poses and raw link bytes of ``ticks`` ticks."""
    log = SessionLog(
        path,
        metadata=session_metadata({"loop": {"rate": 100.0}}, command="fuzz"),
        flush_interval=0.05,
        compression=compression,
    )
    for k in range(ticks):
        t_ns = k * 10_000_000
        t = t_ns * 1e-9
        log.write(
            "/control/command",
            t_ns,
            {"v": 0.5 + 0.1 * math.sin(t), "w": 0.2 * math.cos(t), "counter": k % 16},
        )
        log.write("/pose", t_ns, pose_in_frame(t_ns, t, math.sin(t), 0.1 * t))
        log.write_raw("/raw/chassis/tx", t_ns, bytes([k % 256, 0, 1, 2]))
    if close:
        log.close()
    else:
        log.flush()  # what a kill -9 leaves: the flushed chunks, no summary, no footer


# ---- the protocol decoders, through fuzz/fuzz_protocol.py ------------------------------------------------


def load_fuzz_protocol() -> Any:
    spec = importlib.util.spec_from_file_location(
        "fuzz_protocol", Path(__file__).resolve().parent / "fuzz_protocol.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_protocol(name: str, inputs: int, seed: int, out: Path) -> dict:
    """fuzz_protocol's ``fuzz_serial`` or ``fuzz_can`` in blocks; a failing block is run again with the
    decoder wrapped to capture (and write) the inputs that failed."""
    fp = load_fuzz_protocol()
    fuzz = fp.fuzz_serial if name == "serial" else fp.fuzz_can
    frames = fp.corpus(np.random.default_rng([seed, 0]), 2000)
    total: collections.Counter = collections.Counter()
    reasons: collections.Counter = collections.Counter()
    decode_s, failures, block = 0.0, [], 0
    t_start = time.perf_counter()
    while block * PROTOCOL_BLOCK < inputs:
        n = min(PROTOCOL_BLOCK, inputs - block * PROTOCOL_BLOCK)
        result = _quiet(fp, fuzz, np.random.default_rng([seed, 1, block]), n, frames)
        s = result["stats"]
        total.update(s)
        reasons.update(result["by_reason"])
        decode_s += result["us_per_input"] * n * 1e-6
        if s["uncaught"] or s["accepted_wrong_crc"]:
            failures += _capture_protocol(
                fp,
                fuzz,
                name,
                np.random.default_rng([seed, 1, block]),
                n,
                frames,
                out,
                f"seed {seed} block {block}",
            )
        block += 1
    return {
        "inputs": inputs,
        "uncaught": total["uncaught"],
        "wrong_crc": total["accepted_wrong_crc"],
        "violations": 0,
        "accepted": total["accepted"],
        "rejected": total["rejected"],
        "us_decode": decode_s / max(inputs, 1) * 1e6,
        "us_total": (time.perf_counter() - t_start) / max(inputs, 1) * 1e6,
        "detail": dict(sorted(reasons.items()))
        | {k: v for k, v in total.items() if k.startswith("undetected")},
        "failures": failures,
    }


def _quiet(fp: Any, fn: Callable, *args: Any) -> Any:
    """fuzz_protocol prints a tqdm bar per call; one per block would flood the terminal."""
    real = fp.tqdm
    fp.tqdm = lambda it, **kw: it
    try:
        return fn(*args)
    finally:
        fp.tqdm = real


def _capture_protocol(
    fp: Any, fuzz: Callable, name: str, rng: np.random.Generator, n: int, frames: list, out: Path, where: str
) -> list[str]:
    captured: list[tuple[str, bytes]] = []
    real_decoder, real_codec = fp.FrameDecoder, fp.codec

    class Capturing(real_decoder):
        def feed(self, chunk: bytes) -> list:
            try:
                got = super().feed(chunk)
            except Exception:
                captured.append((traceback.format_exc(), bytes(chunk)))
                raise
            if not set(got) <= fp.ref_valid_frames(bytes(chunk)):
                captured.append(("accepted with a wrong CRC\n", bytes(chunk)))
            return got

    class CapturingCodec:
        def __getattr__(self, attr: str) -> Any:
            return getattr(real_codec, attr)

        @staticmethod
        def decode(can_id: int, data: bytes) -> Any:
            try:
                return real_codec.decode(can_id, data)
            except fp.FrameError:
                raise
            except Exception:
                captured.append((traceback.format_exc(), can_id.to_bytes(2, "little") + bytes(data)))
                raise

    fp.FrameDecoder, fp.codec = Capturing, CapturingCodec()
    try:
        _quiet(fp, fuzz, rng, n, frames)
    finally:
        fp.FrameDecoder, fp.codec = real_decoder, real_codec
    paths = []
    for k, (tb, data) in enumerate(captured[:5]):
        small = shrink(data, lambda d: _protocol_fails(fp, name, d), keep=0 if name == "serial" else 2)
        path = out / f"{name}-{where.replace(' ', '-')}-{k}.bin"
        out.mkdir(parents=True, exist_ok=True)
        path.write_bytes(small)
        kind = "the serial stream" if name == "serial" else "CAN id (2 bytes, little-endian) and data"
        path.with_suffix(".txt").write_text(
            f"{where}: {kind}, shrunk from {len(data)} to {len(small)} bytes\n{tb}"
        )
        paths.append(str(path))
    return paths


def _protocol_fails(fp: Any, name: str, data: bytes) -> bool:
    """Whether ``data`` still breaks the serial decoder (raises, or passes a wrong CRC) or the CAN one."""
    try:
        if name == "serial":  # feed never raises, not even FrameError
            return not set(fp.FrameDecoder().feed(data)) <= fp.ref_valid_frames(data)
        fp.codec.decode(int.from_bytes(data[:2], "little"), data[2:])
    except fp.FrameError:
        return name == "serial"
    except Exception:
        return True
    return False


# ---- the runner --------------------------------------------------------------------------------------------

TARGETS = {"nmea": NmeaTarget, "config": ConfigTarget, "trajectory": TrajectoryTarget, "mcap": McapTarget}
ORDER = ["serial", "can", "nmea", "config", "trajectory", "mcap"]


def failure_signature(err: BaseException) -> str:
    """Exception type and the innermost frame in this project's code: one entry per distinct bug."""
    if isinstance(err, Violation):  # its message up to the first colon; details follow it
        return f"Violation: {str(err).split(':')[0]}"
    frames = [f for f in traceback.extract_tb(err.__traceback__) if str(REPO) in f.filename]
    where = f"{Path(frames[-1].filename).relative_to(REPO)}:{frames[-1].lineno}" if frames else "?"
    return f"{type(err).__name__} at {where}"


def outcome(target: Any, data: bytes) -> tuple[str | None, collections.Counter, float, str]:
    """(failure signature or None, stats, decoder seconds, traceback text)."""
    try:
        stats, seconds = target.check(data)
        return None, stats, seconds, ""
    except Exception as err:
        return failure_signature(err), collections.Counter(), 0.0, traceback.format_exc()


def run_target(
    target: Any,
    index: int,
    inputs: int,
    seed: int,
    out: Path,
    progress: bool = True,
    budget: float = math.inf,
) -> dict:
    stats: collections.Counter = collections.Counter()
    seen: dict[str, str] = {}
    failures, decode_s = [], 0.0
    t_start = time.perf_counter()
    tried = 0
    for i in range(inputs):
        if time.perf_counter() - t_start > budget:
            break
        tried = i + 1
        if progress and i and i % 100_000 == 0:
            print(
                f"  {target.name}: {i} inputs, {time.perf_counter() - t_start:.0f} s",
                file=sys.stderr,
                flush=True,
            )
        try:
            data = target.generate(np.random.default_rng([seed, index, i]))
        except Exception:
            stats["generator_errors"] += 1
            print(f"  generator error (seed {seed}, input {i}):\n{traceback.format_exc()}", file=sys.stderr)
            continue
        signature, s, seconds, tb = outcome(target, data)
        stats.update(s)
        decode_s += seconds
        if signature is None:
            continue
        stats["violations" if signature.startswith("Violation") else "uncaught"] += 1
        if "wrong checksum" in signature:
            stats["accepted_wrong_crc"] += 1
        if signature in seen:
            continue
        keep = getattr(target, "keep", lambda d: 0)(data)
        small = shrink(data, lambda d, sig=signature: outcome(target, d)[0] == sig, keep)
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{target.name}-seed{seed}-input{i}{target.suffix}"
        path.write_bytes(small)
        path.with_suffix(path.suffix + ".txt").write_text(
            f"{signature}\nseed {seed}, input {i}: python3 fuzz/fuzz_inputs.py --only {target.name} --seed "
            f"{seed} "
            f"--replay {i}\nshrunk from {len(data)} to {len(small)} "
            f"bytes\n\n{outcome(target, small)[3] or tb}"
        )
        seen[signature] = str(path)
        failures.append(f"{signature} (seed {seed}, input {i}) -> {path}")
        print(f"  FAILURE {target.name}: {signature} (seed {seed}, input {i}) -> {path}", flush=True)
    return {
        "inputs": tried,
        "uncaught": stats["uncaught"],
        "wrong_crc": stats["accepted_wrong_crc"],
        "violations": stats["violations"],
        "accepted": stats["accepted"],
        "rejected": stats["rejected"],
        "us_decode": decode_s / max(tried, 1) * 1e6,
        "us_total": (time.perf_counter() - t_start) / max(tried, 1) * 1e6,
        "detail": {
            k: v for k, v in stats.items() if k not in ("accepted", "rejected", "uncaught", "violations")
        },
        "failures": failures,
        "stopped": f"time budget of {budget:g} s reached" if tried < inputs else "",
    }


def report(name: str, r: dict) -> None:
    if r.get("stopped"):
        print(f"{name}: stopped early, {r['stopped']}")
    print(
        f"{name}: {r['inputs']} inputs; uncaught exceptions {r['uncaught']}; accepted with a wrong CRC "
        f"{r['wrong_crc']}; oracle violations {r['violations']}"
    )
    print(
        f"  {r['us_decode']:.1f} us per input in the decoder, {r['us_total']:.1f} us per input in all "
        f"(generation and oracles included); accepted {r['accepted']}, rejected {r['rejected']}"
    )
    print(f"  {r['detail']}")
    for f in r["failures"]:
        print(f"  failure: {f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--inputs", type=int, default=1_000_000, help="inputs per decoder")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--only", default=",".join(ORDER), help=f"comma-separated decoders ({', '.join(ORDER)})"
    )
    parser.add_argument(
        "--budget",
        type=float,
        default=math.inf,
        help="stop a decoder after this many seconds [s] (the inputs tried are reported)",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("fuzz-failures"), help="where reproducers are written"
    )
    parser.add_argument(
        "--replay", type=int, help="run input number REPLAY of the one --only decoder, verbosely"
    )
    parser.add_argument("--file", type=Path, help="run one saved input of the one --only decoder, verbosely")
    args = parser.parse_args(argv)
    warnings.simplefilter(
        "ignore", RuntimeWarning
    )  # numpy's overflow notes on hostile numbers; outcomes are checked
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in ORDER]
    if unknown:
        parser.error(f"unknown decoder {unknown[0]!r} (known: {', '.join(ORDER)})")
    ok = True
    with tempfile.TemporaryDirectory(
        prefix="orchard-fuzz-", dir="/dev/shm" if Path("/dev/shm").is_dir() else None
    ) as tmp:
        if args.replay is not None or args.file is not None:
            if len(names) != 1 or names[0] not in TARGETS:
                parser.error(f"--replay and --file take one --only of {', '.join(TARGETS)}")
            target = TARGETS[names[0]](Path(tmp))
            data = (
                args.file.read_bytes()
                if args.file
                else target.generate(np.random.default_rng([args.seed, ORDER.index(names[0]), args.replay]))
            )
            signature, stats, _, tb = outcome(target, data)
            print(tb or f"no failure: {dict(stats)}")
            return 1 if signature else 0
        for name in names:
            t0 = time.perf_counter()
            if name in TARGETS:
                r = run_target(
                    TARGETS[name](Path(tmp)),
                    ORDER.index(name),
                    args.inputs,
                    args.seed,
                    args.out,
                    budget=args.budget,
                )
            else:
                r = run_protocol(name, args.inputs, args.seed, args.out)
            report(f"{name} (seed {args.seed}, {time.perf_counter() - t0:.0f} s)", r)
            sys.stdout.flush()
            ok &= r["uncaught"] == 0 and r["wrong_crc"] == 0 and r["violations"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
