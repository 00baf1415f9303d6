"""`ifdt stream --foxglove [HOST:]PORT`: the results live on a Foxglove WebSocket server.

The server is the Foxglove SDK's (``foxglove.start_server``, the ``foxglove`` extra), on its own
logging context, so nothing else of the process logs to it. Its topics and messages are those of
an MCAP result (ifdt_cli.foxglove_scene: the pads' wrenches, the sample, the scene, the
transform) and the pads' readings as they came (JSON ``{"force", "torque"}`` on each pad's
topic); log times are the samples' t_ns [ns, the sender's clock]. A client that connects sees
the channels advertised and the messages from then on.
"""

from __future__ import annotations

from collections.abc import Mapping

import pyarrow as pa

from ..errors import InputError
from ..foxglove_scene import FoxgloveEncoder, json_objects, require_foxglove
from ..io.mcap_results import READING_SCHEMA, READING_TEMPLATE, READING_TORQUE_TEMPLATE
from ..layout import Layout
from ..model import Stream

#: where the server listens without a HOST: the loopback (give 0.0.0.0 to serve other machines)
HOST = "127.0.0.1"
FORM = "[HOST:]PORT, e.g. 8765 or 0.0.0.0:8765 (0: a free port)"


def parse_address(text: str) -> tuple[str, int]:
    """(host, port) of ``[HOST:]PORT``; InputError naming --foxglove otherwise."""
    host, _, port = text.rpartition(":")
    host = host.strip("[]") or HOST
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise InputError(f"'{text}' is not an address to serve on", source="--foxglove", fix=f"give {FORM}.")
    return host, int(port)


class FoxgloveLive:
    """A live Foxglove server for one stream: :meth:`start`, then :meth:`readings` and
    :meth:`publish` from one thread, :meth:`close` at the end.

    address: ``[HOST:]PORT``; layout: the stream's; parent_frame: where ``object`` is placed.
    """

    def __init__(self, address: str, layout: Layout, parent_frame: str | None = None):
        self.host, self.requested_port = parse_address(address)
        self.layout = layout
        kwargs = {} if parent_frame is None else {"parent_frame": parent_frame}
        self.encoder = FoxgloveEncoder(layout, **kwargs)
        self._server = None
        self._context = None
        self._channels: dict[str, object] = {}
        self._pads: dict[int, object] = {}

    def start(self) -> None:
        """Start the server and advertise every channel (OutputError naming the extra where the
        SDK is missing; InputError where the address cannot be served)."""
        require_foxglove("--foxglove", "serving the results live to Foxglove", "leave --foxglove out")
        import foxglove

        # kept for the server's life: a context no longer referenced stops advertising its channels
        self._context = context = foxglove.Context()
        for spec in self.encoder.channels:
            self._channels[spec.topic] = foxglove.Channel(
                spec.topic, message_encoding=spec.message_encoding, context=context,
                schema=foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data))
        reading = foxglove.Schema(name="ifdt.Reading", encoding="jsonschema", data=READING_SCHEMA)
        for pad in self.layout.pads:
            self._pads[pad.id] = foxglove.Channel(pad.topic, message_encoding="json", schema=reading, context=context,
                                                  metadata={"pad_id": str(pad.id)})
        try:
            self._server = foxglove.start_server(name=f"ifdt stream ({self.layout.name})", host=self.host,
                                                 port=self.requested_port, context=context)
        except (RuntimeError, OSError) as err:
            raise InputError(f"cannot serve Foxglove on {self.host}:{self.requested_port} ({err})",
                             source="--foxglove", fix=f"give a free port, or 0 for any ({FORM}).") from err

    @property
    def port(self) -> int:
        """The port served (the one chosen where 0 was asked for)."""
        return int(self._server.port) if self._server is not None else self.requested_port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def readings(self, block: Mapping[int, Stream]) -> None:
        """Raw readings by pad id, as they came [N, N m, the pads' frames]."""
        for pad_id, stream in block.items():
            if len(stream):
                template = READING_TORQUE_TEMPLATE if stream.values.shape[1] >= 6 else READING_TEMPLATE
                channel = self._pads[pad_id]
                for t, data in zip(stream.t_ns.tolist(), json_objects(template, stream.values[:, :6].tolist())):
                    channel.log(data, log_time=t)

    def publish(self, batch: pa.RecordBatch) -> None:
        """Result rows of whole samples (results.result_batch), as messages on their topics."""
        for group in self.encoder.encode(batch):
            channel = self._channels[group.topic]
            for t, data in zip(group.log_times, group.data):
                channel.log(data, log_time=t)

    def close(self) -> None:
        """Stop the server (its clients are disconnected) and close the channels."""
        if self._server is not None:
            self._server.stop()
            self._server = None
        for channel in [*self._channels.values(), *self._pads.values()]:
            channel.close()


def describe(live: FoxgloveLive) -> str:
    """What the status says of a served stream: where a Foxglove client connects."""
    return f"foxglove: {live.url} (open it in Foxglove: Open connection, Foxglove WebSocket)"

