"""``orchard-hil replay --rerun`` on a session the real host logged against the emulator."""

from __future__ import annotations

import json
import subprocess

import pytest
from procs import CONFIGS, HOST

from orchard_hil.log import read_session
from orchard_hil.replay import compare_commands

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

SCENARIO = CONFIGS / "ci_short.toml"


@pytest.fixture(scope="module")
def session(ci_check_session):
    log, _ = ci_check_session  # a real emulate --check run, shared with other tests
    assert log.exists()
    return log


def test_rerun_with_the_logged_config_is_bit_exact(session, tmp_path):
    out = tmp_path / "again.mcap"
    run = subprocess.run(
        [*HOST, "replay", str(session), "--rerun", "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr + run.stdout[-2000:]
    result = json.loads(run.stdout)
    assert result["identical"] and result["ticks"] == read_session(session).count("/tick/inputs")
    comparison = compare_commands(read_session(session), read_session(out))
    assert comparison.identical and comparison.count_a == comparison.count_b > 1000


def test_rerun_with_another_reaching_law_changes_the_commands_and_says_open_loop(session, tmp_path):
    other = tmp_path / "erl.toml"
    other.write_text(SCENARIO.read_text().replace('reaching_law = "improved_dprl"', 'reaching_law = "erl"'))
    out = tmp_path / "erl.mcap"
    run = subprocess.run(
        [*HOST, "replay", str(session), "--rerun", "--config", str(other), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert "commands differ" in run.stdout
    # open loop: what would have been commanded, never tracking metrics as if the robot had moved
    assert "open loop" in run.stdout and "chatter_w" in run.stdout
    assert "iae_position" not in run.stdout and "cross_track" not in run.stdout
    a = read_session(session)
    b = read_session(out)
    sa = [m.payload["s3"] for m in a.iter_messages("/control/sliding")]
    sb = [m.payload["s3"] for m in b.iter_messages("/control/sliding")]
    assert len(sa) == len(sb) and sa != sb


def test_rerun_refuses_a_session_without_tick_inputs(tmp_path):
    from orchard_hil.log import SessionLog

    path = tmp_path / "bare.mcap"
    with SessionLog(path) as log:
        log.write("/events", 1, {"level": "info", "text": "nothing"})
    run = subprocess.run([*HOST, "replay", str(path), "--rerun"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stderr.startswith("error: ") and "Traceback" not in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
