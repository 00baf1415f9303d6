"""Aligning per-pad streams onto one clock: exact for linear signals, NaN only where a pad has
no reading (docs/design.md, section 4)."""

from __future__ import annotations

import numpy as np
import pytest

from ifdt_cli.align import Aligned, StreamAligner, align_streams
from ifdt_cli.errors import IfdtError
from ifdt_cli.model import Stream

SLOPE = np.array([2.0, -1.0, 0.5])      # [N/s]
INTERCEPT = np.array([1.0, 3.0, -2.0])  # [N]


def linear(t_ns: np.ndarray, base_ns: int = 0) -> np.ndarray:
    """A linear signal in time, (n, 3) [N]."""
    t_s = (np.asarray(t_ns) - base_ns)[:, None] * 1e-9
    return INTERCEPT + SLOPE * t_s


def clock(rate_hz: float, start_ns: int, duration_s: float) -> np.ndarray:
    return start_ns + np.rint(np.arange(int(duration_s * rate_hz)) * 1e9 / rate_hz).astype(np.int64)


def two_rates(base_ns: int = 0):
    t1 = clock(100.0, base_ns + 2_000_000, 1.0)   # starts 2 ms late
    t2 = clock(137.0, base_ns, 1.0)
    return {1: Stream(t1, linear(t1, base_ns)), 2: Stream(t2, 2 * linear(t2, base_ns))}


@pytest.mark.parametrize("base_ns", [0, 1_700_000_000_000_000_000])  # large epoch stamps too
def test_default_clock_is_first_pad_and_linear_is_exact(base_ns):
    streams = two_rates(base_ns)
    out = align_streams(streams, [1, 2])
    np.testing.assert_array_equal(out.t_ns, streams[1].t_ns)
    assert out.t_ns.dtype == np.int64 and out.readings.shape == (100, 2, 3)
    np.testing.assert_allclose(out.readings[:, 0], streams[1].values, rtol=0, atol=1e-12)
    inside = out.t_ns <= streams[2].t_ns[-1]
    np.testing.assert_allclose(out.readings[inside, 1], 2 * linear(out.t_ns[inside], base_ns),
                               rtol=0, atol=1e-9)
    # pad 2 ends 7.3 ms - 2 ms before pad 1; beyond half its period (3.65 ms) it has no reading
    gap = out.t_ns - streams[2].t_ns[-1]
    assert np.all(np.isnan(out.readings[gap > 1e9 / 137 / 2, 1]))
    assert np.all(np.isfinite(out.readings[gap <= 1e9 / 137 / 2, 1]))
    assert out.missing.sum() == np.sum(gap > 1e9 / 137 / 2)


def test_order_of_pads_picks_the_clock():
    streams = two_rates()
    out = align_streams(streams, [2, 1])
    np.testing.assert_array_equal(out.t_ns, streams[2].t_ns)
    # pad 1 starts 2 ms after pad 2: the first sample (0 ms) is within half its 10 ms period
    assert np.isfinite(out.readings[0, 1]).all()
    np.testing.assert_allclose(out.readings[0, 1], streams[1].values[0])


def test_resampling_at_a_fixed_rate():
    streams = two_rates()
    out = align_streams(streams, [1, 2], rate_hz=50.0)
    start = max(s.t_ns[0] for s in streams.values())
    end = min(s.t_ns[-1] for s in streams.values())
    assert out.t_ns[0] == start and out.t_ns[-1] <= end < out.t_ns[-1] + 20_000_000
    np.testing.assert_array_equal(np.diff(out.t_ns), 20_000_000)
    assert not out.missing.any()
    np.testing.assert_allclose(out.readings[:, 0], linear(out.t_ns), rtol=0, atol=1e-9)
    np.testing.assert_allclose(out.readings[:, 1], 2 * linear(out.t_ns), rtol=0, atol=1e-9)


def test_resampling_without_common_span_keeps_first_pad_span():
    t1, t2 = clock(100.0, 0, 0.5), clock(100.0, 1_000_000_000, 0.5)
    streams = {1: Stream(t1, linear(t1)), 2: Stream(t2, linear(t2))}
    out = align_streams(streams, [1, 2], rate_hz=100.0)
    np.testing.assert_array_equal(out.t_ns, t1)
    assert np.all(np.isnan(out.readings[:, 1])) and np.all(np.isfinite(out.readings[:, 0]))


def test_gap_gives_nan_only_inside_the_gap():
    t = clock(100.0, 0, 2.0)
    keep = (t < 1_000_000_000) | (t > 1_300_000_000)  # pad 2 drops readings for 0.3 s
    streams = {1: Stream(t, linear(t)), 2: Stream(t[keep], linear(t[keep]))}
    out = align_streams(streams, [1, 2])
    in_gap = ~keep
    assert np.all(np.isnan(out.readings[in_gap, 1]))
    np.testing.assert_allclose(out.readings[~in_gap, 1], linear(t[~in_gap]), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out.missing, in_gap)
    # a tolerance wider than the gap bridges it (linearly: exact here)
    wide = align_streams(streams, [1, 2], max_gap_s=0.5)
    np.testing.assert_allclose(wide.readings[:, 1], linear(t), rtol=0, atol=1e-9)


