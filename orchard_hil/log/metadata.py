"""The metadata records every session log starts with: what produced it and with which settings.

Records (MCAP metadata, string -> string):

``session``   command line, product version, start time (UTC, given by the caller);
``config``    the full resolved config as JSON (``resolved``), so a replay can re-run with it;
``versions``  Python and the versions of the packages the result depends on;
``protocol``  the wire protocol's major/minor version and DBC fingerprint.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from orchard_hil import __version__

#: distributions whose versions are recorded in every session
PACKAGES = (
    "orchard-hil",
    "numpy",
    "scipy",
    "filterpy",
    "mcap",
    "pyserial",
    "python-can",
    "cantools",
    "pynmeagps",
    "pymap3d",
    "orjson",
    "zstandard",
)


def package_versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """Installed versions of ``packages`` (``"absent"`` for one that is not installed), and Python's."""
    out = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "absent"
    return out


def protocol_record(major: int, minor: int, fingerprint: int) -> dict[str, str]:
    """The ``protocol`` record: version and the DBC fingerprint as 8 hex digits."""
    return {"major": str(major), "minor": str(minor), "fingerprint": f"0x{fingerprint & 0xFFFFFFFF:08x}"}


def this_protocol() -> dict[str, str]:
    """The ``protocol`` record of this build (``protocols.codec``), or ``unavailable`` without it."""
    try:
        from protocols import codec
    except ImportError as err:
        return {"unavailable": f"protocols.codec: {err}"}
    return protocol_record(codec.PROTOCOL_MAJOR, codec.PROTOCOL_MINOR, codec.FINGERPRINT)


def session_metadata(
    config: Mapping[str, Any],
    *,
    command: str = "",
    started_utc: str = "",
    protocol: Mapping[str, str] | None = None,
    extra: Mapping[str, Mapping[str, str]] | None = None,
) -> dict[str, dict[str, str]]:
    """The metadata records for :class:`orchard_hil.log.SessionLog` (see the module docstring).

    ``config`` is the resolved config as plain values (``protocols.configfile.to_dict``);
    ``protocol`` defaults to :func:`this_protocol`.
    """
    records: dict[str, dict[str, str]] = {
        "session": {"product": f"orchard-hil {__version__}", "command": command, "started_utc": started_utc},
        "config": {"resolved": json.dumps(config, sort_keys=True, default=str)},
        "versions": package_versions(),
        "protocol": dict(protocol) if protocol is not None else this_protocol(),
    }
    for name, record in (extra or {}).items():
        records[name] = {str(k): str(v) for k, v in record.items()}
    return records


def resolved_config(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, Any] | None:
    """The resolved config recorded by :func:`session_metadata`, or None if the log has none."""
    text = metadata.get("config", {}).get("resolved")
    if text is None:
        return None
    try:
        value = json.loads(text)
    except (ValueError, RecursionError):  # RecursionError: JSON nested too deep to be a config
        return None
    return value if isinstance(value, dict) else None
