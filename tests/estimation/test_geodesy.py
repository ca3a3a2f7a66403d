"""LocalFrame (pymap3d) and the antenna lever arm."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.estimation.geodesy import (
    Datum,
    LocalFrame,
    lever_arm_offset,
    reference_from_antenna,
    yaw_from_true_heading,
)
from protocols.configfile import ConfigError

FRAME = LocalFrame(Datum(44.30612, 86.05489, 450.0))


@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(-20, 20))
def test_round_trip(x, y, z):
    lat, lon, alt = FRAME.to_geodetic(x, y, z)
    e, n, u = FRAME.to_enu(lat, lon, alt)
    assert (
        e == pytest.approx(x, abs=1e-6)
        and n == pytest.approx(y, abs=1e-6)
        and u == pytest.approx(z, abs=1e-6)
    )


def test_axes_are_east_and_north():
    lat, lon, _ = FRAME.datum.lat, FRAME.datum.lon, FRAME.datum.alt
    e, n, _ = FRAME.to_enu(lat + 1e-4, lon, 450.0)
    assert n == pytest.approx(11.1, abs=0.1) and abs(e) < 1e-3
    e, n, _ = FRAME.to_enu(lat, lon + 1e-4, 450.0)
    assert e == pytest.approx(11.1 * math.cos(math.radians(lat)), abs=0.1) and abs(n) < 1e-3


def test_bad_datum_is_a_config_error():
    with pytest.raises(ConfigError, match=r"datum\.lat"):
        Datum(91.0, 0.0)
    with pytest.raises(ConfigError, match=r"datum\.lon"):
        Datum(0.0, float("nan"))


@pytest.mark.parametrize(
    "theta, expected", [(0.0, (1.0, 0.5)), (math.pi / 2, (-0.5, 1.0)), (math.pi, (-1.0, -0.5))]
)
def test_lever_arm_rotates_with_heading(theta, expected):
    assert lever_arm_offset(theta, 1.0, 0.5) == pytest.approx(expected)


@given(
    st.floats(-100, 100),
    st.floats(-100, 100),
    st.floats(-math.pi, math.pi),
    st.floats(-2, 2),
    st.floats(-2, 2),
)
def test_reference_from_antenna_inverts_the_offset(x, y, theta, forward, left):
    de, dn = lever_arm_offset(theta, forward, left)
    assert reference_from_antenna(x + de, y + dn, theta, forward, left) == pytest.approx((x, y), abs=1e-9)


@pytest.mark.parametrize(
    "deg, yaw",
    [
        (0.0, math.pi / 2),
        (90.0, 0.0),
        (180.0, -math.pi / 2),
        (270.0, math.pi),
        (359.0, math.pi / 2 + math.radians(1)),
    ],
)
def test_true_heading_to_enu_yaw(deg, yaw):
    assert yaw_from_true_heading(deg) == pytest.approx(yaw)
