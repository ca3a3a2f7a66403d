"""The one root error of ``orchard_hil``: everything a user can cause or fix.

The CLI prints ``error: <message>`` on one line and exits with code 2 for these; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations

from protocols.configfile import ConfigError
from protocols.errors import ProtocolError


class OrchardHilError(Exception):
    """Root of user-facing errors in the host: a bad option, a bad file, a refused peer.

    Examples: a trajectory file with a malformed row, a log file that is not MCAP, a chassis whose
    protocol fingerprint differs from the host's.
    """


#: Errors the CLI reports as one line (exit code 2) instead of a traceback.
USER_ERRORS = (OrchardHilError, ConfigError, ProtocolError)
