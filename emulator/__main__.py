"""``python3 -m emulator``: serve the software chassis and GNSS receiver in real time.

Prints one line per port (``chassis serial: /dev/pts/7``, ``chassis can: slcan:/dev/pts/7@1000000``
or ``chassis can: socketcand:127.0.0.1:PORT/can0``, then ``gnss serial: /dev/pts/8``), then
``ready``, flushed; runs until ``--duration`` or Ctrl-C / SIGTERM (exit 0) and prints a one-line
summary to stderr. ``--chassis FILE`` lays a chassis file over the config. Bad input: one line,
exit code 2.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from pathlib import Path
from typing import Any

import click

from emulator.config import EmulatorConfig, load_emulator_config, with_chassis_file
from emulator.errors import EmulatorError
from emulator.pacing import realtime_threads
from protocols.configfile import ConfigError, from_dict, to_dict
from protocols.errors import ProtocolError

USER_ERRORS = (EmulatorError, ConfigError, ProtocolError)


def parse_window(text: str | None, option: str) -> list[float] | None:
    """``"START:END"`` [s] -> [start, end]; None stays None."""
    if text is None:
        return None
    try:
        start, end = (float(part) for part in text.split(":"))
    except ValueError:
        raise ConfigError(f"{option}: expected START:END in seconds, got {text!r}") from None
    return [start, end]


def _without_none(data: dict[str, Any]) -> dict[str, Any]:
    return {k: _without_none(v) if isinstance(v, dict) else v for k, v in data.items() if v is not None}


def apply_overrides(
    config: EmulatorConfig, overrides: dict[str, dict[str, Any]], seed: int | None
) -> EmulatorConfig:
    """``config`` with command-line values replacing its own, validated like the file was."""
    data = _without_none(to_dict(config))  # TOML has no null: an absent key is the None default
    for table, values in overrides.items():
        data[table].update({k: v for k, v in values.items() if v is not None})
    if seed is not None:
        data["seed"] = seed
    return from_dict(EmulatorConfig, data, "emulator")


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Scenario or emulator TOML; its [emulator] table (defaults for what it leaves out).",
)
@click.option(
    "--chassis",
    "chassis_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Chassis file (an [emulator.chassis] table, optionally [emulator.terrain] and "
    "[emulator.imu]) laid over the config's: e.g. configs/chassis_heavy.toml or identify's --out.",
)
@click.option(
    "--link",
    type=click.Choice(["serial", "can", "socketcand"]),
    default="serial",
    show_default=True,
    help="serial: COBS frames on a pty; can: an slcan USB-CAN adapter emulated on a pty; "
    "socketcand: a CAN bus served on 127.0.0.1 for python-can's socketcand interface.",
)
@click.option(
    "--duration", type=click.FloatRange(min=0, min_open=True), help="Stop after this many seconds [s]."
)
@click.option(
    "--truth",
    "truth_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Record the ground truth to this MCAP file.",
)
@click.option("--seed", type=click.IntRange(min=0), help="Seed of every random draw (overrides the config).")
@click.option("--drop", type=float, help="Chance a chassis frame is lost, each direction [-].")
@click.option("--corrupt", type=float, help="Chance per wire byte of a flipped bit [-].")
@click.option("--latency", type=float, help="Added one-way delay of chassis frames [s].")
@click.option("--disconnect", metavar="START:END", help="Chassis link silent in this window [s].")
@click.option("--gnss-outage", metavar="START:END", help="GNSS outage window [s].")
@click.option(
    "--gnss-outage-mode",
    type=click.Choice(["silent", "no_fix"]),
    help="What the receiver sends in an outage.",
)
@click.option("--rtk-float", metavar="START:END", help="GNSS in RTK float in this window [s].")
@click.option("--reboot-at", type=float, help="The chassis restarts at this time [s].")
@click.option(
    "--lose-enables", type=click.IntRange(min=0), help="Lose the host's first N ENABLE frames on the wire."
)
@click.option(
    "--faults-from",
    type=click.Choice(["start", "host"]),
    help="Fault times count from the emulator's start or the host's first frame.",
)
def main(
    config_path: Path | None,
    chassis_path: Path | None,
    link: str,
    duration: float | None,
    truth_path: Path | None,
    seed: int | None,
    drop: float | None,
    corrupt: float | None,
    latency: float | None,
    disconnect: str | None,
    gnss_outage: str | None,
    gnss_outage_mode: str | None,
    rtk_float: str | None,
    reboot_at: float | None,
    lose_enables: int | None,
    faults_from: str | None,
) -> None:
    """Serve a software STM32 chassis and RTK GNSS receiver speaking the real protocols."""
    from emulator.server import EmulatorServer  # after argument parsing: --help stays fast

    faults = {
        "drop_probability": drop,
        "corrupt_rate": corrupt,
        "latency": latency,
        "disconnect": parse_window(disconnect, "--disconnect"),
        "gnss_outage": parse_window(gnss_outage, "--gnss-outage"),
        "gnss_outage_mode": gnss_outage_mode,
        "rtk_float": parse_window(rtk_float, "--rtk-float"),
        "reboot_at": reboot_at,
        "lose_enables": lose_enables,
        "times_from": faults_from,
    }
    config = load_emulator_config(config_path)
    if chassis_path is not None:
        config = with_chassis_file(config, chassis_path)
    config = apply_overrides(config, {"faults": faults}, seed)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    # the server's notes for whoever watches the emulator (when the fault times started), one line each
    notes = logging.StreamHandler(sys.stderr)
    notes.setFormatter(logging.Formatter("emulator: %(message)s"))
    server_log = logging.getLogger("emulator.server")
    server_log.addHandler(notes)
    server_log.setLevel(logging.INFO)
    server_log.propagate = False
    with EmulatorServer(config, link, truth_path=truth_path) as server:  # type: ignore[arg-type]
        for line in server.port_lines():
            click.echo(line)
        if config.server.realtime_priority:
            click.echo(f"scheduler: {realtime_threads(config.server.realtime_priority)}", err=True)
        click.echo("ready")
        sys.stdout.flush()
        summary = server.run(duration, stop)
    click.echo(summary.line(), err=True)


def run(argv: list[str] | None = None) -> None:
    """Entry point: user errors as one line, exit code 2; Ctrl-C and SIGTERM exit 0."""
    try:
        main.main(args=argv, prog_name="python3 -m emulator", standalone_mode=False)
    except click.ClickException as err:  # usage errors too: one line, not click's three
        hint = " (see --help)" if isinstance(err, click.UsageError) else ""
        click.echo(f"error: {err.format_message()}{hint}", err=True)
        sys.exit(err.exit_code)
    except USER_ERRORS as err:
        click.echo(f"error: {err}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        sys.exit(0)
    except click.exceptions.Exit as err:
        sys.exit(err.exit_code)
    except BrokenPipeError:
        sys.exit(1)
    sys.exit(0)


if __name__ == "__main__":
    run()
