"""The solver's entry kernels, from numba's JIT and its on-disk cache, compiled on first use.

Three entry kernels (ENTRIES): the root relaxation (kernels.shor.shor_path), the certification
of open samples (kernels.certify.certify_open) and the basins (kernels.basins.track_basins). Each
is compiled for one signature, the types its warm-up call passes, which are the types the engine
passes, and once more with its state for a stepping caller (prepare_stepping: what `ifdt stream`
loads before it listens; the install's compile, `python -m ifdt_cli.solvers.compiled`, does the
plain ones).
A cold cache (the first run, an upgrade) compiles them in parallel processes, one per entry,
each filling numba's cache; this process then loads them from it. An entry a log does not
need (certify_open where the root certifies every sample) is never waited for, and its process
ends with this one. numba notices an edit only in a function's own file: after editing a
kernel, `make clean-cache`.
"""

from __future__ import annotations

import atexit
import importlib
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Callable

import numpy as np

#: entry kernel -> its module in ifdt_cli.solvers.kernels, in the order a run needs them
ENTRIES = {"shor_path": "shor", "track_basins": "basins", "certify_open": "certify"}
#: what each entry does, for the first run's notice
PURPOSE = {"shor_path": "the root relaxation", "track_basins": "the basins", "certify_open": "the certificate"}
#: CPU seconds to compile each entry on a cold cache (see docs/performance.md, "Start-up and kernel compilation")
COMPILE_SECONDS = {"shor_path": 18.0, "track_basins": 21.0, "certify_open": 88.0}

#: CPU seconds to compile each entry's stepping variant once the plain ones are cached (see
#: docs/performance.md, "Online decomposition")
STEPPING_SECONDS = {"shor_path": 3.0, "track_basins": 4.5, "certify_open": 10.5}

_loaded: dict[str, Callable] = {}
_stepping: set[str] = set()     # the entries whose stepping variant this process has loaded
_workers: dict[str, subprocess.Popen] = {}
_lock = threading.RLock()


def warm_up_arguments(name: str) -> tuple:
    """A tiny call of the entry kernel ``name`` with the argument types the engine passes (a
    two-contact planar sample): compiling or loading it for these types is all a run needs."""
    blocks = np.array([[[1.0], [0.0]], [[-1.0], [0.0]]])
    forces = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    no = np.zeros(1, dtype=np.bool_)
    if name == "shor_path":
        return (np.eye(1)[None].copy(), np.ones((1, 1, 1)), np.zeros((1, 1)), np.ones(1, dtype=np.bool_), 2, 1e-10,
                1e-12, 0.01, 0.1, 0.05, True, no, 2, 16, 1e-6, False)
    if name == "certify_open":
        return blocks, forces, np.zeros(1, dtype=np.int64), no, np.full(1, 2.0), np.zeros((1, 1)), 4, 1e-6
    if name == "track_basins":
        return blocks, forces, np.ones((1, 1)), no, no.copy()
    raise KeyError(name)


def stepping_arguments(name: str) -> tuple:
    """warm_up_arguments(name) with the state a stepping caller passes (engine.SolverState): the
    entry kernel's second signature. Imports the kernels (numba): after dispatcher()."""
    arguments = warm_up_arguments(name)
    if name == "shor_path":
        return (*arguments, np.zeros(2))
    if name == "certify_open":
        from .kernels.certify import open_state

        return (*arguments, open_state(2, 2, 1))
    if name == "track_basins":
        from .kernels.basins import basin_state

        return (*arguments, basin_state(1, False))
    raise KeyError(name)


def dispatcher(name: str) -> Callable:
    """The numba dispatcher of the entry kernel ``name`` (imports numba, after choosing its cache
    folder); not compiled yet."""
    from ..cache_dirs import ensure_cache_dir

    ensure_cache_dir()
    return getattr(importlib.import_module(f"{__package__}.kernels.{ENTRIES[name]}"), name)


def kernel(name: str) -> Callable:
    """The entry kernel ``name``, compiled: loaded from numba's cache, or from the cache a compile
    process of prepare() fills (waited for), or else compiled here."""
    with _lock:
        if name not in _loaded:
            worker = _workers.pop(name, None)
            if worker is not None:
                worker.wait()   # a failed worker leaves the cache cold: compiled here instead
            function = dispatcher(name)
            function(*warm_up_arguments(name))
            _loaded[name] = function
        return _loaded[name]


