"""The live tick against the emulator beside the in-process tick of the same commit, at 100 Hz and 1 kHz.

    python3 benchmarks/bench_live_tick.py [--rates 100 1000] [--seconds 60] [--switch-interval S ...]
        [--log-writer process thread] [--emulator-priority P]

Per rate, per ``--log-writer`` (``[log] writer``: the MCAP file written by a forked process fed
through a pipe, or by a thread of the host; both given: run one after the other, side by side),
and per ``--switch-interval``, the host interpreter's ``sys.setswitchinterval``, an
experiment: Python's default is 5 ms), a real ``orchard-hil emulate --check`` run of a copy of
``configs/ci_short.toml`` with ``[loop] rate_hz`` set and more orchard rows, so that the run
lasts ``--seconds``: the emulator and ``orchard-hil run`` in processes of their own over a pty.
Read back from its session log with the replay reader (``read_session``):

- live compute: ``/loop/timing`` ``compute`` of every tick [us], p50 / p99; the loop thread's CPU
  time in the tick (``cpu``, when the log has it), and the rest (compute - cpu: the loop thread
  runnable but not running: waiting for the GIL or for a core, or blocked in a write);
- skipped ticks, overruns (compute > period), and the period drift: the mean of dt - period x
  (1 + skipped) over the ticks, and the time of the last tick against its deadline on the grid;
- in process: the session's own ``/tick/inputs`` replayed into a fresh Tick built from the logged
  config, timed per tick as the loop thread does it (``Tick.step``, the frames' encoding, the
  queueing of the session-log records on a BackgroundLog drained between ticks, with
  ``benchmarks/bench_tick.py``'s logging), and the commands it computes compared with the logged
  ``/control/command`` bit for bit (what ``replay --rerun`` checks); and again "as run": the
  session's own log writer (a ProcessLog: its kick on the loop thread) and the period slept after
  every tick, so a tick starts after the same pause as a live one (on this machine a tick after
  a 10 ms sleep took ~2x a tick run back to back: cold caches);
- threads of the host process, from ``/proc/PID/task/*`` sampled from outside while it runs:
  CPU time, time waiting for a core (schedstat), voluntary and involuntary context switches per
  second, by the thread names the session logs in its ``/events`` (``threads: ...``) when it does.

Ratios: live p50 / in-process p50 (issue goal <= 1.5) and live p99 / live p50 (goal <= 3). The
machine is shared: the load average before and after each run is printed beside its figures.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import bench_tick

from orchard_hil.log import SessionLog, read_session
from orchard_hil.log.background import BackgroundLog
from orchard_hil.log.process import LogServer, ProcessLog
from orchard_hil.run.main import build_tick
from orchard_hil.run.rate import percentile
from orchard_hil.run.rerun import session_host_config
from orchard_hil.run.tick import TickInputs

REPO = Path(__file__).resolve().parent.parent

CLK_TCK = os.sysconf("SC_CLK_TCK")
SITECUSTOMIZE = """import os, sys
_v = os.environ.get("BENCH_SWITCH_INTERVAL")
if _v:
    sys.setswitchinterval(float(_v))
