"""The link layer: send and receive decoded protocol messages over a serial port or a CAN bus.

``open_link("/dev/ttyUSB0")``, ``open_link("socketcan:can0")``, ``open_link("slcan:/dev/ttyACM0@115200")``
on the host; ``serve_pty("serial" | "slcan")``, ``serve_pty_bytes()`` and ``serve_socketcand()`` on
the chassis side (the emulator). See ``ports`` for the port-string grammar and ``base`` for the Link contract.
"""

from protocols.link.base import Link, LinkCounters, Received, Tap
from protocols.link.config import LinkConfig
from protocols.link.connect import open_link
from protocols.link.ports import PortSpec, parse_port
from protocols.link.pty_server import BytePty, PtyServer, serve_pty, serve_pty_bytes
from protocols.link.socketcand_server import SocketcandServer, serve_socketcand

__all__ = [
    "BytePty",
    "Link",
    "LinkConfig",
    "LinkCounters",
    "PortSpec",
    "PtyServer",
    "Received",
    "SocketcandServer",
    "Tap",
    "open_link",
    "parse_port",
    "serve_pty",
    "serve_pty_bytes",
    "serve_socketcand",
]
