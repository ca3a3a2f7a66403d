"""A trial's runs: scenarios x seeds x conditions, each condition applied to the emulator config the
runner uses, the chassis file laid over it (no simulation here: the runs themselves are e2e)."""

from __future__ import annotations

import math

import pytest
from tune_helpers import ROOT, TINY_TUNE, tiny_text

from orchard_hil.tune.evaluate import Problem, TuneError

CONDITIONS = """
[[tune.scenario]]
name = "headland"
initial_offset = [0.5, 0.2, 0.1]
[tune.scenario.trajectory]
kind = "bypass"
[tune.scenario.trajectory.bypass]
start = [3.0, 1.0]
rows = 2
row_length = 3.0
row_spacing = 1.6

[[tune.condition]]
name = "nominal"

[[tune.condition]]
name = "rough"
latency = 0.02
gnss_sigma = 0.05
gnss_outage = [5.0, 7.0]
disturbance = 0.3
disturbance_frequency = 0.5
disturbance_window = [2.0, 9.0]
"""


def test_cases_cover_scenarios_seeds_and_conditions(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(tiny_text(TINY_TUNE.replace("seeds = [1]", "seeds = [1, 2]") + CONDITIONS))
    problem = Problem.load(path, chassis=ROOT / "configs" / "chassis_heavy.toml")
    cases = problem.cases(problem.host, problem.tune.seeds)
    assert [(c.condition, c.scenario, c.seed) for c in cases] == [
        (cond, scen, seed) for cond in ("nominal", "rough") for scen in ("own", "headland") for seed in (1, 2)
    ]
    heavy = problem.emulator.chassis
    assert heavy.motor_time_constant == 0.12 and heavy.command_latency == 0.03  # the chassis file
    nominal, rough = cases[0].emulator, cases[-1].emulator
    assert nominal.chassis == heavy and nominal.disturbance.amplitude == 0.0 and cases[0].disturbance == 0.0
    assert math.isclose(rough.chassis.command_latency, 0.05)  # added to the chassis model's own
    assert rough.gnss.sigma_horizontal == 0.05 and rough.faults.gnss_outage == (5.0, 7.0)
    d = rough.disturbance
    assert (d.amplitude, d.frequency, d.start, d.end) == (0.3, 0.5, 2.0, 9.0) and cases[-1].disturbance == 0.3
    assert {c.emulator.seed for c in cases} == {1, 2}
    own, headland = cases[0], cases[2]
    assert own.emulator.initial_pose == problem.emulator.initial_pose  # the config's own start
    pose = headland.emulator.initial_pose  # the path starts at (3, 1) heading north (pi/2)
    assert math.isclose(pose.x, 3.0 - 0.2) and math.isclose(pose.y, 1.0 + 0.5)  # 0.5 m ahead, 0.2 m left
    assert math.isclose(pose.theta, math.pi / 2 + 0.1)
    assert (
        headland.host.trajectory.bypass.start == (3.0, 1.0) and own.host.trajectory == problem.host.trajectory
    )
    from orchard_hil.trajectory import make_trajectory

    for case in (own, headland):  # the trajectory to its end, then the tail (the stop)
        assert math.isclose(case.duration, make_trajectory(case.host.trajectory).duration + problem.tune.tail)


def test_a_chassis_file_that_does_not_load_is_one_line(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(tiny_text())
    bad = tmp_path / "chassis.toml"
    bad.write_text("[emulator.chassis]\nmax_wheel_speed = 0\n")
    with pytest.raises(TuneError) as info:
        Problem.load(path, chassis=bad)
    assert str(info.value).startswith(f"--chassis: {bad}: emulator.chassis.max_wheel_speed: must be > 0")
    bad.write_text("[emulator.firmware]\nmax_v = 1.0\n")
    with pytest.raises(TuneError, match="not a chassis file"):
        Problem.load(path, chassis=bad)
