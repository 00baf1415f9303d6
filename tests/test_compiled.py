"""The entry kernels compiled ahead of time (`make kernels`) against numba's JIT ones, and the
loader that picks between them (ifdt_cli/solvers/compiled.py)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import DYAD, SAMPLES, root_and_open, simulated_dyad
from ifdt_cli.solvers import compiled

BUILT = compiled.is_fresh()
needs_build = pytest.mark.skipif(not BUILT, reason="the ahead-of-time kernels are not built: run `make kernels`")


@needs_build
def test_the_ahead_of_time_kernels_give_the_jit_kernels_results_bit_for_bit(monkeypatch):
    """The same numba compiles both from the same source with the same options, so every number
    of a solve is identical, the trees' included (the test fails if no sample needed one)."""
    from ifdt_cli.solvers.engine import solve_ifdt

    forces = simulated_dyad(1200, 100.0, seed=11)
    restart = np.zeros(len(forces), dtype=bool)
    assert compiled.kernels().ahead_of_time
    ahead = solve_ifdt(forces, DYAD.contact_positions, restart)
    monkeypatch.setattr(compiled, "kernels", compiled.jit_kernels)
    jit = solve_ifdt(forces, DYAD.contact_positions, restart)
    assert np.count_nonzero(ahead.nodes) >= 5
    assert np.all(ahead.certified)
    for field in ("compensating", "upper_bound", "gap", "certified", "nodes", "runner_up", "margin", "switch",
                  "iterations", "status"):
        np.testing.assert_array_equal(getattr(ahead, field), getattr(jit, field), err_msg=field)


