"""Bad samples inside good logs, faults while writing, interruptions and re-runs.

A bad sample keeps its rows (status ``missing`` or ``failed``), the rest of the log is
processed, and the run ends with one line counting each status. A run that is interrupted (by
one signal or several) or whose disk fills up leaves nothing under the final name, no temporary
file, and an earlier result as it was; one that is repeated gives the same data.
"""

from __future__ import annotations

import errno
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ifdt_cli.atomic as atomic
import ifdt_cli.methods.ifdt as ifdt_method
import ifdt_cli.pipeline as pipeline
import ifdt_cli.results as results
import ifdt_cli.solvers.engine as engine
import ifdt_cli.solvers.ipopt as ipopt
from ifdt_cli.grasp import grasp_matrix
from ifdt_cli.layout import load_layout, parse_layout
from ifdt_cli.methods import METHODS, decompose
from ifdt_cli.pipeline import load_trial
from ifdt_cli.model import Stream
from ifdt_cli.results import read_results
from ifdt_cli.simulate import simulate_trial
from ifdt_cli.solvers.ipopt import LocalSolution
from ifdt_cli.io import write_log

from helpers import CTRL_C_TAKEN, SAMPLES, TRIPOD, invoke

STATUS_LINE = re.compile(r"(\d+) samples: ((?:\d+ (?:ok|empty|failed|missing)(?:, )?)+)")


def decompose_cli(log: Path, out: Path, *args) -> pd.DataFrame:
    """Run `ifdt decompose` on one log; check the status line against the table written."""
    result = invoke("decompose", log, "-o", out, "--no-progress", "--jobs", "1", *args)
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output
    frame, _ = read_results(out)
    line = STATUS_LINE.search(result.stdout)
    assert line, result.stdout
    per_sample = frame.groupby("sample")["status"].first()
    counts = {s: int(n) for n, s in re.findall(r"(\d+) (\w+)", line.group(2))}
    assert counts == per_sample.value_counts().to_dict() and int(line.group(1)) == len(per_sample)
    # every sample keeps one row per contact, whatever its status
    assert (frame.groupby("sample").size() == len(TRIPOD.pads)).all()
    assert list(per_sample.index) == list(range(len(per_sample)))
    return frame


def assert_rows_consistent(frame: pd.DataFrame) -> None:
    """ok rows are finite and feasible; other rows carry NaN in fc and fm."""
    ok = frame.status == "ok"
    fc = frame[["fc_x", "fc_y", "fc_z"]].to_numpy()
    fm = frame[["fm_x", "fm_y", "fm_z"]].to_numpy()
    assert np.isfinite(fc[ok]).all() and np.isfinite(fm[ok]).all()
    assert np.isnan(fc[~ok]).all() and np.isnan(fm[~ok]).all()
    for _, rows in frame[ok].groupby("sample"):
        f = rows[["f_x", "f_y", "f_z"]].to_numpy()
        c = rows[["fc_x", "fc_y", "fc_z"]].to_numpy()
        scale = np.abs(f).max()
        assert np.abs(grasp_matrix(rows[["r_x", "r_y", "r_z"]].to_numpy()) @ c.ravel()).max() <= 1e-9 * scale
        assert np.all(np.sum(c * c, 1) - np.sum(f * c, 1) <= 1e-9 * scale**2)


def statuses(frame: pd.DataFrame) -> np.ndarray:
    return frame.groupby("sample")["status"].first().to_numpy()


def seconds(frame: pd.DataFrame) -> np.ndarray:
    return frame.groupby("sample")["t"].first().to_numpy()


@pytest.fixture(scope="module")
def sim():
    return simulate_trial(TRIPOD, duration_s=1.0, rate_hz=100.0, seed=3)


def with_values(streams: dict[int, Stream], pad: int, index, value: float) -> dict[int, Stream]:
    """A copy of the streams with one reading (or one component of it) replaced."""
    streams = dict(streams)
    values = streams[pad].values.copy()
    values[index] = value
    streams[pad] = Stream(t_ns=streams[pad].t_ns, values=values)
    return streams


