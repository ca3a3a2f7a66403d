"""The session log written by a process of its own (orchard_hil.log.process): the same file as a
SessionLog writes, errors back to the host, and a host killed with kill -9 loses nothing handed over."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from orchard_hil.log import LogError, read_session
from orchard_hil.log.process import LogServer, ProcessLog

REPO = Path(__file__).resolve().parents[2]


def command(k: int) -> dict[str, float]:
    return {"v": k * 0.001, "w": 0.0, "v_raw": 0.0, "w_raw": 0.0}


def _event(k: int) -> dict[str, str]:
    return {"level": "info", "text": str(k)}


def test_everything_written_reaches_the_file_in_order(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    with LogServer.start() as server:
        with ProcessLog(server, path, metadata={"session": {"command": "process test"}}) as log:
            for k in range(5000):
                t = 1_000 + k * 10_000_000
                log.write("/control/command", t, command(k))
                log.write_deferred("/events", t, functools.partial(_event, k))
                log.write_raw("/raw/chassis/tx", t, bytes([k & 0xFF]))
                if k % 15 == 0:
                    log.kick()
            log.flush()
            assert log.flushes >= 50 and log.error is None  # 50 s of log time, 1 s flush interval
        assert log.counts == {"/control/command": 5000, "/events": 5000, "/raw/chassis/tx": 5000}
    assert server.returncode == 0
    s = read_session(path)
    assert not s.truncated and s.metadata["session"]["command"] == "process test"
    assert [m.payload["v"] for m in s.iter_messages("/control/command")] == [k * 0.001 for k in range(5000)]
    assert [m.payload["text"] for m in s.iter_messages("/events")] == [str(k) for k in range(5000)]
    assert [m.payload for m in s.iter_messages("/raw/chassis/tx")][:3] == [b"\x00", b"\x01", b"\x02"]


def test_a_log_that_cannot_be_created_is_a_one_line_error_at_once(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with LogServer.start() as server:
        with pytest.raises(LogError, match="cannot create the session log") as err:
            ProcessLog(server, tmp_path / "file" / "s.mcap")
        assert "\n" not in str(err.value)
    assert server.returncode == 0


def test_a_wrong_topic_is_kept_for_the_loop_not_raised(tmp_path: Path) -> None:
    with LogServer.start() as server, ProcessLog(server, tmp_path / "s.mcap") as log:
        log.write("/not/a/topic", 1, {"x": 1})
        log.write_raw("/control/command", 2, b"\x00")
        log.flush()
        assert log.error is not None and "/not/a/topic" in str(log.error)


WRITER = textwrap.dedent("""
    import resource, signal, sys
    from orchard_hil.log.process import LogServer, ProcessLog
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
    server = LogServer.start()
    log = ProcessLog(server, sys.argv[1], metadata={"session": {"command": "kill test"}}, compression="none")
    k = 0
    while log.flushes < 3:
        for _ in range(100):
            log.write("/loop/timing", k * 10_000_000, {"period": 0.01, "compute": 1e-4, "wake_error": 0.0,
                                                       "overruns": 0, "skipped": k})
            k += 1
        log.flush()
    print(k, flush=True)
    if sys.argv[3] == "kill":
        for j in range(k, k + 50):  # handed over, never flushed by the host: the writer keeps them
            log.write("/loop/timing", j * 10_000_000, {"period": 0.01, "compute": 1e-4, "wake_error": 0.0,
                                                       "overruns": 0, "skipped": j})
        log.drain()  # in the pipe when it returns
        print(k + 50, server.pid, flush=True)
        sys.stdin.read()  # block until killed
    while log.error is None and k < 1_000_000:  # 200 kB: ~2000 messages
        for _ in range(100):
            log.write("/loop/timing", k * 10_000_000, {"period": 0.01, "compute": 1e-4, "wake_error": 0.0,
                                                       "overruns": 0, "skipped": k})
            k += 1
        log.flush()  # answered after the writes before it: their error, if any, has come back
    print(repr(str(log.error)), flush=True)
    log.close()
    server.close()
""")


def start_writer(path: Path, limit: int, mode: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), str(limit), mode],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )


def stop(child: subprocess.Popen[str]) -> None:
    if child.poll() is None:
        child.kill()
        child.wait(timeout=30)
    assert child.stdin is not None and child.stdout is not None
    child.stdin.close()
    child.stdout.close()


def test_kill_9_of_the_host_loses_nothing_handed_to_the_writer(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    child = start_writer(path, 1 << 30, "kill")
    try:
        assert child.stdout is not None
        flushed = int(child.stdout.readline())
        handed, writer_pid = map(int, child.stdout.readline().split())
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        stop(child)
    assert child.returncode == -signal.SIGKILL and handed == flushed + 50
    assert wait_gone(writer_pid, 30), "the writer process outlived its host"
    s = read_session(path)
    assert s.truncated and s.metadata["session"]["command"] == "kill test"  # no footer: it was killed
    assert [m.payload["skipped"] for m in s.iter_messages("/loop/timing")] == list(range(handed))


def wait_gone(pid: int, timeout: float) -> bool:
    """Wait for the orphaned writer process to end (gone, or a zombie nobody reaps in a container)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.01)
    return False


def test_a_full_disk_in_the_writer_comes_back_as_the_logs_error(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    child = start_writer(path, 200_000, "fill")
    try:
        assert child.stdout is not None
        child.stdout.readline()
        error = child.stdout.readline()
        child.wait(timeout=60)
    finally:
        stop(child)
    assert "cannot write the session log" in error and child.returncode == 0


def test_a_stalled_writer_process_never_blocks_the_kick_and_loses_nothing(tmp_path: Path) -> None:
    """The writer process stopped (SIGSTOP: a stalled disk): the pipe fills, each kick returns at
    once and the rest waits in the backlog; resumed, the file gets every message."""
    path = tmp_path / "stalled.mcap"
    n = 20_000
    with LogServer.start() as server, ProcessLog(server, path) as log:
        os.kill(server.pid, signal.SIGSTOP)
        try:
            slowest = 0.0
            for k in range(n):
                log.write("/control/command", 1_000 + k * 10_000_000, command(k))
                if k % 20 == 0:
                    t0 = time.perf_counter()
                    log.kick()
                    slowest = max(slowest, time.perf_counter() - t0)
            log.kick()
            assert log.backlog > 0, "the pipe took everything: the test did not fill it"
        finally:
            os.kill(server.pid, signal.SIGCONT)
        assert slowest < 0.5, f"a kick waited {slowest:.3f} s for the stopped writer"
    s = read_session(path)
    assert [m.payload["v"] for m in s.iter_messages("/control/command")] == [k * 0.001 for k in range(n)]
