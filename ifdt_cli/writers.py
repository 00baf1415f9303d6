"""Log writers (used by the simulator): the formats the readers accept (docs/design.md, section 4).

- ``.mcap``, encoding ``json`` ({"fx", "fy", "fz"}), ``json-nested`` ({"force": {"x", "y",
  "z"}}), ``ros2`` (geometry_msgs/msg/WrenchStamped) or ``ros2-vector3``
  (geometry_msgs/msg/Vector3Stamped); one topic per pad (the pad's ``topic``), log_time = the
  reading's time. The layout is embedded as metadata record ``ifdt.layout`` ({"yaml": ...}),
  written first so that a truncated file keeps it; a simulated trial's settings go into
  ``ifdt.simulation``. Messages are in time order; small chunks keep a truncated file readable
  up to shortly before the cut.
- ``.csv``, encoding ``wide`` (default) or ``long``, plus a sidecar ``<stem>.layout.yaml``.
  Wide: one row per distinct timestamp of any pad; a pad without a reading at that time has
  empty cells, so pads on different clocks are stored without resampling (pads sampled on one
  clock give a dense table). Long: one row per reading (t_ns, pad, fx, fy, fz).

Every file is written to a temporary name beside the target and renamed, so a crash never
leaves a half-written log.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer

from . import __version__
from .atomic import replaced_atomically
from .errors import OutputError
from .layout import Layout, layout_to_yaml
from .readers.streams import LogStreams, Stream
from .simulate import SimulatedTrial

MCAP_ENCODINGS = ("json", "json-nested", "ros2", "ros2-vector3")
CSV_ENCODINGS = ("wide", "long")
CHUNK_BYTES = 16 * 1024  # uncompressed; small, so truncation loses little
LIBRARY = f"ifdt-cli/{__version__}"

FORCE_JSON_SCHEMA = {
    "type": "object", "title": "ifdt force reading [N, pad frame]",
    "properties": {k: {"type": "number"} for k in ("fx", "fy", "fz")},
    "required": ["fx", "fy", "fz"],
}
NESTED_JSON_SCHEMA = {
    "type": "object", "title": "ifdt force reading [N, pad frame]",
    "properties": {"force": {"type": "object",
                             "properties": {k: {"type": "number"} for k in "xyz"},
                             "required": list("xyz")}},
    "required": ["force"],
}

_HEADER_DEFS = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
_VECTOR3_DEF = """================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""
ROS2_MSGDEFS = {
    "geometry_msgs/msg/WrenchStamped": "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n"
    + _HEADER_DEFS + "================================================================================\n"
    "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"
    + _VECTOR3_DEF,
    "geometry_msgs/msg/Vector3Stamped": "std_msgs/Header header\ngeometry_msgs/Vector3 vector\n"
    + _HEADER_DEFS + _VECTOR3_DEF,
}


def write_log(path: str | Path, trial_or_streams: SimulatedTrial | LogStreams | dict[int, Stream],
              layout: Layout, *, encoding: str | None = None, time_column: str = "t_ns",
              decimals: int | None = None) -> Path:
    """Write readings as a log; the suffix of ``path`` picks MCAP or CSV.

    encoding: for .mcap ``json`` (default), ``json-nested``, ``ros2``, ``ros2-vector3``; for
    .csv ``wide`` (default) or ``long``. time_column (CSV): ``t_ns`` [ns] or ``t`` [s, written
    exactly to the ns]. decimals (CSV): digits after the point for forces [N]; None writes
    each float exactly (shortest round-trip form). Returns the path written.
    """
    path = Path(path)
    streams = _streams_of(trial_or_streams)
    absent = [p.id for p in layout.pads if p.id not in streams]
    if absent:
        raise OutputError(f"no readings for pad {', '.join(map(str, absent))} of the layout",
                          source=str(path), fix="give one stream per layout pad.")
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        encoding = encoding or "json"
        _check_choice(path, "encoding", encoding, MCAP_ENCODINGS)
        _check_mcap_times(path, streams)
        settings = trial_or_streams.settings if isinstance(trial_or_streams, SimulatedTrial) else None
        with _atomic(path, binary=True) as f:
            if encoding.startswith("ros2"):
                _write_mcap_ros2(f, streams, layout, encoding, settings)
            else:
                _write_mcap_json(f, streams, layout, encoding, settings)
        return path
    if suffix == ".csv":
        encoding = encoding or "wide"
        _check_choice(path, "encoding", encoding, CSV_ENCODINGS)
        _check_choice(path, "time_column", time_column, ("t_ns", "t"))
        text = (_wide_csv if encoding == "wide" else _long_csv)(path, streams, layout,
                                                               time_column, decimals)
        with _atomic(path, binary=False) as f:
            f.write(text)
        sidecar = path.with_name(f"{path.stem}.layout.yaml")
        with _atomic(sidecar, binary=False) as f:
            f.write(layout_to_yaml(layout))
        return path
    raise OutputError(f"cannot write a log with suffix {path.suffix or '(none)'!r}", source=str(path),
                      fix="name the output .mcap or .csv.")


