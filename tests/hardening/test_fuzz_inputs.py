"""Property tests of the host's input parsers, a small in-suite version of python3 -m fuzz.

Hypothesis drives the standalone fuzzer's mutators and oracles (``Target.generate`` / ``check``) by
seed, and builds inputs of its own that shrink well: NMEA sentences from field values, TOML values,
waypoint rows, byte patches of a real session log. The property everywhere: an input decodes, or is
rejected with the package's one-line error (ConfigError, an OrchardHilError), or is counted and
dropped; nothing else escapes, and what decodes passes the oracle.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import tomllib
from pathlib import Path
from typing import Literal, cast

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fuzz
import fuzz.trajectory
from emulator.config import EmulatorConfig
from orchard_hil.config import HostConfig, host_config_from_dict
from orchard_hil.errors import USER_ERRORS
from orchard_hil.estimation import GnssInput
from protocols.configfile import ConfigError, from_dict, load_toml

SEEDS = st.integers(0, 2**32 - 1)
FEW = settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow])
needs_logs = pytest.mark.skipif(
    not fuzz.NMEA_DIR.is_dir(), reason=f"real NMEA logs not found at {fuzz.NMEA_DIR}"
)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def nmea_target(workdir):
    return fuzz.NmeaTarget(workdir)


@pytest.fixture(scope="module")
def config_target(workdir):
    return fuzz.ConfigTarget(workdir)


@pytest.fixture(scope="module")
def trajectory_target(workdir):
    return fuzz.TrajectoryTarget(workdir)


@pytest.fixture(scope="module")
def mcap_target(workdir):
    return fuzz.McapTarget(workdir)


def _passes(target, data: bytes) -> dict:
    stats, seconds = target.check(data)  # raises fuzz.Violation, or the parser's own escaped error
    assert seconds >= 0.0
    return stats


# ---- NMEA ------------------------------------------------------------------------------------------


@needs_logs
@FEW
@given(SEEDS)
def test_mutated_real_receiver_logs_are_decoded_or_counted(nmea_target, seed):
    stats = _passes(nmea_target, nmea_target.generate(np.random.default_rng(seed)))
    assert stats["accepted_wrong_crc"] == 0


FIELD = st.one_of(
    st.sampled_from([b.decode("latin-1") for b in fuzz.NMEA_VALUES]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.text(st.characters(min_codepoint=32, max_codepoint=126, blacklist_characters="*$\r\n"), max_size=12),
)
SENTENCE = st.tuples(
    st.sampled_from(["GPGGA", "GNGGA", "GPGST", "GNRMC", "GPHDT", "GPGSV", "PUBX", "GP9"]),
    st.lists(FIELD, max_size=16),
    st.booleans(),
)


def _sentence(kind: str, fields: list[str], right_checksum: bool) -> bytes:
    body = ",".join([kind, *fields]).encode("latin-1")
    line = fuzz.with_checksum(body)
    return (line if right_checksum else line[:-2] + (b"00" if line[-2:] != b"00" else b"01")) + b"\r\n"


@needs_logs
@FEW
@given(st.lists(SENTENCE, min_size=1, max_size=8))
def test_sentences_of_any_field_values_never_break_the_input_or_the_estimator(nmea_target, sentences):
    data = b"".join(_sentence(*s) for s in sentences)
    stats = _passes(nmea_target, data)
    assert stats["accepted"] <= sum(1 for s in sentences if s[2])  # a wrong checksum is never accepted


@settings(max_examples=150)
@given(st.binary(max_size=600), st.lists(st.integers(1, 64), min_size=1, max_size=20))
def test_any_bytes_in_any_chunks_are_counted_never_raised(data, sizes):
    g = GnssInput()
    off, k = 0, 0
    while off < len(data):
        for obs in g.feed(data[off : off + sizes[k % len(sizes)]], 0.0):
            fuzz.check_observation(obs)
        off, k = off + sizes[k % len(sizes)], k + 1
    assert set(g.ignored) <= fuzz.KNOWN_SENTENCES
    assert g.bytes_in == len(data)


@functools.cache
def _real_log_whole() -> tuple[bytes, list[str]]:
    """20 kB of a real receiver's log and what one feed of it yields (the same for every example)."""
    data = (fuzz.NMEA_DIR / "ublox-zed-f9p-nmea.log").read_bytes()[:20_000]
    return data, [repr(fuzz.drop_t(o)) for o in GnssInput().feed(data, 0.0)]


@needs_logs
@settings(max_examples=25)
@given(st.lists(st.integers(1, 300), min_size=1, max_size=30))
def test_how_a_real_log_is_split_does_not_change_what_it_yields(sizes):
    data, whole = _real_log_whole()
    g, off, k, split = GnssInput(), 0, 0, []
    while off < len(data):
        split += [repr(fuzz.drop_t(o)) for o in g.feed(data[off : off + sizes[k % len(sizes)]], 0.0)]
        off, k = off + sizes[k % len(sizes)], k + 1
    assert split == whole and whole


