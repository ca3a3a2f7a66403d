"""orchard-hil: host-side deployment CLI and hardware-in-the-loop bridge for orchard robots."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("orchard-hil")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
