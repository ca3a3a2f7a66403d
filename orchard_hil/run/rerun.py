"""Re-run a logged session: the logged tick inputs through a fresh tick, into a new session log.

The live loop logs everything each tick consumed on ``/tick/inputs`` (measurements with their
arrival times, the tick time and dt, the operator's flags). Feeding those, in logged order, to a
tick built from the session's own resolved config reproduces the logged commands bit for bit; built
from another config (other gains, another reaching law) it shows what that config would have
commanded on the same recording. The re-run is open loop: the robot's motion is the recorded one.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from orchard_hil.config import HostConfig, host_config_from_dict, load_host_config
from orchard_hil.errors import OrchardHilError
from orchard_hil.log import Session, SessionLog
from orchard_hil.log import schemas as fox
from orchard_hil.log.metadata import session_metadata
from orchard_hil.log.records import write_record
from orchard_hil.run.main import build_tick
from orchard_hil.run.tick import TickInputs


@dataclass(frozen=True)
class RerunResult:
    path: Path
    ticks: int
    config_source: str


def session_host_config(session: Session) -> tuple[HostConfig, dict[str, Any]]:
    """The typed config a session ran with, from its metadata."""
    resolved = session.config
    if not resolved:
        raise OrchardHilError(f"{session.path}: no resolved config in the metadata; give --config")
    return host_config_from_dict(resolved, f"{session.path} (logged config)"), resolved


def rerun(
    session: Session, out_path: Path, *, config_path: Path | None = None, progress: bool = False
) -> RerunResult:
    """Feed the session's ``/tick/inputs`` through a new tick; write its outputs to ``out_path``."""
    if session.count("/tick/inputs") == 0:
        raise OrchardHilError(
            f"{session.path}: no /tick/inputs channel: only sessions of 'orchard-hil run' can be re-run"
        )
    if config_path is not None:
        cfg, resolved = load_host_config(config_path)
        source = str(config_path)
        base_dir = config_path.parent
    else:
        cfg, resolved = session_host_config(session)
        source = "the session's own config"
        base_dir = None
    tick, trajectory = build_tick(cfg, base_dir)
    clock = session.metadata.get("clock", {})
    t0_unix_ns = int(clock.get("unix_t0_ns", session.start_ns))
    metadata = session_metadata(
        resolved,
        command=f"replay --rerun {session.path}",
        started_utc=_dt.datetime.now(_dt.UTC).isoformat(),
    )
    metadata["rerun"] = {"of": str(session.path), "config": source}
    metadata["clock"] = dict(clock)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    ticks = 0
    with SessionLog(out_path, metadata=metadata) as log:
        points = trajectory.path_points(0.1)
        log.write(
            "/path/reference",
            t0_unix_ns,
            fox.poses_in_frame(t0_unix_ns, [(float(x), float(y), 0.0) for x, y in points]),
        )
        for m in session.iter_messages("/tick/inputs", progress=progress):
            inputs = TickInputs.from_json(m.payload)
            out = tick.step(inputs)
            for record in out.records:
                write_record(log, m.t_ns, record)
            est = out.estimate
            if est.ready:
                log.write("/pose", m.t_ns, fox.pose_in_frame(m.t_ns, est.x, est.y, est.theta))
            ticks += 1
    return RerunResult(out_path, ticks, source)
