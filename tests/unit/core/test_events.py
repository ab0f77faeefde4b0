from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from nrtool.core import EVENT_DTYPE, EventArray, SensorGeometry

S = SensorGeometry(32, 24)


@st.composite
def event_arrays(draw: st.DrawFn, max_n: int = 200) -> EventArray:
    n = draw(st.integers(0, max_n))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 10_000, n)).astype(np.int64)
    return EventArray.from_arrays(
        rng.integers(0, S.width, n), rng.integers(0, S.height, n), t, rng.integers(0, 2, n), S
    )


def test_validation_messages() -> None:
    z16 = np.zeros(3, np.uint16)
    with pytest.raises(TypeError, match=r"EventArray\.t must be int64"):
        EventArray(z16, z16, np.zeros(3, np.int32), np.zeros(3, np.uint8), S)
    with pytest.raises(ValueError, match="differ in length"):
        EventArray(z16, z16, np.zeros(2, np.int64), np.zeros(3, np.uint8), S)
    with pytest.raises(ValueError, match="non-decreasing"):
        EventArray(z16, z16, np.array([0, 5, 3], np.int64), np.zeros(3, np.uint8), S)
    with pytest.raises(ValueError, match="exceed the sensor"):
        EventArray(
            np.array([0, 40, 1], np.uint16),
            z16,
            np.arange(3, dtype=np.int64),
            np.zeros(3, np.uint8),
            S,
        )
    with pytest.raises(ValueError, match="0 \\(OFF\\) or 1 \\(ON\\)"):
        EventArray(z16, z16, np.arange(3, dtype=np.int64), np.array([0, 2, 1], np.uint8), S)
    with pytest.raises(ValueError, match="1-D"):
        EventArray(
            np.zeros((1, 3), np.uint16),
            z16,
            np.arange(3, dtype=np.int64),
            np.zeros(3, np.uint8),
            S,
        )


def test_arrays_are_read_only_and_caller_untouched() -> None:
    x = np.array([1, 2], np.uint16)
    ev = EventArray(x, x.copy(), np.array([1, 2], np.int64), np.array([1, 0], np.uint8), S)
    with pytest.raises(ValueError, match="read-only"):
        ev.x[0] = 3
    x[0] = 5  # the caller's array stays writable
    assert x.flags.writeable


def test_from_arrays_polarity_conventions() -> None:
    for p in ([-1, 1, -1], [0, 1, 0], [False, True, False]):
        ev = EventArray.from_arrays([0, 1, 2], [0, 0, 0], [0, 1, 2], p, S)
        assert ev.p.tolist() == [0, 1, 0]
        assert ev.signed_polarity().tolist() == [-1, 1, -1]
    ev = EventArray.from_arrays([0, 1, 2], [0, 0, 0], [5, 1, 3], [1, 0, 1], S, sort=True)
    assert ev.t.tolist() == [1, 3, 5]
    assert ev.x.tolist() == [1, 2, 0]


@given(event_arrays(), st.integers(-100, 11_000), st.integers(-100, 11_000))
def test_window_is_subset_in_order_and_zero_copy(ev: EventArray, a: int, b: int) -> None:
    w = ev.window(a, b)
    expect = (ev.t >= a) & (ev.t < b)
    assert len(w) == int(expect.sum())
    assert w.equals(ev.select(expect))
    if len(w):
        assert np.shares_memory(w.t, ev.t)


@given(event_arrays(), st.lists(st.integers(0, 10_000), min_size=1, max_size=5))
def test_windows_partition(ev: EventArray, cuts: list[int]) -> None:
    edges = [None, *sorted(cuts), None]
    parts = [ev.window(edges[i], edges[i + 1]) for i in range(len(edges) - 1)]
    assert sum(len(q) for q in parts) == len(ev)
    assert EventArray.concat(parts).equals(ev)


@given(event_arrays())
def test_structured_round_trip_and_counts(ev: EventArray) -> None:
    s = ev.to_structured()
    assert s.dtype == EVENT_DTYPE
    assert EventArray.from_structured(s, S).equals(ev)
    assert ev.n_on + ev.n_off == len(ev)
    assert ev.n_on == int((ev.p == 1).sum())


def test_concat_rejects_mixed_sensors_and_slices() -> None:
    a = EventArray.empty(S)
    with pytest.raises(ValueError, match="sensors"):
        EventArray.concat([a, EventArray.empty(SensorGeometry(10, 10))])
    with pytest.raises(ValueError, match="at least one"):
        EventArray.concat([])
    ev = EventArray.from_arrays([0, 1], [0, 1], [0, 1], [1, 1], S)
    with pytest.raises(TypeError, match="contiguous"):
        ev[::2]
    assert repr(ev).startswith("EventArray(n=2")
    assert ev.t_start_us == 0 and ev.t_end_us == 1
    assert a.t_start_us is None


def test_trusted_wraps_read_only_views_and_checks_only_dtypes() -> None:
    s = SensorGeometry(4, 3)
    x = np.array([0, 3], np.uint16)
    ev = EventArray.trusted(x, np.array([0, 2], np.uint16), np.array([1, 2], np.int64),
                            np.array([0, 1], np.uint8), s)  # fmt: skip
    assert ev.x.tolist() == [0, 3] and ev.t.tolist() == [1, 2] and ev.sensor == s
    assert not ev.x.flags.writeable and x.flags.writeable  # a view; the caller's array intact
    with pytest.raises(ValueError, match="column t is not int64"):
        EventArray.trusted(x, x, x, np.zeros(2, np.uint8), s)
    with pytest.raises(ValueError, match="column p is not uint8 of length 2"):
        EventArray.trusted(x, x, np.zeros(2, np.int64), np.zeros(3, np.uint8), s)
