"""Write a simulated run to an MCAP session log (topics of ``orchard_hil.log.topics``)."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

from orchard_hil.log import SessionLog, pose_in_frame, poses_in_frame, session_metadata
from orchard_hil.log.schemas import frame_transform
from orchard_hil.sim.runner import RunResult

DRIVEN_PATH_STEP = 0.1  # [s] between the poses of the /path/driven message


def write_run(path: str | Path, result: RunResult, *, config: dict, command: str = "") -> Path:
    """Log every tick of ``result`` to ``path``: command, tracking, sliding, reference, truth, pose."""
    run = result.run
    started = datetime.now(UTC).isoformat(timespec="seconds")
    metadata = session_metadata(
        config,
        command=command,
        started_utc=started,
        extra={"simulate": {"controller": run.controller, "rate_hz": repr(run.rate)}},
    )
    d = run.diag
    tolist = lambda a: a.tolist()  # noqa: E731 - plain floats for JSON
    t_ns = [int(round(t * 1e9)) for t in run.t]
    cols = {k: tolist(v) for k, v in d.items()}
    x, y, th = tolist(run.x), tolist(run.y), tolist(run.theta)
    rx, ry, rth, rvx, rvy = (tolist(a) for a in (run.ref_x, run.ref_y, run.ref_theta, run.ref_vx, run.ref_vy))
    v, w, cross, along = tolist(run.v), tolist(run.w), tolist(result.cross_track), tolist(result.along_track)
    with SessionLog(path, metadata=metadata) as log:
        log.write("/path/reference", 0, poses_in_frame(0, ((px, py, 0.0) for px, py in result.path.tolist())))
        for k, t in enumerate(t_ns):
            log.write(
                "/control/command", t, {"v": v[k], "w": w[k], "v_raw": v[k], "w_raw": w[k], "counter": k % 16}
            )  # the 4-bit counter a link would assign
            log.write(
                "/control/tracking",
                t,
                {
                    "x_d": rx[k],
                    "y_d": ry[k],
                    "theta_d_ref": rth[k],
                    "x_e": cols["x_e"][k],
                    "y_e": cols["y_e"][k],
                    "theta_e": cols["theta_e"][k],
                    "cross_track": cross[k],
                    "along_track": along[k],
                },
            )
            log.write(
                "/control/sliding",
                t,
                {name: cols[name][k] for name in ("s1", "s2", "s3", "p1", "p2", "p3", "theta_d", "dtheta_d")},
            )
            log.write("/reference", t, {"x": rx[k], "y": ry[k], "theta": rth[k], "vx": rvx[k], "vy": rvy[k]})
            log.write("/truth", t, {"x": x[k], "y": y[k], "theta": th[k]})
            log.write("/pose", t, pose_in_frame(t, x[k], y[k], th[k]))
            log.write("/tf", t, frame_transform(t, x[k], y[k], th[k]))
        every = max(1, int(round(DRIVEN_PATH_STEP * run.rate)))
        log.write(
            "/path/driven", t_ns[-1], poses_in_frame(t_ns[-1], zip(x[::every], y[::every], th[::every]))
        )
    return Path(path)
