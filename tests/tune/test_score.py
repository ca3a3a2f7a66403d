"""The scoring of a run (pure): the figures against hand-computed values, and every failure reason."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.tune.config import Weights
from orchard_hil.tune.score import RunSamples, mean_figures, pareto_front, run_objective, score_run

PATH = np.column_stack([np.linspace(0.0, 10.0, 201), np.zeros(201)])  # along x, 5 cm apart


def samples(offset: float = 0.05, n: int = 101, **kw) -> RunSamples:
    t = np.linspace(0.0, 10.0, n)
    base: dict[str, Any] = dict(
        t=t,
        xy=np.column_stack([t, np.full(n, offset)]),
        theta_e=np.full(n, 0.02),
        w=np.where(np.arange(n) % 2 == 0, 0.1, -0.1),  # a square wave: TV 0.2 per step
        limited=np.arange(n) < n // 4,
        s3=np.full(n, 0.01),
        disturbed=np.zeros(n, dtype=bool),
        path=PATH,
        end_state="stopped",
        end_reason="at rest after: end of trajectory",
        finished=True,
    )
    base.update(kw)
    return RunSamples(**base)


def test_figures_of_a_run():
    f = score_run(samples(), max_cross_track=1.0)
    assert math.isclose(f.cross_track_rms, 0.05, rel_tol=1e-9)
    assert math.isclose(f.cross_track_max, 0.05, rel_tol=1e-9)
    assert math.isclose(f.heading_rms, 0.02, rel_tol=1e-9)
    assert math.isclose(f.chattering, 0.2 * 100 / 10.0, rel_tol=1e-9)  # 100 steps of 0.2 over 10 s
    assert math.isclose(f.at_limit, 25 / 101, rel_tol=1e-9)
    assert f.failed == ""
    w = Weights(cross_track=1.0, heading=0.5, chattering=0.01, at_limit=0.1)
    assert math.isclose(run_objective(f, w), 0.05 + 0.01 + 0.02 + 0.1 * 25 / 101, rel_tol=1e-9)


def test_failures():
    assert score_run(
        samples(end_state="fault", end_reason="chassis in e-stop"), max_cross_track=1
    ).failed == ("fault: chassis in e-stop")
    assert score_run(samples(offset=1.5), max_cross_track=1.0).failed.startswith("left the path: 1.5 m")
    assert "not finished" in score_run(samples(finished=False), max_cross_track=1.0).failed
    none = samples(n=1)
    assert score_run(none, max_cross_track=1.0).failed.startswith("no tracking")
    disturbed = samples(s3=np.full(101, 0.2), disturbed=np.ones(101, dtype=bool))
    # Eq. (45-47): |s3| <= M / k42 = 0.5 / 5 = 0.1
    assert score_run(disturbed, max_cross_track=1.0, disturbance=0.5, k42=5.0).failed.startswith(
        "Eq. (45-47)"
    )
    assert score_run(disturbed, max_cross_track=1.0, disturbance=0.5, k42=2.0).failed == ""
    assert score_run(disturbed, max_cross_track=1.0, disturbance=0.5, k42=None).failed == ""


def test_mean_figures_take_the_worst_max():
    a = score_run(samples(offset=0.1), max_cross_track=1.0)
    b = score_run(samples(offset=0.3), max_cross_track=1.0)
    m = mean_figures([a, b])
    assert math.isclose(m["cross_track_rms"], 0.2) and math.isclose(m["cross_track_max"], 0.3)


@given(st.lists(st.tuples(st.floats(0, 10), st.floats(0, 10)), min_size=1, max_size=30))
def test_pareto_front(points):
    front = pareto_front(points)
    assert front  # a non-empty set has a non-dominated point
    for i in front:  # nothing dominates a front point
        a, b = points[i]
        assert not any(c <= a and d <= b and (c < a or d < b) for c, d in points)
    for j in set(range(len(points))) - set(front):  # every other point is dominated by some point
        a, b = points[j]
        assert any(c <= a and d <= b and (c < a or d < b) for c, d in points)
