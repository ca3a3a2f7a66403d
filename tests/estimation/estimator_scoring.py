"""Score the pose estimator against the emulator's truth: seeded closed-loop runs on a simulated clock.

The emulator's ``World`` (skid-steer physics, quantised encoders, biased gyro, RTK receiver writing
NMEA) drives the bypass path of docs/CONTROL_LAW.md section 9, steered from the *estimate* as on the robot,
by reference feed-forward with a Kanayama-style correction (:func:`follow`). (The dual-loop
controller with its R = 100 differentiator turns the estimate's centimetre steps at each GNSS
update into yaw-rate spikes beyond the chassis limit and leaves the path; tracking is not what is
scored here.) Telemetry is stamped with the simulated time it became due (World is
stepped in 1 ms, its physics rate) and handed to the estimator at each 100 Hz tick in arrival order,
GNSS bytes through :class:`GnssInput`, exactly as the live tick does (odometry and IMU of one
telemetry cycle as one stacked update, :meth:`PoseEstimator.update_chassis`).

Run as a script for the figures: ``python3 tests/estimation/estimator_scoring.py``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from emulator.config import DisturbanceConfig, EmulatorConfig, FaultConfig, PoseConfig
from emulator.world import World
from orchard_hil.control import wrap
from orchard_hil.estimation import EstimatorConfig, GnssFix, GnssInput, PoseEstimator
from orchard_hil.estimation.config import DatumConfig, GnssConfig
from orchard_hil.trajectory import ReferenceSample, bypass
from protocols.messages import Control, ControlAction, DriveCommand, Imu, WheelOdometry

TICK = 0.01  # [s] host loop period (100 Hz)
WORLD_STEP = 0.001  # [s] emulator stepping = its physics rate: telemetry stamped to the millisecond


@dataclass(frozen=True)
class Score:
    """Errors of one run, over the scored ticks (estimate ready, after ``settle``)."""

    position_rmse: float  # [m] estimate vs truth
    gnss_rmse: float  # [m] raw GNSS fixes vs truth at the fix time
    heading_rmse: float  # [rad]
    max_position_error: float  # [m]
    outage_drift: float  # [m] largest position error inside the GNSS outage (nan: no outage)
    outage_sigma_xy: float  # [m] the estimator's own sigma_xy at the end of the outage
    ticks: int
    rejections: dict[str, int]
    max_cross_track: float  # [m] truth vs reference: the controller on the estimate stays on the path

    def line(self, name: str) -> str:
        outage = (
            ""
            if math.isnan(self.outage_drift)
            else f"outage drift {self.outage_drift * 100:.2f} cm "
            f"(sigma_xy {self.outage_sigma_xy * 100:.1f} cm), "
        )
        return (
            f"{name}: position RMSE {self.position_rmse * 100:.2f} cm "
            f"(raw GNSS {self.gnss_rmse * 100:.2f} cm), "
            f"heading RMSE {math.degrees(self.heading_rmse):.3f} deg, max position error "
            f"{self.max_position_error * 100:.2f} cm, {outage}"
            f"max truth-reference distance {self.max_cross_track * 100:.1f} cm, rejections {self.rejections}"
        )


def follow(
    x: float,
    y: float,
    theta: float,
    ref: ReferenceSample,
    k_x: float = 1.0,
    k_y: float = 4.0,
    k_theta: float = 3.0,
) -> tuple[float, float]:
    """(v [m/s], w [rad/s]): the reference's own v, w plus a correction of the error in the robot
    frame (Kanayama et al. 1990): v = v_r cos e_th + k_x e_x, w = w_r + v_r (k_y e_y + k_th sin e_th)."""
    dx, dy = ref.x - x, ref.y - y
    c, s = math.cos(theta), math.sin(theta)
    e_x, e_y = c * dx + s * dy, -s * dx + c * dy
    e_th = wrap(ref.theta - theta)
    return ref.v * math.cos(e_th) + k_x * e_x, ref.w + ref.v * (k_y * e_y + k_theta * math.sin(e_th))


def emulator_config(
    seed: int,
    heading: bool,
    outage: tuple[float, float] | None,
    turn_slip: float = 0.0,
    gyro_bias: float = 0.002,
) -> EmulatorConfig:
    """The emulator's defaults on the bypass path, starting on it; optionally a slipping base and a worse
    gyro."""
    path = bypass()
    start = path.sample(0.0)
    base = EmulatorConfig()
    return dataclasses.replace(
        base,
        seed=seed,
        initial_pose=PoseConfig(x=start.x, y=start.y, theta=start.theta),
        chassis=dataclasses.replace(base.chassis, turn_slip=turn_slip),
        imu=dataclasses.replace(base.imu, yaw_rate_bias=gyro_bias),
        gnss=dataclasses.replace(base.gnss, heading=heading),
        faults=FaultConfig(gnss_outage=outage),
        # docs/CONTROL_LAW.md section 9: d(t) = 0.5 sin(2 pi t) on theta' for 35 s <= t <= 45 s
        disturbance=DisturbanceConfig(amplitude=0.5, frequency=1.0, start=35.0, end=45.0),
    )


def estimator_config(emu: EmulatorConfig) -> EstimatorConfig:
    d = emu.datum
    return EstimatorConfig(datum=DatumConfig(lat=d.lat, lon=d.lon, alt=d.alt), gnss=GnssConfig())


def run(
    seed: int = 1,
    heading: bool = True,
    duration: float = 50.0,
    outage: tuple[float, float] | None = None,
    settle: float = 2.0,
    turn_slip: float = 0.0,
    gyro_bias: float = 0.002,
) -> Score:
    """One seeded run of ``duration`` [s]; scored from ``settle`` [s] after the estimate is ready."""
    emu = emulator_config(seed, heading, outage, turn_slip, gyro_bias)
    world = World(emu)
    estimator = PoseEstimator(estimator_config(emu))
    gnss = GnssInput(estimator.config.gnss)
    trajectory = bypass()
    frame = None
    world.receive(Control(ControlAction.ENABLE))
    counter = 0
    t_ready = None
    pos_err, head_err, gnss_err, outage_err, cross = [], [], [], [], []
    outage_sigma = math.nan
    ticks = round(duration / TICK)
    per_tick = round(TICK / WORLD_STEP)
    for k in range(1, ticks + 1):
        for _ in range(per_tick):
            world.step(WORLD_STEP)
            t_due = world.t
            outputs = world.outputs()
            odometry = [o for o in outputs if isinstance(o, WheelOdometry)]
            imu = [o for o in outputs if isinstance(o, Imu)]
            if len(odometry) == len(imu) == 1:  # one telemetry cycle: stacked, as the Tick applies it
                estimator.update_chassis(t_due, odometry[0].v_left, odometry[0].v_right, imu[0].yaw_rate)
                outputs = [o for o in outputs if not isinstance(o, (WheelOdometry, Imu))]
            for out in outputs:
                if isinstance(out, WheelOdometry):
                    estimator.update_odometry(t_due, out.v_left, out.v_right)
                elif isinstance(out, Imu):
                    estimator.update_gyro(t_due, out.yaw_rate)
                elif isinstance(out, bytes):
                    observations = gnss.feed(out, t_due)
                    estimator.update_gnss_epoch(t_due, observations)  # as the Tick applies an epoch
                    for obs in observations:
                        if isinstance(obs, GnssFix) and t_ready is not None and t_due - t_ready >= settle:
                            frame = frame or estimator.frame
                            assert frame is not None  # the estimate is ready: its frame is set
                            e, n, _ = frame.to_enu(obs.lat, obs.lon, obs.alt)
                            truth = world.truth
                            gnss_err.append(math.hypot(e - truth.x, n - truth.y))
        t = k * TICK
        est = estimator.estimate(t)
        truth = world.truth
        if est.ready and t_ready is None:
            t_ready = t
        ref = trajectory.sample(t)
        if t_ready is None:  # open-loop feed-forward until the estimate is ready (heading from motion)
            command = DriveCommand(ref.v, ref.w)
        else:
            command = DriveCommand(*follow(est.x, est.y, est.theta, ref))
            if t - t_ready >= settle:
                err = math.hypot(est.x - truth.x, est.y - truth.y)
                pos_err.append(err)
                head_err.append(wrap(est.theta - truth.theta))
                cross.append(math.hypot(truth.x - ref.x, truth.y - ref.y))
                if outage is not None and outage[0] <= t <= outage[1]:
                    outage_err.append(err)
                    outage_sigma = est.sigma_xy
        counter = (counter + 1) % 16
        world.receive(command, counter)
    assert t_ready is not None, "the estimate never became ready"
    pos, head, raw = np.array(pos_err), np.array(head_err), np.array(gnss_err)
    return Score(
        position_rmse=float(np.sqrt(np.mean(pos**2))),
        gnss_rmse=float(np.sqrt(np.mean(raw**2))),
        heading_rmse=float(np.sqrt(np.mean(head**2))),
        max_position_error=float(pos.max()),
        outage_drift=float(max(outage_err)) if outage_err else math.nan,
        outage_sigma_xy=outage_sigma,
        ticks=len(pos),
        rejections=dict(estimator.rejections),
        max_cross_track=float(max(cross)),
    )


class RunOptions(TypedDict, total=False):
    """Keyword arguments of :func:`run` that a named run sets."""

    heading: bool
    outage: tuple[float, float]
    settle: float
    turn_slip: float
    gyro_bias: float


#: the runs the tests score and the script prints: name -> run() arguments
RUNS: dict[str, RunOptions] = {
    "with HDT": RunOptions(heading=True),
    "without HDT": RunOptions(heading=False, settle=5.0),
    "with HDT, GNSS outage 20-30 s": RunOptions(heading=True, outage=(20.0, 30.0)),
    "without HDT, GNSS outage 20-30 s": RunOptions(heading=False, outage=(20.0, 30.0), settle=5.0),
    "without HDT, outage, 20% turn slip, gyro bias 0.01 rad/s": RunOptions(
        heading=False, outage=(20.0, 30.0), settle=5.0, turn_slip=0.2, gyro_bias=0.01
    ),
}

if __name__ == "__main__":
    for name, kwargs in RUNS.items():
        print(run(**kwargs).line(name), flush=True)
