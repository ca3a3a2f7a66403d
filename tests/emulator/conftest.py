"""Start ``python3 -m emulator`` as a separate process, as a host would, and always stop it."""

from __future__ import annotations

import contextlib
import os
import queue
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

START_TIMEOUT = 30.0  # [s] generous: imports on a loaded machine


@dataclass
class Emulator:
    process: subprocess.Popen[str]
    ports: dict[str, str]
    stderr_path: Path

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    @property
    def stderr(self) -> str:
        return self.stderr_path.read_text()


def read_lines(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line.rstrip("\n"))
    lines.put(None)


@contextlib.contextmanager
def started(
    command: list[str], tmp_path: Path
) -> Iterator[tuple[subprocess.Popen[str], dict[str, str], queue.Queue]]:
    """Run ``command`` (which prints port lines then ``ready``); yield once it is ready."""
    stderr_path = tmp_path / f"stderr-{len(list(tmp_path.glob('stderr-*')))}.txt"
    with stderr_path.open("w") as err:
        process = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(target=read_lines, args=(process.stdout, lines), daemon=True)
    reader.start()
    try:
        ports: dict[str, str] = {}
        while True:
            line = lines.get(timeout=START_TIMEOUT)
            assert line is not None, f"exited before ready: {stderr_path.read_text()}"
            if line == "ready":
                break
            name, _, port = line.partition(": ")
            ports[name] = port
        yield process, ports, lines
    finally:
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        reader.join(10)  # the pipe ends with the process
        assert process.stdout is not None
        process.stdout.close()


@contextlib.contextmanager
def emulator(tmp_path: Path, *args: str) -> Iterator[Emulator]:
    """``python3 -m emulator ARGS`` running, its ports known; stopped (kill if need be) on exit."""
    with started([sys.executable, "-m", "emulator", *args], tmp_path) as (process, ports, _):
        yield Emulator(process, ports, sorted(tmp_path.glob("stderr-*"))[-1])


@pytest.fixture
def run_emulator(tmp_path: Path):
    """``with run_emulator("--duration", "30") as emu:`` -- the emulator as a host sees it."""
    return lambda *args: emulator(tmp_path, *args)


@pytest.fixture
def run_command(tmp_path: Path):
    """``with run_command([...]) as (process, ports, lines):`` -- any command that prints port lines."""
    return lambda command: started(command, tmp_path)
