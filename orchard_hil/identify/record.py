"""Sessions with known chassis parameters, for checking identification: the drive of
``configs/identify_drive.toml`` run by the closed-loop runner (:mod:`orchard_hil.twin`: the real
host tick and session log against the emulator's World on a simulated clock).

Offline only (imports the emulator through the twin). Commands reach the chassis at once
(``command_delay = 0``): the chassis's own ``command_latency`` is then the whole forward delay.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from emulator.config import ChassisConfig, EmulatorConfig, ImuConfig, with_chassis_file
from orchard_hil.twin import RunOptions, closed_loop, load

DRIVE = Path(__file__).resolve().parents[2] / "configs" / "identify_drive.toml"


def chassis_config(
    base: EmulatorConfig, chassis: Mapping[str, Any] | None = None, imu: Mapping[str, Any] | None = None
) -> EmulatorConfig:
    """``base`` with [emulator.chassis] / [emulator.imu] keys replaced (validated like a file)."""
    from protocols.configfile import from_dict, to_dict

    c = to_dict(base.chassis)
    c.update(chassis or {})
    i = to_dict(base.imu)
    i.update(imu or {})
    c = {k: v for k, v in c.items() if not isinstance(v, dict)} | {
        side: {k: v for k, v in c[side].items() if v is not None} for side in ("left", "right")
    }
    return dataclasses.replace(
        base,
        chassis=from_dict(ChassisConfig, c, "emulator.chassis"),
        imu=from_dict(ImuConfig, i, "emulator.imu"),
    )


def record_drive(
    path: Path,
    *,
    chassis: Mapping[str, Any] | None = None,
    imu: Mapping[str, Any] | None = None,
    chassis_file: Path | None = None,
    scenario: Path = DRIVE,
    seed: int | None = None,
    duration: float = 120.0,
) -> Path:
    """Drive ``scenario`` on the emulated chassis (its [emulator] table, then ``chassis_file``, then
    the ``chassis``/``imu`` keys) and write the session log to ``path``."""
    host, emu = load(scenario)
    if chassis_file is not None:
        emu = with_chassis_file(emu, chassis_file)
    emu = chassis_config(emu, chassis, imu)
    if seed is not None:
        emu = dataclasses.replace(emu, seed=seed)
    closed_loop(
        host, emu, RunOptions(duration=duration, log_path=path, command_delay=0, command="identify-record")
    )
    return path
