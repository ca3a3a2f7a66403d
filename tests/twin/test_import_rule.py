"""``orchard-hil run`` and everything it imports never import the emulator: the host runs unchanged
against real hardware. Checked in a fresh interpreter, so nothing the test session imported counts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

PROBE = """
import json, sys
import orchard_hil.run.main, orchard_hil.cli.run
print(json.dumps(sorted(m for m in sys.modules if m == "emulator" or m.startswith("emulator."))))
"""


def imported_emulator_modules(code: str) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_run_imports_no_emulator_module():
    assert imported_emulator_modules(PROBE) == []


def test_the_probe_sees_an_emulator_import():
    """The same probe after importing the closed-loop runner (which uses the emulator) finds it."""
    probe = PROBE.replace("orchard_hil.cli.run\n", "orchard_hil.cli.run, orchard_hil.twin.runner\n")
    assert probe != PROBE
    assert "emulator.world" in imported_emulator_modules(probe)
