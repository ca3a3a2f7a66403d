"""What a study leaves: the tuned config file, the report (best trials, Pareto front, importances,
the held-out re-score) as text, JSON and PNG."""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from orchard_hil.config import host_config_from_dict
from orchard_hil.tune.evaluate import Problem, TrialScore, TuneError
from orchard_hil.tune.score import FIGURES, pareto_front
from protocols.configfile import ConfigError, load_toml

UNITS = {
    "cross_track_rms": "m",
    "cross_track_max": "m",
    "heading_rms": "rad",
    "chattering": "rad/s^2",
    "at_limit": "-",
    "objective": "m",
}


def ok_trials(study: optuna.Study) -> list[FrozenTrial]:
    """Complete trials that did not fail, best (lowest objective) first."""
    trials = [
        t
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if not t.user_attrs.get("failed") and t.user_attrs.get("figures")
    ]
    return sorted(trials, key=lambda t: t.user_attrs.get("objective", math.inf))


def best_trial(study: optuna.Study) -> FrozenTrial | None:
    """The winner: lowest weighted objective (for NSGA-II: among the Pareto front's trials)."""
    trials = ok_trials(study)
    if not trials:
        return None
    if len(study.directions) > 1:
        front = {t.number for t in front_trials(trials)}
        trials = [t for t in trials if t.number in front]
    return trials[0]


def front_trials(trials: Sequence[FrozenTrial]) -> list[FrozenTrial]:
    """The trials on the front of cross-track RMS against chattering."""
    points = [
        (t.user_attrs["figures"]["cross_track_rms"], t.user_attrs["figures"]["chattering"]) for t in trials
    ]
    front = [trials[i] for i in pareto_front(points)]
    return sorted(front, key=lambda t: t.user_attrs["figures"]["cross_track_rms"])


