"""Score the sliding-mode tracker closed around the emulated chassis (in process, simulated clock).

The figures of the scenario's ``[check]`` table, taken on the emulator's true pose: distance to the
reference path after the transient (RMS and max), final position error, heading error RMS (the
controller's theta_e, as ``emulate --check`` scores it), plus the chattering of the sent w (total
variation per second, docs/CONTROL_LAW.md section 10) and the peak |s3| after the transient (the bypass
bound M / k42 of Eq. 45-47).

Run as a script to print the figures (worst over the emulator seeds):

    python3 tests/control/deployed_scoring.py           # the shipped deployed scenarios
    python3 tests/control/deployed_scoring.py --study   # ci_short, one option at a time (~1 min)
"""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np

from orchard_hil.metrics import project_onto_path, variation_rate
from orchard_hil.run.supervisor import State
from orchard_hil.twin import closed_loop, load

SEEDS = (1, 2, 3, 4, 5, 7)


@dataclasses.dataclass(frozen=True)
class Score:
    cross_rms: float  # [m] true distance to the path after the transient, RMS
    cross_max: float  # [m]
    final: float  # [m] true final position error
    heading_rms: float  # [rad] theta_e after the transient
    chatter_w: float  # [rad/s^2] total variation of the sent w per second, after the transient
    s3_peak: float  # [-] max |s3| after the transient
    s3_peak_d: float  # [-] max |s3| while the emulator's heading disturbance acts (0: none)
    v_raw_max: float  # [m/s] largest |v| the law asked for after the transient
    ended: str  # the supervisor's final reason

    def row(self) -> str:
        return (
            f"{self.cross_rms:8.4f} {self.cross_max:8.4f} {self.final:7.3f} {self.heading_rms:8.4f} "
            f"{self.chatter_w:8.2f} {self.s3_peak:7.3f} {self.s3_peak_d:7.3f} {self.v_raw_max:7.2f}"
        )


HEADER = "  xt_rms   xt_max   final  hdg_rms  chat_w  |s3|pk  |s3|pd vraw_mx"


def score(run, transient: float, disturbance: tuple[float, float] | None = None) -> Score:
    """The figures of one :func:`orchard_hil.twin.closed_loop` run, scored from ``transient`` [s] after
    tracking; ``disturbance``: the (start, end) [s] of the emulator's heading disturbance, if it acts."""
    sup = run.tick.supervisor
    t_track = next(tr.t for tr in sup.transitions if tr.state is State.TRACKING)
    rows = [
        (truth, out)
        for truth, out in zip(run.truth, run.outputs)
        if out.state in (State.TRACKING, State.DEGRADED) and truth[0] >= t_track + transient
    ]
    xy = np.array([(tr[1], tr[2]) for tr, _ in rows])
    d = np.abs(project_onto_path(run.trajectory.path_points(0.05), xy)[1])
    t = np.array([tr[0] for tr, _ in rows])
    w = np.array([o.w for _, o in rows])
    outs = [o for _, o in rows]
    theta_e = np.array([o.tracking.theta_e for o in outs if o.tracking is not None])
    s3 = np.array([o.sliding.s3 if o.sliding is not None else 0.0 for o in outs])
    in_d = (t >= disturbance[0]) & (t <= disturbance[1]) if disturbance else np.zeros(len(t), bool)
    v_raw = np.array([o.command.v_raw for o in outs])
    _, x, y, _ = run.truth[-1]
    goal = run.trajectory.sample(run.trajectory.duration)
    return Score(
        float(np.sqrt(np.mean(d**2))),
        float(d.max()),
        math.hypot(x - goal.x, y - goal.y),
        float(np.sqrt(np.mean(theta_e**2))),
        variation_rate(t, w),
        float(np.max(np.abs(s3))),
        float(np.max(np.abs(s3[in_d]), initial=0.0)),
        float(np.max(np.abs(v_raw))),
        sup.reason,
    )


def run_scenario(
    scenario: str, seed: int | None = None, duration: float | None = None, **overrides: object
) -> Score:
    """Load ``configs/<scenario>`` (with dotted-key ``overrides``), optionally reseed the emulator, run
    to the end of the trajectory and score it with the scenario's ``[check]`` transient."""
    host, emu = load(scenario, **overrides)
    if seed is not None:
        emu = dataclasses.replace(emu, seed=seed)
    if duration is None:
        from orchard_hil.trajectory import make_trajectory

        duration = make_trajectory(host.trajectory).duration + 10.0
    dist = emu.disturbance
    window = (dist.start, dist.end) if dist.amplitude > 0 else None
    return score(closed_loop(host, emu, duration=duration), host.check.transient, window)


PAPER: dict[str, object] = {
    "controller.anti_windup": False,
    "controller.heading_hold_speed": 0.0,
    "controller.boundary_layer": 0.1,
    "controller.differentiator_r": 100.0,
    "controller.channels.k": [3.0, 3.0, 3.0],
}

#: one option at a time away from the shipped ci_short.toml, and the paper's values for reference
STUDY: dict[str, dict[str, object]] = {
    "ci_short.toml as shipped": {},
    "anti_windup = false": {"controller.anti_windup": False},
    "heading_hold_speed = 0 (paper)": {"controller.heading_hold_speed": 0.0},
    "heading_hold_speed = 0.05": {"controller.heading_hold_speed": 0.05},
    "boundary_layer = 0.1 (paper)": {"controller.boundary_layer": 0.1},
    "boundary_layer = 0.3": {"controller.boundary_layer": 0.3},
    "differentiator_r = 100 (paper)": {"controller.differentiator_r": 100.0},
    "channels.k = [3, 3, 3] (paper)": {"controller.channels.k": [3.0, 3.0, 3.0]},
    "limits.alpha_max = 6": {"limits.alpha_max": 6.0},
    "limits.alpha_max = 20": {"limits.alpha_max": 20.0},
    "paper gains + anti_windup + hold 0.1": PAPER
    | {"controller.anti_windup": True, "controller.heading_hold_speed": 0.1},
    "paper [controller] (no option)": PAPER,
}


def table(scenario: str, variants: dict[str, dict[str, object]], seeds: tuple[int, ...]) -> dict[str, Score]:
    """The worst figure over ``seeds`` of each variant (the supervisor's end of the first seed)."""
    print(f"{scenario}; emulator seeds {', '.join(map(str, seeds))}; worst seed per column")
    print(f"{'option':<40}" + HEADER)
    worst_of = {}
    for name, overrides in variants.items():
        scores = [run_scenario(scenario, seed, None, **overrides) for seed in seeds]
        figures = {f.name: max(getattr(s, f.name) for s in scores) for f in dataclasses.fields(Score)[:-1]}
        worst = dataclasses.replace(scores[0], **figures)  # the supervisor's end of the first seed
        worst_of[name] = worst
        print(f"{name:<40}" + worst.row(), flush=True)
    return worst_of


def main(argv: list[str]) -> None:
    seeds = SEEDS[:5]
    if "--study" in argv:
        table("ci_short.toml", STUDY, seeds)
    else:
        for scenario in ("ci_short.toml", "bypass_emulated_nodist.toml", "bypass_emulated.toml"):
            table(scenario, {"as shipped": {}}, seeds)


if __name__ == "__main__":
    main(sys.argv[1:])
