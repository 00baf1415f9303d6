"""Hand-made log files for tests of the readers and of bad input."""

from __future__ import annotations

from pathlib import Path

from mcap.writer import Writer as McapWriter


def bare_mcap(path: Path, topics: dict[str, list[bytes]], encoding: str = "json",
              schema: tuple[str, str, bytes] | None = None, metadata: dict | None = None) -> Path:
    """An MCAP with the given raw messages per topic (and optional metadata records), no layout
    unless one is passed as metadata. Message j of topic k is logged at 1000 j + k ns."""
    with path.open("wb") as f:
        writer = McapWriter(f)
        writer.start()
        for name, record in (metadata or {}).items():
            writer.add_metadata(name, record)
        schema_id = writer.register_schema(*schema) if schema else 0
        for k, (topic, messages) in enumerate(topics.items()):
            channel = writer.register_channel(topic, encoding, schema_id)
            for j, data in enumerate(messages):
                writer.add_message(channel, log_time=1000 * j + k, data=data, publish_time=0)
        writer.finish()
    return path
