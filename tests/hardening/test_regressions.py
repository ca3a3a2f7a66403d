"""Inputs the fuzzers (python3 -m fuzz) found breaking a decoder, each kept here once fixed."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fuzz
from emulator.config import EmulatorConfig, load_emulator_config
from orchard_hil.config import load_host_config
from orchard_hil.estimation import EstimatorConfig, GnssInput, PoseEstimator
from orchard_hil.log import SessionLog, read_session
from orchard_hil.trajectory.waypoints import TrajectoryError, from_waypoint_file, read_waypoints
from protocols.configfile import ConfigError, from_dict, load_toml, to_dict


def nmea(body: str) -> bytes:
    return fuzz.with_checksum(body.encode()) + b"\r\n"


# ---- NMEA ------------------------------------------------------------------------------------------


def test_a_gst_sigma_of_1e155_is_rejected_and_the_filter_stays_finite():
    # fuzz_inputs nmea seed 1 input 310: the sigma squared overflowed the initial covariance to inf,
    # and the next fix crashed filterpy's update (scipy inv: "array must not contain infs or NaNs")
    data = (
        nmea("GPGST,213149.0,.0,23.8,10.6,11.6,0.4,6.513516264e+155,0.9")
        + nmea("GPGGA,213150.0,4404.12938,N,12118.8683807,W,2,06,1.3,02.569,M,-20.3,M,,")
        + nmea("GPGGA,213151.0,4404.12940,N,12118.8683800,W,2,06,1.3,02.569,M,-20.3,M,,")
    )
    g = GnssInput()
    est = PoseEstimator(EstimatorConfig.from_table({"init": {"heading": "config"}}))
    for i, line in enumerate(data.splitlines(keepends=True)):
        for obs in g.feed(line, 0.1 * i):
            est.update_gnss(0.1 * i, obs)
    assert g.rejected["range"] == 1 and g.sentences["GGA"] == 2
    assert est.ready
    assert np.isfinite(est.covariance).all() and np.isfinite(est.state).all()
    assert est.estimate(0.3).sigma_xy < 10.0  # the fixes' own DGPS sigma, not the GST's


def test_garbage_sentence_ids_with_a_right_checksum_do_not_grow_the_counters():
    # fuzz_inputs nmea seed 1 input 0 and on: every mutated id ($GP99999999999999999999,...,
    # $GP.741520706602053e+106,...) became a key of GnssInput.ignored, without bound
    g = GnssInput()
    for k in range(200):
        g.feed(nmea(f"GP{k:020d},1,2,3") + nmea(f"GPX{k}Y,1") + nmea(f"PZZ{k},1"), 0.0)
    g.feed(nmea("GPGSV,1,1,00") + nmea("PUBX,00,1"), 0.0)
    assert g.ignored == {"unknown": 400, "proprietary": 201, "GSV": 1}


# ---- config ----------------------------------------------------------------------------------------


def test_an_enum_key_given_a_table_or_an_array_is_a_config_error(tmp_path):
    # fuzz_inputs config seed 1 input 36: [controller] surface = {} raised TypeError (unhashable type)
    for value in ("{}", "['tvitsm']", "{a = 1}"):
        path = tmp_path / "c.toml"
        path.write_text(f"[controller]\nsurface = {value}\n")
        with pytest.raises(ConfigError, match=r"^controller.surface: must be one of 'tvitsm'"):
            load_host_config(path)


@pytest.mark.parametrize("value", ["[" * 2000 + "]" * 2000, "{a=" * 2000 + "1" + "}" * 2000, "9" * 5000])
def test_toml_nested_too_deeply_or_a_5000_digit_integer_is_a_config_error(tmp_path, value):
    # fuzz_inputs config seed 1 inputs 32 and 266: RecursionError and ValueError (int digit limit)
    # escaped from tomllib through load_toml
    path = tmp_path / "c.toml"
    path.write_text(f"[loop]\nrate = {value}\n")
    with pytest.raises(ConfigError, match=r"c.toml: not valid TOML \("):
        load_toml(path)


def test_an_integer_beyond_64_bits_is_a_config_error(tmp_path):
    # fuzz_inputs config seed 1 input 15: a float key given a 100-digit integer raised OverflowError
    # (int too large to convert to float); an int key took it and overflowed later (counts_per_metre)
    big = "9" * 100
    path = tmp_path / "c.toml"
    path.write_text(f"[emulator.chassis]\ntrack_width = {big}\n")
    with pytest.raises(
        ConfigError,
        match=r"^emulator.chassis.track_width: must be finite \[m\], got an integer of 100 digits$",
    ):
        load_emulator_config(path)
    path.write_text(f"[emulator.encoders]\ncounts_per_rev = {big}\n")
    with pytest.raises(ConfigError, match=r"^emulator.encoders.counts_per_rev: must fit in 64 bits"):
        load_emulator_config(path)
    path.write_text(f"[emulator]\nseed = {2**63 - 1}\n")
    assert load_emulator_config(path).seed == 2**63 - 1


def test_a_config_written_as_json_reloads_with_its_unset_optional_keys():
    # fuzz_inputs config seed 1 input 0: the emulator config as logged (to_dict, JSON) did not load
    # back: from_dict ran fingerprint's check on None (TypeError: '<=' not supported ... NoneType)
    cfg = EmulatorConfig()
    logged = json.loads(json.dumps(to_dict(cfg)))
    assert logged["firmware"]["fingerprint"] is None and logged["faults"]["disconnect"] is None
    assert from_dict(EmulatorConfig, logged, "emulator") == cfg


# ---- trajectory --------------------------------------------------------------------------------------


def test_a_waypoint_file_that_is_not_utf8_is_a_trajectory_error(tmp_path):
    # fuzz_inputs trajectory seed 1 input 1: the byte 0xde (a mutated file) raised UnicodeDecodeError
    path = tmp_path / "w.csv"
    path.write_bytes(b"x,y\n0,0\n\xde,1\n")
    with pytest.raises(TrajectoryError, match=r"w.csv: not a UTF-8 text file \(byte 8: "):
        read_waypoints(path)
    path.write_bytes(b"\xef\xbb\xbfx,y\n0,0\n3,4\n")  # a BOM is no part of the header
    assert read_waypoints(path).tolist() == [[0.0, 0.0], [3.0, 4.0]]


def test_a_waypoint_field_longer_than_the_csv_limit_is_a_trajectory_error(tmp_path):
    # fuzz_inputs trajectory seed 1 inputs 73 and 94: a quoted field of 140000 characters (a row)
    # or 400 (the header, after shrinking) raised _csv.Error: field larger than field limit (131072)
    path = tmp_path / "w.csv"
    path.write_text('x,y\n0,0\n"' + "1" * 140_000 + '",1\n')
    with pytest.raises(
        TrajectoryError, match=r"w.csv:3: not a CSV row \(field larger than field limit"
    ) as err:
        read_waypoints(path)
    assert len(str(err.value)) < 200
    path.write_text("x,y\n0,0\n" + "1" * 1000 + ",z\n")
    with pytest.raises(TrajectoryError, match=r"\.\.\. \(1002 characters\)$"):
        read_waypoints(path)


@pytest.mark.parametrize(
    "text, line",
    [("x,y\n1e308,5\n1,1\n", 2), ("x,y\n0,0\n1e200,0\n", 3), ("lat,lon,alt\n10,10,0\n10.001,10,1e300\n", 3)],
)
def test_waypoints_beyond_1000_km_are_a_trajectory_error(tmp_path, text, line):
    # fuzz_inputs trajectory seed 1 input 1828: x,y / 1e308,5 / 1,1 was accepted with an infinite
    # length and duration, its reference samples inf and nan
    path = tmp_path / "w.csv"
    path.write_text(text)
    with pytest.raises(
        TrajectoryError, match=rf"w.csv:{line}: waypoint more than 1000 km from the local frame's origin"
    ):
        from_waypoint_file(path, 0.5)


def test_a_path_that_takes_forever_at_its_speed_is_a_trajectory_error(tmp_path):
    path = tmp_path / "w.csv"
    path.write_text("x,y\n0,0\n1e5,0\n")
    with pytest.raises(TrajectoryError, match=r"at 1e-305 m/s the 100000 m path takes forever"):
        from_waypoint_file(path, 1e-305)
    assert from_waypoint_file(path, 1e-6).duration == pytest.approx(1e11)


# ---- MCAP session logs --------------------------------------------------------------------------------


def _second_chunk(data: bytes, field: str) -> int:
    """Where ``field`` ("usize", "records", ...) of the file's second chunk is."""
    return [off for kind, off, _ in fuzz.mcap_regions(data) if kind == field][1]


