"""Port strings parse in one place, into the right interface, with one-line errors."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocols.errors import PortStringError
from protocols.link import LinkConfig, parse_port
from protocols.link.can_link import bus_kwargs


@pytest.mark.parametrize(
    "port, interface, target",
    [
        ("/dev/ttyUSB0", "serial", "/dev/ttyUSB0"),
        ("/dev/pts/5", "serial", "/dev/pts/5"),
        ("COM3", "serial", "COM3"),
        ("spy:///dev/ttyUSB0", "serial", "spy:///dev/ttyUSB0"),
        ("loop://", "serial", "loop://"),
        ("socket://127.0.0.1:7000", "serial", "socket://127.0.0.1:7000"),
        ("socketcan:can0", "socketcan", "can0"),
        ("virtual:bus0", "virtual", "bus0"),
        ("slcan:/dev/ttyACM0", "slcan", "/dev/ttyACM0"),
    ],
)
def test_parses_interface_and_target(port, interface, target):
    spec = parse_port(port)
    assert (spec.interface, spec.target) == (interface, target)
    assert spec.is_can == (interface != "serial")


def test_slcan_baud_and_socketcand_address():
    assert parse_port("slcan:/dev/ttyACM0@115200").tty_baudrate == 115200
    spec = parse_port("socketcand:127.0.0.1:29536/can0")
    assert (spec.host, spec.tcp_port, spec.target) == ("127.0.0.1", 29536, "can0")
    v6 = parse_port("socketcand:[::1]:29536/vcan1")
    assert (v6.host, v6.tcp_port, v6.target) == ("::1", 29536, "vcan1")


@pytest.mark.parametrize(
    "port, words",
    [
        ("", "empty"),
        ("bogus:thing", "unknown interface 'bogus'"),
        ("slcan:", "needs a device"),
        ("slcan:/dev/ttyACM0@fast", "baud rate"),
        ("socketcand:localhost/can0", "HOST:PORT/CHANNEL"),
        ("socketcand:127.0.0.1:99999/can0", "TCP port"),
        ("socketcan:can 0", "not a valid socketcan channel"),
    ],
)
def test_bad_port_strings_give_one_line(port, words):
    with pytest.raises(PortStringError) as info:
        parse_port(port)
    assert words in str(info.value)
    assert "\n" not in str(info.value)


@given(st.text(max_size=40))
def test_any_string_parses_or_raises_port_string_error(text):
    try:
        spec = parse_port(text)
    except PortStringError:
        return
    assert parse_port(str(spec)) == spec  # the canonical form parses back to the same spec


def test_bus_arguments_per_interface():
    config = LinkConfig(can_bitrate=250_000, slcan_settle=0.0)
    assert bus_kwargs(parse_port("socketcan:can0"), config, 115200) == {
        "interface": "socketcan",
        "channel": "can0",
    }
    slcan = bus_kwargs(parse_port("slcan:/dev/ttyACM0@921600"), config, 115200)
    assert (slcan["channel"], slcan["tty_baudrate"], slcan["bitrate"], slcan["sleep_after_open"]) == (
        "/dev/ttyACM0",
        921600,
        250_000,
        0.0,
    )
    assert bus_kwargs(parse_port("slcan:/dev/ttyACM0"), config, 115200)["tty_baudrate"] == 115200
    cand = bus_kwargs(parse_port("socketcand:127.0.0.1:29536/can0"), config, 115200)
    assert (cand["host"], cand["port"], cand["channel"]) == ("127.0.0.1", 29536, "can0")