# --- bad samples inside a good file --------------------------------------------------------

@pytest.mark.parametrize("name", ["log.csv", "log.mcap"])
def test_nan_and_inf_readings_are_missing_and_the_rest_is_decomposed(tmp_path, sim, name):
    streams = with_values(sim.streams, 2, 30, np.nan)
    streams = with_values(streams, 3, (60, 1), np.inf)
    streams = with_values(streams, 1, (80, 2), -np.inf)
    log = write_log(tmp_path / name, streams, TRIPOD)
    frame = decompose_cli(log, tmp_path / "out.parquet")
    assert_rows_consistent(frame)
    status, t = statuses(frame), seconds(frame)
    t_ns = frame.groupby("sample")["t_ns"].first().to_numpy()
    near = np.zeros(len(t_ns), dtype=bool)       # samples interpolated from a bad reading
    for pad, k in ((2, 30), (3, 60), (1, 80)):
        stamps = streams[pad].t_ns
        near |= (t_ns > stamps[k - 1]) & (t_ns < stamps[k + 1])
    assert set(status[near]) == {"missing"} and 3 <= np.sum(status == "missing") <= 9
    assert set(status[~near][1:-1]) == {"ok"}                # ends: the pads' clocks differ
    assert len(t) > 90
    # the measured force of the pads that did read is kept on the missing sample's rows
    rows = frame[(frame["sample"] == np.flatnonzero(near)[0]) & (frame["contact"] != 2)]
    assert np.isfinite(rows[["f_x", "f_y", "f_z"]].to_numpy()).all()


def test_pad_that_drops_out_for_a_while(tmp_path, sim):
    stream = sim.streams[2]
    keep = (stream.t_ns < 0.3e9) | (stream.t_ns > 0.6e9)
    streams = {**sim.streams, 2: Stream(t_ns=stream.t_ns[keep], values=stream.values[keep])}
    frame = decompose_cli(write_log(tmp_path / "gap.csv", streams, TRIPOD), tmp_path / "gap.parquet")
    assert_rows_consistent(frame)
    status = statuses(frame)
    t_ns = frame.groupby("sample")["t_ns"].first().to_numpy()
    assert set(status[(t_ns > 0.33e9) & (t_ns < 0.57e9)]) == {"missing"}
    assert set(status[(t_ns > 0.05e9) & (t_ns < 0.27e9)]) == {"ok"}
    assert set(status[(t_ns > 0.63e9) & (t_ns < 0.95e9)]) == {"ok"}


def test_saturated_sensor(tmp_path, sim):
    log = write_log(tmp_path / "sat.mcap", sim, TRIPOD)
    plain = load_trial(log)
    rotation = np.array([p.rotation for p in TRIPOD.pads])
    raw = np.einsum("nji,snj->sni", rotation, plain.forces)          # back to the pad frames
    limit = float(np.quantile(np.abs(raw).max(axis=(1, 2)), 0.8))
    layout = tmp_path / "sat.yaml"
    layout.write_text(TRIPOD.yaml_text.replace("dims: 3", f"dims: 3\nsaturation_n: {limit!r}"))
    frame = decompose_cli(log, tmp_path / "sat.parquet", "--layout", layout)
    assert_rows_consistent(frame)
    saturated = np.any(np.abs(raw) >= limit, axis=(1, 2))
    assert 5 < saturated.sum() < len(saturated) - 5
    unknown = saturated | ~np.all(np.isfinite(plain.forces), axis=(1, 2))
    missing = statuses(frame) == "missing"
    # every sample with a saturated reading is missing; so may be its neighbours, which the
    # saturated raw reading would otherwise have been interpolated into (never further away)
    assert np.all(missing[unknown])
    assert np.all(unknown[missing] | np.convolve(unknown, [1, 1, 1], mode="same")[missing].astype(bool))
    assert set(statuses(frame)) <= {"ok", "missing"}


