"""The ``mcap`` target: ``read_session`` and ``Session.iter_messages`` on mutated session logs."""

from __future__ import annotations

import collections
import math
import time
from pathlib import Path

import numpy as np

from fuzz.core import check, mutate_bytes, one_line
from orchard_hil.log import LogError, SessionLog, columns_of, pose_in_frame, read_session, session_metadata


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

    def keep(self, data: bytes) -> int:
        """Shrinking may cut anywhere."""
        return 0

    def check(self, data: bytes) -> tuple[collections.Counter, float]:
        stats: collections.Counter = collections.Counter()
        self.path.write_bytes(data)
        t0 = time.perf_counter()
        try:
            session = read_session(self.path)
            messages = list(session.iter_messages())
        except LogError as err:
            elapsed = time.perf_counter() - t0
            one_line(err)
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
        check(config is None or isinstance(config, dict), "the config is not a table")
        check(len(messages) <= session.message_count, "more messages than the scan counted")
        check(
            all(m.topic in session.channels and isinstance(m.t_ns, int) for m in messages),
            "a message on a channel the scan did not report",
        )
        check(all(len(c["t"]) == len(c["v"]) for c in columns.values()), "ragged columns")
        check(math.isfinite(session.duration), "a non-finite duration")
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
