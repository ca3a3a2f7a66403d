"""PNG figures of a session, drawn headless (matplotlib's Agg canvas, no pyplot state).

:func:`write_plots` draws what the session holds and returns the files written:

``path.png``      driven path (EKF pose) against the reference, with GNSS fixes (in the config's
                  ENU frame) and truth if logged
``errors.png``    x_e, y_e [m] and theta_e [rad] over time
``commands.png``  v [m/s] and w [rad/s] sent (and before limits)
``sliding.png``   s1, s2, s3 over time
``loop_timing.png`` histograms of the period error and the wake error [ms]
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from orchard_hil.estimation.geodesy import Datum, LocalFrame
from orchard_hil.log import LogError
from orchard_hil.replay.channels import Channels

DPI = 110


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def gnss_enu(ch: Channels, datum: Datum | None) -> tuple[np.ndarray, np.ndarray] | None:
    """GNSS fixes in the local ENU frame [m]: ``/gnss/observation`` if logged, else ``/gnss/fix``
    converted about ``datum`` (the config's; None when the datum was taken from a fix at run time)."""
    obs = ch.get("/gnss/observation")
    if obs is not None:
        return obs["x"], obs["y"]
    fix = ch.get("/gnss/fix")
    if fix is None or datum is None:
        return None
    frame = LocalFrame(datum)
    enu = [
        frame.to_enu(lat, lon, alt)
        for lat, lon, alt in zip(fix["latitude"], fix["longitude"], fix["altitude"])
    ]
    return np.array([e for e, _, _ in enu]), np.array([n for _, n, _ in enu])


def config_datum(config: dict | None) -> Datum | None:
    """The ENU datum of a session's resolved config (``[estimator.datum]`` with mode ``config``)."""
    d = ((config or {}).get("estimator") or {}).get("datum") or {}
    if d.get("mode", "config") != "config" or d.get("lat") is None or d.get("lon") is None:
        return None
    try:
        return Datum(float(d["lat"]), float(d["lon"]), float(d.get("alt", 0.0)))
    except (TypeError, ValueError):
        return None


def _path(ch: Channels, fig: Figure, datum: Datum | None) -> bool:
    ax = fig.add_subplot(1, 1, 1)
    drawn = False
    lines: tuple[tuple[str, dict[str, Any], str], ...] = (
        ("/reference", dict(color="0.4", ls="--", lw=1.2), "reference"),
        ("/truth", dict(color="tab:green", lw=1.0, alpha=0.8), "truth"),
        ("/pose", dict(color="tab:blue", lw=1.5), "driven (EKF)"),
    )
    for topic, style, label in lines:
        s = ch.get(topic)
        if s is not None:
            ax.plot(s["x"], s["y"], label=label, **style)
            drawn = True
    gnss = gnss_enu(ch, datum)
    if gnss is not None:
        ax.scatter(gnss[0], gnss[1], s=6, color="tab:orange", alpha=0.6, label="GNSS fixes", zorder=3)
        drawn = True
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title("path")
    return drawn


Line = tuple[str, np.ndarray, dict]  # (label, y, matplotlib style)


def _stacked(fig: Figure, t: np.ndarray, title: str, panels: list[tuple[str, list[Line]]]) -> None:
    """Panels above each other sharing the time axis: each is (y label, lines)."""
    axes = fig.subplots(len(panels), 1, sharex=True)
    for ax, (ylabel, lines) in zip(axes, panels):
        for label, y, style in lines:
            ax.plot(t, y, label=label, **style)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if len(lines) > 1 or lines[0][0]:
            ax.legend(loc="best")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title)


def _errors(ch: Channels, fig: Figure, _datum: Datum | None) -> bool:
    tr = ch.get("/control/tracking")
    if tr is None:
        return False
    _stacked(
        fig,
        tr.t,
        "tracking errors",
        [
            (
                "[m]",
                [
                    ("x_e", tr["x_e"], {}),
                    ("y_e", tr["y_e"], {}),
                    ("cross-track", tr["cross_track"], dict(lw=0.8, alpha=0.7)),
                ],
            ),
            ("[rad]", [("theta_e", tr["theta_e"], dict(color="tab:red"))]),
        ],
    )
    return True


def _commands(ch: Channels, fig: Figure, _datum: Datum | None) -> bool:
    cmd = ch.get("/control/command")
    if cmd is None:
        return False
    raw = dict(color="0.6", lw=0.8)
    _stacked(
        fig,
        cmd.t,
        "commands",
        [
            ("v [m/s]", [("v before limits", cmd["v_raw"], raw), ("v sent", cmd["v"], {})]),
            (
                "w [rad/s]",
                [("w before limits", cmd["w_raw"], raw), ("w sent", cmd["w"], dict(color="tab:purple"))],
            ),
        ],
    )
    return True


def _sliding(ch: Channels, fig: Figure, _datum: Datum | None) -> bool:
    sl = ch.get("/control/sliding")
    if sl is None:
        return False
    _stacked(
        fig,
        sl.t,
        "sliding variables",
        [
            (f"{name} [{unit}]", [("", sl[name], {})])
            for name, unit in (("s1", "m"), ("s2", "m"), ("s3", "rad"))
        ],
    )
    return True


def _loop_timing(ch: Channels, fig: Figure, _datum: Datum | None) -> bool:
    lt = ch.get("/loop/timing")
    if lt is None:
        return False
    period = lt["period"]
    finite = period[np.isfinite(period)]
    if not len(finite):
        return False
    nominal = float(np.median(finite))
    ax1, ax2 = fig.subplots(1, 2)
    ax1.hist((finite - nominal) * 1e3, bins=80, color="tab:blue")
    ax1.set_xlabel("period - median period [ms]")
    ax1.set_ylabel("ticks")
    ax1.set_yscale("log")
    wake = lt["wake_error"][np.isfinite(lt["wake_error"])]
    ax2.hist(wake * 1e3, bins=80, color="tab:orange")
    ax2.set_xlabel("wake error [ms]")
    ax2.set_yscale("log")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"loop timing ({len(lt)} ticks, median period {nominal * 1e3:.3f} ms)")
    return True


FIGURES: dict[str, tuple[Callable[[Channels, Figure, Datum | None], bool], tuple[float, float]]] = {
    "path.png": (_path, (7.0, 6.0)),
    "errors.png": (_errors, (9.0, 5.5)),
    "commands.png": (_commands, (9.0, 5.5)),
    "sliding.png": (_sliding, (9.0, 6.5)),
    "loop_timing.png": (_loop_timing, (10.0, 4.0)),
}


def write_plots(ch: Channels, out_dir: str | Path, *, datum: Datum | None = None) -> list[Path]:
    """Draw every figure the session has data for into ``out_dir``; return the files written.

    ``datum`` places ``/gnss/fix`` on the path figure (see :func:`config_datum`)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise LogError(f"{out}: cannot create the plot directory ({err.strerror or err})") from err
    written = []
    for name, (draw, size) in FIGURES.items():
        fig = Figure(figsize=size)
        if draw(ch, fig, datum):
            try:
                written.append(_save(fig, out / name))
            except OSError as err:
                raise LogError(f"{out / name}: cannot write ({err.strerror or err})") from err
    return written
