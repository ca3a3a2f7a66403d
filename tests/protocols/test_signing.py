"""Frame signing, the pure part (protocols/signing.py): HMAC against RFC 4231, key files and their
permissions, signature blocks against the committed vectors, and the replay window's properties."""

from __future__ import annotations

import hashlib
import hmac
import json
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import signing, signing_vectors
from protocols.errors import LinkError, ProtocolError
from protocols.signing import AuthVerdict, Signature, Signer, SigningKey, Verifier

VECTORS = json.loads(signing_vectors.PATH.read_text())
KEY = signing_vectors.TEST_KEY
OTHER = signing_vectors.OTHER_KEY
DRIVE = signing_vectors.DRIVE


# -- HMAC-SHA256 and the signature block ---------------------------------------------------------


@pytest.mark.parametrize("case", signing_vectors.RFC4231, ids=lambda c: f"rfc4231-{c[0]}")
def test_hmac_sha256_rfc4231(case):
    _, key, data, digest = case  # the digests are copied from RFC 4231 section 4
    assert hmac.digest(key, data, hashlib.sha256).hex()[: len(digest)] == digest


def test_committed_vectors_are_current():
    assert signing_vectors.PATH.read_text() == signing_vectors.text(), (
        "run python3 -m protocols.signing_vectors"
    )


def test_test_key_is_sha256_of_the_published_passphrase():
    assert KEY.secret == hashlib.sha256(b"orchard test key, never on a robot").digest()
    assert VECTORS["test_key"]["key"] == KEY.secret.hex()


@pytest.mark.parametrize("case", VECTORS["blocks"], ids=lambda c: c["note"])
def test_block_layout(case):
    key = SigningKey(bytes.fromhex(case["key"]))
    data = bytes.fromhex(case["data"])
    block = signing.sign(key, case["key_id"], case["timestamp"], case["can_id"], data)
    assert block.hex() == case["block"]
    # the layout, byte by byte (SPEC.md 4.3): key_id, timestamp u48 LE, 8 bytes of the HMAC of the MAC input
    head = (
        bytes([0x01])
        + case["can_id"].to_bytes(2, "little")
        + data
        + bytes([case["key_id"]])
        + case["timestamp"].to_bytes(6, "little")
    )
    assert block == head[-7:] + hmac.digest(key.secret, head, hashlib.sha256)[:8]
    assert signing.parse_block(block) == Signature(case["key_id"], case["timestamp"], block[7:])


def test_spec_example_block():
    block = signing.sign(KEY, 1, 123456789, *DRIVE)
    assert block[:7].hex(" ") == "01 15 cd 5b 07 00 00"  # key id 1; 123456789 = 0x075BCD15 little-endian


@pytest.mark.parametrize(
    "bad",
    [
        dict(key_id=256),
        dict(key_id=-1),
        dict(timestamp=1 << 48),
        dict(timestamp=-1),
        dict(can_id=0x800),
        dict(data=bytes(9)),
    ],
)
def test_sign_refuses_fields_out_of_range(bad):
    args = dict(key_id=1, timestamp=1, can_id=0x20, data=b"") | bad
    with pytest.raises(ValueError):
        signing.sign(KEY, args["key_id"], args["timestamp"], args["can_id"], args["data"])


def test_parse_block_refuses_wrong_length():
    with pytest.raises(ValueError):
        signing.parse_block(bytes(14))


# -- key files ------------------------------------------------------------------------------------


def _key_file(tmp_path, text: str, mode: int = 0o600):
    path = tmp_path / "chassis.key"
    path.write_text(text)
    path.chmod(mode)
    return path


def test_key_file_read(tmp_path):
    path = _key_file(tmp_path, KEY.secret.hex() + "\n")
    key = SigningKey.from_file(path)
    assert key.secret == KEY.secret and key.source == str(path)
    assert KEY.secret.hex() not in repr(key)  # the secret never shows in logs or tracebacks


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o644, 0o660, 0o606, 0o777, 0o610])
def test_key_file_with_group_or_world_access_is_refused(tmp_path, mode):
    path = _key_file(tmp_path, KEY.secret.hex(), mode)
    with pytest.raises(LinkError) as err:
        SigningKey.from_file(path)
    message = str(err.value)
    assert (
        "\n" not in message and str(path) in message and f"0{mode:03o}" in message and "chmod 600" in message
    )
    assert isinstance(err.value, ProtocolError)


