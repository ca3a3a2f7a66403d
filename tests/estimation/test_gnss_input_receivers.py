"""What real receivers send that the NMEA input once got wrong (issue: RTCM3 interleaved on the port,
one GGA per constellation, no geoid separation, simulator mode, malformed fields, GNS)."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.estimation import EstimatorConfig, PoseEstimator
from orchard_hil.estimation.config import GnssConfig
from orchard_hil.estimation.gnss_input import GnssInput, GnssInputCounters
from orchard_hil.estimation.observations import (
    FixQuality,
    GnssCourse,
    GnssFix,
    GnssHeading,
    GnssObservation,
    RtkState,
)

NMEA_DIR = Path(__file__).resolve().parents[1] / "data" / "nmea"


def nmea(body: str) -> bytes:
    cs = 0
    for ch in body.encode():
        cs ^= ch
    return f"${body}*{cs:02X}\r\n".encode()


def gga(talker="GN", time="120000.00", quality="4", lat="4418.3672000,N", lon="08603.2934000,E", sep="-20.3"):
    return nmea(f"{talker}GGA,{time},{lat},{lon},{quality},18,0.70,221.912,M,{sep},M,1.0,0000")


def fixes(obs) -> list[GnssFix]:
    return [o for o in obs if isinstance(o, GnssFix)]


def rtcm3_frame(rng: random.Random, n: int) -> bytes:
    """An RTCM3 frame's shape (preamble 0xD3, 10-bit length, payload, 3 CRC bytes) with payload bytes
    that may be anything, '$' and LF included, as on a port carrying RTCM3 and NMEA together."""
    payload = bytes(rng.choice([0x24, 0x0A, 0x0D, 0xB5, rng.randrange(256)]) for _ in range(n))
    return bytes([0xD3, (n >> 8) & 0x03, n & 0xFF]) + payload + bytes(rng.randrange(256) for _ in range(3))


# ---- 1. chunking never changes what is parsed ----------------------------------------------------


def _feed_split(
    data: bytes, cuts: list[int], config: GnssConfig | None = None
) -> tuple[list[GnssObservation], GnssInputCounters]:
    g = GnssInput(config)
    out: list[GnssObservation] = []
    prev = 0
    for cut in sorted(set(cuts)) + [len(data)]:
        out += g.feed(data[prev:cut], 0.0)
        prev = cut
    return out, g.counters()


def test_a_sentence_after_binary_bytes_is_parsed_however_the_bytes_are_read():
    """The issue's example: 200 bytes of 0xB5, then a valid GGA, no LF between them."""
    data = b"\xb5" * 200 + gga()
    whole, whole_counts = _feed_split(data, [])
    small, small_counts = _feed_split(data, list(range(16, len(data), 16)))
    assert len(fixes(whole)) == 1 and whole == small
    assert whole_counts == small_counts
    assert whole_counts.rejected == {"garbage": 1}  # the binary prefix; no "overlong"


def test_a_sentence_longer_than_the_limit_is_overlong_however_it_is_read():
    long_gga = gga()[:-5] + b"0" * 300  # no LF yet: the same sentence continued beyond max_line
    data = long_gga + b"\r\n" + gga(time="120001.00")
    for cuts in ([], list(range(7, len(data), 7))):
        obs, counts = _feed_split(data, cuts)
        assert len(fixes(obs)) == 1 and counts.rejected == {"overlong": 1}


@settings(max_examples=25)
@given(
    seed=st.integers(0, 2**32 - 1),
    cuts=st.lists(st.integers(0, 6000), max_size=80),
    max_line=st.sampled_from([96, 128, 256]),
)
def test_chunking_never_changes_what_is_parsed(seed, cuts, max_line):
    """Real receivers' sentences with RTCM3 frames of any size between and inside lines, read in
    pieces cut anywhere: the same observations and the same counts as one read of it all."""
    rng = random.Random(seed)
    lines = (NMEA_DIR / "skytraq-dgps.log").read_bytes().splitlines(keepends=True)
    start = rng.randrange(len(lines) - 40)
    parts = []
    for line in lines[start : start + 40]:
        if rng.random() < 0.4:
            parts.append(rtcm3_frame(rng, rng.choice([5, 40, 200, 600])))
        if rng.random() < 0.1:
            parts.append(b"\r" * rng.randrange(1, 4))
        parts.append(line)
    data = b"".join(parts)
    config = GnssConfig(max_line=max_line)
    whole, whole_counts = _feed_split(data, [], config)
    split, split_counts = _feed_split(data, [c % (len(data) + 1) for c in cuts], config)
    assert split == whole
    assert split_counts == whole_counts
    assert fixes(whole), "most sentences survive the binary frames"


