"""Fixtures of the tune tests: the tiny problem of :mod:`tune_helpers` in a temporary directory."""

from __future__ import annotations

from pathlib import Path

import pytest
from tune_helpers import tiny_text


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(tiny_text())
    return path
