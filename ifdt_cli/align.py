"""Per-pad streams onto one clock (docs/design.md, section 4).

Each pad's sensor has its own timestamps. The samples are the first pad's timestamps, or a
fixed rate over the span all pads cover; every pad is interpolated linearly onto them. A pad
has no reading at a sample (NaN) when the readings that bracket it are further apart than the
gap tolerance, or when the sample lies more than half a sample period outside its span.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import IfdtError
from .readers.streams import Stream

GAP_PERIODS = 5.0  # default gap tolerance, in median sample periods of the pad
#: a resampled clock may hold at most this many times the readings of the busiest pad: beyond
#: it a --rate is a typo (kHz for Hz) that adds no information and would exhaust the memory
MAX_UPSAMPLING = 100


@dataclass(frozen=True)
class Aligned:
    """Readings of N pads on S common samples.

    t_ns: (S,) int64 sample times on the log's clock [ns]. readings: (S, N, 3) float64 raw
    readings (not yet calibrated or rotated), NaN where a pad has no reading.
    """

    t_ns: np.ndarray
    readings: np.ndarray

    @property
    def missing(self) -> np.ndarray:
        """(S,) bool: some pad has no (finite) reading at the sample."""
        return ~np.all(np.isfinite(self.readings), axis=(1, 2))


def align_streams(streams: dict[int, Stream], pad_ids: list[int], rate_hz: float | None = None,
                  max_gap_s: float | None = None, source: str | None = None) -> Aligned:
    """Interpolate the streams of ``pad_ids`` onto one clock.

    streams: by pad id, each on the log's clock [ns], in any order (sorted here; of readings
    sharing a timestamp the last one is kept). rate_hz: resample at this rate [Hz] from the
    latest first timestamp to the earliest last one (the first pad's span if they do not
    overlap); None: the first pad's timestamps. max_gap_s: gap tolerance [s] for every pad;
    None: 5 x each pad's median sample period. source: the log, named in errors.
    """
    if not pad_ids:
        raise ValueError("align_streams needs at least one pad id")
    if max_gap_s is not None and not max_gap_s > 0:
        raise IfdtError(f"the gap tolerance must be positive, got {max_gap_s!r} s", source=source,
                        fix="give a gap tolerance > 0 seconds, or none for 5 sample periods.")
    clean = {p: _sorted_unique(streams[p]) for p in pad_ids}
    periods = {p: _median_period_ns(clean[p][0]) for p in pad_ids}
    t = _sample_clock(clean, pad_ids, rate_hz, source)
    fallback = _median_period_ns(t)
    readings = np.full((t.size, len(pad_ids), 3), np.nan)
    for k, p in enumerate(pad_ids):
        period = periods[p] if periods[p] > 0 else fallback
        tol = max_gap_s * 1e9 if max_gap_s is not None else GAP_PERIODS * period
        readings[:, k] = _interpolate(*clean[p], t, tol, period / 2)
    return Aligned(t_ns=t, readings=readings)


def _sorted_unique(stream: Stream) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps ascending, one reading per timestamp (the last one recorded)."""
    t, v = stream.t_ns, stream.values
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    last = np.ones(t.size, dtype=bool)
    last[:-1] = t[1:] != t[:-1]
    return t[last], v[last]


def _median_period_ns(t: np.ndarray) -> float:
    """Median spacing of sorted timestamps [ns]; 0 with fewer than two."""
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


def _sample_clock(clean: dict[int, tuple[np.ndarray, np.ndarray]], pad_ids: list[int],
                  rate_hz: float | None, source: str | None = None) -> np.ndarray:
    first_t = clean[pad_ids[0]][0]
    if rate_hz is None:
        return first_t.copy()
    if not rate_hz > 0 or not np.isfinite(rate_hz):
        raise IfdtError(f"the resampling rate must be a positive number, got {rate_hz!r} Hz",
                        source=source, fix="give --rate a rate in Hz, e.g. --rate 100.")
    spans = [(c[0][0], c[0][-1]) for c in clean.values() if c[0].size]
    start, end = max(s[0] for s in spans), min(s[1] for s in spans)
    if start > end:  # no common span: keep the first pad's, the others are marked missing there
        if not first_t.size:
            return np.empty(0, dtype=np.int64)
        start, end = first_t[0], first_t[-1]
    step = 1e9 / rate_hz
    count = int(np.floor((end - start) / step + 1e-9)) + 1
    readings = max(c[0].size for c in clean.values())
    if count > MAX_UPSAMPLING * max(readings, 1):
        span_s = (end - start) / 1e9
        raise IfdtError(f"--rate {rate_hz:g} Hz would make {count} samples of {span_s:g} s from at most "
                        f"{readings} readings per pad (more than {MAX_UPSAMPLING} times as many)",
                        source=source, fix=f"give a rate near the sensors' own, about "
                        f"{max(readings - 1, 1) / max(span_s, 1e-9):.3g} Hz, or leave --rate out.")
    # offsets from start in integers so large epoch stamps lose no precision
    return start + np.rint(np.arange(count) * step).astype(np.int64)


def _interpolate(ts: np.ndarray, vs: np.ndarray, t: np.ndarray, tol_ns: float,
                 edge_ns: float) -> np.ndarray:
    """Linear interpolation of (ts, vs) at t, NaN across gaps > tol_ns or beyond edge_ns."""
    out = np.full((t.size, 3), np.nan)
    if ts.size == 0 or t.size == 0:
        return out
    hi = np.searchsorted(ts, t, side="left")  # ts[hi-1] < t <= ts[hi]
    exact = (hi < ts.size) & (ts[np.minimum(hi, ts.size - 1)] == t)
    out[exact] = vs[hi[exact]]
    inside = ~exact & (hi > 0) & (hi < ts.size)
    lo_i, hi_i = hi[inside] - 1, hi[inside]
    # differences of int64 stamps are exact; convert only those to float
    width = (ts[hi_i] - ts[lo_i]).astype(np.float64)
    w = ((t[inside] - ts[lo_i]).astype(np.float64) / width)[:, None]
    with np.errstate(over="ignore", invalid="ignore"):  # inf readings give inf or NaN: missing
        values = vs[lo_i] + w * (vs[hi_i] - vs[lo_i])
    values[width > tol_ns] = np.nan
    out[inside] = values
    # just outside the span (clock offsets between sensors): hold the end reading
    before = ~exact & (hi == 0) & ((ts[0] - t) <= edge_ns)
    after = ~exact & (hi == ts.size) & ((t - ts[-1]) <= edge_ns)
    out[before] = vs[0]
    out[after] = vs[-1]
    return out
