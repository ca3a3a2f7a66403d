"""``identify --plot DIR``: measured against the model's free-run prediction (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

from orchard_hil.errors import OrchardHilError
from orchard_hil.identify.fit import Identification


def write_plots(result: Identification, directory: Path) -> list[Path]:
    """One PNG of the wheel speeds and the yaw rate, the fit/validation split marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OrchardHilError(f"{directory}: cannot create the plot directory ({err.strerror})") from None
    tr = result.traces
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    for ax, (name, t, unit) in zip(
        axes, (("v_left", "odo_t", "m/s"), ("v_right", "odo_t", "m/s"), ("gyro", "imu_t", "rad/s"))
    ):
        ax.plot(tr[t], tr[name], lw=0.6, label="measured")
        ax.plot(tr[t], tr[f"{name}_model"], lw=0.9, label="model (free run)")
        ax.axvline(result.fit_window[1], color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("session time [s] (fit | validation)")
    fig.tight_layout()
    path = directory / "identify.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
