"""What the benchmarks that set this tree beside older worktrees share (``bench_log_kick.py``,
``bench_tick_ab.py``, ``bench_tick_instructions.py``): their command line, the closed loop recorded
once with this tree and replayed by each side, the sides' alternation, and a tree's commit.

Imports nothing of the project at module level: a child process imports this file from this tree
while the tree it measures comes first on its path.
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from orchard_hil.config import HostConfig

#: this tree (the "new" side)
HERE = Path(__file__).resolve().parent.parent

T = TypeVar("T")


def parser(doc: str | None, old: Path, old_help: str) -> argparse.ArgumentParser:
    """The shared options: ``--old`` worktree(s), ``--scenario``, ``--seconds`` of closed loop to
    record, and the hidden ones a benchmark passes to its own child process."""
    ap = argparse.ArgumentParser(description=(doc or "").split("\n")[0])
    ap.add_argument("--old", type=Path, nargs="+", default=[old], help=old_help)
    ap.add_argument("--scenario", default="ci_short.toml", help="file under configs/")
    ap.add_argument("--seconds", type=float, default=10.0, help="[s] simulated closed loop to record")
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--inputs", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    return ap


def sides(olds: list[Path]) -> dict[str, Path]:
    """Name -> tree of the sides: ``old`` (``old1``, ``old2``, ... for several), then ``new``, this tree."""
    named = {f"old{k + 1}" if len(olds) > 1 else "old": old.resolve() for k, old in enumerate(olds)}
    return named | {"new": HERE}


def record(scenario: str, seconds: float, path: Path) -> tuple[HostConfig, int]:
    """Run ``scenario``'s closed loop (the real Tick against the emulator's World) for ``seconds``
    with this tree and pickle its TickInputs to ``path``; its host config and the tick count."""
    from orchard_hil.twin import closed_loop, load

    host, emu = load(scenario)
    run = closed_loop(host, emu, duration=seconds)
    path.write_bytes(pickle.dumps(run.inputs))
    return host, len(run.inputs)


def alternate(
    sides: dict[str, Path],
    rounds: int,
    run: Callable[[Path], T],
    after_round: Callable[[int, dict[str, list[T]], float], None] | None = None,
) -> tuple[dict[str, list[T]], list[float]]:
    """``run`` of each side's tree per round, the order reversed every other round (so a trend of
    the machine's load falls on all sides alike); each side's results and the load average after
    each round. ``after_round(r, results, load)`` reports as it goes."""
    names = list(sides)
    results: dict[str, list[T]] = {name: [] for name in names}
    loads: list[float] = []
    for r in range(rounds):
        for name in names if r % 2 == 0 else names[::-1]:
            results[name].append(run(sides[name]))
        loads.append(os.getloadavg()[0])
        if after_round is not None:
            after_round(r, results, loads[-1])
    return results, loads


def commit(tree: Path) -> str:
    """The short hash of ``tree``'s HEAD (uncommitted changes not shown)."""
    done = subprocess.run(
        ["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    return done.stdout.strip()
