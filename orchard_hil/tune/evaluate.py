"""One trial's runs: the config with candidate gains over scenarios x seeds x conditions.

Each run is the closed loop of :mod:`orchard_hil.twin`: the live host ``Tick`` (estimator,
controller, supervisor, limits) against the emulator's ``World`` (physics, sensors, faults) on a
simulated clock, deterministic per seed. Nothing of the control path is rebuilt here: a candidate
is a config (the starting file with ``controller.*`` keys replaced), loaded by the host's own loader,
so a candidate the loader refuses is refused the same way (and pruned by the study).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emulator.config import DisturbanceConfig, EmulatorConfig, PoseConfig, with_chassis_file
from orchard_hil.config import HostConfig, apply_overrides, host_config_from_dict
from orchard_hil.control.config import ReachingKind
from orchard_hil.errors import OrchardHilError
from orchard_hil.log.records import CommandRecord, SlidingRecord, TrackingRecord
from orchard_hil.trajectory import make_trajectory
from orchard_hil.tune.config import ConditionSpec, TuneConfig, load_tune_config
from orchard_hil.tune.score import RunFigures, RunSamples, mean_figures, run_objective, score_run
from orchard_hil.tune.space import SearchSpace, parse_space
from protocols.configfile import ConfigError, from_dict, load_toml, section

logger = logging.getLogger(__name__)


class TuneError(OrchardHilError):
    """A tuning job that cannot run: a bad chassis file, an unreachable Ray cluster, a study that
    does not fit the config (another space or sampler under the same name)."""


@dataclass(frozen=True)
class Case:
    """One run of a trial."""

    scenario: str
    seed: int
    condition: str
    host: HostConfig
    emulator: EmulatorConfig
    duration: float  # [s] simulated at most (the run ends when the supervisor stops)
    disturbance: float  # [rad/s] M of Eq. (12) acting in this run (0: none)

    @property
    def label(self) -> str:
        return f"{self.scenario}/{self.condition}/seed {self.seed}"


@dataclass(frozen=True)
class TrialScore:
    """A trial's runs and what the study sees of them."""

    runs: tuple[tuple[str, RunFigures], ...]  # (case label, figures)
    figures: dict[str, float]  # means over the runs (see score.mean_figures)
    objective: float  # [m] the weighted single objective (failed: failed_score)
    failed: str  # the first failed run's reason, '' when none failed

    def values(self, cfg: TuneConfig) -> float | tuple[float, float]:
        """The study's objective value(s) for this trial."""
        if not cfg.multi_objective:
            return self.objective
        if self.failed:
            return (cfg.failed_score, cfg.failed_chattering)
        return (self.figures["cross_track_rms"], self.figures["chattering"])


