"""`ifdt stream`: a live source decomposed sample by sample into a results file and a live server.

Three threads: the reader takes what the source sends, checks it (messages.py), aligns it
(online.OnlineAligner) and queues the samples; the solver decomposes them in order
(online.OnlineDecomposer), hands the rows to the live Foxglove server (foxglove_live.py, in
batches LIVE_S apart) and to the results file (outputs.py), a row group or chunk at least every
FLUSH_S; the caller's thread shows the status and takes Ctrl-C. The queue is bounded: where more than
max_behind samples wait for the solver, the next ones are queued as ``dropped`` (written with
their forces, not decomposed), so the stream never falls silently behind and its memory does
not grow; beyond HARD_FACTOR times that, the reader waits.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from itertools import groupby
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..align import PERIOD_WINDOW
from ..errors import OutputError
from ..io.mcap_results import is_mcap_output
from ..layout import layout_to_yaml
from ..methods import get_method
from ..model import Decomposition, Stream
from ..online import OnlineDecomposer, Step
from ..pipeline import recorded_options, wrench_settings
from ..results import Provenance, result_batch
from . import Source, open_source
from .foxglove_live import FoxgloveLive
from .messages import BadMessage
from .outputs import StreamFile, check_stream_output, stream_file
from .status import Stats

#: a row group reaches the file at least this often [s]: a killed stream loses at most this much
FLUSH_S = 1.0
#: rows go to the live server in batches this far apart [s]: encoding a batch costs nearly as much for
#: one sample as for twenty (docs/performance.md, "Online decomposition"), a display refreshes at 60 Hz
LIVE_S = 0.02
#: samples waiting for the solver at most (default of --max-behind); the batch aligner's first
#: samples come at once (align.PERIOD_WINDOW of them), so it holds more
MAX_BEHIND = 8192
#: the queue holds at most this many times max_behind samples (the dropped ones too)
HARD_FACTOR = 4
#: samples decomposed in one call at most, where the solver is behind (the results are those of
#: one at a time; the first of them waits for the others)
TAKE = 256
#: how long a thread waits for the next thing before it looks whether to stop [s]
POLL_S = 0.05


@dataclass
class StreamPlan:
    """What to stream: the source spec, the layout, the output (None: none), the method and its
    options, rate_hz as for decompose, period_window the readings per pad the aligner measures
    the pads' periods on before its first sample (online.OnlineAligner), duration_s / idle_s the ends besides the input's own
    (None: none; idle counts from the first message), max_behind as above, on_ready called with the source once it listens, on_bad
    with each bad message (for a rate-limited report)."""

    source: str
    layout: Any
    output: Path | None = None
    foxglove: str | None = None
    length_m: float | None = None
    method: str = "ifdt"
    options: dict[str, Any] = field(default_factory=dict)
    rate_hz: float | None = None
    period_window: int = PERIOD_WINDOW
    duration_s: float | None = None
    idle_s: float | None = None
    max_behind: int = MAX_BEHIND
    on_ready: Callable[[Source], None] | None = None
    on_bad: Callable[[BadMessage], None] | None = None
    on_serving: Callable[[FoxgloveLive], None] | None = None


class _Sample:
    """A sample queued: t_ns [ns], forces (N, d) [N], torques (N, 3) [N m] or None, arrival [s,
    perf_counter] of the reading that completed it, whether to decompose it, and whether the
    aligner held it while it measured the pads' periods (the first samples of a stream, which
    come at once)."""

    __slots__ = ("t_ns", "forces", "torques", "arrival", "solve", "held")

    def __init__(self, t_ns: int, forces: np.ndarray, torques: np.ndarray | None, arrival: float, solve: bool,
                 held: bool):
        self.t_ns, self.forces, self.torques = t_ns, forces, torques
        self.arrival, self.solve, self.held = arrival, solve, held


_END = None


class StreamRun:
    """One `ifdt stream` run (see the module's description): :meth:`run` until the input ends,
    the duration passes, or :meth:`stop` (Ctrl-C)."""

    def __init__(self, plan: StreamPlan):
        self.plan = plan
        self.decomposer = OnlineDecomposer(plan.layout, plan.method, plan.rate_hz, options=plan.options,
                                           period_window=plan.period_window, length_m=plan.length_m)
        self.layout = self.decomposer.layout
        self.stats = Stats()
        self._queue: queue.Queue = queue.Queue(maxsize=HARD_FACTOR * max(plan.max_behind, 1))
        self._pending = 0              # samples queued to be decomposed
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._errors: list[BaseException] = []
        self._first = True             # no sample has come out of the aligner yet
        self._solved = threading.Event()    # the solver has written its last sample (or failed)
        self._held_left = 0            # samples the aligner held at the start, not yet decomposed
        self._readings: list[tuple[int, int, tuple[float, ...]]] = []   # for the outputs that show them
        self._keep_readings = False
        self.ended = ""

    @property
    def behind(self) -> int:
        """Samples queued, not yet decomposed or written."""
        return self._queue.qsize()

    def stop(self, why: str = "stopped") -> None:
        """End the stream: the source is closed, the samples received so far are decomposed and written."""
        if not self._stop.is_set():
            self.ended = self.ended or why
        self._stop.set()

    def run(self, wait: Callable[[StreamRun], None] | None = None) -> Stats:
        """Open the source and the output, stream until the end, finish the file. wait(run) is
        called repeatedly on this thread while the stream runs (the status line; Ctrl-C lands
        there); its KeyboardInterrupt stops the stream, which still finishes its file."""
        plan = self.plan
        self._refuse_replacing_the_layout()
        if plan.output is not None:
            check_stream_output(plan.output)
        live = FoxgloveLive(plan.foxglove, self.layout) if plan.foxglove is not None else None
        self._keep_readings = live is not None or (plan.output is not None and is_mcap_output(plan.output))
        with ExitStack() as stack:
            if live is not None:
                live.start()
                stack.callback(live.close)
                if plan.on_serving is not None:
                    plan.on_serving(live)
            source = open_source(plan.source, self.layout)
            stack.callback(source.close)
            if plan.on_ready is not None:
                plan.on_ready(source)
            sink = None
            if plan.output is not None:
                sink = stack.enter_context(stream_file(plan.output, self._provenance(), self.layout,
                                                       self.decomposer.chunk))
            self._stream(source, sink, live, wait)
            if self._errors:        # inside: a file the stream failed to finish is not left behind
                raise self._errors[0]
            if sink is not None:
                sink.close()
        return self.stats

    def _refuse_replacing_the_layout(self) -> None:
        layout, output = self.plan.layout, self.plan.output
        if output is not None and isinstance(layout, (str, Path)) and Path(layout).is_file() and Path(output).exists() \
                and Path(output).samefile(layout):
            raise OutputError("the result would replace the layout this stream reads", source=str(output),
                              fix="give -o a new .parquet name.")

    def _provenance(self) -> Provenance:
        plan = self.plan
        settings = {"method": self.decomposer.method,
                    "options": recorded_options(self.decomposer.method, self.decomposer.options),
                    "rate_hz": plan.rate_hz, "layout": self.layout.source, "stream": plan.source,
                    "period_window": plan.period_window, **wrench_settings(self.layout, plan.length_m)}
        return Provenance(layout_yaml=layout_to_yaml(self.layout), settings=settings,
                          source=Path("stdin" if plan.source == "-" else plan.source))

    def _stream(self, source: Source, sink: StreamFile | None, live: FoxgloveLive | None, wait) -> None:
        reader = threading.Thread(target=self._guarded, args=(self._read, source), name="ifdt-stream-reader",
                                  daemon=True)
        solver = threading.Thread(target=self._guarded, args=(self._solve, sink, live), name="ifdt-stream-solver",
                                  daemon=True)
        reader.start()
        solver.start()
        # an Event, not Thread.join: a join that Ctrl-C interrupts may leave the thread looking ended
        try:
            while not self._solved.wait(POLL_S):
                if wait is not None:
                    wait(self)
        except KeyboardInterrupt:
            self.stop("interrupted")
            while not self._solved.wait(POLL_S):
                pass
        reader.join(1.0)

    def _guarded(self, work, *args) -> None:
        try:
            work(*args)
        except BaseException as err:     # shown by run() on the caller's thread
            self._errors.append(err)
            self.stop("failed")
            self._queue_end()

    # --- reader ---------------------------------------------------------------------------------
    def _read(self, source: Source) -> None:
        plan = self.plan
        aligner = self.decomposer.aligner
        last: dict[int, int] = {}
        pads = {p.id: p for p in self.layout.pads}
        start = time.monotonic()
        heard: float | None = None      # when something last came
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if plan.duration_s is not None and now - start >= plan.duration_s:
                    self.ended = self.ended or f"{plan.duration_s:g} s passed"
                    break
                if plan.idle_s is not None and heard is not None and now - heard >= plan.idle_s:
                    self.ended = self.ended or f"nothing came for {plan.idle_s:g} s"
                    break
                try:
                    items = source.read(POLL_S)
                except EOFError:
                    self.ended = self.ended or "end of input"
                    break
                if items:
                    heard = time.monotonic()
                block = []
                for item in items:
                    if isinstance(item, BadMessage):
                        self._bad(item)
                        continue
                    self.stats.readings += 1
                    if item.pad not in pads:
                        self._bad(BadMessage("unknown pad", f"pad {item.pad} is not in the layout "
                                                            f"({', '.join(map(str, self.layout.pad_ids))})"))
                        continue
                    pad = pads[item.pad]
                    if pad.reads_torque and len(item.values) < 6:
                        self._bad(BadMessage("no torque", no_torque(pad)))
                        continue
                    if item.t_ns < last.get(item.pad, item.t_ns):
                        self._bad(BadMessage("backwards", f"pad {item.pad} at {item.t_ns} ns after a reading at "
                                                          f"{last[item.pad]} ns"))
                        continue
                    last[item.pad] = item.t_ns
                    values = item.values if pad.reads_torque else item.values[:3]
                    block.append((item.pad, item.t_ns, values))
                    arrival = item.arrival      # (a bad message after it has none)
                if block:   # aligned together: the same samples as one by one, for less work
                    if self._keep_readings:
                        with self._lock:
                            self._readings += block
                    self._enqueue(*aligner.push_block(block), arrival)
            if self.ended != "failed":       # stopped or ended: the samples received so far are kept
                self._enqueue(*aligner.finish(), time.perf_counter())
        finally:
            self._queue_end()

    def _bad(self, bad: BadMessage) -> None:
        self.stats.bad[bad.kind] = self.stats.bad.get(bad.kind, 0) + 1
        if self.plan.on_bad is not None:
            self.plan.on_bad(bad)

    def _enqueue(self, t_ns: np.ndarray, forces: np.ndarray, torques: np.ndarray | None, arrival: float) -> None:
        held = self._first and len(t_ns) > 0
        self._first = self._first and not held
        if held:
            with self._lock:
                self._held_left = len(t_ns)
        for k, (t, f) in enumerate(zip(t_ns, forces)):
            with self._lock:
                solve = self._pending < self.plan.max_behind
                self._pending += solve
            self._queue.put(_Sample(int(t), f, None if torques is None else torques[k], arrival, solve, held))

    def _queue_end(self) -> None:
        self._queue.put(_END)

    # --- solver and writer ----------------------------------------------------------------------
    def _take(self) -> list:
        """The samples queued, at least one (waiting up to POLL_S, else none) and at most TAKE;
        _END last where the input has ended."""
        try:
            items = [self._queue.get(timeout=POLL_S)]
        except queue.Empty:
            return []
        while items[-1] is not _END and len(items) < TAKE:
            try:
                items.append(self._queue.get_nowait())
            except queue.Empty:
                break
        return items

    def _solve(self, sink: StreamFile | None, live: FoxgloveLive | None) -> None:
        try:
            self._solve_all(sink, live)
        finally:
            self._solved.set()

    def _solve_all(self, sink: StreamFile | None, live: FoxgloveLive | None) -> None:
        held: list[Step] = []          # rows for the file
        shown: list[Step] = []         # rows for the live server
        held_readings: list[tuple[int, int, tuple[float, ...]]] = []
        shown_readings: list[tuple[int, int, tuple[float, ...]]] = []
        flushed = published = time.monotonic()
        ended = written = False
        while not ended:
            items = self._take()
            ended = bool(items) and items[-1] is _END
            for solve, group in groupby(items[:-1] if ended else items, key=lambda item: item.solve):
                run = list(group)
                steps = self._decomposed(run) if solve else [self._dropped(s) for s in run]
                for step in steps:
                    self.stats.add(step.decomposition)
                self.stats.latencies([time.perf_counter() - s.arrival for s in run], [s.held for s in run])
                shown += steps if live is not None else []
                held += steps if sink is not None else []
            if self._keep_readings:
                with self._lock:
                    taken, self._readings = self._readings, []
                shown_readings += taken if live is not None else []
                held_readings += taken if sink is not None else []
            now = time.monotonic()
            if live is not None and (ended or now - published >= LIVE_S):
                live.readings(by_pad(shown_readings, self.layout.pad_ids))
                if shown:
                    live.publish(self._rows(shown))
                shown, shown_readings, published = [], [], now
            if sink is not None and held and (ended or (now - flushed >= FLUSH_S and (written or self._first_chunk(held)))):
                sink.readings(by_pad(held_readings, self.layout.pad_ids))
                sink.write(self._rows(held))
                sink.flush()
                held, held_readings, flushed, written = [], [], time.monotonic(), True

    def _decomposed(self, run: list[_Sample]) -> list[Step]:
        if len(run) == 1:   # the usual call of a stream that keeps up: views, not stacks
            forces, torques = run[0].forces[None], None if run[0].torques is None else run[0].torques[None]
        else:
            forces = np.stack([s.forces for s in run])
            torques = None if run[0].torques is None else np.stack([s.torques for s in run])
        steps = self.decomposer.decompose(np.array([s.t_ns for s in run], dtype=np.int64), forces, torques)
        with self._lock:
            self._pending -= len(run)
            self._held_left = max(self._held_left - sum(s.held for s in run), 0)
        return steps

    def _dropped(self, sample: _Sample) -> Step:
        with self._lock:
            self._held_left = max(self._held_left - sample.held, 0)
        return self.decomposer.drop(sample.forces, sample.t_ns, sample.torques)

    def _first_chunk(self, held: list[Step]) -> bool:
        """Whether the first rows may go to the file: once the first chunk is decomposed, or the
        samples the aligner held at the start are (an MCAP file's arrows take their scale from its
        first rows, as decompose's from its first chunk)."""
        with self._lock:
            left = self._held_left
        return left == 0 or sum(s.n_samples for s in held) >= (self.decomposer.chunk or 1)

    def _rows(self, steps: list[Step]):
        """The result rows of consecutive steps, as one record batch."""
        # the solver may add in-memory diagnostics (nodes) a dropped or missing sample lacks: the
        # file holds the declared columns, which every decomposition has
        common = set.intersection(*(set(s.decomposition.diagnostics) for s in steps))
        result = Decomposition.concatenate([replace(s.decomposition, diagnostics={
            k: v for k, v in s.decomposition.diagnostics.items() if k in common}) for s in steps])
        t_ns = np.concatenate([s.t_ns for s in steps])
        if self.stats.first_ns is None:
            self.stats.first_ns = int(t_ns[0])
        return result_batch(result, t_ns, self.layout.pad_ids, self.layout.contact_positions,
                            first_sample=int(steps[0].sample[0]), first_ns=self.stats.first_ns)


def by_pad(readings: list[tuple[int, int, tuple[float, ...]]], pad_ids: list[int]) -> dict[int, Stream]:
    """Readings (pad, t_ns, values) as they came, by pad id in time order: t_ns (n,) [ns], values (n, 3 or 6)."""
    out = {}
    for pad in pad_ids:
        mine = [(t, v) for p, t, v in readings if p == pad]
        if mine:
            out[pad] = Stream(np.array([t for t, _ in mine], dtype=np.int64), np.array([v for _, v in mine], dtype=float))
    return out


def no_torque(pad) -> str:
    """What a reading without a torque of a pad that needs one lacks, and the fix."""
    return (f"pad {pad.id} ({pad.contact} contact) needs a torque: send tx, ty, tz [N m] (or a torque object "
            f"x, y, z) with its force, or make it a point contact in the layout")


def stream(plan: StreamPlan, wait: Callable[[StreamRun], None] | None = None) -> tuple[StreamRun, Stats]:
    """Run a stream to its end (see StreamRun.run); IfdtError for a bad source, layout or output."""
    get_method(plan.method)
    run = StreamRun(plan)
    return run, run.run(wait)

