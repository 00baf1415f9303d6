"""A stream's journal: a killed `ifdt stream` leaves the rows it had flushed, and `ifdt recover`
writes them into the results file it was writing, as decompose would have written them."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import DYAD, invoke
from live_process import LAYOUT, LIMIT_S, assert_equal, lines_of, start, wait_listening

from ifdt_cli.io import write_log
from ifdt_cli.layout import layout_to_yaml
from ifdt_cli.live.journal import journal_for, journal_path, read_journal
from ifdt_cli.live.messages import decode
from ifdt_cli.model import Stream
from ifdt_cli.pipeline import RunPlan, process_log
from ifdt_cli.results import Provenance
from ifdt_cli.simulate import simulate_trial


@pytest.fixture(scope="module")
def trial():
    return simulate_trial(DYAD, duration_s=1.5, rate_hz=1000.0, mass_kg=10.0, seed=5)


def _batch_of(lines: list[bytes], folder) -> pa.Table:
    """`ifdt decompose` of a log holding exactly these readings."""
    readings = [decode(line) for line in lines]
    streams = {pad: Stream(np.array([r.t_ns for r in readings if r.pad == pad]),
                           np.array([r.values for r in readings if r.pad == pad])) for pad in DYAD.pad_ids}
    log = write_log(folder / "sent.mcap", streams, DYAD)
    process_log(log, RunPlan(layout=LAYOUT))
    return pq.read_table(folder / "sent.ifdt.parquet")


def test_a_killed_stream_is_recovered_as_decompose_writes_it(tmp_path, trial, tmp_path_factory):
    """SIGKILL mid-stream: no results file, but the journal; a new stream to the same file is
    refused (the rows would be lost); `ifdt recover` writes every flushed sample, each equal to
    decompose's of the same readings, and records the damage."""
    lines = lines_of(trial)
    sent = lines[: 2 * len(lines) // 3]
    process = start(tmp_path, "--source", "-", "--warmup", "64", stdin=subprocess.PIPE)
    wait_listening(process)
    process.stdin.write(b"".join(sent))
    process.stdin.flush()
    journal = journal_path(tmp_path / "live.parquet")
    deadline = time.monotonic() + LIMIT_S
    while time.monotonic() < deadline and (not journal.exists() or journal.stat().st_size == 0):
        time.sleep(0.1)
    time.sleep(2.5)                      # a flush at least every second: every decomposed row by now
    process.send_signal(signal.SIGKILL)
    process.wait(LIMIT_S)
    process.stdin.close()
    assert journal.exists() and not (tmp_path / "live.parquet").exists()

    again = invoke("stream", "--layout", LAYOUT, "--source", "-", "-o", str(tmp_path / "live.parquet"))
    assert again.exit_code == 2
    assert "did not finish" in again.output and "ifdt recover" in again.output

    done = invoke("recover", str(journal))
    assert done.exit_code == 0, done.output
    assert not journal.exists()
    table = pq.read_table(tmp_path / "live.parquet")
    assert b"recovered from the journal" in table.schema.metadata[b"ifdt.damage"]
    expected = _batch_of(sent, tmp_path_factory.mktemp("sent"))
    ours, theirs = table.to_pandas(), expected.to_pandas()
    # the aligner holds back the last sample or two for readings still to come
    assert len(theirs) - 4 * len(DYAD.pad_ids) <= len(ours) <= len(theirs)
    assert_equal(ours, theirs.iloc[: len(ours)])


def _rows(sample: int, contacts: int = 2) -> pa.RecordBatch:
    return pa.record_batch({"sample": pa.array([sample] * contacts, pa.int64()),
                            "t_ns": pa.array([1000 * sample] * contacts, pa.int64()),
                            "contact": pa.array(list(range(1, contacts + 1)), pa.int32())})


def _provenance() -> Provenance:
    return Provenance(layout_yaml=layout_to_yaml(DYAD), settings={"method": "ifdt"}, source=Path("stdin"))


def test_a_journal_cut_inside_a_batch_keeps_the_batches_before(tmp_path):
    """The kill may cut the batch being appended: the batches before it are read whole, the cut
    is reported; batches not flushed are not in the journal."""
    output = tmp_path / "live.parquet"
    with journal_for(output, _provenance(), chunk=0) as journal:
        for k in range(3):
            journal.write(_rows(k))
            journal.flush()
        journal.write(_rows(3))          # never flushed
        data = journal_path(output).read_bytes()
    assert not journal_path(output).exists()         # a block that ends removes it
    cut = tmp_path / "cut.journal.arrows"
    cut.write_bytes(data[:-7])
    held = read_journal(cut)
    assert held.cut and held.samples == 2 and held.last_t_ns == 1000
    assert held.output == output
    whole = tmp_path / "whole.journal.arrows"
    whole.write_bytes(data)
    held = read_journal(whole)
    assert not held.cut and held.samples == 3


def test_recover_refuses_what_is_not_a_journal(tmp_path):
    """A Parquet file, an Arrow stream without a journal's metadata, and the empty journal of a
    stream killed before its first flush: one line naming the file, exit 2."""
    table = tmp_path / "x.parquet"
    pq.write_table(pa.table({"a": [1]}), table)
    other = tmp_path / "other.arrows"
    with pa.OSFile(str(other), "wb") as file, pa.ipc.new_stream(file, pa.schema([("a", pa.int64())])) as writer:
        writer.write_batch(pa.record_batch({"a": [1]}))
    empty = tmp_path / "live.parquet.journal.arrows"
    empty.write_bytes(b"")
    for path, words in ((table, "not a stream's journal"), (other, "not a stream's journal"),
                        (empty, "killed before its first flush"), (tmp_path / "gone.journal.arrows", "no such file"),
                        (tmp_path, "is a folder")):
        result = invoke("recover", str(path))
        assert result.exit_code == 2, result.output
        assert words in result.output and str(path.name) in result.output
        assert "Traceback" not in result.output
    assert empty.exists()            # nothing recovered: the journal stays for the user to remove
