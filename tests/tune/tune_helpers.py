"""A tiny tuning problem (one 3 m row, one seed: a second or two per trial) and the CLI runner."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

TINY_TUNE = """
[tune]
trials = 3
startup_trials = 2
seeds = [1]
holdout_seeds = [11]
transient = 1.0
tail = 1.5
heartbeat = 1.0

[tune.pruner]
startup_trials = 2

[tune.space]
boundary_layer = { low = 0.1, high = 1.0, log = true }
"channels.k[0,1]" = { low = 0.5, high = 3.0, log = true }
"""


def tiny_text(tune: str = TINY_TUNE) -> str:
    """configs/ci_short.toml cut to one 3 m row, with ``tune`` appended."""
    text = (ROOT / "configs" / "ci_short.toml").read_text()
    text = text.replace("rows = 2\n", "rows = 1\n").replace("row_length = 6.0 ", "row_length = 3.0 ")
    assert "rows = 1\n" in text and "row_length = 3.0 " in text
    return text + tune


def run_tune(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "orchard_hil", "tune", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
    )