def test_a_chunk_claiming_2_to_the_64_uncompressed_bytes_is_a_bad_chunk(tmp_path):
    # fuzz_inputs mcap seed 1 input 243: uncompressed_size = 2^64 - 1 in a zstd chunk raised
    # OverflowError (Python int too large to convert to C ssize_t) from zstandard.decompress
    path = tmp_path / "s.mcap"
    fuzz.write_session(path, 200)
    data = bytearray(path.read_bytes())
    at = _second_chunk(bytes(data), "usize")  # uncompressed_size
    data[at : at + 8] = (2**64 - 1).to_bytes(8, "little")
    path.write_bytes(bytes(data))
    s = read_session(path)
    assert s.bad_chunks == 1 and not s.truncated
    assert 0 < len(list(s.iter_messages())) == s.message_count


def test_a_chunk_whose_records_length_is_beyond_2_to_the_63_ends_the_scan(tmp_path):
    # fuzz_inputs mcap seed 1 input 74: a chunk's records length of 2^63 or more raised OverflowError
    # (cannot fit 'int' into an index-sized integer) from mcap's stream read
    path = tmp_path / "s.mcap"
    fuzz.write_session(path, 200)
    data = bytearray(path.read_bytes())
    at = _second_chunk(bytes(data), "records") - 8  # the records' length before them
    data[at : at + 8] = (2**64 - 1).to_bytes(8, "little")
    path.write_bytes(bytes(data))
    s = read_session(path)
    assert s.truncated and s.problem.startswith("unreadable record (OverflowError")
    assert s.chunks == 1 and 0 < len(list(s.iter_messages())) == s.message_count


