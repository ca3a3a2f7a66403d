"""Every shipped config file loads as a host config, and bad ones fail with one line naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchard_hil.config import load_host_config
from orchard_hil.run.main import build_tick
from protocols.configfile import ConfigError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_config_builds_a_tick(path):
    cfg, resolved = load_host_config(path)
    tick, trajectory = build_tick(cfg, path.parent)
    assert trajectory.duration > 0 and tick.supervisor.state.value == "starting"
    assert set(resolved) >= {"controller", "trajectory", "estimator", "link", "loop", "supervisor", "limits"}


@pytest.mark.parametrize(
    "text, message",
    [
        ("[limts]\nv_max = 1\n", "unknown table or key 'limts'"),
        ("[limits]\nv_max = -1\n", "limits.v_max: must be > 0 [m/s], got -1"),
        ("[limits]\nv_max = 'fast'\n", "limits.v_max: expected a number [m/s], got 'fast'"),
        ("[loop]\nrate_hz = 5000\n", "loop.rate_hz: must be in [20, 1000] [Hz], got 5000"),
        ("[controller.improved_dprl]\na41 = [0.1, 0.1, 1.5]\n", "controller.improved_dprl.a41"),
        ("[controller.channels]\nk = [3.0, -3.0, 3.0]\n", "controller.channels.k"),
        ("[supervisor]\non_gnss_loss = 'panic'\n", "supervisor.on_gnss_loss: must be one of"),
    ],
)
def test_bad_host_config_is_one_line(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_host_config(path)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_command_line_overrides_win(tmp_path):
    cfg, _ = load_host_config(CONFIGS / "robot.toml", {"link.port": "/dev/ttyUSB3", "loop.rate_hz": 50.0})
    assert cfg.link.port == "/dev/ttyUSB3" and cfg.loop.rate_hz == 50.0
