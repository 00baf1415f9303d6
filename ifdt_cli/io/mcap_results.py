"""Results into MCAP: the recording and its decomposition in one file, as Foxglove shows them.

The file holds, in this order: everything of an MCAP recording as it was (schemas, channels,
messages, metadata, attachments; :mod:`.mcap_copy`), or for a CSV log or a bag the readings of
every pad as JSON ``{"force": {x, y, z}}`` (plus ``"torque"`` where the log has torques) on the
pad's topic [N, as recorded]; then the decomposition's topics (:mod:`ifdt_cli.foxglove_scene`)
chunk by chunk as it is decomposed; last the metadata record ``ifdt.results`` with what a
Parquet result's file metadata holds (layout, settings, version, source, damage) and the
scene's scale and parent frame. A log without an ``ifdt.layout`` record gets one with the layout
used, so that the file decomposes again like the log it came from.

Written as it comes (memory: one batch of results and one chunk of messages), into a temporary
file renamed onto the target when all went well (:func:`mcap_result_file`).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import IO

import numpy as np
import pyarrow as pa

from ..version import VERSION
from ..atomic import replaced_atomically
from ..errors import OutputError
from ..foxglove_scene import ROOT, WORLD_FRAME, FoxgloveEncoder, json_objects, require_foxglove
from ..layout import Layout, layout_to_yaml
from ..limits import MAX_CHUNK_BYTES
from ..model import Stream
from ..results import Provenance, check_output
from .mcap import LAYOUT_KEY, LAYOUT_RECORD
from .mcap_copy import RecordingCopy
from .mcap_stream import McapStreamWriter

RESULTS_RECORD = "ifdt.results"
LIBRARY = f"ifdt-cli/{VERSION}"
READING_TEMPLATE = b'{"force":{"x":%s,"y":%s,"z":%s}}'
READING_TORQUE_TEMPLATE = READING_TEMPLATE[:-1] + b',"torque":{"x":%s,"y":%s,"z":%s}}'
READING_SCHEMA = json.dumps({
    "type": "object", "title": "ifdt reading [N, N m, as recorded]",
    "properties": {part: {"type": "object", "properties": {k: {"type": ["number", "null"]} for k in "xyz"}}
                   for part in ("force", "torque")}}).encode()


#: the names MCAP results get by default (decompose --mcap, compare --mcap)
RESULT_SUFFIXES = (".ifdt.mcap", ".compare.mcap")


def is_mcap_result(path: str | Path) -> bool:
    """Whether a file is named as an MCAP result (a folder of logs does not offer it as a log)."""
    return Path(path).name.lower().endswith(RESULT_SUFFIXES)


def is_mcap_output(path: str | Path) -> bool:
    """Whether a results path asks for MCAP (by its suffix)."""
    return Path(path).suffix.lower() == ".mcap"


class McapResultSink:
    """The MCAP results of one log, written as they come (see :func:`mcap_result_file`).

    source: the log (an MCAP file is copied whole; otherwise :meth:`readings` takes its pads'
    readings); per_method: topics under ``/ifdt/<method>/`` (a comparison) instead of ``/ifdt/``.
    """

    def __init__(self, file: IO[bytes], provenance: Provenance, layout: Layout, parent_frame: str = WORLD_FRAME,
                 per_method: bool = False, max_chunk_bytes: int = MAX_CHUNK_BYTES):
        self.provenance = provenance
        self.layout = layout
        self.parent_frame = parent_frame
        self.per_method = per_method
        self._file = file
        self._encoders: dict[str, FoxgloveEncoder] = {}
        self._channels: dict[str, int] = {}
        source = provenance.source
        copy = None
        if source.is_file() and source.suffix.lower() == ".mcap":
            copy = RecordingCopy(source, drop_topics=ROOT + "/", drop_metadata=frozenset({RESULTS_RECORD}),
                                 max_chunk_bytes=max_chunk_bytes)
        self._writer = McapStreamWriter(file, profile=copy.profile if copy else "", library=LIBRARY)
        if copy is not None:
            copy.copy_into(self._writer)
        self.copies_recording = copy is not None
        self._pad_channels: dict[int, int] = {}
        if copy is None or LAYOUT_RECORD not in copy.copied_metadata:
            self._writer.add_metadata(LAYOUT_RECORD, {LAYOUT_KEY: layout_to_yaml(layout)})
        if copy is None:
            schema = self._writer.new_schema("ifdt.Reading", "jsonschema", READING_SCHEMA)
            for pad in layout.pads:
                self._pad_channels[pad.id] = self._writer.new_channel(pad.topic, "json", schema, {"pad_id": str(pad.id)})
        self.closed = False

    def readings(self, block: Mapping[int, Stream]) -> None:
        """Raw readings of the pads, by pad id, as read from a log that is not MCAP."""
        if self.copies_recording:
            return
        for pad_id, stream in block.items():
            if not len(stream):
                continue
            _check_times(stream.t_ns, self.provenance.source)
            template = READING_TORQUE_TEMPLATE if stream.values.shape[1] >= 6 else READING_TEMPLATE
            data = json_objects(template, stream.values[:, :6].tolist())
            self._writer.add_messages(self._pad_channels[pad_id], stream.t_ns.tolist(), data)

    def write(self, batch: pa.RecordBatch, transform: bool = True) -> None:
        """One chunk of results (whole samples, as result_batch makes them); transform: whether
        it starts a chunk (FoxgloveEncoder.encode)."""
        if batch.num_rows == 0:
            return
        _check_times(batch.column("t_ns").to_numpy(), self.provenance.source)
        encoder = self._encoder(str(batch.column("method")[0].as_py()))
        for group in encoder.encode(batch, transform):
            self._writer.add_messages(self._channels[group.topic], group.log_times, group.data)

    def flush(self) -> None:
        """The messages so far as a chunk, handed to the operating system (a live stream does so
        every second: a reader of the unfinished file finds them)."""
        self._writer.flush()
        self._file.flush()

    def _encoder(self, method: str) -> FoxgloveEncoder:
        key = method if self.per_method else ""
        if key not in self._encoders:
            root = f"{ROOT}/{method}" if self.per_method else ROOT
            encoder = FoxgloveEncoder(self.layout, root=root, parent_frame=self.parent_frame)
            for spec in encoder.channels:
                schema = self._writer.new_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
                self._channels[spec.topic] = self._writer.new_channel(spec.topic, spec.message_encoding, schema)
            self._encoders[key] = encoder
        return self._encoders[key]

    def close(self, damage: str | None = None) -> None:
        """The results record and the summary. damage: where reading the log stopped."""
        if damage:
            self.provenance = replace(self.provenance, damage=damage)
        record = {k.decode(): v.decode() for k, v in self.provenance.metadata().items()}
        record["foxglove.parent_frame"] = self.parent_frame
        scales = {e.root: e.scale for e in self._encoders.values() if e.scale is not None}
        record["foxglove.scale_m_per_N"] = json.dumps(scales)
        self._writer.add_metadata(RESULTS_RECORD, record)
        self._writer.finish()
        self.closed = True


def _check_times(t_ns: np.ndarray, source: Path) -> None:
    if t_ns.size and int(np.min(t_ns)) < 0:
        raise OutputError("MCAP log times cannot be negative, and the log has times before 0", source=str(source),
                          fix="shift the log's times to start at 0 or later, or write .parquet.")


@contextmanager
def mcap_result_file(path: str | Path, provenance: Provenance, layout: Layout, parent_frame: str = WORLD_FRAME,
                     per_method: bool = False, max_chunk_bytes: int = MAX_CHUNK_BYTES) -> Iterator[McapResultSink]:
    """An MCAP results file written as it comes: a temporary file beside the target, renamed
    onto it when the block ends normally (close the sink first to record late damage), removed
    after an error or an interruption; the target is either the complete new file or untouched."""
    path = check_output(path)
    require_foxglove(str(path))
    with replaced_atomically(path, "result") as temp, open(temp, "wb") as file:
        sink = McapResultSink(file, provenance, layout, parent_frame, per_method, max_chunk_bytes)
        yield sink
        if not sink.closed:
            sink.close()
