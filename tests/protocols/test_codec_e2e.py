"""The E2E rolling-counter tracker: each verdict, per-id state, counts, resync and reset."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocols.e2e import E2ETracker, E2EVerdict, frames_lost

V = E2EVerdict


def test_verdicts_for_each_counter_step():
    t = E2ETracker(max_delta=7)
    seq = [
        (3, V.FIRST),
        (4, V.OK),
        (4, V.REPEATED),
        (5, V.OK),
        (7, V.LOST),
        (14, V.LOST),
        (15, V.OK),
        (0, V.OK),
        (8, V.WRONG_SEQUENCE),
        (9, V.OK),
        (5, V.WRONG_SEQUENCE),
        (6, V.OK),
    ]
    assert [t.check(0x20, c) for c, _ in seq] == [v for _, v in seq]
    assert t.counts == {V.FIRST: 1, V.OK: 6, V.REPEATED: 1, V.LOST: 2, V.WRONG_SEQUENCE: 2}
    assert frames_lost(5, 7) == 1 and frames_lost(14, 1) == 2


def test_ids_are_tracked_independently_and_reset_forgets():
    t = E2ETracker()
    assert t.check(0x110, 0) is V.FIRST and t.check(0x120, 9) is V.FIRST
    assert t.check(0x110, 1) is V.OK and t.check(0x120, 10) is V.OK
    t.reset()
    assert t.check(0x110, 7) is V.FIRST and sum(t.counts.values()) == 1


def test_fresh_tells_which_verdicts_carry_new_data():
    assert {v for v in V if v.fresh} == {V.OK, V.LOST, V.FIRST}


@given(st.integers(0, 15), st.integers(1, 200))
def test_an_unbroken_stream_is_all_ok_across_wraparound(start, n):
    t = E2ETracker()
    verdicts = [t.check(1, (start + i) % 16) for i in range(n)]
    assert verdicts[0] is V.FIRST and all(v is V.OK for v in verdicts[1:])


@given(st.lists(st.integers(0, 15), min_size=1, max_size=100), st.integers(1, 15))
def test_counts_tally_every_check(counters, max_delta):
    t = E2ETracker(max_delta=max_delta)
    for c in counters:
        t.check(5, c)
    assert sum(t.counts.values()) == len(counters)


@pytest.mark.parametrize("bad", [0, 16])
def test_max_delta_is_checked(bad):
    with pytest.raises(ValueError):
        E2ETracker(max_delta=bad)


def reference_verdicts(frames, max_delta):
    """The verdicts as the table in protocols/e2e.py defines them, step by step."""
    last: dict[int, int] = {}
    out: list[E2EVerdict] = []
    for can_id, counter in frames:
        counter %= 16
        if can_id not in last:
            out.append(V.FIRST)
        else:
            delta = (counter - last[can_id]) % 16
            out.append(
                V.OK
                if delta == 1
                else V.REPEATED
                if delta == 0
                else V.LOST
                if delta <= max_delta
                else V.WRONG_SEQUENCE
            )
        last[can_id] = counter
    return out


@given(
    st.lists(
        st.tuples(
            st.sampled_from([0x20, 0x110, 0x120]),
            st.one_of(
                st.integers(-20, 40), st.integers(-(10**6), 10**6)
            ),  # a tuple row's [-16, 16) and beyond
        ),
        max_size=200,
    ),
    st.integers(1, 15),
)
def test_verdicts_follow_the_table_on_any_interleaving(frames, max_delta):
    t = E2ETracker(max_delta=max_delta)
    got = [t.check(can_id, counter) for can_id, counter in frames]
    assert got == reference_verdicts(frames, max_delta)
    assert t.counts == {v: got.count(v) for v in V} and t.max_delta == max_delta


def test_counts_is_a_snapshot_and_reset_zeroes_it():
    t = E2ETracker()
    t.check(1, 0)
    snapshot = t.counts
    snapshot[V.FIRST] = 99
    t.check(1, 1)
    assert snapshot[V.FIRST] == 99 and t.counts[V.FIRST] == 1 and t.counts[V.OK] == 1
    t.reset()
    assert t.counts == dict.fromkeys(V, 0) and t.check(1, 5) is V.FIRST
