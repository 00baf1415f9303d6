"""`ifdt stream` end to end on the loopback: stdin, UDP, ZeroMQ and LSL into a results file.

Each test runs `ifdt stream` as a process and feeds it a simulated dyad from this process; the
written result must equal `ifdt decompose` on a log of the same readings. Every wait is bounded.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers import DYAD, invoke
from live_process import (LAYOUT, LIMIT_S, assert_equal, finish, lines_of, lsl_config, push_lsl, start,
                          wait_listening)

from ifdt_cli.io import write_log
from ifdt_cli.live.messages import decode
from ifdt_cli.pipeline import RunPlan, process_log
from ifdt_cli.simulate import simulate_trial

@pytest.fixture(scope="module")
def trial():
    return simulate_trial(DYAD, duration_s=1.2, rate_hz=1000.0, mass_kg=10.0, seed=7)


@pytest.fixture(scope="module")
def expected(trial, tmp_path_factory):
    """`ifdt decompose` of a log of the trial's readings, as a table."""
    folder = tmp_path_factory.mktemp("batch")
    log = write_log(folder / "dyad.mcap", trial, DYAD)
    process_log(log, RunPlan(layout=LAYOUT))
    return pq.read_table(folder / "dyad.ifdt.parquet").to_pandas()


def test_stdin_pipe_equals_decompose_and_counts_bad_messages(tmp_path, trial, expected):
    """JSON lines on stdin, with bad ones among them (each kind once), give decompose's result of
    the good ones; the bad ones are counted and reported, never a stop."""
    lines = lines_of(trial)
    bad = [b"{not json\n", b'{"pad": 9, "t_ns": 5, "fx": 1, "fy": 0, "fz": 0}\n',
           b'{"pad": 1, "t_ns": 6, "fx": NaN, "fy": 0, "fz": 0}\n',
           b'{"pad": 1, "t_ns": 0, "fx": 1, "fy": 0, "fz": 0}\n']          # before pad 1's readings so far
    fed = lines[:40] + bad + lines[40:]
    process = start(tmp_path, "--source", "-", stdin=subprocess.PIPE)
    out, err = process.communicate(b"".join(fed), timeout=LIMIT_S)
    assert process.returncode == 0, err.decode()
    summary = json.loads(out)
    assert summary["bad_messages"] == {"malformed": 1, "unknown pad": 1, "not finite": 1, "backwards": 1}
    assert summary["ended"] == "end of input"
    assert err.decode().count("bad message (") == 4
    assert_equal(pq.read_table(tmp_path / "live.parquet").to_pandas(), expected)


def test_a_read_that_ends_with_a_bad_message_keeps_its_readings(tmp_path, trial, expected):
    """Readings and then a bad line in one read (the source hands them over together): the
    readings are aligned with the read's arrival, the bad line is counted, the stream goes on."""
    lines = lines_of(trial)
    process = start(tmp_path, "--source", "-", stdin=subprocess.PIPE)
    wait_listening(process)
    process.stdin.write(b"".join(lines[:40]) + b"{not json\n")
    process.stdin.flush()
    time.sleep(0.5)
    out, err = process.communicate(b"".join(lines[40:]), timeout=LIMIT_S)
    assert process.returncode == 0, err.decode()
    summary = json.loads(out)
    assert summary["bad_messages"] == {"malformed": 1} and summary["ended"] == "end of input"
    assert_equal(pq.read_table(tmp_path / "live.parquet").to_pandas(), expected)


def test_simulate_jsonl_pipes_into_stream(tmp_path):
    """`ifdt simulate --format jsonl` writes what `ifdt stream --source -` reads, in time order."""
    result = invoke("simulate", "--layout", "tripod-120", "--duration", "0.2", "--rate", "200", "--format", "jsonl")
    assert result.exit_code == 0, result.output
    readings = [decode(line.encode()) for line in result.stdout.splitlines()]
    times = [r.t_ns for r in readings]
    assert times == sorted(times) and {r.pad for r in readings} == {1, 2, 3}
    assert len(readings) > 3 * 30


