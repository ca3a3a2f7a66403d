"""``orchard-hil replay SESSION.mcap``: report on a logged session; plots and CSV on request.

The report goes to stdout (text, or JSON with ``--json``); files written are listed on stderr. A
file cut short (crash, kill -9) is read up to its last complete chunk and the report says so.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:  # imported where used: ``replay --help`` and a refused option load no numpy
    from orchard_hil.log import Session
    from orchard_hil.replay.channels import Channels
    from orchard_hil.replay.report import SessionReport


def load(path: str | Path, *, progress: bool) -> tuple[Session, Channels, SessionReport]:
    """Read a session, collect its channels and compute its report (one scan + one decoding pass)."""
    from orchard_hil.log import read_session
    from orchard_hil.replay.channels import collect
    from orchard_hil.replay.report import report_session

    session = read_session(path, progress=progress)
    channels = collect(session, progress=progress)
    return session, channels, report_session(session, channels=channels)


@click.command("replay")
@click.argument("session", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (for scripts).")
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write PNG figures (path, errors, commands, sliding variables, loop timing) into DIR.",
)
@click.option(
    "--csv",
    "csv_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write one CSV per channel into DIR.",
)
@click.option(
    "--rerun",
    is_flag=True,
    help="Feed the logged tick inputs through the estimator and controller again; compare the commands.",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help=(
        "With --rerun: re-run with this config (other gains, another reaching law) instead of the logged one."
    ),
)
@click.option(
    "--out",
    "out_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="With --rerun: the re-run's session log (default: SESSION.rerun.mcap).",
)
@click.option(
    "--what-if",
    "whatif_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Re-simulate the session closed loop on a twin of its chassis, with the logged config and with "
    "this one; print logged, twin (logged config) and twin (this config) side by side.",
)
@click.option(
    "--chassis",
    "chassis_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="With --what-if: the chassis table of the twin (orchard-hil identify --out writes one).",
)
@click.option(
    "--progress/--no-progress",
    default=None,
    help="Show a progress bar on stderr (default: when stderr is a terminal).",
)
def replay(
    session: Path,
    as_json: bool,
    plot_dir: Path | None,
    csv_dir: Path | None,
    rerun: bool,
    config_path: Path | None,
    out_path: Path | None,
    whatif_path: Path | None,
    chassis_path: Path | None,
    progress: bool | None,
) -> None:
    """Report on a logged SESSION: channels, supervisor events, faults, loop, link, estimator and
    tracking metrics (IAE/ISE/ITAE, cross-track, settling times, chattering).

    With --rerun, the logged inputs go through a fresh tick, open loop (the robot's motion is the
    recorded one): with the session's own config the commands must be identical bit for bit (exit
    code 1 if not); with --config OTHER.toml it shows what OTHER would have commanded.

    With --what-if OTHER.toml, the session is re-simulated closed loop on a twin (the chassis of
    --chassis, the session's trajectory, start pose, sensor noise and residual disturbance): how
    OTHER would have tracked.
    """
    if (config_path or out_path) and not rerun:
        raise click.UsageError("--config and --out go with --rerun")
    if chassis_path is not None and whatif_path is None:
        raise click.UsageError("--chassis goes with --what-if")
    if whatif_path is not None and rerun:
        raise click.UsageError("--what-if and --rerun are different re-runs: give one")
    show = sys.stderr.isatty() if progress is None else progress
    if whatif_path is not None:
        from orchard_hil.replay.whatif import format_whatif, what_if, whatif_json

        report_w = what_if(session, whatif_path, chassis_path=chassis_path, progress=show)
        click.echo(json.dumps(whatif_json(report_w), indent=2) if as_json else format_whatif(report_w))
        return
    if rerun and config_path is not None:
        # the other config is checked before the session is read (seconds for a long log)
        from orchard_hil.config import load_host_config

        load_host_config(config_path)
    sess, channels, report = load(session, progress=show)
    if rerun:
        sys.exit(
            _rerun(sess, report, config_path, out_path or session.with_suffix(".rerun.mcap"), show, as_json)
        )
    from orchard_hil.replay.report import format_report, report_json

    if as_json:
        click.echo(json.dumps(report_json(report), indent=2))
    else:
        click.echo(format_report(report))
    if plot_dir is not None:
        from orchard_hil.replay.plots import config_datum, write_plots

        files = write_plots(channels, plot_dir, datum=config_datum(sess.config))
        click.echo(
            f"wrote {len(files)} figure(s) to {plot_dir}: {', '.join(f.name for f in files)}", err=True
        )
    if csv_dir is not None:
        from orchard_hil.replay.csv_export import export_csv

        files = export_csv(sess, csv_dir, progress=show)
        click.echo(f"wrote {len(files)} CSV file(s) to {csv_dir}", err=True)
    if report.truncated:
        click.echo(
            f"note: {session} was cut short ({report.problem}); this reports what was recovered", err=True
        )


def _rerun(
    sess: Session,
    report: SessionReport,
    config_path: Path | None,
    out_path: Path,
    progress: bool,
    as_json: bool,
) -> int:
    from orchard_hil.replay.compare import (
        OPEN_LOOP_NOTE,
        commanded_figures,
        compare_commands,
        format_command_comparison,
        format_commanded,
    )
    from orchard_hil.replay.report import metric_values, report_json
    from orchard_hil.run.rerun import rerun

    result = rerun(sess, out_path, config_path=config_path, progress=progress)
    other, _, other_report = load(result.path, progress=progress)
    comparison = compare_commands(sess, other)
    logged_cmd = commanded_figures(metric_values(report))
    rerun_cmd = commanded_figures(metric_values(other_report))
    if as_json:
        click.echo(
            json.dumps(
                {
                    "rerun": str(result.path),
                    "config": result.config_source,
                    "open_loop": True,
                    "note": OPEN_LOOP_NOTE,
                    "ticks": result.ticks,
                    "identical": comparison.identical,
                    "first_difference": comparison.first_difference,
                    "max_abs_difference": comparison.max_abs_difference,
                    "logged": report_json(report),
                    "commanded": {"logged": logged_cmd, "rerun": rerun_cmd},
                },
                indent=2,
            )
        )
    else:
        click.echo(f"re-ran {result.ticks} ticks with {result.config_source}, open loop: {result.path}")
        click.echo(format_command_comparison(comparison))
        if config_path is not None:
            click.echo(format_commanded(logged_cmd, rerun_cmd))
            click.echo(OPEN_LOOP_NOTE)
    if config_path is None and not comparison.identical:
        return 1
    return 0
