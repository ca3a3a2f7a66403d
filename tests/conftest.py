"""Fixtures shared across test folders."""

from __future__ import annotations

import subprocess
import sys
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
