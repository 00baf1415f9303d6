"""From a log file to results: read -> align -> map to the object frame -> decompose -> write.

:func:`process_log` is the one path that decomposes a log into its results file, for the CLI,
the process pool, Dask and the scripts alike. It streams: blocks of readings are aligned as
they are read, decomposed CHUNK samples at a time and written row group by row group, so its
memory does not grow with the length of the log. The chunks are cut at the same samples
whatever the size of the blocks read (sample 0, CHUNK, 2 CHUNK, ...), and each starts cold as
:func:`decompose_trial` does in memory: the results do not depend on how the log was read, nor
on how many chunks run at once (``RunPlan.threads``, for methods whose work releases the GIL).

>>> summary = process_log("sample_logs/dyad.mcap", RunPlan(method="vl"))    # doctest: +SKIP
>>> trial = load_trial("sample_logs/dyad.mcap")                            # doctest: +SKIP
>>> result = decompose_trial(trial, "ifdt")                                # doctest: +SKIP
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .align import Aligned, StreamAligner
from .errors import InputError, MethodError, OutputError
from .foxglove_scene import WORLD_FRAME, require_foxglove
from .io import BLOCK_READINGS, LogReader, open_log, resolve_layout, sidecar_layout_path
from .io.mcap_results import is_mcap_output, mcap_result_file
from .layout import Layout, layout_to_yaml
from .limits import MAX_CHUNK_BYTES
from .methods import decompose, get_method
from .model import Decomposition, Stream, Trial, count_statuses
from .results import (
    Provenance,
    check_output,
    frame_of,
    result_batch,
    result_file,
)

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

#: samples per call to a method: the unit of progress reports, and where warm starts restart
CHUNK = 2000
Progress = Callable[[int], None]
#: samples on one clock: t_ns (S,) [ns], forces (S, N, d) [N], torques (S, N, 3) [N m] or None
Samples = tuple[np.ndarray, np.ndarray, "np.ndarray | None"]


@dataclass(frozen=True)
class RunPlan:
    """What to do with every log of a run.

    method: a registered method name; layout: a preset name, YAML path or Layout, None for the
    log's own (embedded, else sidecar); options: method option overrides by name (None = unset);
    rate_hz: resample at this rate [Hz], None for the first pad's clock; output_dir: where
    results go, None for beside each log; block_readings: readings read per block (memory);
    max_chunk_bytes: the largest MCAP chunk decompressed [bytes, uncompressed] (memory);
    threads: chunks of a log decomposed at once, in threads of the process that runs it, where
    the method allows it (:meth:`Method.concurrent`); the results are the same for any number
    (the CLI sets it for local runs, 1 on a Dask cluster, whose workers have threads of their own);
    length_m: the wrench metric's characteristic length L [m] for layouts whose contacts transmit
    torques, None for the layout's (docs/design.md, section 10).
    mcap: results files named `.ifdt.mcap` by default (the suffix of a given output decides the
    format: docs/foxglove.md); parent_frame: the frame an MCAP result places `object` in.
    """

    method: str = "ifdt"
    layout: str | Path | Layout | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    rate_hz: float | None = None
    output_dir: Path | None = None
    block_readings: int = BLOCK_READINGS
    max_chunk_bytes: int = MAX_CHUNK_BYTES
    threads: int = 1
    length_m: float | None = None
    mcap: bool = False
    parent_frame: str = WORLD_FRAME

    @property
    def suffix(self) -> str:
        """What a results file's name ends with: `.ifdt.parquet`, or `.ifdt.mcap` (mcap)."""
        return ".ifdt.mcap" if self.mcap else ".ifdt.parquet"

    def output_for(self, log: str | Path) -> Path:
        """The results file of a log: `<stem>.ifdt.parquet` (or .mcap) beside it or in output_dir."""
        return default_output(Path(log), self.suffix, folder=self.output_dir)

    def outputs_for(self, logs: list[Path]) -> list[Path]:
        """The results files of several logs: `<stem>.ifdt.parquet`, except where two logs would
        share one (trial.csv and trial.mcap, or a/trial.csv and b/trial.csv into one folder):
        those keep their suffix, `trial.csv.ifdt.parquet`, so nothing overwrites anything."""
        plain = [self.output_for(log).resolve() for log in logs]
        shared = {path for path in plain if plain.count(path) > 1}
        return [(self.output_dir or Path(log).parent) / f"{Path(log).name}{self.suffix}" if path in shared
                else self.output_for(log) for log, path in zip(logs, plain)]


