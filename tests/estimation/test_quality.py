"""The quality figures the supervisor reads."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.estimation.quality import horizontal_sigma, stale_sensors


@given(st.floats(1e-8, 1e4), st.floats(1e-8, 1e4), st.floats(-1.0, 1.0))
def test_horizontal_sigma_is_the_larger_principal_std(var_x, var_y, rho):
    cov = rho * math.sqrt(var_x * var_y)
    P = np.array([[var_x, cov], [cov, var_y]])
    assert horizontal_sigma(var_x, cov, var_y) == pytest.approx(
        math.sqrt(np.linalg.eigvalsh(P).max()), rel=1e-6
    )


def test_stale_sensors():
    timeouts = {"odometry": 0.2, "gyro": 0.2, "gnss": 1.0, "gnss_heading": 1.0}
    assert stale_sensors(10.0, {}, timeouts, False) == ("odometry", "gyro", "gnss")
    assert stale_sensors(10.0, {}, timeouts, True) == ("odometry", "gyro", "gnss", "gnss_heading")
    last = {"odometry": 9.9, "gyro": 9.7, "gnss": 9.5, "gnss_heading": 8.0}
    assert stale_sensors(10.0, last, timeouts, False) == ("gyro", "gnss_heading")
