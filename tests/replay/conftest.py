"""Sessions written with the real SessionLog for the replay tests.

The run is a unicycle on a simulated clock tracking a sine with a proportional law and seeded
noise; what matters is that every channel the report reads is present with known content,
including supervisor transitions, a chassis fault, overruns, stale sensors and link rejections.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from orchard_hil.log import SessionLog, pose_in_frame, read_session, session_metadata

T0_NS = 1_700_000_000_000_000_000  # [ns] a unix-time session clock, like the run loop's
RATE = 100.0  # [Hz]


def write_tracking_session(path: Path, *, seconds: float = 12.0, seed: int = 3, gain: float = 2.0) -> Path:
    rng = np.random.default_rng(seed)
    dt = 1.0 / RATE
    x, y, th = 0.0, -0.4, 0.2
    overruns = skipped = 0
    config = {"loop": {"rate_hz": RATE}, "controller": {"gain": gain}}
    with SessionLog(
        path, metadata=session_metadata(config, command="test", protocol={"fingerprint": "0x0a0b0c0d"})
    ) as log:
        log.write("/supervisor/state", T0_NS, {"state": "starting", "reason": "start"})
        log.write(
            "/events",
            T0_NS,
            {"level": "warning", "text": "scheduler: SCHED_OTHER (SCHED_FIFO not permitted)"},
        )
        n = int(seconds * RATE)
        for k in range(n):
            late = k in (300, 301, 777)
            period = dt + (0.012 if late else 2e-5 * rng.standard_normal())
            overruns += late
            skipped += k == 777
            t = k * dt
            t_ns = T0_NS + int(round(t * 1e9))
            if k == 50:
                log.write("/supervisor/state", t_ns, {"state": "tracking", "reason": "estimate ready"})
            if k == 900:
                log.write(
                    "/supervisor/state", t_ns, {"state": "degraded", "reason": "telemetry silent 0.12 s"}
                )
            if k == 920:
                log.write("/supervisor/state", t_ns, {"state": "tracking", "reason": "telemetry back"})
            log.write(
                "/chassis/odometry",
                t_ns - 3_000_000,
                {"v_left": 0.5, "v_right": 0.5, "counter": k % 16, "verdict": "LOST" if k == 400 else "OK"},
            )
            if k % 10 == 0:
                faults = 16 if 600 <= k < 650 else 0
                log.write(
                    "/chassis/status",
                    t_ns,
                    {
                        "mode": "ENABLED",
                        "faults": faults,
                        "battery_voltage": 24.0,
                        "last_command_counter": k % 16,
                    },
                )
                stale = ["gnss"] if 700 <= k < 760 else []
                log.write(
                    "/estimate/quality",
                    t_ns,
                    {
                        "sigma_xy": 0.02 + 1e-4 * k,
                        "sigma_theta": 0.01,
                        "ready": k >= 20,
                        "stale": stale,
                        "rejections": {"gnss": k // 200, "odometry": 0},
                    },
                )
            if k >= 50:  # tracking ticks
                tau = t - 0.5
                xd, yd = tau, math.sin(0.5 * tau)
                vxd, vyd = 1.0, 0.5 * math.cos(0.5 * tau)
                thd = math.atan2(vyd, vxd)
                xe, ye = x - xd, y - yd
                u1, u2 = vxd - gain * xe, vyd - gain * ye  # outer loop: virtual velocities
                thc = math.atan2(u2, u1)  # heading command
                the = math.atan2(math.sin(th - thc), math.cos(th - thc))
                v = math.hypot(u1, u2)
                w = -10.0 * the + 0.002 * rng.standard_normal()
                cross = -xe * math.sin(thd) + ye * math.cos(thd)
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
                        "cross_track": cross,
                        "along_track": xe * math.cos(thd) + ye * math.sin(thd),
                    },
                )
                log.write(
                    "/control/sliding",
                    t_ns,
                    {
                        "s1": 0.5 * xe,
                        "s2": 0.5 * ye,
                        "s3": the,
                        "p1": 0.6,
                        "p2": 0.6,
                        "p3": 1.2,
                        "theta_d": thc,
                        "dtheta_d": 0.0,
                    },
                )
            else:
                v = w = 0.0
            log.write(
                "/control/command",
                t_ns,
                {"v": min(v, 1.5), "w": w, "v_raw": v, "w_raw": w, "counter": k % 16},
            )
            log.write("/pose", t_ns, pose_in_frame(t_ns, x, y, th))
            log.write(
                "/loop/timing",
                t_ns,
                {
                    "period": period,
                    "compute": 1e-4 + 1e-6 * (k % 7),
                    "wake_error": abs(period - dt),
                    "overruns": overruns,
                    "skipped": skipped,
                },
            )
            if k % 100 == 99:
                log.write(
                    "/link/counters",
                    t_ns,
                    {
                        "frames_in": 2 * k,
                        "frames_out": k,
                        "bytes_in": 30 * k,
                        "bytes_out": 12 * k,
                        "rejected": {"crc": 2, "cobs": 1, "e2e_crc": 1},
                        "e2e": {"ok": 2 * k - 1, "lost": 1},
                        "tx_dropped": {"disconnected": 2},
                        "rx_overflow": 0,
                        "disconnects": 1,
                        "reconnects": 1,
                    },
                )
            x += min(v, 1.5) * math.cos(th) * dt
            y += min(v, 1.5) * math.sin(th) * dt
            th = math.atan2(math.sin(th + w * dt), math.cos(th + w * dt))
        log.write(
            "/supervisor/state",
            T0_NS + int(round(n * dt * 1e9)),
            {"state": "stopped", "reason": "end of trajectory"},
        )
    return path


@pytest.fixture(scope="session")
def tracking_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tracking_session(tmp_path_factory.mktemp("replay") / "tracking.mcap")


@pytest.fixture(scope="session")
def other_gain_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tracking_session(tmp_path_factory.mktemp("replay") / "gain4.mcap", gain=4.0)


@functools.lru_cache(maxsize=8)
def _raw_messages(path: Path, mtime_ns: int) -> dict[str, list[tuple[int, bytes]]]:
    """(log time, payload bytes) of every message of ``path`` by topic, in log order: one pass of the
    plain mcap reader per file (and version of it), however many topics a test reads."""
    by_topic: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as fh:
        for _, channel, m in make_reader(fh).iter_messages():
            by_topic.setdefault(channel.topic, []).append((m.log_time, m.data))
    return by_topic


class Independent:
    """Figures computed without orchard_hil: the plain mcap reader, json, and explicit loops."""

    @staticmethod
    def logged(path: Path, topic: str) -> list[tuple[int, dict]]:
        return [
            (t, json.loads(data)) for t, data in _raw_messages(path, path.stat().st_mtime_ns).get(topic, [])
        ]

    @staticmethod
    def log_times(path: Path) -> list[int]:
        with open(path, "rb") as fh:
            return [m.log_time for _, _, m in make_reader(fh).iter_messages()]

    @staticmethod
    def trapz(t: list[float], f: list[float]) -> float:
        return sum(0.5 * (f[i] + f[i + 1]) * (t[i + 1] - t[i]) for i in range(len(t) - 1))

    @staticmethod
    def settling(t: list[float], e: list[float], tol: float) -> float | None:
        if abs(e[-1]) > tol:
            return None
        k = len(e) - 1
        while k > 0 and abs(e[k - 1]) <= tol:
            k -= 1
        return t[k] - t[0]

    @classmethod
    def path_distance(cls, path: Path, rows: list, t: list[float]) -> dict[str, float | None]:
        """Distance of each pose (x_d + x_e, y_d + y_e) to the polyline of the reference points,
        by brute force over every segment, for the ticks after the session's check.transient."""
        config = json.loads(read_session(path).metadata.get("config", {}).get("resolved", "{}"))
        transient = (config.get("check") or {}).get("transient", 3.0)
        ref = np.array([(p["x_d"], p["y_d"]) for _, p in rows])
        pts = np.array([(p["x_d"] + p["x_e"], p["y_d"] + p["y_e"]) for _, p in rows])
        pts = pts[np.asarray(t) >= transient]
        if not len(pts):
            return {"cross_track_rms": None, "cross_track_max": None}
        a, b = ref[:-1], ref[1:]
        ab = b - a
        ab2 = np.maximum((ab * ab).sum(axis=1), 1e-300)
        d = np.empty(len(pts))
        for i in range(0, len(pts), 128):  # every pose against every segment, 128 poses at a time
            block = pts[i : i + 128]
            rel = block[:, None, :] - a[None, :, :]
            u = np.clip((rel * ab[None]).sum(axis=2) / ab2[None], 0.0, 1.0)
            foot = a[None] + u[..., None] * ab[None]
            d[i : i + 128] = np.hypot(*(block[:, None, :] - foot).transpose(2, 0, 1)).min(axis=1)
        return {"cross_track_rms": float(np.sqrt(np.mean(d * d))), "cross_track_max": float(d.max())}

    @classmethod
    def tracking(cls, path: Path) -> dict[str, float | None]:
        """docs/CONTROL_LAW.md section 10 figures over the ticks that logged /control/tracking."""
        rows = cls.logged(path, "/control/tracking")
        t = [(ns - rows[0][0]) * 1e-9 for ns, _ in rows]
        xe, ye, th, ct = ([p[k] for _, p in rows] for k in ("x_e", "y_e", "theta_e", "cross_track"))
        cmd = dict(cls.logged(path, "/control/command"))
        sliding = dict(cls.logged(path, "/control/sliding"))
        v = [cmd[ns]["v"] for ns, _ in rows]
        w = [cmd[ns]["w"] for ns, _ in rows]
        pos = [abs(a) + abs(b) for a, b in zip(xe, ye)]
        span = t[-1] - t[0]
        out = {
            "iae_position": cls.trapz(t, pos),
            "ise_position": cls.trapz(t, [a * a + b * b for a, b in zip(xe, ye)]),
            "itae_position": cls.trapz(t, [ti * p for ti, p in zip(t, pos)]),
            "iae_heading": cls.trapz(t, [abs(a) for a in th]),
            "ise_heading": cls.trapz(t, [a * a for a in th]),
            "itae_heading": cls.trapz(t, [ti * abs(a) for ti, a in zip(t, th)]),
            "tracking_error_rms": math.sqrt(sum(c * c for c in ct) / len(ct)),
            "tracking_error_max": max(abs(c) for c in ct),
            "heading_error_rms": math.sqrt(sum(a * a for a in th) / len(th)),
            "final_position_error": math.hypot(xe[-1], ye[-1]),
            "chatter_v": sum(abs(v[i + 1] - v[i]) for i in range(len(v) - 1)) / span,
            "chatter_w": sum(abs(w[i + 1] - w[i]) for i in range(len(w) - 1)) / span,
            "peak_v": max(abs(a) for a in v),
            "peak_w": max(abs(a) for a in w),
            "samples": len(rows),
        }
        out.update(cls.path_distance(path, rows, t))
        for name, signal, tol in (
            ("settling_x", xe, 0.01),
            ("settling_y", ye, 0.01),
            ("settling_theta", th, 0.01),
        ):
            out[name] = cls.settling(t, signal, tol)
        for name in ("s1", "s2", "s3"):
            out[f"settling_{name}"] = cls.settling(t, [sliding[ns][name] for ns, _ in rows], 0.01)
        return out


@pytest.fixture(scope="session")
def independent() -> type[Independent]:
    return Independent


def assert_tracking_matches(report, expected: dict[str, float | None]) -> None:
    """Every figure of ``expected`` (from :class:`Independent`) equals the report's."""
    tr = report.tracking
    got = dict(
        tr.metrics,
        heading_error_rms=tr.heading_error_rms,
        final_position_error=tr.final_position_error,
        samples=tr.samples,
        cross_track_rms=tr.cross_track_rms,
        cross_track_max=tr.cross_track_max,
    )
    for name, want in expected.items():
        if want is None:
            assert got[name] is None, name
        else:
            assert got[name] == pytest.approx(want, rel=1e-9, abs=1e-12), name


@pytest.fixture(scope="session")
def tracking_matches():
    return assert_tracking_matches
