"""`ifdt stream`'s MCAP file and live Foxglove server, and wrench readings in a stream.

The MCAP a stream writes must hold the messages `ifdt decompose -o X.mcap` writes for a log of
the same readings (the result topics, numbers to 1e-9 relative), also when the stream is stopped with Ctrl-C or killed;
the live server must advertise those topics and send their messages to a WebSocket client.
"""

from __future__ import annotations

import asyncio
import json
import signal
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers import DYAD
from live_process import (LAYOUT, LIMIT_S, assert_equal, finish, lines_of, lsl_config, push_lsl, start,
                          wait_listening)

from ifdt_cli.io import write_log
from ifdt_cli.layout import load_layout
from ifdt_cli.live.messages import decode
from ifdt_cli.pipeline import RunPlan, process_log
from ifdt_cli.simulate import simulate_trial

pytest.importorskip("foxglove")
from mcap.reader import make_reader  # noqa: E402
from mcap.stream_reader import StreamReader  # noqa: E402

#: readings per pad the stream's aligner measures periods on (the samples are the batch's here)
WARMUP = "64"


@pytest.fixture(scope="module")
def trial():
    # 2.5 s at 1 kHz: more than one chunk of 2,000 samples (a transform at each, in decompose)
    return simulate_trial(DYAD, duration_s=2.5, rate_hz=1000.0, mass_kg=10.0, seed=5)


