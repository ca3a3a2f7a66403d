"""The ``trajectory`` target: ``from_waypoint_file`` on mutated CSV files."""

from __future__ import annotations

import collections
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from fuzz.core import REPO, angle_ok, check, mutate_bytes, one_line
from orchard_hil.errors import USER_ERRORS
from orchard_hil.trajectory import from_waypoint_file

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
        params: dict[str, Any] = (
            json.loads(first[len(b"# params ") :]) if first.startswith(b"# params ") else {"speed": 0.5}
        )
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
            one_line(err)
            stats["rejected"] += 1
            return stats, elapsed
        elapsed = time.perf_counter() - t0
        stats["accepted"] += 1
        d = trajectory.duration
        check(math.isfinite(d) and d > 0, f"an accepted trajectory has no finite duration: {d} s")
        for t in (0.0, 0.37 * d, 0.5 * d, d, 2 * d):
            s = trajectory.sample(t)
            check(
                all(math.isfinite(v) for v in (s.x, s.y, s.theta, s.vx, s.vy)) and angle_ok(s.theta),
                f"a non-finite reference: at t = {t} s, {s}",
            )
        return stats, elapsed
