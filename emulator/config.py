"""The emulator's configuration: the ``[emulator]`` table of a scenario TOML, as frozen dataclasses.

Every number a user can change is here with its unit; ``configs/emulator.toml`` lists the defaults
with comments and is tested to equal them. Loaded with :mod:`protocols.configfile` (the same loader
the host uses), so a typo or a bad value is one line naming the key.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from protocols.configfile import (
    ConfigError,
    closed_interval,
    from_dict,
    load_toml,
    non_negative,
    positive,
    section,
    spec,
    to_dict,
)

#: a closed time window [start, end] on the emulator's clock [s]
Window = tuple[float, float]


def _window(doc: str) -> Window | None:
    return spec(None, unit="s", check=lambda v: math.isfinite(v) and v >= 0, rule=">= 0", doc=doc)


def _check_window(where: str, window: Window | None) -> None:
    if window is not None and window[1] < window[0]:
        raise ConfigError(f"{where}: window end {window[1]:g} is before its start {window[0]:g} [s]")


def in_window(t: float, window: Window | None) -> bool:
    """True when ``t`` [s] lies in the closed window (never for ``None``)."""
    return window is not None and window[0] <= t <= window[1]


SIDES = ("left", "right")


def _optional(unit: str, check: Callable[[float], bool], rule: str, doc: str) -> Any:
    return spec(None, unit=unit, check=check, rule=rule, doc=doc)


def _finite_positive(v: float) -> bool:
    return math.isfinite(v) and v > 0


def _finite_non_negative(v: float) -> bool:
    return math.isfinite(v) and v >= 0


@dataclass(frozen=True, slots=True)
class Drive:
    """One side's drive with every value resolved (a side's own value, else the chassis-wide one)."""

    time_constant: float  # [s] first-order lag of the speed loop
    dead_time: float  # [s] pure delay between the setpoint and the speed loop
    gain: float  # [-] achieved wheel speed per unit of setpoint
    deadband: float  # [m/s] setpoints with |setpoint| < deadband give 0
    max_speed: float  # [m/s] saturation
    max_accel: float  # [m/s^2] acceleration limit


@dataclass(frozen=True)
class SideConfig:
    """``[emulator.chassis.left]`` / ``[emulator.chassis.right]``: one side's drive. A key left out
    takes the chassis-wide value of the same name from ``[emulator.chassis]``."""

    motor_time_constant: float | None = _optional(
        "s", _finite_positive, "> 0", "this side's first-order speed-loop lag"
    )
    dead_time: float | None = _optional(
        "s", lambda v: math.isfinite(v) and 0 <= v <= 1.0, "in [0, 1]", "this side's pure delay"
    )
    gain: float | None = _optional(
        "-", lambda v: math.isfinite(v) and 0.2 <= v <= 5.0, "in [0.2, 5]", "this side's speed gain"
    )
    deadband: float | None = _optional("m/s", _finite_non_negative, ">= 0", "this side's deadband")
    max_wheel_speed: float | None = _optional("m/s", _finite_positive, "> 0", "this side's saturation")
    max_wheel_accel: float | None = _optional("m/s^2", _finite_positive, "> 0", "this side's torque limit")


@dataclass(frozen=True)
class ChassisConfig:
    """The skid-steer base: docs/CONTROL_LAW.md Eq. (1) geometry, the ICR kinematics of a skidding base
    (docs/CHASSIS_MODEL.md Eq. (C1)-(C4)), the wheel drives and the latencies around the firmware.

    The defaults are the ideal unicycle of Eq. (1) with an 80 ms lag: no skid, no delay."""

    track_width: float = positive("m", 0.6, doc="L in Eq. (1): distance between left and right wheel tracks")
    motor_time_constant: float = positive("s", 0.08, doc="first-order lag of each side's speed loop")
    max_wheel_speed: float = positive("m/s", 1.6, doc="motor saturation: a side cannot exceed this")
    max_wheel_accel: float = positive("m/s^2", 3.0, doc="torque limit: a side cannot change faster")
    dead_time: float = spec(
        0.0,
        unit="s",
        check=lambda v: math.isfinite(v) and 0 <= v <= 1.0,
        rule="in [0, 1]",
        doc="pure delay between a side's setpoint and its speed loop (motor driver, CAN to the drives)",
    )
    gain: float = spec(
        1.0,
        unit="-",
        check=lambda v: math.isfinite(v) and 0.2 <= v <= 5.0,
        rule="in [0.2, 5]",
        doc="achieved wheel speed per unit of setpoint (speed-loop calibration)",
    )
    deadband: float = non_negative(
        "m/s", 0.0, doc="a side's setpoint with |setpoint| < deadband gives no motion (static friction)"
    )
    turn_slip: float = closed_interval(
        0.0, 0.9, "-", 0.0, doc="fraction of the kinematic yaw rate lost to skidding"
    )
    track_width_factor: float = spec(
        1.0,
        unit="-",
        check=lambda v: math.isfinite(v) and 0.5 <= v <= 5.0,
        rule="in [0.5, 5]",
        doc="chi: effective track width chi L; yaw rate w = (v_r - v_l) / (chi L) (Mandow 2007)",
    )
    icr_offset: float = spec(
        0.0,
        unit="m",
        check=lambda v: math.isfinite(v) and abs(v) <= 1.0,
        rule="in [-1, 1]",
        doc="x_ICR: longitudinal offset of the instantaneous centre of rotation ahead of the "
        "reference point; body lateral velocity v_y = -x_ICR w",
    )
    lateral_slip: float = non_negative(
        "s",
        0.0,
        doc="outward skid in a turn: body lateral velocity -lateral_slip v w (v w: centripetal acceleration)",
    )
    command_latency: float = spec(
        0.0,
        unit="s",
        check=lambda v: math.isfinite(v) and 0 <= v <= 1.0,
        rule="in [0, 1]",
        doc="host -> firmware delay of every host message on the chassis side (bus, drivers)",
    )
    telemetry_latency: float = spec(
        0.0,
        unit="s",
        check=lambda v: math.isfinite(v) and 0 <= v <= 1.0,
        rule="in [0, 1]",
        doc="firmware -> host delay of every telemetry message on the chassis side",
    )
    physics_rate: float = spec(
        1000.0,
        unit="Hz",
        check=lambda v: math.isfinite(v) and v >= 500,
        rule=">= 500",
        doc="fixed integration rate of the physics",
    )
    left: SideConfig = field(default_factory=SideConfig)
    right: SideConfig = field(default_factory=SideConfig)

    def drive(self, side: str) -> Drive:
        """The resolved drive of ``side`` ("left" or "right")."""
        own: SideConfig = getattr(self, side)

        def pick(value: float | None, default: float) -> float:
            return default if value is None else value

        return Drive(
            time_constant=pick(own.motor_time_constant, self.motor_time_constant),
            dead_time=pick(own.dead_time, self.dead_time),
            gain=pick(own.gain, self.gain),
            deadband=pick(own.deadband, self.deadband),
            max_speed=pick(own.max_wheel_speed, self.max_wheel_speed),
            max_accel=pick(own.max_wheel_accel, self.max_wheel_accel),
        )

    @property
    def effective_track_width(self) -> float:
        """chi L [m]: the track width the yaw rate sees (Eq. (C1))."""
        return self.track_width_factor * self.track_width


@dataclass(frozen=True)
class FirmwareConfig:
    """The STM32 firmware: watchdog, limits applied again on the chassis, telemetry schedule."""

    watchdog_timeout: float = positive("s", 0.25, doc="enabled without a valid drive command -> stop")
    stop_decel: float = positive("m/s^2", 6.0, doc="wheel setpoint ramp when stopping (watchdog, idle)")
    max_v: float = positive("m/s", 1.2, doc="forward speed limit applied to commands")
    max_w: float = positive("rad/s", 2.0, doc="yaw rate limit applied to commands")
    odometry_rate: float = positive("Hz", 100.0, doc="WheelOdometry telemetry rate")
    imu_rate: float = positive("Hz", 100.0, doc="Imu telemetry rate")
    status_rate: float = positive("Hz", 10.0, doc="Status telemetry rate")
    battery_voltage: float = positive("V", 25.2, doc="reported battery voltage")
    reboot_duration: float = non_negative("s", 0.3, doc="silent time while the chassis restarts")
    fingerprint: int | None = spec(
        None,
        unit="-",
        check=lambda v: 0 <= v < 2**32,
        rule="in [0, 2^32)",
        doc="report this DBC fingerprint instead of the build's (tests a refusal)",
    )
    key_file: str = spec(
        "",
        doc="accept only host frames signed with the key in this file (64 hex digits, mode 600; "
        "SPEC.md 4.3); empty: unsigned frames are accepted",
    )
    key_id: int = spec(
        0, unit="-", check=lambda v: 0 <= v <= 255, rule="in [0, 255]", doc="the key id the host signs with"
    )
    auth_window: float = positive(
        "s",
        60.0,
        doc="a signed frame older than this behind the newest accepted one is a replay (MAVLink: one minute)",
    )


@dataclass(frozen=True)
class ImuConfig:
    """The chassis IMU: yaw rate with a scale factor, a constant bias and white noise; body accelerations."""

    yaw_rate_bias: float = spec(0.002, unit="rad/s", doc="constant gyro bias")
    yaw_rate_scale: float = spec(
        1.0,
        unit="-",
        check=lambda v: math.isfinite(v) and 0.5 <= v <= 2.0,
        rule="in [0.5, 2]",
        doc="gyro scale factor: measured = scale * true yaw rate + bias + noise",
    )
    yaw_rate_noise: float = non_negative("rad/s", 0.003, doc="white noise standard deviation per sample")
    accel_noise: float = non_negative("m/s^2", 0.05, doc="white noise standard deviation per sample")


@dataclass(frozen=True)
class EncoderConfig:
    """Wheel encoders: speeds are measured as whole counts per odometry period."""

    counts_per_rev: int = spec(4096, unit="1/rev", check=lambda v: v > 0, rule="> 0")
    wheel_radius: float = positive("m", 0.15)

    @property
    def counts_per_metre(self) -> float:
        """Encoder counts per metre of wheel travel [1/m]."""
        return self.counts_per_rev / (2.0 * math.pi * self.wheel_radius)


#: the receiver's clock starts no earlier than GPS time and leaves a year of headroom to datetime.max
GNSS_EPOCH = _dt.datetime(1980, 1, 6, tzinfo=_dt.UTC)
LAST_START = _dt.datetime(9998, 12, 31, tzinfo=_dt.UTC)


@dataclass(frozen=True)
class GnssConfig:
    """The RTK GNSS receiver on its own serial port (NMEA 0183: GGA, RMC, GST, HDT)."""

    rate: float = positive("Hz", 10.0, doc="epochs per second")
    sigma_horizontal: float = non_negative("m", 0.02, doc="RTK-fixed position noise per axis")
    sigma_vertical: float = non_negative("m", 0.03)
    sigma_float: float = non_negative("m", 0.25, doc="position noise per axis in RTK float")
    sigma_heading: float = non_negative("rad", 0.004, doc="dual-antenna heading noise")
    fix_quality: Literal[1, 2, 4, 5] = spec(
        4, unit="-", doc="GGA quality: 1 single, 2 DGPS, 4 RTK fixed, 5 float"
    )
    satellites: int = spec(18, unit="-", check=lambda v: 0 <= v <= 99, rule="in [0, 99]")
    hdop: float = positive("-", 0.7)
    geoid_separation: float = spec(0.0, unit="m", doc="geoid above ellipsoid; GGA altitude is MSL")
    heading: bool = spec(True, doc="send HDT (dual-antenna heading)")
    talker: str = spec("GN", check=lambda v: len(v) == 2 and v.isalpha() and v.isupper(), rule="two capitals")
    utc_start: str = spec("2025-06-01T08:00:00", doc="UTC date and time at emulator t = 0 (ISO 8601)")
    baud: int = spec(
        0,
        unit="Bd",
        check=lambda v: 0 <= v <= 100_000_000,
        rule="in [0, 1e8]",
        doc="line rate an epoch's bytes leave at, 8N1 (baud / 10 bytes/s, e.g. 115200: 11520 B/s); "
        "0: each epoch in one write",
    )

    def __post_init__(self) -> None:
        try:
            epoch = self.utc_epoch
        except ValueError:
            raise ConfigError(f"utc_start: not an ISO 8601 date-time, got {self.utc_start!r}") from None
        except OverflowError:  # 0001-01-01T00:00+05:00 is before datetime.min in UTC
            epoch = None
        if epoch is None or not GNSS_EPOCH <= epoch <= LAST_START:
            raise ConfigError(
                f"utc_start: must be from {GNSS_EPOCH:%Y-%m-%d} (GPS time's start) to "
                f"{LAST_START:%Y-%m-%d}, got {self.utc_start!r}"
            )

    @property
    def utc_epoch(self) -> _dt.datetime:
        """``utc_start`` as an aware UTC datetime."""
        start = _dt.datetime.fromisoformat(self.utc_start)
        return start.replace(tzinfo=_dt.UTC) if start.tzinfo is None else start.astimezone(_dt.UTC)


@dataclass(frozen=True)
class FaultConfig:
    """Injected faults. Wire faults apply to every chassis frame in both directions."""

    drop_probability: float = closed_interval(0.0, 1.0, "-", 0.0, doc="chance a frame is lost")
    corrupt_rate: float = closed_interval(0.0, 1.0, "-", 0.0, doc="chance per wire byte of a flipped bit")
    latency: float = non_negative("s", 0.0, doc="added one-way delay of every frame")
    disconnect: Window | None = _window("chassis link silent both ways")
    gnss_outage: Window | None = _window("GNSS sends nothing (or no-fix sentences)")
    gnss_outage_mode: Literal["silent", "no_fix"] = spec("silent", doc="what the receiver sends in an outage")
    rtk_float: Window | None = _window("GNSS drops from RTK fixed to float")
    reboot_at: float | None = spec(
        None,
        unit="s",
        check=lambda v: math.isfinite(v) and v >= 0,
        rule=">= 0",
        doc="the chassis restarts at this time (mode and counters reset)",
    )
    lose_enables: int = spec(
        0,
        unit="-",
        check=lambda v: v >= 0,
        rule=">= 0",
        doc="the first this many ENABLE frames from the host are lost on the wire",
    )
    times_from: Literal["start", "host"] = spec(
        "start",
        doc="what the fault times count from: the emulator's start, or the first frame a host sends "
        "(none of them applies before it)",
    )

    def __post_init__(self) -> None:
        for name in ("disconnect", "gnss_outage", "rtk_float"):
            _check_window(name, getattr(self, name))

    def untimed(self) -> FaultConfig:
        """These faults without the timed ones (windows and the reboot): before a host's first frame
        when ``times_from`` is ``host``."""
        return replace(self, disconnect=None, gnss_outage=None, rtk_float=None, reboot_at=None)

    def shifted(self, offset: float) -> FaultConfig:
        """These faults with every time ``offset`` [s] later (``times_from = "host"``: the emulator
        time of the host's first frame)."""

        def move(window: Window | None) -> Window | None:
            return None if window is None else (window[0] + offset, window[1] + offset)

        return replace(
            self,
            disconnect=move(self.disconnect),
            gnss_outage=move(self.gnss_outage),
            rtk_float=move(self.rtk_float),
            reboot_at=None if self.reboot_at is None else self.reboot_at + offset,
        )


@dataclass(frozen=True)
class DatumConfig:
    """The origin of the local ENU frame (x east, y north, z up), WGS84."""

    lat: float = closed_interval(-90.0, 90.0, "deg", 44.30612)
    lon: float = closed_interval(-180.0, 180.0, "deg", 86.05489)
    alt: float = spec(450.0, unit="m", doc="ellipsoidal height")


@dataclass(frozen=True)
class PoseConfig:
    """The robot's true pose at t = 0 in the ENU frame."""

    x: float = spec(0.0, unit="m")
    y: float = spec(0.0, unit="m")
    theta: float = closed_interval(-math.pi, math.pi, "rad", 0.0)


@dataclass(frozen=True)
class DisturbanceConfig:
    """docs/CONTROL_LAW.md Eq. (12): d(t) = amplitude * sin(2 pi frequency t) added to theta' in a window."""

    amplitude: float = non_negative("rad/s", 0.0, doc="M in Eq. (12); 0 turns the disturbance off")
    frequency: float = positive("Hz", 1.0)
    start: float = non_negative("s", 35.0)
    end: float = non_negative("s", 45.0)

    def __post_init__(self) -> None:
        _check_window("disturbance", (self.start, self.end))


@dataclass(frozen=True)
class TerrainConfig:
    """``[emulator.terrain]``: the ground under the base (docs/CHASSIS_MODEL.md Eq. (C6)-(C8)).

    Roughness is first-order low-pass filtered white noise (an Ornstein-Uhlenbeck process) added to
    the body's yaw rate and forward speed over ground, unseen by the encoders: one-sided spectrum
    S(f) = (2 rms^2 / (pi f_c)) / (1 + (f / f_c)^2), so its standard deviation is ``rms`` and its
    corner frequency f_c is ``roughness_bandwidth``. Off (and not drawn) when both rms are 0."""

    grade: float = spec(
        0.0,
        unit="-",
        check=lambda v: math.isfinite(v) and abs(v) <= 0.5,
        rule="in [-0.5, 0.5]",
        doc="ground slope rise/run towards grade_azimuth",
    )
    grade_azimuth: float = closed_interval(
        -math.pi, math.pi, "rad", 0.0, doc="ENU direction of the uphill slope (0: east)"
    )
    grade_slip: float = closed_interval(
        0.0,
        5.0,
        "-",
        0.0,
        doc="fraction of the forward speed lost per unit of uphill grade along the heading",
    )
    yaw_rate_rms: float = non_negative("rad/s", 0.0, doc="roughness: rms of the yaw rate disturbance")
    speed_rms: float = non_negative("m/s", 0.0, doc="roughness: rms of the forward speed disturbance")
    roughness_bandwidth: float = positive("Hz", 2.0, doc="roughness: corner frequency f_c of the low-pass")
    vibration_gyro: float = non_negative(
        "(rad/s)/(m/s)", 0.0, doc="IMU vibration: extra gyro white noise std per m/s of speed"
    )
    vibration_accel: float = non_negative(
        "(m/s^2)/(m/s)", 0.0, doc="IMU vibration: extra accelerometer white noise std per m/s of speed"
    )

    @property
    def rough(self) -> bool:
        """True when the roughness process is on."""
        return self.yaw_rate_rms > 0.0 or self.speed_rms > 0.0

    @property
    def vibrating(self) -> bool:
        """True when the IMU vibration noise is on."""
        return self.vibration_gyro > 0.0 or self.vibration_accel > 0.0


@dataclass(frozen=True)
class TruthConfig:
    """Ground-truth recording (its own MCAP file when ``--truth`` is given)."""

    rate: float = positive("Hz", 100.0, doc="/truth samples per second")
    flush_interval: float = positive("s", 1.0, doc="MCAP chunk flushed at least this often")


@dataclass(frozen=True)
class ServerConfig:
    """The real-time server: a fixed tick with absolute deadlines."""

    tick_rate: float = spec(
        500.0,
        unit="Hz",
        check=lambda v: math.isfinite(v) and v >= 500,
        rule=">= 500",
        doc="ticks per second (each polls the link, steps the physics, sends)",
    )
    max_stall: float = positive(
        "s",
        0.5,
        doc="longest stall integrated as elapsed time; beyond it the "
        "emulator's clock slips behind the wall clock",
    )
    write_timeout: float = positive("s", 0.005, doc="longest a write to a port nobody reads may block")
    realtime_priority: int = spec(
        5,
        check=lambda p: 0 <= p <= 99,
        rule="in [0, 99]",
        doc="SCHED_FIFO priority of the emulator's threads when permitted, below the host loop's 10 "
        "(a chassis has its own MCU; on a shared machine an emulator at normal priority starves "
        "and trips its own watchdog); 0: off",
    )


@dataclass(frozen=True)
class EmulatorConfig:
    """Everything the emulator needs; the ``[emulator]`` table of a scenario file."""

    chassis: ChassisConfig = field(default_factory=ChassisConfig)
    firmware: FirmwareConfig = field(default_factory=FirmwareConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    encoders: EncoderConfig = field(default_factory=EncoderConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    datum: DatumConfig = field(default_factory=DatumConfig)
    initial_pose: PoseConfig = field(default_factory=PoseConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    truth: TruthConfig = field(default_factory=TruthConfig)
    server: ServerConfig = field(default_factory=ServerConfig)
    seed: int = spec(0, unit="-", check=lambda v: v >= 0, rule=">= 0", doc="seed of every random draw")


def load_emulator_config(path: str | Path | None) -> EmulatorConfig:
    """The ``[emulator]`` table of the TOML file at ``path`` (defaults for what it leaves out).

    ``None`` gives the built-in defaults. Raises :class:`ConfigError` with one line.
    """
    if path is None:
        return EmulatorConfig()
    return from_dict(EmulatorConfig, section(load_toml(path), "emulator"), "emulator")


#: the tables of ``[emulator]`` a chassis file may hold
CHASSIS_FILE_TABLES = ("chassis", "terrain", "imu")


def load_chassis_file(path: str | Path) -> dict[str, Any]:
    """The ``[emulator]`` tables of a chassis file (``[emulator.chassis]``, and optionally
    ``[emulator.terrain]``, ``[emulator.imu]``), checked to hold nothing else. One-line ConfigError."""
    data = load_toml(path)
    extra = sorted(set(data) - {"emulator"})
    if extra:
        raise ConfigError(
            f"{path}: a chassis file holds only [emulator.chassis/terrain/imu], found [{extra[0]}]"
        )
    emulator = section(data, "emulator")
    if "chassis" not in emulator:
        raise ConfigError(f"{path}: not a chassis file (no [emulator.chassis] table)")
    extra = sorted(set(emulator) - set(CHASSIS_FILE_TABLES))
    if extra:
        raise ConfigError(
            f"{path}: a chassis file holds only [emulator.chassis/terrain/imu], found emulator.{extra[0]}"
        )
    for name in emulator:
        from_dict(_TABLE_TYPES[name], section(emulator, name), f"emulator.{name}")  # each key checked
    return emulator


_TABLE_TYPES: dict[str, type] = {"chassis": ChassisConfig, "terrain": TerrainConfig, "imu": ImuConfig}


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        out[key] = (
            _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
        )
    return out


def with_chassis_file(config: EmulatorConfig, path: str | Path) -> EmulatorConfig:
    """``config`` with the chassis file at ``path`` laid over it: each key the file sets replaces
    the scenario's, keys it leaves out keep the scenario's value. One-line ConfigError."""
    overlay = load_chassis_file(path)
    data = _without_none(to_dict(config))
    try:
        return from_dict(EmulatorConfig, _merge(data, overlay), "emulator")
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


def _without_none(data: dict[str, Any]) -> dict[str, Any]:
    return {k: _without_none(v) if isinstance(v, dict) else v for k, v in data.items() if v is not None}