def importances(study: optuna.Study) -> dict[str, float]:
    """Optuna's parameter importances (its default evaluator) for the weighted objective; {} while
    fewer than two trials have finished."""
    trials = ok_trials(study)
    if len(trials) < 2 or not trials[0].params:
        return {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return dict(
                optuna.importance.get_param_importances(
                    study, target=lambda t: t.user_attrs.get("objective", math.inf)
                )
            )
    except (RuntimeError, ValueError):  # every finished trial has the same value
        return {}


def _toml_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


def write_tuned_config(
    problem: Problem, dest: Path, overrides: Mapping[str, Any], comment: str, header: Sequence[str]
) -> None:
    """The input config file with the tuned keys replaced, each with ``comment``; checked to load, then
    moved into place (never half-written)."""
    import tomlkit

    doc = tomlkit.parse(problem.path.read_text(encoding="utf-8"))
    for dotted, value in overrides.items():
        *tables, leaf = dotted.split(".")
        node: Any = doc
        for name in tables:
            if name not in node:
                node[name] = tomlkit.table()
            node = node[name]
        old = node.get(leaf)
        item = tomlkit.item(_toml_value(value))
        was = (
            f"; was {old.unwrap() if hasattr(old, 'unwrap') else old}"
            if old is not None
            else "; was the default"
        )
        item.comment(f"{comment}{was}")
        node[leaf] = item
    text = "\n".join(f"# {line}" for line in header) + "\n" + tomlkit.dumps(doc)
    tmp = dest.with_name(f".{dest.name}.tmp{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    try:
        host_config_from_dict(load_toml(tmp), str(dest))
    except ConfigError as err:
        tmp.unlink()
        raise TuneError(f"the tuned config does not load ({err}): not written") from None
    os.replace(tmp, dest)


@dataclass(frozen=True)
class Holdout:
    """The winner, the start and any --compare configs re-scored on the held-out seeds."""

    seeds: tuple[int, ...]
    scores: dict[str, TrialScore]  # column name -> score

    def as_json(self) -> dict[str, Any]:
        return {
            "seeds": list(self.seeds),
            "configs": {
                name: {
                    "figures": s.figures,
                    "objective": s.objective,
                    "failed": s.failed,
                    "runs": [{"run": label, **f.as_dict()} for label, f in s.runs],
                }
                for name, s in self.scores.items()
            },
        }

    def table(self) -> str:
        names = list(self.scores)
        width = max(12, *(len(n) + 2 for n in names))
        lines = [
            f"{'held-out seeds ' + ', '.join(map(str, self.seeds)):<34}"
            + "".join(f"{n:>{width}}" for n in names)
        ]
        for fig in (*FIGURES, "objective"):
            cells = []
            for n in names:
                s = self.scores[n]
                value = s.objective if fig == "objective" else s.figures.get(fig, math.nan)
                cells.append(f"{value:>{width}.4g}")
            lines.append(f"{fig + ' [' + UNITS[fig] + ']':<34}" + "".join(cells))
        failed = [f"{n}: {s.failed}" for n, s in self.scores.items() if s.failed]
        lines += [f"failed runs: {f}" for f in failed]
        return "\n".join(lines)


def trial_row(t: FrozenTrial) -> dict[str, Any]:
    return {
        "number": t.number,
        "state": t.state.name.lower(),
        "values": t.values,
        "objective": t.user_attrs.get("objective"),
        "figures": t.user_attrs.get("figures", {}),
        "params": t.params,
        "failed": t.user_attrs.get("failed", ""),
        "pruned": t.user_attrs.get("pruned", ""),
        "start": bool(t.user_attrs.get("start")),
    }


def write_plots(study: optuna.Study, directory: Path, holdout: Holdout | None) -> list[Path]:
    """PNG figures: the optimisation history, the parameter importances, the front of cross-track RMS
    against chattering, and the held-out comparison."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    directory.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    trials = ok_trials(study)

    def save(fig: Any, name: str) -> None:
        path = directory / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        files.append(path)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        target = None if len(study.directions) == 1 else (lambda t: t.user_attrs.get("objective", math.inf))
        ax = ovm.plot_optimization_history(study, target=target, target_name="objective [m]")
        save(ax.figure, "history.png")
        imp = importances(study)
        if imp:
            ax = ovm.plot_param_importances(
                study, target=lambda t: t.user_attrs.get("objective", math.inf), target_name="objective [m]"
            )
            save(ax.figure, "importances.png")
    if trials:
        fig, ax = plt.subplots(figsize=(6, 4.5))
        xs = [t.user_attrs["figures"]["cross_track_rms"] for t in trials]
        ys = [t.user_attrs["figures"]["chattering"] for t in trials]
        ax.scatter(xs, ys, s=12, color="0.6", label="trials")
        front = front_trials(trials)
        ax.plot(
            [t.user_attrs["figures"]["cross_track_rms"] for t in front],
            [t.user_attrs["figures"]["chattering"] for t in front],
            "o-",
            color="C3",
            label="Pareto front",
        )
        start = [t for t in trials if t.user_attrs.get("start")]
        if start:
            f = start[0].user_attrs["figures"]
            ax.scatter([f["cross_track_rms"]], [f["chattering"]], marker="s", s=60, color="C0", label="start")
        ax.set_xlabel("cross-track RMS [m]")
        ax.set_ylabel("chattering of w [rad/s^2]")
        ax.set_xscale("log")
        ax.set_title(f"study {study.study_name}: {len(trials)} trials")
        ax.legend()
        save(fig, "pareto.png")
    if holdout is not None:
        fig, axes = plt.subplots(1, 3, figsize=(10, 3.5))
        names = list(holdout.scores)
        for ax, fig_name in zip(axes, ("cross_track_rms", "heading_rms", "chattering")):
            ax.bar(
                names,
                [holdout.scores[n].figures.get(fig_name, math.nan) for n in names],
                color=["C0", "C3", "C2", "C1"][: len(names)],
            )
            ax.set_title(f"{fig_name} [{UNITS[fig_name]}]")
            ax.tick_params(axis="x", rotation=20)
        fig.suptitle(f"held-out seeds {', '.join(map(str, holdout.seeds))}")
        save(fig, "holdout.png")
    return files