def test_ipopt_failure_on_one_sample_does_not_stop_the_run_and_the_next_starts_cold(tmp_path, sim, monkeypatch):
    # The IPOPT proposer warm-starts each sample from the previous one; after a failure it must
    # start cold (no multipliers), never from the failed point.
    calls: list[bool] = []
    real = ipopt.solve_local
    proposing: list[bool] = []                          # set while the IPOPT proposer runs
    propose_ipopt = engine.SOLVERS["ipopt"]

    def tracked(*args):
        proposing.append(True)
        try:
            return propose_ipopt(*args)
        finally:
            proposing.pop()

    def flaky(forces, basis, z0, lam_g0=None):
        local = real(forces, basis, z0, lam_g0)
        if not proposing:
            return local                                # a local solve of the global search
        calls.append(lam_g0 is not None)
        if len(calls) == 6:                             # the 6th sample fails, with garbage
            return LocalSolution(z=np.full_like(local.z, np.nan), lam_g=np.full_like(local.lam_g, 1e300),
                                 status="failed", iterations=200, seconds=0.0)
        return local

    monkeypatch.setitem(engine.SOLVERS, "ipopt", tracked)
    monkeypatch.setattr(ipopt, "solve_local", flaky)
    log = write_log(tmp_path / "f.mcap", sim, TRIPOD)
    frame = decompose_cli(log, tmp_path / "f.parquet", "--solver", "ipopt")
    assert len(calls) >= 50
    assert calls[4] and not calls[6] and calls[7]      # warm before, cold right after, warm again
    # The engine keeps the relaxation's (feasible) candidate for the failed sample and certifies
    # it where the bound is met, so the sample is not lost; every row stays feasible.
    assert_rows_consistent(frame)
    monkeypatch.setattr(ipopt, "solve_local", real)
    reference = decompose_cli(log, tmp_path / "ref.parquet", "--solver", "ipopt")
    np.testing.assert_array_equal(statuses(frame), statuses(reference))
    later = frame["sample"] > 8
    np.testing.assert_allclose(frame.loc[later, "fc_x"], reference.loc[later, "fc_x"], atol=1e-7)


def test_a_sample_without_a_finite_solution_is_failed_and_the_rest_stand(tmp_path, sim, monkeypatch):
    real = ifdt_method.solve_ifdt

    def broken(forces, *args, **kwargs):
        out = real(forces, *args, **kwargs)
        out.compensating[10] = np.nan                  # sample 10 of the valid ones has no solution
        return out

    monkeypatch.setattr(ifdt_method, "solve_ifdt", broken)
    log = write_log(tmp_path / "b.mcap", sim, TRIPOD)
    frame = decompose_cli(log, tmp_path / "b.parquet")
    assert_rows_consistent(frame)
    status = statuses(frame)
    valid = np.flatnonzero(status != "missing")
    assert status[valid[10]] == "failed" and np.sum(status == "failed") == 1
    rows = frame[frame["sample"] == valid[10]]
    assert np.isfinite(rows[["f_x", "f_y", "f_z"]].to_numpy()).all()
    assert rows["objective"].isna().all() and rows["bound_violation"].isna().all()
    assert set(status[valid[11:]]) == {"ok"}


def test_decompose_hides_non_finite_samples_from_the_method_and_restarts_after_them(monkeypatch):
    seen = {}
    method = METHODS["vl"]
    real = method.solve

    def spy(forces, contact_positions, restart, **options):
        seen["forces"], seen["restart"] = forces.copy(), restart.copy()
        return real(forces, contact_positions, restart, **options)

    monkeypatch.setattr(method, "solve", spy)
    forces = np.ones((6, 3, 3))
    forces[1, 0, 0], forces[2, 1, 2], forces[4, 2, 1] = np.nan, np.inf, -np.inf
    result = decompose(forces, TRIPOD.contact_positions, "vl")
    np.testing.assert_array_equal(result.status, ["ok", "missing", "missing", "ok", "missing", "ok"])
    assert np.isfinite(seen["forces"]).all() and len(seen["forces"]) == 3
    np.testing.assert_array_equal(seen["restart"], [True, True, True])
    assert np.isnan(result.compensating[[1, 2, 4]]).all() and np.isnan(result.objective[[1, 2, 4]]).all()