"""


def scenario_text(
    rate_hz: float,
    seconds: float,
    writer: str | None = None,
    emulator_priority: int = 0,
    gnss_baud: int = 0,
) -> str:
    """configs/ci_short.toml at ``rate_hz`` with enough 6 m rows at 0.8 m/s for ``seconds``, its
    session log written by ``writer`` (``[log] writer``; None: the default), the emulator's threads
    at SCHED_FIFO ``emulator_priority`` (``[emulator.server] realtime_priority``; 0: not), its GNSS
    epochs paced at ``gnss_baud`` (``[emulator.gnss] baud``; 0: each epoch in one write)."""
    text = (REPO / "configs" / "ci_short.toml").read_text()
    rows = max(2, round(seconds / 9.5))  # a 6 m row and a 1 m radius turn: ~9.5 s at 0.8 m/s
    text = re.sub(r"(?m)^rate_hz = [0-9.]+", f"rate_hz = {rate_hz!r}", text)
    text = re.sub(r"(?m)^rows = \d+", f"rows = {rows}", text)
    text += f'\n[log]\nwriter = "{writer}"\n' if writer else ""
    text += f"\n[emulator.gnss]\nbaud = {gnss_baud}\n" if gnss_baud else ""
    return text + (
        f"\n[emulator.server]\nrealtime_priority = {emulator_priority}\n" if emulator_priority else ""
    )


@dataclass
class ThreadSample:
    cpu_s: float
    wait_s: float
    voluntary: int
    involuntary: int


def sample_threads(pid: int) -> dict[int, ThreadSample]:
    out: dict[int, ThreadSample] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        base = f"/proc/{pid}/task/{tid}"
        try:
            stat = Path(f"{base}/stat").read_text().rsplit(")", 1)[1].split()
            sched = Path(f"{base}/schedstat").read_text().split()
            status = Path(f"{base}/status").read_text()
        except OSError:
            continue
        vol = int(re.search(r"voluntary_ctxt_switches:\s+(\d+)", status).group(1))  # type: ignore[union-attr]
        invol = int(re.search(r"nonvoluntary_ctxt_switches:\s+(\d+)", status).group(1))  # type: ignore[union-attr]
        out[int(tid)] = ThreadSample(
            (int(stat[11]) + int(stat[12])) / CLK_TCK, int(sched[1]) / 1e9, vol, invol
        )
    return out


def descendants(pid: int) -> list[int]:
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            for tid in os.listdir(f"/proc/{p}/task"):
                kids = Path(f"/proc/{p}/task/{tid}/children").read_text().split()
                for k in kids:
                    found.append(int(k))
                    todo.append(int(k))
        except OSError:
            continue
    return found


def is_host(pid: int) -> bool:
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\x00")
    except OSError:
        return False
    return b"orchard_hil" in args and b"run" in args


@dataclass
class LiveRun:
    log: Path
    output: str
    wall: float
    threads: dict[int, tuple[ThreadSample, ThreadSample, float]] = field(default_factory=dict)
    host_pid: int = 0


def live_run(
    scenario: Path, log: Path, switch_interval: float | None, timeout: float, settle: float
) -> LiveRun:
    """``orchard-hil emulate --check`` in a process of its own; the host's threads sampled meanwhile."""
    with tempfile.TemporaryDirectory() as site:
        Path(site, "sitecustomize.py").write_text(SITECUSTOMIZE)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([site, str(REPO)]))
        if switch_interval is not None:
            env["BENCH_SWITCH_INTERVAL"] = repr(switch_interval)
        cmd = [sys.executable, "-m", "orchard_hil", "emulate", "--check", str(scenario), "--log", str(log)]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        host, t_host = 0, 0.0
        first: dict[int, tuple[ThreadSample, float]] = {}  # per thread: its earliest sample past settle
        last: dict[int, tuple[ThreadSample, float]] = {}
        try:
            while proc.poll() is None and time.monotonic() - t0 < timeout:
                if not host:
                    host = next((p for p in descendants(proc.pid) if is_host(p)), 0)
                    t_host = time.monotonic()
                elif time.monotonic() - t_host > settle:  # past the start-up
                    now = time.monotonic()
                    for tid, sample in sample_threads(host).items():
                        first.setdefault(tid, (sample, now))
                        last[tid] = (sample, now)
                time.sleep(0.5)
            output, _ = proc.communicate(timeout=max(1.0, timeout - (time.monotonic() - t0)))
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    run = LiveRun(log, output, time.monotonic() - t0, host_pid=host)
    for tid, (a, ta) in first.items():
        b, tb = last[tid]
        if tb - ta > 1.0:
            run.threads[tid] = (a, b, tb - ta)
    return run


def thread_names(session: Any) -> dict[int, str]:
    names: dict[int, str] = {}
    for m in session.iter_messages("/events"):
        text = m.payload.get("text", "")
        if text.startswith("threads: "):
            for item in text[len("threads: ") :].split(", "):
                name, _, tid = item.rpartition("=")
                if tid.isdigit():
                    names[int(tid)] = name
    return names


