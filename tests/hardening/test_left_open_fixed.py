"""The items docs/HARDENING.md once listed as found and left open, each with its regression."""

from __future__ import annotations

import json
import math

import numpy as np

from orchard_hil.estimation import EstimatorConfig, PoseEstimator
from orchard_hil.estimation.config import GnssConfig
from orchard_hil.log.metadata import resolved_config
from protocols import configfile


def test_a_sigma_whose_square_overflows_is_dropped_not_fused():
    table = {"datum": {"mode": "config", "lat": 44.0, "lon": 86.0}, "init": {"heading": "config"}}
    est = PoseEstimator(EstimatorConfig.from_table(table))
    est.update_position(0.0, 0.0, 0.0, 0.02, 0.02)  # the first fix: the filter is set up
    assert est.ready
    assert not est.update_position(0.1, 0.0, 0.0, 1e200, 0.02)  # 1e200**2 is inf
    assert est.dropped["gnss_non_finite"] == 1
    assert est.update_position(0.2, 0.01, 0.0, 0.02, 0.02)  # and the next fix still works
    assert np.isfinite(est.covariance).all()
    assert all(math.isfinite(v) for v in (est.estimate(0.3).x, est.estimate(0.3).y))


def test_a_recorded_config_nested_100000_deep_is_no_config_not_a_crash():
    deep = "[" * 100_000 + "]" * 100_000
    assert resolved_config({"config": {"resolved": deep}}) is None
    assert resolved_config({"config": {"resolved": json.dumps({"a": 1})}}) == {"a": 1}


def test_type_hints_are_resolved_once_per_class():
    configfile.type_hints.cache_clear()
    configfile.from_dict(GnssConfig, {})
    configfile.from_dict(GnssConfig, {"max_line": 100})
    info = configfile.type_hints.cache_info()
    assert (info.misses, info.hits) == (1, 1)