@pytest.mark.parametrize("magnitude", [1e150, 1e-150, 1e-300, 5e-324, 1e300])
def test_extreme_magnitudes_stay_feasible_without_warnings(sim, magnitude):
    forces = np.array([sim.truth["pad_force"][k] for k in range(0, 100, 20)]) * magnitude
    with np.errstate(over="raise", invalid="raise", divide="raise"):   # no warning anywhere
        result = decompose(forces, TRIPOD.contact_positions, "ifdt")
    assert (result.status == "ok").all()
    scale = np.abs(forces).max(axis=(1, 2))[:, None, None]
    f, fc = forces / scale, result.compensating / scale
    assert np.isfinite(fc).all()
    w = grasp_matrix(TRIPOD.contact_positions)
    assert np.abs(fc.reshape(len(fc), -1) @ w.T).max() <= 1e-9
    assert (np.sum(fc * fc, axis=2) - np.sum(f * fc, axis=2)).max() <= 1e-9
    assert not np.isnan(result.diagnostics["gap"]).any()
    if magnitude >= 1e-300:                        # subnormal forces are zero: f_c = 0 exactly
        reference = decompose(forces / magnitude, TRIPOD.contact_positions, "ifdt")
        np.testing.assert_allclose(fc, reference.compensating / (scale / magnitude), atol=1e-7)
        np.testing.assert_allclose(result.diagnostics["gap"], reference.diagnostics["gap"], atol=1e-6)
    else:
        assert (result.compensating == 0).all()


# --- nothing half-written --------------------------------------------------------------------

def no_temporaries(folder: Path) -> bool:
    return not list(folder.glob(".*.part"))


def test_ctrl_c_during_the_decomposition_leaves_no_result(tmp_path, sim, monkeypatch):
    calls = []
    method = METHODS["ifdt"]
    real = method.solve

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "CHUNK", 20)
    monkeypatch.setattr(method, "solve", interrupted)
    log = write_log(tmp_path / "log.csv", sim, TRIPOD)
    result = invoke("decompose", log, "--no-progress", "--jobs", "1")
    assert result.exit_code == 130
    assert result.stderr == "ifdt: interrupted; no result was written under its final name.\n"
    assert not (tmp_path / "log.ifdt.parquet").exists() and no_temporaries(tmp_path)


@pytest.mark.parametrize("fault", [KeyboardInterrupt(), OSError(28, "No space left on device")])
def test_fault_while_writing_leaves_the_earlier_result_untouched(tmp_path, sim, monkeypatch, fault):
    log = write_log(tmp_path / "log.mcap", sim, TRIPOD)
    out = tmp_path / "log.ifdt.parquet"
    assert invoke("decompose", log, "--no-progress", "--jobs", "1", "--method", "vl").exit_code == 0
    before = out.read_bytes()
    real = results.ResultSink.close

    def half(sink, *args, **kwargs):
        real(sink, *args, **kwargs)                 # a temporary file that is not the result...
        raise fault                                 # ...and then the fault

    monkeypatch.setattr(results.ResultSink, "close", half)
    result = invoke("decompose", log, "--no-progress", "--jobs", "1")
    if isinstance(fault, KeyboardInterrupt):
        assert result.exit_code == 130 and "interrupted; no result was written" in result.stderr
    else:
        assert result.exit_code == 2
        assert result.stderr == f"ifdt: error: {out}: {NO_SPACE.format('result')}\n"
    assert out.read_bytes() == before and no_temporaries(tmp_path)


NO_SPACE = ("no space left on device while writing the {}. Fix: free space on that disk, or choose another "
            "location with -o; an earlier file of that name is left as it was.")


