"""Bit-for-bit command comparison between a session and its re-run."""

from __future__ import annotations

import math
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.log import SessionLog, read_session
from orchard_hil.replay.compare import compare_command_lists, compare_commands, format_command_comparison


def _write(path: Path, commands: list[tuple[int, float, float]]) -> Path:
    with SessionLog(path) as log:
        for t_ns, v, w in commands:
            log.write("/control/command", t_ns, {"v": v, "w": w, "v_raw": v, "w_raw": w, "counter": 0})
    return path


def test_same_commands_are_identical_and_one_ulp_is_not(tmp_path: Path) -> None:
    cmds = [(k * 10_000_000, 0.5 + 1e-3 * k, math.sin(k)) for k in range(300)]
    a = read_session(_write(tmp_path / "a.mcap", cmds))
    b = read_session(_write(tmp_path / "b.mcap", cmds))
    same = compare_commands(a, b)
    assert same.identical and same.count_a == same.count_b == 300
    assert "identical bit for bit" in format_command_comparison(same)
    nudged = list(cmds)
    t, v, w = nudged[123]
    nudged[123] = (t, v, math.nextafter(w, math.inf))
    c = compare_commands(a, read_session(_write(tmp_path / "c.mcap", nudged)))
    assert (
        not c.identical and c.first_difference_ns == 123 * 10_000_000 and c.first_difference.startswith("w:")
    )
    assert 0 < c.max_abs_difference["w"] < 1e-15 and c.max_abs_difference["v"] == 0.0


def test_sign_of_zero_nulls_and_missing_ticks_count() -> None:
    base: list[tuple[int, dict[str, float | None]]] = [(0, {"v": 0.0, "w": None}), (10, {"v": 1.0, "w": 2.0})]
    assert compare_command_lists(base, [(0, {"v": 0.0, "w": None}), (10, {"v": 1.0, "w": 2.0})]).identical
    assert not compare_command_lists(
        base, [(0, {"v": -0.0, "w": None}), (10, {"v": 1.0, "w": 2.0})]
    ).identical
    assert not compare_command_lists(base, [(0, {"v": 0.0, "w": 0.0}), (10, {"v": 1.0, "w": 2.0})]).identical
    short = compare_command_lists(base, base[:1])
    assert (
        not short.identical
        and short.first_difference_ns == 10
        and "2 commands vs 1" in short.first_difference
    )
    shifted = compare_command_lists(base, [(0, {"v": 0.0, "w": None}), (11, {"v": 1.0, "w": 2.0})])
    assert not shifted.identical and "tick times differ" in shifted.first_difference


@given(st.lists(st.tuples(st.floats(allow_nan=False), st.floats(allow_nan=False)), max_size=30))
def test_a_sequence_equals_itself(values: list[tuple[float, float]]) -> None:
    seq = [(k, {"v": v, "w": w}) for k, (v, w) in enumerate(values)]
    assert compare_command_lists(seq, [(t, dict(p)) for t, p in seq]).identical
