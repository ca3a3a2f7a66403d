"""``orchard-hil run``: track a trajectory on a robot (or the emulator) at a fixed rate."""

from __future__ import annotations

import sys
from pathlib import Path

import click


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, readable=False, path_type=Path),
    help="Scenario/robot TOML file (every option below can be set there; the command line wins).",
)
@click.option(
    "--port",
    help=(
        "Chassis port: /dev/ttyUSB0, spy:///dev/ttyUSB0, socketcan:can0, slcan:/dev/ttyACM0@115200, ... "
        "[link.port]"
    ),
)
@click.option("--gnss", help="GNSS receiver serial port (NMEA 0183) [gnss.port]")
@click.option("--baudrate", type=int, help="Chassis serial baud rate [link.baudrate, bit/s]")
@click.option(
    "--trajectory",
    "trajectory_file",
    type=click.Path(dir_okay=False, readable=False, path_type=Path),
    help="Waypoint CSV to track instead of the config's trajectory [trajectory.waypoints.file]",
)
@click.option(
    "--speed", type=float, help="Path speed for a waypoint trajectory [trajectory.waypoints.speed, m/s]"
)
@click.option("--rate", type=float, help="Control loop rate, 20-1000 [loop.rate_hz, Hz]")
@click.option(
    "--log",
    "log_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Session log path (default: logs/<UTC time>.mcap) [log.path]",
)
@click.option(
    "--on-fault",
    type=click.Choice(["exit", "wait"]),
    default="exit",
    show_default=True,
    help=(
        "After a fault stop: end the session, or hold the robot stopped and wait for the operator (r + "
        "Enter)."
    ),
)
@click.option("--live", is_flag=True, help="Stream the session to Foxglove over WebSocket while driving.")
@click.option(
    "--live-host", default="127.0.0.1", show_default=True, help="Address the live viewer server binds."
)
@click.option(
    "--live-port", default=8765, show_default=True, type=int, help="Port of the live viewer server."
)
@click.option("--json", "as_json", is_flag=True, help="Print the end-of-session summary as JSON.")
@click.option("-q", "--quiet", is_flag=True, help="No status line or event lines, only the summary.")
def run(
    config_path: Path | None,
    port: str | None,
    gnss: str | None,
    baudrate: int | None,
    trajectory_file: Path | None,
    speed: float | None,
    rate: float | None,
    log_path: Path | None,
    on_fault: str,
    live: bool,
    live_host: str,
    live_port: int,
    as_json: bool,
    quiet: bool,
) -> None:
    """Track a trajectory with the dual-loop sliding-mode controller on a real chassis.

    Opens the chassis link and the GNSS port, checks the chassis' protocol fingerprint, waits for a
    ready pose estimate, enables the chassis and tracks at a fixed rate, logging everything to one MCAP
    file. Ctrl-C ramps the robot to rest, disables the chassis and closes the log.

    \b
    Example:
      orchard-hil run --port /dev/ttyUSB0 --gnss /dev/ttyACM0 --config configs/robot.toml
    """
    overrides = {
        "link.port": port,
        "gnss.port": gnss,
        "link.baudrate": baudrate,
        # absolute: a path given here is relative to the working directory, not to the config's
        "trajectory.waypoints.file": str(trajectory_file.absolute()) if trajectory_file else None,
        "trajectory.waypoints.speed": speed,
        "loop.rate_hz": rate,
        "log.path": str(log_path) if log_path else None,
    }
    if trajectory_file is not None:
        overrides["trajectory.kind"] = "waypoints"
    # the config (file and options) is loaded before the session's modules are imported: a bad one
    # is reported in a third of the start-up (the session imports the EKF, whose filterpy imports
    # scipy.stats)
    from orchard_hil.config import load_host_config

    cfg, resolved = load_host_config(config_path, overrides)
    from orchard_hil.run.main import run_config

    code = run_config(
        cfg,
        resolved,
        config_path.parent if config_path else None,
        on_fault=on_fault,
        live=live,
        live_host=live_host,
        live_port=live_port,
        as_json=as_json,
        quiet=quiet,
    )
    sys.exit(code)