@pytest.fixture
def full_disk(monkeypatch):
    """Every temporary file a writer opens is /dev/full, where each write fails with ENOSPC as on
    a full disk (the kernel's error, through the writer's own code: pyarrow, matplotlib, open)."""
    if not Path("/dev/full").exists():
        pytest.skip("needs /dev/full")
    real = atomic._new_temporary

    def on_a_full_disk(*args):
        temp = real(*args)
        os.unlink(temp)
        os.symlink("/dev/full", temp)
        return temp

    monkeypatch.setattr(atomic, "_new_temporary", on_a_full_disk)


@pytest.fixture(scope="module")
def a_result(tmp_path_factory) -> Path:
    """A results file written before the disk is full (module fixtures come first)."""
    out = tmp_path_factory.mktemp("result") / "dyad.ifdt.parquet"
    assert invoke("decompose", SAMPLES / "dyad.mcap", "-o", out, "-m", "vl", "--no-progress").exit_code == 0
    return out


@pytest.mark.parametrize("command,name,what", [
    (["decompose", SAMPLES / "dyad.mcap", "-m", "vl", "--no-progress"], "r.parquet", "result"),
    (["compare", SAMPLES / "dyad.csv", "--methods", "vl,yn", "--no-plot", "--no-progress"], "r.parquet", "result"),
    (["simulate", "--layout", "tripod-120", "--duration", "1"], "log.mcap", "log"),
    (["simulate", "--layout", "tripod-120", "--duration", "1"], "log.csv", "log"),
    (["plot", "RESULT"], "figure.png", "figure"),
    (["summary", "RESULT"], "table.csv", "summary table"),
], ids=["decompose", "compare", "simulate-mcap", "simulate-csv", "plot", "summary"])
def test_every_writer_on_a_full_disk_says_so_and_keeps_the_earlier_file(tmp_path, a_result, full_disk, command,
                                                                          name, what):
    out = tmp_path / name
    out.write_bytes(b"the earlier file")
    result = invoke(*[a_result if arg == "RESULT" else arg for arg in command], "-o", out)
    assert result.exit_code == 2 and result.stderr == f"ifdt: error: {out}: {NO_SPACE.format(what)}\n", result.output
    assert out.read_bytes() == b"the earlier file" and no_temporaries(tmp_path)


def test_input_output_error_while_writing_a_row_group(tmp_path, sim, monkeypatch):
    # a failing disk reports EIO on a write, after the file was opened (pyarrow's own OSError)
    log = write_log(tmp_path / "log.mcap", sim, TRIPOD)
    out = tmp_path / "log.ifdt.parquet"
    out.write_bytes(b"the earlier file")

    def failing(*args, **kwargs):
        raise OSError(errno.EIO, "Error writing bytes to file. Detail: [errno 5] Input/output error")

    monkeypatch.setattr(results.pq.ParquetWriter, "write_table", failing)
    result = invoke("decompose", log, "-m", "vl", "--no-progress", "--jobs", "1")
    assert result.exit_code == 2 and result.stderr == (
        f"ifdt: error: {out}: input/output error (the disk or its connection failed) while writing the result. "
        "Fix: check the disk (or the network file system), or choose another location with -o; an earlier file "
        "of that name is left as it was.\n")
    assert out.read_bytes() == b"the earlier file" and no_temporaries(tmp_path)


CHILD = CTRL_C_TAKEN + """
import pathlib, sys, time
flag = pathlib.Path(sys.argv[1])
where = sys.argv[2]
if where == "work":
    from ifdt_cli.methods import METHODS

    # a chunk is solved on a thread of its own, which a signal cannot cut short (nor a compiled
    # call in any thread): the run stops once the chunk at work has ended
    def stall(*args, **kwargs):
        flag.write_text("working")
        time.sleep(3)
    METHODS["ifdt"].solve = stall
else:
    import ifdt_cli.results as target
    real = target.ResultSink.close

    def stall(sink, *args, **kwargs):
        real(sink, *args, **kwargs)
        flag.write_text("written")
        time.sleep(120)
    target.ResultSink.close = stall
from ifdt_cli.cli import main
sys.argv = ["ifdt", *sys.argv[3:]]
main()
"""


