"""Command latency study: ``orchard-hil emulate --check`` over link latencies and seeds, with the delay
compensation off (the law as written, today's behaviour bit for bit) and on, side by side in one run.

Each run is the real thing: the emulator and the host in their own processes over a pty (or an
emulated slcan adapter with ``--link can``), ``--latency L`` added by the emulator to every frame
each way, on the 80 ms motor lag chassis of configs/ci_short.toml. Per run it reports the check's
figures (true cross-track RMS against the path, the heading error RMS the check takes from the
host's /control/tracking), the true heading error against the path's tangent (from the emulator's
ground truth, so the compensated runs are not judged on their own predicted pose), and the command
round trip the host measured (median and p95 of its last window, and the median of all its samples,
against 2 L).

Run: python3 benchmarks/latency_study.py [--seeds 1 2 3 4] [--latency 0 0.05 0.1] [--link serial]
(about 30 s per run; 24 runs with the defaults). Long: not part of run_all.py.
"""

from __future__ import annotations

import argparse
import math
import re
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from orchard_hil.config import load_host_config  # noqa: E402
from orchard_hil.log import read_session  # noqa: E402
from orchard_hil.metrics import project_onto_path  # noqa: E402
from orchard_hil.run.check import tracking_window  # noqa: E402
from orchard_hil.trajectory import make_trajectory  # noqa: E402

SCENARIO = ROOT / "configs" / "ci_short.toml"
#: the compensation's table: predict over the measured round trip; the lag is the emulated chassis'
#: configured motor_time_constant (what `orchard-hil identify` or the host's own fit reports)
MODES = {
    "off": '[controller.delay]\nmode = "off"\n',
    "measured": '[controller.delay]\nmode = "measured"\nactuator_time_constant = 0.08\n',
}
FIGURE = re.compile(r"^(ok  |FAIL) (.+?)\s{2,}(\S+)")


@dataclass
class Result:
    mode: str
    latency: float
    seed: int
    passed: bool
    cross_track: float
    heading: float
    true_heading: float
    round_trip: float
    round_trip_p95: float
    round_trip_all: float


def true_heading_rms(scenario: Path, log: Path, truth: Path, transient: float) -> float:
    """RMS of the true heading against the path's tangent at the true position's foot point [rad]."""
    cfg, _ = load_host_config(scenario)
    session = read_session(log)
    window = tracking_window(session)
    if window is None:
        return math.nan
    mono_t0 = int(session.metadata["clock"]["monotonic_t0_ns"])
    rows = [
        (m.t_ns, m.payload["x"], m.payload["y"], m.payload["theta"])
        for m in read_session(truth).iter_messages("/truth")
    ]
    arr = np.array(rows, dtype=np.float64)
    t = (arr[:, 0] - mono_t0) / 1e9
    sel = (t >= window[0] + transient) & (t <= window[1])
    path = make_trajectory(cfg.trajectory, scenario.parent).path_points(0.05)
    along, _ = project_onto_path(path, arr[sel, 1:3])
    d = np.diff(path, axis=0)
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))))
    tangent = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    tangent = np.concatenate((tangent, tangent[-1:]))
    err = np.remainder(arr[sel, 3] - np.interp(along, arc, tangent) + np.pi, 2 * np.pi) - np.pi
    return float(np.sqrt(np.mean(err**2)))


def round_trip(log: Path) -> tuple[float, float, float]:
    """The host's own window median and p95 at the end, and the median of all its samples [s]."""
    last, every = None, []
    for m in read_session(log).iter_messages("/link/round_trip"):
        last = m.payload
        every.append(m.payload["round_trip"])
    if last is None:
        return math.nan, math.nan, math.nan
    return last["median"], last["p95"], statistics.median(every)


def one_run(tmp: Path, mode: str, latency: float, seed: int, link: str) -> Result:
    scenario = tmp / f"ci_short_{mode}.toml"
    if not scenario.exists():
        scenario.write_text(SCENARIO.read_text() + "\n" + MODES[mode])
    log = tmp / f"{mode}_l{latency}_s{seed}.mcap"
    cmd = [sys.executable, "-m", "orchard_hil", "emulate", "--check", str(scenario), "--link", link]
    cmd += ["--latency", str(latency), "--seed", str(seed), "--log", str(log)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp)
    figures = {}
    for line in out.stdout.splitlines():
        m = FIGURE.match(line)
        if m:
            figures[m.group(2).strip()] = m.group(3)

    def num(name: str) -> float:
        try:
            return float(figures[name])
        except (KeyError, ValueError):
            return math.nan

    cfg, _ = load_host_config(scenario)
    truth = log.with_suffix(".truth.mcap")
    the = true_heading_rms(scenario, log, truth, cfg.check.transient) if log.exists() else math.nan
    rt, rt95, rt_all = round_trip(log) if log.exists() else (math.nan, math.nan, math.nan)
    return Result(
        mode,
        latency,
        seed,
        out.returncode == 0,
        num("true cross-track RMS [m]"),
        num("heading error RMS [rad]"),
        the,
        rt,
        rt95,
        rt_all,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--latency", type=float, nargs="+", default=[0.0, 0.05, 0.1])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    ap.add_argument("--link", default="serial", choices=["serial", "can"])
    args = ap.parse_args()
    results: list[Result] = []
    with tempfile.TemporaryDirectory(prefix="latency_study_") as td:
        tmp = Path(td)
        print(
            f"{'mode':<9} {'latency':>8} {'seed':>4}  {'check':<5} {'xte RMS':>8} {'he RMS':>7} "
            f"{'true he':>7} {'RT p50':>7} {'RT p95':>7} {'RT all':>7}  [m, rad, ms]",
            flush=True,
        )
        for latency in args.latency:
            for seed in args.seeds:
                for mode in args.modes:
                    r = one_run(tmp, mode, latency, seed, args.link)
                    results.append(r)
                    print(
                        f"{r.mode:<9} {r.latency:>8.3f} {r.seed:>4}  {'ok' if r.passed else 'FAIL':<5} "
                        f"{r.cross_track:>8.4f} {r.heading:>7.4f} {r.true_heading:>7.4f} "
                        f"{r.round_trip * 1e3:>7.1f} {r.round_trip_p95 * 1e3:>7.1f} "
                        f"{r.round_trip_all * 1e3:>7.1f}",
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
            rt = [(r.round_trip - 2 * latency) * 1e3 for r in rs]
            print(
                f"{mode:<9} latency {latency:.3f} s: passed {sum(r.passed for r in rs)}/{len(rs)}  "
                f"xte {span(xte)}  he {span([r.heading for r in rs])}  "
                f"true he {span([r.true_heading for r in rs])}  RT - 2L [ms] {span(rt)}{ratio}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
