"""Replay on a session the real host wrote against the emulator, in separate processes over ptys.

``python3 -m emulator`` serves the chassis and GNSS ports; ``orchard-hil run`` tracks the CI scenario
against them and writes the session log; the report's figures are then checked against figures
computed here from the logged channels with the plain mcap reader.
"""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from orchard_hil.log import read_session
from orchard_hil.replay import format_report, report_session

pytest.importorskip("orchard_hil.run.session", reason="the run loop is not installed in this tree")

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "ci_short.toml"
CLI = [sys.executable, "-c", "from orchard_hil.cli import main; main()"]


def _lines(proc: subprocess.Popen, out: queue.Queue) -> None:
    for line in proc.stdout:
        out.put(line.strip())


@pytest.fixture(scope="module")
def emulated_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("e2e")
    emu = subprocess.Popen([sys.executable, "-m", "emulator", "--config", str(SCENARIO), "--duration", "120"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=tmp)
    try:
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=_lines, args=(emu, lines), daemon=True).start()
        ports = {}
        while "ready" not in ports:
            line = lines.get(timeout=60)
            key, _, value = line.partition(": ")
            ports[key if value else line] = value
        log = tmp / "session.mcap"
        run = subprocess.run([*CLI, "run", "--config", str(SCENARIO), "--port", ports["chassis serial"],
                              "--gnss", ports["gnss serial"], "--log", str(log), "-q"],
                             capture_output=True, text=True, timeout=180, cwd=tmp)
        # the run may end stopped or, if the estimate degrades on a stalled machine, in a fault:
        # either way it must end cleanly and leave a whole log, which is what is replayed here
        assert "Traceback" not in run.stderr, run.stderr
        assert log.exists(), run.stderr
        return log
    finally:
        emu.send_signal(signal.SIGTERM)
        try:
            emu.wait(timeout=30)
        except subprocess.TimeoutExpired:
            emu.kill()
            emu.wait(timeout=30)


@pytest.mark.e2e
@pytest.mark.realtime
def test_report_on_a_run_against_the_emulator(emulated_session: Path, independent, tracking_matches) -> None:
    session = read_session(emulated_session)
    report = report_session(session)
    assert not report.truncated and report.bad_chunks == 0
    for topic in ("/control/command", "/chassis/odometry", "/chassis/imu", "/chassis/status", "/loop/timing",
                  "/link/counters", "/supervisor/state", "/raw/chassis/rx", "/raw/chassis/tx", "/raw/gnss/rx",
                  "/tick/inputs", "/estimate/quality"):
        assert report.channels.get(topic, 0) > 0, topic
    if report.channels.get("/control/tracking"):
        for topic in ("/pose", "/gnss/fix", "/tf", "/path/reference", "/control/sliding", "/reference"):
            assert report.channels.get(topic, 0) > 0, topic
        tracking_matches(report, independent.tracking(emulated_session))
    else:
        assert report.tracking is None
    timing = [p for _, p in independent.logged(emulated_session, "/loop/timing")]
    assert report.loop.ticks == len(timing) and report.loop.nominal_from == "config"
    assert (report.loop.overruns, report.loop.skipped) == (timing[-1]["overruns"], timing[-1]["skipped"])
    last = independent.logged(emulated_session, "/link/counters")[-1][1]
    assert (report.link.frames_in, report.link.frames_out) == (last["frames_in"], last["frames_out"])
    states = [p["state"] for _, p in independent.logged(emulated_session, "/supervisor/state")]
    assert [s for _, s, _ in report.transitions] == states and states[-1] in ("stopped", "fault")
    assert "tracking" in format_report(report)