# ---- 2. one fix per receiver epoch ----------------------------------------------------------------


def test_one_fix_per_epoch_when_each_constellation_has_its_own_gga():
    g = GnssInput()
    out = []
    for k in range(5):
        time = f"1200{k:02d}.00"
        for talker in ("GP", "GL", "GN", "GA"):  # GN third: preferred from the second epoch on
            out += g.feed(gga(talker=talker, time=time, lat=f"4418.36{k}2000,N"), float(k))
    got = fixes(out)
    assert [f.utc for f in got] == [43200.0 + k for k in range(5)]  # one per epoch
    assert g.sentences["GGA"] == 20
    # epoch 0: GP came first (no GN seen yet); later epochs use the GN solution
    assert got[0].lat == pytest.approx(44 + 18.3602 / 60)
    # epoch 0: GL and GN same_epoch, GA not_gn; then GP, GL, GA not_gn in each of four epochs
    assert g.unusable["same_epoch"] == 2 and g.unusable["not_gn"] == 1 + 3 * 4


def test_without_gn_the_first_gga_of_an_epoch_is_used():
    g = GnssInput()
    out = []
    for k in range(3):
        for talker in ("GP", "GL"):
            out += g.feed(gga(talker=talker, time=f"1200{k:02d}.00"), float(k))
    assert len(fixes(out)) == 3 and g.unusable["same_epoch"] == 3


def test_single_constellation_fixes_are_used_again_once_gn_stops():
    g = GnssInput(GnssConfig(talker_hold=1.5))
    assert fixes(g.feed(gga(talker="GN", time="120000.00"), 0.0))
    assert not fixes(g.feed(gga(talker="GP", time="120001.00"), 1.0))  # GN 1 s ago: GN preferred
    assert fixes(g.feed(gga(talker="GP", time="120002.00"), 2.0))  # GN 2 s ago: GP is what there is


def test_one_course_per_epoch():
    g = GnssInput()
    rmc = "{}RMC,120000.00,A,4418.3672000,N,08603.2934000,E,1.944,45.00,010625,,,R,V"
    obs = g.feed(nmea(rmc.format("GP")) + nmea(rmc.format("GN")) + nmea(rmc.format("GL")), 0.0)
    assert len([o for o in obs if isinstance(o, GnssCourse)]) == 1


# ---- 3. heights -----------------------------------------------------------------------------------


def test_an_empty_geoid_separation_leaves_the_ellipsoidal_height_unknown():
    (with_sep,) = fixes(GnssInput().feed(gga(sep="-20.3"), 0.0))
    (no_sep,) = fixes(GnssInput().feed(gga(sep=""), 0.0))
    assert with_sep.alt == pytest.approx(221.912 - 20.3)
    assert math.isnan(no_sep.alt)  # not 221.912: that is above the geoid, not the ellipsoid


def test_a_first_fix_datum_without_a_height_takes_the_configured_one():
    config = EstimatorConfig.from_table({"datum": {"mode": "first_fix", "alt": 180.0}})
    est = PoseEstimator(config)
    (fix,) = fixes(GnssInput().feed(gga(sep=""), 0.0))
    est.update_gnss(0.0, fix)
    assert est.frame is not None and est.frame.datum.alt == 180.0
    est2 = PoseEstimator(config)
    (fix2,) = fixes(GnssInput().feed(gga(sep="-20.3"), 0.0))
    est2.update_gnss(0.0, fix2)
    assert est2.frame is not None and est2.frame.datum.alt == pytest.approx(201.612)


# ---- 4. simulator mode ----------------------------------------------------------------------------


def test_simulator_fixes_are_not_used_unless_allowed():
    g = GnssInput()
    assert not fixes(g.feed(gga(quality="8"), 0.0))
    assert g.unusable["simulation"] == 1 and g.rtk is RtkState.NONE
    gns = nmea("GNGNS,120001.00,4418.3672000,N,08603.2934000,E,SS,18,0.70,221.912,-20.3,,,V")
    assert not fixes(g.feed(gns, 1.0)) and g.unusable["simulation"] == 2
    allowed = GnssInput(GnssConfig(allow_simulation=True))
    (fix,) = fixes(allowed.feed(gga(quality="8"), 0.0))
    assert fix.quality is FixQuality.SIMULATION


