"""``orchard-hil emulate --check``: the whole system without hardware, judged against the truth.

Starts the emulator in its own process (recording its ground truth), runs the real ``orchard-hil
run`` against it in another process over a pty (serial) or an emulated slcan adapter (CAN), then
scores the run with the scenario's ``[check]`` bounds. Tracking is scored on the *true* pose from
the emulator (distance to the reference path, heading against the path's direction), not on the
host's own estimate, so an estimator that fools itself cannot pass.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from orchard_hil.config import load_host_config
from orchard_hil.errors import OrchardHilError
from orchard_hil.log import read_session
from orchard_hil.metrics import heading_to_path, project_onto_path
from orchard_hil.run.paths import make_dirs, remove_empty_dirs
from orchard_hil.run.tick import path_errors
from orchard_hil.trajectory import make_trajectory


@dataclass(frozen=True)
class CheckFigure:
    name: str
    value: float | str
    bound: str
    passed: bool


def session_t0_ns(session: Any) -> int:
    """The log time of session time 0 (recorded in the ``clock`` metadata by ``run``)."""
    clock = session.metadata.get("clock", {})
    return int(clock["unix_t0_ns"]) if "unix_t0_ns" in clock else session.start_ns


def tracking_window(session: Any) -> tuple[float, float] | None:
    """(start, end) of the tracking phase in session seconds, from the supervisor transitions."""
    start = end = None
    t0 = session_t0_ns(session)
    for m in session.iter_messages("/supervisor/state"):
        t = (m.t_ns - t0) / 1e9
        state = m.payload["state"]
        if state == "tracking" and start is None:
            start = t
        elif state in ("stopping", "stopped", "fault") and start is not None and end is None:
            end = t
    if start is None:
        return None
    return start, end if end is not None else (session.end_ns - t0) / 1e9


def tracking_error(trajectory: Any, t_traj: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The lateral offset [m] of each position ``xy`` from the reference point of the same instant
    (``t_traj`` [s] since tracking started; the time-parametrised error the replay report calls
    ``tracking_error_rms``), left of the reference heading positive. Unlike the cross-track
    distance to the path, a robot on the path but behind its reference point has an error here."""
    out = np.empty(len(t_traj))
    for k, (tk, (x, y)) in enumerate(zip(t_traj, xy, strict=True)):
        ref = trajectory.sample(min(max(float(tk), 0.0), trajectory.duration))
        out[k] = path_errors(x - ref.x, y - ref.y, ref.theta)[0]
    return out


