"""Replay on sessions written by ``orchard-hil simulate``: the report's tracking figures equal the
ones simulate computed in memory from the same run, before any logging."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from orchard_hil.log import read_session
from orchard_hil.replay import format_comparison, metric_values, report_session

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("sim")
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "from orchard_hil.cli import main; main()",
            "simulate",
            str(ROOT / "configs" / "paper_sine.toml"),
            "--compare",
            "reaching-laws",
            "--out",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=out,
    )
    assert proc.returncode == 0, proc.stderr
    return {run["controller"]: run for run in json.loads(proc.stdout)["runs"]}


RENAMED = {"cross_track_rms": "tracking_error_rms", "cross_track_max": "tracking_error_max"}


def test_report_matches_the_metrics_simulate_computed(simulated: dict) -> None:
    assert len(simulated) >= 4
    for name, run in simulated.items():
        report = report_session(read_session(run["mcap"]))
        assert not report.truncated and report.tracking is not None
        assert report.tracking.samples == run["ticks"], name
        for key, expected in run["metrics"].items():
            # the report names the RMS of the logged cross_track field tracking_error (its own
            # cross_track_rms is the distance to the path after the transient)
            got = report.tracking.metrics[RENAMED.get(key, key)]
            if expected is None:
                assert got is None, (name, key)
            else:  # the log's integer-ns clock moves t by at most an ulp or so
                assert got == pytest.approx(expected, rel=1e-9, abs=1e-12), (name, key)


def test_a_different_reaching_law_shows_in_the_comparison(simulated: dict) -> None:
    erl = report_session(read_session(simulated["ERL-TVITSMC"]["mcap"]))
    improved = report_session(read_session(simulated["Improved DPRL-TVITSMC"]["mcap"]))
    a, b = metric_values(erl), metric_values(improved)
    assert a["iae_position"] != b["iae_position"] and a["chatter_w"] != b["chatter_w"]
    table = format_comparison(erl, improved, labels=("ERL", "Improved DPRL"))
    row = next(line for line in table.splitlines() if line.startswith("iae_position"))
    assert f"{a['iae_position']:.4g}" in row and f"{b['iae_position']:.4g}" in row and "%" in row
