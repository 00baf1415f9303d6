"""Build the entry kernels ahead of time: ``python -m ifdt_cli.solvers.aot`` (``make kernels``).

numba's ahead-of-time compiler (``numba.pycc``) compiles kernel.shor_path, bnb.certify_open and
basins.track_basins, with every function they call, into one extension module beside
compiled.py, and a fingerprint file beside it (compiled.py says when the module is used). The
exported signatures are those the JIT kernels take in their warm-up calls, which pass the types
the engine passes. The build needs a C compiler and setuptools; without them it fails with a
message, and the solver keeps running on the JIT kernels.
"""

from __future__ import annotations

import importlib
import sys
import time
import warnings
from pathlib import Path
from unittest import mock

from .compiled import ENTRIES, FINGERPRINT_FILE, HERE, MODULE, fingerprint


def build() -> Path:
    """Compile the entry kernels beside compiled.py; returns the extension module's path. The
    fingerprint is removed first and written last, so a build cut short is never used."""
    FINGERPRINT_FILE.unlink(missing_ok=True)
    from . import bnb

    bnb.warm_up()   # JIT-compiles (or loads) every entry once: their signatures are the exports
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # pycc is "pending deprecation" in numba, and works
        from numba.pycc import CC, compiler

    cc = CC(MODULE)
    cc.output_dir = str(HERE)
    cc.target_cpu = "host"   # as the JIT compiles: for the machine that runs it
    for module, name in ENTRIES:
        dispatcher = getattr(importlib.import_module(f"{__package__}.{module}"), name)
        overloads = list(dispatcher.overloads.values())
        if len(overloads) != 1:
            raise RuntimeError(f"{module}.{name} has {len(overloads)} compiled signatures after the warm-up; "
                               "the ahead-of-time module exports exactly one")
        cc.export(name, overloads[0].signature)(dispatcher.py_func)
    # pycc compiles every export with one fresh set of flags; give it the JIT kernels' own options
    # (error_model="numpy", nogil=True), so that both compile the same code and the module, too,
    # releases the GIL (the chunks of one log run in threads: methods/ifdt.py)
    with mock.patch.object(compiler, "Flags", _kernel_flags(compiler.Flags)):
        cc.compile()
    FINGERPRINT_FILE.write_text(fingerprint() + "\n")
    return Path(cc.output_file)


def _kernel_flags(flags_class: type) -> type:
    class KernelFlags(flags_class):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.error_model = "numpy"
            self.release_gil = True

    return KernelFlags


def main() -> int:
    started = time.perf_counter()
    print("compiling the IFDT kernels ahead of time (about a minute; three on a fresh machine) ...", flush=True)
    try:
        path = build()
    except Exception as error:  # noqa: BLE001 - any failure leaves the JIT kernels in use, said once
        print(f"could not build the ahead-of-time kernels ({type(error).__name__}: {error}).\n"
              "The solver runs on numba's JIT kernels instead (about 0.9 s more at every start). "
              "Fix: install a C compiler (gcc) and setuptools, then run 'make kernels' again.", file=sys.stderr)
        return 1
    print(f"built {path.name} in {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
