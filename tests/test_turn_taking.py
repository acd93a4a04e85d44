"""The team channel's speaking schedule."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared.turn_taking import TurnSchedule


@st.composite
def schedules(draw):
    players = draw(st.integers(1, 12))
    order = draw(st.one_of(st.none(), st.permutations(range(1, players + 1))))
    return TurnSchedule(
        players=players,
        cycles_per_slot=draw(st.integers(1, 4)),
        order=order,
        offset=draw(st.integers(-50, 50)),
    )


cycles = st.integers(-1000, 100_000)


def test_default_is_the_spec_formula():
    schedule = TurnSchedule()
    assert schedule.period_cycles == 22
    for cycle in range(200):
        expected = cycle // 2 % 11 + 1 if cycle % 2 == 0 else None
        assert schedule.speaker(cycle) == expected
        for unum in range(1, 12):
            assert schedule.may_speak(unum, cycle) == (cycle % 22 == 2 * (unum - 1))


def test_default_first_period():
    schedule = TurnSchedule()
    assert [schedule.speaker(c) for c in range(22)] == [
        1, None, 2, None, 3, None, 4, None, 5, None, 6, None, 7, None, 8, None, 9, None, 10, None, 11, None,
    ]  # fmt: skip


@given(schedules(), cycles)
def test_each_unum_speaks_exactly_once_per_period(schedule, start):
    window = [schedule.speaker(c) for c in range(start, start + schedule.period_cycles)]
    spoken = [u for u in window if u is not None]
    assert sorted(spoken) == list(range(1, schedule.players + 1))
    assert len(window) - len(spoken) == schedule.players * (schedule.cycles_per_slot - 1)


@given(schedules(), cycles)
def test_speakers_are_cycles_per_slot_apart(schedule, start):
    window = range(start, start + 3 * schedule.period_cycles)
    speaking = [c for c in window if schedule.speaker(c) is not None]
    assert np.all(np.diff(speaking) == schedule.cycles_per_slot)
    assert all((c - schedule.offset) % schedule.cycles_per_slot == 0 for c in speaking)


@given(schedules(), cycles)
def test_speaker_owns_the_slot_of_its_counter(schedule, cycle):
    slot = schedule.slot_counter(cycle)
    first = schedule.offset + slot * schedule.cycles_per_slot
    assert first <= cycle < first + schedule.cycles_per_slot  # the slot holds the cycle
    assert schedule.slot_counter(first + schedule.cycles_per_slot) == slot + 1
    assert schedule.speaker(first) == schedule.order[slot % schedule.players]
    if cycle != first:
        assert schedule.speaker(cycle) is None


@given(schedules(), cycles, st.data())
def test_next_slot_is_the_first_speaking_cycle(schedule, cycle, data):
    unum = data.draw(st.integers(1, schedule.players))
    nxt = schedule.next_slot(unum, cycle)
    assert cycle <= nxt < cycle + schedule.period_cycles
    assert schedule.may_speak(unum, nxt)
    assert not any(schedule.may_speak(unum, c) for c in range(cycle, nxt))
    assert schedule.next_slot(unum, nxt) == nxt
    assert schedule.next_slot(unum, nxt + 1) == nxt + schedule.period_cycles


@given(schedules(), cycles, st.integers(-100, 100))
def test_offset_shifts_the_schedule(schedule, cycle, shift):
    shifted = TurnSchedule(
        schedule.players, schedule.cycles_per_slot, schedule.order, schedule.offset + shift
    )
    assert shifted.speaker(cycle + shift) == schedule.speaker(cycle)
    assert shifted.slot_counter(cycle + shift) == schedule.slot_counter(cycle)


def test_custom_order_and_offset():
    schedule = TurnSchedule(players=4, cycles_per_slot=3, order=[3, 1, 4, 2], offset=5)
    assert schedule.period_cycles == 12
    assert [schedule.speaker(c) for c in range(5, 17)] == [
        3, None, None, 1, None, None, 4, None, None, 2, None, None,
    ]  # fmt: skip
    assert schedule.speaker(4) is None
    assert schedule.speaker(2) == 2  # the schedule extends before the offset
    assert schedule.next_slot(3, 6) == 17
    assert schedule.slot_counter(5) == 0 and schedule.slot_counter(4) == -1


def test_numpy_ints_are_cycles():
    schedule = TurnSchedule()
    assert schedule.speaker(np.int64(4)) == 3
    assert schedule.next_slot(np.int32(2), np.int64(3)) == 24


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"players": 0}, "players"),
        ({"cycles_per_slot": 0}, "cycles_per_slot"),
        ({"players": 2.0}, "players"),
        ({"offset": 0.5}, "offset"),
        ({"players": 3, "order": [1, 2]}, "exactly once"),
        ({"players": 3, "order": [1, 2, 2]}, "exactly once"),
        ({"players": 3, "order": [0, 1, 2]}, "exactly once"),
        ({"players": 3, "order": [1, 2, 3, 4]}, "exactly once"),
        ({"players": 3, "order": [1, 2, True]}, "order"),
    ],
)
def test_invalid_configuration_is_refused(kwargs, words):
    with pytest.raises(ValueError, match=words):
        TurnSchedule(**kwargs)


def test_unknown_unum_and_bad_cycles_are_refused():
    schedule = TurnSchedule(players=7)
    with pytest.raises(ValueError, match="unum 8"):
        schedule.may_speak(8, 0)
    with pytest.raises(ValueError, match="unum 0"):
        schedule.next_slot(0, 0)
    with pytest.raises(TypeError):
        schedule.speaker(1.5)
    with pytest.raises(TypeError):
        schedule.next_slot(1, 2.0)