# ---- 5. malformed fields --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "sentence",
    [
        gga(lat="4418.3672000,X"),  # invalid hemisphere letters
        gga(lon="08603.2934000,N"),
        gga(lat="4418.3672000,"),  # missing hemisphere letter
        gga(lon="08603.2934000,"),
        gga(lat="4460.3672000,N"),  # minutes >= 60
        gga(lon="08675.0000000,E"),
        gga(lat="9100.0000000,N"),  # beyond the pole
        gga(time="256199.00"),  # impossible times
        gga(time="126000.00"),
        gga(time="12000x.00"),
        nmea("GNHDT,123.4,"),  # HDT without the T flag
        nmea("GNHDT,123.4,M"),
        nmea("GNHDT,360.0,T"),  # HDT outside [0, 360)
        nmea("GNHDT,-0.5,T"),
        nmea("GNRMC,120000.00,A,4418.3672000,S,08603.2934000,Q,1.944,45.00,010625,,,R,V"),
    ],
)
def test_impossible_fields_are_rejected_as_range(sentence):
    g = GnssInput()
    obs = g.feed(sentence, 0.0)
    assert not [o for o in obs if isinstance(o, (GnssFix, GnssHeading, GnssCourse))]
    assert g.rejected == {"range": 1}


def test_valid_fields_at_the_edges_are_accepted():
    g = GnssInput()
    assert fixes(g.feed(gga(time="235960.00", lat="4459.9999999,S", lon="17959.9999999,W"), 0.0))
    headings = g.feed(nmea("GNHDT,0.000,T") + nmea("GNHDT,359.999,T"), 0.0)
    assert [h.heading_deg for h in headings if isinstance(h, GnssHeading)] == [0.0, 359.999]
    assert g.rejected == {}


def test_rmc_with_status_a_but_mode_n_is_no_course():
    g = GnssInput()
    rmc = "GNRMC,120000.00,A,4418.3672000,N,08603.2934000,E,1.944,45.00,010625,,,{},V"
    assert g.feed(nmea(rmc.format("N")), 0.0) == [] and g.unusable["no_course"] == 1
    assert g.feed(nmea(rmc.format("E").replace("120000", "120001")), 1.0) == []  # dead reckoning
    assert len(g.feed(nmea(rmc.format("R").replace("120000", "120002")), 2.0)) == 1


@pytest.mark.parametrize(
    "sentence",
    ["GPGST,,,,,", "GPGST,120000.00,,,", "GNGST,120000.00,,,,,,,", "GPGST,120000.00,1.0,,,,,,"],
)
def test_a_valid_gst_with_empty_fields_is_unusable_not_corrupt(sentence):
    g = GnssInput()
    g.feed(nmea("GNGST,115959.90,0.036,0.030,0.020,0.0,0.030,0.020,0.040"), 0.0)
    g.feed(nmea(sentence), 0.0)
    assert g.rejected == {} and g.unusable == {"no_sigma": 1}
    (fix,) = fixes(g.feed(gga(), 0.1))
    assert fix.sigma_east is None  # the older GST's figures are not carried past an empty one


def test_gns_gives_fixes_with_the_best_mode_of_its_systems():
    g = GnssInput()
    body = "GNGNS,1200{:02d}.00,4418.3672000,N,08603.2934000,E,{},18,0.70,221.912,-20.3,1.0,0000,V"
    qualities = []
    for k, mode in enumerate(["RRNN", "FANN", "DN", "A", "AANN"]):
        (fix,) = fixes(g.feed(nmea(body.format(k, mode)), float(k)))
        qualities.append(fix.quality)
        assert fix.lat == pytest.approx(44.30612) and fix.alt == pytest.approx(201.612)
    assert qualities == [
        FixQuality.RTK_FIXED,
        FixQuality.RTK_FLOAT,
        FixQuality.DGPS,
        FixQuality.SINGLE,
        FixQuality.SINGLE,
    ]
    assert not fixes(g.feed(nmea(body.format(9, "NNNN")), 9.0)) and g.unusable["no_fix"] == 1
    assert not fixes(g.feed(nmea(body.format(10, "RX")), 10.0)) and g.rejected == {"range": 1}
    assert g.sentences["GNS"] == 6


def test_gga_and_gns_of_one_epoch_give_one_fix():
    gns = nmea("GNGNS,120000.00,4418.3672000,N,08603.2934000,E,RR,18,0.70,221.912,-20.3,1.0,0000,V")
    g = GnssInput()
    assert len(fixes(g.feed(gga() + gns, 0.0))) == 1 and g.unusable["same_epoch"] == 1