def in_process(session: Any, *, as_run: bool = False) -> tuple[list[float], int, int]:
    """Per-tick loop-thread time [ns] of the logged inputs replayed in process, and how many of the
    replayed commands equal the logged ones bit for bit (of how many).

    By default the records go to a BackgroundLog drained between ticks, and the next tick starts
    as soon as it has drained (the figure the ratio goal is judged on). ``as_run``: as the live
    loop runs, the session's own ``[log] writer`` (a ProcessLog in a forked writer process, or the
    BackgroundLog) and the loop's period slept after every tick, so each tick starts after the
    same pause as a live one (caches and branch predictors as cold)."""
    cfg, _ = session_host_config(session)
    tick, _ = build_tick(cfg, None)
    gc.freeze()  # as orchard-hil run does (orchard_hil.run.main.freeze_heap)
    logged = [(m.payload["v"], m.payload["w"]) for m in session.iter_messages("/control/command")]
    recorded = [TickInputs.from_json(m.payload) for m in session.iter_messages("/tick/inputs")]
    rx = [bench_tick.rx_wire(i, k) for k, i in enumerate(recorded)]
    clock = time.perf_counter_ns
    period_ns = int(1e9 / cfg.loop.rate_hz)
    times: list[float] = []
    same = 0
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        bg: Any
        if as_run and cfg.log.writer == "process":
            server = stack.enter_context(LogServer.start())
            bg = stack.enter_context(ProcessLog(server, Path(tmp) / "inproc.mcap"))
        else:
            bg = stack.enter_context(
                BackgroundLog(stack.enter_context(SessionLog(Path(tmp) / "inproc.mcap")))
            )
        for k, inputs in enumerate(recorded):
            t0 = clock()
            out = tick.step(inputs)
            tx = bench_tick.encode_frames(out, k)
            bench_tick.log_tick(bg, inputs, out, tx, rx[k])
            bg.kick()
            times.append(clock() - t0)
            if k < len(logged) and (out.v, out.w) == logged[k]:
                same += 1
            deadline = t0 + period_ns  # the loop's sleep: the writer drains
            if as_run:
                time.sleep(max(0.0, (deadline - clock()) / 1e9))
            while bg.pending and clock() < deadline:
                time.sleep(0.0002)
    return times, same, len(recorded)


def by_kind(session: Any, compute: list[float]) -> None:
    """The live compute [us] of the ticks whose inputs held GNSS bytes, chassis telemetry (and no
    GNSS), or neither; and the session's count of GNSS chunks parsed while the loop waited."""
    kinds: dict[str, list[float]] = {"GNSS bytes": [], "telemetry": [], "neither": []}
    inputs = session.iter_messages("/tick/inputs")
    for c, m in zip(compute, inputs):
        p = m.payload
        kind = "GNSS bytes" if p["gnss"] else "telemetry" if p["odometry"] or p["imu"] else "neither"
        kinds[kind].append(c)
    parts = [
        f"{k} {len(v)}: p50 {statistics.median(v):.0f} us, p99 {percentile(v, 99):.0f} us"
        for k, v in kinds.items()
        if v
    ]
    print(f"  ticks with        {'; '.join(parts)}")
    for m in session.iter_messages("/events"):
        text = m.payload.get("text", "")
        if text.startswith("gnss idle parse"):
            print(f"  host: {text}")


