"""Hand-made log files for tests of the readers and of bad input."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mcap.writer import Writer as McapWriter


def bare_mcap(path: Path, topics: dict[str, list[bytes]], encoding: str = "json",
              schema: tuple[str, str, bytes] | None = None, metadata: dict | None = None,
              log_time: Callable[[int, int], int] = lambda j, k: 1000 * j + k, publish_time: int = 0) -> Path:
    """An MCAP with the given raw messages per topic (and optional metadata records), no layout
    unless one is passed as metadata. Message j of topic k is logged at log_time(j, k) [ns],
    default 1000 j + k."""
    with path.open("wb") as f:
        writer = McapWriter(f)
        writer.start()
        for name, record in (metadata or {}).items():
            writer.add_metadata(name, record)
        schema_id = writer.register_schema(*schema) if schema else 0
        for k, (topic, messages) in enumerate(topics.items()):
            channel = writer.register_channel(topic, encoding, schema_id)
            for j, data in enumerate(messages):
                writer.add_message(channel, log_time=log_time(j, k), data=data, publish_time=publish_time)
        writer.finish()
    return path