@pytest.mark.parametrize("mode", [0o600, 0o400])
def test_key_file_private_modes_are_accepted(tmp_path, mode):
    assert SigningKey.from_file(_key_file(tmp_path, KEY.secret.hex(), mode)).secret == KEY.secret


@pytest.mark.parametrize(
    "text",
    [
        "",
        "00" * 31,
        "00" * 33,
        "zz" * 32,
        KEY.secret.hex()[:-1] + "g",
        "\xff" * 64,
        KEY.secret.hex() + " " + KEY.secret.hex(),
    ],
)
def test_key_file_bad_contents(tmp_path, text):
    path = _key_file(tmp_path, text)
    with pytest.raises(LinkError, match=r"expected 32 bytes as 64 hex digits") as err:
        SigningKey.from_file(path)
    assert str(path) in str(err.value)


def test_key_file_missing_or_not_a_file(tmp_path):
    with pytest.raises(LinkError, match="No such file"):
        SigningKey.from_file(tmp_path / "absent.key")
    (tmp_path / "dir.key").mkdir(mode=0o700)
    with pytest.raises(LinkError, match="not a regular file"):
        SigningKey.from_file(tmp_path / "dir.key")


def test_key_of_wrong_length_refused():
    with pytest.raises(LinkError, match="32 bytes"):
        SigningKey(bytes(16))


# -- timestamps and the signer -------------------------------------------------------------------


def test_timestamp_from_unix_is_mavlink_time():
    assert signing.timestamp_from_unix(1_420_070_400.0) == 0  # 2015-01-01T00:00:00Z
    assert signing.timestamp_from_unix(1_420_070_401.5) == 150_000  # 10 us units
    assert signing.timestamp_from_unix(0.0) == 0  # a clock before 2015 gives 0, not < 0


@given(st.lists(st.integers(0, 2**40), min_size=1, max_size=50))
def test_signer_timestamps_strictly_increase_whatever_the_clock(clock_values):
    ticks = iter(clock_values)
    signer = Signer(KEY, 1, clock=lambda: next(ticks))
    stamps = [signing.parse_block(signer.sign(*DRIVE)).timestamp for _ in clock_values]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert all(s >= c for s, c in zip(stamps, clock_values))


def test_signer_refuses_to_wrap_the_timestamp():
    signer = Signer(KEY, 1, clock=lambda: 0, last=signing.TIMESTAMP_MAX)
    with pytest.raises(LinkError, match="48 bits"):
        signer.sign(*DRIVE)


def test_signer_frames_verify():
    now = [1000]
    signer = Signer(KEY, 4, clock=lambda: now[0])
    v = Verifier({4: KEY})
    for _ in range(5):
        assert v.verify(*DRIVE, signing.parse_block(signer.sign(*DRIVE))) is AuthVerdict.OK
    assert v.counts == {"ok": 5} and v.rejected == 0


# -- the verifier ----------------------------------------------------------------------------------


@pytest.mark.parametrize("seq", VECTORS["sequences"], ids=lambda s: s["note"])
def test_verifier_sequences(seq):
    keys = {k["key_id"]: SigningKey(bytes.fromhex(k["key"])) for k in seq["keys"]}
    v = Verifier(keys, window=seq["window"], tag_length=seq["tag_length"])
    verdicts = []
    for step in seq["steps"]:
        sig = (
            Signature(step["key_id"], step["timestamp"], bytes.fromhex(step["tag"]))
            if "tag" in step
            else None
        )
        verdicts.append(v.verify(step["can_id"], bytes.fromhex(step["data"]), sig, step.get("now")).value)
    assert verdicts == [s["verdict"] for s in seq["steps"]]
    assert sum(v.counts.values()) == len(verdicts) and v.rejected == sum(x != "ok" for x in verdicts)


