"""The [controller] table: paper defaults, names, and one-line errors naming the broken key."""

from __future__ import annotations

import math

import pytest

from orchard_hil.control import ControllerConfig, controller_names, load_controller_config, make_controller
from protocols.configfile import ConfigError


def test_defaults_are_the_papers():
    cfg = ControllerConfig()
    assert cfg.name == "Improved DPRL-TVITSMC"
    assert cfg.channels.xi == (1.6, 1.6, math.pi / 36)
    assert cfg.improved_dprl.k42 == (0.2, 0.2, 5.0)
    assert cfg.differentiator_r == 100.0 and cfg.differentiator_init == "zero" and cfg.p_branch == "minus"


def test_only_its_own_table_is_read_and_other_tables_are_ignored():
    data = {"controller": {"reaching_law": "erl"}, "estimator": {"anything": 1}, "emulator": {"x": 2}}
    assert load_controller_config(data).name == "ERL-TVITSMC"
    assert load_controller_config({}).name == "Improved DPRL-TVITSMC"


@pytest.mark.parametrize(
    "table,message",
    [
        ({"improved_dprl": {"a41": [0.1, 0.1, 1.2]}}, "controller.improved_dprl.a41: must be in (0, 1)"),
        ({"prl": {"a21": [0.0, 0.5, 0.5]}}, "controller.prl.a21: must be in (0, 1)"),
        ({"erl": {"k12": [0.2, -0.2, 5]}}, "controller.erl.k12: must be > 0"),
        ({"channels": {"lam": [0.4, 0.4, 1.0]}}, "controller.channels.lam: must be in (0, 1)"),
        ({"channels": {"xi": [1.6, 1.6]}}, "controller.channels.xi: expected a list of 3 values"),
        ({"boundary_layer": 0}, "controller.boundary_layer: must be > 0"),
        ({"differentiator_r": -100}, "controller.differentiator_r: must be > 0"),
        ({"differentiator_init": "first"}, "controller.differentiator_init: must be one of"),
        ({"surface": "tsmc"}, "controller.surface: must be one of"),
        ({"dprl": {"b31": [1.1, 1.1, 0]}}, "controller.dprl.b31: must be > 0"),
        ({"smc_gain": [1, 0, 1]}, "controller.smc_gain: must be > 0"),
        ({"gain": 3}, "controller.gain: unknown key"),
    ],
)
def test_bad_values_name_the_key(table, message):
    with pytest.raises(ConfigError) as err:
        load_controller_config({"controller": table})
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_every_paper_name_round_trips():
    names = controller_names()
    assert names[:4] == ["ERL-TVITSMC", "PRL-TVITSMC", "DPRL-TVITSMC", "Improved DPRL-TVITSMC"]
    assert "Improved DPRL-ITSMC" in names
    for name in names:
        assert ControllerConfig().named(name).name == name
    with pytest.raises(ConfigError, match="unknown 'LQR'"):
        ControllerConfig().named("LQR")


def test_pure_pursuit_needs_the_path():
    from orchard_hil.errors import OrchardHilError

    with pytest.raises(OrchardHilError, match="needs the reference path"):
        make_controller(ControllerConfig(kind="pure_pursuit"))
