"""Message decoders: MCAP message bytes to one force reading (fx, fy, fz) [N, as recorded].

Shaped like the mcap package's ``DecoderFactory``: a factory answers
``decoder_for(message_encoding, schema)`` with a callable, or None for "not mine". The MCAP
reader tries the factories in order and keeps the winner per channel, so a new message type is
one more factory in :func:`make_factories`.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import struct
from abc import ABC, abstractmethod
from typing import Any, Callable

from mcap.exceptions import McapError
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

Force = tuple[float, float, float]
ForceDecoder = Callable[[bytes], Force]


class MessageDecodeError(ValueError):
    """One message that a decoder cannot turn into a force; the reader adds topic and index."""


class SchemaDecodeError(ValueError):
    """A schema that claims a supported type but cannot be parsed; the reader adds the topic."""


class ForceDecoderFactory(ABC):
    """Makes decoders for the message encodings and schemas it knows."""

    #: what the factory accepts, for error messages listing the supported formats
    supported: str = ""

    @abstractmethod
    def decoder_for(self, message_encoding: str, schema: Schema | None) -> ForceDecoder | None:
        """A decoder for messages of this encoding and schema, or None if they are not ours."""


class JsonForceDecoderFactory(ForceDecoderFactory):
    """JSON messages ``{"fx", "fy", "fz"}`` or ``{"force": {"x", "y", "z"}}`` (any schema)."""

    supported = 'json: {"fx", "fy", "fz"} or {"force": {"x", "y", "z"}}'

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> ForceDecoder | None:
        return decode_json_force if message_encoding == "json" else None


def decode_json_force(data: bytes) -> Force:
    """One JSON message to (fx, fy, fz) [N]."""
    try:
        msg = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise MessageDecodeError(f"is not valid JSON ({err})") from err
    except RecursionError as err:
        raise MessageDecodeError("is JSON nested too deeply to be a force message") from err
    if not isinstance(msg, dict):
        raise MessageDecodeError(f"is a JSON {type(msg).__name__}, not an object")
    if "force" in msg:
        force = msg["force"]
        if not isinstance(force, dict):
            raise MessageDecodeError('has a field "force" that is not an object with x, y, z')
        return _numbers(force, ("x", "y", "z"), "force.")
    return _numbers(msg, ("fx", "fy", "fz"), "")


def _numbers(obj: dict, keys: tuple[str, str, str], prefix: str) -> Force:
    missing = [prefix + k for k in keys if k not in obj]
    if missing:
        raise MessageDecodeError(
            f"lacks field {', '.join(missing)} (expected fx, fy, fz or force.x, force.y, force.z)")
    values = []
    for k in keys:
        v = obj[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise MessageDecodeError(f"has field {prefix}{k} = {v!r}, not a number")
        try:
            values.append(float(v))
        except OverflowError:  # an integer beyond the float range: infinite, like JSON's 1e999
            values.append(math.inf if v > 0 else -math.inf)
    return values[0], values[1], values[2]


try:  # the vendored ROS IDL parser has its own exception root for malformed definitions
    from mcap_ros2._vendor.rosidl_adapter.parser import InvalidSpecification
except ImportError:  # pragma: no cover - a future mcap_ros2 may move it
    InvalidSpecification = ValueError

#: what parsing a ros2msg definition raises when the text is malformed
SCHEMA_ERRORS = (InvalidSpecification, McapError, ValueError, KeyError, IndexError, TypeError,
                 AttributeError)
#: what the pure-Python CDR parser raises on bytes that do not fit the schema
CDR_ERRORS = (struct.error, IndexError, AttributeError, TypeError, ValueError, UnicodeDecodeError)

#: ROS 2 message types we read, and where in each the force is
ROS2_FORCE_FIELDS: dict[str, Callable[[Any], Any]] = {
    "geometry_msgs/msg/WrenchStamped": lambda m: m.wrench.force,
    "geometry_msgs/msg/Vector3Stamped": lambda m: m.vector,
}


class Ros2ForceDecoderFactory(ForceDecoderFactory):
    """ROS 2 ``cdr`` messages with a ``ros2msg`` schema of a type in :data:`ROS2_FORCE_FIELDS`."""

    supported = "cdr (ROS 2): " + ", ".join(ROS2_FORCE_FIELDS)

    def __init__(self) -> None:
        self._ros2 = Ros2DecoderFactory()

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> ForceDecoder | None:
        if message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg":
            return None
        pick = ROS2_FORCE_FIELDS.get(_ros2_type_name(schema.name))
        if pick is None:
            return None
        try:
            # the parser prints its complaints before raising: keep them out of our output
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                decode = self._ros2.decoder_for(message_encoding, schema)
        except SCHEMA_ERRORS as err:
            raise SchemaDecodeError(str(err)) from err
        if decode is None:
            return None

        def decoder(data: bytes) -> Force:
            try:
                v = pick(decode(data))
                return float(v.x), float(v.y), float(v.z)
            except CDR_ERRORS as err:
                raise MessageDecodeError(f"is not a valid {schema.name} ({err})") from err

        return decoder


def _ros2_type_name(name: str) -> str:
    """'geometry_msgs/WrenchStamped' and 'geometry_msgs/msg/WrenchStamped' name one type."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def make_factories() -> tuple[ForceDecoderFactory, ...]:
    """Fresh factories for one file (the ROS 2 one caches parsed schemas by the file's schema id)."""
    return (JsonForceDecoderFactory(), Ros2ForceDecoderFactory())


def supported_formats() -> str:
    """The message formats the factories accept, as one phrase."""
    return "; ".join(f.supported for f in make_factories())