def test_sigint_mid_stream_leaves_every_sample_received(tmp_path, trial, tmp_path_factory):
    """Ctrl-C while the input is still open: the file is finished and renamed, with every sample
    of the readings received so far, decomposed as decompose decomposes them."""
    lines = lines_of(trial)
    half = lines[: len(lines) // 2]
    process = start(tmp_path, "--source", "-", stdin=subprocess.PIPE)
    wait_listening(process)
    process.stdin.write(b"".join(half))
    process.stdin.flush()
    time.sleep(1.5)                 # read by now (a few ms of work); the pipe stays open
    process.send_signal(signal.SIGINT)
    process.wait(LIMIT_S)           # before stdin closes (communicate closes it): no end of input first
    summary = finish(process)
    assert summary["ended"] == "interrupted"
    # the readings sent, as a log of their own, decomposed in batch
    part = {pad: s for pad, s in _streams_of(half).items()}
    folder = tmp_path_factory.mktemp("half")
    log = write_log(folder / "half.mcap", part, DYAD)
    process_log(log, RunPlan(layout=LAYOUT))
    assert_equal(pq.read_table(tmp_path / "live.parquet").to_pandas(),
                  pq.read_table(folder / "half.ifdt.parquet").to_pandas())
    assert not [p for p in tmp_path.iterdir() if p.name.endswith((".part", ".journal.arrows"))]


def _streams_of(lines: list[bytes]):
    from ifdt_cli.model import Stream

    readings = [decode(line) for line in lines]
    return {pad: Stream(np.array([r.t_ns for r in readings if r.pad == pad]),
                        np.array([r.values for r in readings if r.pad == pad]))
            for pad in DYAD.pad_ids}


def test_a_flood_gives_dropped_samples_not_a_stall(tmp_path, trial):
    """Samples faster than the solver: past --max-behind they are written with status dropped
    (forces kept), counted in the summary; every sample keeps its row and the stream ends."""
    lines = lines_of(trial)
    process = start(tmp_path, "--source", "-", "--max-behind", "16", stdin=subprocess.PIPE)
    out, err = process.communicate(b"".join(lines), timeout=LIMIT_S)
    assert process.returncode == 0, err.decode()
    summary = json.loads(out)
    table = pq.read_table(tmp_path / "live.parquet").to_pandas()
    per_sample = table.groupby("sample")["status"].first()
    dropped = int((per_sample == "dropped").sum())
    assert dropped == summary["dropped"] > 0
    assert summary["statuses"]["ok"] >= 16
    assert len(per_sample) == summary["samples"] and np.array_equal(per_sample.index, np.arange(len(per_sample)))
    rows = table[table["status"] == "dropped"]
    assert rows[["fc_x", "fm_x"]].isna().all().all() and rows["f_x"].notna().all()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_udp_datagrams(tmp_path, trial, expected):
    port = _free_udp_port()
    process = start(tmp_path, "--source", f"udp:127.0.0.1:{port}", "--idle", "1.5")
    wait_listening(process)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        for k, line in enumerate(lines_of(trial)):
            sender.sendto(line, ("127.0.0.1", port))
            if k % 8 == 7:
                time.sleep(0.001)     # about a 4-pad sensor's pace at 1 kHz: the receive buffer never fills
    summary = finish(process)
    assert summary["ended"] == "nothing came for 1.5 s" and not summary["bad_messages"]
    assert_equal(pq.read_table(tmp_path / "live.parquet").to_pandas(), expected)


def test_zeromq_publisher(tmp_path, trial, expected):
    zmq = pytest.importorskip("zmq")
    publisher = zmq.Context.instance().socket(zmq.XPUB)
    publisher.setsockopt(zmq.SNDHWM, 0)     # a publisher's queue is 1,000 messages by default: then it drops
    port = publisher.bind_to_random_port("tcp://127.0.0.1")
    try:
        process = start(tmp_path, "--source", f"zmq:tcp://127.0.0.1:{port}", "--idle", "1.5")
        wait_listening(process)
        assert publisher.poll(LIMIT_S * 1000), "no subscriber came"
        publisher.recv()              # the subscription: from now on nothing is lost
        lines = lines_of(trial)
        for k in range(0, len(lines), 4):    # one message per sample time: four lines
            publisher.send(b"".join(lines[k:k + 4]))
        summary = finish(process)
    finally:
        publisher.close(0)
    assert not summary["bad_messages"]
    assert_equal(pq.read_table(tmp_path / "live.parquet").to_pandas(), expected)


def test_lsl_outlet(tmp_path, trial):
    """An LSL outlet of 3 channels per pad, the pads sampled together at the LSL timestamps sent."""
    config = lsl_config(tmp_path)
    pylsl = pytest.importorskip("pylsl")
    from ifdt_cli.align import align_streams

    # one clock for all pads: an LSL sample holds every pad's reading
    shared = simulate_trial(DYAD, duration_s=1.2, rate_hz=1000.0, mass_kg=10.0, seed=7, clock_jitter=False)
    aligned = align_streams(shared.streams, DYAD.pad_ids)
    name = f"ifdt-test-{os.getpid()}"
    outlet = pylsl.StreamOutlet(pylsl.StreamInfo(name, "Force", 12, 1000.0, pylsl.cf_double64, name))
    process = start(tmp_path, "--source", f"lsl:{name}", "--idle", "1.5", env={"LSLAPICFG": str(config)})
    wait_listening(process)
    assert outlet.wait_for_consumers(LIMIT_S), "the stream's inlet never connected"
    time.sleep(0.2)
    stamps = aligned.t_ns / 1e9 + 1.0
    values = aligned.readings.reshape(len(stamps), 12)
    push_lsl(outlet, values, stamps)
    summary = finish(process)
    del outlet
    # the batch on the same readings: each pad at the LSL timestamps, as received
    from ifdt_cli.model import Stream

    t_ns = np.rint(stamps * 1e9).astype(np.int64)
    streams = {pad: Stream(t_ns, aligned.readings[:, k]) for k, pad in enumerate(DYAD.pad_ids)}
    log = write_log(tmp_path / "lsl.mcap", streams, DYAD)
    process_log(log, RunPlan(layout=LAYOUT))
    assert summary["samples"] == len(t_ns)
    assert_equal(pq.read_table(tmp_path / "live.parquet").to_pandas(),
                  pq.read_table(tmp_path / "lsl.ifdt.parquet").to_pandas())


def test_a_missing_package_names_the_extra(monkeypatch):
    from ifdt_cli.errors import InputError
    from ifdt_cli.live import open_source

    monkeypatch.setitem(sys.modules, "zmq", None)        # import zmq now fails
    with pytest.raises(InputError, match=r"ifdt-cli\[live\]"):
        open_source("zmq:tcp://127.0.0.1:1", DYAD)


@pytest.mark.parametrize("spec", ["tcp://x", "udp:", "udp:port", "serial:COM1"])
def test_a_bad_source_spec_is_an_error(spec):
    result = invoke("stream", "--layout", LAYOUT, "--source", spec)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "source" in result.stderr


def test_the_result_never_replaces_the_layout(tmp_path):
    from ifdt_cli.layout import layout_to_yaml

    layout = tmp_path / "pads.yaml"
    layout.write_text(layout_to_yaml(DYAD))
    result = invoke("stream", "--layout", layout, "--source", "-", "-o", layout)
    assert result.exit_code == 2 and "replace the layout" in result.stderr
    assert layout.read_text() == layout_to_yaml(DYAD)


def test_the_warmup_default_is_the_batch_aligners():
    import inspect

    from ifdt_cli.align import PERIOD_WINDOW
    from ifdt_cli.cli import stream

    assert inspect.signature(stream).parameters["warmup"].default == PERIOD_WINDOW
