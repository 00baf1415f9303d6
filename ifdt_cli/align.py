"""Per-pad streams onto one clock (docs/design.md, section 4).

Each pad's sensor has its own timestamps. The samples are the first pad's timestamps, or a
fixed rate over the span all pads cover; every pad is interpolated linearly onto them. A pad
has no reading at a sample (NaN) when the readings that bracket it are further apart than the
gap tolerance, or when the sample lies more than half a sample period outside its span.

:class:`StreamAligner` does this on blocks of readings as a reader delivers them, holding only
the readings it still needs (bounded memory); the samples it emits do not depend on how the
readings were cut into blocks. :func:`align_streams` is the same on whole streams.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import IfdtError
from .model import Stream

GAP_PERIODS = 5.0  # default gap tolerance, in median sample periods of the pad
#: the median sample period is taken over a pad's first readings (all of them when it has
#: fewer), so that it is known before the end of a long log; a steady clock has settled by then
PERIOD_WINDOW = 4096
#: a resampled clock may hold at most this many times the readings of the busiest pad: beyond
#: it a --rate is a typo (kHz for Hz) that adds no information and would take forever
MAX_UPSAMPLING = 100


@dataclass(frozen=True)
class Aligned:
    """Readings of N pads on S common samples.

    t_ns: (S,) int64 sample times on the log's clock [ns]. readings: (S, N, 3 or 6) float64 raw
    readings (not yet calibrated or rotated), NaN where a pad has no reading.
    """

    t_ns: np.ndarray
    readings: np.ndarray

    @property
    def missing(self) -> np.ndarray:
        """(S,) bool: some pad has no (finite) reading at the sample."""
        return ~np.all(np.isfinite(self.readings), axis=(1, 2))

    @staticmethod
    def concatenate(parts: list[Aligned]) -> Aligned:
        """Consecutive pieces of one clock as one."""
        if len(parts) == 1:
            return parts[0]
        return Aligned(np.concatenate([p.t_ns for p in parts]),
                       np.concatenate([p.readings for p in parts]))


def align_streams(streams: dict[int, Stream], pad_ids: list[int], rate_hz: float | None = None,
                  max_gap_s: float | None = None, source: str | None = None) -> Aligned:
    """Interpolate the streams of ``pad_ids`` onto one clock.

    streams: by pad id, each on the log's clock [ns], in any order (sorted here; of readings
    sharing a timestamp the last one is kept). rate_hz: resample at this rate [Hz] from the
    latest first timestamp to the earliest last one (the first pad's span if they do not
    overlap); None: the first pad's timestamps. max_gap_s: gap tolerance [s] for every pad;
    None: 5 x each pad's median sample period. source: the log, named in errors.
    """
    aligner = StreamAligner(pad_ids, rate_hz, max_gap_s, source)
    parts = [aligner.push({p: streams[p] for p in pad_ids}), aligner.finish()]
    return Aligned.concatenate([p for p in parts if p.t_ns.size] or parts[-1:])


class StreamAligner:
    """Aligns blocks of readings as they arrive (see :func:`align_streams` for the arguments).

    :meth:`push` takes the next readings of some pads (each pad's readings in time order from
    block to block) and returns the samples that no later reading can change; :meth:`finish`
    returns the rest. Until every pad has period_window readings (default PERIOD_WINDOW; or has
    ended) nothing is emitted, since the gap tolerances depend on them: a live stream may take
    fewer, to start sooner.
    """

    def __init__(self, pad_ids: list[int], rate_hz: float | None = None,
                 max_gap_s: float | None = None, source: str | None = None, period_window: int = PERIOD_WINDOW,
                 width: int = 3):
        if not pad_ids:
            raise ValueError("StreamAligner needs at least one pad id")
        if max_gap_s is not None and not max_gap_s > 0:
            raise IfdtError(f"the gap tolerance must be positive, got {max_gap_s!r} s", source=source,
                            fix="give a gap tolerance > 0 seconds, or none for 5 sample periods.")
        if rate_hz is not None and (not rate_hz > 0 or not np.isfinite(rate_hz)):
            raise IfdtError(f"the resampling rate must be a positive number, got {rate_hz!r} Hz",
                            source=source, fix="give --rate a rate in Hz, e.g. --rate 100.")
        self.pad_ids = list(pad_ids)
        self.period_window = max(int(period_window), 1)
        self.rate_hz = rate_hz
        self.max_gap_s = max_gap_s
        self.source = source
        # 6 where some pad reads torques: a pad of 3 values then has 0 torque (it transmits none)
        self.width = width
        empty = (np.empty(0, np.int64), np.empty((0, width)))
        self._buffers = {p: empty for p in pad_ids}       # sorted, unique readings still needed
        self._counts = dict.fromkeys(pad_ids, 0)            # unique readings seen per pad
        self._firsts: dict[int, int] = {}                   # first timestamp per pad [ns]
        self._tolerance: dict[int, tuple[float, float]] | None = None   # (gap, edge) [ns]
        self._next_ns: int | None = None                    # clock: next sample not yet emitted
        self._emitted = 0

    def push(self, block: dict[int, Stream]) -> Aligned:
        """Take more readings; the samples they complete (maybe none)."""
        for p, stream in block.items():
            if p in self._buffers and len(stream):
                self._add(p, stream)
        return self._emit(done=False)

    def finish(self) -> Aligned:
        """No more readings: the remaining samples."""
        return self._emit(done=True)

    def _add(self, p: int, stream: Stream) -> None:
        old_t, old_v = self._buffers[p]
        if self._next_ns is not None and old_t.size and int(stream.t_ns.min()) < old_t[-1]:
            raise IfdtError(f"pad {p} has a reading at {int(stream.t_ns.min())} ns after one at "
                            f"{int(old_t[-1])} ns, in a part of the log that comes later: its readings "
                            "are not in time order", source=self.source,
                            fix="sort the log by time (the rows of a CSV; an MCAP with `mcap sort`).")
        parts = [Stream(old_t, old_v), stream] if old_t.size else [stream]
        t, v = _sorted_unique(Stream.concatenate(parts))
        self._counts[p] += t.size - old_t.size
        self._firsts.setdefault(p, int(t[0]))
        self._buffers[p] = (t, v)

    def _fix_tolerances(self) -> None:
        # nothing has been emitted, so no buffer has been trimmed: each starts at its first reading
        window = self.period_window
        periods = {p: _median_period_ns(self._buffers[p][0][:window + 1]) for p in self.pad_ids}
        if self.rate_hz is None:
            fallback = periods[self.pad_ids[0]]
        else:
            step = 1e9 / self.rate_hz
            fallback = _median_period_ns(np.rint(np.arange(window + 1) * step).astype(np.int64))
        self._tolerance = {}
        for p in self.pad_ids:
            period = periods[p] if periods[p] > 0 else fallback
            gap = self.max_gap_s * 1e9 if self.max_gap_s is not None else GAP_PERIODS * period
            self._tolerance[p] = (gap, period / 2)

    def _emit(self, done: bool) -> Aligned:
        nothing = Aligned(np.empty(0, np.int64), np.full((0, len(self.pad_ids), self.width), np.nan))
        if self._tolerance is None:
            ready = all(self._counts[p] > self.period_window for p in self.pad_ids)
            if not (ready or done):
                return nothing
            self._fix_tolerances()
        t = self._clock(done)
        if t.size == 0:
            return nothing
        readings = np.zeros((t.size, len(self.pad_ids), self.width))
        for k, p in enumerate(self.pad_ids):
            ts, vs = self._buffers[p]
            values = _interpolate(ts, vs, t, *self._tolerance[p])
            readings[:, k, :values.shape[1]] = values
            readings[np.isnan(values[:, 0]), k] = np.nan
        self._emitted += t.size
        self._next_ns = int(t[-1]) + 1
        self._trim()
        return Aligned(t_ns=t, readings=readings)

    def _frontier(self, done: bool) -> float:
        """The latest sample time no later reading can change [ns]: later readings come at or
        after a buffer's last one, which may still be replaced (of equal timestamps the last
        wins), so only samples up to the one before it are final."""
        if done:
            return np.inf
        return min(float(self._buffers[p][0][-2]) if self._buffers[p][0].size > 1 else -np.inf
                   for p in self.pad_ids)

    def _clock(self, done: bool) -> np.ndarray:
        frontier = self._frontier(done)
        first_t = self._buffers[self.pad_ids[0]][0]
        if self.rate_hz is None:
            lo = 0 if self._next_ns is None else np.searchsorted(first_t, self._next_ns)
            hi = np.searchsorted(first_t, frontier, side="right") if np.isfinite(frontier) else first_t.size
            return first_t[lo:hi].copy()
        if (len(self._firsts) < len(self.pad_ids) and not done) or not self._firsts:
            return np.empty(0, np.int64)      # the span all pads cover is not known yet
        step = 1e9 / self.rate_hz
        start = max(self._firsts.values())
        ends = [self._buffers[p][0][-1] for p in self.pad_ids if self._buffers[p][0].size]
        end = min(min(ends), frontier) if ends else frontier
        if done and start > min(ends) and self._emitted == 0:
            # no common span: keep the first pad's, the others are marked missing there
            start, end = int(first_t[0]), int(first_t[-1])
        if end < start:
            return np.empty(0, np.int64)
        end = int(end)                        # in Python's integers: a span may pass 2^63 ns
        count = int(np.floor((end - start) / step + 1e-9)) + 1
        self._check_upsampling(count, start, end, done)
        k = np.arange(self._emitted, count)
        # offsets from start in integers so large epoch stamps lose no precision
        return start + np.rint(k * step).astype(np.int64)

    def _check_upsampling(self, count: int, start: int, end: int, done: bool) -> None:
        readings = max(self._counts.values())
        if count <= MAX_UPSAMPLING * max(readings, 1):
            return
        span_s = (end - start) / 1e9
        raise IfdtError(f"--rate {self.rate_hz:g} Hz would make {count} samples of {span_s:g} s from "
                        f"{'at most ' if done else 'the first '}{readings} readings per pad (more than "
                        f"{MAX_UPSAMPLING} times as many)", source=self.source,
                        fix=f"give a rate near the sensors' own, about "
                        f"{max(readings - 1, 1) / max(span_s, 1e-9):.3g} Hz, or leave --rate out.")

    def _trim(self) -> None:
        """Drop readings no later sample needs: keep from the one before the next sample on."""
        for p in self.pad_ids:
            ts, vs = self._buffers[p]
            keep = max(int(np.searchsorted(ts, self._next_ns)) - 1, 0)
            if keep:
                self._buffers[p] = (ts[keep:], vs[keep:])


def _after(later: np.ndarray, earlier: np.ndarray) -> np.ndarray:
    """later - earlier [ns] as float64, for int64 times with later >= earlier: exact in uint64,
    where int64 would overflow for times more than 2^63 ns apart."""
    return (later.astype(np.int64).view(np.uint64) - earlier.astype(np.int64).view(np.uint64)).astype(np.float64)


def _sorted_unique(stream: Stream) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps ascending, one reading per timestamp (the last one recorded)."""
    t, v = stream.t_ns, stream.values
    if np.all(t[1:] > t[:-1]):      # the usual case: already in order, no repeats
        return t, v
    if np.any(t[1:] < t[:-1]):
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
    last = np.ones(t.size, dtype=bool)
    last[:-1] = t[1:] != t[:-1]
    return t[last], v[last]