@dataclass
class TrialStream:
    """A log being read as a trial: samples on one clock in the object frame, chunk by chunk.

    :meth:`chunks` yields (t_ns (S,) int64 [ns, log clock], forces (S, N, d) [N, object frame],
    NaN where a pad had no reading, torques (S, N, 3) [N m, object frame] where the layout's
    contacts transmit torques, else None); damage is known once they have all been read.
    """

    source: Path
    layout: Layout
    layout_origin: str
    rate_hz: float | None
    reader: LogReader
    block_readings: int = BLOCK_READINGS
    #: told of every block of raw readings (by pad id, as read) before it is aligned
    on_block: Callable[[dict[int, Stream]], None] | None = None

    @property
    def damage(self) -> str | None:
        return self.reader.damage

    def expected_samples(self) -> int | None:
        """The samples the trial will have, where the log's index tells (the first pad's
        readings on its own clock); None otherwise."""
        counts = self.reader.counts(self.layout) if self.rate_hz is None else None
        return counts[self.layout.pad_ids[0]] if counts else None

    def chunks(self) -> Iterator[Samples]:
        pads = {p.id: p for p in self.layout.pads}
        aligner = StreamAligner(self.layout.pad_ids, rate_hz=self.rate_hz, source=str(self.source),
                                width=6 if self.layout.reads_torques else 3)
        for block in self.reader.blocks(self.layout, self.block_readings):
            if self.on_block is not None:
                self.on_block(block)
            # a saturated reading is unknown, not a value to interpolate from: NaN before aligning
            # makes every sample that depends on it missing
            clean = {pid: Stream(s.t_ns, np.where(pads[pid].saturated(s.values)[:, None], np.nan, s.values))
                     for pid, s in block.items()}
            yield from self._mapped(aligner.push(clean))
        yield from self._mapped(aligner.finish())

    def _mapped(self, aligned: Aligned) -> Iterator[Samples]:
        if aligned.t_ns.size and self.layout.reads_torques:
            yield aligned.t_ns, *self.layout.to_object_wrench(aligned.readings)
        elif aligned.t_ns.size:
            yield aligned.t_ns, self.layout.to_object_frame(aligned.readings), None


def open_trial(log: str | Path, layout: str | Path | Layout | None = None, rate_hz: float | None = None,
               block_readings: int = BLOCK_READINGS, max_chunk_bytes: int = MAX_CHUNK_BYTES) -> TrialStream:
    """A log opened for reading as a trial, its layout resolved; nothing is read yet."""
    log = Path(log)
    reader = open_log(log, max_chunk_bytes)
    resolved, origin = resolve_layout(log, layout, reader)
    if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"--rate must be a positive number of Hz, got {rate_hz}", source=str(log),
                         fix="give e.g. --rate 100, or leave it out to keep the first pad's clock.")
    return TrialStream(source=log, layout=resolved, layout_origin=origin, rate_hz=rate_hz, reader=reader,
                       block_readings=block_readings)


def load_trial(log: str | Path, layout: str | Path | Layout | None = None, rate_hz: float | None = None,
               max_chunk_bytes: int = MAX_CHUNK_BYTES) -> Trial:
    """Read a whole log, align its pads onto one clock and map the readings to the object frame."""
    stream = open_trial(log, layout, rate_hz, max_chunk_bytes=max_chunk_bytes)
    parts = list(stream.chunks())
    n, d = len(stream.layout.pads), stream.layout.dims
    t = np.concatenate([p[0] for p in parts]) if parts else np.empty(0, np.int64)
    forces = np.concatenate([p[1] for p in parts]) if parts else np.empty((0, n, d))
    torques = None
    if stream.layout.reads_torques:
        torques = np.concatenate([p[2] for p in parts]) if parts else np.empty((0, n, 3))
    return Trial(source=stream.source, layout=stream.layout, t_ns=t, forces=forces,
                 layout_origin=stream.layout_origin, damage=stream.damage, rate_hz=rate_hz, torques=torques)


def method_options(method: str, layout: Layout, overrides: Mapping[str, Any] | None = None,
                   strict: bool = False) -> dict[str, Any]:
    """A method's options: what it takes from the layout, then the user's overrides (None = unset).

    strict: an override the method does not take is an error (for one method, as in decompose);
    otherwise it is left out (several methods share the overrides, as in compare)."""
    impl = get_method(method)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    if strict:
        check_options(method, given)
    options = impl.layout_options(layout)
    options.update({k: v for k, v in given.items() if k in impl.defaults})
    return options