@dataclass(frozen=True)
class Problem:
    """Everything a trial needs, loaded from the config file: rebuilt in every worker process."""

    path: Path
    raw: dict[str, Any]  # the file's tables (overrides applied)
    host: HostConfig  # the starting config
    emulator: EmulatorConfig  # its [emulator] table (with the chassis file over it)
    tune: TuneConfig
    space: SearchSpace

    @classmethod
    def load(
        cls,
        path: Path,
        *,
        chassis: Path | None = None,
        tune_overrides: Mapping[str, Any] | None = None,
    ) -> Problem:
        """Load and check everything; every bad input raises ConfigError or TuneError (one line)."""
        raw = load_toml(path)
        host = host_config_from_dict(raw, str(path))
        emulator = from_dict(EmulatorConfig, section(raw, "emulator"), "emulator")
        if chassis is not None:
            try:
                emulator = with_chassis_file(emulator, chassis)
            except ConfigError as err:
                text = str(err)
                raise TuneError(
                    f"--chassis: {text if str(chassis) in text else f'{chassis}: {text}'}"
                ) from None
        tune = load_tune_config(raw, dict(tune_overrides or {}))
        space = parse_space(tune.space, host.controller)
        problem = cls(path, raw, host, emulator, tune, space)
        for condition in tune.conditions():
            problem.condition_emulator(emulator, condition)  # a condition the model cannot take: now
        return problem

    # -- the runs of a trial ------------------------------------------------------------------
    def candidate(self, params: Mapping[str, Any]) -> HostConfig:
        """The starting config with the candidate's controller keys; ConfigError when the loader's
        conditions refuse it."""
        data = apply_overrides(self.raw, self.space.overrides(params))
        return host_config_from_dict(data, str(self.path))

    def condition_emulator(self, emu: EmulatorConfig, c: ConditionSpec) -> EmulatorConfig:
        """``emu`` under condition ``c``."""
        if c.latency > 0:
            latency = emu.chassis.command_latency + c.latency
            emu = dataclasses.replace(emu, chassis=dataclasses.replace(emu.chassis, command_latency=latency))
        if c.gnss_sigma is not None:
            emu = dataclasses.replace(emu, gnss=dataclasses.replace(emu.gnss, sigma_horizontal=c.gnss_sigma))
        if c.gnss_outage is not None:
            emu = dataclasses.replace(emu, faults=dataclasses.replace(emu.faults, gnss_outage=c.gnss_outage))
        if c.disturbance > 0:
            start, end = c.disturbance_window
            emu = dataclasses.replace(
                emu, disturbance=DisturbanceConfig(c.disturbance, c.disturbance_frequency, start, end)
            )
        return emu

    def cases(self, host: HostConfig, seeds: tuple[int, ...]) -> list[Case]:
        """The runs of ``host`` over the scenarios x ``seeds`` x conditions, conditions outermost
        (so a trial's first runs already cover every scenario and seed at the nominal condition)."""
        scenarios: list[tuple[str, HostConfig, PoseConfig]] = []
        if self.tune.own_trajectory:
            scenarios.append(("own", host, self.emulator.initial_pose))
        for s in self.tune.scenario:
            h = dataclasses.replace(host, trajectory=s.trajectory)
            ref = make_trajectory(s.trajectory, self.path.parent).sample(0.0)
            fwd, left, dtheta = s.initial_offset
            c, sn = math.cos(ref.theta), math.sin(ref.theta)
            theta = math.atan2(math.sin(ref.theta + dtheta), math.cos(ref.theta + dtheta))
            scenarios.append(
                (s.name, h, PoseConfig(ref.x + c * fwd - sn * left, ref.y + sn * fwd + c * left, theta))
            )
        out = []
        for cond in self.tune.conditions():
            for name, h, pose in scenarios:
                traj = make_trajectory(h.trajectory, self.path.parent)
                for seed in seeds:
                    emu = dataclasses.replace(self.emulator, seed=seed, initial_pose=pose)
                    emu = self.condition_emulator(emu, cond)
                    out.append(
                        Case(
                            name,
                            seed,
                            cond.name,
                            h,
                            emu,
                            traj.duration + self.tune.tail,
                            emu.disturbance.amplitude,
                        )
                    )
        return out

    def transient(self, host: HostConfig) -> float:
        return self.tune.transient if self.tune.transient is not None else host.check.transient

    def run_case(self, case: Case) -> RunFigures:
        """Simulate one run and score it."""
        samples = simulate(case, self.transient(case.host), self.path.parent)
        ctl = case.host.controller
        k42 = (
            ctl.improved_dprl.k42[2]
            if ctl.kind == "sliding_mode" and ctl.reaching_law is ReachingKind.IMPROVED_DPRL
            else None
        )
        return score_run(
            samples, max_cross_track=self.tune.max_cross_track, disturbance=case.disturbance, k42=k42
        )

    def iter_runs(self, host: HostConfig, seeds: tuple[int, ...]) -> Iterator[tuple[Case, RunFigures]]:
        """Each case's figures as it finishes; a run that raises is a failed run, never an error."""
        for case in self.cases(host, seeds):
            try:
                figures = self.run_case(case)
            except Exception as err:  # a candidate that breaks the simulation fails, the study goes on
                logger.exception("run %s raised", case.label)
                figures = RunFigures(math.inf, math.inf, math.inf, math.inf, 1.0, 0.0, f"error: {err!r}")
            yield case, figures

    def evaluate(
        self,
        host: HostConfig,
        seeds: tuple[int, ...],
        *,
        report: Callable[[int, float], None] | None = None,
        stop_on_failure: bool = True,
    ) -> TrialScore:
        """The score of ``host`` over its runs. ``report(step, running objective)`` after each run
        (the study's pruner may raise from it); the first failed run ends a trial."""
        runs: list[tuple[str, RunFigures]] = []
        failed = ""
        for step, (case, figures) in enumerate(self.iter_runs(host, seeds)):
            runs.append((case.label, figures))
            if figures.failed:
                failed = failed or f"{case.label}: {figures.failed}"
                if stop_on_failure:
                    break
                continue
            if report is not None:
                report(step, float(np.mean([run_objective(f, self.tune.weights) for _, f in runs])))
        ok = [f for _, f in runs if not f.failed]
        figures_mean = mean_figures(ok) if ok else {}
        objective = (
            self.tune.failed_score
            if failed
            else float(np.mean([run_objective(f, self.tune.weights) for _, f in runs]))
        )
        return TrialScore(tuple(runs), figures_mean, objective, failed)


