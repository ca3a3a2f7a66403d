"""The simulated receiver's NMEA: pynmeagps parses it with valid checksums, and the positions map
back through pymap3d to the true ENU pose within 1 mm before noise."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pynmeagps import VALCKSUM, NMEAMessage, NMEAReader

from emulator import nmea
from emulator.config import DatumConfig, EmulatorConfig, FaultConfig, GnssConfig
from emulator.gnss import GnssReceiver, compass_degrees
from emulator.world import World
from protocols.messages import Control, ControlAction, DriveCommand


def parse_all(raw: bytes) -> dict[str, NMEAMessage]:
    """Every sentence of ``raw`` parsed with checksum validation, keyed by sentence id."""
    lines = raw.split(b"\r\n")
    assert lines[-1] == b""  # every sentence ends in CR LF
    out: dict[str, NMEAMessage] = {}
    for line in lines[:-1]:
        msg = NMEAReader.parse(line + b"\r\n", validate=VALCKSUM)
        out[msg.msgID] = msg
    return out


def receiver(
    config: GnssConfig = GnssConfig(),
    datum: DatumConfig = DatumConfig(),
    faults: FaultConfig = FaultConfig(),
    seed: int = 0,
) -> GnssReceiver:
    return GnssReceiver(config, datum, faults, np.random.default_rng(seed))


datums = st.builds(
    DatumConfig, lat=st.floats(-80.0, 80.0), lon=st.floats(-179.9, 179.9), alt=st.floats(-100.0, 3000.0)
)
offsets = st.floats(-2000.0, 2000.0)


@settings(max_examples=150)
@given(datum=datums, x=offsets, y=offsets, theta=st.floats(-math.pi, math.pi))
def test_noise_free_fix_maps_back_to_the_true_enu_position_within_1_mm(
    datum: DatumConfig, x: float, y: float, theta: float
) -> None:
    gnss = receiver(GnssConfig(geoid_separation=12.5), datum)
    fix = gnss.fix(3.0, x, y, theta, 0.0, noise=False)
    parsed = parse_all(nmea.epoch("GN", fix))
    gga = parsed["GGA"]
    assert gga.quality == 4
    h = gga.alt + gga.sep  # MSL altitude + geoid separation = ellipsoidal height
    e, n, u = pymap3d.geodetic2enu(gga.lat, gga.lon, h, datum.lat, datum.lon, datum.alt)
    assert math.hypot(e - x, n - y) < 1e-3
    assert abs(u) < 1e-3
    rmc = parsed["RMC"]
    assert (rmc.lat, rmc.lon) == (gga.lat, gga.lon) and rmc.status == "A" and rmc.posMode == "R"
    heading = math.radians(90.0 - parsed["HDT"].headingT)
    assert abs(math.remainder(heading - theta, 2 * math.pi)) < 1e-4


def test_epoch_contents_time_speed_course_and_sigmas() -> None:
    config = GnssConfig()
    fix = receiver(config).fix(12.34, 10.0, -5.0, math.pi / 2, 1.5, noise=False)  # driving north
    parsed = parse_all(nmea.epoch("GN", fix))
    assert list(parsed) == ["RMC", "GGA", "GST", "HDT"]
    rmc, gst = parsed["RMC"], parsed["GST"]
    assert rmc.time == dt.time(8, 0, 12, 340000) and rmc.date == dt.date(2025, 6, 1)
    assert rmc.spd == pytest.approx(1.5 * 3600 / 1852, abs=1e-3)
    assert rmc.cog == pytest.approx(0.0, abs=0.01) and parsed["HDT"].headingT == pytest.approx(0.0, abs=1e-3)
    assert (gst.stdLat, gst.stdLong, gst.stdAlt) == (
        config.sigma_horizontal,
        config.sigma_horizontal,
        config.sigma_vertical,
    )
    assert parsed["GGA"].numSV == config.satellites and config.hdop == parsed["GGA"].HDOP


def test_noise_has_the_configured_sigma_and_is_seeded() -> None:
    datum = DatumConfig()
    gnss = receiver(datum=datum, seed=3)
    east = []
    for k in range(2000):
        gga = parse_all(nmea.gga("GN", gnss.fix(k * 0.1, 5.0, 5.0, 0.0, 0.0)))["GGA"]
        e, n, _ = pymap3d.geodetic2enu(gga.lat, gga.lon, gga.alt, datum.lat, datum.lon, datum.alt)
        east.append((e - 5.0, n - 5.0))
    errors = np.array(east)
    assert errors.std(axis=0) == pytest.approx([0.02, 0.02], rel=0.1)
    assert np.abs(errors.mean(axis=0)).max() < 0.002
    assert receiver(seed=3).fix(0.0, 1, 2, 0, 0) == receiver(seed=3).fix(0.0, 1, 2, 0, 0)


def test_outage_windows_silent_or_no_fix_and_rtk_float() -> None:
    silent = receiver(faults=FaultConfig(gnss_outage=(1.0, 2.0)))
    counts = [len(silent.poll(0.1 * k, 0, 0, 0, 0)) for k in range(1, 31)]
    assert counts == [1] * 9 + [0] * 11 + [1] * 10
    assert silent.silent_epochs == 11
    no_fix = receiver(faults=FaultConfig(gnss_outage=(1.0, 2.0), gnss_outage_mode="no_fix"))
    epochs = [no_fix.poll(0.1 * k, 0, 0, 0, 0) for k in range(1, 31)]
    assert all(len(e) == 1 for e in epochs)
    parsed = parse_all(epochs[14][0])
    assert parsed["GGA"].quality == 0 and parsed["RMC"].status == "V" and parsed["HDT"].headingT == ""
    floating = receiver(faults=FaultConfig(rtk_float=(1.0, 2.0)))
    parsed = parse_all(nmea.epoch("GN", floating.fix(1.5, 0, 0, 0, 0)))
    assert parsed["GGA"].quality == 5 and parsed["RMC"].posMode == "F"
    assert parsed["GST"].stdLat == GnssConfig().sigma_float


def test_minutes_carry_into_degrees_and_hemispheres() -> None:
    assert nmea.format_angle(44.99999999999, 2) == ("4500.0000000", False)
    assert nmea.format_angle(-0.5, 3) == ("00030.0000000", True)
    assert nmea.checksum("GPHDT,,T") == "1B"


def test_compass_heading_from_enu_yaw() -> None:
    assert compass_degrees(0.0) == 90.0  # facing east
    assert compass_degrees(math.pi / 2) == 0.0  # facing north
    assert compass_degrees(-math.pi / 2) == 180.0
    assert compass_degrees(math.pi) == 270.0


def test_world_gnss_follows_the_driven_pose() -> None:
    config = dataclasses.replace(
        EmulatorConfig(), gnss=GnssConfig(sigma_horizontal=0.0, sigma_vertical=0.0, sigma_heading=0.0)
    )
    world = World(config)
    world.receive(Control(ControlAction.ENABLE))
    datum = config.datum
    worst = 0.0
    for k in range(300):
        world.receive(DriveCommand(0.8, 0.4), counter=k % 16)
        world.step(0.01)
        for out in world.outputs():
            if isinstance(out, bytes):
                gga = parse_all(out)["GGA"]
                e, n, _ = pymap3d.geodetic2enu(gga.lat, gga.lon, gga.alt, datum.lat, datum.lon, datum.alt)
                truth = world.truth  # the epoch is sampled at the end of this step
                worst = max(worst, math.hypot(e - truth.x, n - truth.y))
    assert world.gnss.epochs == 30 and worst < 1e-3
