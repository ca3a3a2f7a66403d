"""An identification as text: the table `identify` prints, its JSON, and the chassis file it writes.

Pure: an :class:`~orchard_hil.identify.fit.Identification` in, strings and dicts out.
"""

from __future__ import annotations

import math
from typing import Any

from orchard_hil.identify.fit import Estimate, Identification

#: estimate name -> (chassis-file table, key) for the keys `--out` writes
CHASSIS_KEYS: dict[str, tuple[str, str]] = {
    "motor_time_constant": ("chassis", "motor_time_constant"),
    "max_wheel_speed": ("chassis", "max_wheel_speed"),
    "latency": ("chassis", "command_latency"),
    "telemetry_latency": ("chassis", "telemetry_latency"),
    "deadband": ("chassis", "deadband"),
    "track_width_factor": ("chassis", "track_width_factor"),
    "icr_offset": ("chassis", "icr_offset"),
    "lateral_slip": ("chassis", "lateral_slip"),
    "left.gain": ("chassis.left", "gain"),
    "left.time_constant": ("chassis.left", "motor_time_constant"),
    "left.max_accel": ("chassis.left", "max_wheel_accel"),
    "right.gain": ("chassis.right", "gain"),
    "right.time_constant": ("chassis.right", "motor_time_constant"),
    "right.max_accel": ("chassis.right", "max_wheel_accel"),
    "gyro_scale": ("imu", "yaw_rate_scale"),
    "gyro_bias": ("imu", "yaw_rate_bias"),
}

#: the emulator's accepted ranges, so a written file always loads (value outside: left commented)
_RANGES: dict[str, tuple[float, float]] = {
    "gain": (0.2, 5.0),
    "motor_time_constant": (1e-6, 10.0),
    "command_latency": (0.0, 1.0),
    "telemetry_latency": (0.0, 1.0),
    "deadband": (0.0, 1.0),
    "track_width_factor": (0.5, 5.0),
    "icr_offset": (-1.0, 1.0),
    "lateral_slip": (0.0, 100.0),
    "max_wheel_accel": (1e-6, 1e3),
    "max_wheel_speed": (1e-6, 1e3),
    "yaw_rate_scale": (0.5, 2.0),
    "yaw_rate_bias": (-1.0, 1.0),
}


def _value(e: Estimate) -> str:
    return f"{e.value:.4g}" if math.isfinite(e.value) else "-"


def table(result: Identification) -> list[str]:
    """The printed report: estimates with 95 % intervals, the round trip, the validation."""
    lines = [
        f"fit on {result.fit_window[0]:.1f}-{result.fit_window[1]:.1f} s, "
        f"validated on {result.validation_window[0]:.1f}-{result.validation_window[1]:.1f} s "
        "(95 % intervals from the Jacobian at the optimum, widened for correlated residuals)",
        f"{'parameter':24s} {'value':>10s} {'95 % interval':>24s}  unit",
    ]
    for e in result.estimates:
        if e.identifiable:
            interval = f"[{e.low:.4g}, {e.high:.4g}]"
            lines.append(f"{e.name:24s} {_value(e):>10s} {interval:>24s}  {e.unit}")
        else:
            lines.append(f"{e.name:24s} {'unidentifiable':>35s}  {e.unit}  ({e.why})")
    trip = result.round_trip
    if trip is not None:
        lines.append(
            f"command counter round trip: {trip.samples} Status echoes, median {trip.median * 1e3:.1f} ms, "
            f"5th percentile {trip.minimum * 1e3:.1f} ms: forward + return delay "
            f"<= {trip.high * 1e3:.1f} ms (>= {trip.low * 1e3:.1f} ms if the link has no jitter; "
            f"one command period {trip.period * 1e3:.1f} ms)"
        )
    else:
        lines.append("command counter round trip: not available (no Status echoes matched to sent commands)")
    lines.extend(age_lines(result))
    lines.append(
        "latency = the delay from a logged command to the wheels' response as the host sees it "
        "(forward + telemetry return); telemetry_latency = the return alone, from the receiver's "
        "speed over ground against the wheels' (its own link); --out writes latency less "
        "telemetry_latency as command_latency (all of it when the return is not identified)"
    )
    lines.append(f"{'validation (free run)':24s} {'RMS':>10s} {'VAF':>8s}")
    for v in result.validation:
        lines.append(f"{v.name:24s} {v.rms:10.4g} {v.vaf:7.2f} %  [{v.unit}]")
    lines.extend(f"note: {n}" for n in result.notes)
    return lines


def age_agreement(result: Identification) -> tuple[float, bool] | None:
    """The fitted host-seen ``latency`` less the (D19) round trip [s], and whether their 95 %
    intervals overlap; None without either."""
    age = result.age_round_trip
    lat = next((e for e in result.estimates if e.name == "latency"), None)
    if age is None or lat is None or not lat.identifiable:
        return None
    return lat.value - age.median, lat.low <= age.high and age.low <= lat.high


