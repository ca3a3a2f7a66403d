"""The emulated slcan adapter answers python-can's commands and carries frames; garbage is counted."""

from hypothesis import given
from hypothesis import strategies as st

from protocols.link.slcan_device import SlcanDevice, SlcanIdentity

# what python-can's slcanBus(bitrate=500000) writes when it opens the adapter
PYTHON_CAN_OPEN = b"C\rS6\r\rO\rO\r"


def test_python_can_open_sequence_opens_the_bus():
    dev = SlcanDevice()
    frames, reply = dev.feed(PYTHON_CAN_OPEN)
    assert frames == [] and reply == b"\r" * 5
    assert dev.is_open and dev.bitrate == 500_000 and not dev.rejected


def test_frames_in_both_directions():
    dev = SlcanDevice()
    dev.feed(b"O\r")
    frames, reply = dev.feed(b"t12331122AB\rt7FF0\r")
    assert frames == [(0x123, bytes([0x11, 0x22, 0xAB])), (0x7FF, b"")]
    assert reply == b"z\rz\r"
    assert dev.format_frame(0x10, bytes([1, 2])) == b"t01020102\r"
    dev.feed(b"Z1\r")
    assert dev.format_frame(0x10, b"", t=61.5) == b"t0100%04X\r" % 1500


def test_identity_queries():
    dev = SlcanDevice(SlcanIdentity(hardware_version=10, software_version=13, serial_number="AB12"))
    _, reply = dev.feed(b"V\rN\rF\r")
    assert reply == b"V1013\rNAB12\rF00\r"


def test_refusals_are_counted_by_reason():
    dev = SlcanDevice()
    _, reply = dev.feed(b"t1231AA\r")  # bus not open yet
    assert reply == b"\a" and dev.rejected["slcan_closed"] == 1
    dev.feed(b"O\r")
    _, reply = dev.feed(b"S4\r")  # bit rate only while closed
    assert reply == b"\a" and dev.rejected["slcan_state"] == 1
    frames, _ = dev.feed(b"T0000012320102\rr1230\rt12\rt1232AA\rQ\rd1231AA\r" + b"x" * 100 + b"\r")
    assert frames == []
    assert dict(dev.rejected) == {
        "slcan_closed": 1,
        "slcan_state": 1,
        "extended_id": 1,
        "remote_frame": 1,
        "slcan_syntax": 3,
        "fd_frame": 1,
        "slcan_overlong": 1,
    }


@given(st.binary(max_size=300), st.binary(max_size=8), st.integers(0, 0x7FF))
def test_garbage_never_raises_and_a_frame_after_cr_gets_through(garbage, data, can_id):
    dev = SlcanDevice()
    dev.feed(b"O\r")
    dev.feed(garbage)
    dev.feed(b"\r")  # the CR ends whatever partial command the garbage left
    if not dev.is_open or dev.listen_only:  # garbage may have held valid C or L commands
        dev.feed(b"C\rO\r")  # as the host does when it reopens the adapter
    line = b"t%03X%d%s\r" % (can_id, len(data), data.hex().encode())
    frames, _ = dev.feed(line)
    assert frames[-1:] == [(can_id, data)]
