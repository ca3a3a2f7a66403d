"""What every fuzz target shares: the :class:`Target` interface, the oracles' :class:`Violation`,
byte mutation and shrinking, and :func:`run_target`, which drives one target and returns a
:class:`FuzzResult`."""

from __future__ import annotations

import collections
import logging
import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

log = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[1]
ANGLE_SLACK = 1e-12  # [rad] wrap tolerance of an angle in (-pi, pi]


class Violation(AssertionError):
    """A decoder returned a result that breaks its oracle."""


def check(condition: bool, message: str) -> None:
    if not condition:
        raise Violation(message)


def one_line(err: Exception) -> None:
    """A user-facing error is one line of at most 1000 characters (the CLI prints it whole)."""
    text = str(err)
    check(bool(text) and "\n" not in text and len(text) <= 1000, f"not a one-line error: {text[:200]!r}...")


def angle_ok(a: float) -> bool:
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


# ---- the target interface and its runner ------------------------------------------------------------


class Target(Protocol):
    """One decoder under fuzzing: inputs drawn from a seeded generator, each checked by its oracles."""

    name: str  # the ``--only`` name
    suffix: str  # the file suffix of a saved reproducer

    def generate(self, rng: np.random.Generator) -> bytes:
        """One input, from ``rng`` alone (``--replay`` regenerates it from the seed and index)."""
        ...

    def check(self, data: bytes) -> tuple[collections.Counter[str], float]:
        """Decode ``data`` and apply the oracles: (counts, seconds in the decoder). Raises
        :class:`Violation` when an oracle fails; any other escaping exception is a bug found."""
        ...

    def keep(self, data: bytes) -> int:
        """How many leading bytes of ``data`` shrinking must leave alone (0: none)."""
        ...


@dataclass
class FuzzResult:
    """What a run of one decoder found: counts, costs per input [us] and the reproducers written."""

    inputs: int
    uncaught: int  # exceptions other than the decoder's user-facing errors
    wrong_crc: int  # frames or sentences accepted with a wrong checksum
    violations: int  # oracle violations
    accepted: int
    rejected: int
    us_decode: float  # [us] per input in the decoder
    us_total: float  # [us] per input in all (generation and oracles included)
    detail: dict[str, int] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)  # one line per distinct failure, with its file
    stopped: str = ""  # why the run ended before all inputs were tried

    @property
    def ok(self) -> bool:
        return self.uncaught == 0 and self.wrong_crc == 0 and self.violations == 0


def failure_signature(err: BaseException) -> str:
    """Exception type and the innermost frame in this project's code: one entry per distinct bug."""
    if isinstance(err, Violation):  # its message up to the first colon; details follow it
        return f"Violation: {str(err).split(':')[0]}"
    frames = [f for f in traceback.extract_tb(err.__traceback__) if str(REPO) in f.filename]
    where = f"{Path(frames[-1].filename).relative_to(REPO)}:{frames[-1].lineno}" if frames else "?"
    return f"{type(err).__name__} at {where}"


def outcome(target: Target, data: bytes) -> tuple[str | None, collections.Counter[str], float, str]:
    """(failure signature or None, stats, decoder seconds, traceback text)."""
    try:
        stats, seconds = target.check(data)
        return None, stats, seconds, ""
    except Exception as err:
        return failure_signature(err), collections.Counter(), 0.0, traceback.format_exc()


def run_target(
    target: Target,
    index: int,
    inputs: int,
    seed: int,
    out: Path,
    progress: bool = True,
    budget: float = math.inf,
    start: int = 0,
) -> FuzzResult:
    """``inputs`` inputs of ``target``, numbers ``start`` to ``start + inputs - 1`` (input ``i`` from
    ``default_rng([seed, index, i])``, so disjoint ranges run in parallel processes add up to one run),
    for at most ``budget`` [s]; the first input of each distinct failure is shrunk and written to ``out``."""
    stats: collections.Counter[str] = collections.Counter()
    seen: dict[str, str] = {}
    failures: list[str] = []
    decode_s = 0.0
    t_start = time.perf_counter()
    tried = 0
    for i in range(start, start + inputs):
        if time.perf_counter() - t_start > budget:
            break
        tried = i - start + 1
        if progress and tried > 1 and (tried - 1) % 100_000 == 0:
            log.info("%s: %d inputs, %.0f s", target.name, tried - 1, time.perf_counter() - t_start)
        try:
            data = target.generate(np.random.default_rng([seed, index, i]))
        except Exception:
            stats["generator_errors"] += 1
            log.error("generator error (seed %d, input %d):\n%s", seed, i, traceback.format_exc())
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
        small = shrink(data, _still_fails(target, signature), target.keep(data))
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{target.name}-seed{seed}-input{i}{target.suffix}"
        path.write_bytes(small)
        path.with_suffix(path.suffix + ".txt").write_text(
            f"{signature}\nseed {seed}, input {i}: python3 -m fuzz --only {target.name} --seed {seed} "
            f"--replay {i}\nshrunk from {len(data)} to {len(small)} bytes\n\n"
            f"{outcome(target, small)[3] or tb}"
        )
        seen[signature] = str(path)
        failures.append(f"{signature} (seed {seed}, input {i}) -> {path}")
        log.warning("FAILURE %s: %s (seed %d, input %d) -> %s", target.name, signature, seed, i, path)
    return FuzzResult(
        inputs=tried,
        uncaught=stats["uncaught"],
        wrong_crc=stats["accepted_wrong_crc"],
        violations=stats["violations"],
        accepted=stats["accepted"],
        rejected=stats["rejected"],
        us_decode=decode_s / max(tried, 1) * 1e6,
        us_total=(time.perf_counter() - t_start) / max(tried, 1) * 1e6,
        detail={
            k: v for k, v in stats.items() if k not in ("accepted", "rejected", "uncaught", "violations")
        },
        failures=failures,
        stopped=f"time budget of {budget:g} s reached" if tried < inputs else "",
    )


def _still_fails(target: Target, signature: str) -> Callable[[bytes], bool]:
    return lambda d: outcome(target, d)[0] == signature


def report(name: str, r: FuzzResult) -> list[str]:
    """The result as the lines the command prints."""
    lines = [f"{name}: stopped early, {r.stopped}"] if r.stopped else []
    lines += [
        f"{name}: {r.inputs} inputs; uncaught exceptions {r.uncaught}; accepted with a wrong CRC "
        f"{r.wrong_crc}; oracle violations {r.violations}",
        f"  {r.us_decode:.1f} us per input in the decoder, {r.us_total:.1f} us per input in all "
        f"(generation and oracles included); accepted {r.accepted}, rejected {r.rejected}",
        f"  {r.detail}",
    ]
    return lines + [f"  failure: {f}" for f in r.failures]
