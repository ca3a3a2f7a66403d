"""The MCAP session log: one self-describing file per session, readable even after a kill -9.

- :class:`SessionLog` writes it (``writer.py``); :func:`read_session` reads it back (``reader.py``).
- :data:`TOPICS` lists every channel with its schema (``topics.py``); Foxglove well-known schemas
  and payload builders are in ``schemas.py``; the metadata records in ``metadata.py``.
"""

from orchard_hil.log.errors import LogError, NotMcap, UnknownTopic
from orchard_hil.log.metadata import session_metadata
from orchard_hil.log.reader import ChannelInfo, LoggedMessage, Session, columns_of, read_session
from orchard_hil.log.schemas import frame_transform, location_fix, pose_in_frame, poses_in_frame
from orchard_hil.log.topics import TOPICS, Topic, payload_problems
from orchard_hil.log.writer import SessionLog

__all__ = [
    "TOPICS",
    "ChannelInfo",
    "LogError",
    "LoggedMessage",
    "NotMcap",
    "Session",
    "SessionLog",
    "Topic",
    "UnknownTopic",
    "columns_of",
    "frame_transform",
    "location_fix",
    "payload_problems",
    "pose_in_frame",
    "poses_in_frame",
    "read_session",
    "session_metadata",
]
