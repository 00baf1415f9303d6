"""Hostile files and outputs: each ends in exit 2 and one short, printable error line, in seconds
and with little memory, or -- for a read-only install -- in a correct result.

Cases: YAML alias bombs (a layout file, the `ifdt.layout` record of an MCAP, the metadata of a
results file), YAML nested or sized to exhaust the parser, numbers beyond every range (in layouts,
and in logs: times 2^63 ns apart or after 2^63 ns), MCAP chunks that claim a tebibyte or hold a
compression bomb (in an MCAP log or a bag's MCAP storage), a chunk beyond the memory, JSON numbers
beyond the float range, a sparse CSV, a CSV header of 100,000 columns, ROS 2 message definitions
nested without end, layouts of thousands of pads, terminal escape codes in topic and layout names,
error lines that would grow with the input, outputs that are FIFOs, sockets or links to devices,
and an install whose site-packages and home folder cannot be written.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest
import zstandard

from ifdt_cli import cache_dirs
from ifdt_cli.errors import IfdtWarning
from ifdt_cli.io import write_log
from ifdt_cli.io.mcap import ROS2_MSGDEFS
from ifdt_cli.printable import MAX_MESSAGE
from ifdt_cli.results import read_results
from ifdt_cli.simulate import simulate_trial
from helpers import SAMPLES, TRIPOD, invoke
from raw_logs import bare_mcap, declare_chunk_size, one_chunk_mcap, tripod_records
from test_bad_input import CSV_HEADER, GOOD_JSON, ROW, assert_bad_input, no_results

#: nine aliases of nine aliases of ...: 9^9 strings once expanded (a "billion laughs"), as the
#: name of an otherwise valid layout, so that a loader that expands it is taken down by str(name)
ALIAS_BOMB = ("name:\n  - &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"  - &{b} [{', '.join([f'*{a}'] * 9)}]\n" for a, b in zip("abcdefgh", "bcdefghi"))
    + "object: {radius_m: 0.025}\npads:\n  - {id: 1, angle_deg: 90}\n  - {id: 2, angle_deg: 210}\n"
    "  - {id: 3, angle_deg: 330}\n")
WRENCH = "geometry_msgs/msg/WrenchStamped"
#: a terminal title change and a screen clear
ESCAPES = "\x1b]0;PWNED\x07\x1b[2J"


def invoke_fast(*args: object, seconds: float = 10.0):
    """`ifdt ARGS`, checked to return within the time (the hostile file did not stall it)."""
    start = time.monotonic()
    result = invoke(*args)
    assert time.monotonic() - start < seconds, f"took {time.monotonic() - start:.1f} s"
    return result


def decompose_with(layout: Path, seconds: float = 10.0):
    """`ifdt decompose` of a small tripod MCAP beside the layout file, with it (method vl: no
    solver to warm up, the layout is read the same way for every method)."""
    log = tripod_mcap(layout.parent / "t.mcap")
    return invoke_fast("decompose", log, "--layout", layout, "-m", "vl", seconds=seconds)


def tripod_mcap(path: Path, topics: dict[str, list[bytes]] | None = None, **kwargs) -> Path:
    return bare_mcap(path, topics or {f"/pad{i}/force": [GOOD_JSON] * 3 for i in (1, 2, 3)}, **kwargs)


def pads_yaml(count: int) -> str:
    """A layout of `count` pads around a cylinder."""
    return "object: {radius_m: 0.025}\npads:\n" + "".join(
        f"  - {{id: {k + 1}, angle_deg: {k * 360 / count}}}\n" for k in range(count))


# --- YAML that would take the loader down ---------------------------------------------------

def test_alias_bomb_in_a_layout_file(tmp_path):
    layout = tmp_path / "bomb.yaml"
    layout.write_text(ALIAS_BOMB)
    err = assert_bad_input(decompose_with(layout), layout,
                           r"the layout uses a YAML anchor or alias \(&name / \*name\) at line 2, column 5")
    assert "write every value out in full" in err


def test_alias_bomb_in_the_layout_record_of_an_mcap(tmp_path):
    log = tripod_mcap(tmp_path / "m.mcap", metadata={"ifdt.layout": {"yaml": ALIAS_BOMB}})
    assert_bad_input(invoke_fast("decompose", log, "-m", "vl"), f"{log} (metadata ifdt.layout)",
                     r"uses a YAML anchor or alias")
    info = invoke_fast("info", log)
    assert info.exit_code == 0 and "uses a YAML anchor or alias" in info.stdout
    assert len(info.stdout) < 5_000


def test_alias_bomb_in_the_metadata_of_a_results_file(tmp_path):
    import pyarrow.parquet as pq

    log = tripod_mcap(tmp_path / "m.mcap")
    result = tmp_path / "m.parquet"
    assert invoke("decompose", log, "--layout", "tripod-120", "-m", "vl", "-o", result, "--no-progress").exit_code == 0
    table = pq.read_table(result)
    pq.write_table(table.replace_schema_metadata({**table.schema.metadata, b"ifdt.layout": ALIAS_BOMB.encode()}),
                   result)
    # the figure is drawn from the position columns, without the layout's top view
    plotted = invoke_fast("plot", result, "-o", tmp_path / "m.png", seconds=60)
    assert plotted.exit_code == 0, plotted.output
    assert (tmp_path / "m.png").stat().st_size > 0


@pytest.mark.parametrize("text,what", [
    ("pads: " + "[" * 100_000, r"(not valid YAML|nests lists or mappings more than 50 levels deep)"),
    ("pads:\n  - {id: " + "9" * 5000 + ", angle_deg: 0}\n", r"holds a number with too many digits"),
    ("pads:\n  - {id: 10" + "0" * 28 + ", angle_deg: 0}\n  - {id: 2, angle_deg: 90}\n",
     r"pads\[0\]\.id 10{29} is beyond the range of a 64-bit integer"),
    ("name: x\nmade: 2024-13-45\n", r"holds a value that cannot be converted \(month must be in 1\.\.12\)"),
], ids=["nested-100k-deep", "5000-digit-id", "id-1e29", "impossible-date"])
def test_yaml_beyond_every_range(tmp_path, text, what):
    layout = tmp_path / "deep.yaml"
    layout.write_text("object: {radius_m: 0.025}\n" + text)
    assert_bad_input(decompose_with(layout), layout, what)


def test_yaml_written_by_ifdt_reads_back_without_aliases():
    from ifdt_cli.yamlsafe import dump_yaml, load_yaml

    shared = [0.0, 0.0, 1.0]          # PyYAML's own dumper would write &id001 / *id001 here
    data = {"pads": [{"id": 1, "normal": shared}, {"id": 2, "normal": shared}]}
    text = dump_yaml(data)
    assert "&" not in text and "*" not in text and load_yaml(text) == data


def test_huge_layout_file_is_not_read(tmp_path):
    layout = tmp_path / "huge.yaml"
    with layout.open("wb") as f:
        f.truncate(8 << 30)          # 8 GiB, sparse: reading it whole would exhaust the memory
    assert_bad_input(decompose_with(layout), layout, r"the layout file is larger than 4,194,304 bytes")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_layout_that_is_a_fifo_does_not_block(tmp_path):
    layout = tmp_path / "pipe.yaml"
    os.mkfifo(layout)
    assert_bad_input(decompose_with(layout), layout, r"cannot read the layout \(not a regular file\)")


@pytest.mark.parametrize("count", [65, 10_000])
def test_layout_with_too_many_pads(tmp_path, count):
    layout = tmp_path / "many.yaml"
    layout.write_text(pads_yaml(count))
    assert_bad_input(decompose_with(layout, seconds=20), layout,
                     rf"field 'pads' lists {count:,} pads, more than the 64 the methods can decompose")


def test_largest_layout_is_validated_quickly(tmp_path):
    # 64 pads is the limit: accepted, and judged without a pairwise loop (well below a second)
    from ifdt_cli.layout import parse_layout

    start = time.monotonic()
    layout = parse_layout(pads_yaml(64), source="64.yaml")
    assert len(layout.pads) == 64 and time.monotonic() - start < 1.0


# --- logs whose numbers, sizes or nesting go beyond every range ------------------------------

TEBIBYTE = 1 << 40
REFUSED_CHUNK = r"the chunk at byte {} declares {} bytes uncompressed, more than the {} accepted \(--max-chunk-mb {}\)\. " \
                r"Fix: if the log is genuine, raise the limit to --max-chunk-mb {} \(a chunk takes that much memory\)"


@pytest.mark.parametrize("command", ["decompose", "info"])
def test_mcap_chunk_that_claims_a_tebibyte(tmp_path, command):
    # zstd data without its size in the frame: what the chunk declares is all there is to go by
    compressor = zstandard.ZstdCompressor(write_content_size=False).compressobj()
    log = one_chunk_mcap(tmp_path / "tib.mcap", compressor.compress(tripod_records()) + compressor.flush(), "zstd",
                         TEBIBYTE)
    assert log.stat().st_size < 300
    assert_bad_input(invoke_fast(command, log, "--layout", "tripod-120"), log,
                     REFUSED_CHUNK.format(29, "1,099,511,627,776", "268,435,456", 256, 1_048_576))


@pytest.mark.parametrize("command", ["decompose", "info"])
@pytest.mark.parametrize("in_index", [True, False], ids=["index-and-record", "record-only"])
def test_indexed_mcap_chunk_that_claims_a_tebibyte(tmp_path, in_index, command):
    # info reads an indexed file's summary, not its chunks: it checks what they declare all the same
    log = declare_chunk_size(tripod_mcap(tmp_path / "tib.mcap"), TEBIBYTE, in_index)
    method = ["-m", "vl"] if command == "decompose" else []
    assert_bad_input(invoke_fast(command, log, "--layout", "tripod-120", *method), log,
                     REFUSED_CHUNK.format(r"\d+", "1,099,511,627,776", "268,435,456", 256, 1_048_576))
    assert no_results(tmp_path)


def zstd_bomb(records: bytes, zeros: int) -> tuple[bytes, str]:
    """The records and then `zeros` zero bytes in one zstd frame that gives its true size."""
    compressor = zstandard.ZstdCompressor().compressobj(size=len(records) + zeros)
    piece = bytes(1 << 20)
    return compressor.compress(records) + b"".join(compressor.compress(piece) for _ in range(zeros >> 20)) \
        + compressor.flush(), "zstd"


def lz4_bomb(records: bytes, zeros: int) -> tuple[bytes, str]:
    """The same in an LZ4 frame."""
    import lz4.frame

    compressor = lz4.frame.LZ4FrameCompressor()
    piece = bytes(1 << 20)
    return compressor.begin() + compressor.compress(records) \
        + b"".join(compressor.compress(piece) for _ in range(zeros >> 20)) + compressor.flush(), "lz4"


@pytest.mark.parametrize("bomb", [zstd_bomb, lz4_bomb], ids=["zstd", "lz4"])
def test_mcap_chunk_bomb_is_not_decompressed_past_what_it_declares(tmp_path, bomb):
    # 256 MiB behind a chunk that declares the size of its records: read up to there, no further
    records = tripod_records()
    log = one_chunk_mcap(tmp_path / "bomb.mcap", *bomb(records, 256 << 20), declared=len(records))
    tracemalloc.start()
    try:
        result = invoke_fast("decompose", log, "--layout", "tripod-120", "-m", "vl")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert_bad_input(result, log, r"no message could be read \(damaged MCAP: read 0 messages, stopped at byte 29 "
                     rf"of \d+ \(McapError: the chunk at byte 29 decompresses to more than the {len(records)} bytes "
                     r"it declares\)\)")
    assert peak < 32 << 20, f"{peak / 2**20:.0f} MiB"


def test_max_chunk_mb_moves_the_limit(tmp_path):
    # the writer closes a chunk once it passes 1 MiB: each declares a little more than that
    log = tripod_mcap(tmp_path / "big.mcap", {f"/pad{i}/force": [GOOD_JSON] * 15_000 for i in (1, 2, 3)})
    walked = tmp_path / "walked.mcap"                  # no summary: read record by record
    walked.write_bytes(log.read_bytes()[:-200])
    for command, path in (("decompose", log), ("compare", log), ("info", log), ("info", walked)):
        assert_bad_input(invoke_fast(command, path, "--layout", "tripod-120", "--max-chunk-mb", "1"), path,
                         REFUSED_CHUNK.format(r"\d+", r"1,04\d,\d{3}", "1,048,576", 1, 2))
    result = invoke_fast("decompose", log, "--layout", "tripod-120", "-m", "vl", "--no-progress")
    assert result.exit_code == 0 and "15000 samples: 15000 ok" in result.stdout, result.output

def test_wide_csv_times_further_apart_than_int64_are_in_order(tmp_path):
    # -9e18 and 9e18 ns: their difference overflows int64, and a subtraction says "the time goes back"
    log = tmp_path / "far.csv"
    log.write_text(CSV_HEADER + "\n" + "".join(f"{t},{ROW}\n" for t in (-9 * 10**18, 9 * 10**18)))
    result = invoke("decompose", log, "--layout", "tripod-120", "-m", "vl", "--no-progress")
    assert result.exit_code == 0, result.output
    assert "2 samples: 2 ok" in result.stdout
    frame, _ = read_results(tmp_path / "far.ifdt.parquet")
    assert sorted(set(frame["t"])) == [0.0, 1.8e10] and sorted(set(frame["t_ns"])) == [-9 * 10**18, 9 * 10**18]
    info = invoke("info", log)
    assert info.exit_code == 0 and "-9000000000000000000   9000000000000000000" in info.stdout, info.output


def test_readings_further_apart_than_int64_are_interpolated_between(tmp_path):
    # pad 2 reads at -9e18 and 9e18 ns only: the width between them, and the sample's place in it,
    # overflow int64 (the sample came out missing, and a clock of such times went wrong)
    log = tmp_path / "far.csv"
    far = 9 * 10**18
    rows = [(t, pad, v) for t in (-far, 0, far) for pad, v in ((1, 1.0), (3, 1.0))]
    rows += [(-far, 2, 1.0), (far, 2, 3.0)]
    log.write_text("t_ns,pad,fx,fy,fz\n" + "".join(f"{t},{pad},{v},{v},{v}\n" for t, pad, v in sorted(rows)))
    result = invoke("decompose", log, "--layout", "tripod-120", "-m", "vl", "--no-progress")
    assert result.exit_code == 0 and "3 samples: 3 ok" in result.stdout, result.output
    frame, _ = read_results(tmp_path / "far.ifdt.parquet")
    pad2 = frame[frame.contact == 2].sort_values("sample")[["f_x", "f_y", "f_z"]].to_numpy()
    np.testing.assert_allclose(pad2[1], (pad2[0] + pad2[2]) / 2)      # halfway in time, halfway in force
    assert not np.allclose(pad2[0], pad2[2])


def tripod_bag(path: Path, times: list[int], definition: str | None = None) -> Path:
    """A ROS 2 bag (MCAP storage) of Vector3Stamped readings of the tripod's pads at these times
    [ns]; definition: the message definition it records (default: the true one)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types, name = store.types, "geometry_msgs/msg/Vector3Stamped"
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    data = store.serialize_cdr(types[name](header=header, vector=types["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=3.0)),
                               name)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for k in (1, 2, 3):
            connection = writer.add_connection(f"/pad{k}/force", name, typestore=store, msgdef=definition,
                                               rihs01="RIHS01_" + "0" * 64 if definition else None)
            for t in times:
                writer.write(connection, t + k, data)
    return path


LATE = r"message 2 \(counting from 0\) on topic /pad1/force has log time 922337203685477\d{4} ns, after " \
       r"9223372036854775807 ns \(April 2262\), the last time ifdt holds. Fix: correct the recorder's clock"


@pytest.mark.parametrize("cut", [False, True], ids=["indexed", "walked"])
def test_mcap_log_time_beyond_int64(tmp_path, cut):
    # a valid uint64, but every clock after the reader is int64: cast, the time would wrap round
    log = tripod_mcap(tmp_path / "late.mcap", log_time=lambda j, k: 1000 * j + k if j < 2 else 2**63 + k)
    if cut:                                          # no summary: the file is walked record by record
        log.write_bytes(log.read_bytes()[:-200])
    assert_bad_input(invoke("decompose", log, "--layout", "tripod-120", "-m", "vl"), log, LATE)
    info = invoke("info", log)
    assert info.exit_code == 0 and "9223372036854775808" in info.stdout, info.output


def test_bag_time_beyond_int64(tmp_path):
    bag = tripod_bag(tmp_path / "late", [0, 1000, 2**63])
    assert_bad_input(invoke("decompose", bag, "--layout", "tripod-120", "-m", "vl"), bag, LATE)


def test_json_numbers_beyond_the_float_range_are_counted_and_flagged(tmp_path):
    # 1e999 or a 400-digit integer is valid JSON but no float: the sample is missing, and says why
    beyond = [b'{"fx": 1e999, "fy": 2, "fz": 3}', b'{"fx": 1, "fy": -' + b"9" * 400 + b', "fz": 3}']
    log = tripod_mcap(tmp_path / "inf.mcap", {"/pad1/force": [GOOD_JSON, *beyond], "/pad2/force": [GOOD_JSON] * 3,
                                              "/pad3/force": [GOOD_JSON, GOOD_JSON, b'{"fx": 1, "fy": 2, "fz": 1e400}']})
    result = invoke("decompose", log, "--layout", "tripod-120", "-m", "vl", "--no-progress")
    note = ("bad values: JSON messages held a number beyond the float range (or NaN/Infinity), read as not finite "
            "and their samples missing: 2 on /pad1/force, 1 on /pad3/force")
    assert result.exit_code == 0 and "3 samples: 1 ok, 2 missing" in result.stdout, result.output
    assert f"warning: {note}" in result.stderr, result.stderr
    _, meta = read_results(tmp_path / "inf.ifdt.parquet")
    assert meta["ifdt.damage"] == note


def test_mcap_publish_time_beyond_int64_is_not_read(tmp_path):
    log = tripod_mcap(tmp_path / "published.mcap", publish_time=2**64 - 1)
    result = invoke("decompose", log, "--layout", "tripod-120", "-m", "vl", "--no-progress")
    assert result.exit_code == 0 and "3 samples: 3 ok" in result.stdout, result.output


SEPARATOR = "=" * 80 + "\n"
#: a WrenchStamped whose force is 2,000 types down, and one whose Wrench holds a Wrench
DEEP_DEFINITION = ROS2_MSGDEFS[WRENCH].replace("geometry_msgs/Wrench wrench\n", "geometry_msgs/Wrench wrench\nx/T0 t\n") \
    + "".join(f"{SEPARATOR}MSG: x/T{k}\nx/T{k + 1} t\n" for k in range(2000)) + f"{SEPARATOR}MSG: x/T2000\nint8 i\n"
SELF_HOLDING_DEFINITION = ROS2_MSGDEFS[WRENCH].replace("MSG: geometry_msgs/Wrench\n",
                                                      "MSG: geometry_msgs/Wrench\ngeometry_msgs/Wrench inner\n")


@pytest.mark.parametrize("definition,what", [(DEEP_DEFINITION, r"types nest more than 50 levels deep"),
                                             (SELF_HOLDING_DEFINITION, r"type geometry_msgs/Wrench holds itself")],
                         ids=["2000-deep", "self-holding"])
def test_ros2_definition_nested_beyond_reason(tmp_path, definition, what):
    # messages the fast path leaves to the reference decoder, which recursed into the definition
    messages = [b"\x00\x01\x00\x00" + bytes(100)] * 3
    log = tripod_mcap(tmp_path / "deep.mcap", {f"/pad{i}/force": messages for i in (1, 2, 3)}, encoding="cdr",
                      schema=(WRENCH, "ros2msg", definition.encode()))
    assert_bad_input(invoke_fast("decompose", log, "--layout", "tripod-120", "-m", "vl"), log,
                     rf"topic /pad1/force has a schema '{WRENCH}' \(ros2msg\) that cannot be parsed \({what}")


@pytest.mark.parametrize("declared", ["truly", "a-tebibyte", "a-tebibyte-indexed"])
def test_ros2_bag_storage_chunks_are_read_within_the_limit(tmp_path, declared):
    # rosbags decompresses a chunk of a bag's MCAP storage whole: a bomb of a few KiB expanded to
    # 256 MiB there before anything was checked
    bag = tripod_bag(tmp_path / "bag", [0, 1000, 2000])
    storage = next(bag.glob("*.mcap"))
    records = tripod_records()
    if declared == "truly":
        one_chunk_mcap(storage, *zstd_bomb(records, 256 << 20), declared=len(records), profile="ros2")
        expected = (rf"damaged MCAP storage \(the chunk at byte 33 decompresses to more than the {len(records)} "
                    r"bytes it declares\)\. Fix: the bag is damaged, or made to exhaust the memory")
    elif declared == "a-tebibyte":
        compressor = zstandard.ZstdCompressor(write_content_size=False).compressobj()
        one_chunk_mcap(storage, compressor.compress(records) + compressor.flush(), "zstd", TEBIBYTE, profile="ros2")
        expected = REFUSED_CHUNK.format(33, "1,099,511,627,776", "268,435,456", 256, 1_048_576)
    else:                                   # rosbags' own file, with its summary: read through the index
        declare_chunk_size(storage, TEBIBYTE)
        expected = REFUSED_CHUNK.format(r"\d+", "1,099,511,627,776", "268,435,456", 256, 1_048_576)
    tracemalloc.start()
    try:
        results = [invoke_fast(command, bag, "--layout", "tripod-120") for command in ("decompose", "info")]
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    for result in results:
        assert_bad_input(result, storage, expected)
    assert peak < 32 << 20, f"{peak / 2**20:.0f} MiB"


def test_ros2_bag_reads_its_types_from_ros_not_from_the_bag(tmp_path):
    # a bag's recorded definitions are not parsed: rosbags' own types of Humble decode it
    bag = tripod_bag(tmp_path / "deep", [0, 1000, 2000], SELF_HOLDING_DEFINITION)
    result = invoke_fast("decompose", bag, "--layout", "tripod-120", "-m", "vl", "--no-progress")
    assert result.exit_code == 0 and "3 samples: 3 ok" in result.stdout, result.output


BOUNDED_CHILD = """
import resource, sys
from ifdt_cli.cli import app

def run(*args):
    try:
        app([*args, "--layout", "tripod-120"])
    except SystemExit as end:
        return end.code

small, hostile, out, headroom, *options = sys.argv[1:]
assert run("decompose", small, "-o", out, "-m", "vl", "--no-progress") == 0   # every import and thread in place
size = int(open("/proc/self/status").read().split("VmSize:")[1].split()[0]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (size + int(headroom), resource.RLIM_INFINITY))
print(run("decompose", hostile, "-o", out, "-m", "vl", "--no-progress", *options), run("info", hostile, *options))
"""


def run_bounded(tmp_path: Path, hostile: Path, headroom: int, *options: str) -> tuple[list[str], str]:
    """`ifdt decompose` and `ifdt info` of a hostile log (with these options) in a process that
    may grow by only `headroom` bytes of address space beyond what a small run took: their exit
    codes, stderr."""
    small = tmp_path / "small.csv"
    small.write_text(CSV_HEADER + "\n" + "".join(f"{t},{ROW}\n" for t in range(3)))
    child = subprocess.run([sys.executable, "-c", BOUNDED_CHILD, small, hostile, tmp_path / "out.parquet",
                            str(headroom), *options], capture_output=True, text=True, timeout=120)
    return child.stdout.splitlines()[-1].split() if child.stdout else [], child.stderr


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads its size from /proc (Linux)")
def test_sparse_csv_is_not_read_whole(tmp_path):
    # a 512 MiB line of NUL bytes (a hole in a sparse file) under 128 MiB of headroom: read
    # line by line up to 16 MiB, never whole (a line read whole took 2 GB under a 1.5 GB limit)
    log = tmp_path / "sparse.csv"
    with log.open("w") as f:
        f.write(CSV_HEADER + "\n" + "".join(f"{t},{ROW}\n" for t in range(3)))
        f.truncate(f.tell() + (512 << 20))
    codes, err = run_bounded(tmp_path, log, 128 << 20)
    assert codes == ["2", "2"], err
    assert err.count(f"ifdt: error: {log}: line 5 is longer than 16,777,216 bytes. Fix: a CSV log holds") == 2, err


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads its size from /proc (Linux)")
def test_chunk_beyond_the_memory_under_a_raised_limit_is_not_called_damage(tmp_path):
    # 512 MiB that the chunk declares truly, --max-chunk-mb raised to let it pass, 128 MiB of room:
    # the file is not damaged, the memory ran out
    records = tripod_records()
    data, compression = zstd_bomb(records, 512 << 20)
    log = one_chunk_mcap(tmp_path / "big.mcap", data, compression, declared=len(records) + (512 << 20))
    codes, err = run_bounded(tmp_path, log, 128 << 20, "--max-chunk-mb", "1024")
    assert codes == ["2", "2"], err
    message = (f"ifdt: error: {log}: ran out of memory decompressing chunk at byte 29 (declares "
               f"{len(records) + (512 << 20):,} bytes). Fix: lower --max-chunk-mb or add memory.")
    assert err.count(message) == 2 and "damaged" not in err and "Traceback" not in err, err


# --- outputs that are not regular files ---------------------------------------------------

def special_file(path: Path, kind: str) -> str:
    """Make an output name a FIFO, a socket, a link to a device or a link to a FIFO; the words
    of the error for it."""
    if kind == "fifo":
        os.mkfifo(path)
        return r"is a FIFO \(named pipe\)"
    if kind == "socket":
        import socket

        listener = socket.socket(socket.AF_UNIX)
        listener.bind(path.name)        # from its folder: a socket's path has at most 107 bytes
        listener.close()
        return "is a socket"
    if kind == "device-link":
        path.symlink_to("/dev/null")
        return "is a link to /dev/null, a device"
    pipe = path.with_name("pipe")
    os.mkfifo(pipe)
    path.symlink_to(pipe)
    return rf"is a link to {pipe}, a FIFO \(named pipe\)"


@pytest.fixture(scope="module")
def a_result(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("result") / "dyad.ifdt.parquet"
    assert invoke("decompose", SAMPLES / "dyad.mcap", "-o", out, "-m", "vl", "--no-progress").exit_code == 0
    return out


COMMANDS = {
    "decompose": ("out.parquet", "decompose", SAMPLES / "dyad.mcap", "-m", "vl", "--no-progress"),
    "compare": ("out.parquet", "compare", SAMPLES / "dyad.csv", "--methods", "vl", "--no-progress"),
    "simulate": ("out.mcap", "simulate", "--layout", "tripod-120", "--duration", "0.5"),
    "summary": ("out.csv", "summary", "RESULT"),
    "plot": ("out.png", "plot", "RESULT"),
}


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize("kind", ["fifo", "socket", "device-link", "fifo-link"])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_output_that_is_not_a_regular_file_is_refused_and_kept(tmp_path, monkeypatch, a_result, kind, command):
    name, *args = COMMANDS[command]
    monkeypatch.chdir(tmp_path)
    out = tmp_path / name
    words = special_file(out, kind)
    before = os.lstat(out)
    result = invoke_fast(*[a_result if a == "RESULT" else a for a in args], "-o", out)
    assert_bad_input(result, out, words + r", not a regular file; the [a-z ]+ would replace it\. "
                     r"Fix: give -o the name of a regular file, or a new one")
    after = os.lstat(out)
    assert (after.st_mode, after.st_ino) == (before.st_mode, before.st_ino)
    assert not list(tmp_path.glob(".*.part"))


# --- names that would drive the terminal, lines that would grow with the input -------------

def test_escape_codes_in_a_topic_name_are_shown_escaped(tmp_path):
    log = tripod_mcap(tmp_path / "esc.mcap", {"/pad1/force": [GOOD_JSON], "/pad2/force": [GOOD_JSON],
                                              ESCAPES: [GOOD_JSON]})
    err = assert_bad_input(invoke("decompose", log, "--layout", "tripod-120", "-m", "vl"), log, r"no topic /pad3/force")
    assert "\x1b" not in err and "\x07" not in err and r"\x1b]0;PWNED\x07\x1b[2J" in err
    info = invoke("info", log, "--layout", "tripod-120")
    assert info.exit_code == 0, info.output
    assert "\x1b" not in info.output and r"\x1b]0;PWNED\x07" in info.stdout


def test_escape_codes_in_a_layout_name_are_shown_escaped(tmp_path):
    layout = tmp_path / "name.yaml"
    layout.write_text(f'name: "{ESCAPES.encode("unicode_escape").decode()}\\u202e"\n' + pads_yaml(3))
    info = invoke("info", tripod_mcap(tmp_path / "t.mcap"), "--layout", layout)
    assert info.exit_code == 0, info.output
    assert "\x1b" not in info.output and "\u202e" not in info.output
    assert r"layout: \x1b]0;PWNED\x07\x1b[2J\u202e (--layout" in info.stdout


def test_error_line_for_a_log_of_10000_topics_stays_short(tmp_path):
    topics = {f"/sensor{k:05d}/force": [GOOD_JSON] for k in range(10_000)}
    topics.update({"/pad1/force": [GOOD_JSON], "/pad2/force": [GOOD_JSON]})
    log = bare_mcap(tmp_path / "wide.mcap", topics)
    err = assert_bad_input(invoke("decompose", log, "--layout", "tripod-120", "-m", "vl"), log,
                           r"no topic /pad3/force \(pad 3\); its topics are: (/\w+/force, ){10}"
                           r"\.\.\. and 9,992 more\. Fix: ")
    assert len(err) < MAX_MESSAGE + 100


def test_error_line_for_a_huge_csv_header_stays_short(tmp_path):
    # 3,000 columns and a 100,000-character one (the CSV reader's own size limits are the
    # readers' concern; here: what the message shows of them)
    log = tmp_path / "wide.csv"
    header = ["t_ns", *(f"column{k}" for k in range(3_000)), "x" * 100_000]
    log.write_text(",".join(header) + "\n" + ",".join(["1"] * len(header)) + "\n")
    err = assert_bad_input(invoke_fast("decompose", log, "--layout", "tripod-120", "-m", "vl"), log,
                           r"missing columns pad1_fx, .*pad3_fz; the header is: t_ns, column0, column1, "
                           r".*column9, \.\.\. and 2,991 more\. Fix: set each pad's `columns`")
    assert len(err) < MAX_MESSAGE + 100 and "x" * 200 not in err


WIDE_CHILD = """
import sys
from pathlib import Path
from ifdt_cli.errors import InputError
from ifdt_cli.io import open_log

try:
    open_log(Path(sys.argv[1])).describe()
except InputError as err:
    print(err)
"""


def test_csv_header_of_100000_columns_is_checked_in_linear_time(tmp_path):
    # a header check that counts each name in the whole header takes n^2 steps: hours near the
    # line limit (30,001 columns took 34 s); in a child, so that a slow check fails, not hangs
    names = [f"c{k}" for k in range(100_000)]
    log = tmp_path / "wide.csv"
    log.write_text(",".join(["t_ns", *names, "c99998"]) + "\n" + ",".join(["1"] * (len(names) + 2)) + "\n")
    child = subprocess.run([sys.executable, "-c", WIDE_CHILD, log], capture_output=True, text=True, timeout=60)
    assert "the header names column 'c99998' more than once" in child.stdout, child.stderr
    # the same width without the repeat decomposes with a tripod layout that reads 9 of its columns
    good = tmp_path / "good.csv"
    good.write_text(",".join([CSV_HEADER, *names]) + "\n" + "".join(
        f"{t},{ROW}," + ",".join(["0"] * len(names)) + "\n" for t in range(3)))
    result = invoke("decompose", good, "--layout", "tripod-120", "-m", "vl", "--no-progress")
    assert result.exit_code == 0 and "3 samples: 3 ok" in result.stdout, result.output


def test_any_message_is_printed_short_and_inert():
    from ifdt_cli.printable import printable

    items = ", ".join(f"c{k}" for k in range(5_000_000))          # a 50 MB header
    start = time.monotonic()
    line = printable(f"x.csv: the header is: {items}. Fix: list them, or not")
    assert time.monotonic() - start < 5
    assert line == ("x.csv: the header is: c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, ... and 4,999,990 more. "
                    "Fix: list them, or not")
    assert printable("a\x1b[2Jb\u202ec\udcff\nd") == r"a\x1b[2Jb\u202ec\udcff\nd"
    assert printable("line 3, column t: 'x' is bad. Fix: a, b") == "line 3, column t: 'x' is bad. Fix: a, b"
    long = printable("value " + "v" * 10_000_000 + ". Fix: shorten it")
    assert long == "value " + "v" * 100 + "…. Fix: shorten it"


# --- a read-only install --------------------------------------------------------------------

@pytest.fixture
def read_only_kernel_folders(tmp_path, monkeypatch):
    """numba's own cache places unwritable (as in a read-only install), a private temp dir."""
    places = {cache_dirs.KERNEL_PACKAGE / "__pycache__", cache_dirs.numba_user_cache_dir()}
    writable = cache_dirs.writable
    monkeypatch.setattr(cache_dirs, "writable", lambda folder: folder not in places and writable(folder))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("NUMBA_CACHE_DIR", "")      # so that the original state is restored after
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    numba = sys.modules.get("numba")
    if numba is not None:                           # this process's numba is left as it was
        monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    return tmp_path


def test_numba_cache_falls_back_to_a_private_temp_folder(read_only_kernel_folders, monkeypatch):
    with pytest.warns(IfdtWarning, match=r"are not writable: the compiled kernels are cached in "):
        folder = cache_dirs.ensure_cache_dir()
    assert folder.parent == read_only_kernel_folders and os.environ["NUMBA_CACHE_DIR"] == str(folder)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    # the next run reuses the folder, silently
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cache_dirs.ensure_cache_dir() == folder
    # a folder set by the user is left alone
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere/else")
    assert cache_dirs.ensure_cache_dir() is None and os.environ["NUMBA_CACHE_DIR"] == "/somewhere/else"


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX permissions")
@pytest.mark.parametrize("plant", ["open-to-others", "symlink"])
def test_numba_cache_never_uses_a_folder_others_can_write(read_only_kernel_folders, plant, monkeypatch):
    expected = read_only_kernel_folders / f"ifdt-numba-{os.getuid()}"
    if plant == "symlink":
        elsewhere = read_only_kernel_folders / "elsewhere"
        elsewhere.mkdir()
        expected.symlink_to(elsewhere)
    else:
        expected.mkdir()
        expected.chmod(0o777)
    with pytest.warns(IfdtWarning):
        folder = cache_dirs.ensure_cache_dir()
    assert folder != expected and folder.name.startswith("ifdt-numba-") and folder.parent == read_only_kernel_folders
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700


def _site_packages() -> list[str]:
    import site

    return [p for p in site.getsitepackages() if Path(p).is_dir()]


def _read_only_runner(probe: Path) -> list[str]:
    """The command prefix under which a file without write permission cannot be written: none
    for a user, and for root (who ignores permissions) root without the capabilities that
    override them. Skips when neither can be had."""
    prefix = []
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root, and no setpriv to drop the permission override")
        prefix = [setpriv, "--bounding-set=-dac_override,-dac_read_search"]
    touched = subprocess.run([*prefix, sys.executable, "-c", f"open({str(probe)!r}, 'w')"],
                             capture_output=True)
    if touched.returncode == 0:
        pytest.skip("files without write permission can be written here")
    return prefix


def _compile_processes_of(venv: Path) -> list[str]:
    """The command lines of running processes of the Python of ``venv`` that compile the
    solver's kernels."""
    lines = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            words = cmdline.read_bytes().split(b"\0")
        except OSError:   # the process ended while being looked at
            continue
        if words[0].startswith(str(venv).encode()) and b"ifdt_cli.solvers.compiled" in words:
            lines.append(" ".join(w.decode(errors="replace") for w in words))
    return lines


def test_read_only_install_decomposes_and_leaves_no_compile_behind(tmp_path):
    """A wheel installed into a fresh venv, the venv and HOME made read-only: `ifdt decompose`
    of a symmetric tripod (whose samples the root relaxation certifies) works, with at most one
    line about the cache folder, and ends the compile of the kernel it did not need."""
    source = tmp_path / "src"
    repo = Path(__file__).resolve().parents[1]
    shutil.copytree(repo / "ifdt_cli", source / "ifdt_cli", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(repo / name, source / name)
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(source), "-w",
                            str(tmp_path / "dist")], capture_output=True, text=True, timeout=300)
    wheels = list((tmp_path / "dist").glob("ifdt_cli-*.whl"))
    if built.returncode != 0 or not wheels:
        pytest.skip(f"the wheel cannot be built offline: {built.stderr.strip()[-300:]}")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                    "--no-index", str(wheels[0])], check=True, timeout=300)
    # the dependencies come from this environment (a path in a .pth file; its own .pth files,
    # such as an editable install of ifdt, are not read from there)
    target = Path(subprocess.run([python, "-c", "import site; print(site.getsitepackages()[0])"],
                                 capture_output=True, text=True, check=True).stdout.strip())
    (target / "deps.pth").write_text("\n".join(_site_packages()) + "\n")
    home, scratch, out = tmp_path / "home", tmp_path / "tmp", tmp_path / "out"
    for folder in (home, scratch, out):
        folder.mkdir()
    log = write_log(tmp_path / "tripod.mcap", simulate_trial(TRIPOD, duration_s=2.0, rate_hz=200.0, seed=3), TRIPOD)
    try:
        subprocess.run(["chmod", "-R", "a-w", str(venv), str(home)], check=True)
        prefix = _read_only_runner(target / "probe")
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(home), "TMPDIR": str(scratch),
               "LANG": "C.UTF-8"}
        # run from the output folder: `python -c` puts the working folder (here: this tree) first
        where = subprocess.run([*prefix, python, "-c", "import ifdt_cli; print(ifdt_cli.__file__)"],
                               env=env, cwd=out, capture_output=True, text=True, check=True).stdout
        assert where.startswith(str(venv)), where       # the installed wheel, not this tree
        run = subprocess.run([*prefix, venv / "bin" / "ifdt", "decompose", log, "-o",
                              out / "x.parquet", "--no-progress"], env=env, cwd=out, capture_output=True,
                             text=True, timeout=400)
        left = _compile_processes_of(venv)
    finally:
        subprocess.run(["chmod", "-R", "u+w", str(venv), str(home)], check=True)
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stderr and "396 samples: 396 ok; 396 certified" in run.stdout
    assert not left, left
    assert (out / "x.parquet").stat().st_size > 0
    notes = [line for line in run.stderr.splitlines() if line.startswith("warning:")]
    assert len(notes) == 1 and f"cached in {scratch}" in notes[0], run.stderr
    assert not list(venv.rglob("*.nbi")), "the read-only venv was written"


