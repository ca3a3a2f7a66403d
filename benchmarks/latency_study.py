"""Command latency study: ``orchard-hil emulate --check`` over link latencies and seeds, with the delay
compensation off (the law as written, today's behaviour bit for bit) and on, side by side in one run.

Each run is the real thing: the emulator and the host in their own processes over a pty (or an
emulated slcan adapter with ``--link can``), ``--latency L`` added by the emulator to every frame
each way, on the 80 ms motor lag chassis of configs/ci_short.toml. Per run it reports the check's
figures, all on the emulator's ground truth: the true cross-track RMS against the path and the true
heading error against the path's direction (the check's bound), beside the controller's own theta_e
(on the predicted pose when compensating); the command round trip the host measured (median and
p95 of its last window, the median of all its samples) against Eq. (D20) of docs/CONTROL_LAW.md
(from the chassis' command age: 2L + c within -0.5 ms and 4 T_e + 0.5 ms, c the tick's computing
before it sends, from the log) and against the issue's reference 2L + T_e (within 5 ms), beside
what the counter echo alone (Eq. D14, a 1.1 chassis) gives on the same run's logged inputs; and
where the run went worst: the 1 s window of the largest true cross-track RMS, with what happened in
it (the largest loop wake error, ticks skipped, time DEGRADED, the round-trip samples' range).

Run: python3 benchmarks/latency_study.py [--seeds 1 2 3 4] [--latency 0 0.05 0.1] [--link serial]
[--keep DIR]
(about 30 s per run; 24 runs with the defaults). Long: not part of run_all.py.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchard_hil.config import load_host_config
from orchard_hil.log import read_session
from orchard_hil.metrics import project_onto_path
from orchard_hil.run.check import session_t0_ns, tracking_window
from orchard_hil.run.main import build_tick
from orchard_hil.run.rerun import session_host_config
from orchard_hil.run.tick import TickInputs
from orchard_hil.trajectory import make_trajectory
from protocols.messages import COMMAND_AGE_UNKNOWN

ROOT = Path(__file__).resolve().parents[1]

SCENARIO = ROOT / "configs" / "ci_short.toml"
#: the compensation's table: predict over the measured round trip; the lag is the emulated chassis'
#: configured motor_time_constant (what `orchard-hil identify` or the host's own fit reports)
MODES = {
    "off": '[controller.delay]\nmode = "off"\n',
    "measured": '[controller.delay]\nmode = "measured"\nactuator_time_constant = 0.08\n',
}
FIGURE = re.compile(r"^(ok  |FAIL) (.+?)\s{2,}(\S+)")
EMULATOR_TICK = 0.002  # [s] T_e: 1 / [emulator.server] tick_rate (500 Hz)


@dataclass
class Result:
    mode: str
    latency: float
    seed: int
    passed: bool
    cross_track: float
    true_heading: float
    heading: float
    round_trip: float
    round_trip_p95: float
    round_trip_all: float
    echo_only: float  # [s] the median of all samples the echo alone gives on the same run's inputs
    compute: float  # [s] c of Eq. (D20): median time from a tick to its first write
    worst: str  # the worst 1 s window and what happened in it


def diagnose(scenario: Path, log: Path, truth: Path, transient: float) -> tuple[float, str]:
    """(c [s], a line on the scored 1 s window with the largest true cross-track RMS)."""
    cfg, _ = load_host_config(scenario)
    session = read_session(log)
    t0 = session_t0_ns(session)
    ticks = np.array([m.t_ns for m in session.iter_messages("/loop/timing")])
    writes = np.array([m.t_ns for m in session.iter_messages("/raw/chassis/tx")])
    k = np.searchsorted(writes, ticks)
    compute = float(np.median(writes[k[k < len(writes)]] - ticks[k < len(writes)])) / 1e9
    window = tracking_window(session)
    if window is None:
        return compute, "never tracked"
    mono_t0 = int(session.metadata["clock"]["monotonic_t0_ns"])
    rows = [
        (int(m.payload.get("t_mono_ns", m.t_ns)), m.payload["x"], m.payload["y"])
        for m in read_session(truth).iter_messages("/truth")
    ]
    arr = np.array(rows, dtype=np.float64)
    t = (arr[:, 0] - mono_t0) / 1e9
    d = project_onto_path(make_trajectory(cfg.trajectory, scenario.parent).path_points(0.05), arr[:, 1:3])[1]
    start, end = window[0] + transient, window[1]
    best, best_a = -1.0, start
    for a in np.arange(start, end, 0.25):
        sel = (t >= a) & (t < min(a + 1.0, end))
        if sel.any() and (r := float(np.sqrt(np.mean(d[sel] ** 2)))) > best:
            best, best_a = r, a
    b = best_a + 1.0
    timing = [((m.t_ns - t0) / 1e9, m.payload) for m in session.iter_messages("/loop/timing")]
    inside = [p for tt, p in timing if best_a <= tt < b]
    wake = max((p["wake_error"] for p in inside), default=math.nan)
    skipped = (inside[-1]["skipped"] - inside[0]["skipped"]) if inside else 0
    states = [((m.t_ns - t0) / 1e9, m.payload["state"]) for m in session.iter_messages("/supervisor/state")]
    degraded = 0.0
    for (ta, state), (tb, _) in zip(states, [*states[1:], (math.inf, "")], strict=True):
        if state == "degraded":
            degraded += max(0.0, min(tb, b) - max(ta, best_a))
    rts = [
        m.payload["round_trip"]
        for m in session.iter_messages("/link/round_trip")
        if best_a <= (m.t_ns - t0) / 1e9 < b
    ]
    rt = f"{min(rts) * 1e3:.0f}-{max(rts) * 1e3:.0f}" if rts else "-"
    line = (
        f"worst 1 s at {best_a - window[0]:.2f} s of tracking: xte RMS {best:.4f} m, wake error max "
        f"{wake * 1e3:.0f} ms, {skipped} skipped, DEGRADED {degraded:.2f} s, RT {rt} ms"
    )
    return compute, line


def round_trip(log: Path) -> tuple[float, float, float]:
    """The host's own window median and p95 at the end, and the median of all its samples [s]."""
    last, every = None, []
    for m in read_session(log).iter_messages("/link/round_trip"):
        last = m.payload
        every.append(m.payload["round_trip"])
    if last is None:
        return math.nan, math.nan, math.nan
    return last["median"], last["p95"], statistics.median(every)


