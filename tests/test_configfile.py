"""The typed TOML loader shared by host and emulator: every bad value is one clear line."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Literal

import pytest

from protocols.configfile import ConfigError, from_dict, load_toml, open_interval, positive, to_dict


class Law(enum.Enum):
    ERL = "erl"
    IDPRL = "improved_dprl"


@dataclass(frozen=True)
class Inner:
    k: float = positive("1/s", 3.0)
    alpha: float = open_interval(0.0, 1.0, default=0.5)


@dataclass(frozen=True)
class Outer:
    name: str
    inner: Inner = field(default_factory=Inner)
    law: Law = Law.ERL
    mode: Literal["zero", "first_input"] = "zero"
    gains: tuple[float, float, float] = (1.0, 2.0, 3.0)


def test_round_trip_with_defaults_and_nesting():
    cfg = from_dict(Outer, {"name": "a", "inner": {"k": 2}, "law": "improved_dprl", "gains": [1, 2, 4]})
    assert cfg.inner.k == 2.0 and isinstance(cfg.inner.k, float)
    assert cfg.law is Law.IDPRL
    assert cfg.gains == (1.0, 2.0, 4.0)
    assert from_dict(Outer, to_dict(cfg)) == cfg


@pytest.mark.parametrize(
    "data, message",
    [
        ({"name": "a", "inner": {"kk": 1}}, "inner.kk: unknown key"),
        ({"name": "a", "inner": {"k": -1}}, "inner.k: must be > 0 [1/s], got -1"),
        ({"name": "a", "inner": {"k": "fast"}}, "inner.k: expected a number [1/s], got 'fast'"),
        ({"name": "a", "inner": {"alpha": 1.0}}, "inner.alpha: must be in (0, 1), got 1.0"),
        ({"name": "a", "law": "pid"}, "law: must be one of 'erl', 'improved_dprl', got 'pid'"),
        ({"name": "a", "mode": "x"}, "mode: must be one of 'zero', 'first_input', got 'x'"),
        ({"name": "a", "gains": [1, 2]}, "gains: expected a list of 3 values, got 2"),
        ({"name": "a", "inner": {"k": True}}, "inner.k: expected a number [1/s], got True"),
        ({}, "name: required key is missing"),
    ],
)
def test_bad_values_name_the_key(data, message):
    with pytest.raises(ConfigError) as info:
        from_dict(Outer, data)
    assert str(info.value).startswith(message)
    assert "\n" not in str(info.value)


def test_load_toml_errors_are_one_line(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("k = [1,\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ConfigError):
        load_toml(binary)


def test_a_controller_config_built_in_code_is_held_to_the_file_rules():
    """dataclasses.replace (as a tuner or a script builds a trial) runs the same checks as a file."""
    import dataclasses

    from orchard_hil.control.config import ChannelGains, ControllerConfig

    base = ControllerConfig()
    assert dataclasses.replace(base, boundary_layer=0.2).boundary_layer == 0.2
    with pytest.raises(ConfigError, match=r"^boundary_layer: must be > 0"):
        dataclasses.replace(base, boundary_layer=0.0)
    with pytest.raises(ConfigError, match=r"^lam: must be in \(0, 1\)"):
        dataclasses.replace(base.channels, lam=(0.4, 1.0, 0.4))
    with pytest.raises(ConfigError, match=r"^k: must be > 0 \[1/s\]"):
        ChannelGains(k=(3.0, float("nan"), 3.0))
    assert from_dict(ControllerConfig, {"boundary_layer": 0.3}, "controller").boundary_layer == 0.3
