"""Processes for the end-to-end tests: the emulator and the real host CLI, each in its own process.

Every process started here is stopped by the context managers, whatever the test does.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
HOST = [sys.executable, "-m", "orchard_hil"]
EMULATOR = [sys.executable, "-m", "emulator"]

T = TypeVar("T")


class Proc:
    """A child process whose stdout and stderr lines are collected by threads (never blocks it)."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.args = args
        self.process = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd, bufsize=1
        )
        self.out: list[str] = []
        self.err: list[str] = []
        self._lines: queue.Queue[tuple[str, str]] = queue.Queue()
        self._pumps = [
            threading.Thread(target=self._pump, args=(name, stream, sink), daemon=True)
            for name, stream, sink in (
                ("out", self.process.stdout, self.out),
                ("err", self.process.stderr, self.err),
            )
        ]
        for pump in self._pumps:
            pump.start()

    def _pump(self, name: str, stream, sink: list[str]) -> None:
        for line in stream:
            line = line.rstrip("\n")
            sink.append(line)
            self._lines.put((name, line))

    def wait_for(self, text: str, timeout: float) -> str:
        """Block until a line containing ``text`` appears on stdout or stderr (or raise TimeoutError)."""
        import time

        deadline = time.monotonic() + timeout
        for line in self.out + self.err:
            if text in line:
                return line
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no line with {text!r} within {timeout} s; stderr: {self.err[-10:]}")
            try:
                _, line = self._lines.get(timeout=remaining)
            except queue.Empty:
                continue
            if text in line:
                return line

    def signal(self, signum: int) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signum)

    def wait(self, timeout: float) -> int:
        """The exit code, once the process has exited and its last lines are in ``out`` and ``err``
        (the pump threads read to the end of both pipes: on a loaded machine they may still be behind
        when the process exits, and a summary read at once would miss its last line)."""
        code = self.process.wait(timeout)
        for pump in self._pumps:
            pump.join(10)  # a child the process forked may hold the pipes a moment longer
        return code

    def stop(self) -> None:
        """Terminate the process if it still runs (kill it after 10 s); its lines are then all read."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        for pump in self._pumps:
            pump.join(10)

    def summary(self) -> dict:
        """The ``--json`` summary the host printed last on stdout."""
        for line in reversed(self.out):
            if line.startswith("{"):
                return json.loads(line)
        raise AssertionError(f"no JSON summary; stdout {self.out[-5:]}, stderr {self.err[-10:]}")


FAULTS_FROM_HOST = (
    "--faults-from",
    "host",
)  # fault times from the host's first frame, not the emulator's start


def faults_t0(emu: Proc, timeout: float = 60.0) -> float:
    """The emulator time [s] its fault times count from with ``--faults-from host``: the host's first
    frame's."""
    line = emu.wait_for("times count from the host's first frame", timeout)
    found = re.search(r"emulator t = ([0-9.]+) s", line)
    assert found is not None, line
    return float(found[1])


@contextmanager
def emulator(
    tmp: Path, scenario: Path, *extra: str, link: str = "serial"
) -> Iterator[tuple[Proc, dict[str, str]]]:
    """``python3 -m emulator`` serving the scenario; yields the process and its ports."""
    args = [
        sys.executable,
        "-m",
        "emulator",
        "--config",
        str(scenario),
        "--link",
        link,
        "--truth",
        str(tmp / "truth.mcap"),
        *extra,
    ]
    proc = Proc(args, tmp)
    try:
        proc.wait_for("ready", 60)
        ports = {}
        for line in proc.out:
            key, sep, value = line.partition(": ")
            if sep:
                ports[key] = value
        ports["chassis"] = ports.get("chassis serial") or ports["chassis can"]
        yield proc, ports
    finally:
        proc.stop()


@contextmanager
def host(
    tmp: Path, scenario: Path, ports: dict[str, str], *extra: str, log: str = "session.mcap"
) -> Iterator[Proc]:
    """``orchard-hil run`` against the emulator's ports, with the JSON summary on stdout."""
    args = [
        *HOST,
        "run",
        "--config",
        str(scenario),
        "--port",
        ports["chassis"],
        "--gnss",
        ports["gnss serial"],
        "--log",
        str(tmp / log),
        "--json",
        *extra,
    ]
    proc = Proc(args, tmp)
    try:
        yield proc
    finally:
        proc.stop()


