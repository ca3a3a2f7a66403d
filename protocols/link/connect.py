"""``open_link``: one port string in, one :class:`~protocols.link.base.Link` out.

In the style of pyserial's ``serial_for_url`` and python-can's interface registry: the port string
is parsed once (:func:`protocols.link.ports.parse_port`), and the backend module for its
interface is imported only when used, so a robot without python-can's optional parts is unaffected.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

from protocols.link.base import Clock, Link, Tap
from protocols.link.config import LinkConfig
from protocols.link.ports import PortSpec, parse_port


def _open_serial(spec: PortSpec, config: LinkConfig, tap: Tap | None, clock: Clock) -> Link:
    from protocols.link.stream_link import FramedLink
    from protocols.link.streams import SerialStream

    stream = SerialStream(
        spec.target,
        baudrate=config.baudrate,
        exclusive=config.exclusive,
        read_timeout=config.read_timeout,
        write_timeout=config.write_timeout,
    )
    return FramedLink(spec.target, stream, config, tap, clock)


def _open_can(spec: PortSpec, config: LinkConfig, tap: Tap | None, clock: Clock) -> Link:
    from protocols.link.can_link import CanLink  # python-can is imported only for a CAN port

    return CanLink(spec, config, baudrate=config.baudrate, tap=tap, clock=clock)


#: interface name -> opener (the registry; CAN interfaces share python-can's backend)
BACKENDS: dict[str, Callable[[PortSpec, LinkConfig, Tap | None, Clock], Link]] = {
    "serial": _open_serial,
    "socketcan": _open_can,
    "slcan": _open_can,
    "socketcand": _open_can,
    "virtual": _open_can,
}


def open_link(
    port: str | None = None,
    *,
    baudrate: int | None = None,
    exclusive: bool | None = None,
    tap: Tap | None = None,
    config: LinkConfig | None = None,
    clock: Clock = time.monotonic,
) -> Link:
    """Open a link from a port string (see ``protocols.link.ports`` for the grammar).

    Arguments given explicitly override the same fields of ``config`` (the ``[link]`` table).
    ``tap(direction, t, raw)`` sees every chunk read and frame written. Raises LinkError with a
    one-line reason: unknown interface, missing port, permission denied, port busy.
    """
    config = config or LinkConfig()
    overrides: dict[str, Any] = {
        k: v for k, v in (("port", port), ("baudrate", baudrate), ("exclusive", exclusive)) if v is not None
    }
    config = dataclasses.replace(config, **overrides)
    spec = parse_port(config.port)
    return BACKENDS[spec.interface](spec, config, tap, clock)