def _streams_of(obj: Any) -> dict[int, Stream]:
    if isinstance(obj, SimulatedTrial | LogStreams):
        return obj.streams
    return dict(obj)


def _check_choice(path: Path, name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise OutputError(f"unknown {name} {value!r} for a {path.suffix} log", source=str(path),
                          fix=f"use one of: {', '.join(choices)}.")


def _check_mcap_times(path: Path, streams: dict[int, Stream]) -> None:
    if any(s.t_ns.size and s.t_ns.min() < 0 for s in streams.values()):
        raise OutputError("MCAP log times cannot be negative", source=str(path),
                          fix="shift the timestamps so that they start at 0 or later.")


@contextmanager
def _atomic(path: Path, binary: bool) -> Iterator[IO]:
    """Open a temporary file beside ``path``; rename it onto ``path`` only when all went well."""
    fix = "check that the folder is writable and the disk not full."
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create the folder ({err.strerror or err})", source=str(path), fix=fix) from err
    with replaced_atomically(path, "log", fix=fix) as temp:
        with open(temp, "wb") if binary else open(temp, "w", encoding="utf-8", newline="") as f:
            yield f


def _messages(streams: dict[int, Stream], layout: Layout) -> Iterator[tuple[int, int, np.ndarray]]:
    """(pad index, log_time, reading) for every reading, in time order (ties: layout order)."""
    pad_index = np.concatenate([np.full(len(streams[p.id]), k) for k, p in enumerate(layout.pads)])
    times = np.concatenate([streams[p.id].t_ns for p in layout.pads])
    values = np.concatenate([streams[p.id].values for p in layout.pads])
    for j in np.lexsort((pad_index, times)):
        yield int(pad_index[j]), int(times[j]), values[j]


def _metadata(layout: Layout, settings: dict | None) -> list[tuple[str, dict[str, str]]]:
    records = [("ifdt.layout", {"yaml": layout_to_yaml(layout)})]
    if settings:
        records.append(("ifdt.simulation", {"json": json.dumps(settings)}))
    return records


def _write_mcap_json(f: IO[bytes], streams: dict[int, Stream], layout: Layout, encoding: str,
                     settings: dict | None) -> None:
    nested = encoding == "json-nested"
    writer = McapWriter(f, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
    writer.start(profile="", library=LIBRARY)
    for name, data in _metadata(layout, settings):
        writer.add_metadata(name, data)
    schema = NESTED_JSON_SCHEMA if nested else FORCE_JSON_SCHEMA
    schema_id = writer.register_schema("ifdt/ForceNested" if nested else "ifdt/Force",
                                       "jsonschema", json.dumps(schema).encode())
    channels = [writer.register_channel(p.topic, "json", schema_id, {"pad_id": str(p.id)})
                for p in layout.pads]
    sequence = [0] * len(layout.pads)
    for k, log_time, (x, y, z) in _messages(streams, layout):
        # float repr round-trips exactly through JSON
        msg = {"force": {"x": x, "y": y, "z": z}} if nested else {"fx": x, "fy": y, "fz": z}
        writer.add_message(channels[k], log_time=log_time, publish_time=log_time,
                           sequence=sequence[k], data=json.dumps(_plain(msg)).encode())
        sequence[k] += 1
    writer.finish()


def _plain(msg: dict) -> dict:
    return {k: _plain(v) if isinstance(v, dict) else float(v) for k, v in msg.items()}


def _write_mcap_ros2(f: IO[bytes], streams: dict[int, Stream], layout: Layout, encoding: str,
                     settings: dict | None) -> None:
    datatype = "geometry_msgs/msg/Vector3Stamped" if encoding == "ros2-vector3" \
        else "geometry_msgs/msg/WrenchStamped"
    writer = Ros2Writer(f, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
    for name, data in _metadata(layout, settings):
        writer.add_metadata(name, data)
    schema = writer.register_msgdef(datatype, ROS2_MSGDEFS[datatype])
    sequence = [0] * len(layout.pads)
    for k, log_time, (x, y, z) in _messages(streams, layout):
        pad = layout.pads[k]
        sec, nanosec = divmod(log_time, 1_000_000_000)
        header = {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": f"pad{pad.id}"}
        vector = {"x": float(x), "y": float(y), "z": float(z)}
        if datatype.endswith("WrenchStamped"):
            msg = {"header": header, "wrench": {"force": vector,
                                                "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}}
        else:
            msg = {"header": header, "vector": vector}
        writer.write_message(pad.topic, schema, msg, log_time=log_time, publish_time=log_time,
                             sequence=sequence[k])
        sequence[k] += 1
    writer.finish()


def _time_text(t_ns: np.ndarray, time_column: str) -> list[str]:
    if time_column == "t_ns":
        return [str(int(t)) for t in t_ns]
    # seconds with all nine decimals: exact, however large the clock value
    return [("-" if t < 0 else "") + f"{abs(int(t)) // 10**9}.{abs(int(t)) % 10**9:09d}" for t in t_ns]


def _value_text(values: np.ndarray, decimals: int | None) -> np.ndarray:
    flat = values.reshape(-1).tolist()
    text = [repr(v) for v in flat] if decimals is None else [f"{v:.{decimals}f}" for v in flat]
    return np.array(text, dtype=object).reshape(values.shape)


def _wide_csv(path: Path, streams: dict[int, Stream], layout: Layout, time_column: str,
              decimals: int | None) -> str:
    times = np.unique(np.concatenate([streams[p.id].t_ns for p in layout.pads]))
    header = [time_column] + [c for p in layout.pads for c in p.columns]
    cells = np.full((times.size, len(header)), "", dtype=object)
    cells[:, 0] = _time_text(times, time_column)
    col = 1
    for pad in layout.pads:
        s = streams[pad.id]
        if np.unique(s.t_ns).size != s.t_ns.size:
            raise OutputError(f"pad {pad.id} has several readings at one timestamp, which a wide "
                              "CSV cannot hold", source=str(path),
                              fix="write a long CSV (encoding 'long') instead.")
        width = len(pad.columns)
        rows = np.searchsorted(times, s.t_ns)
        cells[rows, col: col + width] = _value_text(s.values[:, :width], decimals)
        col += width
    return _csv_text(header, cells)


def _long_csv(path: Path, streams: dict[int, Stream], layout: Layout, time_column: str,
              decimals: int | None) -> str:
    rows = list(_messages(streams, layout))
    cells = np.empty((len(rows), 5), dtype=object)
    if rows:
        cells[:, 0] = _time_text(np.array([r[1] for r in rows]), time_column)
        cells[:, 1] = [str(layout.pads[r[0]].id) for r in rows]
        cells[:, 2:] = _value_text(np.array([r[2] for r in rows]), decimals)
    return _csv_text([time_column, "pad", "fx", "fy", "fz"], cells)


def _csv_text(header: list[str], cells: np.ndarray) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(cells.tolist())
    return out.getvalue()
