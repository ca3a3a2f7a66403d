"""Shared parts of the hardening tests: the end-to-end process helpers, a pty "cable" that can be
unplugged or can rewrite what passes through it, and a way to make root obey permission bits.

The process helpers are ``tests/e2e/procs.py`` (imported, not copied: pytest's ``pythonpath`` in
pyproject.toml holds its directory).
"""

from __future__ import annotations

import ctypes
import os
import select
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from protocols.link import BytePty, serve_pty_bytes
from protocols.link.streams import write_bounded

#: Linux capability numbers (linux/capability.h) that let root ignore file permission bits
CAP_DAC_OVERRIDE = 1
CAP_DAC_READ_SEARCH = 2
PR_CAPBSET_DROP = 24  # prctl option (linux/prctl.h)


def drop_permission_override() -> None:
    """``preexec_fn`` for a child that must obey permission bits although it runs as root.

    Drops CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from the bounding set before exec, so the
    exec'd program never has them: uid 0 then gets only the owner's bits of a file, like any user
    (chmod 000 -> EACCES). Running the child as ``nobody`` is not possible here: the interpreter
    lives under /root (mode 700).
    """
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def permission_bits_enforced() -> bool:
    """Whether a child started with :func:`drop_permission_override` really gets EACCES."""
    with tempfile.NamedTemporaryFile() as f:
        os.chmod(f.name, 0)
        try:
            r = subprocess.run(
                [sys.executable, "-c", f"open({f.name!r}).close()"],
                preexec_fn=drop_permission_override,
                capture_output=True,
                timeout=30,
            )
        except (OSError, subprocess.SubprocessError):
            return False
        return r.returncode != 0 and b"PermissionError" in r.stderr


@pytest.fixture(scope="session")
def without_permission_override():
    """The ``preexec_fn`` that makes a root child obey permission bits; skips where it cannot."""
    if not permission_bits_enforced():
        pytest.skip("cannot drop CAP_DAC_OVERRIDE here: a root child would ignore permission bits")
    return drop_permission_override


def forked_permission_bits_enforced() -> bool:
    """Whether :func:`procs.in_process_without_permission_override` really gets EACCES: the host's
    ``config`` command in such a child refuses a config with mode 000."""
    from procs import HOST, in_process_without_permission_override

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "locked.toml"
        path.write_text("[loop]\nrate_hz = 100.0\n")
        os.chmod(path, 0)
        try:
            r = in_process_without_permission_override([*HOST, "config", str(path)], Path(tmp))
        except (OSError, RuntimeError):
            return False
        return r.returncode == 2 and "locked.toml" in r.stderr


@pytest.fixture(scope="session")
def in_process_without_override():
    """:func:`procs.in_process_without_permission_override` (a forked child of the test's process that
    obeys permission bits), for the further cases of a check whose first case runs in a real process
    started with :func:`drop_permission_override`; skips where it cannot drop the capability."""
    from procs import in_process_without_permission_override

    if not forked_permission_bits_enforced():
        pytest.skip("cannot drop CAP_DAC_OVERRIDE in a forked child here")
    return in_process_without_permission_override


class PtyCable:
    """A serial cable between a port the emulator serves and the host, made of a pty pair.

    The host opens ``name``, a udev-style symlink to a fresh raw pty; a thread forwards bytes both
    ways between that pty and ``upstream`` (the emulator's pty path). :meth:`unplug` closes the
    host's pty and removes the name (a USB adapter pulled out: the host's fd fails, the device node
    is gone); :meth:`replug` makes a new pty and the name again. ``edit(line) -> line`` rewrites each
    upstream -> host line (NMEA sentences end in LF); without it bytes pass as they come.
    """

    def __init__(self, upstream: str, name: Path, edit: Callable[[bytes], bytes] | None = None) -> None:
        self.name = Path(name)
        self.edit = edit
        self.bytes_up = 0  # host -> upstream
        self.bytes_down = 0  # upstream -> host
        self.upstream_gone = False
        self._up = os.open(upstream, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self._lock = threading.Lock()
        self._host: BytePty | None = None
        self._stop = threading.Event()
        self.replug()
        self._thread = threading.Thread(target=self._run, name=f"pty-cable {name}", daemon=True)
        self._thread.start()

    def replug(self) -> None:
        """A new pty for the host behind ``name`` (the adapter plugged in again)."""
        host = serve_pty_bytes(write_timeout=0.01)
        os.symlink(host.path, self.name)
        with self._lock:
            self._host = host

    def unplug(self) -> None:
        """Close the host's pty and remove ``name``: the host's reads and writes fail from now."""
        with self._lock:
            host, self._host = self._host, None
        if self.name.is_symlink():
            self.name.unlink()
        if host is not None:
            host.close()

    def _read_upstream(self) -> bytes:
        try:
            ready, _, _ = select.select([self._up], [], [], 0.002)
            return os.read(self._up, 65536) if ready else b""
        except BlockingIOError:
            return b""
        except OSError:  # the emulator's side of its pty closed (it died)
            self.upstream_gone = True
            return b""

    def _run(self) -> None:
        pending = b""
        while not self._stop.is_set():
            if self.upstream_gone:
                self._stop.wait(0.002)
                data = b""
            else:
                data = self._read_upstream()
            down = data
            if data and self.edit is not None:
                pending += data
                *lines, pending = pending.split(b"\n")
                down = b"".join(self.edit(line + b"\n") for line in lines)
            up = b""
            with self._lock:
                host = self._host
                if host is not None:
                    if down:
                        self.bytes_down += host.write(down)
                    try:
                        up = host.read_available()
                    except Exception:  # its pty failed: unplug() is closing it
                        up = b""
            if up and not self.upstream_gone:
                try:
                    self.bytes_up += write_bounded(self._up, up, 0.01)
                except Exception:
                    self.upstream_gone = True

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.unplug()
        os.close(self._up)


def _cables() -> Iterator[Callable[..., PtyCable]]:
    made: list[PtyCable] = []

    def make(upstream: str, name: Path, edit: Callable[[bytes], bytes] | None = None) -> PtyCable:
        cable = PtyCable(upstream, name, edit)
        made.append(cable)
        return cable

    try:
        yield make
    finally:
        for cable in made:
            cable.close()


@pytest.fixture
def cable_factory() -> Iterator[Callable[..., PtyCable]]:
    """Make :class:`PtyCable` objects; every one is closed when the test ends."""
    yield from _cables()


@pytest.fixture(scope="module")
def module_cable_factory() -> Iterator[Callable[..., PtyCable]]:
    """:func:`cable_factory` for a module's shared session: every cable is closed after the module."""
    yield from _cables()
