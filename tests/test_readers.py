"""Readers and writers: every log format round-trips, and every bad input is an InputError
that names what is wrong (docs/design.md, section 4)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ifdt_cli.errors import IfdtWarning, InputError, LayoutError, OutputError
from ifdt_cli.layout import layout_to_yaml, load_layout, parse_layout
from ifdt_cli.io import LogStreams, describe_log, embedded_layout_text, read_streams, sidecar_layout_path
from ifdt_cli.model import Stream
from ifdt_cli.simulate import simulate_trial
from ifdt_cli.io import write_log
from ifdt_cli.io.mcap import ROS2_MSGDEFS
from helpers import DYAD, SAMPLES, TRIPOD
from raw_logs import bare_mcap


@pytest.fixture(scope="module")
def trial():
    return simulate_trial(TRIPOD, duration_s=1.0, rate_hz=100.0, seed=3)


@pytest.fixture(scope="module")
def dyad_trial():
    return simulate_trial(DYAD, duration_s=0.5, rate_hz=100.0, seed=4)


FORMATS = [("log.mcap", "json"), ("log.mcap", "json-nested"), ("log.mcap", "ros2"),
           ("log.mcap", "ros2-vector3"), ("log.csv", "wide"), ("log.csv", "long")]


@pytest.mark.parametrize("name,encoding", FORMATS)
def test_round_trip_every_format(tmp_path, trial, name, encoding):
    path = write_log(tmp_path / name, trial, TRIPOD, encoding=encoding)
    logs = read_streams(path, TRIPOD)
    assert logs.damage is None and logs.source == path
    assert sorted(logs.streams) == TRIPOD.pad_ids
    for pad_id, written in trial.streams.items():
        got = logs.streams[pad_id]
        assert got.t_ns.dtype == np.int64 and got.values.shape == (len(written), 3)
        np.testing.assert_array_equal(got.t_ns, written.t_ns)
        np.testing.assert_allclose(got.values, written.values, rtol=0, atol=1e-9)


def test_round_trip_dyad_mcap_and_seconds_csv(tmp_path, dyad_trial):
    for path, kwargs in [(tmp_path / "d.mcap", {}), (tmp_path / "d.csv", {"time_column": "t"}),
                         (tmp_path / "r.csv", {"decimals": 6})]:
        write_log(path, dyad_trial, DYAD, **kwargs)
        logs = read_streams(path, DYAD)
        tol = 5.1e-7 if "decimals" in kwargs else 1e-12
        for pad_id, written in dyad_trial.streams.items():
            np.testing.assert_array_equal(logs.streams[pad_id].t_ns, written.t_ns)
            np.testing.assert_allclose(logs.streams[pad_id].values, written.values, rtol=0, atol=tol)
    assert "t,pad1_fx" in (tmp_path / "d.csv").read_text().splitlines()[0]


def test_csv_writes_sidecar_layout(tmp_path, trial):
    write_log(tmp_path / "trial3.csv", trial, TRIPOD, encoding="long")
    sidecar = sidecar_layout_path(tmp_path / "trial3.csv")
    assert sidecar == tmp_path / "trial3.layout.yaml"
    assert parse_layout(sidecar.read_text()).pads == TRIPOD.pads
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write left no temporary file


def test_embedded_layout_round_trips(tmp_path, trial):
    path = write_log(tmp_path / "log.mcap", trial, TRIPOD, encoding="ros2")
    text = embedded_layout_text(path)
    assert text == layout_to_yaml(TRIPOD)
    assert parse_layout(text).pads == TRIPOD.pads
    assert embedded_layout_text(write_log(tmp_path / "log.csv", trial, TRIPOD)) is None


def test_embedded_layout_absent(tmp_path):
    path = bare_mcap(tmp_path / "bare.mcap", {"/pad1/force": [b'{"fx":1,"fy":2,"fz":3}']})
    assert embedded_layout_text(path) is None


def test_describe_log(tmp_path, trial):
    for name, encoding in [("log.mcap", "json"), ("log.csv", "wide"), ("long.csv", "long")]:
        info = describe_log(write_log(tmp_path / name, trial, TRIPOD, encoding=encoding))
        assert [s.count for s in info.streams] == [len(trial.streams[p]) for p in TRIPOD.pad_ids]
        for s, pad in zip(info.streams, TRIPOD.pad_ids):
            assert s.first_ns == trial.streams[pad].t_ns[0] and s.last_ns == trial.streams[pad].t_ns[-1]
            assert s.rate_hz == pytest.approx(100.0, rel=0.03)
        assert info.duration_s == pytest.approx(1.0, abs=0.02)
        text = info.text()
        assert ("/pad2/force" if name.endswith("mcap") else "pad") in text
    assert "embedded layout: tripod-120" in "\n".join(describe_log(tmp_path / "log.mcap").lines())


def test_wide_csv_with_pads_on_own_clocks_leaves_cells_empty(tmp_path, trial):
    path = write_log(tmp_path / "w.csv", trial, TRIPOD)
    rows = path.read_text().splitlines()[1:]
    assert len(rows) == len(np.unique(np.concatenate([s.t_ns for s in trial.streams.values()])))
    assert any(",," in row for row in rows)


def test_two_column_pads_read_z_zero(tmp_path):
    # two columns only for forces already in the object frame: in the pad frame fz is the squeeze
    with pytest.raises(LayoutError, match=r"pads\[0\].*columns has 2 names"):
        parse_layout("name: planar\ndims: 2\npads:\n"
                     "  - {id: 1, position_m: [0.1, 0], normal: [-1, 0], columns: [a_x, a_y]}\n"
                     "  - {id: 2, position_m: [-0.1, 0], normal: [1, 0], columns: [b_x, b_y]}\n")
    layout = parse_layout("name: planar\ndims: 2\npads:\n"
                          "  - {id: 1, position_m: [0.1, 0], normal: [-1, 0], frame: object, columns: [a_x, a_y]}\n"
                          "  - {id: 2, position_m: [-0.1, 0], normal: [1, 0], frame: object, columns: [b_x, b_y]}\n")
    path = _write(tmp_path / "p.csv", "t,a_x,a_y,b_x,b_y\n0.0,1,2,3,4\n0.01,5,6,7,8\n")
    logs = read_streams(path, layout)
    np.testing.assert_array_equal(logs.streams[1].values, [[1, 2, 0], [5, 6, 0]])
    np.testing.assert_array_equal(logs.streams[2].t_ns, [0, 10_000_000])


def test_extra_columns_and_comments_are_fine(tmp_path):
    layout = _pads_layout(2)
    path = _write(tmp_path / "x.csv", "# recorded by hand\nt_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,"
                  "pad2_fy,pad2_fz,pad9_fx,temp\n\n10,1,2,3,4,5,6,7,20\n# pause\n20,1,2,3,4,5,6,,21\n")
    logs = read_streams(path, layout)
    np.testing.assert_array_equal(logs.streams[2].t_ns, [10, 20])
    # line numbers in errors count the comment and blank lines
    bad = _write(tmp_path / "y.csv", path.read_text().replace("20,1,2,3", "20,1,x,3"))
    with pytest.raises(InputError, match="line 6, column pad1_fy: 'x' is not a number"):
        read_streams(bad, layout)


def test_truncated_csv_keeps_complete_lines(tmp_path):
    path = _write(tmp_path / "t.csv", "t_ns,pad,fx,fy,fz\n1,1,0,0,0\n1,2,0,0,0\n2,1,1,1,1\n2,2,1,")
    logs = read_streams(path, _pads_layout(2))
    assert logs.damage is not None and "line 5 is incomplete" in logs.damage
    np.testing.assert_array_equal(logs.streams[2].t_ns, [1])


@pytest.mark.parametrize("name,pads", [("tripod_fast.mcap", 3), ("tripod_slow_ros2.mcap", 3),
                                       ("dyad.mcap", 4), ("dyad.csv", 4), ("tripod_long.csv", 3)])
def test_bundled_samples_read_with_their_own_layout(name, pads):
    path = SAMPLES / name
    text = embedded_layout_text(path)
    layout = parse_layout(text) if text else load_layout(sidecar_layout_path(path))
    logs = read_streams(path, layout)
    assert logs.damage is None and len(logs.streams) == pads
    assert all(len(s) >= 300 for s in logs.streams.values())
    assert path.stat().st_size < 1024 * 1024


# --- errors -------------------------------------------------------------------------------

def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_streams(tmp_path / "nope.mcap", TRIPOD)
    with pytest.raises(InputError, match="no such file"):
        describe_log(tmp_path / "nope.csv")


def test_unknown_suffix(tmp_path):
    with pytest.raises(InputError, match="unknown log format '.txt'"):
        read_streams(_write(tmp_path / "log.txt", "t,a\n"), TRIPOD)


def test_not_an_mcap(tmp_path):
    path = _write(tmp_path / "fake.mcap", "t_ns,pad1_fx\n1,2\n")
    for call in (lambda: read_streams(path, TRIPOD), lambda: embedded_layout_text(path),
                 lambda: describe_log(path)):
        with pytest.raises(InputError, match="not an MCAP file") as err:
            call()
        assert err.value.source == str(path) and err.value.fix


def test_truncated_mcap_keeps_what_was_read(tmp_path):
    trial = simulate_trial(TRIPOD, duration_s=3.0, rate_hz=200.0, seed=5)
    full = write_log(tmp_path / "full.mcap", trial, TRIPOD)
    data = full.read_bytes()
    cut = _write_bytes(tmp_path / "cut.mcap", data[: int(len(data) * 0.6)])
    logs = read_streams(cut, TRIPOD)
    assert logs.damage is not None
    assert logs.damage.startswith("truncated MCAP: read ") and "stopped at byte" in logs.damage
    for pad_id, written in trial.streams.items():
        got = logs.streams[pad_id]
        assert 0 < len(got) < len(written)
        np.testing.assert_array_equal(got.t_ns, written.t_ns[: len(got)])
        np.testing.assert_array_equal(got.values, written.values[: len(got)])
    assert embedded_layout_text(cut) == layout_to_yaml(TRIPOD)  # written first, so it survives
    assert describe_log(cut).damage == logs.damage


def test_truncated_mcap_with_nothing_readable(tmp_path, trial):
    data = write_log(tmp_path / "full.mcap", trial, TRIPOD).read_bytes()
    cut = _write_bytes(tmp_path / "cut.mcap", data[:200])
    with pytest.raises(InputError, match="no message could be read .truncated MCAP: read 0 messages"):
        read_streams(cut, TRIPOD)


def test_mcap_lacking_a_layout_topic(tmp_path, trial):
    path = write_log(tmp_path / "log.mcap", trial, TRIPOD)
    layout = parse_layout(layout_to_yaml(TRIPOD).replace("{id: 3,", "{id: 3, topic: /finger3,"))
    with pytest.raises(InputError, match=r"no topic /finger3 \(pad 3\); its topics are: "
                                         r"/pad1/force, /pad2/force, /pad3/force"):
        read_streams(path, layout)


def test_mcap_topic_without_messages(tmp_path):
    path = bare_mcap(tmp_path / "e.mcap", {"/pad1/force": [b'{"fx":1,"fy":2,"fz":3}'],
                                           "/pad2/force": []})
    with pytest.raises(InputError, match=r"topic /pad2/force \(pad 2\) has no messages"):
        read_streams(path, _pads_layout(2))


@pytest.mark.parametrize("encoding,schema", [
    ("protobuf", ("foo.Force", "protobuf", b"\x00")),
    ("cdr", ("std_msgs/msg/String", "ros2msg", b"string data\n")),
])
def test_mcap_unsupported_schema(tmp_path, encoding, schema):
    path = bare_mcap(tmp_path / "u.mcap", {"/pad1/force": [b"\x00"], "/pad2/force": [b"\x00"]},
                     encoding=encoding, schema=schema)
    with pytest.raises(InputError, match=rf"topic /pad1/force has message encoding '{encoding}' "
                                         rf"with schema '{schema[0]}'.*WrenchStamped"):
        read_streams(path, _pads_layout(2))


def test_mcap_schema_that_does_not_parse(tmp_path, capsys):
    schema = ("geometry_msgs/msg/WrenchStamped", "ros2msg", b"garbage !!\n")
    path = bare_mcap(tmp_path / "s.mcap", {"/pad1/force": [b"\x00"], "/pad2/force": [b"\x00"]},
                      encoding="cdr", schema=schema)
    with pytest.raises(InputError, match="topic /pad1/force has a schema 'geometry_msgs/msg/"
                                         "WrenchStamped' .ros2msg. that cannot be parsed"):
        read_streams(path, _pads_layout(2))
    assert capsys.readouterr().out == ""


def test_ros2_message_that_does_not_fit_its_schema(tmp_path, trial):
    good = write_log(tmp_path / "good.mcap", trial, TRIPOD, encoding="ros2")
    schema = ("geometry_msgs/msg/WrenchStamped", "ros2msg",
              ROS2_MSGDEFS["geometry_msgs/msg/WrenchStamped"].encode())
    path = bare_mcap(tmp_path / "r.mcap", {"/pad1/force": [b"\x00\x01\x00\x00\x01"],
                                            "/pad2/force": [b"\x00"]}, encoding="cdr", schema=schema)
    with pytest.raises(InputError, match=r"message 0 \(counting from 0\) on topic /pad1/force is "
                                         "not a valid geometry_msgs/msg/WrenchStamped"):
        read_streams(path, _pads_layout(2))
    assert read_streams(good, TRIPOD).damage is None


@pytest.mark.parametrize("payload,what", [
    (b'{"fx": 1, "fy": 2}', "lacks field fz .expected fx, fy, fz or force.x, force.y, force.z"),
    (b'{"force": {"x": 1, "z": 2}}', "lacks field force.y"),
    (b'{"fx": 1, "fy": "2", "fz": 3}', "has field fy = '2', not a number"),
    (b'{"fx": 1, ', "is not valid JSON"),
    (b'[1, 2, 3]', "is a JSON list, not an object"),
])
def test_json_message_missing_a_field(tmp_path, payload, what):
    good = b'{"fx": 1, "fy": 2, "fz": 3}'
    path = bare_mcap(tmp_path / "j.mcap", {"/pad1/force": [good, good], "/pad2/force": [good, payload]})
    with pytest.raises(InputError, match=rf"message 1 \(counting from 0\) on topic /pad2/force {what}"):
        read_streams(path, _pads_layout(2))


CSV_ERRORS = [
    ("", "the CSV file is empty"),
    ("\n# only a comment\n", "the CSV file is empty"),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n", "a header but no data rows"),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx\n1,0,0,0,0\n",
     r"missing columns pad2_fy, pad2_fz; the header is: t_ns, pad1_fx, pad1_fy, pad1_fz, pad2_fx"),
    ("time,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n1,0,0,0,0,0,0\n",
     "no time column: the header .time, pad1_fx"),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n1,0,0,0,0,0,0\n2,0,0,abc,0,0,0\n",
     "line 3, column pad1_fz: 'abc' is not a number"),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n1,0,0,0,0,0,0\n1.5,0,0,0,0,0,0\n",
     "line 3, column t_ns: '1.5' is not an integer number of nanoseconds"),
    ("t,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n0.1,0,0,0,0,0,0\nsoon,0,0,0,0,0,0\n",
     "line 3, column t: 'soon' is not a number of seconds"),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n1,0,0,0,0,0,0\n2,0,0,0,0,0\n",
     "line 3 has 6 fields but the header has 7"),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n1,0,0,0,0,0,0\n2,0,0,0,0,0,0\n"
     "2,0,0,0,0,0,0\n", "line 4: the time repeats the previous row's .line 3."),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n1,0,0,0,0,0,0\n3,0,0,0,0,0,0\n"
     "2,0,0,0,0,0,0\n", "line 4: the time goes back from the previous row's .line 3."),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n1,0,0,0,0,0,0\n2,0,,0,0,0,0\n",
     "line 3, column pad1_fy: empty, while the other columns of pad 1 have values"),
    ("t_ns,pad1_fx,pad1_fy,pad1_fz,pad2_fx,pad2_fy,pad2_fz\n1,0,0,0,,,\n2,0,0,0,,,\n",
     "pad 2 has no readings"),
    ("t_ns,pad,fx,fy,fz\n1,1,0,0,0\n1,2,0,0,0\n2,7,0,0,0\n",
     r"line 4: pad 7 is not in the layout two \(its pads: 1, 2\)"),
    ("t_ns,pad,fx,fy,fz\n1,1,0,0,0\n2,1,0,0,0\n", "no rows for pad 2 of the layout two"),
    ("t_ns,pad,fx,fy,fz\n1,1,0,0,0\n2,one,0,0,0\n", "line 3, column pad: 'one' is not a pad id"),
    ("t_ns,pad,fx,fz\n1,1,0,0\n", "missing column fy of a long CSV"),
    ("t_ns,pad,fx,fy,fz\n1,1,0,0,0\n2,2,0,-,0\n", "line 3, column fy: '-' is not a number"),
]


@pytest.mark.parametrize("text,message", CSV_ERRORS)
def test_csv_errors(tmp_path, text, message):
    path = _write(tmp_path / "bad.csv", text)
    with pytest.raises(InputError, match=message) as err:
        read_streams(path, _pads_layout(2))
    assert err.value.source == str(path) and err.value.fix


def test_writer_errors(tmp_path, trial):
    with pytest.raises(OutputError, match="suffix '.txt'"):
        write_log(tmp_path / "x.txt", trial, TRIPOD)
    with pytest.raises(OutputError, match="unknown encoding 'protobuf'"):
        write_log(tmp_path / "x.mcap", trial, TRIPOD, encoding="protobuf")
    with pytest.raises(OutputError, match="no readings for pad 4"):
        write_log(tmp_path / "x.mcap", trial, DYAD)
    dup = {1: Stream(np.array([1, 1]), np.zeros((2, 3))), 2: Stream(np.array([1]), np.zeros((1, 3)))}
    with pytest.raises(OutputError, match="several readings at one timestamp"):
        write_log(tmp_path / "x.csv", LogStreams(Path("x"), dup), _pads_layout(2))
    assert not list(tmp_path.iterdir())


# --- helpers ------------------------------------------------------------------------------

def _pads_layout(n: int):
    pads = "".join(f"  - {{id: {i}, angle_deg: {360 * i / n}}}\n" for i in range(1, n + 1))
    text = f"name: two\nobject: {{shape: cylinder, radius_m: 0.025}}\npads:\n{pads}"
    if n > 2:
        return parse_layout(text)
    # two pads always lie on one line: the layout says so, and the readers' tests expect it
    with pytest.warns(IfdtWarning, match="lie on one line"):
        return parse_layout(text)


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _write_bytes(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_bare_mcap_helper_reads(tmp_path):
    msg = json.dumps({"force": {"x": 1.5, "y": -2.0, "z": 0.25}}).encode()
    path = bare_mcap(tmp_path / "b.mcap", {"/pad1/force": [msg], "/pad2/force": [msg, msg]})
    logs = read_streams(path, _pads_layout(2))
    np.testing.assert_array_equal(logs.streams[2].t_ns, [1, 1001])
    np.testing.assert_array_equal(logs.streams[1].values, [[1.5, -2.0, 0.25]])
