"""What a stream has done so far, for its status line and its summary: counts and latencies.

Latency is from the arrival of the reading that completed a sample (or of the sample's last
reading where the end of the input completed it) to the sample decomposed, its row then handed
to the outputs [s]. The last WINDOW latencies give the status line's percentiles; histograms of
all of them, with bins HISTOGRAM_BINS per decade, the summary's (so memory does not grow with
the length of a stream): one over every sample, one without the first samples, which the
aligner holds until it has measured the pads' periods and then gives at once.
"""

from __future__ import annotations

import time
from bisect import bisect_left
from collections import deque

import numpy as np

from ..model import STATUSES, Decomposition
from .messages import BAD_KINDS

#: latencies the status line's percentiles are taken over
WINDOW = 4096
#: histogram of latencies: from 1e-7 s to 1e3 s, this many bins per decade (percentiles within ~5%)
HISTOGRAM_BINS = 50
_EDGES = np.logspace(-7, 3, 10 * HISTOGRAM_BINS + 1)
_EDGE_LIST = _EDGES.tolist()
#: up to this many samples at once, their counts and bins are taken in Python: a stream that keeps
#: up hands them over one at a time, where numpy's calls cost 40 us a sample (docs/performance.md,
#: "Online decomposition")
FEW = 8


class Stats:
    """Counts and latencies of one stream, updated by its threads, read by the status line."""

    def __init__(self) -> None:
        self.readings = 0
        self.samples = 0
        self.statuses: dict[str, int] = {}
        self.uncertified = 0
        self.bad: dict[str, int] = {}
        self.first_ns: int | None = None
        self.latest_max = 0.0
        self._recent: deque[float] = deque(maxlen=WINDOW)
        self._times: deque[float] = deque(maxlen=WINDOW)
        self._histogram = np.zeros(_EDGES.size + 1, dtype=np.int64)
        self._running = np.zeros(_EDGES.size + 1, dtype=np.int64)     # without the held samples
        self.started = time.monotonic()

    def add(self, d: Decomposition) -> None:
        """Decomposed (or dropped) samples."""
        self.samples += d.n_samples
        for status in d.status:
            self.statuses[str(status)] = self.statuses.get(str(status), 0) + 1
        certified = d.diagnostics.get("certified")
        if certified is None:
            return
        if d.n_samples <= FEW:
            self.uncertified += sum(1 for status, sure in zip(d.status, certified) if status == "ok" and not sure)
        else:
            self.uncertified += int(((d.status == "ok") & ~np.asarray(certified, dtype=bool)).sum())

    def latencies(self, seconds: list[float], held: list[bool]) -> None:
        """The latencies of samples decomposed [s]; held: whether each was held at the start."""
        now = time.monotonic()
        self._recent.extend(seconds)
        self._times.extend([now] * len(seconds))
        if len(seconds) <= FEW:     # Python's bisect: the bins np.searchsorted gives, without the arrays
            for value, was_held in zip(seconds, held):
                k = bisect_left(_EDGE_LIST, value)
                self._histogram[k] += 1
                if not was_held:
                    self._running[k] += 1
        else:
            bins = np.searchsorted(_EDGES, seconds)
            self._histogram += np.bincount(bins, minlength=self._histogram.size)
            self._running += np.bincount(bins[~np.asarray(held, dtype=bool)], minlength=self._running.size)
        self.latest_max = max(self.latest_max, max(seconds, default=0.0))

    def rate(self) -> float:
        """Samples per second over the last second."""
        now = time.monotonic()
        return float(sum(1 for t in self._times if now - t <= 1.0))

    def recent_percentiles(self) -> tuple[float, float]:
        """p50 and p99 latency of the last WINDOW samples [s] (NaN before any)."""
        if not self._recent:
            return float("nan"), float("nan")
        p50, p99 = np.percentile(np.fromiter(self._recent, float), [50, 99])
        return float(p50), float(p99)

    def percentile(self, q: float, after_start: bool = False) -> float:
        """The q-th percentile latency of all samples, or of those after the start [s], from the
        histogram (a bin's upper edge)."""
        histogram = self._running if after_start else self._histogram
        total = int(histogram.sum())
        if total == 0:
            return float("nan")
        k = int(np.searchsorted(np.cumsum(histogram), q / 100 * total))
        return float(_EDGES[min(k, _EDGES.size - 1)])

    def ordered_statuses(self) -> dict[str, int]:
        return {s: self.statuses[s] for s in STATUSES if s in self.statuses}

    def line(self, behind: int) -> str:
        """The live status line."""
        p50, p99 = self.recent_percentiles()
        bad = sum(self.bad.values())
        return (f"{self.samples} samples, {self.rate():.0f}/s, latency p50 {p50 * 1e3:.2f} ms p99 {p99 * 1e3:.2f} ms, "
                f"{behind} behind, {self.statuses.get('dropped', 0)} dropped, {self.uncertified} uncertified"
                + (f", {bad} bad messages" if bad else ""))

    def summary(self) -> dict:
        """The figures of the whole stream, for the final report (JSON-ready)."""
        return {"readings": self.readings, "samples": self.samples, "statuses": self.ordered_statuses(),
                "uncertified": self.uncertified, "dropped": self.statuses.get("dropped", 0),
                "bad_messages": {k: self.bad[k] for k in BAD_KINDS if k in self.bad},
                "latency_ms": {"p50": self.percentile(50) * 1e3, "p99": self.percentile(99) * 1e3,
                               "max": self.latest_max * 1e3},
                "latency_after_start_ms": {"samples": int(self._running.sum()),
                                           "p50": self.percentile(50, True) * 1e3,
                                           "p99": self.percentile(99, True) * 1e3},
                "seconds": time.monotonic() - self.started}


class BadReport:
    """Bad messages reported one line each, at most one line per kind every interval_s; the ones
    left out are counted in the next line of their kind."""

    def __init__(self, say, interval_s: float = 1.0):
        self._say = say
        self._interval = interval_s
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def __call__(self, bad) -> None:
        now = time.monotonic()
        if now - self._last.get(bad.kind, -np.inf) < self._interval:
            self._held[bad.kind] = self._held.get(bad.kind, 0) + 1
            return
        self._last[bad.kind] = now
        more = self._held.pop(bad.kind, 0)
        self._say(f"bad message ({bad.kind}): {bad.detail}" + (f" (and {more} more since)" if more else ""))
