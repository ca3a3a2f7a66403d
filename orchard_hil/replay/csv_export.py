"""One CSV file per channel of a session.

Columns: ``t_ns`` (log time), ``t`` [s] from the session's first message, ``sequence``, then the
payload's fields. Nested objects are flattened with dots (``pose.position.x``); lists are written as
JSON; raw topics have one ``hex`` column with the bytes. The header is the union of the fields seen
on the channel (a first pass collects it), so a field that appears late is not lost.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from orchard_hil.log import LogError, Session


def csv_name(topic: str) -> str:
    """``/control/command`` -> ``control_command.csv``."""
    return topic.strip("/").replace("/", "_") + ".csv"


def flatten(payload: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested objects as dotted keys; lists as JSON text."""
    out: dict[str, Any] = {}
    for key, value in payload.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(value)
        else:
            out[name] = value
    return out


def export_csv(
    session: Session, out_dir: str | Path, *, topics: Iterable[str] | None = None, progress: bool = False
) -> list[Path]:
    """Write one CSV per channel (or per topic in ``topics``) into ``out_dir``; return the files."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise LogError(f"{out}: cannot create the CSV directory ({err.strerror or err})") from err
    wanted = sorted(topics) if topics is not None else sorted(session.channels)
    headers: dict[str, dict[str, None]] = {t: {} for t in wanted}
    for m in session.iter_messages(wanted, progress=progress):
        if isinstance(m.payload, dict):
            headers[m.topic].update(dict.fromkeys(flatten(m.payload)))
        else:
            headers[m.topic]["hex"] = None
    t0 = session.start_ns
    files, writers, paths = {}, {}, []
    try:
        for t in wanted:
            path = out / csv_name(t)
            fh = open(path, "w", newline="")  # noqa: SIM115 -- one per channel, all closed in the finally
            files[t] = fh
            w = csv.DictWriter(fh, fieldnames=["t_ns", "t", "sequence", *headers[t]], extrasaction="ignore")
            w.writeheader()
            writers[t] = w
            paths.append(path)
        for m in session.iter_messages(wanted, progress=progress):
            row = flatten(m.payload) if isinstance(m.payload, dict) else {"hex": m.payload.hex()}
            row.update(t_ns=m.t_ns, t=f"{(m.t_ns - t0) * 1e-9:.9f}", sequence=m.sequence)
            writers[m.topic].writerow(row)
    except OSError as err:
        raise LogError(f"{out}: cannot write CSV ({err.strerror or err})") from err
    finally:
        for fh in files.values():
            fh.close()
    return paths
