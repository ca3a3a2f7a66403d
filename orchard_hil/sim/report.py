"""The metrics of simulated runs as a text table (one column per controller) or JSON."""

from __future__ import annotations

import math
from typing import Any

from orchard_hil.sim.runner import RunResult

#: (metric field, row label with unit)
ROWS = [
    ("iae_position", "position IAE [m s]"),
    ("ise_position", "position ISE [m^2 s]"),
    ("itae_position", "position ITAE [m s^2]"),
    ("iae_heading", "heading IAE [rad s]"),
    ("ise_heading", "heading ISE [rad^2 s]"),
    ("itae_heading", "heading ITAE [rad s^2]"),
    ("settling_x", "settling x_e (0.01 m) [s]"),
    ("settling_y", "settling y_e (0.01 m) [s]"),
    ("settling_theta", "settling theta_e (0.01 rad) [s]"),
    ("settling_s1", "settling s1 (0.01) [s]"),
    ("settling_s2", "settling s2 (0.01) [s]"),
    ("settling_s3", "settling s3 (0.01) [s]"),
    ("peak_v", "peak |v| [m/s]"),
    ("peak_w", "peak |w| [rad/s]"),
    ("chatter_v", "chattering v (TV/s) [m/s^2]"),
    ("chatter_w", "chattering w (TV/s) [rad/s^2]"),
    ("cross_track_rms", "cross-track RMS [m]"),
    ("cross_track_max", "cross-track max |.| [m]"),
    ("peak_s1_after", "peak |s1| after transient [m]"),
    ("peak_s2_after", "peak |s2| after transient [m]"),
    ("peak_s3_after", "peak |s3| after transient [rad]"),
]


def _cell(value: float | None) -> str:
    if value is None:
        return "-"
    if value == 0 or 1e-3 <= abs(value) < 1e5:
        return f"{value:.4f}"
    return f"{value:.3e}"


def format_table(results: list[RunResult], header: str = "") -> str:
    """Rows of metrics, one column per controller (``-``: not settled / not applicable)."""
    names = [r.run.controller for r in results]
    label_w = max(len(label) for _, label in ROWS)
    widths = [max(len(n), 10) for n in names]
    lines = [header] if header else []
    lines.append(" " * label_w + "  " + "  ".join(n.rjust(w) for n, w in zip(names, widths)))
    for key, label in ROWS:
        cells = [_cell(getattr(r.metrics, key)) for r in results]
        lines.append(label.ljust(label_w) + "  " + "  ".join(c.rjust(w) for c, w in zip(cells, widths)))
    return "\n".join(lines)


def _finite_or_none(value: Any) -> Any:
    return value if not isinstance(value, float) or math.isfinite(value) else None


def results_json(results: list[RunResult], scenario: str, logs: dict[str, str]) -> dict[str, Any]:
    """The same figures as :func:`format_table`, with the run settings and the MCAP paths."""
    runs = []
    for r in results:
        runs.append(
            {
                "controller": r.run.controller,
                "rate_hz": r.run.rate,
                "duration_s": float(r.run.t[-1]),
                "ticks": len(r.run.t),
                "metrics": {k: _finite_or_none(v) for k, v in r.metrics.as_dict().items()},
                "mcap": logs.get(r.run.controller),
            }
        )
    return {"scenario": scenario, "runs": runs}
