"""``orchard-hil tune CONFIG.toml``: search the controller's gains on the chassis model.

Reads ``[tune]`` (runs, conditions, weights) and ``[tune.space]`` (the keys searched) from CONFIG,
runs an Optuna study whose trials run the closed loop (the live tick against the emulator's world
on a simulated clock), then re-scores the winner and the starting config on held-out seeds and
writes the tuned config (``--out``) and the report (``--report DIR``, ``--json``).
"""

from __future__ import annotations

import json
import logging
import math
import signal
import sys
from pathlib import Path
from typing import Any

import click

from orchard_hil.errors import OrchardHilError

logger = logging.getLogger(__name__)


def _say(text: str) -> None:
    click.echo(text, err=True)


class Progress:
    """A progress bar with the best score on a terminal; one line per finished trial elsewhere."""

    def __init__(self, total: int, done: int, best: float | None, multi: bool, quiet: bool) -> None:
        from tqdm import tqdm

        self.tty = sys.stderr.isatty() and not quiet
        self.quiet = quiet
        self.best = best
        self.multi = multi
        self.bar = tqdm(
            total=total, initial=done, desc="tune", unit="trial", disable=not self.tty, leave=False
        )
        self._show()

    def _show(self) -> None:
        if self.best is not None:
            self.bar.set_postfix_str(f"best {self.best:.4g} m")

    def trial(self, t: Any) -> None:
        objective = t.user_attrs.get("objective")
        state = t.state.name.lower()
        failed = t.user_attrs.get("failed", "")
        if state == "complete" and not failed and objective is not None:
            self.best = objective if self.best is None else min(self.best, objective)
        self.bar.update(1 if state in ("complete", "pruned") else 0)
        self._show()
        if not self.tty and not self.quiet:
            if state == "fail":
                what = "its process stopped (a kill or a lost node); its parameters are tried again"
            elif state == "complete" and not failed:
                what = f"objective {objective:.4g} m"
            else:
                what = f"failed: {failed}" if failed else t.user_attrs.get("pruned", state)
            best = f" (best {self.best:.4g} m)" if self.best is not None else ""
            _say(f"trial {t.number} {state}: {what}{best}")

    def close(self) -> None:
        self.bar.close()


