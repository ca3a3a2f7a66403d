"""The ``nmea`` target: GnssInput on mutated windows of real receivers' logs, then the estimator."""

from __future__ import annotations

import collections
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from pynmeagps.nmeatypes_core import NMEA_MSGIDS, NMEA_MSGIDS_PROP

from fuzz.core import REPO, angle_ok, check, mutate_bytes
from orchard_hil.estimation import EstimatorConfig, GnssCourse, GnssFix, GnssHeading, GnssInput, PoseEstimator

#: the real receivers' logs the windows are cut from
NMEA_DIR = REPO / "tests" / "data" / "nmea"  # real receivers' logs (gpsd, BSD-2-Clause)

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


def with_checksum(body: bytes) -> bytes:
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
        chars = b",".join(fields).decode("utf-8", "replace")
        x = 0
        for ch in chars:
            x ^= ord(ch)
        return f"${chars}*{x:02X}".encode()
    else:  # raw byte damage, checksum not fixed
        return mutate_bytes(rng, line)
    body = b",".join(fields)
    return with_checksum(body) if rng.random() < 0.85 else b"$" + body + line[star:]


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
            if rng.random() < 0.05:  # binary bytes on the same line (RTCM3 on one port), before or after
                junk = rng.integers(0, 256, int(rng.integers(1, 600)), dtype=np.uint8).tobytes()
                junk = junk.replace(b"\n", b"\xd3")
                lines[i] = junk + lines[i] if rng.random() < 0.5 else lines[i] + junk
        ends = [b"\r\n", b"\n", b"\r\n", b"\r", b"\n\r", b""]
        out = b"".join(
            line + ends[int(rng.integers(len(ends)))] if rng.random() < 0.2 else line + b"\r\n"
            for line in lines
        )
        return mutate_bytes(rng, out) if rng.random() < 0.1 else out

    def keep(self, data: bytes) -> int:
        """Shrinking may cut anywhere."""
        return 0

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
        check(stats["accepted_wrong_crc"] == 0, "a sentence with a wrong checksum was accepted")
        check(  # overlong lines included: a line is cut at its last "$" before the length limit
            [repr(drop_t(o)) for o in observations_chunked] == [repr(drop_t(o)) for _, o in fed],
            "the observations depend on how the bytes were split",
        )
        for _, obs in fed:
            check_observation(obs)
        check(
            set(by_line.ignored) <= KNOWN_SENTENCES, f"a counter keyed by garbage: {sorted(by_line.ignored)}"
        )
        check(
            bool(np.isfinite(estimator.state).all() and np.isfinite(estimator.covariance).all()),
            "the estimator state or covariance went non-finite",
        )
        check(
            angle_ok(estimate.theta) and math.isfinite(estimate.x) and math.isfinite(estimate.y),
            f"a non-finite or unwrapped pose: {estimate}",
        )
        return stats, elapsed


def drop_t(obs: Any) -> Any:
    """An observation without its arrival time (the two feeds stamp different times)."""
    return {k: getattr(obs, k) for k in obs.__slots__ if k != "t"} | {"type": type(obs).__name__}


def check_observation(obs: Any) -> None:
    if isinstance(obs, GnssFix):
        check(
            math.isfinite(obs.lat)
            and math.isfinite(obs.lon)
            and -90 <= obs.lat <= 90
            and -180 <= obs.lon <= 180,
            f"a fix outside the globe: {obs}",
        )
        for s in (obs.sigma_east, obs.sigma_north):
            check(s is None or (math.isfinite(s) and s >= 0), f"a bad sigma: {obs}")
    elif isinstance(obs, GnssHeading):
        check(angle_ok(obs.yaw), f"a bad heading: {obs}")
    elif isinstance(obs, GnssCourse):
        check(angle_ok(obs.yaw) and math.isfinite(obs.speed), f"a bad course: {obs}")
