"""Many logs: each log one task for any ``concurrent.futures.Executor``, local processes or a
Dask cluster (``Client.get_executor()``).

A task is :func:`~ifdt_cli.pipeline.process_log` on one log: it reads, decomposes and writes that
log's results file where it runs (a cluster's workers must see the same file system) and hands
back its summary. The result of a log does not depend on where it ran.
"""

from __future__ import annotations

import glob
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from .errors import IfdtError, InputError
from .io import is_log
from .io.mcap_results import is_mcap_result
from .pipeline import Progress, RunPlan, RunSummary, process_log, refuse_clashes
from .results import check_output


def expand_inputs(items: list[str | Path]) -> list[Path]:
    """Files as given, bag folders as one log, other folders as the logs they hold (sorted; not
    the MCAP results a run wrote there, `<stem>.ifdt.mcap`), glob patterns expanded."""
    logs: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir() and not is_log(path):
            found = sorted(p for p in path.iterdir() if is_log(p) and not is_mcap_result(p))
            if not found:
                raise InputError("the folder holds no .mcap or .csv logs", source=str(path),
                                 fix="give a folder with logs (or ROS 2 bags), or the log files themselves.")
            logs.extend(found)
        elif not path.exists() and any(ch in str(item) for ch in "*?["):
            matches = sorted(p for p in map(Path, glob.glob(str(item))) if is_log(p))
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


def process_or_fail(log: Path, plan: RunPlan, output: Path, progress: Progress | None = None,
                    on_total: Callable[[int], None] | None = None) -> RunSummary | Failure:
    """:func:`process_log`, an IfdtError returned as a Failure (a task's result, picklable)."""
    try:
        return process_log(log, plan, output, progress, on_total)
    except IfdtError as err:
        return Failure(source=Path(log), message=str(err), error=err)


def run_batch(logs: list[Path], plan: RunPlan, executor: Executor | None = None, *,
              outputs: list[Path] | None = None, progress: Progress | None = None,
              on_total: Callable[[int], None] | None = None) -> list[RunSummary | Failure]:
    """Decompose many logs; one summary (or Failure) per log, in order.

    executor: where the logs run, one task per log; None runs them here one after the other
    (progress then per chunk, and on_total(n) told the samples expected so far, where the logs'
    indexes tell; with an executor progress comes per log). outputs: explicit result paths, one
    per log (default: ``plan.outputs_for(logs)``). Every output is checked before any work starts,
    and none may replace an input or another's.
    """
    targets = [Path(t) for t in outputs] if outputs else plan.outputs_for([Path(log) for log in logs])
    refuse_clashes(logs, targets, plan.layout)
    checked: list[Failure | None] = []
    for log, target in zip(logs, targets):
        try:
            check_output(target)     # an unwritable result fails now, not after the work
            checked.append(None)
        except IfdtError as err:
            checked.append(Failure(source=Path(log), message=str(err), error=err))
    if executor is None:
        expected = [0]

        def add_total(n: int) -> None:
            expected[0] += n
            if on_total is not None:
                on_total(expected[0])

        return [failed or process_or_fail(Path(log), plan, target, progress, add_total)
                for log, target, failed in zip(logs, targets, checked)]
    futures: list[Future | Failure] = []
    for log, target, failed in zip(logs, targets, checked):
        if failed is not None:
            futures.append(failed)
            continue
        task = _in_worker if isinstance(executor, _WorkerPool) else process_or_fail
        future = executor.submit(task, Path(log), plan, target)
        if progress is not None:
            future.add_done_callback(_report_done(progress))
        futures.append(future)
    return [_outcome(f, log) for f, log in zip(futures, logs)]


def _outcome(future: Future | Failure, log: Path) -> RunSummary | Failure:
    """A task's result; a Failure for a log whose worker process ended before it (killed by
    someone else: the stop of this run is the parent's, and raises KeyboardInterrupt)."""
    if not isinstance(future, Future):
        return future
    try:
        return future.result()
    except BrokenProcessPool as err:
        lost = IfdtError("the worker process ended before the log was done (it was killed)", source=str(log),
                         fix="decompose the log again.")
        return Failure(source=Path(log), message=str(lost), error=err)