def run_and_kill(tmp_path: Path, log: Path, where: str, sig: int) -> tuple[int, str, Path]:
    """Start `ifdt decompose` in a process that stalls at `where`, send it `sig` there."""
    flag = tmp_path / f"flag-{where}-{sig}"
    out = tmp_path / "killed.parquet"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(flag), where, "decompose", str(log),
                              "-o", str(out), "--no-progress", "--jobs", "1"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not flag.exists():
            assert child.poll() is None, child.communicate()
            assert time.monotonic() < deadline, "the child never got to work"
            time.sleep(0.05)
        child.send_signal(sig)
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    return child.returncode, err, out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_kill_during_the_work_leaves_no_result_and_says_so(tmp_path, sim, sig):
    # a kill, or the terminal closing (SIGHUP), cleans up like Ctrl-C
    log = write_log(tmp_path / "log.csv", sim, TRIPOD)
    code, err, out = run_and_kill(tmp_path, log, "work", sig)
    assert code == 130 and "ifdt: interrupted; no result was written under its final name." in err
    assert "Traceback" not in err
    assert not out.exists() and no_temporaries(tmp_path)


def test_kill_during_the_write_leaves_nothing_under_the_final_name(tmp_path, sim):
    log = write_log(tmp_path / "log.csv", sim, TRIPOD)
    code, err, out = run_and_kill(tmp_path, log, "write", signal.SIGTERM)
    assert code == 130 and not out.exists() and no_temporaries(tmp_path)
    # SIGKILL cannot be caught: the temporary file stays, but never under the final name; the
    # next run on that output removes it and does not read it
    for where in ("work", "write"):
        code, _, out = run_and_kill(tmp_path, log, where, signal.SIGKILL)
        assert code == -signal.SIGKILL and not out.exists()
        assert len(list(tmp_path.glob(f".{out.name}.*.part"))) == 1
        frame = decompose_cli(log, out)
        assert len(frame) == 3 * frame["sample"].nunique() and no_temporaries(tmp_path)
        out.unlink()


