"""[tune.space] read against ControllerConfig: keys, kinds, bounds; candidates become overrides the
host's own loader takes (or refuses: then the study prunes the candidate)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.config import apply_overrides, host_config_from_dict
from orchard_hil.control.config import ControllerConfig
from orchard_hil.tune.config import load_tune_config
from orchard_hil.tune.space import parse_space
from protocols.configfile import ConfigError

BASE = ControllerConfig()


class Fixed:
    """Draws a fixed value per parameter name (the interface Optuna's trial offers)."""

    def __init__(self, values: dict[str, object]) -> None:
        self.values = values

    def suggest_float(self, name, low, high, *, step=None, log=False):
        return self.values[name]

    def suggest_int(self, name, low, high, *, step=1, log=False):
        return self.values[name]

    def suggest_categorical(self, name, choices):
        return self.values[name]


def test_every_kind_of_key():
    space = parse_space(
        {
            "boundary_layer": {"low": 0.05, "high": 1.0, "log": True},
            "controller.differentiator_r": {"low": 10.0, "high": 150.0},
            "channels.k[0,1]": {"low": 0.3, "high": 6.0, "log": True},
            "channels.k[2]": {"low": 0.5, "high": 10.0, "step": 0.5},
            "improved_dprl": {"k42": {"low": 1.0, "high": 20.0}},  # a bare dotted TOML key nests
            "anti_windup": {"choices": [True, False]},
            "reaching_law": {"choices": ["improved_dprl", "dprl"]},
            "pure_pursuit.lookahead_time": {"low": 0.5, "high": 3.0},
        },
        BASE,
    )
    names = [p.name for p in space.parameters]
    assert names == [
        "boundary_layer",
        "differentiator_r",
        "channels.k[0,1]",
        "channels.k[2]",
        "improved_dprl.k42",
        "anti_windup",
        "reaching_law",
        "pure_pursuit.lookahead_time",
    ]
    assert space.parameters[0].log and space.parameters[3].step == 0.5
    assert space.parameters[2].unit == "1/s"
    values = {
        "boundary_layer": 0.3,
        "differentiator_r": 40.0,
        "channels.k[0,1]": 1.5,
        "channels.k[2]": 4.0,
        "improved_dprl.k42": 7.0,
        "anti_windup": False,
        "reaching_law": "dprl",
        "pure_pursuit.lookahead_time": 2.0,
    }
    overrides = space.overrides(space.suggest(Fixed(values)))
    assert overrides["controller.channels.k"] == [1.5, 1.5, 4.0]
    assert overrides["controller.improved_dprl.k42"] == [7.0, 7.0, 7.0]  # no index: all three
    cfg = host_config_from_dict(apply_overrides({}, overrides))
    assert cfg.controller.boundary_layer == 0.3 and cfg.controller.anti_windup is False
    assert cfg.controller.reaching_law.value == "dprl" and cfg.controller.channels.k == (1.5, 1.5, 4.0)


def test_start_params_are_the_starting_config():
    space = parse_space(
        {"boundary_layer": {"low": 0.05, "high": 1.0}, "channels.k[0,1]": {"low": 0.3, "high": 6.0}}, BASE
    )
    assert space.start_params() == {"boundary_layer": 0.1, "channels.k[0,1]": 3.0}
    outside = parse_space({"boundary_layer": {"low": 0.2, "high": 1.0}}, BASE)
    assert outside.start_params() is None  # the start cannot be a trial of this space


@pytest.mark.parametrize(
    "table, message",
    [
        ({"boundray_layer": {"low": 0.1, "high": 1}}, "unknown key 'boundray_layer' in [controller]"),
        ({"channels.kk": {"low": 0.1, "high": 1}}, "unknown key 'kk' in [controller.channels]"),
        ({"boundary_layer": {"low": 1.0, "high": 0.1}}, "bounds reversed or empty: low 1 >= high 0.1"),
        ({"boundary_layer": {"low": 0.0, "high": 1.0, "log": True}}, "a log range needs low > 0"),
        ({"channels.k[3]": {"low": 0.1, "high": 1}}, "index must be distinct elements of 0..2"),
        ({"boundary_layer[0]": {"low": 0.1, "high": 1}}, "is one value, not a list"),
        ({"channels": {"low": 0.1, "high": 1}}, "is a table: name one of its keys"),
        ({"anti_windup": {"low": 0, "high": 1}}, "is not a number: give choices"),
        ({"surface": {"choices": [1, 2]}}, "choice 1 does not fit controller.surface"),
        ({"boundary_layer": 0.3}, "expected a table such as"),
        ({"boundary_layer": {"low": 0.1, "hi": 1}}, "tune.space.boundary_layer.hi: unknown key"),
        ({"channels.k": {"low": 0.1, "high": 1}, "channels.k[2]": {"low": 1, "high": 2}}, "also set by"),
        ({}, "empty"),
    ],
)
def test_bad_space_is_one_line(table, message):
    with pytest.raises(ConfigError) as info:
        parse_space(table, BASE)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_tune_table_checks():
    with pytest.raises(ConfigError, match="seed 2 is also a search seed"):
        load_tune_config({"tune": {"seeds": [1, 2], "holdout_seeds": [2, 3]}})
    with pytest.raises(ConfigError, match=r"tune\.trials: must be >= 1"):
        load_tune_config({"tune": {"trials": 0}})
    with pytest.raises(ConfigError, match=r"tune.condition\[0\].gnss_outage"):
        load_tune_config({"tune": {"condition": [{"name": "x", "gnss_outage": [5.0, 2.0]}]}})
    cfg = load_tune_config({"tune": {"trials": 5}}, {"trials": 7, "jobs": None})
    assert cfg.trials == 7 and cfg.jobs == 1 and cfg.conditions()[0].name == "nominal"


@given(
    k=st.floats(0.01, 50.0),
    lam=st.floats(-0.5, 1.5),
)
def test_loader_conditions_decide_a_candidate(k, lam):
    """A candidate outside the loader's conditions (0 < lam < 1) is refused as the loader refuses it,
    so the study can prune it; inside, the candidate's values land in the right elements."""
    space = parse_space(
        {"channels.k[2]": {"low": 0.01, "high": 50.0}, "channels.lam[0,1]": {"low": -0.5, "high": 1.5}}, BASE
    )
    overrides = space.overrides({"channels.k[2]": k, "channels.lam[0,1]": lam})
    if 0 < lam < 1:
        cfg = host_config_from_dict(apply_overrides({}, overrides))
        assert cfg.controller.channels.k == (3.0, 3.0, k)
        assert cfg.controller.channels.lam == (lam, lam, 0.4)
    else:
        with pytest.raises(ConfigError, match=r"controller\.channels\.lam"):
            host_config_from_dict(apply_overrides({}, overrides))
