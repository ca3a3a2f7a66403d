"""PNG figures of simulated runs in the layout of the paper's Figure 8 (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from orchard_hil.sim.runner import RunResult


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _series(results: list[RunResult], path: Path, title: str, panels: list[tuple[str, str]]) -> Path:
    """One figure with a row per (signal, y label); every run overlaid."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.4 * len(panels)), sharex=True, squeeze=False)
    for ax, (key, label) in zip(axes[:, 0], panels):
        for r in results:
            run = r.run
            data = getattr(run, key) if hasattr(run, key) else run.diag[key]
            ax.plot(run.t, data, lw=1.0, label=run.controller)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    return _save(fig, path)


def plot_runs(results: list[RunResult], out_dir: str | Path, scenario: str) -> list[Path]:
    """Write trajectory, errors, velocities, d(theta_d)/dt and s1-s3 figures; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 6))
    ref = results[0].path
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference")
    for r in results:
        ax.plot(r.run.x, r.run.y, lw=1.0, label=r.run.controller)
    ax.set_xlabel("x [m] (east)")
    ax.set_ylabel("y [m] (north)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{scenario}: trajectories")
    paths = [_save(fig, out / f"{scenario}_trajectory.png")]
    paths.append(
        _series(
            results,
            out / f"{scenario}_errors.png",
            f"{scenario}: tracking errors",
            [("x_e", "x_e [m]"), ("y_e", "y_e [m]"), ("theta_e", "theta_e [rad]")],
        )
    )
    paths.append(
        _series(
            results,
            out / f"{scenario}_velocities.png",
            f"{scenario}: commands",
            [("v", "v [m/s]"), ("w", "w [rad/s]")],
        )
    )
    paths.append(
        _series(
            results,
            out / f"{scenario}_dtheta_d.png",
            f"{scenario}: d(theta_d)/dt (Eq. 13)",
            [("dtheta_d", "dtheta_d/dt [rad/s]")],
        )
    )
    sliding = [r for r in results if r.run.has_surfaces]
    if sliding:
        paths.append(
            _series(
                sliding,
                out / f"{scenario}_sliding.png",
                f"{scenario}: sliding variables",
                [("s1", "s1 [m]"), ("s2", "s2 [m]"), ("s3", "s3 [rad]")],
            )
        )
    return paths
