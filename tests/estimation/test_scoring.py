"""The estimator scored against the emulator's truth (seeded World runs along the bypass path).

Issue 5's figures: position RMSE below the raw GNSS error, heading RMSE under 0.5 deg with HDT and
under 2 deg without, drift under 0.3 m after a 10 s GNSS outage at path speed (1 m/s, through the
first semicircle). ``python3 tests/estimation/estimator_scoring.py`` prints every figure.
"""

from __future__ import annotations

import math

import pytest
from estimator_scoring import RUNS, run  # pytest puts this directory on sys.path (no __init__.py)
from procs import in_processes


@pytest.fixture(scope="module")
def scores():
    """Every run of RUNS (independent and seeded), on the machine's cores at once."""
    return in_processes({name: (run, kwargs) for name, kwargs in RUNS.items()})


@pytest.mark.parametrize("name", list(RUNS))
def test_position_beats_raw_gnss(scores, name):
    s = scores[name]
    assert s.ticks > 4000  # 50 s at 100 Hz, less the start-up
    assert s.position_rmse < 0.5 * s.gnss_rmse, s.line(name)
    assert s.max_cross_track < 0.2, s.line(name)  # steering on the estimate kept the robot on the path


@pytest.mark.parametrize("name", list(RUNS))
def test_heading_rmse(scores, name):
    limit = 0.5 if RUNS[name]["heading"] else 2.0  # [deg]
    assert math.degrees(scores[name].heading_rmse) < limit, scores[name].line(name)


@pytest.mark.parametrize("name", [n for n, kw in RUNS.items() if "outage" in kw])
def test_outage_drift(scores, name):
    s = scores[name]
    assert s.outage_drift < 0.3, s.line(name)
    assert s.outage_sigma_xy > s.outage_drift / 3.0, "the reported sigma covers the drift"