def test_verifier_bad_frames_never_raise():
    v = Verifier({1: KEY})
    for can_id, data in [(0x800, b""), (0x20, bytes(9)), (-1, b"")]:
        assert v.verify(can_id, data, Signature(1, 5, bytes(8))) is AuthVerdict.BAD_SIGNATURE
    assert v.verify(0x20, b"", Signature(1, 1 << 48, bytes(8))) is AuthVerdict.BAD_SIGNATURE


def test_verifier_restores_persisted_state():
    v = Verifier({1: KEY}, last={1: 5000})
    assert v.verify(*DRIVE, signing.parse_block(signing.sign(KEY, 1, 5000, *DRIVE))) is AuthVerdict.REPLAYED
    assert v.verify(*DRIVE, signing.parse_block(signing.sign(KEY, 1, 5001, *DRIVE))) is AuthVerdict.OK
    assert v.last == {1: 5001}


def test_verifier_config_errors():
    with pytest.raises(LinkError):
        Verifier({})
    with pytest.raises(LinkError):
        Verifier({256: KEY})
    with pytest.raises(ValueError):
        Verifier({1: KEY}, tag_length=0)


#: one frame offered to a verifier: (key id 1 or 2, timestamp, signed by the right key?, now)
frames = st.lists(
    st.tuples(st.sampled_from([1, 2]), st.integers(0, 5000), st.booleans(), st.none() | st.integers(0, 6000)),
    max_size=60,
)


@settings(max_examples=200)
@given(frames, st.integers(0, 3000))
def test_replay_window_properties(offered, window):
    keys = {1: KEY, 2: OTHER}
    v = Verifier(keys, window=window)
    accepted: dict[int, list[int]] = {1: [], 2: []}
    seen_ok: set[tuple[int, int]] = set()
    local = 0
    for key_id, ts, genuine, now in offered:
        key = keys[key_id] if genuine else SigningKey.from_passphrase("attacker")
        sig = signing.parse_block(signing.sign(key, key_id, ts, *DRIVE))
        last_before = v.last.get(key_id)
        local = max(local, now or 0)
        verdict = v.verify(*DRIVE, sig, now)
        if not genuine:
            assert verdict is AuthVerdict.BAD_SIGNATURE  # no forgery passes, whatever the timestamp
        elif (key_id, ts) in seen_ok:
            assert verdict is AuthVerdict.REPLAYED  # an accepted frame never passes twice
        if verdict is AuthVerdict.OK:
            assert last_before is None or ts > last_before  # newer than the last accepted of its key
            assert ts + window >= local  # not older than the window
            accepted[key_id].append(ts)
            seen_ok.add((key_id, ts))
            local = max(local, ts)
        else:
            assert v.last.get(key_id) == last_before  # a rejection changes no state
        if genuine and verdict is AuthVerdict.REPLAYED:
            assert (last_before is not None and ts <= last_before) or ts + window < local
    for stamps in accepted.values():
        assert stamps == sorted(set(stamps))  # strictly increasing per key
    assert sum(v.counts.values()) == len(offered)
    assert v.rejected == len(offered) - v.counts["ok"]


def test_fixed_window_boundary():
    v = Verifier({1: KEY, 2: OTHER}, window=100)
    assert v.verify(*DRIVE, signing.parse_block(signing.sign(KEY, 1, 1000, *DRIVE))) is AuthVerdict.OK
    assert v.verify(*DRIVE, signing.parse_block(signing.sign(OTHER, 2, 899, *DRIVE))) is AuthVerdict.REPLAYED
    assert v.verify(*DRIVE, signing.parse_block(signing.sign(OTHER, 2, 900, *DRIVE))) is AuthVerdict.OK


def test_key_file_mode_check_uses_the_opened_file(tmp_path):
    """A symlink to a private file is judged by the target's mode (what is read), as ssh does."""
    path = _key_file(tmp_path, KEY.secret.hex(), 0o600)
    link = tmp_path / "link.key"
    os.symlink(path, link)
    assert SigningKey.from_file(link).secret == KEY.secret
    path.chmod(0o644)
    with pytest.raises(LinkError, match="too open"):
        SigningKey.from_file(link)
