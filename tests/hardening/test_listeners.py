"""Everything that listens on a network socket binds 127.0.0.1 unless the user asks otherwise: the
live viewer (foxglove-sdk WebSocket server), the socketcand server of ``protocols.link``, and the
emulator's ``--link socketcand``. The bound address is read back from the kernel (/proc/net/tcp and
tcp6, the listening sockets of this network namespace), not from the objects' own attributes."""

from __future__ import annotations

import importlib.util
import socket
import subprocess
import sys
from pathlib import Path

import procs  # tests/e2e/procs.py (pytest's pythonpath)
import pytest

from protocols.link import serve_socketcand

LISTEN = "0A"  # TCP state of a listening socket in /proc/net/tcp


def _ipv4(hex_addr: str) -> str:
    return socket.inet_ntop(socket.AF_INET, bytes.fromhex(hex_addr)[::-1])


def _ipv6(hex_addr: str) -> str:
    raw = bytes.fromhex(hex_addr)
    return socket.inet_ntop(socket.AF_INET6, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))


def listening_addresses(port: int) -> set[str]:
    """The local addresses of every listening TCP socket on ``port`` (IPv4 and IPv6)."""
    found = set()
    for name, parse in (("tcp", _ipv4), ("tcp6", _ipv6)):
        path = Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            addr, hex_port = fields[1].split(":")
            if fields[3] == LISTEN and int(hex_port, 16) == port:
                found.add(parse(addr))
    return found


def test_the_helper_sees_a_wildcard_listener():
    """The check can fail: a socket bound to every address shows as 0.0.0.0."""
    with socket.create_server(("0.0.0.0", 0)) as s:
        assert listening_addresses(s.getsockname()[1]) == {"0.0.0.0"}


def test_socketcand_server_binds_loopback_by_default():
    server = serve_socketcand()
    try:
        assert listening_addresses(server.tcp_port) == {"127.0.0.1"}
        assert server.port_string.startswith("socketcand:127.0.0.1:")
    finally:
        server.close()


def test_emulator_socketcand_binds_loopback(tmp_path):
    scenario = tmp_path / "plain.toml"
    scenario.write_text("[emulator]\n")
    with procs.emulator(tmp_path, scenario, "--duration", "30", link="socketcand") as (_, ports):
        port_string = ports["chassis can"]  # socketcand:HOST:PORT/can0
        host, port = port_string.split(":")[1], int(port_string.split(":")[2].split("/")[0])
        assert host == "127.0.0.1"
        assert listening_addresses(port) == {"127.0.0.1"}


@pytest.mark.skipif(
    importlib.util.find_spec("foxglove") is None, reason="foxglove-sdk (the 'live' extra) is not installed"
)
def test_live_viewer_binds_loopback_by_default(tmp_path):
    from orchard_hil.log import SessionLog
    from orchard_hil.run.live import LiveTee

    log = SessionLog(tmp_path / "live.mcap", metadata={})
    live = LiveTee(log, port=0)
    try:
        assert listening_addresses(live.port) == {"127.0.0.1"}
    finally:
        live.close_server()
        log.close()


def test_run_command_live_host_defaults_to_loopback():
    from orchard_hil.cli.run import run

    option = next(p for p in run.params if p.name == "live_host")
    assert option.default == "127.0.0.1"


def test_emulator_offers_no_way_to_bind_elsewhere():
    """The emulator's socketcand server has no host option: it is always loopback."""
    result = subprocess.run(
        [sys.executable, "-m", "emulator", "--help"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0 and "--host" not in result.stdout and "127.0.0.1" in result.stdout
