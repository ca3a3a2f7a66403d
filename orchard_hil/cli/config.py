"""``orchard-hil config``: every config key with its default and unit, or a file checked and resolved."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.command("config", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("file", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--markdown", is_flag=True, help="Print the key table as Markdown (the README's table).")
def config(file: Path | None, markdown: bool) -> None:
    """Without FILE: list every host config key (default, unit, allowed values, meaning).
    With FILE: validate it and print the resolved config (every key, defaults filled in) as JSON.

    The [emulator] table is read by the emulator process: configs/emulator.toml lists its keys.
    """
    from orchard_hil.config import HostConfig, load_host_config
    from protocols.configfile import describe, markdown_table

    if file is not None:
        _, resolved = load_host_config(file)
        click.echo(json.dumps(resolved, indent=2))
        click.echo(f"{file}: valid", err=True)
        return
    rows = describe(HostConfig)
    if markdown:
        click.echo(markdown_table(rows))
        return
    width = max(len(r["key"]) for r in rows)
    for r in rows:
        unit = f" [{r['unit']}]" if r["unit"] else ""
        rule = f"  ({r['rule']})" if r["rule"] else ""
        click.echo(f"{r['key']:<{width}}  {r['default']}{unit}{rule}  {r['doc']}".rstrip())