SIGNALLED_CHILD = CTRL_C_TAKEN + """
import pathlib, sys, time
import ifdt_cli.pipeline as pipeline
import ifdt_cli.results as results
from ifdt_cli.methods import METHODS

flag = pathlib.Path(sys.argv[1])
pipeline.CHUNK = 40                  # many chunks, each a little slow, and a row group every 3:
results.ROW_GROUP_ROWS = 360         # signals land in the work, in the writes and between them
real = METHODS["vl"].solve


def slow(*args, **kwargs):
    flag.touch()
    time.sleep(0.2)
    return real(*args, **kwargs)


METHODS["vl"].solve = slow
from ifdt_cli.cli import main
sys.argv = ["ifdt", *sys.argv[2:]]
main()
"""
STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def signal_runs(tmp_path: Path, runs: int, logs: list[Path], *args: str, seed: int) -> list[tuple]:
    """`runs` runs of `ifdt decompose LOGS ARGS` side by side, each sent two or three stop signals
    at random moments once its work has begun: per run (exit code, stderr, output folder, signals)."""
    rng = np.random.default_rng(seed)
    plans = [([STOPS[i] for i in rng.integers(0, 3, size=rng.integers(2, 4))], rng.uniform(0, 0.5),
              rng.uniform(0, 0.05, size=3)) for _ in range(runs)]
    done: list[tuple] = [None] * runs

    def run(k: int) -> None:
        sent, delay, gaps = plans[k]
        folder = tmp_path / f"run{k}"
        folder.mkdir()
        flag = folder / "working"
        child = subprocess.Popen([sys.executable, "-c", SIGNALLED_CHILD, str(flag), "decompose", *map(str, logs),
                                  "-o", str(folder / ("out" if len(logs) > 1 else "out.parquet")), "-m", "vl",
                                  "--no-progress", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 120
            while not flag.exists() and child.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(delay)
            for sig, gap in zip(sent, gaps):
                if child.poll() is None:
                    child.send_signal(sig)
                time.sleep(gap)
            _, err = child.communicate(timeout=60)
            done[k] = (child.returncode, err, folder, [signal.Signals(s).name for s in sent])
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()

    threads = [threading.Thread(target=run, args=(k,)) for k in range(runs)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return done


@pytest.fixture(scope="module")
def long_log(tmp_path_factory) -> Path:
    """A log whose decomposition in SIGNALLED_CHILD takes longer than any test waits (75 chunks of
    0.2 s, each log)."""
    trial = simulate_trial(TRIPOD, duration_s=30.0, rate_hz=100.0, seed=5)
    return write_log(tmp_path_factory.mktemp("long") / "long.mcap", trial, TRIPOD)


def assert_stopped_cleanly(runs: list[tuple]) -> None:
    for code, err, folder, sent in runs:
        assert code == 130, (sent, code, err)
        assert err.endswith("ifdt: interrupted; no result was written under its final name.\n"), (sent, err)
        assert "Traceback" not in err and "race condition" not in err, (sent, err)
        assert not list(folder.rglob("*.parquet")) and no_temporaries(folder), (sent, list(folder.rglob("*")))


def test_two_or_three_signals_at_random_moments_stop_cleanly_every_time(tmp_path, long_log):
    # a second Ctrl-C, or TERM after TERM from a scheduler, must not cut the clean-up short
    assert_stopped_cleanly(signal_runs(tmp_path, 8, [long_log], "--jobs", "1", seed=1))


def test_signals_stop_the_pool_workers_and_remove_their_temporaries(tmp_path, long_log):
    # two logs with --jobs 2: each worker writes its own result, which the stop removes
    second = tmp_path / "second.mcap"
    second.write_bytes(long_log.read_bytes())
    assert_stopped_cleanly(signal_runs(tmp_path, 3, [long_log, second], "--jobs", "2", seed=2))


STALE_CHILD = """
import os, sys
from pathlib import Path
from ifdt_cli.atomic import replaced_atomically

print(replaced_atomically(Path(sys.argv[1]), "result").__enter__())
sys.stdout.flush()
os._exit(0)                # no cleanup, as after SIGKILL
"""


def test_only_temporaries_whose_owner_is_gone_are_removed(tmp_path):
    from ifdt_cli.atomic import probe_writable, replaced_atomically

    target = tmp_path / "r.parquet"
    dead = Path(subprocess.run([sys.executable, "-c", STALE_CHILD, str(target)], capture_output=True, text=True,
                               check=True).stdout.strip())
    pid, machine = re.search(r"\.(\d+)-([0-9a-f]{8})\.", dead.name).groups()
    elsewhere = dead.with_name(dead.name.replace(f"{pid}-{machine}", f"{pid}-{'0' * 8}"))   # another host's
    elsewhere.write_bytes(b"")
    unrelated = tmp_path / f".r.parquet.old.{pid}-{machine}.abcdefgh.part"                # another target's
    unrelated.write_bytes(b"")
    with replaced_atomically(target, "result") as live:       # a run still at work
        probe_writable(target)                                 # the next run's first step
        assert Path(live).exists() and elsewhere.exists() and unrelated.exists() and not dead.exists()


def test_an_older_versions_temporaries_are_removed_by_their_age(tmp_path):
    # older versions named them .<name>.<8 random>.part, without their owner: a day untouched is over
    from ifdt_cli.atomic import LEGACY_AGE, probe_writable

    target = tmp_path / "r.parquet"
    old, recent = tmp_path / ".r.parquet.k3j_9a0x.part", tmp_path / ".r.parquet.q8w2e4r6.part"
    other = tmp_path / ".s.parquet.k3j_9a0x.part"                       # another target's
    for path in (old, recent, other):
        path.write_bytes(b"PAR1")
    past = time.time() - LEGACY_AGE - 60
    for path in (old, other):
        os.utime(path, (past, past))
    probe_writable(target)
    assert not old.exists() and recent.exists() and other.exists()


# --- the same input gives the same data -----------------------------------------------------

@pytest.mark.parametrize("solver", ["batch", "ipopt"])
def test_two_runs_give_identical_data(tmp_path, solver):
    trial = simulate_trial(load_layout("dyad-120-60-120-60"), duration_s=0.6, rate_hz=100.0, seed=11)
    log = write_log(tmp_path / "dyad.mcap", trial, trial.layout)
    runs = []
    for k in (1, 2):
        out = tmp_path / f"run{k}.parquet"
        assert invoke("decompose", log, "-o", out, "--no-progress", "--jobs", "1", "--solver", solver).exit_code == 0
        runs.append(read_results(out))
    (first, meta1), (second, meta2) = runs
    timing = ["solve_us"]                      # a measurement, not data
    pd.testing.assert_frame_equal(first.drop(columns=timing), second.drop(columns=timing), check_exact=True)
    assert meta1 == meta2


def test_layout_file_runs_are_reproducible_through_the_library(tmp_path, sim):
    # the same check one layer down, with a layout from YAML and a resampled clock
    log = write_log(tmp_path / "r.csv", sim, TRIPOD)
    layout = parse_layout(TRIPOD.yaml_text)
    a = load_trial(log, layout, rate_hz=80.0)
    b = load_trial(log, layout, rate_hz=80.0)
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    ra, rb = decompose(a.forces, a.contact_positions), decompose(b.forces, b.contact_positions)
    np.testing.assert_array_equal(ra.compensating, rb.compensating)
    np.testing.assert_array_equal(ra.status, rb.status)


ORPHAN_CHILD = """
import pathlib, sys, time
from ifdt_cli.methods import METHODS

flag = pathlib.Path(sys.argv[1])


def stall(*args, **kwargs):
    import os
    (flag.parent / f"worker-{os.getpid()}").write_text("working")
    time.sleep(120)


METHODS["vl"].solve = stall
from ifdt_cli.cli import main
sys.argv = ["ifdt", *sys.argv[2:]]
main()
"""


@contextmanager
def stalled_pool(tmp_path: Path, sim) -> Iterator[tuple[subprocess.Popen, list[int], Path]]:
    """`ifdt decompose` of two logs with --jobs 2, both workers stalled in their work: the
    parent, the workers' pids, the output folder; the parent is killed at the end if need be."""
    logs = [write_log(tmp_path / f"log{k}.csv", sim, TRIPOD) for k in range(2)]
    flags = tmp_path / "flags"
    flags.mkdir()
    out = tmp_path / "out"
    parent = subprocess.Popen([sys.executable, "-c", ORPHAN_CHILD, str(flags / "x"), "decompose", *map(str, logs),
                               "-o", str(out), "-m", "vl", "--jobs", "2", "--no-progress"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while len(list(flags.glob("worker-*"))) < 2:
            assert parent.poll() is None, parent.communicate()
            assert time.monotonic() < deadline, "the workers never got to work"
            time.sleep(0.05)
        yield parent, [int(p.name.split("-")[1]) for p in flags.glob("worker-*")], out
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_workers_die_with_their_parent_even_on_sigkill(tmp_path, sim):
    with stalled_pool(tmp_path, sim) as (parent, workers, _):
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=30)
        deadline = time.monotonic() + 20
        alive = workers
        while alive and time.monotonic() < deadline:
            alive = [pid for pid in alive if Path(f"/proc/{pid}").exists()
                     and "Z" not in Path(f"/proc/{pid}/stat").read_text().split()[2]]
            time.sleep(0.1)
        assert alive == [], f"workers {alive} outlived their parent"


def test_a_worker_killed_from_outside_fails_its_log_and_leaves_no_temporary(tmp_path, sim):
    with stalled_pool(tmp_path, sim) as (parent, workers, out):
        os.kill(workers[0], signal.SIGTERM)
        _, err = parent.communicate(timeout=60)
    assert parent.returncode == 2 and "the worker process ended before the log was done" in err, err
    assert "Traceback" not in err and not list(out.glob("*.parquet")) and no_temporaries(out), err