def _result_topics(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """The topics of an MCAP file: (log time, data) of every message, in order."""
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        out: dict[str, list[tuple[int, bytes]]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
    return out


def _decoded_topics(path: Path) -> dict[str, list[tuple[int, object]]]:
    """The topics of an MCAP file, every message decoded (JSON; protobuf as a dict)."""
    from google.protobuf.json_format import MessageToDict
    from mcap_protobuf.decoder import DecoderFactory

    protobuf = DecoderFactory()
    out: dict[str, list[tuple[int, object]]] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                value = json.loads(message.data)
            else:
                value = MessageToDict(protobuf.decoder_for(channel.message_encoding, schema)(message.data))
            out.setdefault(channel.topic, []).append((message.log_time, value))
    return out


def _close(ours, theirs, where: str) -> None:
    """Equal structures, numbers within 1e-9 relative (the stream's f_c is the batch's to that)."""
    if isinstance(theirs, dict):
        assert isinstance(ours, dict) and ours.keys() == theirs.keys(), where
        for key in theirs:
            _close(ours[key], theirs[key], f"{where}.{key}")
    elif isinstance(theirs, list):
        assert isinstance(ours, list) and len(ours) == len(theirs), where
        for k, (a, b) in enumerate(zip(ours, theirs)):
            _close(a, b, f"{where}[{k}]")
    elif isinstance(theirs, float) and not isinstance(ours, bool):
        assert ours == pytest.approx(theirs, rel=1e-9, abs=1e-12, nan_ok=True), where
    else:
        assert ours == theirs, where


def _paced(process: subprocess.Popen, lines: list[bytes], pieces: int, pause_s: float) -> None:
    """The lines into the stream's stdin in pieces, a pause after each (the stream writes as it goes)."""
    size = -(-len(lines) // pieces)
    for k in range(0, len(lines), size):
        process.stdin.write(b"".join(lines[k:k + size]))
        process.stdin.flush()
        time.sleep(pause_s)


def _decompose_mcap(folder: Path, streams, layout=DYAD, name: str = "batch") -> Path:
    log = write_log(folder / f"{name}.mcap", streams, layout)
    out = folder / f"{name}.ifdt.mcap"
    process_log(log, RunPlan(layout=layout, mcap=True), output=out)
    return out


def test_streamed_mcap_holds_the_messages_of_decompose(tmp_path, trial):
    """Written in pieces over several seconds (several flushes, cut across chunks), the file's
    result topics hold decompose's messages; the pads' topics hold the readings."""
    lines = lines_of(trial)
    process = start(tmp_path, "--source", "-", "--warmup", WARMUP, stdin=subprocess.PIPE, output="live.mcap")
    wait_listening(process)
    _paced(process, lines, pieces=6, pause_s=0.6)
    process.stdin.close()
    summary = finish(process)
    assert summary["ended"] == "end of input" and summary["samples"] > 2000
    ours = _decoded_topics(tmp_path / "live.mcap")
    theirs = _decoded_topics(_decompose_mcap(tmp_path, trial.streams))
    results = sorted(t for t in theirs if t.startswith("/ifdt/"))
    assert sorted(t for t in ours if t.startswith("/ifdt/")) == results
    assert len(theirs["/ifdt/transforms"]) == 2          # the first sample of each chunk
    for topic in results:
        assert [t for t, _ in ours[topic]] == [t for t, _ in theirs[topic]], topic
        _close([m for _, m in ours[topic]], [m for _, m in theirs[topic]], topic)
    for pad in DYAD.pads:
        sent = trial.streams[pad.id]
        got = ours[pad.topic]
        assert [t for t, _ in got] == sent.t_ns.tolist()
        values = np.array([[m["force"][a] for a in "xyz"] for _, m in got])
        np.testing.assert_allclose(values, sent.values, rtol=1e-15)


def test_sigint_leaves_a_finished_mcap_and_sigkill_a_readable_part(tmp_path, trial):
    """Ctrl-C mid-stream: a finished MCAP (summary, footer) with every sample received. SIGKILL:
    only the temporary file, whose chunks up to the last flush read back in order."""
    lines = lines_of(trial)
    half = lines[: len(lines) // 2]
    process = start(tmp_path, "--source", "-", "--warmup", WARMUP, stdin=subprocess.PIPE, output="live.mcap")
    wait_listening(process)
    _paced(process, half, pieces=2, pause_s=0.8)
    process.send_signal(signal.SIGINT)
    process.wait(LIMIT_S)
    summary = finish(process)
    assert summary["ended"] == "interrupted"
    samples = _result_topics(tmp_path / "live.mcap")["/ifdt/sample"]
    assert [json.loads(d)["sample"] for _, d in samples] == list(range(summary["samples"]))
    assert summary["samples"] > 900 and not list(tmp_path.glob(".*.part"))

    killed = tmp_path / "killed"
    killed.mkdir()
    process = start(killed, "--source", "-", "--warmup", WARMUP, stdin=subprocess.PIPE, output="live.mcap")
    wait_listening(process)
    _paced(process, half, pieces=1, pause_s=2.5)      # two flushes at least after the samples came
    process.kill()
    process.communicate(timeout=LIMIT_S)
    assert not (killed / "live.mcap").exists()
    (part,) = killed.glob(".*.part")
    sample_ids = _sample_ids_in_part(part)
    assert len(sample_ids) > 900 and sample_ids == list(range(len(sample_ids)))


def _sample_ids_in_part(part: Path) -> list[int]:
    """The /ifdt/sample messages of an unfinished MCAP file (no summary: read record by record)."""
    import zstandard
    from mcap.records import Channel, Chunk, Message

    channels: dict[int, str] = {}
    ids: list[int] = []

    def take(records):
        for record in records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message) and channels.get(record.channel_id) == "/ifdt/sample":
                ids.append(json.loads(record.data)["sample"])
            elif isinstance(record, Chunk):
                data = zstandard.ZstdDecompressor().decompress(record.data, max_output_size=record.uncompressed_size)
                take(StreamReader(memoryview(data), skip_magic=True).records)

    with part.open("rb") as f:
        try:
            take(StreamReader(f, skip_magic=False).records)
        except Exception:        # the end of what was written: a record cut short, or none
            pass
    return ids


def test_mcap_and_foxglove_without_the_sdk_name_the_extra(monkeypatch, tmp_path):
    import importlib.util

    from ifdt_cli.errors import OutputError
    from ifdt_cli.live.outputs import check_stream_output

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "foxglove" else real(name, *a))
    with pytest.raises(OutputError, match=r"ifdt-cli\[foxglove\]"):
        check_stream_output(tmp_path / "live.mcap")
    check_stream_output(tmp_path / "live.parquet")      # Parquet needs nothing more
    from ifdt_cli.live.foxglove_live import FoxgloveLive

    with pytest.raises(OutputError, match=r"serving the results live.*ifdt-cli\[foxglove\].*leave --foxglove out"):
        FoxgloveLive("0", load_layout(LAYOUT)).start()


# --- the live server ---------------------------------------------------------------------------
async def _client(url: str, feed, want: int) -> tuple[set[str], list[dict]]:
    """A Foxglove WebSocket client: the topics advertised, and the first `want` messages of
    /ifdt/sample after feed() started the stream's input."""
    from tornado.websocket import websocket_connect

    connection = await asyncio.wait_for(websocket_connect(url, subprotocols=["foxglove.sdk.v1",
                                                                            "foxglove.websocket.v1"]), 30)
    channels: dict[str, int] = {}
    samples: list[dict] = []
    subscribed = False
    deadline = time.monotonic() + 60
    while len(samples) < want and time.monotonic() < deadline:
        message = await asyncio.wait_for(connection.read_message(), 30)
        assert message is not None, "the server closed the connection"
        if isinstance(message, str):
            op = json.loads(message)
            if op.get("op") == "advertise":
                channels.update({c["topic"]: c["id"] for c in op["channels"]})
            if not subscribed and "/ifdt/sample" in channels:
                await connection.write_message(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": 7, "channelId": channels["/ifdt/sample"]}]}))
                subscribed = True
                await asyncio.sleep(0.2)
                await asyncio.get_running_loop().run_in_executor(None, feed)
        elif message[0] == 1:       # message data: opcode, subscription id, log time, payload
            subscription, _ = struct.unpack_from("<IQ", message, 1)
            assert subscription == 7
            samples.append(json.loads(bytes(message[13:])))
    connection.close()
    return set(channels), samples


def _serving_url(lines: list[str]) -> str:
    (line,) = [x for x in lines if x.startswith("foxglove: ")]
    return line.split()[1]


def test_foxglove_server_advertises_the_topics_and_sends_the_samples(tmp_path, trial):
    pytest.importorskip("tornado.websocket")
    lines = lines_of(trial)
    process = start(tmp_path, "--source", "-", "--warmup", WARMUP, "--foxglove", "127.0.0.1:0",
                    stdin=subprocess.PIPE, output="live.parquet")
    said = wait_listening(process)
    url = _serving_url(said)

    def feed():
        process.stdin.write(b"".join(lines[:2000]))
        process.stdin.flush()

    topics, samples = asyncio.run(_client(url, feed, want=200))
    process.stdin.close()
    summary = finish(process)
    expected = {p.topic for p in DYAD.pads} | {f"/ifdt/pad{p}/{part}" for p in DYAD.pad_ids
                                               for part in ("manipulating", "compensating")}
    assert topics == expected | {"/ifdt/sample", "/ifdt/scene", "/ifdt/transforms"}
    assert [s["sample"] for s in samples] == list(range(len(samples))) and len(samples) >= 200
    assert {s["status"] for s in samples} == {"ok"}
    table = pq.read_table(tmp_path / "live.parquet").to_pandas()
    first = table.groupby("sample")["certified"].first()
    assert [s["certified"] for s in samples] == first.iloc[:len(samples)].tolist()
    assert summary["ended"] == "end of input"


def test_foxglove_address_errors_name_the_option(tmp_path):
    from ifdt_cli.errors import InputError
    from ifdt_cli.live.foxglove_live import parse_address

    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:0") == ("0.0.0.0", 0)
    for bad in ("", "host:", "99999", "x:y"):
        with pytest.raises(InputError, match="--foxglove"):
            parse_address(bad)


# --- wrench readings ---------------------------------------------------------------------------
@pytest.mark.parametrize("preset", ["handles-2", "soft-fingers-3"])
def test_a_wrench_layout_streamed_equals_decompose(tmp_path, preset):
    """Readings with torques (tx, ty, tz; a torque object for some) give decompose's results,
    torques and all; a reading of a pad that needs a torque without one is a counted bad message."""
    layout = load_layout(preset)
    trial = simulate_trial(layout, duration_s=0.6, rate_hz=1000.0, seed=3)
    lines = lines_of(trial)
    first = json.loads(lines[0])
    as_object = {"pad": first["pad"], "t_ns": first["t_ns"], "force": {a: first[f"f{a}"] for a in "xyz"},
                 "torque": {a: first[f"t{a}"] for a in "xyz"}}
    needs = next(p for p in layout.pads if p.reads_torque)
    bare = json.dumps({"pad": needs.id, "t_ns": 10**12, "fx": 1.0, "fy": 0.0, "fz": 0.0}).encode() + b"\n"
    fed = [json.dumps(as_object).encode() + b"\n"] + lines[1:40] + [bare] + lines[40:]
    process = start(tmp_path, "--source", "-", stdin=subprocess.PIPE, layout=preset)
    out, err = process.communicate(b"".join(fed), timeout=LIMIT_S)
    assert process.returncode == 0, err.decode()
    summary = json.loads(out)
    assert summary["bad_messages"] == {"no torque": 1}
    assert f"pad {needs.id}" in err.decode() and "tx, ty, tz" in err.decode()
    log = write_log(tmp_path / "w.mcap", trial, layout)
    process_log(log, RunPlan(layout=preset))
    ours = pq.read_table(tmp_path / "live.parquet").to_pandas()
    theirs = pq.read_table(tmp_path / "w.ifdt.parquet").to_pandas()
    assert_equal(ours, theirs)
    for column in [c for c in theirs.columns if c.startswith(("tau_", "tauc_", "taum_"))]:
        np.testing.assert_allclose(ours[column], theirs[column], rtol=1e-9, atol=1e-12, equal_nan=True,
                                   err_msg=column)
    assert any(c.startswith("tauc_") for c in theirs.columns)


def test_decode_reads_torques_both_ways():
    flat = decode(b'{"pad": 1, "t_ns": 5, "fx": 1, "fy": 2, "fz": 3, "tx": 0.1, "ty": 0.2, "tz": 0.3}')
    nested = decode(b'{"pad": 1, "t_ns": 5, "force": {"x": 1, "y": 2, "z": 3}, "torque": {"x": 0.1, "y": 0.2, '
                    b'"z": 0.3}}')
    assert flat.values == nested.values == (1.0, 2.0, 3.0, 0.1, 0.2, 0.3)
    assert decode(b'{"pad": 1, "t_ns": 5, "fx": 1, "fy": 2, "fz": 3}').values == (1.0, 2.0, 3.0)
    assert decode(b'{"pad": 1, "t_ns": 5, "fx": 1, "fy": 2, "fz": 3, "tx": 1}').kind == "malformed"


def test_a_point_layout_ignores_a_torque(tmp_path):
    """A torque sent for a point contact is not used (as a log's torque columns of a point pad)."""
    from ifdt_cli.online import OnlineAligner

    aligner = OnlineAligner(LAYOUT)
    assert aligner.width(1) == 3
    aligner.push(1, 0, [1.0, 2.0, 3.0, 9.0, 9.0, 9.0])      # no error: the torque is dropped


def test_lsl_with_three_channels_per_pad_for_a_wrench_layout_names_the_pads():
    from ifdt_cli.errors import InputError
    from ifdt_cli.live.lsl import check_channels

    layout = load_layout("handles-2")
    with pytest.raises(InputError, match=r"torque.*pad"):
        check_channels("ForcePads", 3 * len(layout.pads), layout)
    assert check_channels("ForcePads", 6 * len(layout.pads), layout) == [6] * len(layout.pads)
    assert check_channels("ForcePads", 3 * len(DYAD.pads), DYAD) == [3] * len(DYAD.pads)
    with pytest.raises(InputError, match="channels"):
        check_channels("ForcePads", 5, DYAD)


MIXED = """name: mixed-3
object: {shape: custom}
friction_coefficient: 0.9
dims: 3
pads:
  - {id: 1, position_m: [-0.5, 0.0, 0.0], contact: wrench, rotation: [[0, 0, 1], [1, 0, 0], [0, 1, 0]]}
  - {id: 2, position_m: [0.5, 0.0, 0.0], rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]}
  - {id: 3, position_m: [0.0, 0.3, 0.0], normal: [0, -1, 0]}
"""


def test_lsl_with_a_torque_for_the_pad_that_needs_one(tmp_path):
    """LSL channels 6 + 3 + 3 (a wrench pad, two point pads): decompose's results of the same readings."""
    import os

    config = lsl_config(tmp_path)
    pylsl = pytest.importorskip("pylsl")
    from ifdt_cli.align import Aligned, StreamAligner
    from ifdt_cli.model import Stream

    layout_file = tmp_path / "mixed.yaml"
    layout_file.write_text(MIXED)
    layout = load_layout(layout_file)
    shared = simulate_trial(layout, duration_s=0.8, rate_hz=1000.0, seed=9, clock_jitter=False)
    aligner = StreamAligner(layout.pad_ids, width=6)       # one clock for all pads: an LSL sample holds all
    aligned = Aligned.concatenate([aligner.push(shared.streams), aligner.finish()])
    stamps = aligned.t_ns / 1e9 + 1.0
    values = np.concatenate([aligned.readings[:, 0, :6], aligned.readings[:, 1, :3], aligned.readings[:, 2, :3]],
                            axis=1)
    name = f"ifdt-test-mixed-{os.getpid()}"
    outlet = pylsl.StreamOutlet(pylsl.StreamInfo(name, "Force", 12, 1000.0, pylsl.cf_double64, name))
    process = start(tmp_path, "--source", f"lsl:{name}", "--idle", "1.5", layout=str(layout_file),
                    env={"LSLAPICFG": str(config)})
    wait_listening(process)
    assert outlet.wait_for_consumers(LIMIT_S), "the stream's inlet never connected"
    time.sleep(0.2)
    push_lsl(outlet, values, stamps)
    summary = finish(process)
    del outlet
    t_ns = np.rint(stamps * 1e9).astype(np.int64)
    streams = {pad: Stream(t_ns, aligned.readings[:, k] if pad == 1 else aligned.readings[:, k, :3])
               for k, pad in enumerate(layout.pad_ids)}
    process_log(write_log(tmp_path / "mixed.mcap", streams, layout), RunPlan(layout=layout_file))
    assert summary["samples"] == len(t_ns) and not summary["bad_messages"]
    ours = pq.read_table(tmp_path / "live.parquet").to_pandas()
    theirs = pq.read_table(tmp_path / "mixed.ifdt.parquet").to_pandas()
    assert_equal(ours, theirs)
    for column in ("tau_x", "tauc_x", "taum_x"):
        np.testing.assert_allclose(ours[column], theirs[column], rtol=1e-9, atol=1e-12, equal_nan=True)
    assert np.abs(theirs["tau_x"].to_numpy()[theirs["contact"].to_numpy() == 1]).max() > 0
