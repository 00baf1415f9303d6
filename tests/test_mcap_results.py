"""MCAP results for Foxglove: each written file read back with the mcap reader, every message
decoded (protobuf through the schemas in the file, JSON), and compared with the Parquet result of
the same log, on MCAP, CSV and ROS 2 bag inputs."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory

from ifdt_cli.io import open_log, write_log
from ifdt_cli.io.mcap_results import RESULTS_RECORD
from ifdt_cli.layout import layout_to_yaml
from ifdt_cli.model import Stream
from ifdt_cli.results import read_results
from ifdt_cli.simulate import simulate_trial
from helpers import DYAD, SAMPLES, TRIPOD, invoke

VECTORS = {"f": "f", "fm": "manipulating", "fc": "compensating"}
PROTOBUF = DecoderFactory()


def _decoded(schema, channel, message):
    if channel.message_encoding == "json":
        return json.loads(message.data)
    return PROTOBUF.decoder_for(channel.message_encoding, schema)(message.data)


def read_back(path: Path) -> dict:
    """Everything in an MCAP file: per topic its channels and decoded messages, the raw message
    records, the metadata records and the attachments (CRCs checked)."""
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        topics: dict[str, list] = {}
        raw = []
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            topics.setdefault(channel.topic, []).append((message.log_time, _decoded(schema, channel, message)))
            raw.append((channel.topic, message.log_time, message.publish_time, message.sequence, message.data))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = [(a.name, a.media_type, a.data) for a in reader.iter_attachments()]
    channels = {c.topic: (c, summary.schemas.get(c.schema_id)) for c in summary.channels.values()}
    assert summary.statistics.message_count == len(raw)
    return {"topics": topics, "raw": raw, "metadata": metadata, "attachments": attachments, "channels": channels,
            "summary": summary}


def _recording(path: Path, trial) -> Path:
    """A dyad recording as an MCAP with more than the pads: the layout, a camera-like topic
    without schema, an attachment and a metadata record of its own."""
    write_log(path.with_suffix(".plain.mcap"), trial, DYAD)   # the pads as ifdt writes them
    with path.with_suffix(".plain.mcap").open("rb") as source, path.open("wb") as f:
        reader = make_reader(source)
        writer = McapWriter(f)
        writer.start(profile="", library="test recorder")
        writer.add_metadata("ifdt.layout", {"yaml": layout_to_yaml(DYAD)})
        writer.add_metadata("trial", {"subject": "7", "task": "circle"})
        writer.add_attachment(create_time=1, log_time=2, name="calibration.json", media_type="application/json",
                              data=b'{"gain": 1}')
        ids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.id not in ids:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schema_id,
                                                          {"pad": channel.topic})
            writer.add_message(ids[channel.id], log_time=message.log_time, publish_time=message.log_time + 7,
                               sequence=message.sequence, data=message.data)
        camera = writer.register_channel("/camera/note", "json", 0)
        for k in range(5):
            writer.add_message(camera, log_time=10_000_000 * k, publish_time=0, sequence=k,
                               data=json.dumps({"frame": k}).encode())
        writer.finish()
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """The same dyad trial as an MCAP recording, a wide CSV (sidecar layout) and a ROS 2 bag;
    pad 2 is silent for 50 ms in the middle, so that some samples are missing."""
    folder = tmp_path_factory.mktemp("mcap_results")
    trial = simulate_trial(DYAD, duration_s=0.6, rate_hz=200.0, seed=5)
    gap = trial.streams[2]
    keep = (gap.t_ns < 250_000_000) | (gap.t_ns > 300_000_000)
    streams = {**trial.streams, 2: Stream(gap.t_ns[keep], gap.values[keep])}
    return {"mcap": _recording(folder / "dyad.mcap", replace(trial, streams=streams)),
            "csv": write_log(folder / "dyad.csv", streams, DYAD),
            "bag": write_log(folder / "dyad_bag", streams, DYAD)}


@pytest.fixture(scope="module", params=["mcap", "csv", "bag"])
def written(request, logs) -> dict:
    """One input decomposed twice (IFDT): to Parquet and to MCAP; both read back."""
    log = logs[request.param]
    parquet, mcap = log.parent / f"{log.stem}.{request.param}.parquet", log.parent / f"{log.stem}.{request.param}.mcap"
    for target in (parquet, mcap):
        result = invoke("decompose", log, "-o", target, "--no-progress", "--jobs", "1")
        assert result.exit_code == 0, result.output
    table, meta = read_results(parquet)
    return {"kind": request.param, "log": log, "table": table, "meta": meta, "mcap": mcap, "file": read_back(mcap)}


def test_channels_carry_foxglove_schemas(written):
    channels = written["file"]["channels"]
    for topic, name in (("/ifdt/scene", "foxglove.SceneUpdate"), ("/ifdt/transforms", "foxglove.FrameTransforms")):
        channel, schema = channels[topic]
        assert (channel.message_encoding, schema.encoding, schema.name) == ("protobuf", "protobuf", name)
    for pad in DYAD.pad_ids:
        for part in ("manipulating", "compensating"):
            assert channels[f"/ifdt/pad{pad}/{part}"][0].message_encoding == "json"
    transforms = written["file"]["topics"]["/ifdt/transforms"]
    frame = transforms[0][1].transforms[0]
    assert (frame.parent_frame_id, frame.child_frame_id) == ("world", "object")


def _samples(table):
    """Per sample of a Parquet result: t_ns, status and (N, 3) arrays of r, f, fm, fc."""
    table = table.sort_values(["sample", "contact"])
    n = len(DYAD.pads)
    out = {}
    for key in ("r", "f", "fc", "fm"):
        out[key] = table[[f"{key}_x", f"{key}_y", f"{key}_z"]].to_numpy(float).reshape(-1, n, 3)
    out["t_ns"] = table["t_ns"].to_numpy()[::n]
    out["status"] = table["status"].to_numpy()[::n]
    return out


def _arrow_vector(arrow, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """An arrow's start [m] and the force it draws [N]: +x turned by its orientation, times its
    length over the scale."""
    q = arrow.pose.orientation
    direction = np.array([1 - 2 * (q.y**2 + q.z**2), 2 * (q.x * q.y + q.w * q.z), 2 * (q.x * q.z - q.w * q.y)])
    start = np.array([arrow.pose.position.x, arrow.pose.position.y, arrow.pose.position.z])
    return start, direction * (arrow.shaft_length + arrow.head_length) / scale


def test_one_scene_update_per_sample_with_the_parquet_forces(written):
    samples = _samples(written["table"])
    scenes = written["file"]["topics"]["/ifdt/scene"]
    assert [t for t, _ in scenes] == samples["t_ns"].tolist()
    checked = 0
    for k, (t, update) in enumerate(scenes):
        forces = next(e for e in update.entities if e.id == "forces")
        assert forces.frame_id == "object"
        assert forces.timestamp.seconds * 10**9 + forces.timestamp.nanos == t
        scale = float({kv.key: kv.value for kv in forces.metadata}["scale_m_per_N"])
        status = samples["status"][k]
        expected = list(VECTORS) if status == "ok" else [] if status == "missing" else ["f"]
        assert len(forces.arrows) == len(expected) * len(DYAD.pads)
        arrows = iter(forces.arrows)
        for i in range(len(DYAD.pads)):
            for key in expected:
                start, vector = _arrow_vector(next(arrows), scale)
                np.testing.assert_allclose(start, samples["r"][k, i], atol=1e-12)
                np.testing.assert_allclose(vector, samples[key][k, i], atol=1e-9, rtol=1e-9)
                checked += 1
        assert {e.id for e in update.entities} == {"forces", "object"}
    assert checked > 3 * len(DYAD.pads) * 50


def test_missing_samples_have_status_missing_and_no_arrows(written):
    samples = _samples(written["table"])
    missing = np.flatnonzero(samples["status"] == "missing")
    assert missing.size >= 5     # the silent 50 ms of pad 2
    diagnostics = written["file"]["topics"]["/ifdt/sample"]
    scenes = written["file"]["topics"]["/ifdt/scene"]
    for k in missing:
        assert diagnostics[k][1]["status"] == "missing"
        assert not next(e for e in scenes[k][1].entities if e.id == "forces").arrows
    assert [m["status"] for _, m in diagnostics] == samples["status"].tolist()


def test_sample_diagnostics_and_pad_topics_match_the_parquet(written):
    table = written["table"].sort_values(["sample", "contact"])
    n = len(DYAD.pads)
    diagnostics = written["file"]["topics"]["/ifdt/sample"]
    first_rows = table.iloc[::n]
    for (_, message), (_, row) in zip(diagnostics, first_rows.iterrows()):
        assert message["sample"] == row["sample"] and message["method"] == "ifdt"
        for name in ("objective", "upper_bound", "margin"):
            assert (message[name] is None and not np.isfinite(row[name])) or message[name] == row[name]
        for name in ("certified", "switch"):
            assert message[name] == (None if pd.isna(row[name]) else bool(row[name]))
    for pad in DYAD.pad_ids:
        rows = table[table["contact"] == pad]
        for part, prefix in (("manipulating", "fm"), ("compensating", "fc")):
            messages = written["file"]["topics"][f"/ifdt/pad{pad}/{part}"]
            assert [t for t, _ in messages] == rows["t_ns"].tolist()
            got = np.array([[np.nan if m["force"][a] is None else m["force"][a] for a in "xyz"] for _, m in messages])
            np.testing.assert_array_equal(got, rows[[f"{prefix}_x", f"{prefix}_y", f"{prefix}_z"]].to_numpy(float))


def test_the_recording_is_in_the_file_unchanged(written, logs):
    out = written["file"]
    if written["kind"] != "mcap":
        # readings of a CSV or a bag: each pad's readings as read, on its own topic
        streams = open_log(written["log"]).read(DYAD).streams
        for pad in DYAD.pads:
            messages = out["topics"][pad.topic]
            assert [t for t, _ in messages] == streams[pad.id].t_ns.tolist()
            np.testing.assert_array_equal([[m["force"][a] for a in "xyz"] for _, m in messages], streams[pad.id].values)
        assert "ifdt.layout" in out["metadata"]
        return
    source = read_back(written["log"])
    # every message record as it was: topic, log and publish time, sequence and bytes
    assert Counter(r for r in out["raw"] if not r[0].startswith("/ifdt/")) == Counter(source["raw"])
    for topic, (channel, schema) in source["channels"].items():
        copied, copied_schema = out["channels"][topic]
        assert copied == channel and copied_schema == schema     # ids, metadata, schema bytes
    for name, record in source["metadata"].items():
        assert out["metadata"][name] == record
    assert out["attachments"] == source["attachments"]
    assert out["summary"].statistics.message_count - len(source["raw"]) == sum(
        len(v) for k, v in out["topics"].items() if k.startswith("/ifdt/"))


def test_results_metadata_is_the_parquets(written):
    record = written["file"]["metadata"][RESULTS_RECORD]
    for key in ("ifdt.layout", "ifdt.settings", "ifdt.version"):
        assert record[key] == written["meta"][key]
    assert json.loads(record["ifdt.source"]) == json.loads(written["meta"]["ifdt.source"])
    assert record["foxglove.parent_frame"] == "world"


def test_a_result_file_decomposes_like_its_log(written, tmp_path):
    """The MCAP result read as a log: the same pads, the same decomposition; written as MCAP
    again, its old results are replaced, not doubled."""
    again = tmp_path / "again.parquet"
    result = invoke("decompose", written["mcap"], "-o", again, "--no-progress", "--jobs", "1")
    assert result.exit_code == 0, result.output
    table, _ = read_results(again)
    first = written["table"]
    for column in ("t_ns", "contact", "f_x", "f_y", "f_z", "fm_x", "fc_y", "status"):
        assert table[column].tolist() == first[column].tolist() or np.allclose(
            table[column].to_numpy(float), first[column].to_numpy(float), equal_nan=True, rtol=0, atol=1e-12)
    info = invoke("info", written["mcap"])
    assert info.exit_code == 0 and "/ifdt/scene" in info.stdout and "foxglove.SceneUpdate" in info.stdout
    twice = tmp_path / "twice.mcap"
    assert invoke("decompose", written["mcap"], "-o", twice, "--no-progress", "--method", "vl").exit_code == 0
    file = read_back(twice)
    assert Counter(c.topic for c, _ in file["channels"].values())["/ifdt/scene"] == 1
    assert len(file["topics"]["/ifdt/scene"]) == len(written["file"]["topics"]["/ifdt/scene"])
    assert json.loads(file["metadata"][RESULTS_RECORD]["ifdt.settings"])["method"] == "vl"


def test_compare_writes_each_method_under_its_own_topics(logs, tmp_path):
    result = invoke("compare", logs["csv"], "--methods", "vl,ifdt", "-o", tmp_path, "--mcap", "--no-plot",
                    "--no-progress", "--parent-frame", "base_link")
    assert result.exit_code == 0, result.output
    file = read_back(tmp_path / "dyad.compare.mcap")
    vl, ifdt = file["topics"]["/ifdt/vl/scene"], file["topics"]["/ifdt/ifdt/scene"]
    assert len(vl) == len(ifdt) > 0
    assert file["topics"]["/ifdt/ifdt/transforms"][0][1].transforms[0].parent_frame_id == "base_link"
    assert (tmp_path / "dyad.compare.parquet").exists()


def test_without_the_sdk_mcap_output_names_the_extra(logs, tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "foxglove" else real(name, *a))
    result = invoke("decompose", logs["csv"], "-o", tmp_path / "out.mcap", "--no-progress")
    assert result.exit_code == 2
    assert "ifdt-cli[foxglove]" in result.output
    assert not list(tmp_path.iterdir())


def test_never_over_the_input_and_nothing_left_after_an_error(logs, tmp_path):
    before = logs["mcap"].read_bytes()
    result = invoke("decompose", logs["mcap"], "-o", logs["mcap"], "--no-progress")
    assert result.exit_code == 2 and "reads" in result.output
    assert logs["mcap"].read_bytes() == before
    # times before 0 cannot be MCAP log times: refused, and no file (nor temporary) is left
    trial = simulate_trial(TRIPOD, duration_s=0.1, rate_hz=100.0, seed=1)
    early = {p: Stream(s.t_ns - 10**9, s.values) for p, s in trial.streams.items()}
    log = write_log(tmp_path / "early.csv", early, TRIPOD)
    result = invoke("decompose", log, "-o", tmp_path / "early.mcap", "--no-progress", "--method", "vl")
    assert result.exit_code == 2 and "negative" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["early.csv", "early.layout.yaml"]


def test_the_shipped_layout_shows_topics_the_file_has(logs, tmp_path):
    """docs/foxglove-layout.json: every topic a panel reads is in a dyad's MCAP result."""
    layout = json.loads((Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json").read_text())
    wanted = set()
    for config in layout["configById"].values():
        wanted |= set(config.get("topics", {}))
        wanted |= {p["value"].split(".")[0] for p in config.get("paths", [])}
        if "topicPath" in config:
            wanted.add(config["topicPath"])
    out = tmp_path / "dyad.mcap"
    assert invoke("decompose", logs["mcap"], "-o", out, "--method", "vl", "--no-progress").exit_code == 0
    file = read_back(out)
    assert wanted <= set(file["topics"]) and "/ifdt/scene" in wanted
    fields = {p["value"].split(".", 1)[1] for c in layout["configById"].values() for p in c.get("paths", [])}
    assert fields <= {"force_norm", "fz"}
    assert "fz" in file["topics"]["/pad1/force"][0][1] and "force_norm" in file["topics"]["/ifdt/pad1/compensating"][0][1]


def test_a_truncated_recording_is_copied_up_to_its_damage(logs, tmp_path):
    plain = logs["mcap"].with_suffix(".plain.mcap")     # small chunks, as ifdt writes logs
    data = plain.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    result = invoke("decompose", cut, "-o", tmp_path / "cut.ifdt.mcap", "--method", "vl", "--no-progress")
    assert result.exit_code == 0, result.output
    assert "truncated" in result.output
    file = read_back(tmp_path / "cut.ifdt.mcap")
    assert "truncated" in file["metadata"][RESULTS_RECORD]["ifdt.damage"]
    source = read_back(plain)["raw"]
    copied = [r for r in file["raw"] if not r[0].startswith("/ifdt/")]
    assert 0 < len(copied) < len(source) and set(copied) <= set(source)


@pytest.mark.parametrize("t_ns", [0, 1, 999_999_999, 10**9, 10**9 + 1, 16_384, 1_734_000_000_123_456_789, 2**32 * 10**9 - 1])
def test_scene_timestamps_are_encoded_as_the_sdk_encodes_them(t_ns):
    import foxglove.messages as fm

    from ifdt_cli.foxglove_scene import entity_timestamps

    sec, nsec = divmod(t_ns, 10**9)
    assert entity_timestamps(np.array([t_ns]))[0] == fm.SceneEntity(timestamp=fm.Timestamp(sec=sec, nsec=nsec)).encode()


def test_torque_fields_where_the_contacts_transmit_torques(dyad):
    """Where the layout's contacts transmit torques the pad topics carry tauc_*/taum_*, by name;
    point contacts (whose torque columns are 0) carry no torque fields."""
    from ifdt_cli.foxglove_scene import FoxgloveEncoder
    from ifdt_cli.layout import load_layout
    from ifdt_cli.methods import decompose
    from ifdt_cli.results import result_batch
    from helpers import simulated_dyad

    handles = load_layout("handles-2")
    rng = np.random.default_rng(2)
    shape = (40, len(handles.pad_ids), 3)
    decomposition = decompose(rng.normal(size=shape), handles.contact_positions, "vl",
                              torques=rng.normal(size=shape), contacts=handles.contacts())
    batch = result_batch(decomposition, np.arange(40) * 10**6, handles.pad_ids, handles.contact_positions)
    groups = {g.topic: g for g in FoxgloveEncoder(handles).encode(batch)}
    for k, pad in enumerate(handles.pad_ids):
        for part, prefix in (("manipulating", "taum"), ("compensating", "tauc")):
            messages = [json.loads(m) for m in groups[f"/ifdt/pad{pad}/{part}"].data]
            rows = np.arange(k, batch.num_rows, len(handles.pad_ids))
            expected = np.column_stack([batch.column(f"{prefix}_{a}").to_numpy()[rows] for a in "xyz"])
            assert np.any(expected != 0.0)
            np.testing.assert_array_equal([[m["torque"][a] for a in "xyz"] for m in messages], expected)
            np.testing.assert_allclose([m["torque_norm"] for m in messages], np.linalg.norm(expected, axis=1))
    plain = result_batch(decompose(simulated_dyad(40), dyad.contact_positions, "vl"), np.arange(40) * 10**6,
                         dyad.pad_ids, dyad.contact_positions)
    pads = [g for g in FoxgloveEncoder(dyad).encode(plain) if "/pad" in g.topic]
    assert pads and all("torque" not in json.loads(m) for g in pads for m in g.data)


def test_a_folder_run_twice_skips_its_own_mcap_results(logs, tmp_path):
    folder = tmp_path / "trials"
    folder.mkdir()
    (folder / "dyad.mcap").write_bytes(logs["mcap"].read_bytes())
    for _ in range(2):
        result = invoke("decompose", folder, "--mcap", "--method", "vl", "--no-progress")
        assert result.exit_code == 0, result.output
    assert sorted(p.name for p in folder.iterdir()) == ["dyad.ifdt.mcap", "dyad.mcap"]


def test_a_parent_frame_that_is_no_frame_is_refused_before_any_work(tmp_path):
    for bad in ("", " ", "object"):
        result = invoke("decompose", str(SAMPLES / "dyad.mcap"), "-o", str(tmp_path / "x.mcap"), "--parent-frame", bad)
        assert result.exit_code == 2 and "--parent-frame" in result.output and "world" in result.output
        assert not (tmp_path / "x.mcap").exists()


def test_mcap_with_a_parquet_output_is_refused_not_ignored(tmp_path):
    result = invoke("decompose", str(SAMPLES / "dyad.mcap"), "-o", str(tmp_path / "x.parquet"), "--mcap")
    assert result.exit_code == 2 and "--mcap" in result.output and ".mcap" in result.output
    assert not (tmp_path / "x.parquet").exists()
