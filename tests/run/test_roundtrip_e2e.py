"""Delay compensation end to end: ``orchard-hil emulate --check`` with the emulator's ``--latency``
(every chassis frame that much later, each way), the emulator and the host in their own processes,
over a pty (serial) and an emulated slcan adapter (CAN). The seed sweep is benchmarks/latency_study.py.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchard_hil.log import read_session
from orchard_hil.run.roundtrip import AGE_RESOLUTION
from protocols.messages import known_command_age

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[2]
LATENCY = 0.05  # [s] each way
PERIOD = 0.01  # [s] h, the host's tick (configs/ci_short.toml [loop] rate_hz = 100)
EMULATOR_TICK = 0.002  # [s] T_e, the emulator's tick ([emulator.server] tick_rate = 500 Hz)
MEASURED = '\n[controller.delay]\nmode = "measured"\nactuator_time_constant = 0.08\n'
FIGURE = re.compile(r"^(?:ok  |FAIL) (.+?)\s{2,}(\S+)", re.M)


def scenario(tmp: Path, name: str, rows: int) -> Path:
    """ci_short with compensation on, its rows 3 m long: ``rows`` 2 keeps the headland turn (about
    13 s of driving, all of the turn and the second row after the 4 s transient, where the latency
    tells), 1 is a single row (enough Status messages for the round trip, a short run)."""
    text = (ROOT / "configs" / "ci_short.toml").read_text()
    for old, new in (("rows = 2", f"rows = {rows}"), ("row_length = 6.0", "row_length = 3.0")):
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp / name
    path.write_text(text + MEASURED)
    return path


def check(tmp: Path, path: Path, link: str, *emulator_args: str) -> tuple[subprocess.CompletedProcess, Path]:
    log = tmp / f"{path.stem}-{link}.mcap"
    cmd = [sys.executable, "-m", "orchard_hil", "emulate", "--check", str(path), "--link", link]
    cmd += ["--latency", str(LATENCY), "--seed", "3", "--log", str(log), *emulator_args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp), log


def figures(stdout: str) -> dict[str, float]:
    out = {}
    for name, value in FIGURE.findall(stdout):
        try:
            out[name.strip()] = float(value)
        except ValueError:
            pass
    return out


def round_trip(log: Path) -> tuple[float, float]:
    """The median [s] of all the run's round-trip samples, and the median time [s] from a tick to its
    first write on the chassis link (c of docs/CONTROL_LAW.md Eq. D18: the tick's computing before
    it sends). All samples: the window's median at the end of a run is that of its last 2 s, a few
    stalls there (each lengthens the samples it delays) move it; the whole run's median is the same
    quantity measured over ten times the samples."""
    session = read_session(log)
    samples = [m.payload["round_trip"] for m in session.iter_messages("/link/round_trip")]
    assert len(samples) >= 40, "too few round trips measured"
    ticks = np.array([m.t_ns for m in session.iter_messages("/loop/timing")])
    writes = np.array([m.t_ns for m in session.iter_messages("/raw/chassis/tx")])
    k = np.searchsorted(writes, ticks)
    sent = k < len(writes)
    return float(np.median(samples)), float(np.median(writes[k[sent]] - ticks[sent])) / 1e9


def assert_round_trip_as_derived(log: Path) -> None:
    """Eq. (D20): with the chassis' command age (Eq. D19) the median of the samples is the two
    latencies, the host's computing before it sends, and four waits of under one emulator tick each
    (the emulator taking the frame in, releasing it after the latency, the Status' step and its
    release after the latency; the host reader's wake-up is within them), within the age's rounding;
    and within the issue's 5 ms of 2L + T_e."""
    median, compute = round_trip(log)  # (echoes left unmatched by stalls are counted, not bounded)
    centre = 2 * LATENCY + compute
    low, high = centre - 0.5 * AGE_RESOLUTION, centre + 4 * EMULATOR_TICK + 0.5 * AGE_RESOLUTION
    assert low <= median <= high, (median, compute)
    assert abs(median - (2 * LATENCY + EMULATOR_TICK)) <= 0.005, (median, compute)
    status = [s for m in read_session(log).iter_messages("/tick/inputs") for s in m.payload["status"]]
    enabled = [s["command_age"] for s in status if s["mode"] == 1]  # (none known before the first)
    known = sum(known_command_age(a) is not None for a in enabled)
    assert enabled and known >= 0.9 * len(enabled), "the age is not known"


def test_50_ms_each_way_tracks_as_without_latency(tmp_path, ci_check_session):
    """Serial, ci_short with 3 m rows (the headland turn whole, a larger share of the scored run than
    in the shipped scenario): the true heading error RMS at most 0.1 rad, the true cross-track RMS at
    most twice today's figure without latency (the shared run of the shipped scenario, compensation
    off), and the measured round trip where Eq. (D18) puts it; one run for all three."""
    _, base = ci_check_session
    assert base.returncode == 0, base.stdout + base.stderr
    base_xte = figures(base.stdout)["true cross-track RMS [m]"]
    run, log = check(tmp_path, scenario(tmp_path, "half_measured.toml", rows=2), "serial")
    got = figures(run.stdout)
    assert run.returncode == 0, run.stdout + run.stderr
    assert got["true heading error RMS [rad]"] <= 0.1, run.stdout
    assert got["true cross-track RMS [m]"] <= 2 * base_xte, (run.stdout, base_xte)
    assert_round_trip_as_derived(log)


def test_the_round_trip_over_can_is_measured_too_after_a_lost_enable(tmp_path):
    """Over CAN, with the host's first ENABLE lost on the wire (the emulator's ``--lose-enables 1``):
    the chassis enables on the retry 0.25 s later, which the counter echo cannot tell from a round
    trip 0.25 s longer (Eq. D12 would anchor a lap or two too old, 0.165 or 0.325 s too long, for
    the whole session). The host times a Version request instead (Eq. D12a) and the round trip is
    where Eq. (D20) puts it, as without the loss."""
    path = scenario(tmp_path, "short_measured.toml", rows=1)
    run, log = check(tmp_path, path, "can", "--lose-enables", "1")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "fault_enables_lost=1" in run.stdout + run.stderr
    session = read_session(log)
    events = [m.payload["text"] for m in session.iter_messages("/events")]
    anchored = [e for e in events if "anchored by a timed Version request" in e]
    assert len(anchored) == 1, events
    prior = float(re.findall(r"request, ([0-9.]+) ms", anchored[0])[0]) * 1e-3
    assert abs(prior - (2 * LATENCY + EMULATOR_TICK)) <= 0.01, anchored  # the Version's own round trip
    assert not any("mid-run" in e for e in events), events  # its answer is not an unasked-for Version
    assert_round_trip_as_derived(log)