def test_json_payloads_that_parse_to_no_object_are_skipped(tmp_path):
    # fuzz_inputs mcap seed 1 input 1891: behind a zeroed chunk CRC a /control/command payload read
    # 1.0 (valid JSON, no object); Session.columns then raised AttributeError: 'float' has no 'get'
    path = tmp_path / "s.mcap"
    fuzz.write_session(path, 24, compression="none")
    data = bytearray(path.read_bytes())
    regions = fuzz.mcap_regions(bytes(data))
    for kind, off, _length in regions:
        if kind == "crc":
            data[off : off + 4] = bytes(4)
    payloads = [(off, length) for kind, off, length in regions if kind == "payload"]
    damaged = [payloads[0], payloads[1], payloads[3]]  # command, pose, command (each tick: + a raw one)
    for (off, length), text in zip(damaged, (b"1.0", b"[1,2]", b'"s"')):
        data[off : off + length] = text.ljust(length)
    path.write_bytes(bytes(data))
    s = read_session(path)
    messages = list(s.iter_messages())
    assert len(messages) == s.message_count - 3
    assert all(isinstance(m.payload, dict) for m in messages if m.topic != "/raw/chassis/tx")
    assert len(s.columns("/control/command", ["v"])["v"]) == s.count("/control/command") - 2  # and one pose


def test_a_damaged_repeat_of_a_channel_record_does_not_rename_the_channel(tmp_path):
    # fuzz_inputs mcap seed 1 input 8953: a repeat of channel 3 in a later record read
    # '/raw/charsis/tx'; read_session reported the channel under that name while iter_messages
    # yielded its messages as '/raw/chassis/tx' (first definition), so messages(topic) found none
    path = tmp_path / "s.mcap"
    fuzz.write_session(path, 24, compression="none")
    data = path.read_bytes()
    first = data.find(b"/raw/chassis/tx")
    again = data.find(b"/raw/chassis/tx", first + 1)  # the summary's copy of the channel record
    assert 0 < first < again
    path.write_bytes(data[:again] + b"/raw/charsis/tx" + data[again + 15 :])
    s = read_session(path)
    assert "/raw/chassis/tx" in s.channels and "/raw/charsis/tx" not in s.channels
    assert len(s.messages("/raw/chassis/tx")) == s.count("/raw/chassis/tx") == 24


@pytest.mark.parametrize("value", ["true", "4.0", "1.0"])
def test_a_literal_key_takes_its_own_type_only(tmp_path, value):
    # fuzz_inputs config seed 1 input 16211: [emulator] gnss.fix_quality = true loaded as True
    # (True == 1 is in (1, 2, 4, 5)), and 4.0 as a float quality the GGA would print as "4.0"
    path = tmp_path / "c.toml"
    path.write_text(f"[emulator.gnss]\nfix_quality = {value}\n")
    with pytest.raises(ConfigError, match=r"^emulator.gnss.fix_quality: must be one of 1, 2, 4, 5, got "):
        load_emulator_config(path)
    path.write_text("[emulator.gnss]\nfix_quality = 5\n")
    assert type(load_emulator_config(path).gnss.fix_quality) is int


