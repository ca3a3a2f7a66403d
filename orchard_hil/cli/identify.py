"""``orchard-hil identify SESSION.mcap``: a model of the chassis from one logged drive.

Fits the skid-steer chassis model (docs/CHASSIS_MODEL.md) to the session's commands, wheel
odometry, gyro, Status counter echoes and GNSS (:mod:`orchard_hil.identify`), prints each parameter
with its 95 % interval (or names it unidentifiable) and the free-run validation on the last 30 %.
``--out`` writes a chassis file that ``orchard-hil emulate --chassis`` and the what-if re-run read
as is. Bad input: one line, exit code 2, nothing written.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from orchard_hil.errors import OrchardHilError


@click.command("identify")
@click.argument("session", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "out_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write the identified chassis file here (for emulate --chassis and the what-if re-run).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the identification as JSON (for scripts).")
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write PNG figures of measured against predicted wheel speeds and yaw rate into DIR.",
)
def identify(session: Path, out_path: Path | None, as_json: bool, plot_dir: Path | None) -> None:
    """Identify the chassis (per-side lag, delay, gain, acceleration limit; latency; effective track
    width; ICR offset and skid; gyro scale and bias) from a logged SESSION (record the drive of
    configs/identify_drive.toml)."""
    from orchard_hil.identify.pipeline import identify as run_identify
    from orchard_hil.identify.report import chassis_file, table, to_json
    from orchard_hil.identify.session import read_session_data
    from orchard_hil.log import read_session

    if not session.is_file():
        raise OrchardHilError(f"{session}: no such session log")
    data = read_session_data(read_session(session))
    result = run_identify(data)
    text = chassis_file(result, data.track_width, session.name) if out_path is not None else None
    if as_json:
        click.echo(json.dumps(to_json(result), indent=2))
    else:
        for line in table(result):
            click.echo(line)
    if plot_dir is not None:
        from orchard_hil.identify.plot import write_plots

        for path in write_plots(result, plot_dir):
            click.echo(f"wrote {path}", err=True)
    if out_path is not None and text is not None:
        try:
            out_path.parent.mkdir(parents=True, exist_ok=True)
            tmp = out_path.with_name(out_path.name + ".tmp")
            tmp.write_text(text)
            tmp.replace(out_path)
        except OSError as err:
            raise OrchardHilError(f"{out_path}: cannot write the chassis file ({err.strerror})") from None
        click.echo(f"chassis file: {out_path}", err=True)
    sys.stdout.flush()
