"""How well the closed-loop what-if predicts another config: predicted against actually run.

    python3 benchmarks/whatif_study.py [--chassis configs/chassis_heavy.toml] [--seeds 8]
                                       [--twin-seeds 12] [--given-only] [--keep DIR] [--reuse DIR]

On a chassis unlike the default (configs/chassis_heavy.toml: 120 ms lag, 30 ms command latency,
ICR skid), for pairs (config A logged, config B predicted):

1. A is run for real: ``orchard-hil emulate --check SCENARIO_A --chassis CHASSIS --seed 1`` (real
   time, real protocol over a pty) and its session log is A's "first drive";
2. ``orchard-hil replay A.mcap --what-if SCENARIO_B --chassis CHASSIS`` predicts B (the twin, the
   median over ``--twin-seeds`` noise realisations); with ``orchard_hil.identify`` in the build it is
   predicted a second time on the chassis identified from A's log itself;
3. B is run for real ``--seeds`` times (emulator seeds 2, 3, ...), each scored by ``emulate --check``.

Prints, per pair, the predicted and the actual true cross-track RMS and heading error RMS (actual:
the median and every seed's figure), each median's interval and the verdict below; and the
twin's own error on A (twin with A's config against A's logged run). Every figure is printed,
misses included. Each real run takes ~30-60 s of wall time; the default study is 34 of them
(~36 s each here), and about a minute of twin per pair and chassis at 12 seeds.
``--sensitivity LOG`` instead runs only the twin (no real runs): the slow outer loop on the given
chassis over ``--twin-seeds`` seeds with the host ticking on a perfect clock or at LOG's logged tick
times, and with 0, 5, 10 and 20 ms of link delay added (fixed, and 3.4 ms as an exponentially
distributed delay per command), to show which of the twin's inputs move its figures.
``--identified-only`` predicts on the identified chassis only. ``--guard-sweep 0,0.1,0.3`` runs only
the twin: ci_short with each ``controller.rest_guard_speed`` (docs/CONTROL_LAW.md Eq. R1-R2) on the
chassis over ``--twin-seeds`` seeds, and counts the runs that turn the reference round.
``--set KEY=VALUE`` sets a dotted key in every config (``--set controller.rest_guard_speed=0``: the
study without the guard); ``--real-only`` makes only the real runs and prints their ``--phases``.
``--keep DIR`` keeps the configs, the logs and ``runs.json`` (every real run's figures); ``--reuse
DIR`` takes the real runs a former ``--keep DIR`` holds instead of running them again, so two
builds of the twin are compared on the same real runs.

Statistics (decided before the runs they judge, from the spread of the three real seeds 2-4 kept in
an earlier run; see ``STATISTICS`` below, printed with the results):

- Each figure is a median, given with its distribution-free interval: the order statistics
  [x_(k), x_(n+1-k)] with coverage 1 - 2 P(Bin(n, 1/2) <= k - 1) >= 90 % of the population median
  (``orchard_hil.twin.statistics.median_interval``). No normality: the heading RMS is heavy-tailed
  and two-moded (a damped run near 0.05 rad or a saturated limit cycle near 0.3-0.5 rad), where a
  mean +- sd or a normal bootstrap misstates the interval.
- How many: the median of n draws has a standard error of about 1.25 CV / sqrt(n) (CV = sd / mean
  of one draw), so a 90 % interval of +-10 % (half the 20 % band, which leaves room for the other
  side's interval) needs n ~ (1.64 * 1.25 * CV / 0.10)^2 = 4.2 * (10 CV)^2. The three real seeds
  gave CV ~0.05 (paper gains, heading) to ~0.25 (shipped, cross-track) and ~0.3-0.4 (shipped, slow
  and differentiator_r = 100, heading; the slow loop's seed 1 at 0.055 against 0.32-0.44 is the
  other mode): n = 1 to 3 for the narrow figures, 25-70 for the heading of three of the four B's.
  At ~40 s a real run, 4 B configs x 25 runs is over an hour; the study's budget (~40 min on a
  shared machine) holds 8 real runs of each B (seeds 2-9: three kept, five new) = 20 new runs.
  That decides the narrow figures; for the heading of the spread configs it is expected NOT to: the
  verdict then says so instead of calling a coin toss a hit or a miss.
- The twin: a what-if at 20 seeds took over 7 min of this shared machine per pair and chassis
  (both columns, 26 s runs), over the budget with the identified-chassis predictions beside; so
  12 twin seeds (90 % interval [x_(3), x_(10)], coverage 96.1 %), the prediction's interval about
  the real one's / 1.2, and ``--given-only`` (the given chassis only) for the budgeted run. The
  figure this fixes is the twin's median, which a 12-seed run had moved 0.178 -> 0.326 rad from a
  5-seed one: the interval printed beside it says how far it can still move.
- Verdict per figure, from the two intervals: the relative error e = pred / real - 1 lies, as far
  as the intervals tell, in [pred_lo / real_hi - 1, pred_hi / real_lo - 1]. "within 20 %" when that
  whole range is inside [-20 %, +20 %]; "outside" when none of it is; otherwise "undecided: the
  intervals cannot tell" (always so when the real interval alone spans more than the band,
  real_hi / real_lo > 1.2 / 0.8). A pair is within when both its figures are.

Where the spread comes from (``--phases DIR...``: every kept log's heading error split at the
trajectory's final deceleration, 18.94 s of ci_short's 20.53 s; docs/CHASSIS_MODEL.md has the
figures): in the runs whose heading RMS is high, most of it (53-94 % of the squared error, the paper
gains aside) is the last 1.6 s, where the robot ahead of a reference coming to rest makes Eq. (9)
turn the heading command round (|theta_e| ~ pi: "reversed"). The same seed run twice for real lands
on either side (slow outer loop seed 7: 0.054 and 0.500 rad), so real-time timing tips it as much as the
noise does; the twin, deterministic per seed, spreads over its seeds as the real runs do. So the
what-if predicts a distribution, and each pair also prints (rules fixed before these results):

- the exact two-sample Kolmogorov-Smirnov test at 5 % of the twin's seeds against the real runs,
  per figure, with the smallest D it can reject at these sizes (0.62 for 12 and 8: it sees a gross
  mismatch only);
- the reversals, twin against real, by Fisher's exact test;
- the heading RMS before the final deceleration, with the median-interval verdict above.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomlkit

from orchard_hil.config import load_host_config
from orchard_hil.log import Session, read_session
from orchard_hil.replay.whatif import WhatIfReport, logged_heading_phases, what_if
from orchard_hil.trajectory import make_trajectory
from orchard_hil.trajectory.base import Trajectory
from orchard_hil.twin.statistics import (
    HeadingPhases,
    MedianInterval,
    distribution_test,
    fisher_exact,
    median_interval,
    rank_p_value,
)

REPO = Path(__file__).resolve().parent.parent

SCENARIO = REPO / "configs" / "ci_short.toml"

#: configs as dotted-key changes to configs/ci_short.toml (the shipped, deployed tuning)
VARIANTS: dict[str, dict[str, Any]] = {
    "shipped": {},
    "slow outer loop (k = 0.6, 0.6, 3)": {"controller.channels.k": [0.6, 0.6, 3.0]},
    "paper gains (k = 3, 3, 3)": {"controller.channels.k": [3.0, 3.0, 3.0]},
    "differentiator_r = 100": {"controller.differentiator_r": 100.0},
}
PAIRS = [
    ("shipped", "slow outer loop (k = 0.6, 0.6, 3)"),
    ("shipped", "paper gains (k = 3, 3, 3)"),
    ("shipped", "differentiator_r = 100"),
    ("slow outer loop (k = 0.6, 0.6, 3)", "shipped"),
]
GOAL = 0.20  # relative error of the prediction
COVERAGE = 0.90  # least coverage of each median's order-statistic interval
STATISTICS = (
    "statistics (fixed before these runs, see the docstring): each figure is a median with its "
    f"order-statistic interval (coverage >= {100 * COVERAGE:.0f} %, exact coverage printed); verdict from "
    "the two intervals: within 20 % / outside / undecided: the intervals cannot tell"
)


@dataclass(frozen=True)
class Actual:
    """What one real ``emulate --check`` run scored."""

    true_cross_track_rms: float  # [m]
    heading_rms: float  # [rad]
    log: Path

    def phases(self) -> HeadingPhases:
        """Where this run's heading RMS comes from (read from its log)."""
        host = load_host_config(SCENARIO)[0]
        trajectory = make_trajectory(host.trajectory, SCENARIO.parent)
        return logged_heading_phases(read_session(self.log), trajectory, host.check.transient)


