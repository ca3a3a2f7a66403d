"""Fixtures shared across test folders."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]

# One hypothesis profile for the suite: no deadline per example. The machine the suite runs on is
# shared and stalls; a property's cost is not what these tests judge (benchmarks/ measure time).
settings.register_profile("orchard-hil", deadline=None)
settings.load_profile("orchard-hil")


@pytest.fixture(scope="session")
def ci_check_session(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """One real ``orchard-hil emulate --check configs/ci_short.toml`` (serial), run once per test
    session: the emulator and the host in their own processes, ~25 s. Several tests read its log
    (the check itself, replay's report, the bit-exact re-run) instead of each driving its own."""
    tmp = tmp_path_factory.mktemp("ci_check")
    log = tmp / "check-serial.mcap"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "orchard_hil",
            "emulate",
            "--check",
            str(ROOT / "configs" / "ci_short.toml"),
            "--link",
            "serial",
            "--log",
            str(log),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp,
    )
    return log, run


@dataclass(frozen=True)
class StoppedSession:
    """A real session ended by the operator: what the host returned and where its log is."""

    log: Path
    code: int
    summary: dict
    stderr: list[str]


@pytest.fixture(scope="session")
def operator_stop_session(tmp_path_factory) -> StoppedSession:
    """One real ``orchard-hil run`` against ``python3 -m emulator`` (configs/ci_short.toml, serial
    ptys), stopped with SIGINT once it has tracked a while (the log past 50 kB, ~2 s), once per test
    session. Read by the Ctrl-C test (tests/e2e/test_run_e2e.py) and by the tests that need a real
    session log to damage or re-run (tests/hardening/test_bad_input.py)."""
    from procs import CONFIGS, emulator, host

    tmp = tmp_path_factory.mktemp("operator_stop")
    scenario = CONFIGS / "ci_short.toml"
    log = tmp / "session.mcap"
    with emulator(tmp, scenario) as (_, ports), host(tmp, scenario, ports) as h:
        h.wait_for("-> tracking", 60)
        deadline = time.monotonic() + 30
        # the log grows while tracking (its writer may create the file a moment after the state line)
        while (log.stat().st_size if log.exists() else 0) <= 50_000:
            if time.monotonic() > deadline:
                raise TimeoutError("the session log did not grow while tracking")
            time.sleep(0.05)
        h.signal(signal.SIGINT)
        code = h.wait(30)
        summary = h.summary()
    return StoppedSession(log=log, code=code, summary=summary, stderr=list(h.err))