def echo_only_round_trip(log: Path) -> float:
    """The median [s] of all round-trip samples of the same run from the counter echo alone (Eq. D14):
    its logged tick inputs re-run through a new tick (as ``replay --rerun``) with every Status' age
    replaced by not known, as a 1.1 chassis sends it. The meter sees the same send times and Status
    arrivals; only the sample formula differs, side by side on the same data."""
    session = read_session(log)
    cfg, _ = session_host_config(session)
    tick, _ = build_tick(cfg)
    every = []
    for m in session.iter_messages("/tick/inputs"):
        inputs = TickInputs.from_json(m.payload)
        status = tuple(dataclasses.replace(s, command_age=COMMAND_AGE_UNKNOWN) for s in inputs.status)
        every += [r.round_trip for r in tick.step(dataclasses.replace(inputs, status=status)).round_trips]
    return statistics.median(every) if every else math.nan


def one_run(tmp: Path, mode: str, latency: float, seed: int, link: str) -> Result:
    scenario = tmp / f"ci_short_{mode}.toml"
    if not scenario.exists():
        scenario.write_text(SCENARIO.read_text() + "\n" + MODES[mode])
    log = tmp / f"{mode}_l{latency}_s{seed}.mcap"
    cmd = [sys.executable, "-m", "orchard_hil", "emulate", "--check", str(scenario), "--link", link]
    cmd += ["--latency", str(latency), "--seed", str(seed), "--log", str(log)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp)
    figures = {}
    failed = []
    for line in out.stdout.splitlines():
        m = FIGURE.match(line)
        if m:
            figures[m.group(2).strip()] = m.group(3)
            if m.group(1) == "FAIL":
                failed.append(f"{m.group(2).strip()} {m.group(3)}")

    def num(name: str) -> float:
        try:
            return float(figures[name])
        except (KeyError, ValueError):
            return math.nan

    cfg, _ = load_host_config(scenario)
    truth = log.with_suffix(".truth.mcap")
    ok = log.exists() and truth.exists()
    rt, rt95, rt_all = round_trip(log) if ok else (math.nan, math.nan, math.nan)
    echo = echo_only_round_trip(log) if ok else math.nan
    compute, worst = diagnose(scenario, log, truth, cfg.check.transient) if ok else (math.nan, "no log")
    if failed:
        worst += "\n    FAIL: " + "; ".join(failed)
    return Result(
        mode,
        latency,
        seed,
        out.returncode == 0,
        num("true cross-track RMS [m]"),
        num("true heading error RMS [rad]"),
        num("heading error RMS [rad]"),
        rt,
        rt95,
        rt_all,
        echo,
        compute,
        worst,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--latency", type=float, nargs="+", default=[0.0, 0.05, 0.1])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    ap.add_argument("--link", default="serial", choices=["serial", "can"])
    ap.add_argument("--keep", type=Path, help="write the runs' logs here (default: a temporary directory)")
    args = ap.parse_args()
    results: list[Result] = []
    with tempfile.TemporaryDirectory(prefix="latency_study_") as td:
        tmp = Path(td) if args.keep is None else args.keep
        tmp.mkdir(parents=True, exist_ok=True)
        print(
            f"{'mode':<9} {'latency':>8} {'seed':>4}  {'check':<5} {'xte RMS':>8} {'true he':>7} "
            f"{'theta_e':>7} {'RT p50':>7} {'RT p95':>7} {'RT all':>7} {'c':>5} {'-2L-Te':>7} "
            f"{'echo':>7} {'-2L-Te':>7}  [m, rad, ms]",
            flush=True,
        )
        for latency in args.latency:
            for seed in args.seeds:
                for mode in args.modes:
                    r = one_run(tmp, mode, latency, seed, args.link)
                    results.append(r)
                    print(
                        f"{r.mode:<9} {r.latency:>8.3f} {r.seed:>4}  {'ok' if r.passed else 'FAIL':<5} "
                        f"{r.cross_track:>8.4f} {r.true_heading:>7.4f} {r.heading:>7.4f} "
                        f"{r.round_trip * 1e3:>7.1f} {r.round_trip_p95 * 1e3:>7.1f} "
                        f"{r.round_trip_all * 1e3:>7.1f} {r.compute * 1e3:>5.1f} "
                        f"{(r.round_trip_all - 2 * r.latency - EMULATOR_TICK) * 1e3:>+7.1f} "
                        f"{r.echo_only * 1e3:>7.1f} "
                        f"{(r.echo_only - 2 * r.latency - EMULATOR_TICK) * 1e3:>+7.1f}"
                        f"\n    {r.worst}",
                        flush=True,
                    )
    print(f"\nsummary over seeds {args.seeds} ({args.link}): median [min, max]")

    def span(values: list[float]) -> str:
        v = [x for x in values if math.isfinite(x)]
        if not v:
            return "n/a"
        return f"{statistics.median(v):.4f} [{min(v):.4f}, {max(v):.4f}]"

    # today's figure: the law as written without added latency
    base = [r.cross_track for r in results if r.mode == "off" and r.latency == 0.0]
    for latency in args.latency:
        for mode in args.modes:
            rs = [r for r in results if r.mode == mode and r.latency == latency]
            xte = [r.cross_track for r in rs]
            ratio = ""
            if base:
                ratio = f"  xte max / off no-latency median {max(xte) / statistics.median(base):.2f}"
            rt = [(r.round_trip_all - 2 * latency - r.compute) * 1e3 for r in rs]
            ref = [(r.round_trip_all - 2 * latency - EMULATOR_TICK) * 1e3 for r in rs]
            echo = [(r.echo_only - 2 * latency - EMULATOR_TICK) * 1e3 for r in rs]
            print(
                f"{mode:<9} latency {latency:.3f} s: passed {sum(r.passed for r in rs)}/{len(rs)}  "
                f"xte {span(xte)}  true he {span([r.true_heading for r in rs])}  "
                f"theta_e {span([r.heading for r in rs])}  RT all - 2L - c [ms] {span(rt)} "
                f"(Eq. D20: in [-0.5, 4 T_e + 0.5])  RT all - (2L + T_e) [ms] {span(ref)} "
                f"(issue 13: within +-5); the echo alone on the same runs {span(echo)}{ratio}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
