"""The host's whole configuration: one TOML file, one table per part, validated into typed objects.

Tables the host reads: ``[controller]``, ``[trajectory]``, ``[estimator]``, ``[link]``, ``[gnss]``,
``[loop]``,
``[supervisor]``, ``[limits]``, ``[log]``, ``[check]`` (and ``[twin]``, which only ``replay --what-if``
reads). Tables read by other programs may sit in the
same scenario file and are skipped here: ``[emulator]`` (the chassis emulator process) and
``[simulate]`` (``orchard-hil simulate``). Any other top-level key is a typo and is rejected.

Command-line options override the file through dotted keys (``{"link.port": "/dev/ttyUSB0"}``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchard_hil.control.config import ControllerConfig
from orchard_hil.estimation.config import EstimatorConfig
from orchard_hil.run.config import CheckConfig, LogConfig, LoopConfig
from orchard_hil.run.gnss_port import GnssPortConfig
from orchard_hil.run.limits import LimitsConfig
from orchard_hil.run.supervisor import SupervisorConfig
from orchard_hil.trajectory import TrajectoryConfig
from orchard_hil.twin.config import TwinConfig
from protocols.configfile import ConfigError, from_dict, load_toml, section, to_dict
from protocols.link import LinkConfig

#: tables of a scenario file that belong to other programs
FOREIGN_TABLES = ("emulator", "simulate", "tune")


@dataclass(frozen=True)
class HostConfig:
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    gnss: GnssPortConfig = field(default_factory=GnssPortConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    log: LogConfig = field(default_factory=LogConfig)
    check: CheckConfig = field(default_factory=CheckConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)  # read by replay --what-if only


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``data`` with dotted keys set (``None`` values are skipped: option not given)."""
    out = copy.deepcopy(data)
    for dotted, value in overrides.items():
        if value is None:
            continue
        node = out
        *parents, leaf = dotted.split(".")
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{dotted}: {p} is not a table")
        node[leaf] = value
    return out


def host_config_from_dict(data: dict[str, Any], source: str = "config") -> HostConfig:
    known = {f for f in HostConfig.__dataclass_fields__} | set(FOREIGN_TABLES)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"{source}: unknown table or key {unknown[0]!r} (known: {', '.join(sorted(known))})"
        )
    host_tables = {name: section(data, name) for name in HostConfig.__dataclass_fields__ if name in data}
    return from_dict(HostConfig, host_tables)


def load_host_config(
    path: str | Path | None, overrides: dict[str, Any] | None = None
) -> tuple[HostConfig, dict[str, Any]]:
    """Load, override and validate. Returns the typed config and the raw (overridden) table, which the
    session log stores as the resolved config."""
    data = load_toml(path) if path else {}
    data = apply_overrides(data, overrides or {})
    cfg = host_config_from_dict(data, str(path) if path else "config")
    resolved = to_dict(cfg)
    for name in FOREIGN_TABLES:
        if name in data:
            resolved[name] = data[name]
    return cfg, resolved
