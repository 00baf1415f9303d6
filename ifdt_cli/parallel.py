"""Many logs and long logs: work split into chunks, run in processes or on a Dask cluster.

Each log is read and aligned once; its samples are cut into the same CHUNK-sized pieces whatever
the number of jobs, and every piece starts cold (decompose_trial does the same with one job), so
the result does not depend on --jobs. Locally the chunks go to a process pool and the parent
writes each log's file; on a Dask cluster each task is one whole log, written by the task.
"""

from __future__ import annotations

import glob
import multiprocessing
import os
import signal
import time
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import IfdtError, InputError
from .methods import Decomposition, decompose
from .pipeline import (Progress, chunk_slices, RunSummary, default_output, load_trial, method_options,
                       run_decompose, write_decomposition)
from .readers import SUFFIXES
from .results import check_output


def expand_inputs(items: list[str | Path]) -> list[Path]:
    """Files as given, folders as the logs they hold (sorted), glob patterns expanded."""
    logs: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.suffix.lower() in SUFFIXES and p.is_file())
            if not found:
                raise InputError("the folder holds no .mcap or .csv logs", source=str(path),
                                 fix="give a folder with logs, or the log files themselves.")
            logs.extend(found)
        elif not path.exists() and any(ch in str(item) for ch in "*?["):
            matches = sorted(Path(p) for p in glob.glob(str(item)) if Path(p).suffix.lower() in SUFFIXES)
            if not matches:
                raise InputError("the pattern matches no .mcap or .csv logs", source=str(item),
                                 fix="check the pattern, or quote it so the shell does not expand it.")
            logs.extend(matches)
        else:
            logs.append(path)
    return logs


@dataclass(frozen=True)
class Failure:
    """A log that could not be processed: its summary row says why."""

    source: Path
    message: str
    samples: int = 0
    #: the error itself, for `ifdt --debug` to show its traceback
    error: BaseException | None = field(default=None, repr=False, compare=False)


def _chunk_job(forces: np.ndarray, positions: np.ndarray, method: str, options: dict) -> Decomposition:
    return decompose(forces, positions, method, **options)


def _report_done(progress: Progress):
    """A future's done-callback that reports its samples; silent for failed or cancelled ones
    (an interrupt cancels the pending chunks, and fut.exception() raises on those)."""
    def report(fut: Future) -> None:
        if not fut.cancelled() and fut.exception() is None:
            progress(fut.result().n_samples)
    return report


def _worker_signals() -> None:
    """In a worker: Ctrl-C is the parent's to handle (it stops the workers), and a kill ends the
    worker at once (forked workers would otherwise inherit the parent's SIGTERM handler)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    # ProcessPoolExecutor has no public way to end running tasks (terminate_workers is 3.14+)
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


def _context():
    # fork shares the parent's imports (CasADi, numba cache) for free where it exists
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def run_batch(logs: list[Path], layout: str | Path | None = None, method: str = "ifdt",
              output_dir: Path | None = None, rate_hz: float | None = None,
              options: dict[str, Any] | None = None, jobs: int = 1,
              progress: Progress | None = None, outputs: list[Path] | None = None,
              on_total=None) -> list[RunSummary | Failure]:
    """Decompose many logs with `jobs` processes; one summary (or Failure) per log, in order.

    outputs: explicit result paths, one per log (default: <stem>.ifdt.parquet beside each log
    or in output_dir). on_total(n) is told the total number of samples once the logs are read.
    """
    trials, results = [], []
    for k, log in enumerate(logs):
        try:
            trial = load_trial(log, layout, rate_hz)
            # an unwritable result fails now, not after the work
            check_output(outputs[k] if outputs else default_output(trial.source, folder=output_dir))
            trials.append(trial)
        except IfdtError as err:
            trials.append(Failure(source=Path(log), message=str(err), error=err))
    if on_total is not None:
        on_total(sum(t.n_samples for t in trials if not isinstance(t, Failure)))
    pool = (ProcessPoolExecutor(max_workers=jobs, mp_context=_context(), initializer=_worker_signals)
            if jobs > 1 else None)
    try:
        pending: list[tuple[int, list[Future] | list[Decomposition], float]] = []
        for k, trial in enumerate(trials):
            if isinstance(trial, Failure):
                pending.append((k, [], 0.0))
                continue
            opts = method_options(method, trial.layout, options, strict=True)
            pieces = [trial.forces[piece] for piece in chunk_slices(trial.n_samples)]
            start = time.perf_counter()
            if pool is None:
                done = []
                for piece in pieces:
                    done.append(_chunk_job(piece, trial.contact_positions, method, opts))
                    if progress is not None:
                        progress(done[-1].n_samples)
                pending.append((k, done, start))
            else:
                futures = [pool.submit(_chunk_job, piece, trial.contact_positions, method, opts) for piece in pieces]
                if progress is not None:
                    for f in futures:
                        f.add_done_callback(_report_done(progress))
                pending.append((k, futures, start))
        for k, parts, start in pending:
            trial = trials[k]
            if isinstance(trial, Failure):
                results.append(trial)
                continue
            target = outputs[k] if outputs else default_output(trial.source, folder=output_dir)
            try:
                chunks = [p.result() if isinstance(p, Future) else p for p in parts]
                results.append(write_decomposition(trial, Decomposition.concatenate(chunks), target, start))
            except IfdtError as err:
                results.append(Failure(source=trial.source, message=str(err), samples=trial.n_samples, error=err))
    except BaseException:
        # Ctrl-C or a kill: stop the workers now instead of waiting for their chunks to finish
        if pool is not None:
            _stop_workers(pool)
        raise
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return results


def _dask_task(log: str, layout, method, target: str, rate_hz, options) -> RunSummary | Failure:
    try:
        return run_decompose(log, layout, method, target, rate_hz, options)
    except IfdtError as err:
        return Failure(source=Path(log), message=str(err), error=err)


def run_on_dask(scheduler: str, logs: list[Path], layout: str | Path | None = None, method: str = "ifdt",
                output_dir: Path | None = None, rate_hz: float | None = None,
                options: dict[str, Any] | None = None, outputs: list[Path] | None = None,
                progress: Progress | None = None) -> list[RunSummary | Failure]:
    """The same work on an existing Dask distributed cluster: one task per log, written by the
    task (the cluster's workers must see the same file system); summaries come back."""
    try:
        from distributed import Client
    except ImportError as err:
        raise IfdtError("--dask-scheduler needs the optional Dask extra",
                        fix="install it with: pip install 'ifdt-cli[dask]'") from err
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as err:
        raise IfdtError(f"cannot reach the Dask scheduler at {scheduler} ({err})",
                        fix="check the address (e.g. tcp://127.0.0.1:8786) and that the scheduler runs.") from err
    try:
        futures = []
        for k, log in enumerate(logs):
            target = outputs[k] if outputs else default_output(Path(log), folder=output_dir)
            futures.append(client.submit(_dask_task, str(Path(log).resolve()), layout, method,
                                         str(Path(target).resolve()), rate_hz, options, pure=False))
        results = []
        for future in futures:
            summary = future.result()
            if progress is not None and isinstance(summary, RunSummary):
                progress(summary.samples)
            results.append(summary)
        return results
    finally:
        client.close()


def default_jobs() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)
