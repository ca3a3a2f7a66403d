"""``orchard-hil tune`` end to end in its own process: a tiny study in real SQLite storage, the tuned
config it writes, the report; and bad input (one line, exit 2, nothing written)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import optuna
import pytest
from procs import HOST, in_process
from tune_helpers import ROOT, TINY_TUNE, run_tune, tiny_text

from orchard_hil.config import load_host_config


@pytest.mark.e2e
def test_tiny_study_writes_a_loadable_tuned_config_and_a_report(tiny_config, tmp_path):
    db, out, report = tmp_path / "t.db", tmp_path / "tuned.toml", tmp_path / "report"
    run = run_tune(
        str(tiny_config),
        "--storage",
        f"sqlite:///{db}",
        "--study",
        "tiny",
        "--out",
        str(out),
        "--report",
        str(report),
        "--compare",
        str(ROOT / "configs" / "paper_sine.toml"),
        "--json",
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["trials"]["finished"] == 3
    study = optuna.load_study(study_name="tiny", storage=f"sqlite:///{db}")
    assert len([t for t in study.trials if t.state.is_finished()]) == 3
    first = study.trials[0]
    assert first.user_attrs["start"] and first.params == {"boundary_layer": 0.5, "channels.k[0,1]": 1.0}

    best = result["best"]
    tuned, _ = load_host_config(out)  # the tuned file loads as a host config, [tune] included
    assert tuned.controller.boundary_layer == best["params"]["boundary_layer"]
    k = best["params"]["channels.k[0,1]"]
    assert tuned.controller.channels.k == (k, k, 3.0)
    text = out.read_text()
    assert "# tuned: study tiny trial" in text and "[tune.space]" in text
    check = subprocess.run(
        [sys.executable, "-m", "orchard_hil", "config", str(out)], capture_output=True, text=True
    )
    assert check.returncode == 0, check.stderr

    held = result["holdout"]
    assert held["seeds"] == [11] and set(held["configs"]) == {"start", "tuned", "paper_sine"}
    for column in held["configs"].values():
        assert math.isfinite(column["figures"]["cross_track_rms"]) and column["failed"] == ""
    names = {p.name for p in report.iterdir()}
    assert {"history.png", "pareto.png", "holdout.png", "report.json"} <= names
    assert json.loads((report / "report.json").read_text())["study"] == "tiny"


BAD_CHASSIS = "[emulator.chassis]\nmotor_time_constant = -0.1\n"

#: case -> (how the config's [tune] table changes, extra options, the start of the one error line)
BAD = {
    "unknown space key": (
        ("boundary_layer = {", "boundray_layer = {"),
        [],
        "error: tune.space.boundray_layer: unknown key 'boundray_layer' in [controller]",
    ),
    "bounds reversed": (
        ("low = 0.1, high = 1.0", "low = 1.0, high = 0.1"),
        [],
        "error: tune.space.boundary_layer: bounds reversed or empty: low 1 >= high 0.1",
    ),
    "chassis does not load": (
        None,
        ["--chassis", "bad_chassis.toml"],
        "error: --chassis: bad_chassis.toml: emulator.chassis.motor_time_constant: must be > 0",
    ),
    "chassis is not TOML": (
        None,
        ["--chassis", "not_toml.toml"],
        "error: --chassis: not_toml.toml: not valid TOML",
    ),
    "chassis file missing": (
        None,
        ["--chassis", "missing.toml"],
        "error: --chassis: missing.toml: no such config file",
    ),
    "unreachable Ray": (
        None,
        ["--ray", "127.0.0.1:9"],
        "error: --ray 127.0.0.1:9: cannot reach a Ray cluster there",
    ),
}


@pytest.mark.e2e
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path):
    (tmp_path / "bad_chassis.toml").write_text(BAD_CHASSIS)
    (tmp_path / "not_toml.toml").write_text("[emulator.chassis\nmotor_time_constant = 0.1\n")
    commands = {}
    for case, (edit, args, _) in BAD.items():
        directory = tmp_path / case.replace(" ", "_")
        directory.mkdir()
        tune = TINY_TUNE.replace(*edit) if edit else TINY_TUNE
        (directory / "c.toml").write_text(tiny_text(tune))
        commands[case] = (
            directory,
            [
                "c.toml",
                "--storage",
                "sqlite:///study.db",
                "--out",
                "out.toml",
                "--report",
                "report",
                *[f"../{a}" if a.endswith(".toml") else a for a in args],
            ],
        )
    # the first case in a real process, the others through the same entry point in this one (each
    # child would be mostly interpreter start-up and imports)
    first, *others = commands
    runs = {first: run_tune(*commands[first][1], cwd=commands[first][0], timeout=120)}
    for case in others:
        directory, args = commands[case]
        runs[case] = in_process([*HOST, "tune", *args], directory)
    for case, run in runs.items():
        assert run.returncode == 2, (case, run.stderr)
        lines = run.stderr.strip().splitlines()
        expected = BAD[case][2].replace("--chassis: ", "--chassis: ../")
        assert len(lines) == 1 and lines[0].startswith(expected), (case, run.stderr)
        assert [p.name for p in commands[case][0].iterdir()] == ["c.toml"], case  # no db, out, report
