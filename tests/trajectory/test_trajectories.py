"""Reference trajectories: Eq. (48), the bypass geometry, waypoint files with filleted corners."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.trajectory import (
    TrajectoryConfig,
    TrajectoryError,
    bypass,
    from_waypoint_file,
    load_trajectory_config,
    make_trajectory,
    paper_sine,
)
from orchard_hil.trajectory.path_trajectory import PathTrajectory
from orchard_hil.trajectory.waypoints import fillet_path
from protocols.configfile import ConfigError


def finite_difference_consistent(traj, t: float, h: float = 1e-5) -> None:
    a, b, c = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
    assert (c.x - a.x) / (2 * h) == pytest.approx(b.vx, abs=1e-5)
    assert (c.y - a.y) / (2 * h) == pytest.approx(b.vy, abs=1e-5)
    if a.w == c.w:  # not straddling a joint where the curvature jumps
        assert math.remainder(c.theta - a.theta, 2 * math.pi) / (2 * h) == pytest.approx(b.w, abs=1e-4)
    assert b.v == pytest.approx(math.hypot(b.vx, b.vy))
    assert b.theta == pytest.approx(math.atan2(b.vy, b.vx))


@given(st.floats(0.0, 20.0))
def test_paper_sine_is_eq_48(t):
    r = paper_sine().sample(t)
    assert r.x == pytest.approx(t + 1)
    assert r.y == pytest.approx(math.sin(0.5 * (t + 1)) + 0.5 * (t + 1) + 1)
    assert r.vx == 1.0 and r.ay == pytest.approx(-0.25 * math.sin(0.5 * (t + 1)))


@given(st.floats(0.01, 181.9))
def test_derivatives_match_positions(t):
    for traj in (paper_sine(), bypass()):
        if t < traj.duration - 0.01:
            finite_difference_consistent(traj, t)


def test_bypass_geometry():
    traj = bypass()
    assert traj.duration == pytest.approx(8 * 20 + 7 * math.pi)  # at 1 m/s
    start, end = traj.sample(0.0), traj.sample(traj.duration)
    assert (start.x, start.y, start.theta) == pytest.approx((2.0, 2.0, math.pi / 2))
    assert (end.x, end.y) == pytest.approx((16.0, 2.0))
    pts = traj.path_points(0.05)
    assert pts[:, 0].min() == pytest.approx(2.0) and pts[:, 0].max() == pytest.approx(16.0)
    assert pts[:, 1].min() == pytest.approx(1.0, abs=1e-3) and pts[:, 1].max() == pytest.approx(
        23.0, abs=1e-3
    )
    assert np.max(np.hypot(*np.diff(pts, axis=0).T)) <= 0.05 + 1e-9
    top = traj.sample(20.0 + math.pi / 2)  # middle of the first turn: heading east, curvature -1
    assert top.theta == pytest.approx(0.0, abs=1e-9) and top.w == pytest.approx(-1.0)


def test_path_is_c1_across_segment_joints():
    traj = bypass()
    for t in (20.0, 20.0 + math.pi, 40.0 + math.pi):
        a, b = traj.sample(t - 1e-9), traj.sample(t + 1e-9)
        assert (a.x, a.y) == pytest.approx((b.x, b.y), abs=1e-6)
        assert math.remainder(a.theta - b.theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


def test_trapezoidal_profile_starts_and_ends_at_rest():
    traj = bypass(rows=1, row_length=10.0, speed=1.0, acceleration=0.5)
    assert traj.duration == pytest.approx(2 * 2.0 + (10.0 - 2 * 1.0) / 1.0)  # ramps of 2 s and 1 m
    assert traj.sample(0.0).v == 0.0 and traj.sample(1.0).v == pytest.approx(0.5)
    assert traj.sample(5.0).v == pytest.approx(1.0) and traj.sample(traj.duration).v == 0.0
    assert traj.sample(traj.duration).y == pytest.approx(12.0)


def test_waypoints_local_csv_with_smooth_corners(tmp_path):
    f = tmp_path / "rows.csv"
    f.write_text("# orchard rows\nx,y\n0,0\n10,0\n\n10,10\n")
    traj = from_waypoint_file(f, speed=0.5, corner_radius=2.0)
    quarter = 2.0 * math.pi / 2
    assert traj.path.length == pytest.approx(8.0 + quarter + 8.0)
    assert traj.duration == pytest.approx(traj.path.length / 0.5)
    mid = traj.path.at(8.0 + quarter / 2)
    assert mid[3] == pytest.approx(0.5)  # left turn of radius 2
    assert (mid[0], mid[1]) == pytest.approx((8 + 2 * math.sin(math.pi / 4), 2 - 2 * math.cos(math.pi / 4)))
    for t in np.linspace(0.1, traj.duration - 0.1, 50):
        finite_difference_consistent(traj, float(t))


def test_corner_radius_shrinks_on_short_legs():
    path = fillet_path(np.array([[0, 0], [10, 0], [10, 1], [20, 1]], dtype=float), corner_radius=5.0)
    kappas = [seg.kappa for seg in path.segments if seg.kappa != 0]
    assert len(kappas) == 2 and all(abs(1 / k) == pytest.approx(0.5) for k in kappas)


def test_waypoints_geodetic_map_to_local_enu(tmp_path):
    f = tmp_path / "geo.csv"
    lat0, lon0 = 30.0, 104.0
    f.write_text(f"lat,lon\n{lat0},{lon0}\n{lat0 + 1e-4},{lon0}\n{lat0 + 1e-4},{lon0 + 1e-4}\n")
    traj = from_waypoint_file(f, speed=1.0, corner_radius=1.0)
    end = traj.sample(traj.duration)
    assert end.x == pytest.approx(9.64, abs=0.05) and end.y == pytest.approx(11.09, abs=0.05)
    assert traj.sample(0.0).theta == pytest.approx(math.pi / 2, abs=1e-3)  # first leg north


@pytest.mark.parametrize(
    "text,message",
    [
        ("x,y\n0,0\n", "needs at least 2 waypoints"),
        ("a,b\n0,0\n1,1\n", "header must name columns x,y or lat,lon"),
        ("x,y\n0,0\n1,oops\n", ":3: expected numbers"),
        ("x,y\n0,0\n1,nan\n", ":3: non-finite"),
        ("x,y\n0,0\n0,0\n", "waypoint 2 repeats waypoint 1"),
        ("x,y\n0,0\n5,0\n0,0\n", "folds back"),
        ("lat,lon\n95,0\n1,1\n", "out of range"),
        ("", "no waypoints"),
    ],
)
def test_bad_waypoint_files_give_one_line(tmp_path, text, message):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(TrajectoryError, match=message) as err:
        from_waypoint_file(f, speed=1.0)
    assert "\n" not in str(err.value)


def test_missing_waypoint_file(tmp_path):
    with pytest.raises(TrajectoryError, match="cannot read"):
        from_waypoint_file(tmp_path / "nope.csv", speed=1.0)


def test_config_builds_each_kind(tmp_path):
    (tmp_path / "w.csv").write_text("x,y\n0,0\n3,4\n")
    assert make_trajectory(load_trajectory_config({})).duration == 20.0
    assert make_trajectory(load_trajectory_config({"trajectory": {"duration": 12}})).duration == 12.0
    b = make_trajectory(load_trajectory_config({"trajectory": {"kind": "bypass", "bypass": {"rows": 2}}}))
    assert b.duration == pytest.approx(40 + math.pi)
    w = make_trajectory(
        load_trajectory_config(
            {"trajectory": {"kind": "waypoints", "waypoints": {"file": "w.csv", "speed": 2.5}}}
        ),
        base_dir=tmp_path,
    )
    assert isinstance(w, PathTrajectory) and w.duration == pytest.approx(2.0)
    with pytest.raises(ConfigError, match=r"waypoints\.file: required"):
        load_trajectory_config({"trajectory": {"kind": "waypoints"}})
    with pytest.raises(ConfigError, match=r"trajectory\.bypass\.speed: must be > 0"):
        load_trajectory_config({"trajectory": {"kind": "bypass", "bypass": {"speed": 0}}})
    assert TrajectoryConfig().kind == "paper_sine"
