"""The Eq. (13) differentiator: continuous poles, Tustin stability and ramp bias at every rate,
and its derivative error on a noisy sine (Appendix A)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchard_hil.control.differentiator import (
    DAMPING,
    LinearDifferentiator,
    continuous_matrices,
    natural_frequency,
    tustin_matrices,
)

R = 100.0
RATES = [20, 50, 100, 1000]


def test_continuous_natural_frequency_damping_and_poles():
    a, _ = continuous_matrices(R)
    poles = np.linalg.eigvals(np.array(a))
    wn = abs(poles[0])
    assert wn == pytest.approx(natural_frequency(R)) == pytest.approx(141.42, abs=0.01)
    assert -poles[0].real / wn == pytest.approx(DAMPING) == pytest.approx(0.354, abs=1e-3)
    assert sorted(poles.imag) == pytest.approx([-math.sqrt(7) / 2 * R, math.sqrt(7) / 2 * R])
    assert list(poles.real) == pytest.approx([-R / 2, -R / 2])


@pytest.mark.parametrize("rate", RATES)
def test_tustin_is_stable_where_forward_euler_is_not(rate):
    h = 1.0 / rate
    ad, _ = tustin_matrices(R, h)
    assert max(abs(np.linalg.eigvals(np.array(ad)))) < 1.0
    a, _ = continuous_matrices(R)
    euler = np.eye(2) + h * np.array(a)
    assert (max(abs(np.linalg.eigvals(euler))) > 1.0) == (h > 1 / (2 * R))  # docs/CONTROL_LAW.md section 3


def test_forward_euler_spectral_radius_at_100_hz_is_the_documented_one():
    a, _ = continuous_matrices(R)
    assert max(abs(np.linalg.eigvals(np.eye(2) + 0.01 * np.array(a)))) == pytest.approx(1.41, abs=0.01)


@pytest.mark.parametrize("rate", RATES)
def test_a_ramp_slope_is_read_without_bias_at_the_samples(rate):
    h, slope = 1.0 / rate, 0.7  # [s], [rad/s]
    diff = LinearDifferentiator(R, angle=False)
    out = [diff.update(slope * k * h, h) for k in range(int(3.0 * rate))]
    assert out[-1] == pytest.approx(slope, rel=0.01)


@pytest.mark.parametrize("rate", RATES)
def test_bounded_on_a_sine_at_every_rate(rate):
    h = 1.0 / rate
    diff = LinearDifferentiator(R)
    out = [diff.update(math.sin(k * h), h) for k in range(int(10 * rate))]
    assert max(abs(v) for v in out) < 2.0


def _noisy_sine_rmse(r: float, rate: float, noise: float, seed: int) -> tuple[float, float]:
    h = 1.0 / rate
    rng = np.random.default_rng(seed)
    t = np.arange(int(12 * rate)) * h
    n = np.sin(t) + rng.normal(0.0, noise, len(t))
    diff = LinearDifferentiator(r, init="first_input", angle=False)
    z1, z2 = [], []
    for value in n:
        z2.append(diff.update(float(value), h))
        z1.append(diff.z1)
    keep = t > 2.0  # after the start-up transient
    e1 = np.array(z1)[keep] - np.sin(t[keep])
    e2 = np.array(z2)[keep] - np.cos(t[keep])
    return float(np.sqrt(np.mean(e1**2))), float(np.sqrt(np.mean(e2**2)))


def test_noisy_sine_derivative_error_is_small_and_smallest_near_r_100():
    rmse = {r: _noisy_sine_rmse(r, 1000.0, 1e-4, seed=7) for r in (10.0, 100.0, 500.0)}
    z1_err, z2_err = rmse[100.0]
    assert z1_err < 0.01 and z2_err < 0.05  # Appendix A, Table A1: 0.004 / 0.035 at R = 100
    assert z2_err < rmse[10.0][1] and z2_err < rmse[500.0][1]  # lag below, noise above


def test_unwraps_theta_d_across_pi():
    h = 0.01
    diff = LinearDifferentiator(R, init="first_input")
    rate = 0.5  # [rad/s]
    out = []
    for k in range(600):
        angle = math.remainder(3.0 + rate * k * h, 2 * math.pi)  # crosses +pi at t ~ 0.28 s
        out.append(diff.update(angle, h))
    assert max(abs(v - rate) for v in out[50:]) < 1e-6
