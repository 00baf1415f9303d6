"""What a reader hands on: one stream of raw readings per pad, each on the log's own clock."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..layout import Layout


@dataclass(frozen=True)
class Stream:
    """One pad's readings as recorded.

    t_ns: (n,) int64, the log's own clock [ns] (MCAP log_time, or the CSV time column), in the
    order the log holds them. values: (n, 3) float64 raw readings [N, pad frame or object frame
    as the layout says]; a pad with two columns gets z = 0.
    """

    t_ns: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)
        v = np.asarray(self.values, dtype=np.float64).reshape(-1, 3)
        if v.shape[0] != t.shape[0]:
            raise ValueError(f"{t.shape[0]} timestamps but {v.shape[0]} readings")
        # frozen: assign through object so the arrays are normalised once, here
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(self, "values", v)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class LogStreams:
    """Everything read from one log: a stream per layout pad, by pad id.

    damage: a sentence saying where reading stopped when the file is damaged (e.g. a truncated
    MCAP), None when the file was read to its end.
    """

    source: Path
    streams: dict[int, Stream]
    damage: str | None = None


@dataclass(frozen=True)
class StreamInfo:
    """Summary of one MCAP topic or one CSV pad/column group, for `ifdt info`.

    first_ns, last_ns: [ns, log clock], None without messages; rate_hz: mean rate [Hz], None
    with fewer than two messages. columns: the CSV columns of a wide CSV's column group.
    """

    name: str
    kind: str
    count: int
    first_ns: int | None
    last_ns: int | None
    columns: tuple[str, ...] = ()

    @property
    def rate_hz(self) -> float | None:
        if self.count < 2 or self.first_ns is None or self.last_ns is None:
            return None
        if self.last_ns == self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass(frozen=True)
class LogInfo:
    """What a log holds: its format, its streams and its time span.

    duration_s: last minus first timestamp over all streams [s]; notes: extra facts (embedded
    layout, metadata records, damage).
    """

    source: Path
    format: str
    streams: tuple[StreamInfo, ...]
    notes: tuple[str, ...] = ()
    damage: str | None = None

    @property
    def duration_s(self) -> float:
        firsts = [s.first_ns for s in self.streams if s.first_ns is not None]
        lasts = [s.last_ns for s in self.streams if s.last_ns is not None]
        return (max(lasts) - min(firsts)) * 1e-9 if firsts else 0.0

    def unused_by(self, layout: Layout) -> list[str]:
        """What no pad of the layout reads: MCAP topics, wide-CSV columns or long-CSV pads.

        Reading such a log is fine (a log may carry other topics and columns), but a pad missing
        from the layout would change the decomposition, so `ifdt info` names them.
        """
        if self.format == "MCAP":
            topics = {p.topic for p in layout.pads}
            return [s.name for s in self.streams if s.name not in topics]
        if self.format.startswith("CSV long"):
            pads = {f"pad {p.id}" for p in layout.pads}
            return [s.name for s in self.streams if s.name not in pads]
        columns = {c for p in layout.pads for c in p.columns}
        return [c for s in self.streams for c in s.columns if c not in columns]

    def lines(self) -> list[str]:
        """A plain-text table, one line per stream."""
        out = [f"{self.source.name}: {self.format}, {len(self.streams)} streams, "
               f"duration {self.duration_s:.3f} s"]
        width = max([len(s.name) for s in self.streams] + [6])
        kind_width = max([len(s.kind) for s in self.streams] + [4])
        out.append(f"  {'stream':<{width}}  {'kind':<{kind_width}}  {'count':>7}  "
                   f"{'first t_ns':>20}  {'last t_ns':>20}  {'rate Hz':>8}")
        for s in self.streams:
            first = "-" if s.first_ns is None else str(s.first_ns)
            last = "-" if s.last_ns is None else str(s.last_ns)
            rate = "-" if s.rate_hz is None else f"{s.rate_hz:.2f}"
            out.append(f"  {s.name:<{width}}  {s.kind:<{kind_width}}  {s.count:>7}  "
                       f"{first:>20}  {last:>20}  {rate:>8}")
        out.extend(f"  {note}" for note in self.notes)
        if self.damage:
            out.append(f"  damaged: {self.damage}")
        return out

    def text(self) -> str:
        """:meth:`lines` as one string."""
        return "\n".join(self.lines())


def sidecar_layout_path(path: str | Path) -> Path:
    """Where a log's sidecar layout lives: ``trial3.layout.yaml`` beside ``trial3.csv``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.layout.yaml")