def prepare(names=tuple(ENTRIES), say: Callable[[str], None] | None = None) -> None:
    """Load the entry kernels ``names`` now, in order; on a cold cache, compile every one not
    loaded yet in a process of its own, in parallel, and say so (say: one line at the start and
    one at the end; None: silently). Entries of ENTRIES not in names are compiled in the
    background too, waited for only when kernel() asks for one, and ended at exit."""
    if all(name in _loaded for name in names):
        # the checks below cost a call of one sample about 0.2 ms (docs/performance.md, Cold
        # samples and the anchors)
        return
    from ..cache_dirs import ensure_cache_dir

    ensure_cache_dir()   # before numba's first import, which reads its cache folder
    started = time.perf_counter()
    current = [names[0] if names else None]
    with _on_first_compile(lambda: _spawn_compilers(current[0], say)) as cold:
        for name in names:
            current[0] = name
            kernel(name)
    if cold.is_set() and say is not None:
        say(f"compiled the solver in {time.perf_counter() - started:.0f} s")


def prepare_stepping(say: Callable[[str], None] | None = None) -> None:
    """Load the entry kernels and their stepping variants (the calls with a state, of a stepping
    caller: online.OnlineDecomposer) now, once per process; on a cold cache the variants compile
    here, one after the other (their callees are the plain variants', loaded from the cache), and
    say says so (one line at the start and one at the end; None: silently)."""
    if len(_stepping) == len(ENTRIES):
        return
    prepare(tuple(ENTRIES), say)
    started = time.perf_counter()
    todo = [name for name in ENTRIES if name not in _stepping]

    def announce() -> None:
        if say is not None:
            seconds = sum(STEPPING_SECONDS[name] for name in todo)
            say(f"compiling the solver's stepping variants for this machine (once: they are cached; about "
                f"{seconds:.0f} s): " + ", ".join(PURPOSE[name] for name in todo))

    with _on_first_compile(announce) as cold, _lock:
        for name in todo:
            dispatcher(name)(*stepping_arguments(name))
            _stepping.add(name)
    if cold.is_set() and say is not None:
        say(f"compiled the stepping variants in {time.perf_counter() - started:.0f} s")


@contextmanager
def _on_first_compile(action: Callable[[], None]) -> Iterator[threading.Event]:
    """Run action at the first compile numba starts inside the block (a cold cache); the event
    yielded is set once one has. Imports numba: after cache_dirs.ensure_cache_dir()."""
    from numba.core import event

    cold = threading.Event()

    class _FirstCompile(event.Listener):
        def on_start(self, _event: event.Event) -> None:
            if not cold.is_set():
                cold.set()
                action()

        def on_end(self, _event: event.Event) -> None:
            pass

    with event.install_listener("numba:compile", _FirstCompile()):
        yield cold


def _spawn_compilers(current: str, say: Callable[[str], None] | None) -> None:
    """Start one compile process per entry not loaded yet but current, which this one compiles."""
    with _lock:
        others = [name for name in ENTRIES if name not in _loaded and name not in _workers and name != current]
        todo = [current, *others]
        if others:
            atexit.unregister(end_workers)   # registered once however often this runs
            atexit.register(end_workers)
        for name in others:
            _workers[name] = subprocess.Popen([sys.executable, "-m", __name__, name], stdin=subprocess.DEVNULL,
                                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if say is not None:
        from ..machine import usable_cores

        cores = min(len(todo), usable_cores())
        estimate = shared_finish([COMPILE_SECONDS[name] for name in todo], cores)
        say(f"compiling the solver for this machine (once: it is cached; about {estimate:.0f} s on {cores} "
            f"core{'s' if cores > 1 else ''}): " + ", ".join(PURPOSE[name] for name in todo))


def end_workers() -> None:
    """End the compile processes still running that no kernel() call waited for (at exit: a
    process leaves none behind; what they had compiled stays in numba's cache)."""
    with _lock:
        for worker in _workers.values():
            if worker.poll() is None:
                worker.terminate()
                worker.wait()
        _workers.clear()


def shared_finish(seconds: list[float], cores: int) -> float:
    """When the last of jobs of ``seconds`` CPU seconds each ends, all started at once on
    ``cores`` cores that the operating system shares evenly among the jobs still running [s]."""
    left, now = sorted(seconds), 0.0
    while left:
        rate = min(1.0, cores / len(left))   # CPU seconds per second each running job gets
        now += left[0] / rate
        left = [work - left[0] for work in left[1:]]
    return now


def main(names: list[str]) -> int:
    """Compile (or load) the named entry kernels in this process, filling numba's cache; with no
    names, all of them, in parallel processes as a first run does, saying so on stderr. (Their
    stepping variants are left to the first stream, which says so: the install's compile is what
    `make demo` waits for before its first result; docs/performance.md, "Online decomposition".)"""
    unknown = sorted(set(names) - set(ENTRIES))
    if unknown:
        print(f"unknown entry kernel(s) {', '.join(unknown)}: the entry kernels are {', '.join(ENTRIES)}",
              file=sys.stderr)
        return 2
    if not names:
        prepare(tuple(ENTRIES), lambda line: print(line, file=sys.stderr, flush=True))
    for name in names:
        kernel(name)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
