"""``orchard-hil replay`` as a user runs it: report, --json, --plot, --csv, bad files."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

from click.testing import CliRunner
from procs import HOST, in_process

from orchard_hil.cli.replay import replay
from orchard_hil.log import read_session
from orchard_hil.replay import report_json, report_session

PNG = b"\x89PNG\r\n\x1a\n"


def test_json_is_the_report(tracking_session: Path) -> None:
    result = CliRunner().invoke(replay, [str(tracking_session), "--json", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == json.loads(
        json.dumps(report_json(report_session(read_session(tracking_session))))
    )


def test_plots_are_written_headless(tracking_session: Path, tmp_path: Path) -> None:
    out = tmp_path / "plots"
    result = CliRunner().invoke(replay, [str(tracking_session), "--plot", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["commands.png", "errors.png", "loop_timing.png", "path.png", "sliding.png"]
    for p in out.iterdir():
        data = p.read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, p.name
    assert "wrote 5 figure(s)" in result.stderr


def test_csv_has_one_file_per_channel_with_the_logged_values(tracking_session: Path, tmp_path: Path) -> None:
    out = tmp_path / "csv"
    result = CliRunner().invoke(replay, [str(tracking_session), "--csv", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    session = read_session(tracking_session)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        t.strip("/").replace("/", "_") + ".csv" for t in session.channels
    )
    with open(out / "control_tracking.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    logged = session.messages("/control/tracking")
    assert len(rows) == len(logged) == 1150
    assert float(rows[100]["x_e"]) == logged[100].payload["x_e"]  # repr round trip: exact
    assert int(rows[100]["t_ns"]) == logged[100].t_ns
    with open(out / "pose.csv", newline="") as fh:
        pose = next(csv.DictReader(fh))
    assert {"pose.position.x", "pose.orientation.w", "timestamp.sec"} <= set(pose)


def test_a_cut_file_is_reported_with_a_note(tracking_session: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(tracking_session.read_bytes()[:60_000])
    result = CliRunner().invoke(replay, [str(cut), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "FILE CUT SHORT" in result.stdout and "was cut short" in result.stderr


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    (tmp_path / "notes.mcap").write_text("not a log\n")
    for target, message in (
        (tmp_path / "missing.mcap", "no such session log"),
        (tmp_path / "notes.mcap", "not an MCAP file"),
    ):
        if message.startswith("no such"):  # a real process; the other case through main in this one
            proc = subprocess.run(
                [sys.executable, "-c", "from orchard_hil.cli import main; main()", "replay", str(target)],
                capture_output=True,
                text=True,
                timeout=60,
            )
        else:
            proc = in_process([*HOST, "replay", str(target)], tmp_path)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.strip() == f"error: {target}: {message}"


def test_progress_bar_on_request(tracking_session: Path) -> None:
    result = CliRunner().invoke(replay, [str(tracking_session), "--progress"])
    assert result.exit_code == 0, result.output
    assert "scanning" in result.stderr and "reading" in result.stderr
    quiet = CliRunner().invoke(replay, [str(tracking_session), "--no-progress"])
    assert "scanning" not in quiet.stderr
