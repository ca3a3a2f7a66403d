"""``orchard-hil replay SESSION.mcap``: report on a logged session; plots and CSV on request.

The report goes to stdout (text, or JSON with ``--json``); files written are listed on stderr. A
file cut short (crash, kill -9) is read up to its last complete chunk and the report says so.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from orchard_hil.log import Session, read_session
from orchard_hil.replay.channels import Channels, collect
from orchard_hil.replay.report import SessionReport, format_report, report_json, report_session


def load(path: str | Path, *, progress: bool) -> tuple[Session, Channels, SessionReport]:
    """Read a session, collect its channels and compute its report (one scan + one decoding pass)."""
    session = read_session(path, progress=progress)
    channels = collect(session, progress=progress)
    return session, channels, report_session(session, channels=channels)


@click.command("replay")
@click.argument("session", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (for scripts).")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Write PNG figures (path, errors, commands, sliding variables, loop timing) into DIR.")
@click.option("--csv", "csv_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Write one CSV per channel into DIR.")
@click.option("--progress/--no-progress", default=None,
              help="Show a progress bar on stderr (default: when stderr is a terminal).")
def replay(session: Path, as_json: bool, plot_dir: Path | None, csv_dir: Path | None, progress: bool | None) -> None:
    """Report on a logged SESSION: channels, supervisor events, faults, loop, link, estimator and
    tracking metrics (IAE/ISE/ITAE, cross-track, settling times, chattering)."""
    show = sys.stderr.isatty() if progress is None else progress
    sess, channels, report = load(session, progress=show)
    if as_json:
        click.echo(json.dumps(report_json(report), indent=2))
    else:
        click.echo(format_report(report))
    if plot_dir is not None:
        from orchard_hil.replay.plots import config_datum, write_plots

        files = write_plots(channels, plot_dir, datum=config_datum(sess.config))
        click.echo(f"wrote {len(files)} figure(s) to {plot_dir}: {', '.join(f.name for f in files)}", err=True)
    if csv_dir is not None:
        from orchard_hil.replay.csv_export import export_csv

        files = export_csv(sess, csv_dir, progress=show)
        click.echo(f"wrote {len(files)} CSV file(s) to {csv_dir}", err=True)
    if report.truncated:
        click.echo(f"note: {session} was cut short ({report.problem}); this reports what was recovered", err=True)
