"""``orchard-hil emulate --check``: the CI job itself, over a pty and over CAN (emulated slcan)."""

from __future__ import annotations

import subprocess

import pytest
from procs import CONFIGS, HOST

from orchard_hil.log import read_session

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

#: every channel the run issue asks the session log to hold
CHANNELS = {
    "/pose": "foxglove.PoseInFrame",
    "/gnss/fix": "foxglove.LocationFix",
    "/tf": "foxglove.FrameTransform",
    "/path/reference": "foxglove.PosesInFrame",
    "/path/driven": "foxglove.PosesInFrame",
    "/control/command": "",
    "/chassis/odometry": "",
    "/chassis/imu": "",
    "/chassis/status": "",
    "/control/tracking": "",
    "/control/sliding": "",
    "/loop/timing": "",
    "/link/counters": "",
    "/supervisor/state": "",
    "/raw/chassis/rx": "",
    "/raw/chassis/tx": "",
    "/raw/gnss/rx": "",
    "/tick/inputs": "",
    "/estimate/quality": "",
}


@pytest.mark.parametrize("link", ["serial", "can"])
def test_check_passes_and_the_log_holds_every_channel(tmp_path, link, request):
    if link == "serial":  # the shared run (tests/conftest.py), also read by the replay tests
        log, run = request.getfixturevalue("ci_check_session")
    else:
        log = tmp_path / f"check-{link}.mcap"
        run = subprocess.run(
            [*HOST, "emulate", "--check", str(CONFIGS / "ci_short.toml"), "--link", link, "--log", str(log)],
            capture_output=True,
            text=True,
            timeout=240,
            cwd=tmp_path,
        )
    assert "Traceback" not in run.stderr + run.stdout
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "check passed" in run.stdout
    session = read_session(log)
    assert not session.truncated
    for topic, schema in CHANNELS.items():
        assert session.count(topic) > 0, f"{topic} missing"
        if schema:
            assert session.channels[topic].schema_name == schema
    meta = session.metadata
    assert session.config is not None and session.config["trajectory"]["kind"] == "bypass"
    assert any("fingerprint" in str(v) for v in meta.values())
    assert session.count("/chassis/odometry") > 1000