def simulate(case: Case, transient: float, base_dir: Path) -> RunSamples:
    """Run ``case`` in the closed loop of :mod:`orchard_hil.twin` and take the scored samples."""
    from orchard_hil.run.supervisor import State
    from orchard_hil.twin import closed_loop

    run = closed_loop(case.host, case.emulator, duration=case.duration, base_dir=base_dir)
    sup = run.tick.supervisor
    t_track = next((tr.t for tr in sup.transitions if tr.state is State.TRACKING), None)
    trajectory = run.trajectory
    path = trajectory.path_points(0.05)
    dist = case.emulator.disturbance
    t_l: list[float] = []
    xy_l: list[tuple[float, float]] = []
    theta_e: list[float] = []
    w_l: list[float] = []
    limited: list[bool] = []
    s3_l: list[float] = []
    finished = False
    if t_track is not None:
        start = t_track + transient
        for truth, out in zip(run.truth, run.outputs):
            if out.state not in (State.TRACKING, State.DEGRADED) or truth[0] < start:
                continue
            tracking = next((r for r in out.records if isinstance(r, TrackingRecord)), None)
            command = next((r for r in out.records if isinstance(r, CommandRecord)), None)
            if tracking is None or command is None:
                continue
            sliding = next((r for r in out.records if isinstance(r, SlidingRecord)), None)
            t_l.append(truth[0])
            xy_l.append((truth[1], truth[2]))
            theta_e.append(tracking.theta_e)
            w_l.append(out.w)
            limited.append(abs(command.v - command.v_raw) > 1e-9 or abs(command.w - command.w_raw) > 1e-9)
            s3_l.append(sliding.s3 if sliding is not None else 0.0)
        finished = any("end of trajectory" in tr.reason for tr in sup.transitions)
    t = np.asarray(t_l)
    return RunSamples(
        t=t,
        xy=np.asarray(xy_l, dtype=float).reshape(-1, 2),
        theta_e=np.asarray(theta_e),
        w=np.asarray(w_l),
        limited=np.asarray(limited, dtype=bool),
        s3=np.asarray(s3_l),
        disturbed=(t >= dist.start) & (t <= dist.end) if dist.amplitude > 0 else np.zeros(len(t), dtype=bool),
        path=path,
        end_state=sup.state.value,
        end_reason=sup.reason,
        finished=finished,
    )