def test_the_nmea_oracle_tells_a_wrong_checksum():
    good = fuzz.with_checksum(b"GPHDT,90.0,T")
    assert fuzz.nmea_checksum_ok(good) and fuzz.nmea_checksum_ok(b"garbage" + good)
    assert not fuzz.nmea_checksum_ok(good[:-1] + b"0" if good[-1:] != b"0" else good[:-1] + b"1")
    assert not fuzz.nmea_checksum_ok(good + b"*00") and not fuzz.nmea_checksum_ok(good[:-1])


# ---- config ------------------------------------------------------------------------------------------


@FEW
@given(SEEDS)
def test_mutated_shipped_configs_load_typed_or_fail_with_one_line(config_target, seed):
    _passes(config_target, config_target.generate(np.random.default_rng(seed)))


TOML_VALUE = st.recursive(
    st.one_of(
        st.booleans(),
        st.integers(-(2**70), 2**70),
        st.floats(),
        st.text(max_size=8),
        st.sampled_from(["tvitsm", "improved_dprl", "waypoints", "config", "GN", "2025-06-01T08:00:00"]),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)


@FEW
@given(st.data())
def test_any_toml_value_at_any_key_of_a_real_scenario(config_target, data):
    tables = config_target.tables[data.draw(st.integers(0, len(config_target.tables) - 1))]
    doc = json.loads(json.dumps(tables))
    paths = fuzz.key_paths(doc)
    *parents, leaf = data.draw(st.sampled_from(paths))
    node = doc
    for p in parents:
        node = node[p]
    node[leaf] = data.draw(TOML_VALUE)
    _passes(config_target, fuzz.toml_document(doc).encode())


@settings(max_examples=150)
@given(st.text(max_size=200))
def test_any_text_is_toml_or_a_config_error(workdir, text):
    path = workdir / "any.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        assert isinstance(load_toml(path), dict)
    except ConfigError as err:
        assert "\n" not in str(err)  # one line


@FEW
@given(
    st.dictionaries(
        st.sampled_from(
            [
                "controller",
                "trajectory",
                "estimator",
                "link",
                "gnss",
                "loop",
                "supervisor",
                "limits",
                "log",
                "check",
                "emulator",
                "x",
            ]
        ),
        st.dictionaries(st.text(max_size=12), TOML_VALUE | st.none(), max_size=4),
        max_size=4,
    )
)
def test_from_dict_on_json_like_tables_is_typed_or_a_config_error(data):
    # a config also arrives as JSON (the one a session log recorded), where null exists
    try:
        host = host_config_from_dict(data)
    except USER_ERRORS:
        host = None
    assert host is None or fuzz.typed(host, HostConfig)
    try:
        emulator = from_dict(EmulatorConfig, data.get("emulator", {}), "emulator")
    except ConfigError:
        emulator = None
    assert emulator is None or fuzz.typed(emulator, EmulatorConfig)


def test_the_type_oracle_tells_a_bool_from_an_int():
    assert fuzz.typed(EmulatorConfig(), EmulatorConfig)
    assert not fuzz.typed(
        dataclasses.replace(EmulatorConfig().gnss, fix_quality=cast(Literal[1], True)),
        type(EmulatorConfig().gnss),
    )
    assert not fuzz.typed(
        dataclasses.replace(EmulatorConfig().chassis, track_width=1), type(EmulatorConfig().chassis)
    )


# ---- trajectory ----------------------------------------------------------------------------------------


@FEW
@given(SEEDS)
def test_mutated_waypoint_files_give_finite_trajectories_or_one_line(trajectory_target, seed):
    _passes(trajectory_target, trajectory_target.generate(np.random.default_rng(seed)))


CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**9), 10**9).map(str),
    st.text(max_size=6),
    st.sampled_from(["", " 1 ", "1e308", '"2"', "nan"]),
)


@FEW
@given(
    st.sampled_from(["x,y", "lat,lon", "lat,lon,alt", "y,x,z", "LAT, LON"]),
    st.lists(st.lists(CELL, min_size=1, max_size=4), max_size=8),
    st.floats(1e-3, 1e3),
    st.floats(1e-3, 1e3),
    st.sampled_from([0.0, 0.5, 10.0]),
)
def test_waypoint_rows_of_any_cells(trajectory_target, header, rows, speed, corner_radius, acceleration):
    params = {"speed": speed, "corner_radius": corner_radius, "acceleration": acceleration, "datum": None}
    body = "\n".join([header] + [",".join(r) for r in rows]) + "\n"
    data = b"# params " + json.dumps(params).encode() + b"\n" + body.encode("utf-8", "surrogatepass")
    _passes(trajectory_target, data)


