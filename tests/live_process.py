"""`ifdt stream` as a process of the tests: started, waited for, finished, its rows compared."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from helpers import CLI_CHILD
from ifdt_cli.live.messages import lines_in_time_order

LAYOUT = "dyad-120-60-120-60"
#: the longest any one stream process may take here [s]
LIMIT_S = 120
#: columns that must be equal to the batch's (solve_us is a timing; runner_up and margin may be
#: revised backwards by the batch after a switch: see test_online.py)
SAME = ["sample", "t", "t_ns", "method", "contact", "f_x", "f_y", "f_z", "fc_x", "fc_y", "fc_z", "fm_x", "fm_y",
        "fm_z", "status", "objective", "bound_violation", "iterations", "upper_bound", "gap", "certified", "switch"]


def start(tmp_path: Path, *args: str, stdin=subprocess.DEVNULL, env=None, layout: str = LAYOUT,
          output: str = "live.parquet") -> subprocess.Popen:
    """`ifdt stream --layout layout -o tmp_path/output --format json ARGS` started."""
    command = [sys.executable, "-c", CLI_CHILD, "stream", "--layout", layout,
               "-o", str(tmp_path / output), "--format", "json", *args]
    return subprocess.Popen(command, stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, **(env or {})})


def wait_listening(process: subprocess.Popen) -> list[str]:
    """stderr lines up to the one that says the source is ready (read on a thread, bounded)."""
    seen: list[str] = []
    ready = threading.Event()

    def read():
        for raw in process.stderr:
            seen.append(raw.decode(errors="replace"))
            if seen[-1].startswith("listening:"):
                ready.set()
                return

    threading.Thread(target=read, daemon=True).start()
    if not ready.wait(LIMIT_S):
        process.kill()
        raise AssertionError("the stream never said it listens: " + "".join(seen))
    return seen


def finish(process: subprocess.Popen) -> dict:
    """The stream's JSON summary once it ended by itself (its stdin closed first, if a pipe)."""
    if process.stdin is not None and process.stdin.closed:
        process.stdin = None          # communicate would flush it
    out, err = process.communicate(timeout=LIMIT_S)
    assert process.returncode == 0, err.decode()
    assert b"Traceback" not in err
    return json.loads(out)


def assert_equal(table, expected) -> None:
    assert len(table) == len(expected)
    for column in SAME:
        ours, theirs = table[column].to_numpy(), expected[column].to_numpy()
        if ours.dtype.kind == "f":
            np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-12, equal_nan=True, err_msg=column)
        else:
            np.testing.assert_array_equal(ours.astype(str), theirs.astype(str), err_msg=column)


def lines_of(trial) -> list[bytes]:
    """A trial's readings as JSON lines, in time order."""
    return [line for _, line in lines_in_time_order(trial.streams)]


#: liblsl's configuration for the tests: found on this machine only, IPv4
LSL_LOOPBACK = "[multicast]\nResolveScope = machine\n[ports]\nIPv6 = disable\n"


def lsl_config(folder: Path) -> Path:
    """liblsl's configuration file for the loopback, set for this process (liblsl reads it once,
    at its first use) and to be given to the stream's (LSLAPICFG)."""
    config = folder / "lsl.cfg"
    config.write_text(LSL_LOOPBACK)
    os.environ["LSLAPICFG"] = str(config)
    return config


def push_lsl(outlet, values: np.ndarray, stamps: np.ndarray) -> None:
    """Samples (K, channels) at LSL timestamps [s] through an outlet, 50 at a time, paced."""
    for k in range(0, len(stamps), 50):
        outlet.push_chunk(values[k:k + 50].tolist(), stamps[k:k + 50].tolist())
        time.sleep(0.01)
