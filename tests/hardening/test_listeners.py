"""Everything that listens on a network socket binds 127.0.0.1 unless the user asks otherwise: the
live viewer (foxglove-sdk WebSocket server), the socketcand server of ``protocols.link``, and the
emulator's ``--link socketcand``. The bound address is read back from the kernel (/proc/net/tcp and
tcp6, the listening sockets of this network namespace), not from the objects' own attributes.

The emulator's ``--link socketcand`` listener is checked where a host drives through it
(tests/emulator/test_emulator_process.py::test_host_drives_over_can_through_python_can[socketcand]):
one emulator start for both."""

from __future__ import annotations

import importlib.util
import socket
import subprocess
import sys

import pytest
from procs import listening_addresses  # tests/e2e/procs.py (pytest's pythonpath)

from protocols.link import serve_socketcand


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