def check_options(method: str, overrides: Mapping[str, Any]) -> None:
    """Fail early, before any log is read, on a method or an option value that cannot work."""
    impl = get_method(method)
    given = {k: v for k, v in overrides.items() if v is not None}
    foreign = sorted(set(given) - set(impl.defaults))
    if foreign:
        raise MethodError(f"--{foreign[0]} does not apply to the method '{method}'",
                          fix=f"leave it out, or choose a method that takes it ({_takers(foreign[0])}).")
    if given.get("solver") is not None:
        from .solvers.engine import SOLVERS

        if given["solver"] not in SOLVERS:
            raise MethodError(f"--solver {given['solver']} is not an IFDT solver",
                              fix=f"use one of: {', '.join(SOLVERS)}.")


def _takers(option: str) -> str:
    from .methods import METHODS

    return ", ".join(name for name, m in sorted(METHODS.items()) if option in m.defaults) or "none"


def recorded_options(method: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """A method's options as the file metadata records them: defaults and given values (the
    normals are in the layout)."""
    return {k: v for k, v in {**get_method(method).defaults, **options}.items() if k != "normals"}


def decompose_trial(trial: Trial, method: str = "ifdt", options: Mapping[str, Any] | None = None,
                    progress: Progress | None = None, chunk: int | None = None,
                    strict: bool = False, threads: int = 1, length_m: float | None = None) -> Decomposition:
    """Decompose every sample of a trial in memory, CHUNK samples at a time (each chunk starts
    cold), as :func:`process_log` does while streaming; threads, length_m as in RunPlan."""
    opts = method_options(method, trial.layout, options, strict)
    size = chunk or CHUNK
    slices = ((trial.t_ns[k:k + size], trial.forces[k:k + size],
               None if trial.torques is None else trial.torques[k:k + size])
              for k in range(0, max(trial.n_samples, 1), size))
    solve = _solver(method, trial.layout, opts, length_m)

    parts = []
    with closing(_decomposed(slices, solve, _threads_for(method, opts, threads))) as done:
        for _, part in done:
            parts.append(part)
            if progress is not None:
                progress(part.n_samples)
    return Decomposition.concatenate(parts)


def _solver(method: str, layout: Layout, options: Mapping[str, Any],
            length_m: float | None) -> Callable[[np.ndarray, np.ndarray | None], Decomposition]:
    """The call that decomposes one chunk of a layout's samples (forces, torques or None)."""
    positions = layout.contact_positions
    contacts = layout.contacts(length_m) if layout.reads_torques else None

    def solve(forces: np.ndarray, torques: np.ndarray | None) -> Decomposition:
        return decompose(forces, positions, method, torques=torques, contacts=contacts, **options)

    return solve


def wrench_settings(layout: Layout, length_m: float | None) -> dict[str, Any]:
    """What the results' settings record of the wrench metric: its length L [m] where the
    layout's contacts transmit torques, and whether it was the default."""
    if not layout.reads_torques:
        return {}
    given = length_m or layout.characteristic_length_m
    return {"characteristic_length_m": layout.contacts(length_m).length_m,
            "characteristic_length": "given" if given else "default (RMS distance of the pads from their centroid)"}


def result_batches(trial: Trial, decompositions: list[Decomposition]) -> list[pa.RecordBatch]:
    """The result rows of one or more methods on the same trial, a batch per method."""
    return [result_batch(d, trial.t_ns, trial.layout.pad_ids, trial.contact_positions) for d in decompositions]


def results_frame(batches: list[pa.RecordBatch]) -> pd.DataFrame:
    """The tidy table of result batches (e.g. one per method on the same trial, method after method)."""
    import pyarrow as pa

    return frame_of(pa.Table.from_batches(batches))


def provenance(source: Path, layout: Layout, layout_origin: str, rate_hz: float | None,
               settings: dict[str, Any], damage: str | None = None) -> Provenance:
    """The file metadata of a log's results: layout, settings, source, damage."""
    return Provenance(layout_yaml=layout_to_yaml(layout), source=source, damage=damage,
                      settings={"rate_hz": rate_hz, "layout": layout_origin, **settings})


@dataclass(frozen=True)
class RunSummary:
    """What one decompose run did: output file, per-status counts, timings [s]."""

    source: Path
    output: Path
    method: str
    samples: int
    statuses: dict[str, int]
    seconds: float
    solve_seconds: float
    certified: int | None = None
    largest_gap: float | None = None   # over the ok samples a certifying method left uncertified
    damage: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def status_line(self) -> str:
        from .report import status_text

        return status_text(self.samples, self.statuses, self.certified, self.largest_gap)


def default_output(log: Path, suffix: str = ".ifdt.parquet", folder: Path | None = None) -> Path:
    """`<stem>.ifdt.parquet` beside the log (a bag folder: beside the folder), or in the folder."""
    return (folder or log.parent) / f"{log.stem}{suffix}"


class _Tally:
    """Per-status counts, certified samples and method time over the chunks of a log."""

    def __init__(self) -> None:
        self.samples = 0
        self.statuses: dict[str, int] = {}
        self.certified: int | None = None
        self.largest_gap: float | None = None
        self.solve_us = 0.0

    def add(self, d: Decomposition) -> None:
        self.samples += d.n_samples
        for status, n in count_statuses(d.status).items():
            self.statuses[status] = self.statuses.get(status, 0) + n
        if "certified" in d.diagnostics:
            certified = np.asarray(d.diagnostics["certified"], dtype=bool)
            self.certified = (self.certified or 0) + int(np.sum(certified))
            left = (d.status == "ok") & ~certified
            if np.any(left) and "gap" in d.diagnostics:
                gap = float(np.nanmax(np.asarray(d.diagnostics["gap"], dtype=float)[left]))
                self.largest_gap = gap if self.largest_gap is None else max(self.largest_gap, gap)
        self.solve_us += float(np.sum(d.solve_us))

    def ordered(self) -> dict[str, int]:
        from .model import STATUSES

        return {s: self.statuses[s] for s in STATUSES if s in self.statuses}


def _samples_by_chunk(trial: TrialStream) -> Iterator[Samples]:
    """A trial's samples as (t [ns], forces (S, N, d) [N, object frame], torques or None) of
    CHUNK samples each, whatever the size of the blocks read, the rest last; an empty trial
    gives one empty chunk."""
    n = len(trial.layout.pad_ids)
    empty = (np.empty(0, np.int64), np.empty((0, n, trial.layout.dims)),
             np.empty((0, n, 3)) if trial.layout.reads_torques else None)
    held: list[Samples] = []
    count = 0
    given = False
    for part in trial.chunks():
        held.append(part)
        count += part[0].size
        if count < CHUNK:
            continue
        joined = _joined(held)
        cut = count // CHUNK * CHUNK
        for k in range(0, cut, CHUNK):
            yield _sliced(joined, k, k + CHUNK)
            given = True
        held, count = [_sliced(joined, cut, count)], count - cut
    if count or not given:
        yield _joined(held) if held else empty


def _joined(parts: list[Samples]) -> Samples:
    t, f, tau = zip(*parts)
    return np.concatenate(t), np.concatenate(f), None if tau[0] is None else np.concatenate(tau)


def _sliced(samples: Samples, start: int, end: int) -> Samples:
    t, f, tau = samples
    return t[start:end], f[start:end], None if tau is None else tau[start:end]


def _threads_for(method: str, options: Mapping[str, Any], threads: int) -> int:
    """The threads that solve a method's chunks: those asked for where it may run chunks at once
    (its compiled code lets go of the interpreter), else 0 (this thread solves them)."""
    return max(threads, 1) if get_method(method).concurrent(options) else 0


def _decomposed(chunks: Iterator[Samples], solve: Callable[[np.ndarray, np.ndarray | None], Decomposition],
                threads: int) -> Iterator[tuple[np.ndarray, Decomposition]]:
    """(t, solve(forces, torques)) per chunk, in order. With threads >= 1 up to that many chunks
    are solved at once on threads of their own while this one reads the next chunk and writes
    the last (so one solving thread, --jobs 1, still overlaps the reading); the chunks do not
    depend on each other (each starts cold). threads 0: each solved here, in turn."""
    if threads <= 0:
        for t, forces, torques in chunks:
            yield t, solve(forces, torques)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ifdt-chunk")
    pending: deque = deque()
    reading = iter(chunks)
    try:
        while True:
            try:
                t, forces, torques = next(reading)
            except StopIteration:
                break
            except Exception:
                # the reader runs ahead: a chunk before its error may have failed, and that error
                # comes first, as it would in one thread
                for _, future in pending:
                    future.result()
                raise
            pending.append((t, pool.submit(solve, forces, torques)))
            if len(pending) > threads:      # at most threads + 1 chunks held, whatever the log's length
                t_done, future = pending.popleft()
                yield t_done, future.result()
        while pending:
            t_done, future = pending.popleft()
            yield t_done, future.result()
    finally:
        # on an error or Ctrl-C: drop the chunks not started; the running ones end first, as the
        # one compiled call of a single thread would (compiled code cannot be interrupted; a
        # dyad's chunk takes about half a second here, more only where trees use their budget)
        pool.shutdown(wait=True, cancel_futures=True)


def process_log(log: str | Path, plan: RunPlan, output: str | Path | None = None,
                progress: Progress | None = None, on_total: Callable[[int], None] | None = None) -> RunSummary:
    """Decompose one log with the plan's method and write its results file (streaming).

    output: the results file, default ``plan.output_for(log)``. progress(n) is told of every
    n samples decomposed; on_total(n) of the samples to come where the log's index tells.
    Raises IfdtError on bad input, options or output.
    """
    start = time.perf_counter()
    trial = open_trial(log, plan.layout, plan.rate_hz, plan.block_readings, plan.max_chunk_bytes)
    target = check_output(Path(output) if output is not None else plan.output_for(trial.source))
    if is_mcap_output(target):
        require_foxglove(str(target))
    if on_total is not None and (expected := trial.expected_samples()) is not None:
        on_total(expected)
    options = method_options(plan.method, trial.layout, plan.options, strict=True)
    settings = {"method": get_method(plan.method).name, "options": recorded_options(plan.method, options),
                **wrench_settings(trial.layout, plan.length_m)}
    meta = provenance(trial.source, trial.layout, trial.layout_origin, plan.rate_hz, settings)
    positions = trial.layout.contact_positions
    pad_ids = trial.layout.pad_ids
    tally = _Tally()
    threads = _threads_for(plan.method, options, plan.threads)
    solve = _solver(plan.method, trial.layout, options, plan.length_m)

    # closing: an error while writing stops the threads' queued chunks at once, not when collected
    with results_sink(target, meta, trial, plan) as sink, \
            closing(_decomposed(_samples_by_chunk(trial), solve, threads)) as done:
        first_ns: int | None = None
        for t, result in done:
            if first_ns is None:
                first_ns = int(t[0]) if t.size else None
            sink.write(result_batch(result, t, pad_ids, positions, first_sample=tally.samples, first_ns=first_ns))
            tally.add(result)
            if progress is not None:
                progress(result.n_samples)
        sink.close(trial.damage)
    return RunSummary(source=trial.source, output=target, method=plan.method, samples=tally.samples,
                      statuses=tally.ordered(), seconds=time.perf_counter() - start,
                      solve_seconds=tally.solve_us / 1e6, certified=tally.certified, largest_gap=tally.largest_gap,
                      damage=trial.damage)


@contextmanager
def results_sink(target: Path, meta: Provenance, trial: TrialStream, plan: RunPlan) -> Iterator[Any]:
    """The one place a results file's format is chosen, by the target's suffix: MCAP (the log's
    recording and the decomposition as Foxglove shows it; the trial's raw readings go to it as
    they are read) or Parquet. Either sink takes result batches (``write``) and ``close``."""
    if not is_mcap_output(target):
        with result_file(target, meta) as sink:
            yield sink
        return
    with mcap_result_file(target, meta, trial.layout, plan.parent_frame,
                          max_chunk_bytes=plan.max_chunk_bytes) as sink:
        trial.on_block = sink.readings
        yield sink


def _inputs_of(log: Path, layout: str | Path | Layout | None) -> list[Path]:
    """The files a log's run reads: the log (a bag folder's files), its sidecar layout and a
    layout file given by path."""
    files = [p for p in log.iterdir() if p.is_file()] if log.is_dir() else [log]
    files.append(sidecar_layout_path(log))
    if isinstance(layout, (str, Path)) and Path(layout).is_file():
        files.append(Path(layout))
    return [f for f in files if f.exists()]


def refuse_clashes(logs: list[Path], targets: list[Path], layout: str | Path | Layout | None = None) -> None:
    """Before any work: no result may replace a file the run reads (the same file by inode:
    a log, its sidecar, the layout), and no two logs may write the same result."""
    read = {}
    for log in logs:
        for path in _inputs_of(Path(log), layout):
            stat = path.stat()
            read[stat.st_dev, stat.st_ino] = path
    seen: dict[Path, Path] = {}
    for log, target in zip(logs, targets):
        if target.exists():
            stat = target.stat()
            if (stat.st_dev, stat.st_ino) in read:
                raise OutputError(f"the result would replace {read[stat.st_dev, stat.st_ino]}, which this run "
                                  "reads", source=str(target),
                                  fix="give -o a new .parquet name (or a folder) that is not one of the inputs.")
        key = target.resolve()
        if key in seen:
            raise OutputError(f"both {seen[key]} and {log} would write this result", source=str(target),
                              fix="give the logs different names, or decompose them into different -o folders.")
        seen[key] = Path(log)