def _median_period_ns(t: np.ndarray) -> float:
    """Median spacing of sorted timestamps [ns]; 0 with fewer than two."""
    return float(np.median(_after(t[1:], t[:-1]))) if t.size > 1 else 0.0


def _interpolate(ts: np.ndarray, vs: np.ndarray, t: np.ndarray, tol_ns: float,
                 edge_ns: float) -> np.ndarray:
    """Linear interpolation of (ts, vs) at t, NaN across gaps > tol_ns or beyond edge_ns."""
    if t.size == 1 and ts.size > 1:
        one = _interpolate_one(ts, vs, int(t[0]), tol_ns)
        if one is not None:
            return one
    out = np.full((t.size, vs.shape[1]), np.nan)
    if ts.size == 0 or t.size == 0:
        return out
    hi = np.searchsorted(ts, t, side="left")  # ts[hi-1] < t <= ts[hi]
    exact = (hi < ts.size) & (ts[np.minimum(hi, ts.size - 1)] == t)
    out[exact] = vs[hi[exact]]
    inside = ~exact & (hi > 0) & (hi < ts.size)
    lo_i, hi_i = hi[inside] - 1, hi[inside]
    # differences of the int64 stamps, then floats: exact, and no overflow however far apart
    width = _after(ts[hi_i], ts[lo_i])
    w = (_after(t[inside], ts[lo_i]) / width)[:, None]
    with np.errstate(over="ignore", invalid="ignore"):  # inf readings give inf or NaN: missing
        values = vs[lo_i] + w * (vs[hi_i] - vs[lo_i])
    values[width > tol_ns] = np.nan
    out[inside] = values
    # just outside the span (clock offsets between sensors): hold the end reading
    before = ~exact & (hi == 0)
    before[before] = _after(ts[:1], t[before]) <= edge_ns
    after = ~exact & (hi == ts.size)
    after[after] = _after(t[after], ts[-1:]) <= edge_ns
    out[before] = vs[0]
    out[after] = vs[-1]
    return out


def _interpolate_one(ts: np.ndarray, vs: np.ndarray, t: int, tol_ns: float) -> np.ndarray | None:
    """:func:`_interpolate` at one time t [ns] inside the span of ts (a live stream's usual call,
    one sample at a time), with Python's integers and floats: the same operations on the same
    doubles, a seventh of the time (docs/performance.md, "Online decomposition"). None where t
    lies outside the span: the general case decides."""
    hi = int(np.searchsorted(ts, t))
    if hi == 0 or hi == ts.size:
        return None
    right = int(ts[hi])
    if right == t:
        return vs[hi:hi + 1].copy()
    left = int(ts[hi - 1])
    width = float(right - left)          # exact integers, then rounded once: as _after does
    if width > tol_ns:
        return np.full((1, vs.shape[1]), np.nan)
    w = float(t - left) / width
    with np.errstate(over="ignore", invalid="ignore"):
        return (vs[hi - 1] + w * (vs[hi] - vs[hi - 1]))[None]