@click.command("tune")
@click.argument("config_path", metavar="CONFIG.toml", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--chassis",
    "chassis_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Chassis model file (its [emulator] tables) over the config's [emulator].",
)
@click.option(
    "--trials", type=int, default=None, metavar="N", help="Finished trials to run to ([tune] trials)."
)
@click.option("--jobs", type=int, default=None, metavar="N", help="Trial processes ([tune] jobs).")
@click.option("--sampler", type=click.Choice(["tpe", "cmaes", "nsga2"]), default=None, help="[tune] sampler.")
@click.option("--seed", type=int, default=None, metavar="N", help="Sampler seed ([tune] seed).")
@click.option(
    "--storage",
    default=None,
    metavar="URL",
    help="Optuna storage (sqlite:///tune.db): the study survives Ctrl-C and kills and resumes.",
)
@click.option(
    "--study", "study_name", default=None, metavar="NAME", help="Study name (default: the config's stem)."
)
@click.option(
    "--ray",
    "ray_address",
    default=None,
    metavar="ADDRESS",
    help="Run the trials as Ray tasks on the cluster at HOST:PORT (or auto).",
)
@click.option(
    "--out",
    "out_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="FILE.toml",
    help="Write the tuned config.",
)
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    metavar="DIR",
    help="Write PNG figures and report.json into DIR.",
)
@click.option(
    "--compare",
    "compare_paths",
    multiple=True,
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="FILE.toml",
    help="Also re-score this config's [controller] on the held-out seeds (repeatable).",
)
@click.option("--no-holdout", is_flag=True, help="Skip the held-out re-score.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--quiet", is_flag=True, help="No progress output.")
def tune(
    config_path: Path,
    chassis_path: Path | None,
    trials: int | None,
    jobs: int | None,
    sampler: str | None,
    seed: int | None,
    storage: str | None,
    study_name: str | None,
    ray_address: str | None,
    out_path: Path | None,
    report_dir: Path | None,
    compare_paths: tuple[Path, ...],
    no_holdout: bool,
    as_json: bool,
    quiet: bool,
) -> None:
    """Tune the [controller] keys of [tune.space] in CONFIG.toml on the emulated chassis."""
    from orchard_hil.config import host_config_from_dict
    from orchard_hil.tune.evaluate import Problem, TuneError
    from protocols.configfile import load_toml

    # -- everything is checked before anything is written -------------------------------------
    overrides: dict[str, Any] = {"trials": trials, "jobs": jobs, "sampler": sampler, "seed": seed}
    problem = Problem.load(config_path, chassis=chassis_path, tune_overrides=overrides)
    cfg = problem.tune
    compares: dict[str, Any] = {}
    for path in compare_paths:
        raw = dict(problem.raw)
        raw["controller"] = load_toml(path).get("controller", {})
        compares[path.stem] = host_config_from_dict(raw, str(path))
    if out_path is not None:
        if out_path.resolve() == config_path.resolve():
            raise OrchardHilError(f"--out {out_path}: is the input config; write the tuned one elsewhere")
        if not out_path.parent.is_dir():
            raise OrchardHilError(f"--out {out_path}: directory {out_path.parent} does not exist")
    if report_dir is not None and report_dir.exists() and not report_dir.is_dir():
        raise OrchardHilError(f"--report {report_dir}: exists and is not a directory")
    # Optuna only now: a refused config or option is reported without its import
    import optuna

    from orchard_hil.tune.output import (
        Holdout,
        best_trial,
        front_trials,
        importances,
        ok_trials,
        trial_row,
        write_plots,
        write_tuned_config,
    )
    from orchard_hil.tune.study import (
        FINISHED,
        Poller,
        WorkerSpec,
        check_ray_reachable,
        check_storage_url,
        open_study,
        run_local,
        run_ray,
        run_trials,
        temporary_storage,
    )

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM stops the study as Ctrl-C does
    if storage is not None:
        check_storage_url(storage)
    if ray_address is not None:
        check_ray_reachable(ray_address)
    name = study_name or config_path.stem
    parallel = cfg.jobs > 1 or ray_address is not None

    with temporary_storage(storage, parallel) as url:
        spec = WorkerSpec(
            config=config_path.resolve(),
            chassis=chassis_path.resolve() if chassis_path is not None else None,
            tune_overrides={k: v for k, v in overrides.items() if v is not None},
            storage=url,
            study=name,
            trials=cfg.trials,
        )
        study = open_study(problem, spec, create=True)
        done = len(study.get_trials(deepcopy=False, states=FINISHED))
        previous = ok_trials(study)
        progress = Progress(
            cfg.trials,
            done,
            previous[0].user_attrs["objective"] if previous else None,
            cfg.multi_objective,
            quiet or as_json,
        )
        if done and not quiet:
            _say(f"study {name}: resuming with {done} finished trial(s)")
        interrupted = False
        try:
            if not parallel:
                run_trials(problem, study, cfg.trials, progress.trial)
            else:
                specs = [
                    WorkerSpec(**{**spec.__dict__, "worker": i, "kill_with_parent": ray_address is None})
                    for i in range(cfg.jobs)
                ]
                poller = Poller(study, progress.trial)
                if ray_address is not None:
                    run_ray(ray_address, specs, poller)
                else:
                    run_local(specs, poller)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            progress.close()
        finished = len(study.get_trials(deepcopy=False, states=FINISHED))
        if interrupted:
            where = (
                f" in {storage}: run the same command to resume" if storage else " (no --storage: not kept)"
            )
            _say(f"interrupted: study {name} has {finished} finished trial(s){where}")
            sys.exit(130)

        best = best_trial(study)
        if best is None:
            raise TuneError(f"study {name}: none of {finished} trial(s) finished without failing or pruning")
        best_host = problem.candidate(best.params)
        best_overrides = problem.space.overrides(best.params)
        start_trials = [t for t in study.trials if t.user_attrs.get("start") and t.user_attrs.get("figures")]
        start_objective = start_trials[0].user_attrs.get("objective") if start_trials else None

        holdout = None
        if not no_holdout and cfg.holdout_seeds:
            if not quiet and not as_json:
                _say(f"re-scoring on held-out seeds {', '.join(map(str, cfg.holdout_seeds))} ...")
            columns = {"start": problem.host, "tuned": best_host, **compares}
            holdout = Holdout(
                cfg.holdout_seeds,
                {
                    n: problem.evaluate(h, cfg.holdout_seeds, stop_on_failure=False)
                    for n, h in columns.items()
                },
            )
        imp = importances(study)
        ok = ok_trials(study)
        front = front_trials(ok) if ok else []
        files: list[str] = []
        if out_path is not None:
            start_text = f", start {start_objective:.4g} m" if start_objective is not None else ""
            held = ""
            if holdout is not None:
                t_ct = holdout.scores["tuned"].figures.get("cross_track_rms", math.nan)
                s_ct = holdout.scores["start"].figures.get("cross_track_rms", math.nan)
                held = f"; held-out cross-track RMS {t_ct:.4g} m (start {s_ct:.4g} m)"
            objective = best.user_attrs["objective"]
            comment = (
                f"tuned: study {name} trial {best.number}, objective {objective:.4g} m{start_text}{held}"
            )
            header = [
                f"Tuned by `orchard-hil tune {config_path}`: study {name!r}, {finished} finished trials,",
                f"sampler {cfg.sampler}, search seeds {list(cfg.seeds)}, "
                f"held-out seeds {list(cfg.holdout_seeds)};"
                + (f" chassis {chassis_path}." if chassis_path else ""),
            ]
            write_tuned_config(problem, out_path, best_overrides, comment, header)
            files.append(str(out_path))
        report: dict[str, Any] = {
            "study": name,
            "storage": storage,
            "sampler": cfg.sampler,
            "trials": {
                "finished": finished,
                "complete": len([t for t in study.trials if t.state.name == "COMPLETE"]),
                "pruned": len([t for t in study.trials if t.state.name == "PRUNED"]),
                "failed": len([t for t in study.trials if t.user_attrs.get("failed")]),
            },
            "space": [p.describe() for p in problem.space.parameters],
            "best": trial_row(best) | {"overrides": best_overrides},
            "start": trial_row(start_trials[0]) if start_trials else None,
            "best_trials": [trial_row(t) for t in ok[:5]],
            "pareto_front": [trial_row(t) for t in front],
            "importances": imp,
            "holdout": holdout.as_json() if holdout is not None else None,
        }
        if report_dir is not None:
            files += [str(p) for p in write_plots(study, report_dir, holdout)]
            (report_dir / "report.json").write_text(
                json.dumps(report | {"files": files}, indent=2, default=str)
            )
            files.append(str(report_dir / "report.json"))
        report["files"] = files

    if as_json:
        click.echo(json.dumps(report, indent=2, default=str))
        return
    t = report["trials"]
    click.echo(
        f"study {name}: {finished} finished trials ({t['complete']} complete, {t['pruned']} pruned, "
        f"{t['failed']} failed), sampler {cfg.sampler}"
    )
    click.echo("best trials (search seeds " + ", ".join(map(str, cfg.seeds)) + "):")
    click.echo(f"  {'trial':>5} {'objective':>10} {'xt_rms':>8} {'hdg_rms':>8} {'chatter':>8}  params")
    for row in report["best_trials"]:
        f = row["figures"]
        params = ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row["params"].items()
        )
        mark = " (start)" if row["start"] else ""
        click.echo(
            f"  {row['number']:>5} {row['objective']:>10.4g} {f['cross_track_rms']:>8.4f} "
            f"{f['heading_rms']:>8.4f} {f['chattering']:>8.3f}  {params}{mark}"
        )
    if front:
        click.echo(
            f"Pareto front (cross-track RMS vs chattering): trials {', '.join(str(r.number) for r in front)}"
        )
    if imp:
        click.echo("importances: " + ", ".join(f"{k} {v:.2f}" for k, v in imp.items()))
    if holdout is not None:
        click.echo(holdout.table())
    for f in files:
        click.echo(f"wrote {f}")