@pytest.mark.parametrize("start", ["0001-01-01T00+05:00", "9999-12-31T23:59:59", "1970-01-01T00:00:00"])
def test_a_utc_start_the_emulator_clock_cannot_run_from_is_a_config_error(tmp_path, start):
    # fuzz_inputs config seed 2 input 135: utc_start = "0001-01-01T00+05:00" loaded, and
    # GnssConfig.utc_epoch then raised OverflowError (date value out of range); a start in the last
    # day of year 9999 overflows as soon as the emulator adds its time to it
    path = tmp_path / "c.toml"
    path.write_text(f'[emulator.gnss]\nutc_start = "{start}"\n')
    with pytest.raises(
        ConfigError,
        match=r"^emulator.gnss.utc_start: must be from 1980-01-06 \(GPS time's start\) to 9998-12-31",
    ):
        load_emulator_config(path)
    path.write_text('[emulator.gnss]\nutc_start = "2031-05-06T07:08:09+02:00"\n')
    assert load_emulator_config(path).gnss.utc_epoch.hour == 5


@pytest.mark.parametrize(
    "body", ["PSTI,030,213204.0,A,04.12962,N,12118.86831,W,1102.850\u00e9,0.02", "GPHDT,90.0,\u00e9"]
)
def test_a_sentence_beyond_ascii_checksummed_over_characters_is_rejected(body):
    # fuzz_inputs nmea seed 1 input 0 (with the non-ASCII mutation): pynmeagps decodes UTF-8 and
    # XORs code points, so a sentence whose checksum is wrong over its bytes (NMEA 0183) was accepted
    x = 0
    for ch in body:
        x ^= ord(ch)
    line = f"${body}*{x:02X}\r\n".encode()
    assert not fuzz.nmea_checksum_ok(line.rstrip(b"\r\n"))
    g = GnssInput()
    assert g.feed(line, 0.0) == [] and g.rejected == {"garbage": 1} and not g.sentences and not g.ignored


def test_a_huge_value_in_the_wrong_place_is_quoted_short(tmp_path):
    # fuzz_inputs config seed 5 input 350: [controller.channels] k = 999...9 (400 digits) gave a
    # 401-character message, and a 5000-character string a 5000-character one
    path = tmp_path / "c.toml"
    path.write_text("[controller.channels]\nk = " + "9" * 400 + "\n")
    with pytest.raises(
        ConfigError, match=r"^controller.channels.k: expected a list, got 9{60}\.\.\. \(400 characters\)$"
    ):
        load_host_config(path)
    path.write_text('[controller]\nkind = "' + "x" * 5000 + '"\n')
    with pytest.raises(ConfigError) as err:
        load_host_config(path)
    assert len(str(err.value)) < 200


@pytest.mark.parametrize("line", [b"$\rGPHDT,,T*1B\r\n", b"$GPHDT,\t,T*1B\r\n", b"$GPHDT,\x7f,T*1B\r\n"])
def test_a_control_character_inside_a_sentence_is_garbage(line):
    # fuzz_inputs nmea seed 1 input 176969: $<CR>GPHDT,,T*1B was accepted: pynmeagps strips CR next
    # to the '$' before it checks, so the checksum did not cover every byte
    assert not fuzz.nmea_checksum_ok(line.rstrip(b"\r\n"))
    g = GnssInput()
    g.feed(line, 0.0)
    assert g.rejected == {"garbage": 1} and not g.sentences and not g.unusable
    g.feed(b"$GPHDT,,T*1B\r\n", 0.0)
    assert g.sentences == {"HDT": 1}


def test_a_log_time_beyond_2_to_the_63_reads_as_seconds(tmp_path):
    # fuzz_inputs mcap seed 1 input 187816: a message's log time of 2^63 or more (u64 in MCAP) made
    # Session.columns raise OverflowError (Python int too large to convert to C long)
    path = tmp_path / "s.mcap"
    with SessionLog(path, compression="none") as log:
        log.write("/control/command", 2**64 - 1, {"v": 0.5})
        log.write("/control/command", 1_000_000_000, {"v": 0.25})
    c = read_session(path).columns("/control/command", ["v"])
    assert c["t"].tolist() == pytest.approx([1.8446744073709552e10, 1.0]) and c["v"].tolist() == [0.5, 0.25]