def _report_done(progress: Progress):
    """A future's done-callback that reports its log's samples; silent for failed or cancelled
    ones (an interrupt cancels the pending logs, and fut.exception() raises on those)."""
    def report(fut: Future) -> None:
        if not fut.cancelled() and fut.exception() is None and isinstance(fut.result(), RunSummary):
            progress(fut.result().samples)
    return report


#: Linux prctl option: the signal a process gets when its parent dies
PR_SET_PDEATHSIG = 1
#: in a worker process: a log is being processed (its stop must unwind it), and a stop was asked
_worker_state = {"busy": False, "stopped": False}


def _worker_signals(parent: int) -> None:
    """In a worker: Ctrl-C and a closed terminal (sent to the whole process group) are the
    parent's to handle; the parent stops its workers with SIGTERM, which unwinds the log at work
    (its threads stopped, its temporary file removed) and ends the worker; and on Linux the
    worker is killed when its parent dies, even by SIGKILL (no orphans left working)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_stop)
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent:      # the parent died before prctl took effect
            os._exit(1)


def _worker_stop(signum, frame) -> None:
    signal.signal(signal.SIGTERM, _ignored)      # once: the unwinding is not cut short
    _worker_state["stopped"] = True
    if not _worker_state["busy"]:
        os._exit(128 + signum)
    raise KeyboardInterrupt


def _ignored(signum, frame) -> None:
    pass


def _in_worker(log: Path, plan: RunPlan, output: Path) -> RunSummary | Failure:
    """:func:`process_or_fail` in a worker of :func:`local_executor`; a stop ends the worker once
    the log has unwound (it takes no next log)."""
    try:
        _worker_state["busy"] = True
        if _worker_state["stopped"]:
            raise KeyboardInterrupt
        return process_or_fail(log, plan, output)
    except KeyboardInterrupt:
        os._exit(128 + signal.SIGTERM)
    finally:
        _worker_state["busy"] = False


def _context():
    # fork shares the parent's imports (numba and its loaded kernels) for free where it exists
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def threads_per_log(jobs: int, logs: int) -> int:
    """The threads each log's chunks get when ``jobs`` cores share ``logs`` logs: the cores the
    processes of :func:`local_executor` leave over (one log and 2 jobs: 2 threads)."""
    processes = min(jobs, logs) if jobs > 1 and logs > 1 else 1
    return max(1, jobs // processes)


class _WorkerPool(ProcessPoolExecutor):
    """The processes of :func:`local_executor`, whose workers stop as _worker_signals says."""


@contextmanager
def local_executor(jobs: int, logs: int) -> Iterator[Executor | None]:
    """A pool of ``jobs`` processes for ``logs`` logs, or None (run here) when one would do.

    On Ctrl-C or a kill the workers are stopped at once instead of finishing their logs.
    """
    if jobs <= 1 or logs <= 1:
        yield None
        return
    before = set(multiprocessing.active_children())
    pool = _WorkerPool(max_workers=min(jobs, logs), mp_context=_context(), initializer=_worker_signals,
                       initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        # no public way to end running tasks before Python 3.14's terminate_workers: the pool's
        # workers are the children this process started since
        if hasattr(pool, "terminate_workers"):
            pool.terminate_workers()
        else:
            for child in set(multiprocessing.active_children()) - before:
                child.terminate()
        raise
    finally:
        pool.shutdown(cancel_futures=True)


def run_on_dask(scheduler: str, logs: list[Path], plan: RunPlan, *, outputs: list[Path] | None = None,
                progress: Progress | None = None) -> list[RunSummary | Failure]:
    """:func:`run_batch` on an existing Dask distributed cluster, one task per log, written by
    the task (the cluster's workers must see the same file system)."""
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
    # the workers may run elsewhere: absolute paths
    absolute = [Path(log).resolve() for log in logs]
    targets = [Path(t).resolve() for t in outputs] if outputs else [t.resolve() for t in plan.outputs_for(logs)]
    try:
        return run_batch(absolute, plan, client.get_executor(), outputs=targets, progress=progress)
    finally:
        client.close()
