"""A host whose key the chassis does not accept, end to end: ``orchard-hil emulate --check`` with the
chassis verifying ``[emulator.firmware] key_file`` (SPEC.md 4.3) and the host signing with another key.

The chassis drops every host frame (the Version request among them) and latches AUTH in its Status;
the host must not report a wiring fault ("wrong port, wrong baud rate") but say that the chassis
refuses its frames, in one line, exit 2, without ever enabling the chassis. The same text is what a
start timeout and the ``/events`` channel name when the bit latches later (tests/run/test_tick_auth.py).

Real parts only: the CLI and the emulator as processes, ptys, the keys as files.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from procs import CONFIGS

from orchard_hil.log.reader import read_session
from orchard_hil.run.tick import AUTH_NOTE
from protocols.signing import SigningKey
from protocols.signing_vectors import OTHER_KEY, TEST_KEY

pytestmark = pytest.mark.realtime


def _key_file(path: Path, key: SigningKey) -> Path:
    path.write_text(key.secret.hex() + "\n")
    path.chmod(0o600)
    return path


def test_a_host_signing_with_the_wrong_key_is_told_the_chassis_refuses_its_frames(tmp_path):
    chassis_key = _key_file(tmp_path / "chassis.key", TEST_KEY)
    host_key = _key_file(tmp_path / "host.key", OTHER_KEY)
    scenario = tmp_path / "wrong_key.toml"
    scenario.write_text(
        (CONFIGS / "ci_short.toml").read_text()
        + f'\n[link]\nkey_file = "{host_key}"\nkey_id = 2\n'
        + "\n[supervisor]\nstart_timeout = 3.0\n"
        + f'\n[emulator.firmware]\nkey_file = "{chassis_key}"\nkey_id = 2\n'
    )
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "orchard_hil",
            "emulate",
            "--check",
            str(scenario),
            "--log",
            str(tmp_path / "s.mcap"),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )
    assert run.returncode == 2, run.stdout + run.stderr
    errors = [line for line in (run.stdout + run.stderr).splitlines() if line.startswith("error: ")]
    assert errors and AUTH_NOTE in errors[0] and "wrong port" not in errors[0], errors
    assert "Traceback" not in run.stderr
    emulator_line = next(line for line in run.stderr.splitlines() if line.startswith("emulator: ran"))
    counts = {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", emulator_line)}
    # every Version request the host sent was refused as signed with a key the chassis does not hold
    assert counts.get("auth_bad_signature", 0) >= 1 and counts.get("auth_unsigned", 0) == 0, emulator_line
    assert counts.get("firmware_auth_rejected") == counts["auth_bad_signature"], emulator_line
    truth = [m.payload for m in read_session(tmp_path / "s.truth.mcap").iter_messages("/truth")]
    assert truth and all(t["v_left"] == 0.0 and t["v_right"] == 0.0 for t in truth)  # never driven
