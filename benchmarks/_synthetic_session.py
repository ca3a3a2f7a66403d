"""A generated session for the log and replay benchmarks: every channel of a 100 Hz run.

A unicycle follows a sine reference with a simple proportional law and seeded noise; the content
only has to look like a session (message mix, sizes, plausible values), not be a good controller.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from orchard_hil.log import SessionLog, frame_transform, location_fix, pose_in_frame, session_metadata


def write_synthetic_session(
    path: Path, duration: float, rate: float = 100.0, seed: int = 7, progress: bool = False
) -> int:
    """Write ``duration`` [s] at ``rate`` [Hz]; return the number of messages written."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate  # [s]
    ticks = int(round(duration * rate))
    noise = rng.normal(0.0, 1.0, size=(ticks, 6))
    x, y, th = 0.0, -0.3, 0.0
    log = SessionLog(
        path, metadata=session_metadata({"loop": {"rate": rate}, "seed": seed}, command="synthetic")
    )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=ticks, unit="tick", desc="generating", leave=False)
    with log:
        log.write("/supervisor/state", 0, {"state": "starting", "reason": "start"})
        log.write("/supervisor/state", 1, {"state": "tracking", "reason": "estimate ready"})
        for k in range(ticks):
            t = k * dt
            t_ns = int(round(t * 1e9))
            xd, yd = t, math.sin(0.5 * t)
            vxd, vyd = 1.0, 0.5 * math.cos(0.5 * t)
            thd = math.atan2(vyd, vxd)
            xe, ye = x - xd, y - yd
            the = math.atan2(math.sin(th - thd), math.cos(th - thd))
            v = math.hypot(vxd - 2.0 * xe, vyd - 2.0 * ye)
            w = -4.0 * the + 0.01 * noise[k, 0]
            x += v * math.cos(th) * dt
            y += v * math.sin(th) * dt
            th = math.atan2(math.sin(th + w * dt), math.cos(th + w * dt))
            vl, vr = v - 0.25 * w, v + 0.25 * w
            log.write_raw("/raw/chassis/rx", t_ns, b"\x05\x11\x22\x33\x44\x55\x66\x77\x00" * 2)
            log.write(
                "/chassis/odometry",
                t_ns,
                {
                    "v_left": vl + 0.01 * noise[k, 1],
                    "v_right": vr + 0.01 * noise[k, 2],
                    "counter": k % 16,
                    "verdict": "OK",
                },
            )
            log.write(
                "/chassis/imu",
                t_ns,
                {"yaw_rate": w + 0.005 * noise[k, 3], "accel_x": 0.02 * noise[k, 4], "accel_y": v * w},
            )
            log.write("/pose", t_ns, pose_in_frame(t_ns, x, y, th))
            log.write("/reference", t_ns, {"x": xd, "y": yd, "theta": thd, "vx": vxd, "vy": vyd})
            log.write(
                "/control/tracking",
                t_ns,
                {
                    "x_d": xd,
                    "y_d": yd,
                    "theta_d_ref": thd,
                    "x_e": xe,
                    "y_e": ye,
                    "theta_e": the,
                    "cross_track": -xe * math.sin(thd) + ye * math.cos(thd),
                    "along_track": xe * math.cos(thd) + ye * math.sin(thd),
                },
            )
            log.write(
                "/control/sliding",
                t_ns,
                {
                    "s1": xe,
                    "s2": ye,
                    "s3": the,
                    "p1": 0.6,
                    "p2": 0.6,
                    "p3": 1.2,
                    "theta_d": thd,
                    "dtheta_d": 0.0,
                },
            )
            log.write("/control/command", t_ns, {"v": v, "w": w, "v_raw": v, "w_raw": w, "counter": k % 16})
            log.write_raw("/raw/chassis/tx", t_ns, b"\x01\x10\x20\x30\x40\x50\x00")
            log.write(
                "/loop/timing",
                t_ns,
                {
                    "period": dt + 1e-5 * noise[k, 5],
                    "compute": 8e-5,
                    "wake_error": abs(2e-5 * noise[k, 5]),
                    "overruns": 0,
                    "skipped": 0,
                },
            )
            if k % 10 == 0:
                log.write_raw(
                    "/raw/gnss/rx",
                    t_ns,
                    b"$GNGGA,120000.00,4807.038,N,01131.000,E,4,12,0.9,545.4,M,46.9,M,,*47\r\n",
                )
                log.write(
                    "/gnss/fix",
                    t_ns,
                    location_fix(t_ns, 48.1 + y * 9e-6, 11.5 + x * 1.3e-5, 545.4, 0.02, 0.02, 0.04),
                )
                log.write("/tf", t_ns, frame_transform(t_ns, x, y, th))
                log.write(
                    "/chassis/status",
                    t_ns,
                    {"mode": "ENABLED", "faults": 0, "battery_voltage": 25.1, "last_command_counter": k % 16},
                )
                log.write(
                    "/estimate/quality",
                    t_ns,
                    {
                        "sigma_xy": 0.02,
                        "sigma_theta": 0.01,
                        "ready": True,
                        "stale": [],
                        "rejections": {"gnss": 0},
                    },
                )
            if k % 100 == 0:
                log.write(
                    "/link/counters",
                    t_ns,
                    {
                        "frames_in": 2 * k,
                        "frames_out": k,
                        "bytes_in": 36 * k,
                        "bytes_out": 7 * k,
                        "rejected": {},
                        "e2e": {"OK": 2 * k},
                    },
                )
                if bar is not None:
                    bar.update(100)
        if bar is not None:
            bar.close()
        return sum(log.counts.values())