def age_lines(result: Identification) -> list[str]:
    """The (D19) round trip from the chassis' command age beside the fitted latency."""
    age = result.age_round_trip
    if age is None:
        return [
            "command round trip from the chassis' command age (Eq. D19): not available (the Status "
            "carries no known age: a protocol 1.1 chassis or a log written before the age was)"
        ]
    lines = [
        f"command round trip from the chassis' command age (Eq. D19): {age.samples} Status echoes "
        f"({age.dropped} dropped by the bracket check), median {age.median * 1e3:.1f} ms, 95 % interval "
        f"[{age.low * 1e3:.1f}, {age.high * 1e3:.1f}] ms (order statistics, {100 * age.coverage:.1f} %): "
        "from the tick to the Status' arrival, less the chassis' hold time"
    ]
    agree = age_agreement(result)
    if agree is None:
        lines.append("  against the fitted latency: not compared (latency unidentifiable)")
    else:
        diff, overlap = agree
        lines.append(
            f"  against the fitted latency (command -> wheel response as the host sees it): "
            f"{diff * 1e3:+.1f} ms, intervals {'overlap' if overlap else 'do NOT overlap'} (the fit also "
            "holds the chassis' own dead time and the motor model's error; both run from the tick's time)"
        )
    return lines


def to_json(result: Identification) -> dict[str, Any]:
    """The report as JSON-able values (non-finite numbers as null)."""

    def num(x: float) -> float | None:
        return x if math.isfinite(x) else None

    trip = result.round_trip
    age, agree = result.age_round_trip, age_agreement(result)
    return {
        "fit_window": list(result.fit_window),
        "validation_window": list(result.validation_window),
        "estimates": {
            e.name: {
                "value": num(e.value) if e.identifiable else None,
                "low": num(e.low) if e.identifiable else None,
                "high": num(e.high) if e.identifiable else None,
                "unit": e.unit,
                "identifiable": e.identifiable,
                "why": e.why,
            }
            for e in result.estimates
        },
        "round_trip": None
        if trip is None
        else {
            "samples": trip.samples,
            "min": trip.minimum,
            "low": trip.low,
            "high": trip.high,
            "period": trip.period,
        },
        "age_round_trip": None
        if age is None
        else {
            "samples": age.samples,
            "dropped": age.dropped,
            "median": age.median,
            "low": age.low,
            "high": age.high,
            "coverage": age.coverage,
            "latency_minus_round_trip": None if agree is None else agree[0],
            "intervals_overlap": None if agree is None else agree[1],
        },
        "validation": {
            v.name: {"rms": v.rms, "vaf_percent": num(v.vaf), "n": v.n} for v in result.validation
        },
        "notes": list(result.notes),
    }


def split_latency(estimates: list[Estimate]) -> list[Estimate]:
    """``estimates`` with the host-seen ``latency`` less an identified ``telemetry_latency`` (the
    command's way out alone, what the chassis table's command_latency is); unchanged otherwise."""
    tel = next((e for e in estimates if e.name == "telemetry_latency"), None)
    if tel is None or not tel.identifiable or not math.isfinite(tel.value):
        return estimates
    value = max(tel.value, 0.0)
    out = []
    for e in estimates:
        if e.name == "latency" and e.identifiable:
            e = Estimate(e.name, e.value - value, math.hypot(e.half_width, tel.half_width), e.unit)
        elif e.name == "telemetry_latency":
            e = Estimate(e.name, value, tel.half_width, e.unit)
        out.append(e)
    return out


def chassis_file(result: Identification, track_width: float, source: str) -> str:
    """A chassis file (``emulate --chassis``, the twin) with the identified values; a parameter
    the log did not determine stays at the emulator's default, named in a comment."""
    tables: dict[str, list[str]] = {
        "chassis": [f"track_width = {track_width:.6g}    # [m] geometric (the log's [limits])"]
    }
    tables.update({"chassis.left": [], "chassis.right": [], "imu": []})
    for e in split_latency(result.estimates):
        if e.name not in CHASSIS_KEYS:
            continue
        table_name, key = CHASSIS_KEYS[e.name]
        lo, hi = _RANGES[key]
        unit = f"[{e.unit}]"
        if not e.identifiable:
            tables[table_name].append(f"# {key}: not identified ({e.why}); the default stays")
        elif not lo <= e.value <= hi:
            tables[table_name].append(
                f"# {key} = {e.value:.6g}  {unit} identified outside [{lo:g}, {hi:g}]: not used"
            )
        else:
            value = max(e.value, 0.0) if key == "command_latency" else e.value
            tables[table_name].append(
                f"{key} = {value:.6g}    # {unit} 95 % interval [{e.low:.4g}, {e.high:.4g}]"
            )
    lines = [
        f"# Chassis identified by `orchard-hil identify` from {source}",
        f"# (fit {result.fit_window[0]:.1f}-{result.fit_window[1]:.1f} s, validated to "
        f"{result.validation_window[1]:.1f} s).",
        "# Use: orchard-hil emulate --check SCENARIO --chassis THIS_FILE",
        "# command_latency + telemetry_latency = the fitted host-seen delay D (all in command_latency",
        "# when the telemetry return was not identified): the delay of the wheels' response, which the",
        "# twin and emulate need; the command round trip (counter echo, command age) is reported only,",
        "# as it holds neither the chassis' dead time nor the motor model's error. Not identified: dead",
        "# time apart from D, terrain (and max_wheel_speed unless the drive asked for more, the deadband",
        "# unless setpoints crossed it): the defaults stay.",
    ]
    for name in ("chassis", "chassis.left", "chassis.right", "imu"):
        body = tables[name]
        if body:
            lines += ["", f"[emulator.{name}]", *body]
    return "\n".join(lines) + "\n"
