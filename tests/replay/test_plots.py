"""The path figure's GNSS fixes: /gnss/fix placed in the config's ENU frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchard_hil.estimation.geodesy import Datum, LocalFrame
from orchard_hil.log import SessionLog, location_fix, read_session, session_metadata
from orchard_hil.replay import collect
from orchard_hil.replay.plots import config_datum, gnss_enu, write_plots


def test_fixes_come_back_where_they_were_taken(tmp_path: Path) -> None:
    config = {"estimator": {"datum": {"mode": "config", "lat": 44.30612, "lon": 86.05489, "alt": 450.0}}}
    frame = LocalFrame(Datum(44.30612, 86.05489, 450.0))
    points = [(1.0, 2.0), (10.5, -3.25), (-20.0, 40.0)]
    path = tmp_path / "fix.mcap"
    with SessionLog(path, metadata=session_metadata(config)) as log:
        for k, (e, n) in enumerate(points):
            lat, lon, alt = frame.to_geodetic(e, n, 0.0)
            log.write("/gnss/fix", k * 100_000_000, location_fix(k * 100_000_000, lat, lon, alt, 0.02, 0.02))
    session = read_session(path)
    datum = config_datum(session.config)
    assert datum == Datum(44.30612, 86.05489, 450.0)
    enu = gnss_enu(collect(session), datum)
    assert enu is not None
    x, y = enu
    np.testing.assert_allclose(np.column_stack([x, y]), np.array(points), atol=1e-6)
    assert gnss_enu(collect(session), None) is None
    assert config_datum({"estimator": {"datum": {"mode": "first_fix"}}}) is None
    assert [p.name for p in write_plots(collect(session), tmp_path / "plots", datum=datum)] == ["path.png"]
