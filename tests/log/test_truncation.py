"""Logs cut short: at any offset, and by a kill -9 of the writing process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from orchard_hil.log import NotMcap, read_session


def _prefix_ok(recovered: list, original: list) -> bool:
    return [(m.t_ns, m.payload) for m in recovered] == [
        (m.t_ns, m.payload) for m in original[: len(recovered)]
    ]


def test_cut_at_many_offsets_reads_a_prefix_and_says_so(tmp_path: Path, session_writer) -> None:
    full = tmp_path / "full.mcap"
    session_writer(full, 600, flush_interval=0.5)  # 12 chunks
    data = full.read_bytes()
    original = read_session(full)
    orig_msgs = {t: original.messages(t) for t in original.channels}
    offsets = sorted(
        {1, 7, 8, 9, 40, 200, 500} | set(range(600, len(data), max(1, len(data) // 37))) | {len(data) - 1}
    )
    previous = -1
    for offset in offsets:
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(data[:offset])
        s = read_session(cut)
        assert s.truncated, offset
        assert s.problem in (
            "the last record is incomplete",
            "the closing magic is missing",
            "cut inside the file header",
        ), (offset, s.problem)
        assert s.bytes_recovered <= offset and s.file_size == offset
        assert s.message_count >= previous  # more file never recovers less
        previous = s.message_count
        for topic in s.channels:
            assert _prefix_ok(s.messages(topic), orig_msgs[topic]), (offset, topic)
    assert previous == original.message_count  # cut only in the summary: every message is back


def test_garbage_inside_is_counted_not_fatal(tmp_path: Path, session_writer) -> None:
    full = tmp_path / "full.mcap"
    session_writer(full, 300, flush_interval=0.5)
    data = bytearray(full.read_bytes())
    data[len(data) // 3] ^= 0xFF  # one flipped byte inside a compressed chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    s = read_session(bad)  # never raises
    assert s.bad_chunks + s.truncated >= 1
    assert s.message_count < 900
    list(s.iter_messages())


def test_random_damage_never_raises(tmp_path: Path, session_writer) -> None:
    full = tmp_path / "full.mcap"
    session_writer(full, 200, flush_interval=0.25)
    data = full.read_bytes()
    total = read_session(full).message_count
    rng = np.random.default_rng(11)
    bad = tmp_path / "bad.mcap"
    for _ in range(60):
        damaged = bytearray(data)
        for pos in rng.integers(8, len(data), size=int(rng.integers(1, 6))):
            damaged[pos] = int(rng.integers(0, 256))
        bad.write_bytes(bytes(damaged))
        s = read_session(bad)
        assert s.message_count <= total
        for _m in s.iter_messages():
            pass


def test_a_cut_inside_the_magic_is_still_recognised(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    path.write_bytes(b"\x89MCA")
    s = read_session(path)
    assert s.truncated and s.message_count == 0
    path.write_bytes(b"PK\x03\x04")
    with pytest.raises(NotMcap):
        read_session(path)


CHILD = textwrap.dedent("""
    import sys
    from orchard_hil.log import SessionLog
    log = SessionLog(sys.argv[1], metadata={"session": {"command": "kill test"}}, flush_interval=1.0)
    k = 0
    while log.flushes < 3:
        log.write("/loop/timing", k * 10_000_000, {"period": 0.01, "compute": 1e-4, "wake_error": 0.0,
                                                   "overruns": 0, "skipped": k})
        k += 1
    flushed = sum(log.counts.values())
    for j in range(k, k + 50):  # in memory only: lost to the kill
        log.write("/loop/timing", j * 10_000_000, {"period": 0.01, "compute": 1e-4, "wake_error": 0.0,
                                                   "overruns": 0, "skipped": j})
    print(flushed, flush=True)
    sys.stdin.read()  # block until killed
""")


def test_kill_9_loses_at_most_the_open_chunk(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert child.stdin is not None and child.stdout is not None
    try:
        line = child.stdout.readline()  # blocks until the child has flushed 3 times
        flushed = int(line)
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=30)
        child.stdin.close()
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    s = read_session(path)
    assert s.truncated and s.metadata["session"]["command"] == "kill test"
    assert s.count("/loop/timing") == flushed == 301  # flushes at t = 1, 2, 3 s of log time
    skipped = [m.payload["skipped"] for m in s.messages("/loop/timing")]
    assert skipped == list(range(flushed))
