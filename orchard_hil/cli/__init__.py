"""The ``orchard-hil`` command line: a click group whose subcommands live one per module.

Subcommands are imported lazily (python-can's interface registry idea), so ``orchard-hil --help``
stays fast and a broken optional dependency only affects the command that needs it. User errors
(:data:`orchard_hil.errors.USER_ERRORS`) are shown as one line with exit code 2.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys

import click

from orchard_hil import __version__
from orchard_hil.errors import USER_ERRORS

#: command name -> "module:attribute" of its click command
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": (
        "orchard_hil.cli.simulate:simulate",
        "Closed loop on a simulated clock: controller + unicycle model.",
    ),
    "emulate": (
        "orchard_hil.cli.emulate:emulate",
        "Start the software chassis; with --check, run the host against it.",
    ),
    "run": ("orchard_hil.cli.run:run", "Track a trajectory on a robot (or the emulator) at a fixed rate."),
    "replay": ("orchard_hil.cli.replay:replay", "Report on, plot, export or re-run a logged session."),
    "identify": (
        "orchard_hil.cli.identify:identify",
        "Identify the chassis model from a logged drive; write a chassis file.",
    ),
    "tune": ("orchard_hil.cli.tune:tune", "Search the controller's gains on the chassis model (Optuna)."),
    "config": (
        "orchard_hil.cli.config:config",
        "List every config key with its unit, or check a config file.",
    ),
}


class LazyGroup(click.Group):
    """A group that imports a subcommand's module only when that subcommand is used."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [name for name, (target, _) in COMMANDS.items() if _module_exists(target)]

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        target, _ = COMMANDS[name]
        module_name, attr = target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            if err.name == module_name:
                return None
            raise
        return getattr(module, attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][1]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _module_exists(target: str) -> bool:
    import importlib.util

    module_name = target.split(":", maxsplit=1)[0]
    return importlib.util.find_spec(module_name) is not None


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="orchard-hil")
def cli() -> None:
    """Host-side deployment CLI and hardware-in-the-loop bridge for skid-steer orchard robots."""


def configure_logging() -> None:
    """Diagnostics of the library (``logging.getLogger(__name__)`` in each module, python-can
    style) go to stderr as ``LEVEL logger: message``; warnings and above unless
    ``ORCHARD_HIL_LOG_LEVEL`` (``debug``, ``info``, ...) asks for more. What a command prints for
    its user (results, the console lines) is not logging and is not affected."""
    level = os.environ.get("ORCHARD_HIL_LOG_LEVEL", "warning").upper()
    logging.basicConfig(
        level=getattr(logging, level, logging.WARNING),
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def main(argv: list[str] | None = None) -> None:
    """Console entry point: run the CLI, showing user errors as one line (exit code 2)."""
    configure_logging()
    try:
        cli.main(args=argv, prog_name="orchard-hil", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as err:  # usage errors too: one line, not click's three
        hint = " (see --help)" if isinstance(err, click.UsageError) else ""
        click.echo(f"error: {err.format_message()}{hint}", err=True)
        sys.exit(err.exit_code)
    except USER_ERRORS as err:
        click.echo(f"error: {err}", err=True)
        sys.exit(2)
    except click.exceptions.Exit as err:
        sys.exit(err.exit_code)
    except BrokenPipeError:
        sys.exit(1)
    else:
        sys.exit(0)