def report(
    rate: float,
    switch: float | None,
    run: LiveRun,
    loads: tuple[float, float],
    writer: str | None = None,
    gnss_baud: int = 0,
) -> dict[str, float]:
    session = read_session(run.log)
    period = 1.0 / rate
    rows = [m.payload for m in session.iter_messages("/loop/timing")]
    compute = [r["compute"] * 1e6 for r in rows]
    cpu = [r["cpu"] * 1e6 for r in rows if "cpu" in r]
    skipped = rows[-1]["skipped"] if rows else 0
    overruns = rows[-1]["overruns"] if rows else 0
    drift = [r["period"] - period for r in rows[1:]]
    # a tick after k skipped deadlines has dt = (1 + k) periods: take the skips out of the drift
    skips = [b["skipped"] - a["skipped"] for a, b in zip(rows, rows[1:])]
    drift_ex = statistics.fmean(d - period * s for d, s in zip(drift, skips)) if drift else float("nan")
    inproc_ns, same, n_inputs = in_process(session)
    inproc = [t / 1e3 for t in inproc_ns]
    as_run = [t / 1e3 for t in in_process(session, as_run=True)[0]]
    live50, live99, in50 = statistics.median(compute), percentile(compute, 99), statistics.median(inproc)
    label = f"{rate:g} Hz" + (f", log writer: {writer}" if writer else "")
    label += f", switch interval {switch * 1e3:g} ms" if switch is not None else ""
    label += f", GNSS {gnss_baud} Bd" if gnss_baud else ", GNSS epoch in one write"
    print(
        f"{label}: {len(rows)} ticks in {session.duration:.1f} s (load average {loads[0]:.1f} before, "
        f"{loads[1]:.1f} after; 2 shared cores)"
    )
    print(f"  live compute      p50 {live50:8.1f} us  p99 {live99:8.1f} us  max {max(compute):8.1f} us")
    if cpu:
        waits = [c - u for c, u in zip(compute, cpu)]
        print(
            f"  of it, CPU time   p50 {statistics.median(cpu):8.1f} us  p99 {percentile(cpu, 99):8.1f} us   "
            f"not running (GIL, a core, a write) p50 {statistics.median(waits):.1f} us, "
            f"p99 {percentile(waits, 99):.1f} us"
        )
    print(
        f"  in process        p50 {in50:8.1f} us  p99 {percentile(inproc, 99):8.1f} us"
        "   (same inputs, same commit)"
    )
    print(
        f"  in process as run p50 {statistics.median(as_run):8.1f} us  p99 {percentile(as_run, 99):8.1f} us"
        "   (the session's log writer, the period slept after each tick)"
    )
    print(
        f"  ratios            live p50 / in-process p50 {live50 / in50:.2f} (goal <= 1.5), "
        f"live p99 / live p50 {live99 / live50:.2f} (goal <= 3), "
        f"live p50 / in-process-as-run p50 {live50 / statistics.median(as_run):.2f}"
    )
    print(
        f"  skipped {skipped}, overruns {overruns} (compute > {period * 1e6:g} us), period drift "
        f"{drift_ex * 1e6:+.3f} us per tick (skips taken out), last wake error "
        f"{rows[-1]['wake_error'] * 1e6:.0f} us"
        if rows
        else "  no ticks"
    )
    print(f"  in-process replay reproduces {same} of {n_inputs} logged commands bit for bit")
    by_kind(session, compute)
    names = thread_names(session)
    if run.threads:
        print("  host threads (sampled from /proc, per second of the run):")
        for tid, (a, b, span) in sorted(
            run.threads.items(), key=lambda kv: -(kv[1][1].cpu_s - kv[1][0].cpu_s)
        ):
            name = names.get(tid, "main (the loop)" if tid == run.host_pid else f"thread {tid}")
            print(
                f"    {name:32s} CPU {100 * (b.cpu_s - a.cpu_s) / span:5.1f}%  waiting for a core "
                f"{100 * (b.wait_s - a.wait_s) / span:5.1f}%  switches "
                f"{(b.voluntary - a.voluntary) / span:7.0f}/s voluntary, "
                f"{(b.involuntary - a.involuntary) / span:5.0f}/s involuntary"
            )
    for line in run.output.splitlines():
        if line.startswith(("ok", "FAIL", "check", "emulator:", "scheduler:")):
            print(f"  check: {line}")
    return {"live_p50": live50, "live_p99": live99, "in_p50": in50, "skipped": skipped, "overruns": overruns}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0, 1000.0], help="[Hz] loop rates")
    ap.add_argument("--seconds", type=float, default=60.0, help="[s] about how long each run drives")
    ap.add_argument(
        "--switch-interval",
        type=float,
        nargs="*",
        default=[],
        help="[s] also run with the host's sys.setswitchinterval at these values (default 0.005)",
    )
    ap.add_argument(
        "--log-writer",
        nargs="*",
        choices=["process", "thread"],
        default=[],
        help="[log] writer of each run (default: the config's default only)",
    )
    ap.add_argument(
        "--emulator-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority of the emulator's threads ([emulator.server] realtime_priority; 0: off)",
    )
    ap.add_argument(
        "--gnss-baud",
        type=int,
        nargs="*",
        default=[],
        help="[Bd] one run per value of the emulator's GNSS line rate ([emulator.gnss] baud; 0: each "
        "epoch in one write, the default)",
    )
    ap.add_argument("--keep", type=Path, help="keep the session logs in this directory")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = args.keep or Path(tmp)
        out_dir.mkdir(parents=True, exist_ok=True)
        writers: list[str | None] = list(args.log_writer) or [None]
        bauds: list[int] = list(args.gnss_baud) or [0]
        for rate in args.rates:
            runs = [(s, w, b) for s in [None, *args.switch_interval] for w in writers for b in bauds]
            for switch, writer, baud in runs:
                tag = f"{rate:g}hz" + (f"-si{switch * 1e3:g}ms" if switch is not None else "")
                tag += (f"-{writer}" if writer else "") + (f"-gnss{baud}bd" if baud else "")
                scenario = Path(tmp) / f"live_{tag}.toml"
                scenario.write_text(scenario_text(rate, args.seconds, writer, args.emulator_priority, baud))
                before = os.getloadavg()[0]
                run = live_run(
                    scenario,
                    out_dir / f"live-{tag}.mcap",
                    switch,
                    timeout=args.seconds * 3 + 120,
                    settle=max(5.0, 0.2 * args.seconds),
                )
                report(rate, switch, run, (before, os.getloadavg()[0]), writer, baud)


if __name__ == "__main__":
    main()
