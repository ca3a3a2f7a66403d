"""``orchard-hil simulate`` as a user runs it: table, JSON, compare sets, MCAP logs, plots, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from procs import HOST, in_process

from orchard_hil.log import read_session

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", "from orchard_hil.cli import main; main()", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_one_controller_prints_the_table_and_writes_a_readable_log(tmp_path):
    res = cli("simulate", str(CONFIGS / "paper_sine.toml"), "--duration", "4", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == "paper_sine: 4 s at 100 Hz, plant RK4 step <= 0.001 s"
    assert "Improved DPRL-TVITSMC" in lines[1]
    for label in (
        "position IAE [m s]",
        "heading ITAE [rad s^2]",
        "settling s3 (0.01) [s]",
        "peak |w| [rad/s]",
        "chattering w (TV/s) [rad/s^2]",
    ):
        assert any(line.startswith(label) for line in lines), label
    log = tmp_path / "logs" / "paper_sine" / "improved-dprl-tvitsmc.mcap"
    assert f"log: {log.relative_to(tmp_path)}" in res.stderr
    session = read_session(log)
    for topic in (
        "/control/command",
        "/control/tracking",
        "/control/sliding",
        "/reference",
        "/truth",
        "/pose",
    ):
        assert session.count(topic) == 401, topic
    cols = session.columns("/control/sliding", ["s3", "theta_d"])
    assert len(cols["s3"]) == 401 and cols["s3"][0] == 0.0
    assert session.config is not None and session.config["controller"]["reaching_law"] == "improved_dprl"


def test_compare_reaching_laws_json_plots_and_determinism(tmp_path):
    args = (
        "simulate",
        str(CONFIGS / "paper_sine.toml"),
        "--compare",
        "reaching-laws",
        "--duration",
        "3",
        "--json",
        "--plot",
        "figs",
        "--out",
        "mcap",
    )
    first = cli(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    report = json.loads(first.stdout)
    names = [r["controller"] for r in report["runs"]]
    assert names == [
        "ERL-TVITSMC",
        "PRL-TVITSMC",
        "DPRL-TVITSMC",
        "Improved DPRL-TVITSMC",
        "Pure pursuit (RPP)",
    ]
    for run in report["runs"]:
        assert run["ticks"] == 301 and Path(tmp_path / run["mcap"]).is_file()
        assert run["metrics"]["iae_position"] > 0
    assert report["runs"][-1]["metrics"]["settling_s1"] is None
    pngs = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert pngs == [
        "paper_sine_dtheta_d.png",
        "paper_sine_errors.png",
        "paper_sine_sliding.png",
        "paper_sine_trajectory.png",
        "paper_sine_velocities.png",
    ]
    # the same runs again, to the last digit (the plots, drawn from them, are not drawn twice)
    again = cli(*args[:-4], *args[-2:], cwd=tmp_path)
    assert "--plot" not in again.args and again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["runs"] == report["runs"]


def test_compare_surfaces_at_another_rate_without_logs(tmp_path):
    res = cli(
        "simulate",
        str(CONFIGS / "paper_sine.toml"),
        "--compare",
        "surfaces",
        "--rate",
        "50",
        "--duration",
        "2",
        "--json",
        "--no-log",
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    runs = json.loads(res.stdout)["runs"]
    assert [r["controller"] for r in runs] == [
        "Improved DPRL-TVITSMC",
        "Improved DPRL-SMC",
        "Improved DPRL-ISMC",
        "Improved DPRL-ITSMC",
        "Pure pursuit (RPP)",
    ]
    assert all(r["rate_hz"] == 50.0 and r["ticks"] == 101 and r["mcap"] is None for r in runs)
    assert not (tmp_path / "logs").exists()


def test_builtin_default_runs_the_paper_sine(tmp_path):
    res = cli("simulate", "--duration", "1", "--no-log", "--controller", "PRL-TVITSMC", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("paper_sine: 1 s at 100 Hz") and "PRL-TVITSMC" in res.stdout


@pytest.mark.parametrize(
    "args,message",
    [
        (["missing.toml"], "error: missing.toml: no such config file"),
        (["bad.toml"], "error: controller.improved_dprl.a41: must be in (0, 1)"),
        (["--rate", "0", "--no-log"], "error: simulate.rate: must be in [1, 100000] [Hz], got 0"),
        (["--controller", "LQR", "--no-log"], "error: controller name: unknown 'LQR'"),
        (["typo.toml", "--no-log"], "error: simulate.rat: unknown key"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, args, message):
    """The first case in a real process, the others through the same entry point in this one."""
    (tmp_path / "bad.toml").write_text("[controller.improved_dprl]\na41 = [0.1, 0.1, 1.5]\n")
    (tmp_path / "typo.toml").write_text("[simulate]\nrat = 100\n[estimator]\nwhatever = 1\n")
    if args == ["missing.toml"]:
        res = cli("simulate", *args, cwd=tmp_path)
    else:
        res = in_process([*HOST, "simulate", *args], tmp_path)
    assert res.returncode == 2
    assert res.stderr.startswith(message), res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr


def test_help(tmp_path):
    res = cli("simulate", "--help", cwd=tmp_path)
    assert res.returncode == 0 and "--compare [reaching-laws|surfaces]" in res.stdout
