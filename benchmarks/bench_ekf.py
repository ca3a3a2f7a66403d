"""One estimator cycle (predict + odometry + gyro + GNSS position update) beside the bare filterpy EKF.

    python3 benchmarks/bench_ekf.py [--cycles N]

Three variants run interleaved in the same process, so machine stalls hit them alike:

bare filterpy   ExtendedKalmanFilter with the same predict_x / F and the same three updates,
                no gating, no bookkeeping, the GNSS position already in ENU;
estimator, ENU  PoseEstimator.update_position: the GNSS fix already in ENU (the filter's own cost);
estimator       PoseEstimator.update_gnss with a geodetic GnssFix (includes pymap3d's conversion);
and, for scale, the estimator's tick without a fix (GNSS comes at 10 Hz).

Prints the median [us] of each and its ratio to the bare filter. The 100 Hz tick budget is 150 us in
total; the goal for this cycle is under 100 us. (GNSS arrives at 10 Hz, so a real tick usually has
only the first three parts.)
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from orchard_hil.estimation import EstimatorConfig, PoseEstimator, models
from orchard_hil.estimation.config import DatumConfig, InitConfig
from orchard_hil.estimation.geodesy import Datum, LocalFrame
from orchard_hil.estimation.observations import FixQuality, GnssFix

DT = 0.01  # [s]
DATUM = Datum(44.30612, 86.05489, 450.0)


class BareEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the same nonlinear prediction, nothing else."""

    dt: float = DT
    x: np.ndarray

    def predict_x(self, u: object = 0) -> None:
        self.x = models.motion(self.x, self.dt)


def bare_filter(cfg: EstimatorConfig) -> tuple[BareEKF, Callable[[int], None]]:
    f = BareEKF(dim_x=models.DIM, dim_z=2)
    f.x = np.array([[0.0], [0.0], [0.0], [1.0], [0.0], [0.0]])
    f.P = np.diag([0.02**2, 0.02**2, 0.01**2, 0.1, 0.1, 1e-4])
    f.Q = models.process_noise(DT, cfg.process)
    R_odo = np.diag([cfg.odometry.sigma_v**2, cfg.odometry.sigma_w**2])
    R_gyro = np.array([[cfg.gyro.sigma**2]])
    R_gnss = np.diag([0.02**2, 0.02**2])
    lf, ll = cfg.gnss.lever_arm

    def cycle(k: int) -> None:
        t = k * DT
        f.F = models.motion_jacobian(f.x, DT)
        f.predict()
        f.update(np.array([[1.0], [0.0]]), lambda x: models.ODOMETRY_H, models.odometry_h, R=R_odo)
        f.update(np.array([[0.002]]), lambda x: models.GYRO_H, models.gyro_h, R=R_gyro)
        f.update(
            np.array([[t], [0.0]]),
            lambda x: models.gnss_position_jacobian(x, lf, ll),
            lambda x: models.gnss_position_h(x, lf, ll),
            R=R_gnss,
        )

    return f, cycle


def estimator(cfg: EstimatorConfig, gnss: str, cycles: int) -> Callable[[int], None]:
    est = PoseEstimator(cfg)
    frame = LocalFrame(DATUM)

    def fix(t: float, x: float) -> GnssFix:
        lat, lon, alt = frame.to_geodetic(x, 0.0, 0.0)
        return GnssFix(
            t=t,
            utc=None,
            lat=lat,
            lon=lon,
            alt=alt,
            quality=FixQuality.RTK_FIXED,
            num_sv=18,
            hdop=0.7,
            sigma_east=0.02,
            sigma_north=0.02,
        )

    est.update_gnss(0.0, fix(0.0, 0.0))
    assert est.ready
    fixes = [fix(k * DT, k * DT) for k in range(cycles + 1)]  # converted outside the timed region

    def cycle(k: int) -> None:
        t = k * DT
        est.predict(t)
        est.update_odometry(t, 1.0, 1.0)
        est.update_gyro(t, 0.002)
        if gnss == "geodetic":
            est.update_gnss(t, fixes[k])
        elif gnss == "enu":
            est.update_position(t, t, 0.0, 0.02, 0.02)

    return cycle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=4000)
    args = parser.parse_args()
    cfg = EstimatorConfig(
        datum=DatumConfig(lat=DATUM.lat, lon=DATUM.lon, alt=DATUM.alt), init=InitConfig(heading="config")
    )
    _, bare = bare_filter(cfg)
    n = args.cycles
    variants = {
        "bare filterpy": bare,
        "estimator, ENU": estimator(cfg, "enu", n),
        "estimator": estimator(cfg, "geodetic", n),
        "estimator, no GNSS": estimator(cfg, "none", n),
    }
    times: dict[str, list[float]] = {name: [] for name in variants}
    clock = time.perf_counter_ns
    for k in range(1, args.cycles + 1):
        for name, cycle in variants.items():  # interleaved: a stall hits every variant alike
            t0 = clock()
            cycle(k)
            times[name].append((clock() - t0) / 1e3)
    base = statistics.median(times["bare filterpy"][100:])
    print(f"one predict + odometry + gyro + GNSS cycle, median of {args.cycles - 100} [us]:")
    for name, ts in list(times.items())[:3]:
        med = statistics.median(ts[100:])
        print(
            f"  {name:16s} {med:7.1f} us   x{med / base:4.2f} of bare filterpy   (goal < 100 us: "
            f"{'met' if med < 100 else 'MISSED'})"
        )
    med = statistics.median(times["estimator, no GNSS"][100:])
    print(f"  a tick without a fix (9 of 10 at 10 Hz GNSS): {med:.1f} us")
    geo = []
    frame = LocalFrame(DATUM)
    for k in range(2000):
        t0 = clock()
        frame.to_enu(DATUM.lat + 1e-6 * k, DATUM.lon, DATUM.alt)
        geo.append((clock() - t0) / 1e3)
    print(f"  of which pymap3d geodetic -> ENU: {statistics.median(geo):.1f} us")


if __name__ == "__main__":
    main()
