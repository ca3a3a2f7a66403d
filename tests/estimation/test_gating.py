"""Chi-square quantiles and squared Mahalanobis distances."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.estimation.gating import chi2_quantile, mahalanobis_squared


@pytest.mark.parametrize(
    "p, dof, q",
    [
        (0.95, 1, 3.841),
        (0.99, 1, 6.635),
        (0.999, 1, 10.828),
        (0.95, 2, 5.991),
        (0.99, 2, 9.210),
        (0.999, 2, 13.816),
    ],
)
def test_quantiles_match_the_table(p, dof, q):
    assert chi2_quantile(p, dof) == pytest.approx(q, abs=1e-3)


@given(st.floats(0.5, 0.99999), st.sampled_from([1, 2]))
def test_quantiles_match_scipy(p, dof):
    stats = pytest.importorskip("scipy.stats")
    assert chi2_quantile(p, dof) == pytest.approx(stats.chi2.ppf(p, dof), rel=1e-9)


def test_bad_arguments():
    with pytest.raises(ValueError):
        chi2_quantile(1.0, 2)
    with pytest.raises(ValueError):
        chi2_quantile(0.9, 3)


@given(st.integers(1, 3), st.integers(0, 2**32 - 1))
def test_closed_forms_match_a_solve(k, seed):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((k, k))
    S = A @ A.T + 0.1 * np.eye(k)
    y = rng.standard_normal((k, 1))
    expected = float((y.T @ np.linalg.solve(S, y))[0, 0])
    assert mahalanobis_squared(y, S) == pytest.approx(expected, rel=1e-9)


def test_singular_or_negative_covariance_is_rejected():
    assert mahalanobis_squared(np.ones((1, 1)), np.zeros((1, 1))) == math.inf
    assert mahalanobis_squared(np.ones((2, 1)), np.ones((2, 2))) == math.inf
    assert mahalanobis_squared(np.ones((2, 1)), -np.eye(2)) == math.inf


@pytest.mark.parametrize("dof", [1, 2])
def test_a_consistent_innovation_is_accepted_at_the_confidence(dof):
    """The gate is on d^2: with Gaussian innovations of covariance S, the fraction accepted at 0.99 is
    0.99."""
    rng = np.random.default_rng(7)
    S = np.array([[0.04, 0.01], [0.01, 0.02]])[:dof, :dof]
    L = np.linalg.cholesky(S)
    threshold = chi2_quantile(0.99, dof)
    n = 20000
    accepted = sum(mahalanobis_squared(L @ rng.standard_normal((dof, 1)), S) <= threshold for _ in range(n))
    # binomial std of the fraction: sqrt(0.99 * 0.01 / n) = 0.0007; 5 sigma
    assert abs(accepted / n - 0.99) < 0.0036
    # the unsquared distance against the same number would accept nearly everything: the classic mistake
    assert threshold > math.sqrt(threshold)