def test_plot_with_a_read_only_home_says_nothing_about_it(tmp_path):
    """matplotlib's folders in a read-only home: `decompose --plot` draws, twice, with not a word
    (matplotlib itself warns in two lines and makes a new temporary folder every run)."""
    home, scratch, out = tmp_path / "home", tmp_path / "tmp", tmp_path / "out"
    for folder in (home, scratch, out):
        folder.mkdir()
    home.chmod(0o555)
    try:
        prefix = _read_only_runner(home / "probe")
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(home), "TMPDIR": str(scratch),
               "LANG": "C.UTF-8"}
        command = [*prefix, sys.executable, "-c", "from ifdt_cli.cli import main; main()", "decompose",
                   SAMPLES / "dyad.mcap", "-m", "vl", "-o", out / "d.parquet", "--plot", "--no-progress"]
        runs = [subprocess.run(command, env=env, cwd=out, capture_output=True, text=True, timeout=120)
                for _ in range(2)]
    finally:
        home.chmod(0o755)
    for run in runs:
        assert run.returncode == 0, run.stderr
        noted = [line for line in run.stderr.splitlines() if not line.startswith(("wrote ", "1 log: "))]
        assert noted == [], run.stderr
    assert (out / "d.png").stat().st_size > 0
    assert list((scratch / f"ifdt-matplotlib-{os.getuid()}").glob("fontlist*.json")), "the font cache is not kept"