def write_variant(
    name: str, overrides: dict[str, Any], twin_seeds: int, out: Path, twin: dict[str, Any] | None = None
) -> Path:
    doc = tomlkit.parse(SCENARIO.read_text())
    for dotted, value in overrides.items():
        *tables, key = dotted.split(".")
        node: Any = doc
        for t in tables:
            node = node[t]
        node[key] = value
    doc["twin"] = {"seeds": twin_seeds, **(twin or {})}
    path = out / (re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_") + ".toml")
    path.write_text(tomlkit.dumps(doc))
    return path


def figure(text: str, name: str) -> float:
    m = re.search(rf"^\S+\s+{re.escape(name)}\s+([-0-9.eE+naN]+)", text, re.M)
    return float(m.group(1)) if m else math.nan


def emulate_check(scenario: Path, chassis: Path, seed: int, log: Path) -> Actual:
    """One real run, scored by ``emulate --check`` (its printed figures)."""
    cmd = [
        sys.executable,
        "-m",
        "orchard_hil",
        "emulate",
        "--check",
        str(scenario),
        "--chassis",
        str(chassis),
        "--log",
        str(log),
        "--seed",
        str(seed),
    ]
    run = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    text = run.stdout + run.stderr
    if run.returncode not in (0, 1):
        raise SystemExit(f"emulate --check failed ({run.returncode}): {text[-2000:]}")
    return Actual(figure(text, "true cross-track RMS [m]"), figure(text, "heading error RMS [rad]"), log)


def rel(predicted: float, actual: float) -> float:
    return (predicted - actual) / actual if actual and math.isfinite(actual) else math.nan


def distribution(rep: WhatIfReport, actual: list[Actual]) -> str:
    """The twin's figures of B over its seeds (median [min-max]) beside the real runs' and how many
    real runs fall inside the twin's range."""
    parts = []
    for key, name, unit in (("true_cross_track_rms", "cross-track", "m"), ("heading_rms", "heading", "rad")):
        twin = [getattr(s, key) for s in rep.twin_other.per_seed]
        real = [getattr(a, key) for a in actual]
        lo, hi = min(twin), max(twin)
        inside = sum(lo <= v <= hi for v in real)
        parts.append(
            f"{name} twin {statistics.median(twin):.4f} [{lo:.4f}-{hi:.4f}] vs real "
            f"{statistics.median(real):.4f} [{min(real):.4f}-{max(real):.4f}] {unit}, "
            f"{inside} of {len(real)} real inside"
        )
    return f"distribution over {len(rep.twin_other.per_seed)} twin seeds: " + "; ".join(parts)


def decomposition(rep: WhatIfReport, real: list[HeadingPhases]) -> str:
    """The distributions compared (KS, exact), and the heading split at the trajectory's final
    deceleration: how many runs turned the reference round (Fisher's exact test), and the heading RMS
    before the deceleration (the order-statistic verdict of the docstring)."""
    twin = rep.twin_other.phases
    parts = []
    for key, name in (("true_cross_track_rms", "cross-track"), ("heading_rms", "heading")):
        test = distribution_test([getattr(s, key) for s in rep.twin_other.per_seed], _real_values[key])
        parts.append(
            f"KS {name}: D {test.d:.2f}, p {test.p_value:.2f} "
            f"({'distributions differ' if test.rejected else 'no difference seen'}; "
            f"D >= {test.critical:.2f} needed at 5 %)"
        )
    k_t, k_r = sum(p.reversed for p in twin), sum(p.reversed for p in real)
    parts.append(
        f"reversed at the end: twin {k_t} of {len(twin)}, real {k_r} of {len(real)} "
        f"(Fisher p {fisher_exact(k_t, len(twin), k_r, len(real)):.2f})"
    )
    p_iv = median_interval([p.cruise_rms for p in twin], COVERAGE)
    r_iv = median_interval([p.cruise_rms for p in real], COVERAGE)
    v, lo_e, hi_e = interval_verdict(p_iv, r_iv)
    share = statistics.median([p.stop_share for p in real])
    parts.append(
        f"heading RMS before the final deceleration: predicted {_iv(p_iv, 'rad')}, real {_iv(r_iv, 'rad')}: "
        f"error {100 * rel(p_iv.median, r_iv.median):+.1f} % (intervals allow {100 * lo_e:+.0f} % to "
        f"{100 * hi_e:+.0f} %): {v}; the deceleration's share of the real squared heading error: median "
        f"{100 * share:.0f} %"
    )
    return "\n    ".join(parts)


_real_values: dict[str, list[float]] = {}


def phase_table(dirs: list[Path]) -> None:
    """Where each kept log's heading RMS comes from, grouped by config and seed (repeats of one seed
    are named CONFIG.seedN.REP.mcap): the finding of the docstring."""
    host = load_host_config(SCENARIO)[0]
    trajectory = make_trajectory(host.trajectory, SCENARIO.parent)
    from orchard_hil.replay.whatif import _transitions, logged_scores, tracking_phase, trajectory_stop

    print(
        f"final deceleration of {SCENARIO.name}'s trajectory from {trajectory_stop(trajectory):.2f} s "
        f"of its {trajectory.duration:.2f} s"
    )
    print(
        "log                                            heading RMS  before decel  decel share  reversed"
        "  turned*  final [m]  onset**"
    )
    groups: dict[str, list[tuple[str, float, HeadingPhases, tuple[float, float]]]] = {}
    for d in dirs:
        for log in sorted(d.glob("*.mcap")):
            if log.name.endswith(".truth.mcap"):
                continue
            session = read_session(log)
            ph = tracking_phase(_transitions(session))
            assert ph is not None
            window = (ph[0] + host.check.transient, ph[1])
            total = logged_scores(session, window, (math.nan, math.nan)).heading_rms
            p = logged_heading_phases(session, trajectory, host.check.transient)
            config = log.name.split(".seed")[0]
            turn = end_of_row(log.with_name(log.name.removesuffix(".mcap") + ".truth.mcap"), trajectory)
            onset = turn_onset(session, ph[0], trajectory)
            groups.setdefault(config, []).append((log.name, total, p, turn))
            print(
                f"{str(d.name + '/' + log.name)[:46]:<46} {total:11.3f} {p.cruise_rms:13.3f} "
                f"{100 * p.stop_share:11.0f} % {'yes' if p.reversed else 'no':>8} "
                f"{turn[0]:8.2f} {turn[1]:10.3f} {onset:9.3f}"
            )
    for config, rows in groups.items():
        totals = [r[1] for r in rows]
        cruise = [r[2].cruise_rms for r in rows]
        turned = [r[3][0] for r in rows]
        final = [r[3][1] for r in rows]
        cv = lambda v: statistics.pstdev(v) / statistics.mean(v)  # noqa: E731
        print(
            f"{config}: {len(rows)} runs, reversed {sum(r[2].reversed for r in rows)}; heading RMS median "
            f"{statistics.median(totals):.3f} CV {cv(totals):.2f}; before the deceleration median "
            f"{statistics.median(cruise):.3f} CV {cv(cruise):.2f}; turned* > pi/2 in "
            f"{sum(t > math.pi / 2 for t in turned)}, median {statistics.median(turned):.2f} rad "
            f"(max {max(turned):.2f}); final position error median {statistics.median(final):.3f} m"
        )
    print(
        "* the largest angle [rad] between the robot's true heading and the path's final heading over the "
        "last 3 s of the truth log (the final deceleration and the stop; the robot is on the last row), "
        "and the true final distance to the path's end"
    )
    print(
        "** the reference's speed [m/s] when |theta_e| first exceeds pi/2 after the final deceleration "
        "begins (to the end of the log; NaN: never): where Eq. (9) turned the request backwards"
    )


def turn_onset(session: Session, tracking_start: float, trajectory: Trajectory) -> float:
    """The reference speed [m/s] at the first |theta_e| > pi/2 of the logged run after the trajectory's
    final deceleration begins; NaN when the heading error never gets there."""
    from orchard_hil.replay.whatif import session_t0_ns, trajectory_stop

    t0, stop = session_t0_ns(session), trajectory_stop(trajectory)
    for m in session.iter_messages("/control/tracking"):
        t = (m.t_ns - t0) / 1e9 - tracking_start
        e = m.payload.get("theta_e")
        if t > stop and e is not None and abs(e) > math.pi / 2:
            return float(trajectory.sample(t).v)
    return math.nan


def end_of_row(truth_log: Path, trajectory: Trajectory) -> tuple[float, float]:
    """From a run's ``.truth.mcap``: the largest |true heading - the path's final heading| [rad] over the
    last 3 s, and the final distance [m] to the path's end. NaN when there is no truth log."""
    if not truth_log.is_file():
        return math.nan, math.nan
    rows = [
        (m.payload["t"], m.payload["x"], m.payload["y"], m.payload["theta"])
        for m in read_session(truth_log).iter_messages("/truth")
    ]
    goal = trajectory.sample(trajectory.duration)
    t_end = rows[-1][0]
    turn = max(abs(math.remainder(th - goal.theta, 2 * math.pi)) for t, _, _, th in rows if t >= t_end - 3.0)
    return turn, math.hypot(rows[-1][1] - goal.x, rows[-1][2] - goal.y)


def _iv(iv: MedianInterval, unit: str) -> str:
    return f"{iv.median:.4f} {unit} [{iv.lo:.4f}-{iv.hi:.4f}] ({100 * iv.coverage:.1f} % of {iv.n})"


def interval_verdict(pred: MedianInterval, real: MedianInterval) -> tuple[str, float, float]:
    """The verdict of the docstring from the prediction's and the real runs' median intervals, and
    the range of the relative error they allow."""
    lo_e = pred.lo / real.hi - 1.0
    hi_e = pred.hi / real.lo - 1.0
    if lo_e >= -GOAL and hi_e <= GOAL:
        return "within 20 %", lo_e, hi_e
    if hi_e < -GOAL or lo_e > GOAL:
        return "outside", lo_e, hi_e
    return "undecided: the intervals cannot tell", lo_e, hi_e


def verdict(e: float) -> str:
    return "n/a" if not math.isfinite(e) else ("within 20 %" if abs(e) <= GOAL else "MISS")


def sensitivity(log: Path, chassis: Path, seeds: int, out: Path) -> None:
    """Which twin inputs matter: host timing and the link delay, on the slow outer loop (B)."""
    import dataclasses

    import numpy as np

    import emulator.world as world_module
    from emulator.config import with_chassis_file
    from orchard_hil.log import read_session
    from orchard_hil.log.records import TrackingRecord
    from orchard_hil.replay.whatif import session_signals, twin_scores
    from orchard_hil.twin import RunOptions, closed_loop, load, with_seed

    name = "slow outer loop (k = 0.6, 0.6, 3)"
    host, emu = load(write_variant(name, VARIANTS[name], seeds, out))
    emu = with_chassis_file(emu, chassis)
    periods = tuple(np.diff(session_signals(read_session(log)).tick_t, prepend=0.0).tolist())
    print(f"twin only: {name} on {chassis.name}, {seeds} seeds; host timing from {log.name}")
    print(
        "setting                                  true cross-track RMS [m]   heading RMS [rad]   limit cycle*"
    )
    receive = world_module.World.receive
    rng = np.random.default_rng(0)

    def jittered(mean: float) -> Any:
        def receive_late(self: Any, message: Any, counter: int = 0, fresh: bool = True) -> None:
            due = self.t + self.config.chassis.command_latency + rng.exponential(mean)
            self._commands.push(due, (message, counter, fresh))

        return receive_late

    settings: list[tuple[str, float, bool, float]] = [
        ("perfect clock, +0 ms", 0.0, False, 0.0),
        ("logged tick times, +0 ms", 0.0, True, 0.0),
        ("perfect clock, +3.4 ms", 0.0034, False, 0.0),
        ("perfect clock, +3.4 ms exponential", 0.0, False, 0.0034),
        ("perfect clock, +5 ms", 0.005, False, 0.0),
        ("perfect clock, +10 ms", 0.010, False, 0.0),
        ("perfect clock, +20 ms", 0.020, False, 0.0),
    ]
    for label, extra, timed, jitter in settings:
        c = emu.chassis
        cfg = dataclasses.replace(
            emu, chassis=dataclasses.replace(c, command_latency=c.command_latency + extra)
        )
        world_module.World.receive = jittered(jitter) if jitter else receive  # type: ignore[method-assign]
        xt, hd, cycles = [], [], 0
        try:
            for seed in range(1, seeds + 1):
                run = closed_loop(
                    host,
                    with_seed(cfg, seed),
                    RunOptions(duration=26.0, command_delay=0, tick_periods=periods if timed else None),
                )
                sc = twin_scores(run, host.check.transient)
                xt.append(sc.true_cross_track_rms)
                hd.append(sc.heading_rms)
                e = [
                    r.theta_e
                    for i, o in zip(run.inputs, run.outputs)
                    for r in o.records
                    if isinstance(r, TrackingRecord) and 12.0 <= i.t < 19.5
                ]
                cycles += float(np.sqrt(np.mean(np.square(e)))) > 0.1
        finally:
            world_module.World.receive = receive  # type: ignore[method-assign]
        print(
            f"{label:<40} {statistics.median(xt):.4f} [{min(xt):.3f}-{max(xt):.3f}]"
            f"      {statistics.median(hd):.3f} [{min(hd):.2f}-{max(hd):.2f}]    {cycles} of {seeds}"
        )
    print("* seeds whose heading error RMS over 12-19.5 s (the second row) exceeds 0.1 rad: the saturated")
    print("  heading limit cycle the real runs fall into (a damped run stays near 0.02-0.05 rad there)")


def guard_sweep(values: list[float], chassis: Path | None, seeds: int) -> None:
    """Twin only: ci_short (the shipped config) with each ``controller.rest_guard_speed`` over ``seeds``
    emulator seeds (docs/CONTROL_LAW.md Eq. R1-R2): how many runs turn the reference round."""
    from emulator.config import with_chassis_file
    from orchard_hil.replay.whatif import twin_heading_phases, twin_scores
    from orchard_hil.twin import RunOptions, closed_loop, load, with_seed

    print(f"twin only: {SCENARIO.name} on {chassis or 'the default chassis'}, seeds 1-{seeds}, 26 s each")
    for value in values:
        host, emu = load(SCENARIO, **{"controller.rest_guard_speed": value})
        if chassis is not None:
            emu = with_chassis_file(emu, chassis)
        hd, xt, final, reversed_runs = [], [], [], 0
        for seed in range(1, seeds + 1):
            run = closed_loop(
                host, with_seed(emu, seed), RunOptions(duration=26.0, command_delay=host.twin.command_delay)
            )
            sc = twin_scores(run, host.check.transient)
            hd.append(sc.heading_rms)
            xt.append(sc.true_cross_track_rms)
            final.append(sc.final_position_error)
            reversed_runs += twin_heading_phases(run, host.check.transient).reversed
        print(
            f"rest_guard_speed {value:.2f} m/s: |theta_e| > pi/2 in {reversed_runs} of {seeds}; heading RMS "
            f"median {statistics.median(hd):.4f} rad [{min(hd):.3f}-{max(hd):.3f}]; true cross-track RMS "
            f"median {statistics.median(xt):.4f} m; final position error median "
            f"{statistics.median(final):.3f} m",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--chassis", type=Path, default=REPO / "configs" / "chassis_heavy.toml")
    ap.add_argument("--seeds", type=int, default=8, help="real runs of each B (emulator seeds 2, 3, ...)")
    ap.add_argument("--twin-seeds", type=int, default=12, help="[twin] seeds of the predictions")
    ap.add_argument("--keep", type=Path, default=None, help="keep configs and logs in this directory")
    ap.add_argument("--reuse", type=Path, default=None, help="real runs kept by an earlier --keep DIR")
    ap.add_argument(
        "--given-only", action="store_true", help="predict on the given chassis only (half the twin runs)"
    )
    ap.add_argument(
        "--identified-only", action="store_true", help="predict on the chassis identified from A's log only"
    )
    ap.add_argument(
        "--phases",
        type=Path,
        nargs="+",
        default=None,
        help="only the heading split of the logs in these dirs",
    )
    ap.add_argument("--sensitivity", type=Path, default=None, help="twin only, host timing from this log")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a dotted key of every config (TOML value), e.g. --set controller.rest_guard_speed=0",
    )
    ap.add_argument(
        "--guard-sweep",
        default=None,
        metavar="V1,V2,...",
        help="twin only: ci_short with each rest_guard_speed [m/s] on --chassis (--chassis none: the "
        "default chassis) over --twin-seeds seeds",
    )
    ap.add_argument(
        "--real-only",
        action="store_true",
        help="only the real runs (A's seed 1 and B's seeds), then the --phases table of them",
    )
    ap.add_argument(
        "--twin",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a [twin] key of the predictions (TOML value), e.g. --twin speed_residual=false",
    )
    args = ap.parse_args()
    twin_keys: dict[str, Any] = {}
    for item in args.twin:
        key, _, value = item.partition("=")
        twin_keys[key.strip()] = tomlkit.parse(f"v = {value}")["v"]
    common: dict[str, Any] = {}
    for item in args.set:
        key, _, value = item.partition("=")
        common[key.strip()] = tomlkit.parse(f"v = {value}")["v"]
    if args.phases is not None:
        phase_table(args.phases)
        return
    if args.guard_sweep is not None:
        chassis = None if str(args.chassis) == "none" else args.chassis
        guard_sweep([float(v) for v in args.guard_sweep.split(",")], chassis, args.twin_seeds)
        return
    if args.sensitivity is not None:
        with tempfile.TemporaryDirectory() as tmp_name:
            sensitivity(args.sensitivity, args.chassis, args.twin_seeds, Path(tmp_name))
        return
    with tempfile.TemporaryDirectory() as tmp_name:
        out = args.keep or Path(tmp_name)
        out.mkdir(parents=True, exist_ok=True)
        files = {
            n: write_variant(n, {**common, **VARIANTS[n]}, args.twin_seeds, out, twin_keys)
            for n in {x for p in PAIRS for x in p}
        }
        print(
            f"chassis {args.chassis}; scenario {SCENARIO.name}; {len(PAIRS)} pairs; B run for real with "
            f"emulator seeds 2-{args.seeds + 1}; predictions: median of {args.twin_seeds} twin seeds"
            + (f"; [twin] {twin_keys}" if twin_keys else "")
            + (f"; every config with {common}" if common else ""),
            flush=True,
        )
        runs: dict[tuple[str, int], Actual] = {}
        kept: dict[str, dict[str, float]] = {}
        if args.reuse is not None and (args.reuse / "runs.json").is_file():
            kept = json.loads((args.reuse / "runs.json").read_text())
        record: dict[str, dict[str, float]] = {}

        def real(name: str, seed: int) -> Actual:
            if (name, seed) not in runs:
                stem = f"{files[name].stem}.seed{seed}"
                old = kept.get(stem)
                assert args.reuse is None or old is None or (args.reuse / f"{stem}.mcap").is_file()
                if old is not None and args.reuse is not None:
                    a = Actual(old["true_cross_track_rms"], old["heading_rms"], args.reuse / f"{stem}.mcap")
                    how = "kept"
                else:
                    a = emulate_check(files[name], args.chassis, seed, out / f"{stem}.mcap")
                    how = "ran"
                runs[(name, seed)] = a
                record[stem] = {"true_cross_track_rms": a.true_cross_track_rms, "heading_rms": a.heading_rms}
                (out / "runs.json").write_text(json.dumps(record, indent=1))
                print(
                    f"  {how} {name}, seed {seed}: true cross-track RMS {a.true_cross_track_rms:.4f} m, "
                    f"heading RMS {a.heading_rms:.4f} rad",
                    flush=True,
                )
            return runs[(name, seed)]

        if args.real_only:
            for a_name, b_name in PAIRS:
                real(a_name, 1)
                for s in range(2, args.seeds + 2):
                    real(b_name, s)
            phase_table([out])
            return
        rows = []
        for a_name, b_name in PAIRS:
            logged = real(a_name, 1)
            actual = [real(b_name, s) for s in range(2, args.seeds + 2)]
            predictions: list[tuple[str, WhatIfReport]] = []
            if not args.identified_only:
                predictions.append(
                    ("given chassis", what_if(logged.log, files[b_name], chassis_path=args.chassis))
                )
            if not args.given_only:
                try:
                    predictions.append(("identified chassis", what_if(logged.log, files[b_name])))
                except Exception as err:  # a build without identify, or a log it cannot identify
                    print(f"  identified chassis: not predicted ({err})", flush=True)
            rows.append((a_name, b_name, logged, actual, predictions))

        print(
            "\nper pair: predicted (twin, median over its seeds) against actual (emulate --check, median "
            "over seeds; every seed in brackets)"
        )
        print(STATISTICS)
        tally: dict[str, dict[str, int]] = {label: {} for label, _ in rows[0][4]}
        pairs_tally: dict[str, list[tuple[str, str]]] = {label: [] for label, _ in rows[0][4]}
        for a_name, b_name, logged, actual, predictions in rows:
            xt = [a.true_cross_track_rms for a in actual]
            hd = [a.heading_rms for a in actual]
            xt_med, hd_med = statistics.median(xt), statistics.median(hd)
            print(
                f"\nA = {a_name} (logged, seed 1: cross-track {logged.true_cross_track_rms:.4f} m, "
                f"heading {logged.heading_rms:.4f} rad) -> B = {b_name}"
            )
            print(
                f"  actual B: true cross-track RMS {xt_med:.4f} m [{', '.join(f'{v:.4f}' for v in xt)}], "
                f"heading RMS {hd_med:.4f} rad [{', '.join(f'{v:.4f}' for v in hd)}]"
            )
            real_phases = [a.phases() for a in actual]
            _real_values["true_cross_track_rms"] = [a.true_cross_track_rms for a in actual]
            _real_values["heading_rms"] = [a.heading_rms for a in actual]
            real_iv = {
                "true_cross_track_rms": median_interval(xt, COVERAGE),
                "heading_rms": median_interval(hd, COVERAGE),
            }
            for key, unit in (("true_cross_track_rms", "m"), ("heading_rms", "rad")):
                iv = real_iv[key]
                print(f"  actual B {key}: {_iv(iv, unit)}")
            for label, rep in predictions:
                own = rep.twin_logged.scores
                own_hd = [s.heading_rms for s in rep.twin_logged.per_seed]
                pair_verdicts = []
                for key, unit in (("true_cross_track_rms", "m"), ("heading_rms", "rad")):
                    p_iv = median_interval([getattr(s, key) for s in rep.twin_other.per_seed], COVERAGE)
                    v, lo_e, hi_e = interval_verdict(p_iv, real_iv[key])
                    pair_verdicts.append(v)
                    tally[label][v] = tally[label].get(v, 0) + 1
                    print(
                        f"  {label}: predicted {key} {_iv(p_iv, unit)}: error "
                        f"{100 * rel(p_iv.median, real_iv[key].median):+.1f} % "
                        f"(intervals allow {100 * lo_e:+.0f} % to {100 * hi_e:+.0f} %): {v}"
                    )
                whole = (
                    "within 20 %"
                    if all(v == "within 20 %" for v in pair_verdicts)
                    else "outside"
                    if "outside" in pair_verdicts
                    else "undecided"
                )
                pairs_tally[label].append((f"{a_name} -> {b_name}", whole))
                print("    " + distribution(rep, actual))
                print("    " + decomposition(rep, real_phases))
                print(
                    f"    twin of A with A's config: cross-track {own.true_cross_track_rms:.4f} m "
                    f"({100 * rel(own.true_cross_track_rms, logged.true_cross_track_rms):+.1f} % against the "
                    f"logged run), heading {own.heading_rms:.4f} rad "
                    f"({100 * rel(own.heading_rms, logged.heading_rms):+.1f} %); the logged heading's "
                    f"rank p-value among the twin's {len(rep.twin_logged.per_seed)} seeds "
                    f"{rank_p_value(logged.heading_rms, own_hd):.2f}"
                )
        for label, counts in tally.items():
            print(
                f"\n{label}: figures "
                + ", ".join(f"{n} {v}" for v, n in sorted(counts.items()))
                + "; pairs: "
                + "; ".join(f"{p}: {w}" for p, w in pairs_tally[label])
            )


if __name__ == "__main__":
    main()
