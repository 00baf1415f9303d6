"""Build the entry kernels ahead of time: ``python -m ifdt_cli.solvers.aot`` (``make kernels``).

numba's ahead-of-time compiler (``numba.pycc``) compiles kernel.shor_path, bnb.certify_open and
basins.track_basins, with every function they call, into one extension module beside
compiled.py, and writes the build's record beside it (compiled.py says when the module is used).
The exported signatures are those the JIT kernels take in their warm-up calls, which pass the
types the engine passes; the record keeps them, and compiled.py sends any other call to the JIT.
The build compiles everything anew, in a numba cache of its own: numba's cache notices an edit
only in a function's own file, so a cached caller could still hold an edited callee's old code.
It needs a C compiler and setuptools; without them it says so and exits with MISSING_TOOLS (which
`make` lets pass: the solver then keeps running on the JIT kernels). Any other failure is an error.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path
from unittest import mock

from .compiled import ENTRIES, HERE, MODULE, RECORD, fingerprint, is_fresh, jit_entry

#: the exit code for "no C compiler or no setuptools": the one failure `make kernels` lets pass
MISSING_TOOLS = 3


class MissingTools(RuntimeError):
    """No working C compiler, or no setuptools: the module cannot be built on this machine."""


def build() -> Path:
    """Compile the entry kernels beside compiled.py; returns the extension module's path. The
    record is removed first and written last, so a build cut short is never used; a source that
    changes during the build fails it."""
    if f"{__package__}.bnb" in sys.modules:
        raise RuntimeError("build the kernels in a process of their own (python -m ifdt_cli.solvers.aot): "
                           "this one has loaded the JIT kernels from numba's cache already")
    RECORD.unlink(missing_ok=True)
    sources = fingerprint()
    with tempfile.TemporaryDirectory(prefix="ifdt-aot-numba-") as cache:
        os.environ["NUMBA_CACHE_DIR"] = cache   # this process only: it ends after the build
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")   # pycc is "pending deprecation" in numba, and works
                from numba.pycc import CC, compiler, platform
        except ImportError as error:   # pycc imports setuptools
            raise MissingTools(str(error)) from error
        if not platform.external_compiler_works():
            raise MissingTools("no working C compiler (numba.pycc found none)")
        from numba.core import config

        config.CACHE_DIR = cache   # where numba was imported before this call
        from . import bnb

        bnb.warm_up()   # JIT-compiles every entry once: their signatures are the exports
        cc = CC(MODULE)
        cc.output_dir = str(HERE)
        cc.target_cpu = "host"   # as the JIT compiles: for the machine that runs it
        arguments = {}
        for module, name in ENTRIES:
            dispatcher = jit_entry(module, name)
            overloads = list(dispatcher.overloads.values())
            if len(overloads) != 1:
                raise RuntimeError(f"{module}.{name} has {len(overloads)} compiled signatures after the warm-up; "
                                   "the ahead-of-time module exports exactly one")
            signature = overloads[0].signature
            arguments[name] = [_argument(kind) for kind in signature.args]
            cc.export(name, signature)(dispatcher.py_func)
        # pycc compiles every export with one fresh set of flags (numba 0.68: compiler.Flags() in
        # ModuleCompiler._cull_exports); give it the JIT kernels' own options (error_model="numpy",
        # nogil=True), so that both compile the same code and the module, too, releases the GIL
        # (the chunks of one log run in threads: methods/ifdt.py)
        flags = _kernel_flags(compiler.Flags)
        with mock.patch.object(compiler, "Flags", flags):
            cc.compile()
        if not flags.made:
            raise RuntimeError("numba.pycc no longer takes its flags from numba.pycc.compiler.Flags: the module "
                               "would hold the GIL and raise on a division by zero; the build needs updating")
    if fingerprint() != sources:
        raise RuntimeError("a solver source changed during the build: run it again")
    RECORD.write_text(json.dumps({"fingerprint": sources, "arguments": arguments}, indent=1) + "\n")
    return Path(cc.output_file)


def _argument(kind) -> list:
    """[dtype, ndim] of a numba argument type (ndim 0 for a scalar); arrays must be C-contiguous."""
    if hasattr(kind, "ndim"):
        if kind.layout != "C":
            raise RuntimeError(f"an entry kernel takes a {kind.layout}-layout array; the checks expect C")
        return [str(kind.dtype), kind.ndim]
    return [str(kind), 0]


def _kernel_flags(flags_class: type) -> type:
    class KernelFlags(flags_class):
        made = 0

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.error_model = "numpy"
            self.release_gil = True
            KernelFlags.made += 1

    return KernelFlags


def main() -> int:
    if is_fresh():
        print(f"the ahead-of-time kernels are up to date ({RECORD.name})")
        return 0
    started = time.perf_counter()
    print("compiling the IFDT kernels ahead of time (about three minutes) ...", flush=True)
    try:
        path = build()
    except MissingTools as missing:
        print(f"could not build the ahead-of-time kernels: {missing}.\n"
              "The solver runs on numba's JIT kernels instead (about 0.9 s more at every start). "
              "Fix: install a C compiler (gcc) and setuptools, then run 'make kernels' again.", file=sys.stderr)
        return MISSING_TOOLS
    print(f"built {path.name} in {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
