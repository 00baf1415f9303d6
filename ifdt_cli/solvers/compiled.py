"""The solver's three entry kernels, compiled ahead of time where that build is fresh, else by
numba's JIT.

The engine calls three compiled functions: ``kernel.shor_path`` (the root relaxation),
``bnb.certify_open`` (ascents, certificates and branch and bound) and ``basins.track_basins``.
``make kernels`` (``python -m ifdt_cli.solvers.aot``) compiles those three with numba's
ahead-of-time compiler into one extension module beside this file, and writes a record of the
build: a fingerprint of the sources, versions and CPU it was built from, and the argument types
of each export. A process whose fingerprint matches calls the module and never imports numba,
nor the scipy.linalg that numba imports for its BLAS check: on the 100 Hz dyad that is about
0.9 s less of every start (docs/design.md, section 6.7). Anywhere else -- no build, no C
compiler, a solver source edited since the build, or ``IFDT_KERNELS=jit`` -- the same functions
come from numba's JIT and its on-disk cache. Both are compiled by the same numba from the same
source with the same options, and give the same numbers (tests/test_compiled.py).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import os
import platform
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

#: the solvers' own folder: the module and its record are built here
HERE = Path(__file__).resolve().parent
#: the extension module's name (ahead of time), importable as ``ifdt_cli.solvers._kernels_aot``
MODULE = "_kernels_aot"
#: the build's record (fingerprint, argument types), written last, so that a build cut short is
#: never fresh
RECORD = HERE / f"{MODULE}.json"
#: the entry kernels, as (module of this package, function): what the build exports
ENTRIES = (("kernel", "shor_path"), ("bnb", "certify_open"), ("basins", "track_basins"))
#: set to "jit" to use numba's JIT kernels even where the ahead-of-time module is fresh
ENV = "IFDT_KERNELS"


@dataclass(frozen=True)
class Kernels:
    """The entry kernels a run calls; ahead_of_time says where they come from."""

    shor_path: Callable
    certify_open: Callable
    track_basins: Callable
    ahead_of_time: bool

    def warm_up(self) -> None:
        """Load (or compile) the JIT kernels now, so that no timing includes it; the ahead-of-time
        module is loaded already."""
        if not self.ahead_of_time:
            from .bnb import warm_up

            warm_up()


def fingerprint() -> str:
    """What the ahead-of-time module depends on: every source in ifdt_cli/solvers (the kernels
    read constants from relaxation.py too), the versions of Python, NumPy and numba, and the CPU
    (the module is compiled for the host's instruction set: an install shared between machines
    must not run it on another kind of CPU)."""
    from importlib.metadata import version

    digest = hashlib.sha256()
    for path in sorted(HERE.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    digest.update(f"{sys.version}|numpy {version('numpy')}|numba {version('numba')}|{_cpu()}".encode())
    return digest.hexdigest()


def _cpu() -> str:
    """The CPU's model and instruction-set flags (Linux), else what the platform module says;
    read without llvmlite, which numba would use, so that a run need not import it."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    seen = [line for line in lines if line.split(":")[0].strip() in ("model name", "flags", "Features", "CPU part")]
    return "|".join(dict.fromkeys(seen)) or f"{platform.machine()}|{platform.processor()}"


def fresh_record() -> dict | None:
    """The build's record where it was made from these very sources, versions and CPU, else None."""
    try:
        record = json.loads(RECORD.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("fingerprint") == fingerprint() else None


def is_fresh() -> bool:
    """True where the ahead-of-time module was built from these very sources, versions and CPU."""
    return fresh_record() is not None


@functools.cache
def kernels() -> Kernels:
    """The entry kernels of this process: the ahead-of-time module where it is fresh and not
    turned off (IFDT_KERNELS=jit), else numba's JIT ones."""
    record = fresh_record() if os.environ.get(ENV, "").strip().lower() != "jit" else None
    if record is not None:
        try:
            module = importlib.import_module(f"{__package__}.{MODULE}")
        except ImportError:   # built for another platform, or removed since: the JIT still works
            module = None
        if module is not None:
            exported = [_checked(getattr(module, name), record["arguments"][name], source, name)
                        for source, name in ENTRIES]
            return Kernels(*exported, ahead_of_time=True)
    return jit_kernels()


def jit_kernels() -> Kernels:
    """The same three functions from numba's JIT (imports numba)."""
    return Kernels(*(jit_entry(source, name) for source, name in ENTRIES), ahead_of_time=False)


def jit_entry(source: str, name: str) -> Callable:
    """The numba dispatcher ``name`` of this package's module ``source`` (one of ENTRIES)."""
    return getattr(importlib.import_module(f"{__package__}.{source}"), name)


def _checked(exported: Callable, arguments: list, source: str, name: str) -> Callable:
    """The exported function where every argument has the type it was compiled for, else its JIT
    twin: the module's wrappers do not check dtypes or layouts (an int32 index array read as int64
    crashes the process), while the JIT compiles a version for any types it is given."""
    kinds = [(np.dtype(dtype), ndim) for dtype, ndim in arguments]

    def call(*args):
        if len(args) == len(kinds) and all(map(_fits, args, kinds)):
            return exported(*args)
        return jit_entry(source, name)(*args)

    call.__name__ = call.__qualname__ = name
    call.__doc__ = exported.__doc__
    return call


def _fits(value, kind: tuple[np.dtype, int]) -> bool:
    dtype, ndim = kind
    if ndim:
        return (isinstance(value, np.ndarray) and value.dtype == dtype and value.ndim == ndim
                and value.flags.c_contiguous and value.flags.aligned)
    if dtype == np.bool_:
        return isinstance(value, (bool, np.bool_))
    if dtype.kind == "i":
        return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    return isinstance(value, (float, np.floating))
