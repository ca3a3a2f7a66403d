"""The ``[tune]`` table: what ``orchard-hil tune`` searches, over which runs, and how it scores them.

It sits in the scenario file beside the tables it tunes (``[controller]``) and the ones it runs
(``[trajectory]``, ``[emulator]``...), and is skipped by every other command, so a tuned file stays
loadable everywhere. Loaded with :mod:`protocols.configfile` like every other table: a typo or a bad
value is one line naming the key, e.g. ``tune.seeds: must be >= 0 [-], got -1``.

One trial runs the config with the candidate gains over scenarios x seeds x conditions:

- scenarios: the config's own ``[trajectory]`` (``own_trajectory``) and each ``[[tune.scenario]]``
  (a ``[trajectory]`` table of its own, e.g. rows with headland turns);
- seeds: ``seeds`` (the emulator's seed: sensor noise, GNSS); ``holdout_seeds`` are never searched
  and re-score the winner against the starting config afterwards;
- conditions: each ``[[tune.condition]]`` (command latency, GNSS noise, a GNSS outage, the heading
  disturbance d(t) of Eq. (12)) applied to the ``[emulator]`` table the runner uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from orchard_hil.trajectory.config import TrajectoryConfig
from protocols.configfile import ConfigError, from_dict, non_negative, positive, section, spec

#: a closed time window [start, end] on the emulator's clock [s]
Window = tuple[float, float]


def _count(default: int, doc: str, low: int = 1) -> Any:
    return spec(default, unit="-", check=lambda v: v >= low, rule=f">= {low}", doc=doc)


@dataclass(frozen=True)
class Weights:
    """The single objective: the sum of weight x figure, averaged over a trial's runs [m]."""

    cross_track: float = non_negative("-", 1.0, "x cross-track RMS [m] (true pose to the reference path)")
    heading: float = non_negative("m/rad", 0.05, "x heading error RMS [rad] (the controller's theta_e)")
    chattering: float = non_negative(
        "m s^2/rad", 0.001, "x chattering of w [rad/s^2]: total variation of w per second"
    )
    at_limit: float = non_negative(
        "m", 0.0, "x the fraction of tracking time the [limits] stage cut the command"
    )


@dataclass(frozen=True)
class PrunerConfig:
    """Early stop of clearly bad trials on their intermediate scores (Optuna's median pruner)."""

    kind: Literal["median", "none"] = spec(
        "median",
        doc="median: stop a trial whose running score is worse than the median of earlier trials "
        "at the same run",
    )
    startup_trials: int = _count(5, "no pruning before this many trials finished", 0)
    warmup_steps: int = _count(1, "runs of a trial before it may be pruned", 0)


@dataclass(frozen=True)
class ScenarioSpec:
    """One more trajectory the trials run (``[[tune.scenario]]``)."""

    name: str = spec(doc="shown in reports")
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    initial_offset: tuple[float, float, float] = spec(
        (0.0, 0.0, 0.0),
        unit="m, m, rad",
        doc="the robot's start relative to the reference's start: forward, left, heading",
    )


@dataclass(frozen=True)
class ConditionSpec:
    """One operating condition (``[[tune.condition]]``): applied on top of the config's ``[emulator]``."""

    name: str = spec(doc="shown in reports")
    latency: float = non_negative("s", 0.0, "command latency added to the chassis model's own")
    gnss_sigma: float | None = spec(
        None,
        unit="m",
        check=lambda v: math.isfinite(v) and v >= 0,
        rule=">= 0",
        doc="RTK position noise per axis; default: the [emulator.gnss] one",
    )
    gnss_outage: Window | None = spec(
        None,
        unit="s",
        check=lambda v: math.isfinite(v) and v >= 0,
        rule=">= 0",
        doc="the receiver sends nothing in this window",
    )
    disturbance: float = non_negative(
        "rad/s", 0.0, "amplitude M of d(t) = M sin(2 pi f t) on theta', Eq. (12)"
    )
    disturbance_frequency: float = positive("Hz", 1.0, "f of d(t)")
    disturbance_window: Window = spec(
        (0.0, 1.0e6),
        unit="s",
        check=lambda v: math.isfinite(v) and v >= 0,
        rule=">= 0",
        doc="d(t) acts in this window",
    )

    def __post_init__(self) -> None:
        for key in ("gnss_outage", "disturbance_window"):
            w = getattr(self, key)
            if w is not None and w[1] < w[0]:
                raise ConfigError(f"{key}: window end {w[1]:g} is before its start {w[0]:g} [s]")


