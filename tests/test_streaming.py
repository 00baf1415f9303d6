"""Long logs in bounded memory: results that do not depend on how the log was cut into blocks,
fast readers that agree with the libraries' own, one schema for every results file, ROS 2 bags."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from ifdt_cli.errors import IfdtError
from ifdt_cli.compare import run_compare
from ifdt_cli.io import describe_log, read_streams, write_log
from ifdt_cli.parallel import expand_inputs
from ifdt_cli.pipeline import (
    RunPlan,
    decompose_trial,
    load_trial,
    process_log,
)
from ifdt_cli.results import SCHEMA, read_results
from ifdt_cli.simulate import simulate_trial
from helpers import DYAD, TRIPOD



@pytest.fixture(scope="module")
def tripod_trial():
    return simulate_trial(TRIPOD, duration_s=5.0, rate_hz=1000.0, seed=21)


@pytest.fixture(scope="module")
def dyad_trial():
    return simulate_trial(DYAD, duration_s=0.5, rate_hz=200.0, seed=22)


def _without_timing(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns="solve_us")


@pytest.mark.parametrize("name", ["log.mcap", "log.csv"])
def test_results_do_not_depend_on_the_block_size(tmp_path, tripod_trial, name):
    log = write_log(tmp_path / name, tripod_trial, TRIPOD)
    frames = []
    for readings in (97, 5_000, 10_000_000):        # blocks far smaller and larger than a chunk
        out = process_log(log, RunPlan(method="ifdt", block_readings=readings), tmp_path / f"{readings}.parquet")
        assert out.samples > 4000
        frames.append(read_results(out.output)[0])
    for frame in frames[1:]:
        pd.testing.assert_frame_equal(_without_timing(frame), _without_timing(frames[0]), check_exact=True)
    # and the same as the whole trial decomposed in memory
    trial = load_trial(log)
    whole = decompose_trial(trial, "ifdt")
    ifdt = frames[0]
    np.testing.assert_array_equal(ifdt["fc_x"].to_numpy().reshape(-1, 3), whole.compensating[:, :, 0])
    np.testing.assert_array_equal(ifdt["t_ns"].to_numpy()[::3], trial.t_ns)


def test_resampled_stream_matches_the_whole_log(tmp_path, tripod_trial):
    log = write_log(tmp_path / "r.csv", tripod_trial, TRIPOD)
    small = process_log(log, RunPlan(method="vl", rate_hz=333.0, block_readings=50), tmp_path / "a.parquet")
    large = process_log(log, RunPlan(method="vl", rate_hz=333.0), tmp_path / "b.parquet")
    pd.testing.assert_frame_equal(_without_timing(read_results(small.output)[0]),
                                  _without_timing(read_results(large.output)[0]), check_exact=True)


@pytest.mark.parametrize("encoding", ["json", "json-nested", "ros2", "ros2-vector3"])
def test_mcap_batch_reader_agrees_with_the_mcap_library(tmp_path, tripod_trial, encoding):
    log = write_log(tmp_path / "log.mcap", tripod_trial, TRIPOD, encoding=encoding)
    ours = read_streams(log, TRIPOD)
    ros2 = DecoderFactory()
    expected: dict[str, list] = {}
    with log.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if encoding.startswith("json"):
                msg = json.loads(message.data)
                value = [msg["force"][k] for k in "xyz"] if "force" in msg else [msg[k] for k in ("fx", "fy", "fz")]
            else:
                decoded = ros2.decoder_for("cdr", schema)(message.data)
                vector = decoded.vector if hasattr(decoded, "vector") else decoded.wrench.force
                value = [vector.x, vector.y, vector.z]
            expected.setdefault(channel.topic, []).append((message.log_time, value))
    for pad in TRIPOD.pads:
        times, values = zip(*expected[pad.topic])
        np.testing.assert_array_equal(ours.streams[pad.id].t_ns, times)
        np.testing.assert_array_equal(ours.streams[pad.id].values, np.array(values))


def test_csv_fast_path_and_csv_module_agree(tmp_path, tripod_trial):
    clean = write_log(tmp_path / "clean.csv", tripod_trial, TRIPOD, time_column="t")
    text = clean.read_text().splitlines(keepends=True)
    # a comment half-way and spaces around one number: pyarrow hands that block over
    text.insert(len(text) // 2, "# the operator sneezed here\n")
    text[len(text) // 3] = text[len(text) // 3].replace(",", " , ", 1)
    odd = tmp_path / "odd.csv"
    odd.write_text("".join(text))
    (tmp_path / "odd.layout.yaml").write_text((tmp_path / "clean.layout.yaml").read_text())
    a, b = read_streams(clean, TRIPOD), read_streams(odd, TRIPOD)
    for pid in TRIPOD.pad_ids:
        np.testing.assert_array_equal(a.streams[pid].t_ns, b.streams[pid].t_ns)
        np.testing.assert_array_equal(a.streams[pid].values, b.streams[pid].values)
        np.testing.assert_array_equal(a.streams[pid].t_ns, tripod_trial.streams[pid].t_ns)
        np.testing.assert_array_equal(a.streams[pid].values, tripod_trial.streams[pid].values)
    assert describe_log(odd).streams == describe_log(clean).streams


def test_info_of_an_mcap_comes_from_its_index(tmp_path, tripod_trial):
    log = write_log(tmp_path / "log.mcap", tripod_trial, TRIPOD)
    info = {s.name: s for s in describe_log(log).streams}
    for pad in TRIPOD.pads:
        t = tripod_trial.streams[pad.id].t_ns
        assert (info[pad.topic].count, info[pad.topic].first_ns, info[pad.topic].last_ns) == (t.size, t.min(), t.max())


def test_dyad_decompose_and_tripod_compare_read_as_one_dataset(tmp_path, dyad_trial, tripod_trial):
    (tmp_path / "in").mkdir()
    dyad_log = write_log(tmp_path / "in" / "dyad.mcap", dyad_trial, DYAD)
    tripod_log = write_log(tmp_path / "in" / "tripod.csv",
                           simulate_trial(TRIPOD, duration_s=0.3, rate_hz=100.0, seed=3), TRIPOD)
    process_log(dyad_log, RunPlan(method="vl", output_dir=tmp_path))
    # yn has no solution on the dyad: its string columns are null in every row, and still typed
    run_compare(dyad_log, methods=["vl", "yn"], output_dir=tmp_path, figure=False)
    run_compare(tripod_log, methods=["vl", "yn", "ifdt"], output_dir=tmp_path, figure=False)
    files = sorted(tmp_path.glob("*.parquet"))
    assert [f.name for f in files] == ["dyad.compare.parquet", "dyad.ifdt.parquet", "tripod.compare.parquet"]
    for f in files:
        schema = pq.read_schema(f)
        assert schema.remove_metadata().equals(SCHEMA.remove_metadata(), check_metadata=False)
        assert not [field.name for field in schema if pa.types.is_null(field.type)]
        assert schema.field("f_x").metadata == {b"unit": b"N"} and schema.field("r_x").metadata == {b"unit": b"m"}
        assert pq.ParquetFile(f).metadata.row_group(0).column(0).compression == "ZSTD"
    table = ds.dataset(files, format="parquet").to_table()
    assert set(table.column("method").to_pylist()) == {"vl", "yn", "ifdt"}
    assert pa.types.is_dictionary(table.schema.field("status").type)
    assert table.schema.field("certified").type == pa.bool_()
    yn_rows = pc_equal(table, "method", "yn")
    assert table.filter(yn_rows).column("yn_grasp_mode").null_count < table.filter(yn_rows).num_rows


def pc_equal(table: pa.Table, column: str, value: str) -> pa.Array:
    import pyarrow.compute as pc

    return pc.equal(table.column(column).cast(pa.string()), value)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_ros2_bag_is_one_recording(tmp_path, dyad_trial, storage):
    bag = write_log(tmp_path / "trial7", dyad_trial, DYAD, encoding=storage)
    assert (bag / "metadata.yaml").is_file()
    assert expand_inputs([tmp_path]) == [bag]                        # one log, not a folder of logs
    summary = process_log(bag, RunPlan(method="vl"))
    assert summary.output == tmp_path / "trial7.ifdt.parquet"
    reference = write_log(tmp_path / "same.mcap", dyad_trial, DYAD, encoding="ros2")
    ours, theirs = read_results(summary.output)[0], read_results(process_log(reference, RunPlan(method="vl")).output)[0]
    pd.testing.assert_frame_equal(_without_timing(ours), _without_timing(theirs), check_exact=True)
    if storage == "sqlite3":                    # the storage file alone is a bag too
        db3 = next(bag.glob("*.db3"))
        alone = tmp_path / "alone.db3"
        alone.write_bytes(db3.read_bytes())
        frame = read_results(process_log(alone, RunPlan(method="vl", layout=DYAD)).output)[0]
        pd.testing.assert_frame_equal(_without_timing(frame), _without_timing(ours), check_exact=True)
    info = describe_log(bag)
    assert {s.name: s.count for s in info.streams} == {p.topic: len(dyad_trial.streams[p.id]) for p in DYAD.pads}


def test_readings_out_of_order_across_blocks_are_refused(tmp_path, tripod_trial):
    log = write_log(tmp_path / "long.csv", tripod_trial, TRIPOD, encoding="long")
    lines = log.read_text().splitlines(keepends=True)
    lines.append(lines[1])                      # pad 1's first reading again, at the very end
    log.write_text("".join(lines))
    with pytest.raises(IfdtError, match="readings are not in time order"):
        process_log(log, RunPlan(method="vl", block_readings=500), tmp_path / "x.parquet")


def test_reading_results_and_logs_loads_no_solver():
    code = ("import sys, ifdt_cli.results, ifdt_cli.plots, ifdt_cli.io, ifdt_cli.methods;"
            "print(sorted({'casadi', 'numba'} & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
