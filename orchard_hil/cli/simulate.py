"""``orchard-hil simulate [SCENARIO.toml]``: the closed loop on a simulated clock.

Runs one controller (or a ``--compare`` set) against the scenario's reference with the unicycle
plant, prints the docs/CONTROL_LAW.md section 10 metrics per controller (text, or ``--json``), writes
one MCAP session log per controller and, with ``--plot DIR``, Figure-8-style PNGs.
"""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import click

from orchard_hil.control.config import controller_names
from orchard_hil.sim.runner import COMPARISONS, comparison_configs, run_controller
from orchard_hil.sim.scenario import Scenario, load_scenario
from protocols.configfile import to_dict


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


@click.command("simulate")
@click.argument("scenario", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--controller",
    "controller_name",
    metavar="NAME",
    default=None,
    help=f"Controller by its paper name (default: the scenario's). One of: {', '.join(controller_names())}.",
)
@click.option(
    "--compare",
    type=click.Choice(COMPARISONS),
    default=None,
    help="reaching-laws: ERL/PRL/DPRL/Improved DPRL with TVITSM; surfaces: TVITSM/SMC/ISMC/ITSMC "
    "with Improved DPRL. Both add the pure pursuit baseline.",
)
@click.option(
    "--rate", type=float, default=None, metavar="HZ", help="Controller rate [Hz] (default: [simulate].rate)."
)
@click.option(
    "--duration",
    type=float,
    default=None,
    metavar="S",
    help="Horizon [s] (default: [simulate].duration, else the trajectory's).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON.")
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    metavar="DIR",
    help="Write PNG figures (trajectories, errors, v and w, d(theta_d)/dt, s1-s3) into DIR.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    metavar="DIR",
    help="Directory for the MCAP logs (default: [simulate].output_dir/<scenario>).",
)
@click.option("--no-log", is_flag=True, help="Do not write MCAP logs.")
def simulate(
    scenario: Path | None,
    controller_name: str | None,
    compare: str | None,
    rate: float | None,
    duration: float | None,
    as_json: bool,
    plot_dir: Path | None,
    out_dir: Path | None,
    no_log: bool,
) -> None:
    """Simulate SCENARIO (default: the paper's sine, section 3.1) in closed loop and print the
    tracking metrics per controller. Deterministic: the same config gives the same numbers."""
    sc = load_scenario(scenario) if scenario is not None else Scenario(name="paper_sine")
    sc = sc.with_overrides(rate=rate, duration=duration)
    base = sc.controller.named(controller_name) if controller_name else sc.controller
    configs = comparison_configs(base, compare) if compare else [base]
    from tqdm import tqdm

    results = []
    with tqdm(
        configs,
        desc="simulate",
        unit="run",
        disable=not sys.stderr.isatty() or len(configs) == 1,
        leave=False,
    ) as bar:
        for cfg in bar:
            bar.set_postfix_str(cfg.name)
            results.append(run_controller(sc, cfg))
    logs: dict[str, str] = {}
    if not no_log:
        from orchard_hil.sim.session_log import write_run

        directory = out_dir if out_dir is not None else sc.simulate.output_dir / sc.name
        command = "orchard-hil " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        for r, cfg in zip(results, configs):
            path = directory / f"{_slug(cfg.name)}.mcap"
            write_run(path, r, config=sc.resolved() | {"controller": to_dict(cfg)}, command=command)
            logs[cfg.name] = str(path)
    from orchard_hil.sim.report import format_table, results_json

    if as_json:
        click.echo(json.dumps(results_json(results, sc.name, logs), indent=2))
    else:
        sim = sc.simulate
        header = (
            f"{sc.name}: {results[0].run.t[-1]:g} s at {sim.rate:g} Hz, plant RK4 step <= "
            f"{sim.plant_step:g} s" + (", heading disturbance on" if sim.disturbance.enabled else "")
        )
        click.echo(format_table(results, header))
    for name, shown in logs.items():
        click.echo(f"log: {shown} ({name})", err=True)
    if plot_dir is not None:
        from orchard_hil.sim.plots import plot_runs

        files = plot_runs(results, plot_dir, sc.name)
        click.echo(
            f"wrote {len(files)} figure(s) to {plot_dir}: {', '.join(f.name for f in files)}", err=True
        )
