"""The compiled kernels (numba's JIT, ifdt_cli/solvers/kernels/) against their numpy and LAPACK
references, their loader (ifdt_cli/solvers/compiled.py), and what a command imports at start."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from helpers import DYAD, SAMPLES, root_and_open, simulated_dyad
from ifdt_cli.solvers import compiled


def test_the_compiled_root_path_is_the_numpy_reference():
    """shor_path without the log det term and the polish runs the Newton path of
    relaxation.shor_bound_numpy: the same bounds, multipliers and step counts on a dyad trial,
    sample by sample (batched numpy and per-sample loops differ only by rounding)."""
    from ifdt_cli.solvers.problem import split_groups
    from ifdt_cli.solvers.relaxation import MAX_ITER, shor_bound, shor_bound_numpy

    group = split_groups(simulated_dyad(300, 100.0, seed=14), DYAD.contact_positions)[0]
    compiled_path = shor_bound(group.blocks, group.forces, polish=False, logdet=False, max_iter=MAX_ITER)
    reference = shor_bound_numpy(group.blocks, group.forces)
    np.testing.assert_allclose(compiled_path.upper_bound, reference.upper_bound, rtol=1e-9)
    np.testing.assert_allclose(compiled_path.multipliers, reference.multipliers, rtol=1e-6, atol=1e-9)
    assert np.mean(compiled_path.iterations == reference.iterations) > 0.95


def test_the_kernels_own_eigen_decomposition_agrees_with_lapack():
    """linalg.symmetric_eigen (cyclic Jacobi, so that no kernel calls LAPACK) against numpy's
    LAPACK on random symmetric matrices of the kernels' sizes and scales, repeated eigenvalues
    included: ascending eigenvalues, orthonormal eigenvectors, A V = V diag(w)."""
    from ifdt_cli.solvers.kernels.linalg import symmetric_eigen

    rng = np.random.default_rng(7)
    for trial in range(400):
        m = int(rng.integers(1, 19))
        if trial % 4 == 0:   # eigenvalues repeated (small integers), in a random basis
            basis, _ = np.linalg.qr(rng.normal(size=(m, m)))
            a = basis @ np.diag(np.round(rng.normal(size=m))) @ basis.T
        else:
            a = rng.normal(size=(m, m)) * 10.0 ** rng.uniform(-6, 6)
        a = 0.5 * (a + a.T)
        vectors = np.empty((m, m))
        values = symmetric_eigen(a, vectors)
        scale = max(np.abs(a).max(), 1e-300)
        np.testing.assert_allclose(values, np.linalg.eigvalsh(a), rtol=0, atol=1e-13 * scale)
        assert np.all(np.diff(values) >= 0)
        np.testing.assert_allclose(vectors.T @ vectors, np.eye(m), rtol=0, atol=1e-13)
        np.testing.assert_allclose(a @ vectors, vectors * values, rtol=0, atol=1e-13 * scale)


def test_the_entry_kernels_release_the_interpreter_lock():
    """The chunks of one log run in threads (methods/ifdt.py), so the entry kernels must let
    Python run beside them (nogil=True): while certify_open runs in one thread, this one keeps
    running for most of that time."""
    from ifdt_cli.solvers.problem import CERTIFIED_GAP, split_groups

    forces = simulated_dyad(3000, 100.0, seed=12)
    group = split_groups(forces, DYAD.contact_positions)[0]
    _, z, bound, open_index = root_and_open(group, follows=np.r_[False, np.ones(len(forces) - 1, dtype=bool)])
    carry = np.r_[False, np.ones(open_index.size - 1, dtype=bool)]
    certify_open = compiled.kernel("certify_open")
    running = threading.Event()
    span = {}

    def work():
        running.set()
        started = time.perf_counter()
        certify_open(group.blocks, group.forces, open_index, carry, bound, z, 2000, CERTIFIED_GAP)
        span["kernel"] = time.perf_counter() - started
        running.clear()

    thread = threading.Thread(target=work)
    thread.start()
    running.wait()
    first = time.perf_counter()
    last = first
    while running.is_set():
        last = time.perf_counter()
    thread.join()
    assert span["kernel"] > 0.05
    assert last - first >= 0.5 * span["kernel"]


def test_the_loader_gives_the_kernels_modules_functions_compiled_for_the_engines_types():
    """kernel(name) is the numba function of its module, compiled for the types of its warm-up
    call, which are the types the engine passes: a solve that needs every entry kernel adds no
    signature to any of them (a stepping caller's, with the kernels' state, is their second)."""
    import importlib

    from ifdt_cli.solvers.engine import solve_ifdt

    for name, module in compiled.ENTRIES.items():
        function = compiled.kernel(name)
        assert function is getattr(importlib.import_module(f"ifdt_cli.solvers.kernels.{module}"), name)
    before = {name: list(compiled.kernel(name).signatures) for name in compiled.ENTRIES}
    assert all(1 <= len(signatures) <= 2 for signatures in before.values())
    result = solve_ifdt(simulated_dyad(400, 100.0, seed=11), DYAD.contact_positions, np.zeros(400, dtype=bool))
    assert np.count_nonzero(result.diagnostics["nodes"]) > 0 and np.all(result.diagnostics["certified"])
    assert {name: list(compiled.kernel(name).signatures) for name in compiled.ENTRIES} == before


def test_the_stepping_variants_are_the_ones_a_stepping_caller_needs():
    """prepare_stepping (what `ifdt stream` runs before it listens) loads each entry's
    second signature, the one with its state: a stepping caller that needs every entry (the
    dyad's open samples and trees) adds none, so it compiles nothing while it streams."""
    from ifdt_cli.online import OnlineDecomposer

    compiled.prepare_stepping()
    before = {name: list(compiled.kernel(name).signatures) for name in compiled.ENTRIES}
    assert all(len(signatures) == 2 for signatures in before.values())
    online = OnlineDecomposer(DYAD)
    steps = [online.step(f) for f in simulated_dyad(400, 100.0, seed=11)]
    assert sum(int(s.decomposition.diagnostics["nodes"][0]) for s in steps) > 0
    assert {name: list(compiled.kernel(name).signatures) for name in compiled.ENTRIES} == before


def test_a_compile_process_fills_the_cache_and_exits_cleanly():
    """`python -m ifdt_cli.solvers.compiled NAME` (what a cold start runs per entry kernel, in
    parallel) compiles or loads that kernel and exits 0; an unknown name fails."""
    done = subprocess.run([sys.executable, "-m", "ifdt_cli.solvers.compiled", "track_basins"], capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    wrong = subprocess.run([sys.executable, "-m", "ifdt_cli.solvers.compiled", "no_such_kernel"], capture_output=True,
                           text=True, timeout=300)
    assert wrong.returncode != 0 and "no_such_kernel" in wrong.stderr


#: what a solver's decomposition imports; -V and --help import not even numpy or the Parquet stack
SOLVER_LIBRARIES = {"numba", "scipy", "casadi", "llvmlite", "pandas", "matplotlib"}
TABLE_LIBRARIES = {"numpy", "pyarrow", "pandas", "yaml"}


@pytest.mark.parametrize("args, absent", [(["-V"], SOLVER_LIBRARIES | TABLE_LIBRARIES),
                                          (["--help"], SOLVER_LIBRARIES | TABLE_LIBRARIES),
                                          (["info", str(SAMPLES / "dyad.mcap")], SOLVER_LIBRARIES)])
def test_commands_that_do_not_solve_import_no_solver_library(args, absent):
    """ifdt -V, --help and info start without numba, scipy, casadi or pandas (each costs a start-up
    of tenths of a second): they are imported only where a decomposition runs."""
    script = ("import sys\n"
              "from ifdt_cli.cli import main\n"
              f"sys.argv = ['ifdt', *{args!r}]\n"
              "try:\n"
              "    main()\n"
              "except SystemExit as stop:\n"
              "    assert not stop.code, stop.code\n"
              f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({sorted(absent)!r})))\n")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "[]"


def test_the_first_runs_estimate_shares_the_cores_among_the_compiles_still_running():
    """Three compiles on two cores: each gets 2/3 of a core until the shortest ends, then the two
    left get a core each; the longest ends after its own time plus the share it gave away."""
    assert compiled.shared_finish([18.0, 21.0, 88.0], 2) == pytest.approx(97.0)
    assert compiled.shared_finish([88.0], 2) == pytest.approx(88.0)          # a core idles
    assert compiled.shared_finish([10.0, 10.0, 10.0, 10.0], 2) == pytest.approx(20.0)
    assert compiled.shared_finish([30.0, 10.0], 1) == pytest.approx(40.0)    # one core: the sum