def score(scenario: Path, log_path: Path, truth_path: Path, run_json: dict[str, Any]) -> list[CheckFigure]:
    cfg, _ = load_host_config(scenario)
    bounds = cfg.check
    session = read_session(log_path)
    figures: list[CheckFigure] = []
    end_state = run_json.get("end_state", "?")
    ok_states = ("stopped", "fault") if bounds.allow_fault else ("stopped",)
    figures.append(
        CheckFigure(
            "end state",
            f"{end_state} ({run_json.get('reason', '')})",
            " or ".join(ok_states),
            end_state in ok_states,
        )
    )
    window = tracking_window(session)
    if window is None:
        figures.append(CheckFigure("tracking", "never started", "tracking reached", False))
        return figures
    clock = session.metadata.get("clock", {})
    if "monotonic_t0_ns" not in clock:
        raise OrchardHilError(f"{log_path}: no session clock in the metadata, cannot align the truth")
    mono_t0 = int(clock["monotonic_t0_ns"])
    truth = read_session(truth_path)
    # the monotonic time of each sample (older truth files were stamped with it as their log time)
    rows = [
        (int(m.payload.get("t_mono_ns", m.t_ns)), m.payload["x"], m.payload["y"], m.payload["theta"])
        for m in truth.iter_messages("/truth")
    ]
    if not rows:
        figures.append(CheckFigure("truth", "empty", "recorded", False))
        return figures
    t = (np.array([r[0] for r in rows], dtype=np.float64) - mono_t0) / 1e9
    xy = np.array([(r[1], r[2]) for r in rows])
    theta = np.array([r[3] for r in rows])
    trajectory = make_trajectory(cfg.trajectory, scenario.parent)
    path = trajectory.path_points(0.05)
    start, end = window
    scored = (t >= start + bounds.transient) & (t <= end)
    if not scored.any():
        figures.append(
            CheckFigure("tracking", f"{end - start:.1f} s", f"longer than {bounds.transient:g} s", False)
        )
        return figures
    d = np.abs(project_onto_path(path, xy[scored])[1])
    rms = float(np.sqrt(np.mean(d**2)))
    figures.append(
        CheckFigure(
            "true cross-track RMS [m]",
            rms,
            f"< {bounds.max_cross_track_rms:g}",
            rms < bounds.max_cross_track_rms,
        )
    )
    figures.append(CheckFigure("true cross-track max [m]", float(d.max()), "(reported)", True))
    tracked = (t >= start) & (t <= end)
    lateral = tracking_error(trajectory, t[tracked] - start, xy[tracked])
    figures.append(
        CheckFigure("true tracking error RMS [m]", float(np.sqrt(np.mean(lateral**2))), "(reported)", True)
    )
    goal = trajectory.sample(trajectory.duration)
    final = float(math.hypot(xy[-1, 0] - goal.x, xy[-1, 1] - goal.y))
    figures.append(
        CheckFigure(
            "true final position error [m]",
            final,
            f"< {bounds.max_final_position_error:g}",
            final < bounds.max_final_position_error,
        )
    )
    # the heading is scored on the truth too: the true heading against the path's direction at the
    # true position's foot point. The controller's own theta_e (Eq. 8, against theta_d of Eq. 9, on
    # the pose it was given: the estimate, or with [controller.delay] on the pose predicted over the
    # dead time, CONTROL_LAW.md section 18) is reported beside it.
    he_true = heading_to_path(path, xy[scored], theta[scored])
    he_true_rms = float(np.sqrt(np.mean(he_true**2)))
    figures.append(
        CheckFigure(
            "true heading error RMS [rad]",
            he_true_rms,
            f"< {bounds.max_heading_rms:g}",
            he_true_rms < bounds.max_heading_rms,
        )
    )
    he = [
        m.payload["theta_e"]
        for m in session.iter_messages("/control/tracking")
        if start + bounds.transient <= (m.t_ns - session_t0_ns(session)) / 1e9 <= end
    ]
    if he:
        he_rms = float(np.sqrt(np.mean(np.square(he))))
        figures.append(CheckFigure("heading error RMS [rad]", he_rms, "(reported)", True))
    loop = run_json.get("loop", {})
    ticks, skipped = loop.get("ticks", 0), loop.get("skipped", 0)
    ratio = skipped / max(ticks + skipped, 1)
    figures.append(
        CheckFigure(
            "skipped ticks ratio",
            ratio,
            f"<= {bounds.max_skipped_ratio:g}",
            ratio <= bounds.max_skipped_ratio,
        )
    )
    est = [(m.t_ns, m.payload["x"], m.payload["y"]) for m in session.iter_messages("/estimate/state")]
    if est:
        te = np.array([(e[0] - session_t0_ns(session)) / 1e9 for e in est])
        sel = (te >= start) & (te <= end)
        if sel.any():
            ex = np.interp(te[sel], t, xy[:, 0])
            ey = np.interp(te[sel], t, xy[:, 1])
            err = np.hypot(np.array([e[1] for e in est])[sel] - ex, np.array([e[2] for e in est])[sel] - ey)
            figures.append(
                CheckFigure(
                    "estimate position RMSE vs truth [m]", float(np.sqrt(np.mean(err**2))), "(reported)", True
                )
            )
    return figures


def run_check(
    scenario: Path,
    *,
    link: str,
    log_path: Path,
    emulator_args: list[str],
    echo: Callable[[str], None],
    start_emulator: Callable[..., Any],
    timeout: float | None = None,
) -> int:
    """Run the scenario end to end; print the figures; 0 when every bound holds, 1 otherwise."""
    cfg, _ = load_host_config(scenario)
    trajectory = make_trajectory(cfg.trajectory, scenario.parent)
    created = make_dirs(log_path.parent)
    truth_path = log_path.with_suffix(".truth.mcap")
    try:
        emu = start_emulator(
            ["--config", str(scenario), "--link", link, "--truth", str(truth_path), *emulator_args], echo=echo
        )
    except BaseException:  # the emulator refused its table or its ports: leave nothing behind
        remove_empty_dirs(created)
        raise
    try:
        cmd = [
            sys.executable,
            "-m",
            "orchard_hil",
            "run",
            "--config",
            str(scenario),
            "--port",
            emu.chassis,
            "--gnss",
            emu.gnss,
            "--log",
            str(log_path),
            "--json",
        ]
        limit = timeout if timeout is not None else trajectory.duration + cfg.supervisor.start_timeout + 60.0
        try:
            host = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, timeout=limit)
        except subprocess.TimeoutExpired as err:
            raise OrchardHilError(f"the host run did not finish within {limit:.0f} s") from err
    finally:
        emu.stop()
    try:
        run_json = json.loads(host.stdout.strip().splitlines()[-1]) if host.stdout.strip() else {}
    except json.JSONDecodeError:
        run_json = {}
    if not run_json:
        raise OrchardHilError(f"the host run exited with code {host.returncode} without a summary")
    figures = score(scenario, log_path, truth_path, run_json)
    width = max(len(f.name) for f in figures)
    for f in figures:
        value = f"{f.value:.4f}" if isinstance(f.value, float) else str(f.value)
        mark = "ok  " if f.passed else "FAIL"
        echo(f"{mark} {f.name:<{width}}  {value:<12} {f.bound}")
    echo(f"session log: {log_path}  truth: {truth_path}")
    passed = all(f.passed for f in figures)
    echo("check passed" if passed else "check FAILED")
    return 0 if passed else 1