def in_process(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """``args`` (``HOST`` or ``EMULATOR`` and a command line that the program refuses) run by the entry
    point that process would run (``orchard_hil.cli.main``, ``emulator.__main__.run``) in this one,
    in ``cwd``: its exit code, stdout and stderr, as :func:`subprocess.run` would return them.

    For the further cases of a bad-input check whose first case runs in a real process: what a case
    adds is the program's own check, and the child's interpreter start-up and imports (most of a
    refused start's second or more) would only repeat. Only for refused starts: the signal handlers
    and logging a command installs are put back, nothing else it starts is stopped.
    """
    if args[:3] == HOST:
        from orchard_hil.cli import main as entry
    elif args[:3] == EMULATOR:
        from emulator.__main__ import run as entry
    else:
        raise ValueError(f"not a command of this project: {args[:3]}")
    out, err = io.StringIO(), io.StringIO()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    root = logging.getLogger()
    root_handlers, root_level = root.handlers[:], root.level
    code: int
    try:
        with contextlib.chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                entry(list(args[3:]))
                code = 0
            except SystemExit as stop:
                code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    finally:
        for s, handler in handlers.items():
            signal.signal(s, handler)
        root.handlers[:] = root_handlers
        root.setLevel(root_level)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


#: Linux capability numbers (linux/capability.h) that let root ignore file permission bits
CAP_DAC_OVERRIDE = 1
CAP_DAC_READ_SEARCH = 2
_CAPABILITY_VERSION_3 = 0x20080522  # capget/capset header version: two 32-bit words per set


def drop_permission_override_here() -> None:
    """Clear CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from this process's effective, permitted and
    inheritable sets (capset(2)): uid 0 then gets only the owner's bits of a file, like any user, from
    now on and in what it execs. For a forked child only (it cannot be undone)."""
    import ctypes

    class Header(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]

    class Data(ctypes.Structure):
        _fields_ = [
            ("effective", ctypes.c_uint32),
            ("permitted", ctypes.c_uint32),
            ("inheritable", ctypes.c_uint32),
        ]

    libc = ctypes.CDLL(None, use_errno=True)
    header, data = Header(_CAPABILITY_VERSION_3, 0), (Data * 2)()
    if libc.capget(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capget")
    mask = ~((1 << CAP_DAC_OVERRIDE) | (1 << CAP_DAC_READ_SEARCH)) & 0xFFFFFFFF
    data[0].effective &= mask
    data[0].permitted &= mask
    data[0].inheritable &= mask
    if libc.capset(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capset")


def in_process_without_permission_override(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """:func:`in_process` in a forked child of this process that obeys permission bits although it runs
    as root (:func:`drop_permission_override_here`): a refused start on a file it may not read or
    write, without another interpreter start-up (the child has this process's modules already). The
    child has exited when this returns."""
    import os
    import pickle
    import traceback

    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into the test
        code = 0
        try:
            os.close(read_end)
            try:
                drop_permission_override_here()
                reply: object = in_process(args, cwd)
            except BaseException:
                reply = traceback.format_exc()
            with os.fdopen(write_end, "wb") as out:
                out.write(pickle.dumps(reply))
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as pipe:
        data = pipe.read()
    _, status = os.waitpid(pid, 0)
    if not data:
        raise RuntimeError(f"the forked child sent nothing (wait status {status})")
    reply = pickle.loads(data)
    if isinstance(reply, str):
        raise RuntimeError(f"the forked child failed:\n{reply}")
    assert isinstance(reply, subprocess.CompletedProcess)
    return reply


#: TCP state of a listening socket in /proc/net/tcp
LISTEN = "0A"


def _ipv4(hex_addr: str) -> str:
    return socket.inet_ntop(socket.AF_INET, bytes.fromhex(hex_addr)[::-1])


def _ipv6(hex_addr: str) -> str:
    raw = bytes.fromhex(hex_addr)
    return socket.inet_ntop(socket.AF_INET6, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))


def listening_addresses(port: int) -> set[str]:
    """The local addresses of every listening TCP socket on ``port`` (IPv4 and IPv6)."""
    found = set()
    for name, parse in (("tcp", _ipv4), ("tcp6", _ipv6)):
        path = Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            addr, hex_port = fields[1].split(":")
            if fields[3] == LISTEN and int(hex_port, 16) == port:
                found.add(parse(addr))
    return found


def in_processes(calls: Mapping[str, tuple[Callable[..., T], Mapping[str, object]]]) -> dict[str, T]:
    """``{name: fn(**kwargs)}`` for independent, deterministic computations (seeded simulations), each
    in its own process, as many at once as this machine has cores: what each returns is what it would
    return in this process (pickled back), in up to half the wall time where a second core is free.

    The workers are forked: they start with this process's modules already imported. Spawned, each
    would first import numpy, scipy and filterpy again (2-3 s of CPU), and on a loaded machine that
    cost more than the second core gave back (4 seeded ci_short runs, medians of 3 side by side at
    load 6: serial 14.0 s, spawned 31.6 s, forked 13.5 s). A forked child runs only ``fn`` (no lock of
    this process's other threads is taken in it). The calls are submitted in the order given, so the
    longest first keeps the cores busy. Every worker has exited when this returns.
    """
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    workers = max(1, min(len(calls), os.cpu_count() or 1))
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {name: pool.submit(fn, **kwargs) for name, (fn, kwargs) in calls.items()}
        return {name: future.result() for name, future in futures.items()}


__all__ = [
    "CONFIGS",
    "EMULATOR",
    "HOST",
    "Proc",
    "drop_permission_override_here",
    "emulator",
    "host",
    "in_process",
    "in_process_without_permission_override",
    "in_processes",
    "listening_addresses",
    "signal",
]