@dataclass(frozen=True)
class TuneConfig:
    """The ``[tune]`` table."""

    sampler: Literal["tpe", "cmaes", "nsga2"] = spec(
        "tpe",
        doc="tpe: one objective; cmaes: one objective, CMA-ES; nsga2: the front of cross-track RMS "
        "against chattering",
    )
    trials: int = _count(100, "finished trials (complete or pruned) the study runs to, resumed ones included")
    jobs: int = _count(1, "trial processes on this machine (or Ray tasks with --ray)")
    seed: int = _count(0, "seed of the sampler (worker i uses seed + i)", 0)
    startup_trials: int = _count(
        10, "random trials before the sampler models the space (TPE, NSGA-II population)"
    )
    seeds: tuple[int, ...] = spec(
        (1, 2), unit="-", check=lambda v: v >= 0, rule=">= 0", doc="emulator seeds of the search"
    )
    holdout_seeds: tuple[int, ...] = spec(
        (101, 102, 103),
        unit="-",
        check=lambda v: v >= 0,
        rule=">= 0",
        doc="emulator seeds never searched: the winner and the start are re-scored on them",
    )
    transient: float | None = spec(
        None,
        unit="s",
        check=lambda v: math.isfinite(v) and v >= 0,
        rule=">= 0",
        doc="scored from this long after tracking starts; default: check.transient",
    )
    tail: float = non_negative("s", 2.0, "simulated beyond the trajectory's end (the stop)")
    max_cross_track: float = positive(
        "m", 1.0, "a run farther than this from the path left it: the trial failed"
    )
    failed_score: float = positive(
        "m", 10.0, "the objective of a failed trial (fault, left the path, broke a law condition)"
    )
    failed_chattering: float = positive(
        "rad/s^2", 1000.0, "nsga2: the chattering objective of a failed trial"
    )
    own_trajectory: bool = spec(True, doc="run the config's own [trajectory] as a scenario")
    weights: Weights = field(default_factory=Weights)
    pruner: PrunerConfig = field(default_factory=PrunerConfig)
    heartbeat: float = positive(
        "s", 10.0, "storage heartbeat of a running trial: a killed trial is failed and retried after 2x this"
    )
    space: dict[str, Any] = spec(
        default_factory=dict, doc="the search space: controller KEY = { ... } entries"
    )
    scenario: tuple[ScenarioSpec, ...] = ()
    condition: tuple[ConditionSpec, ...] = ()

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ConfigError("seeds: at least one emulator seed is needed")
        shared = sorted(set(self.seeds) & set(self.holdout_seeds))
        if shared:
            raise ConfigError(
                f"holdout_seeds: seed {shared[0]} is also a search seed (held-out seeds are never searched)"
            )
        if not self.own_trajectory and not self.scenario:
            raise ConfigError("own_trajectory: false needs at least one [[tune.scenario]]")
        names = [s.name for s in self.scenario] + [c.name for c in self.condition]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"scenario/condition name {dup[0]!r} is used twice")

    @property
    def multi_objective(self) -> bool:
        return self.sampler == "nsga2"

    def conditions(self) -> tuple[ConditionSpec, ...]:
        """The conditions of a trial: the configured ones, or the config's emulator as it is."""
        return self.condition or (ConditionSpec(name="nominal"),)


def load_tune_config(data: dict[str, Any], overrides: dict[str, Any] | None = None) -> TuneConfig:
    """The ``[tune]`` table of a loaded scenario file, with ``overrides`` (key -> value, ``None``:
    not given) from the command line. An absent table gives the defaults (and an empty space)."""
    table = dict(section(data, "tune"))
    for key, value in (overrides or {}).items():
        if value is not None:
            table[key] = value
    return from_dict(TuneConfig, table, "tune")


def key_rows() -> list[dict[str, str]]:
    """Every ``[tune]`` key as documentation rows (the README's table is generated from these):
    the table's own keys, then one ``[[tune.scenario]]``, one ``[[tune.condition]]`` and one
    ``[tune.space]`` entry."""
    from orchard_hil.tune.space import EntrySpec
    from protocols.configfile import describe

    rows = [r for r in describe(TuneConfig, "tune") if r["key"] not in ("tune.scenario", "tune.condition")]
    for row in describe(ScenarioSpec, "tune.scenario[]"):
        if row["key"] == "tune.scenario[].trajectory.kind":
            rows.append(
                {
                    "key": "tune.scenario[].trajectory",
                    "default": "(a table)",
                    "unit": "",
                    "rule": "",
                    "doc": "the scenario's [trajectory] table: the trajectory.* keys",
                }
            )
        elif not row["key"].startswith("tune.scenario[].trajectory."):
            rows.append(row)
    rows += describe(ConditionSpec, "tune.condition[]")
    rows += describe(EntrySpec, "tune.space.KEY")
    return rows
