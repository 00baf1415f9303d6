"""Online decomposition: readings in one at a time, results out as the samples complete.

:class:`OnlineAligner` puts single readings of the pads onto one clock, exactly as the batch
aligner (align.StreamAligner) does for a log, and maps them to the object frame.
:class:`OnlineDecomposer` decomposes each aligned sample as it comes, carrying the solver's state
(warm start, certificates, basins) from sample to sample, so that its results are those of
`ifdt decompose` on the same readings (docs/online.md says where they may differ):

>>> online = OnlineDecomposer("dyad-120-60-120-60")                      # doctest: +SKIP
>>> for step in online.push(1, t_ns, [0.1, 2.0, 0.0]):                    # doctest: +SKIP
...     print(step.decomposition.status)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .align import PERIOD_WINDOW, StreamAligner
from .errors import InputError
from .layout import Layout, load_layout
from .methods import decompose, get_method
from .methods.base import Carry
from .model import Decomposition, Status, Stream

if TYPE_CHECKING:
    from .pipeline import Samples


@dataclass(frozen=True)
class Step:
    """Decomposed samples: sample (S,) their indices in the stream (0-based), t_ns (S,) their
    times [ns, the readings' clock], decomposition of S samples (forces [N, object frame])."""

    sample: np.ndarray
    t_ns: np.ndarray
    decomposition: Decomposition

    @property
    def n_samples(self) -> int:
        return int(self.t_ns.size)


def as_layout(layout: str | Path | Layout) -> Layout:
    """A Layout from a preset name, a YAML path or a Layout."""
    return layout if isinstance(layout, Layout) else load_layout(layout)


class OnlineAligner:
    """Single readings of a layout's pads onto one clock, in the object frame.

    rate_hz, max_gap_s: as for `ifdt decompose --rate` (align.align_streams). Like the batch
    aligner, it emits nothing until every pad has sent period_window readings (default
    align.PERIOD_WINDOW, the batch's: the gap tolerance is five of their median periods), then
    each sample as soon as every pad has two readings after it; :meth:`finish` returns the rest
    at the end. A smaller period_window starts sooner; its samples differ from the batch's only
    where a gap or the end of a pad's readings lies near the tolerance (docs/online.md).
    """

    def __init__(self, layout: str | Path | Layout, rate_hz: float | None = None, max_gap_s: float | None = None,
                 source: str = "stream", period_window: int = PERIOD_WINDOW):
        self.layout = as_layout(layout)
        self._pads = {p.id: p for p in self.layout.pads}
        self._width = 6 if self.layout.reads_torques else 3
        self._aligner = StreamAligner(self.layout.pad_ids, rate_hz, max_gap_s, source, period_window, self._width)
        self.source = source

    def width(self, pad_id: int) -> int:
        """Values a reading of this pad has: 6 where its contact model transmits a torque (fx,
        fy, fz [N], tx, ty, tz [N m]), else 3 (a force; 2 in a planar layout, z = 0)."""
        return 6 if self._pads[int(pad_id)].reads_torque else 3

    def push(self, pad_id: int, t_ns: int, reading: Iterable[float]) -> Samples:
        """Add one reading [N, N m, the pad's frame] of pad_id at t_ns [ns]; returns the samples
        it completed: t_ns (S,), forces (S, N, d) [N, object frame], NaN where a pad had none,
        and torques (S, N, 3) [N m, object frame] where the layout's contacts transmit torques
        (else None). InputError for an unknown pad or a reading of the wrong size."""
        return self.push_block([(pad_id, t_ns, reading)])

    def _checked(self, pad_id: int, reading: Iterable[float]) -> np.ndarray:
        """A reading as the aligner's values (3, or 6 where some pad reads torques: a point pad's
        torque 0), NaN where saturated; InputError for an unknown pad or a wrong size."""
        pad = self._pads.get(int(pad_id))
        if pad is None:
            raise InputError(f"pad {pad_id} is not in the layout {self.layout.name}", source=self.source,
                             fix=f"send readings of the pads {', '.join(map(str, self.layout.pad_ids))}.")
        values = np.asarray(reading, dtype=float).reshape(-1)
        if values.size == 2:
            values = np.r_[values, 0.0]
        width = self.width(pad.id)
        if values.size == 6 and width == 3:     # a torque a point contact does not transmit
            values = values[:3]
        if values.size != width:
            what = "a force and a torque (fx, fy, fz [N], tx, ty, tz [N m])" if width == 6 else "a force (fx, fy, fz) [N]"
            raise InputError(f"pad {pad.id} sent {values.size} values", source=self.source,
                             fix=f"send {what} for pad {pad.id} (contact {pad.contact}).")
        if values.size < self._width:
            values = np.r_[values, 0.0, 0.0, 0.0]
        if pad.saturated(values):   # a saturated reading is unknown (as in a log): its samples are missing
            values = np.full(values.size, np.nan)
        return values

    def push_block(self, readings: list[tuple[int, int, Iterable[float]]]) -> Samples:
        """Several readings (pad_id, t_ns, reading) at once, each pad's in time order: the same
        samples as pushing them one by one (align.StreamAligner does not depend on how its
        readings are cut into blocks), for much less work per reading."""
        by_pad: dict[int, tuple[list[int], list[np.ndarray]]] = {}
        for pad_id, t_ns, reading in readings:
            values = self._checked(pad_id, reading)
            times, rows = by_pad.setdefault(int(pad_id), ([], []))
            times.append(int(t_ns))
            rows.append(values)
        block = {p: Stream(np.array(t, dtype=np.int64), np.array(v)) for p, (t, v) in by_pad.items()}
        return self._mapped(self._aligner.push(block))

    def finish(self) -> Samples:
        """No more readings: the samples still held."""
        return self._mapped(self._aligner.finish())

    def _mapped(self, aligned) -> Samples:
        if self.layout.reads_torques:
            return (aligned.t_ns, *self.layout.to_object_wrench(aligned.readings))
        return aligned.t_ns, self.layout.to_object_frame(aligned.readings), None


class OnlineDecomposer:
    """Decompose a live trial sample by sample.

    layout: a preset name, YAML path or Layout. method: a registered method (``ifdt``, ``vl``,
    ``yn``, ``two-finger``). rate_hz, max_gap_s, period_window: the alignment
    (:class:`OnlineAligner`).
    options: method options (as `decompose --solver/--mu`; the layout's come first). chunk: the
    solver starts cold every chunk samples, where `ifdt decompose` starts each of its chunks
    (pipeline.CHUNK, the default), so that both give the same results; 0: never after the first.
    length_m: the wrench metric's characteristic length L [m] where the layout's contacts
    transmit torques (as `decompose --length`), None for the layout's.

    :meth:`push` takes one reading of one pad and returns the samples it completed (a list of
    :class:`Step`, often empty); :meth:`step` decomposes one sample already aligned;
    :meth:`drop` records one without decomposing it (status ``dropped``).
    """

    def __init__(self, layout: str | Path | Layout, method: str = "ifdt", rate_hz: float | None = None,
                 max_gap_s: float | None = None, options: Mapping[str, Any] | None = None,
                 chunk: int | None = None, period_window: int = PERIOD_WINDOW, length_m: float | None = None):
        from .pipeline import CHUNK, method_options

        self.layout = as_layout(layout)
        chosen = get_method(method)
        self.method = chosen.name
        self.options = method_options(self.method, self.layout, options, strict=True)
        self.chunk = CHUNK if chunk is None else chunk
        self.length_m = length_m
        self.aligner = OnlineAligner(self.layout, rate_hz, max_gap_s, period_window=period_window)
        self.samples = 0
        self._positions = self.layout.contact_positions
        # where contacts transmit torques, the contact models and the wrench metric (as decompose's)
        self._contacts = self.layout.contacts(length_m) if self.layout.reads_torques else None
        self._carry = Carry(state=chosen.new_state())   # loads what the method needs now

    def push(self, pad_id: int, t_ns: int, reading: Iterable[float]) -> list[Step]:
        """One reading of one pad [N, N m, pad frame] at t_ns [ns]: the samples it completed, decomposed."""
        return self.decompose(*self.aligner.push(pad_id, t_ns, reading))

    def finish(self) -> list[Step]:
        """The end of the readings: the samples the aligner still held, decomposed."""
        return self.decompose(*self.aligner.finish())

    def step(self, forces: np.ndarray, t_ns: int = 0, torques: np.ndarray | None = None) -> Step:
        """Decompose the next sample: forces (N, d) [N, object frame] (NaN: missing), t_ns [ns],
        torques (N, 3) [N m, object frame] where the contacts transmit torques (None: none)."""
        tau = None if torques is None else np.asarray(torques, dtype=float)[None]
        return self.decompose(np.array([t_ns], dtype=np.int64), np.asarray(forces, dtype=float)[None], tau)[0]

    def decompose(self, t_ns: np.ndarray, forces: np.ndarray, torques: np.ndarray | None = None) -> list[Step]:
        """Decompose the next samples, t_ns (S,) [ns], forces (S, N, d) [N, object frame] and
        torques (S, N, 3) [N m, object frame] or None, in one call where they share a chunk: the
        results of one sample at a time, with less work per sample (a caller that fell behind
        catches up faster). One Step per chunk they touch."""
        steps = []
        k = 0
        while k < len(t_ns):
            self._next_chunk()
            size = len(t_ns) - k if not self.chunk else min(len(t_ns) - k, self.chunk - self.samples % self.chunk)
            tau = None if torques is None else torques[k:k + size]
            result = decompose(forces[k:k + size], self._positions, self.method, carry=self._carry, torques=tau,
                               contacts=self._contacts, **self.options)
            steps.append(self._step(t_ns[k:k + size], result))
            k += size
        return steps

    def drop(self, forces: np.ndarray, t_ns: int = 0, torques: np.ndarray | None = None) -> Step:
        """Record the next sample without decomposing it: status ``dropped``, the forces (and
        torques) kept, the parts NaN; the solver starts cold after it, as after a missing sample."""
        self._next_chunk()
        f = np.asarray(forces, dtype=float)[None]
        tau = None if torques is None else np.asarray(torques, dtype=float)[None]
        missing = decompose(np.full_like(f, np.nan), self._positions, self.method, carry=self._carry,
                            torques=None if tau is None else np.full_like(tau, np.nan), contacts=self._contacts,
                            **self.options)
        kept = {} if tau is None or missing.torques is None else {
            "torques": tau, "manipulating_torques": np.full_like(tau, np.nan)}
        dropped = replace(missing, forces=f, manipulating=np.full_like(f, np.nan),
                          status=np.array([Status.DROPPED], dtype=object), **kept)
        return self._step(np.array([t_ns], dtype=np.int64), dropped)

    def _next_chunk(self) -> None:
        if self.chunk and self.samples % self.chunk == 0:
            self._carry = Carry()

    def _step(self, t_ns: np.ndarray, result: Decomposition) -> Step:
        first = self.samples
        self.samples += len(t_ns)
        return Step(sample=np.arange(first, self.samples, dtype=np.int64), t_ns=np.asarray(t_ns, dtype=np.int64),
                    decomposition=result)