def test_the_trajectory_oracle_accepts_a_real_file(trajectory_target):
    data = b'# params {"speed": 0.5}\n' + (fuzz.REPO / "configs" / "orchard_rows.csv").read_bytes()
    assert _passes(trajectory_target, data) == {"accepted": 1}


# ---- MCAP session logs ---------------------------------------------------------------------------------


@FEW
@given(SEEDS)
def test_mutated_session_logs_read_or_fail_with_one_line(mcap_target, seed):
    _passes(mcap_target, mcap_target.generate(np.random.default_rng(seed)))


@FEW
@given(st.data())
def test_bytes_patched_anywhere_in_a_real_session_log(mcap_target, data):
    log, regions = mcap_target.seeds[data.draw(st.integers(0, len(mcap_target.seeds) - 1))]
    b = bytearray(log)
    for _ in range(data.draw(st.integers(1, 3))):
        at = data.draw(st.integers(0, len(b) - 1))
        patch = data.draw(st.binary(min_size=1, max_size=9))
        b[at : at + len(patch)] = patch
    if data.draw(st.booleans()):  # no CRC: the patch reaches the record parser
        for kind, off, _length in regions:
            if kind == "crc":
                b[off : off + 4] = bytes(4)
    stats = _passes(mcap_target, bytes(b))
    assert stats["accepted"] + stats["rejected"] == 1


def test_a_file_that_is_not_mcap_is_rejected_and_a_real_one_reads(mcap_target):
    assert _passes(mcap_target, b"not an mcap file") == {"rejected": 1}
    stats = _passes(mcap_target, mcap_target.seeds[0][0])
    assert stats["accepted"] == 1 and stats["messages"] == 72 and stats["bad_chunks"] == 0


def test_toml_written_by_the_fuzzer_reads_back():
    doc = {"a": 1, "t": {"x": [1.5, math.inf], "s": 'q"', "d": {"k": True}}}
    back = tomllib.loads(fuzz.toml_document(doc))
    assert (
        back["a"] == 1
        and back["t"]["s"] == 'q"'
        and back["t"]["d"] == {"k": True}
        and back["t"]["x"][1] == math.inf
    )


# ---- the runner's own failure path ---------------------------------------------------------------------


def test_a_failing_decoder_is_counted_and_its_input_written(tmp_path, monkeypatch):
    from protocols.framing import FrameDecoder

    real_feed = FrameDecoder.feed

    def broken(self, chunk):
        if len(chunk) % 7 == 3:
            raise ZeroDivisionError("planted")
        return real_feed(self, chunk)

    monkeypatch.setattr(FrameDecoder, "feed", broken)
    r = fuzz.run_protocol("serial", 400, 5, tmp_path)
    assert r.uncaught > 0 and r.failures
    for name in r.failures:
        data = Path(name).read_bytes()
        assert (
            len(data) % 7 == 3 and "ZeroDivisionError: planted" in Path(name).with_suffix(".txt").read_text()
        )


def test_a_failing_parser_is_shrunk_and_replayable(tmp_path, monkeypatch):
    target = fuzz.TrajectoryTarget(tmp_path)
    real = fuzz.trajectory.from_waypoint_file

    def broken(path, *args):
        if b"lat" in Path(path).read_bytes():
            raise KeyError("planted")
        return real(path, *args)

    monkeypatch.setattr(fuzz.trajectory, "from_waypoint_file", broken)
    r = fuzz.run_target(target, fuzz.ORDER.index("trajectory"), 60, 3, tmp_path / "out", progress=False)
    assert r.uncaught > 0 and len(r.failures) == 1  # one signature, written once
    written = sorted((tmp_path / "out").glob("trajectory-seed3-input*.csv"))
    assert len(written) == 1
    small = written[0].read_bytes()
    assert b"lat" in small.split(b"\n", 1)[1] and len(small.split(b"\n", 1)[1]) <= 8  # shrunk to about "lat"


def test_a_run_split_by_start_tries_the_inputs_of_the_whole_run(tmp_path, monkeypatch):
    target = fuzz.TrajectoryTarget(tmp_path)
    seen: list[bytes] = []
    real_check = target.check

    def recording(data: bytes):
        seen.append(data)
        return real_check(data)

    monkeypatch.setattr(target, "check", recording)
    index = fuzz.ORDER.index("trajectory")
    whole = fuzz.run_target(target, index, 12, 7, tmp_path / "out", progress=False)
    whole_inputs, seen[:] = list(seen), []
    first = fuzz.run_target(target, index, 5, 7, tmp_path / "out", progress=False)
    second = fuzz.run_target(target, index, 7, 7, tmp_path / "out", progress=False, start=5)
    assert seen == whole_inputs and len(set(seen)) > 1
    assert (first.inputs, second.inputs) == (5, 7)
    assert first.accepted + second.accepted == whole.accepted
