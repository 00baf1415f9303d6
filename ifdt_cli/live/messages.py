"""Readings as JSON messages, one a line: what `ifdt stream` reads from stdin, ZeroMQ and UDP.

A message is an object ``{"pad": <id>, "t_ns": <int>, "fx": ..., "fy": ..., "fz": ...}`` (a
force [N] in the pad's frame, as a log holds it), or with ``"force": {"x": ..., "y": ...,
"z": ...}`` instead of fx, fy, fz; a planar layout may leave z out. A pad whose contact
transmits a torque adds it [N m, the pad's frame]: ``"tx", "ty", "tz"`` or ``"torque": {"x":
..., "y": ..., "z": ...}``. Anything else is a :class:`BadMessage`: counted and reported, never
a stop (docs/online.md).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import BinaryIO

import msgspec
import numpy as np

from ..model import Stream

#: the kinds of bad message, in the order the summary lists them
BAD_KINDS = ("malformed", "unknown pad", "no torque", "not finite", "backwards")


@dataclass(frozen=True)
class Reading:
    """One reading: pad id, t_ns [ns, the sender's clock], values (fx, fy, fz) [N, pad frame]
    and, where the message had one, the torque (tx, ty, tz) [N m, pad frame] after them; arrival
    [s, time.perf_counter of this process] for the latency figures."""

    pad: int
    t_ns: int
    values: tuple[float, ...]
    arrival: float = 0.0


@dataclass(frozen=True)
class BadMessage:
    """A message that is not a reading: kind (one of BAD_KINDS) and what was wrong."""

    kind: str
    detail: str


_decoder = msgspec.json.Decoder()
_AXES = ("x", "y", "z")
_NAMES = ("fx", "fy", "fz", "tx", "ty", "tz")


def decode_lines(data: bytes, arrival: float = 0.0) -> list[Reading | BadMessage]:
    """The readings (or bad messages) in one or more JSON lines; blank lines are skipped."""
    out: list[Reading | BadMessage] = []
    for line in data.splitlines():
        if line.strip():
            out.append(decode(line, arrival))
    return out


def decode(line: bytes, arrival: float = 0.0) -> Reading | BadMessage:
    """One JSON message as a Reading, else a BadMessage saying what is wrong with it."""
    try:
        message = _decoder.decode(line)
    except msgspec.DecodeError as err:
        try:    # NaN and Infinity are not JSON, but Python's json writes them: a reading that is not finite
            message = json.loads(line)
        except ValueError:
            return BadMessage("malformed", f"not JSON ({err}): {_clip(line)}")
    if not isinstance(message, dict):
        return BadMessage("malformed", f"not a JSON object: {_clip(line)}")
    pad, t_ns = message.get("pad"), message.get("t_ns")
    if not _is_int(pad) or not _is_int(t_ns):
        return BadMessage("malformed", f"needs an integer 'pad' and 't_ns': {_clip(line)}")
    values = _vector(message, "force", "f")
    if values[2] is None:
        values[2] = 0.0       # a planar reading
    if not all(_is_number(v) for v in values):
        return BadMessage("malformed", f"needs numbers fx, fy, fz (or a force object x, y, z): {_clip(line)}")
    torque = _vector(message, "torque", "t")
    if any(v is not None for v in torque):
        if not all(_is_number(v) for v in torque):
            return BadMessage("malformed", f"needs numbers tx, ty, tz (or a torque object x, y, z): {_clip(line)}")
        values += torque
    if not all(math.isfinite(v) for v in values):
        return BadMessage("not finite", f"pad {pad} at {t_ns} ns: {_clip(line)}")
    return Reading(pad=pad, t_ns=t_ns, values=tuple(float(v) for v in values), arrival=arrival)


def encode(pad: int, t_ns: int, reading) -> bytes:
    """A reading as one JSON line (what :func:`decode` reads), newline-terminated: fx, fy, fz
    [N], and tx, ty, tz [N m] where it has six values."""
    values = [float(v) for v in reading]
    message = {"pad": int(pad), "t_ns": int(t_ns), **dict(zip(_NAMES, values[:6]))}
    return msgspec.json.encode(message) + b"\n"


def _vector(message: dict, name: str, prefix: str) -> list:
    """A vector given as an object {x, y, z} under name, or as prefix + x, y, z (None where absent)."""
    given = message.get(name)
    if isinstance(given, dict):
        return [given.get(a) for a in _AXES]
    return [message.get(f"{prefix}{a}") for a in _AXES]


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _clip(line: bytes, limit: int = 80) -> str:
    text = line.decode("utf-8", "replace").strip()
    return text if len(text) <= limit else text[:limit] + "..."


def lines_in_time_order(streams: Mapping[int, Stream]) -> Iterator[tuple[int, bytes]]:
    """Every reading of the streams (pad id -> Stream) as (t_ns, JSON line), in time order (of
    readings at the same time, the pads in the order given)."""
    pads = list(streams)
    t = np.concatenate([streams[p].t_ns for p in pads]) if pads else np.empty(0, np.int64)
    which = np.concatenate([np.full(len(streams[p]), k) for k, p in enumerate(pads)]) if pads else t
    row = np.concatenate([np.arange(len(streams[p])) for p in pads]) if pads else t
    for j in np.lexsort((which, t)):
        pad = pads[which[j]]
        yield int(t[j]), encode(pad, int(t[j]), streams[pad].values[row[j]])


def replay(streams: Mapping[int, Stream], out: BinaryIO, realtime: bool = False) -> int:
    """Write the readings to out as JSON lines in time order; realtime: each at its own time
    after the first (as the sensors sent them), flushed as it goes. Returns the lines written."""
    start = time.monotonic()
    first: int | None = None
    count = 0
    for t_ns, line in lines_in_time_order(streams):
        if realtime:
            first = t_ns if first is None else first
            wait = start + (t_ns - first) / 1e9 - time.monotonic()
            if wait > 0:
                out.flush()
                time.sleep(wait)
        out.write(line)
        count += 1
    out.flush()
    return count
