"""``orchard-hil emulate``: start the software chassis (``python3 -m emulator``) as a child process.

Relays its port lines (``chassis serial: /dev/pts/7``, ``gnss serial: /dev/pts/8``, ``ready``) and
its summary, forwards Ctrl-C and SIGTERM to it, and always stops it before returning. Options not
listed here (fault injection: ``--drop``, ``--latency``, ``--reboot-at``...) are passed through;
``python3 -m emulator --help`` lists them.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import click

from orchard_hil.errors import OrchardHilError

#: how long the child may take to open its ports and print ``ready`` [s]
START_TIMEOUT = 20.0
#: how long it may take to exit after SIGTERM before it is killed [s]
STOP_TIMEOUT = 5.0


@dataclass
class EmulatorProcess:
    """A running ``python3 -m emulator``. ``ports`` maps a port line's name to its port string
    (``{"chassis serial": "/dev/pts/7", "gnss serial": "/dev/pts/8"}``)."""

    process: subprocess.Popen[str]
    ports: dict[str, str] = field(default_factory=dict)

    @property
    def chassis(self) -> str:
        """The port string the host passes to ``open_link`` (serial path or ``slcan:...``)."""
        return self.ports.get("chassis serial") or self.ports["chassis can"]

    @property
    def gnss(self) -> str:
        return self.ports["gnss serial"]

    def stop(self) -> int:
        """SIGTERM, wait, kill if it does not exit; the child's exit code."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode


def start_emulator(args: list[str], echo=None) -> EmulatorProcess:
    """Start ``python3 -m emulator ARGS`` and read its port lines up to ``ready``.

    ``echo(line)`` is called with each line. Raises OrchardHilError when the child exits (or
    prints something unexpected) before it is ready; the child is stopped in that case.
    """
    process = subprocess.Popen(
        [sys.executable, "-m", "emulator", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        bufsize=1,
    )
    emulator = EmulatorProcess(process)
    errors: list[str] = []
    ready = threading.Event()

    def relay_stderr() -> None:
        # held back until the child is ready: a refused start becomes our one error line
        for line in process.stderr:  # type: ignore[union-attr]
            if ready.is_set():
                sys.stderr.write(line)
                sys.stderr.flush()
            else:
                errors.append(line.rstrip("\n"))

    relay = threading.Thread(target=relay_stderr, name="emulator-stderr", daemon=True)
    relay.start()
    try:
        for line in process.stdout:  # type: ignore[union-attr]
            line = line.rstrip("\n")
            if echo is not None:
                echo(line)
            if line == "ready":
                for held in errors:
                    sys.stderr.write(held + "\n")
                ready.set()
                return emulator
            name, sep, port = line.partition(": ")
            if not sep:
                raise OrchardHilError(f"emulator printed an unexpected line: {line!r}")
            emulator.ports[name] = port
        code = process.wait()
        relay.join(timeout=2.0)
        reason = next((e[len("error: ") :] for e in reversed(errors) if e.startswith("error: ")), "")
        raise OrchardHilError(
            f"emulator: {reason}" if reason else f"emulator exited with code {code} before it was ready"
        )
    except BaseException:
        emulator.stop()
        raise


@click.command(context_settings={"ignore_unknown_options": True, "help_option_names": ["-h", "--help"]})
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Scenario or emulator TOML (its [emulator] table).",
)
@click.option(
    "--chassis",
    "chassis_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Chassis file laid over the scenario's [emulator] table (configs/chassis_heavy.toml, "
    "or what `orchard-hil identify --out` wrote).",
)
@click.option(
    "--link",
    type=click.Choice(["serial", "can", "socketcand"]),
    default="serial",
    show_default=True,
    help="Chassis on a serial pty, on CAN through an emulated slcan adapter, or on a CAN bus "
    "served by socketcand on 127.0.0.1.",
)
@click.option("--duration", type=float, help="Stop after this many seconds [s].")
@click.option(
    "--truth",
    "truth_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Record the ground truth to this MCAP file.",
)
@click.option(
    "--check",
    "check_scenario",
    type=click.Path(dir_okay=False, exists=False, path_type=Path),
    default=None,
    metavar="SCENARIO",
    help="Run the whole system: the emulator, then the real `orchard-hil run` against it in another "
    "process; score the run against the truth with the scenario's [check] bounds (exit 1 if not met).",
)
@click.option(
    "--log",
    "log_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="With --check: the host's session log (default: logs/check-<scenario>-<link>.mcap).",
)
@click.argument("emulator_args", nargs=-1, type=click.UNPROCESSED)
def emulate(
    config_path: Path | None,
    chassis_path: Path | None,
    link: str,
    duration: float | None,
    truth_path: Path | None,
    check_scenario: Path | None,
    log_path: Path | None,
    emulator_args: tuple[str, ...],
) -> None:
    """Start the software chassis and print where to connect, one line per port.

    Other options go to the emulator as they are: --seed, --drop, --corrupt, --latency,
    --disconnect, --gnss-outage, --gnss-outage-mode, --rtk-float, --reboot-at, --lose-enables
    (see python3 -m emulator --help).

    \b
    With --check SCENARIO (the CI job), e.g.
      orchard-hil emulate --check configs/ci_short.toml [--link can] [--chassis configs/chassis_heavy.toml]
    """
    if chassis_path is not None:
        if not chassis_path.is_file():
            raise OrchardHilError(f"{chassis_path}: no such chassis file")
        emulator_args = ("--chassis", str(chassis_path), *emulator_args)
    if check_scenario is not None:
        from orchard_hil.run.check import run_check

        if not check_scenario.is_file():
            raise OrchardHilError(f"{check_scenario}: no such scenario file")
        log = log_path or Path("logs") / f"check-{check_scenario.stem}-{link}.mcap"
        sys.exit(
            run_check(
                check_scenario,
                link=link,
                log_path=log,
                emulator_args=list(emulator_args),
                echo=click.echo,
                start_emulator=start_emulator,
            )
        )
    args = ["--link", link, *emulator_args]
    if config_path is not None:
        args += ["--config", str(config_path)]
    if duration is not None:
        args += ["--duration", str(duration)]
    if truth_path is not None:
        args += ["--truth", str(truth_path)]
    running: list[EmulatorProcess] = []
    stop_signals: list[int] = []

    def forward(signum: int, _frame: object) -> None:
        stop_signals.append(signum)
        if running:
            running[0].process.send_signal(signum)

    # installed before the child starts, so a Ctrl-C while it opens its ports stops it too
    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        running.append(start_emulator(args, echo=click.echo))
        if stop_signals:
            running[0].process.send_signal(stop_signals[0])
        code = running[0].process.wait()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        code = running[0].stop() if running else 0
    if code != 0:
        raise OrchardHilError(f"emulator exited with code {code}")
