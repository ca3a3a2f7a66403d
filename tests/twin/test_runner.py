"""The closed-loop runner: deterministic per seed, the same commands with and without a session log,
and the log it writes is one ``orchard-hil replay`` reads like a live one."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from orchard_hil.log.reader import read_session
from orchard_hil.run.supervisor import State
from orchard_hil.twin import RunOptions, TwinError, closed_loop, load, with_seed

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    host, emu = load("ci_short.toml")
    path = tmp_path_factory.mktemp("twin") / "session.mcap"
    run = closed_loop(host, emu, RunOptions(duration=8.0, log_path=path, start_unix_ns=1_700_000_000 * 10**9))
    return run, path


def test_same_seed_same_run_other_seed_other_run():
    host, emu = load("ci_short.toml")
    a = closed_loop(host, emu, duration=4.0)
    b = closed_loop(host, emu, duration=4.0)
    c = closed_loop(host, with_seed(emu, emu.seed + 1), duration=4.0)
    assert a.commands == b.commands and a.truth == b.truth
    assert a.commands != c.commands


def test_logged_run_sends_what_the_fast_run_sends(logged):
    run, _ = logged
    host, emu = load("ci_short.toml")
    fast = closed_loop(host, emu, duration=8.0)
    n = len(fast.outputs)
    assert n == 800 and len(run.outputs) >= n
    assert run.commands[:n] == fast.commands
    assert [i.to_json() for i in run.inputs[:n]] == [i.to_json() for i in fast.inputs]


def test_the_log_holds_the_live_records_at_simulated_times(logged):
    run, path = logged
    session = read_session(path)
    topics = set(session.channels)
    for topic in (
        "/tick/inputs",
        "/control/command",
        "/control/tracking",
        "/chassis/odometry",
        "/chassis/imu",
        "/chassis/status",
        "/raw/chassis/rx",
        "/raw/chassis/tx",
        "/gnss/fix",
        "/pose",
        "/loop/timing",
        "/events",
    ):
        assert topic in topics, topic
    inputs = session.messages("/tick/inputs")
    t0 = 1_700_000_000 * 10**9
    first = inputs[0]
    assert first.t_ns == t0 + round(first.payload["t"] * 1e9)
    assert math.isclose(inputs[-1].payload["t"], run.inputs[-1].t)
    assert session.metadata["chassis"]["port"] == "simulated"
    assert "resolved" in session.metadata["config"]


def test_replay_reruns_the_log_bit_for_bit(logged, tmp_path):
    _, path = logged
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "orchard_hil",
            "replay",
            str(path),
            "--rerun",
            "--out",
            str(tmp_path / "re.mcap"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "identical bit for bit" in out.stdout


def test_the_time_cap_ends_a_logged_run_at_rest(logged):
    run, _ = logged
    assert run.final_state is not State.FAULT
    assert run.outputs[-1].v == 0.0 or run.outputs[-1].state is not State.TRACKING


def test_bad_options_are_one_line_errors():
    with pytest.raises(TwinError, match="duration"):
        RunOptions(duration=math.nan)
    with pytest.raises(TwinError, match="command_delay"):
        RunOptions(duration=1.0, command_delay=-1)


def test_tracking_start_hook_and_the_session_timing_continued_from_its_tracking_tick():
    """The twin's host timing jumps to the logged session's tracking tick when the twin starts tracking,
    so the session's stalls fall at the same trajectory time; on_tracking fires once, at that tick."""
    host, emu = load("ci_short.toml")
    period = 1.0 / host.loop.rate_hz
    periods = [period] * 400
    session_tracking_tick = 200
    periods[session_tracking_tick + 3] = 5 * period  # a stall three ticks into the session's tracking
    started: list[float] = []
    run = closed_loop(
        host,
        emu,
        RunOptions(
            duration=3.0,
            tick_periods=periods,
            tracking_tick=session_tracking_tick,
            on_tracking=started.append,
        ),
    )
    first = next(i for i, o in enumerate(run.outputs) if o.state is State.TRACKING)
    assert started == [pytest.approx(run.inputs[first].t)]
    assert first != session_tracking_tick  # the twin starts at its own time ...
    dts = [i.dt for i in run.inputs[first + 1 : first + 6]]
    assert dts == pytest.approx([period, period, 5 * period, period, period])  # ... the stall follows it