@needs_build
def test_a_run_on_the_built_kernels_imports_neither_numba_nor_scipy(tmp_path):
    """What the build is for: a decomposition that never loads numba, nor scipy.linalg (the
    kernels' eigenvalues are their own, not LAPACK's); the bundled dyad needs trees, so every
    kernel runs."""
    script = (
        "import sys\n"
        "from ifdt_cli.cli import main\n"
        f"sys.argv = ['ifdt', 'decompose', {str(SAMPLES / 'dyad.mcap')!r}, '-o', {str(tmp_path / 'out.parquet')!r},"
        " '--jobs', '1', '--quiet']\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as stop:\n"
        "    assert not stop.code, stop.code\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'scipy', 'llvmlite')))\n"
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "[]"
    assert (tmp_path / "out.parquet").exists()


@needs_build
def test_the_ahead_of_time_kernels_release_the_interpreter_lock():
    """The chunks of one log run in threads (methods/ifdt.py), so the module's kernels must let
    Python run beside them, as the JIT ones (nogil=True) do: while certify_open runs in one
    thread, this one keeps running for most of that time."""
    from ifdt_cli.solvers.problem import CERTIFIED_GAP, split_groups

    forces = simulated_dyad(3000, 100.0, seed=12)
    group = split_groups(forces, DYAD.contact_positions)[0]
    _, z, bound, open_index = root_and_open(group, follows=np.r_[False, np.ones(len(forces) - 1, dtype=bool)])
    carry = np.r_[False, np.ones(open_index.size - 1, dtype=bool)]
    certify_open = compiled.kernels().certify_open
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


def test_the_kernels_own_eigen_decomposition_agrees_with_lapack():
    """kernel._symmetric_eigen (cyclic Jacobi, so that no kernel calls LAPACK) against numpy's
    LAPACK on random symmetric matrices of the kernels' sizes and scales, repeated eigenvalues
    included: ascending eigenvalues, orthonormal eigenvectors, A V = V diag(w)."""
    from ifdt_cli.solvers.kernel import _symmetric_eigen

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
        values = _symmetric_eigen(a, vectors)
        scale = max(np.abs(a).max(), 1e-300)
        np.testing.assert_allclose(values, np.linalg.eigvalsh(a), rtol=0, atol=1e-13 * scale)
        assert np.all(np.diff(values) >= 0)
        np.testing.assert_allclose(vectors.T @ vectors, np.eye(m), rtol=0, atol=1e-13)
        np.testing.assert_allclose(a @ vectors, vectors * values, rtol=0, atol=1e-13 * scale)


def test_a_stale_or_missing_build_and_the_switch_give_the_jit_kernels(monkeypatch, tmp_path):
    """A build from other sources (or none, or a record without its module) is never loaded;
    IFDT_KERNELS=jit turns a fresh one off. The JIT kernels are the same functions the solver
    modules define, and one byte more in any source changes the fingerprint."""
    from ifdt_cli.solvers import basins, bnb, kernel

    def assert_jit():
        compiled.kernels.cache_clear()
        chosen = compiled.kernels()
        assert not chosen.ahead_of_time
        assert (chosen.shor_path, chosen.certify_open, chosen.track_basins) == \
            (kernel.shor_path, bnb.certify_open, basins.track_basins)

    try:
        stale = tmp_path / "stale.json"
        stale.write_text(json.dumps({"fingerprint": "0" * 64, "arguments": {}}))
        for record in (stale, tmp_path / "missing.json"):
            monkeypatch.setattr(compiled, "RECORD", record)
            assert not compiled.is_fresh()
            assert_jit()
        monkeypatch.undo()
        # a fresh record whose module cannot be imported
        monkeypatch.setattr(compiled, "fresh_record", lambda: {"fingerprint": "", "arguments": {}})
        monkeypatch.setattr(compiled, "MODULE", "_no_such_module")
        assert_jit()
        monkeypatch.undo()
        monkeypatch.setenv(compiled.ENV, "jit")
        assert_jit()
        monkeypatch.undo()
        source = tmp_path / "solvers"
        source.mkdir()
        for path in compiled.HERE.glob("*.py"):
            (source / path.name).write_bytes(path.read_bytes())
        monkeypatch.setattr(compiled, "HERE", source)
        before = compiled.fingerprint()
        with open(source / "bnb.py", "a") as handle:
            handle.write("\n")
        assert compiled.fingerprint() != before
    finally:
        monkeypatch.undo()
        compiled.kernels.cache_clear()


@needs_build
def test_a_call_with_other_argument_types_goes_to_the_jit_twin():
    """The module's wrappers do not check dtypes or layouts (an int32 index array crashed the
    process), so a call with other types than the exported ones goes to the JIT kernel, which
    compiles a version for them: the same results, no crash."""
    from ifdt_cli.solvers.problem import CERTIFIED_GAP, split_groups

    assert compiled.kernels().ahead_of_time
    forces = simulated_dyad(300, 100.0, seed=13)
    group = split_groups(forces, DYAD.contact_positions)[0]
    _, z, bound, open_index = root_and_open(group)
    assert open_index.size > 0
    carry = np.zeros(open_index.size, dtype=bool)
    certify_open = compiled.kernels().certify_open
    exported = certify_open(group.blocks, group.forces, open_index, carry, bound, z, 2000, CERTIFIED_GAP)
    # one mismatch end to end (each makes the JIT compile a version: the others are checked below)
    again = certify_open(group.blocks, group.forces, open_index.astype(np.int32), carry, bound, z, 2000,
                         CERTIFIED_GAP)
    for mine, theirs in zip(exported, again):
        np.testing.assert_array_equal(mine, theirs)
    # what the check lets through to the module: these dtypes, dimensions, C layout, scalar kinds
    forces = np.zeros((4, 3, 2))
    assert compiled._fits(forces, (np.dtype("float64"), 3))
    for other in (np.asfortranarray(forces), forces[:, :, ::2], forces.astype(np.float32), forces[0], list(forces)):
        assert not compiled._fits(other, (np.dtype("float64"), 3))
    assert compiled._fits(7, (np.dtype("int64"), 0)) and compiled._fits(np.int32(7), (np.dtype("int64"), 0))
    assert not compiled._fits(True, (np.dtype("int64"), 0)) and not compiled._fits(7.0, (np.dtype("int64"), 0))
    assert compiled._fits(1e-6, (np.dtype("float64"), 0)) and not compiled._fits(1, (np.dtype("float64"), 0))
    assert compiled._fits(np.bool_(True), (np.dtype("bool"), 0)) and not compiled._fits(1, (np.dtype("bool"), 0))