def test_small_gap_within_tolerance_is_interpolated():
    t = clock(100.0, 0, 1.0)
    keep = np.ones(t.size, dtype=bool)
    keep[[40, 41, 42]] = False  # 40 ms between readings: < 5 periods
    streams = {1: Stream(t, linear(t)), 2: Stream(t[keep], linear(t[keep]))}
    out = align_streams(streams, [1, 2])
    assert not out.missing.any()
    assert np.isnan(align_streams(streams, [1, 2], max_gap_s=0.03).readings[40, 1]).all()


def test_single_sample_log():
    streams = {1: Stream(np.array([5]), np.array([[1.0, 2.0, 3.0]])),
               2: Stream(np.array([5]), np.array([[4.0, 5.0, 6.0]]))}
    for rate in (None, 100.0):
        out = align_streams(streams, [1, 2], rate_hz=rate)
        np.testing.assert_array_equal(out.t_ns, [5])
        np.testing.assert_array_equal(out.readings, [[[1, 2, 3], [4, 5, 6]]])
    other = {1: streams[1], 2: Stream(np.array([9]), np.array([[4.0, 5.0, 6.0]]))}
    assert align_streams(other, [1, 2]).missing.tolist() == [True]


def test_unsorted_and_duplicate_timestamps():
    t = np.array([30, 10, 20, 20, 40])
    v = np.array([[3.0] * 3, [1.0] * 3, [2.0] * 3, [2.5] * 3, [4.0] * 3])
    out = align_streams({1: Stream(t, v)}, [1])
    np.testing.assert_array_equal(out.t_ns, [10, 20, 30, 40])
    np.testing.assert_array_equal(out.readings[:, 0, 0], [1.0, 2.5, 3.0, 4.0])  # last at t = 20


def test_bad_rate_is_an_error():
    with pytest.raises(IfdtError, match="resampling rate must be a positive number"):
        align_streams(two_rates(), [1, 2], rate_hz=0.0)
    with pytest.raises(IfdtError, match="gap tolerance must be positive"):
        align_streams(two_rates(), [1, 2], max_gap_s=-1.0)


def _blocks(streams: dict[int, Stream], cuts: int, rng) -> list[dict[int, Stream]]:
    """The streams cut into `cuts` blocks at random times, as a reader would deliver them."""
    span = [min(s.t_ns[0] for s in streams.values()), max(s.t_ns[-1] for s in streams.values()) + 1]
    edges = np.sort(np.concatenate([span, rng.integers(span[0], span[1], cuts - 1)]))
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        out.append({p: Stream(s.t_ns[(s.t_ns >= lo) & (s.t_ns < hi)], s.values[(s.t_ns >= lo) & (s.t_ns < hi)])
                    for p, s in streams.items()})
    return out


@pytest.mark.parametrize("rate_hz", [None, 250.0])
@pytest.mark.parametrize("cuts", [1, 2, 7, 300])
def test_streaming_does_not_depend_on_the_blocks(rate_hz, cuts):
    rng = np.random.default_rng(cuts)
    t1 = clock(1000.0, 2_000_000, 6.0)
    t2 = np.sort(clock(977.0, 0, 6.0) + rng.integers(-50_000, 50_000, int(6.0 * 977)))
    t2 = np.delete(t2, np.arange(3000, 3040))          # a gap longer than the tolerance
    streams = {1: Stream(t1, linear(t1)), 2: Stream(t2, 2 * linear(t2))}
    whole = align_streams(streams, [1, 2], rate_hz=rate_hz)
    aligner = StreamAligner([1, 2], rate_hz=rate_hz)
    parts = [aligner.push(b) for b in _blocks(streams, cuts, rng)] + [aligner.finish()]
    joined = Aligned.concatenate([p for p in parts if p.t_ns.size])
    np.testing.assert_array_equal(joined.t_ns, whole.t_ns)
    np.testing.assert_array_equal(joined.readings, whole.readings)
    assert whole.missing.sum() >= 30 * (rate_hz or 1000) / 1000 - 1   # the 41 ms gap, in both


def test_one_sample_at_a_time_is_the_block_bit_for_bit():
    """A stream's aligner emits one sample at a time (a path of its own for speed): the samples
    are those of all at once, to the last bit, across gaps, exact hits and large epoch stamps."""
    rng = np.random.default_rng(4)
    for base in (0, 1_700_000_000_000_000_000):
        t = base + np.cumsum(rng.integers(900_000, 1_100_000, 400))
        t[200:] += 20_000_000                      # a gap beyond the tolerance
        values = rng.normal(size=(400, 3)) * 10.0
        streams = {1: Stream(t, values), 2: Stream(t[::2] + 333, values[::2] * 0.5)}
        batch = StreamAligner([1, 2], period_window=16)
        first, rest = batch.push(streams), batch.finish()
        whole = Aligned(np.r_[first.t_ns, rest.t_ns], np.concatenate([first.readings, rest.readings]))
        aligner = StreamAligner([1, 2], period_window=16)
        parts = [aligner.push({p: Stream(s.t_ns[k:k + 1], s.values[k:k + 1]) for p, s in streams.items()})
                 for k in range(400)]
        parts.append(aligner.finish())
        t_ns = np.concatenate([a.t_ns for a in parts])
        readings = np.concatenate([a.readings for a in parts])
        single = sum(a.t_ns.size == 1 for a in parts)
        assert single > 300                        # most samples came one at a time
        np.testing.assert_array_equal(t_ns, whole.t_ns)
        assert np.array_equal(readings, whole.readings, equal_nan=True)
        assert np.isnan(readings[:, 1, 0]).any() and not np.isnan(readings[:, 0, 0]).all()
