"""MCAP logs: one topic per pad, time = each message's log_time [ns] (docs/design.md, section 4).

Files are walked record by record with the non-seeking stream reader, so a truncated or
damaged file still yields every message before the damage (and says where it stopped) instead
of failing on its missing summary.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np
from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.records import Channel, Header, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from ..errors import InputError, LayoutError
from ..layout import Layout, parse_layout
from .decoders import (ForceDecoder, ForceDecoderFactory, MessageDecodeError, SchemaDecodeError,
                       make_factories, supported_formats)
from .streams import LogInfo, LogStreams, Stream, StreamInfo

MAGIC = b"\x89MCAP0\r\n"
LAYOUT_RECORD = "ifdt.layout"
LAYOUT_KEY = "yaml"

try:  # the chunk decompressors are optional dependencies of mcap
    from zstandard import ZstdError
except ImportError:  # pragma: no cover - zstandard ships with mcap's usual install
    ZstdError = McapError

#: what the record parser raises on bytes that are cut short or corrupt
PARSE_ERRORS = (McapError, struct.error, ValueError, EOFError, RuntimeError, OverflowError, ZstdError)


class _Bounded:
    """A binary file whose reads never ask for more than what is left: a corrupt length field
    then gives a short read (which the parser reports) instead of a huge allocation."""

    def __init__(self, file: IO[bytes], size: int):
        self._file = file
        self.size = size
        self.position = 0

    def read(self, n: int = -1) -> bytes:
        left = self.size - self.position
        data = self._file.read(left if n is None or n < 0 else min(n, left))
        self.position += len(data)
        return data


@dataclass
class _Walk:
    """Iterates the records of an open MCAP file; on damage it stops and remembers where."""

    file: IO[bytes]
    size: int
    emit_chunks: bool = False
    good_bytes: int = 0
    error: Exception | None = field(default=None, repr=False)
    truncated: bool = False

    def __iter__(self) -> Iterator[McapRecord]:
        self.file.seek(0)
        source = _Bounded(self.file, self.size)
        # a record claiming more bytes than the file has is a cut file, not a reason to read on
        reader = StreamReader(source, validate_crcs=True, emit_chunks=self.emit_chunks,
                              record_size_limit=self.size)
        try:
            for record in reader.records:
                self.good_bytes = source.position
                yield record
        except PARSE_ERRORS as err:
            self.error = err
            # a record cut short by the end of the file fails in many ways (short read, bad
            # decompression, CRC): that the reader got to the end is what says "truncated"
            self.truncated = (isinstance(err, (EndOfFile, RecordLengthLimitExceeded))
                              or source.position >= self.size)

    def damage(self, n_messages: int) -> str | None:
        """A sentence saying where reading stopped, None if the file was read to its end."""
        if self.error is None:
            return None
        if self.truncated:
            kind, reason = "truncated", "the file ends inside a record or before the footer"
        else:
            kind, reason = "damaged", f"{type(self.error).__name__}: {self.error}"
        return (f"{kind} MCAP: read {n_messages} messages, stopped at byte {self.good_bytes} "
                f"of {self.size} ({reason})")


def _open(path: Path) -> IO[bytes]:
    try:
        f = path.open("rb")
    except OSError as err:
        raise InputError(f"cannot open the log ({err.strerror})", source=str(path),
                         fix="check the path and the file permissions.") from err
    if f.read(len(MAGIC)) != MAGIC:
        f.close()
        raise InputError("not an MCAP file (it does not start with the MCAP magic bytes)",
                         source=str(path),
                         fix="give an MCAP file (.mcap) or a CSV log (.csv); a file that was "
                         "renamed to .mcap is not converted by that.")
    return f


@dataclass
class _Scan:
    """Everything one pass over the file found. messages: per channel id, (log_time, data)."""

    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: dict[int, list[tuple[int, bytes]]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    n_messages: int = 0
    damage: str | None = None

    def topics(self) -> list[str]:
        return sorted({c.topic for c in self.channels.values()})


def _scan(path: Path) -> _Scan:
    scan = _Scan()
    with _open(path) as f:
        walk = _Walk(f, path.stat().st_size)
        for record in walk:
            if isinstance(record, Message):
                scan.messages.setdefault(record.channel_id, []).append((record.log_time, record.data))
                scan.n_messages += 1
            elif isinstance(record, Channel):
                scan.channels.setdefault(record.id, record)
            elif isinstance(record, Schema):
                scan.schemas.setdefault(record.id, record)
            elif isinstance(record, Metadata):
                scan.metadata.setdefault(record.name, dict(record.metadata))
            elif isinstance(record, Header):
                scan.header = record
        scan.damage = walk.damage(scan.n_messages)
    return scan


def read_mcap(path: Path, layout: Layout) -> LogStreams:
    """Read one stream per layout pad from the pad's topic.

    Raises InputError for a file that is not MCAP, a layout topic the file lacks or that has no
    messages, a topic whose encoding/schema no decoder reads, or a message lacking a field.
    """
    scan = _scan(path)
    damage_note = f" The file is damaged: {scan.damage}." if scan.damage else ""
    if scan.damage and scan.n_messages == 0:
        raise InputError(f"no message could be read ({scan.damage})", source=str(path),
                         fix="the file holds no readable data; record the trial again or "
                         "recover it with `mcap recover`.")
    by_topic: dict[str, list[Channel]] = {}
    for channel in scan.channels.values():
        by_topic.setdefault(channel.topic, []).append(channel)
    absent = [p for p in layout.pads if p.topic not in by_topic]
    if absent:
        names = ", ".join(f"{p.topic} (pad {p.id})" for p in absent)
        have = ", ".join(scan.topics()) or "none"
        raise InputError(f"the log has no topic {names}; its topics are: {have}.{damage_note}",
                         source=str(path),
                         fix="set each pad's `topic` in the layout to the topic that carries its "
                         "force, or give the layout that belongs to this log.")
    factories = make_factories()
    streams = {}
    for pad in layout.pads:
        t, values = [], []
        for channel in by_topic[pad.topic]:
            decode = _decoder(channel, scan, factories, path)
            for index, (log_time, data) in enumerate(scan.messages.get(channel.id, [])):
                try:
                    values.append(decode(data))
                except MessageDecodeError as err:
                    raise InputError(f"message {index} (counting from 0) on topic {pad.topic} {err}",
                                     source=str(path),
                                     fix="record each force message in one of the supported "
                                     f"formats: {supported_formats()}.") from err
                t.append(log_time)
        if not t:
            raise InputError(f"topic {pad.topic} (pad {pad.id}) has no messages.{damage_note}",
                             source=str(path),
                             fix="check that the sensor of this pad was recording, or remove the "
                             "pad from the layout.")
        streams[pad.id] = Stream(t_ns=np.array(t, dtype=np.int64), values=np.array(values))
    return LogStreams(source=path, streams=streams, damage=scan.damage)


def _decoder(channel: Channel, scan: _Scan, factories: tuple[ForceDecoderFactory, ...],
             path: Path) -> ForceDecoder:
    schema = scan.schemas.get(channel.schema_id) if channel.schema_id else None
    schema_name = f"schema {schema.name!r} ({schema.encoding})" if schema else "no schema"
    for factory in factories:
        try:
            decode = factory.decoder_for(channel.message_encoding, schema)
        except SchemaDecodeError as err:
            raise InputError(f"topic {channel.topic} has a {schema_name} that cannot be parsed "
                             f"({err})", source=str(path),
                             fix="record the topic with a complete message definition.") from err
        if decode is not None:
            return decode
    raise InputError(f"topic {channel.topic} has message encoding {channel.message_encoding!r} "
                     f"with {schema_name}, which ifdt cannot read", source=str(path),
                     fix="record the pad forces in one of the supported formats: "
                     f"{supported_formats()}.")


def embedded_mcap_layout(path: Path) -> str | None:
    """The YAML text of the metadata record ``ifdt.layout`` (key ``yaml``), None if absent."""
    with _open(path) as f:
        # chunks hold no metadata: skip decompressing them
        for record in _Walk(f, path.stat().st_size, emit_chunks=True):
            if isinstance(record, Metadata) and record.name == LAYOUT_RECORD:
                if LAYOUT_KEY not in record.metadata:
                    keys = ", ".join(sorted(record.metadata)) or "none"
                    raise InputError(f"metadata record {LAYOUT_RECORD} has no key {LAYOUT_KEY!r} "
                                     f"(its keys: {keys})", source=str(path),
                                     fix="store the layout YAML under the key 'yaml', or give "
                                     "--layout.")
                return record.metadata[LAYOUT_KEY]
    return None


def describe_mcap(path: Path) -> LogInfo:
    """Per topic: schema and encoding, message count, first/last log_time, mean rate."""
    scan = _scan(path)
    infos = []
    for channel in sorted(scan.channels.values(), key=lambda c: (c.topic, c.id)):
        times = [t for t, _ in scan.messages.get(channel.id, [])]
        schema = scan.schemas.get(channel.schema_id) if channel.schema_id else None
        kind = channel.message_encoding + (f" {schema.name}" if schema and schema.name else "")
        infos.append(StreamInfo(name=channel.topic, kind=kind, count=len(times),
                                first_ns=min(times) if times else None,
                                last_ns=max(times) if times else None))
    notes = []
    if scan.header is not None and (scan.header.profile or scan.header.library):
        notes.append(f"profile {scan.header.profile or '-'}, written by {scan.header.library or '-'}")
    if LAYOUT_RECORD in scan.metadata:
        notes.append(_layout_note(scan.metadata[LAYOUT_RECORD], path))
    others = sorted(set(scan.metadata) - {LAYOUT_RECORD})
    if others:
        notes.append(f"metadata records: {', '.join(others)}")
    return LogInfo(source=path, format="MCAP", streams=tuple(infos), notes=tuple(notes),
                   damage=scan.damage)


def _layout_note(record: dict[str, str], path: Path) -> str:
    if LAYOUT_KEY not in record:
        return f"metadata {LAYOUT_RECORD} has no key {LAYOUT_KEY!r}"
    try:
        layout = parse_layout(record[LAYOUT_KEY], source=f"{path.name} metadata {LAYOUT_RECORD}")
    except LayoutError as err:
        return f"embedded layout is invalid: {err}"
    return f"embedded layout: {layout.name} ({len(layout.pads)} pads, dims {layout.dims})"
