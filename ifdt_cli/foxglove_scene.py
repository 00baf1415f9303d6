"""The decomposition as Foxglove shows it: the messages of a chunk of results, by topic.

Topics (``<root>`` is ``/ifdt``; docs/foxglove.md shows what each panel makes of them):

- ``<root>/pad<id>/manipulating`` and ``<root>/pad<id>/compensating``: JSON ``{"force": {x, y,
  z}, "force_norm"}`` [N, object frame], plus ``"torque"``/``"torque_norm"`` [N m] where the
  layout's contacts transmit torques; one message per sample, a Plot panel plots any field;
- ``<root>/sample``: JSON with the sample's status and diagnostics (objective, upper_bound,
  certified, margin, switch; null where the method has none);
- ``<root>/scene``: ``foxglove.SceneUpdate``, one per sample, in frame ``object``: the object
  (its cylinder, or the hull of its pads) and at each pad an arrow for f (grey), f_m (the pad's
  colour) and f_c (the pad's colour, translucent), length = force x scale [m/N] (the scale is in
  the entity's metadata), none for a sample without readings;
- ``<root>/transforms``: ``foxglove.FrameTransforms`` placing ``object`` in a parent frame (at
  the first sample of every chunk, so that a seek finds one nearby).

The schemas are the vendor's (the ``foxglove-sdk`` package, extra ``[foxglove]``). A scene update
is the vendor's encoding of the same update with its numbers put in place: the SDK encodes one
update per kind of sample, and the arrows' orientations and lengths are written into copies of
it for a whole chunk at once with numpy (building the SDK's objects for every arrow of every
sample would cost more than decomposing it; docs/performance.md, section "MCAP output").
Log times are the samples' t_ns [ns, the log's clock].

>>> encoder = FoxgloveEncoder(load_layout("dyad-120-60-120-60"))      # doctest: +SKIP
>>> for topic in encoder.encode(batch): ...                           # doctest: +SKIP
"""

from __future__ import annotations

import importlib.util
import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from .colours import MEASURED_COLOUR, contact_colour, rgba
from .errors import OutputError

if TYPE_CHECKING:
    import pyarrow as pa

    from .layout import Layout

ROOT = "/ifdt"
OBJECT_FRAME = "object"
WORLD_FRAME = "world"
EXTRA = "foxglove"
#: topic part, force column prefix, torque column prefix
PARTS = (("manipulating", "fm", "taum"), ("compensating", "fc", "tauc"))
#: the arrows at each pad: force column prefix, what it is, colour (None: the pad's), opacity
ARROWS = (("f", "measured", MEASURED_COLOUR, 1.0), ("fm", "manipulating", None, 1.0),
          ("fc", "compensating", None, 0.55))
#: per-sample diagnostics on /ifdt/sample, where the results have them
DIAGNOSTICS = ("objective", "upper_bound", "certified", "margin", "switch")
#: share of an arrow's length taken by its head
HEAD_SHARE = 0.25
#: shaft and head diameter as shares of the object's size (its diameter, or the pads' extent)
SHAFT_SHARE, HEAD_WIDTH_SHARE = 0.04, 0.1
#: the longest arrow of a typical sample (its 95th percentile |f|) as a share of the object's size
ARROW_SHARE = 1.5
OBJECT_COLOUR = ("#b0b0b0", 0.35)
#: the doubles of an arrow filled in per sample: orientation x, y, z, w, shaft and head length
SLOTS = 6
SCENE_SCHEMA = "foxglove.SceneUpdate"
TRANSFORMS_SCHEMA = "foxglove.FrameTransforms"


def require_foxglove(target: str | None = None, what: str = "writing MCAP results",
                     otherwise: str = "write .parquet") -> None:
    """OutputError, before any work, when the Foxglove SDK is not installed: what needs it, and
    what to do otherwise."""
    if importlib.util.find_spec("foxglove") is None:
        raise OutputError(f"{what} needs the Foxglove SDK, which is not installed", source=target,
                          fix=f"install the extra: pip install 'ifdt-cli[{EXTRA}]' (or {otherwise}).")


def _messages() -> Any:
    require_foxglove()
    import foxglove.messages

    return foxglove.messages


@dataclass(frozen=True)
class ChannelSpec:
    """What a channel is: its topic, message encoding and schema (name, encoding, bytes)."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


@dataclass(frozen=True)
class TopicMessages:
    """The messages of one topic in a chunk: log times [ns] and encoded messages, in order."""

    topic: str
    log_times: list[int]
    data: list[bytes]


def _json_schema(title: str, properties: dict[str, Any]) -> bytes:
    return json.dumps({"type": "object", "title": title, "properties": properties}).encode()


_NUMBER = {"type": ["number", "null"]}
_VECTOR = {"type": "object", "properties": {k: _NUMBER for k in "xyz"}}
WRENCH_SCHEMA = _json_schema("ifdt.Wrench [N, N m, object frame]", {
    "force": _VECTOR, "force_norm": _NUMBER, "torque": _VECTOR, "torque_norm": _NUMBER})
SAMPLE_KEYS = ("sample", "t", "method", "status")
WRENCH_TEMPLATE = b'{"force":{"x":%s,"y":%s,"z":%s},"force_norm":%s}'
WRENCH_TORQUE_TEMPLATE = WRENCH_TEMPLATE[:-1] + b',"torque":{"x":%s,"y":%s,"z":%s},"torque_norm":%s}'
SAMPLE_SCHEMA = _json_schema("ifdt.Sample", {
    "sample": {"type": "integer"}, "t": {"type": "number"}, "method": {"type": "string"},
    "status": {"type": "string"}, **{k: {"type": ["number", "boolean", "null"]} for k in DIAGNOSTICS}})


class FoxgloveEncoder:
    """Turns chunks of results (the tidy table's record batches) into Foxglove messages.

    layout: the trial's layout (pads, object); root: the topics' prefix; parent_frame: the
    frame ``object`` is placed in (identity transform); scale: arrow length per force [m/N],
    None to choose it from the first chunk (a round number, see :data:`ARROW_SHARE`).
    """

    def __init__(self, layout: Layout, root: str = ROOT, parent_frame: str = WORLD_FRAME,
                 scale: float | None = None):
        self.layout = layout
        self.root = root.rstrip("/")
        self.parent_frame = parent_frame
        self.scale = scale
        self.pad_ids = layout.pad_ids
        # every results table has torque columns (0 at point contacts): shown only where they exist
        self.torques = layout.reads_torques
        self.positions = _xyz(layout.contact_positions)
        self.size = _object_size(layout, self.positions)
        self._templates: dict[str, _Template] | None = None
        self._object: bytes | None = None
        self._json = msgspec.json.Encoder()

    @property
    def channels(self) -> list[ChannelSpec]:
        """Every channel the encoder writes, in a fixed order."""
        fm = _messages()
        specs = [ChannelSpec(self.pad_topic(pid, part), "json", "ifdt.Wrench", "jsonschema", WRENCH_SCHEMA)
                 for pid in self.pad_ids for part, _, _ in PARTS]
        specs.append(ChannelSpec(f"{self.root}/sample", "json", "ifdt.Sample", "jsonschema", SAMPLE_SCHEMA))
        for topic, kind in ((f"{self.root}/scene", fm.SceneUpdate), (f"{self.root}/transforms", fm.FrameTransforms)):
            schema = kind.get_schema()
            specs.append(ChannelSpec(topic, "protobuf", schema.name, schema.encoding, bytes(schema.data)))
        return specs

    def pad_topic(self, pad_id: int, part: str) -> str:
        return f"{self.root}/pad{pad_id}/{part}"

    def encode(self, batch: pa.RecordBatch, transform: bool = True) -> list[TopicMessages]:
        """The messages of one chunk of results (S samples x N contacts, sample-major rows, as
        :func:`ifdt_cli.results.result_batch` makes them), by topic; columns read by name.
        transform: a transform at its first sample (a piece of a chunk that does not start it
        has none, so that a chunk cut in pieces gives the messages of the whole)."""
        rows = _Rows(batch, self.pad_ids)
        if rows.samples == 0:
            return []
        times = rows.t_ns.tolist()
        out = [TopicMessages(self.pad_topic(pid, part), times, data)
               for part, data_by_pad in self._wrenches(rows) for pid, data in zip(self.pad_ids, data_by_pad)]
        out.append(TopicMessages(f"{self.root}/sample", times, self._samples(rows)))
        out.append(TopicMessages(f"{self.root}/scene", times, self._scenes(rows)))
        if transform:
            out.append(TopicMessages(f"{self.root}/transforms", times[:1], [self._transform(times[0])]))
        return out

    # --- JSON topics ---------------------------------------------------------------------------
    def _wrenches(self, rows: _Rows) -> Iterator[tuple[str, list[list[bytes]]]]:
        for part, force, torque in PARTS:
            f = rows.vectors(force)
            columns = [f, np.linalg.norm(f, axis=-1)[..., None]]
            template = WRENCH_TEMPLATE
            if self.torques and rows.has(f"{torque}_x"):
                tau = rows.vectors(torque)
                columns += [tau, np.linalg.norm(tau, axis=-1)[..., None]]
                template = WRENCH_TORQUE_TEMPLATE
            values = np.concatenate(columns, axis=-1)
            yield part, [json_objects(template, values[:, k].tolist()) for k in range(len(self.pad_ids))]

    def _samples(self, rows: _Rows) -> list[bytes]:
        names = [name for name in DIAGNOSTICS if rows.has(name)]
        columns = [rows.sample.tolist(), rows.t.tolist(), rows.method, rows.status] + [rows.per_sample(n) for n in names]
        template = b"{" + b",".join(b'"%s":%%s' % name.encode() for name in SAMPLE_KEYS + tuple(names)) + b"}"
        if any(_breaks_rows(v) for v in set(rows.method) | set(rows.status)):
            return [self._json.encode(dict(zip(SAMPLE_KEYS + tuple(names), row))) for row in zip(*columns)]
        return json_objects(template, [list(row) for row in zip(*columns)])

    # --- the scene -----------------------------------------------------------------------------
    def _scenes(self, rows: _Rows) -> list[bytes]:
        if self.scale is None:
            self.scale = _round_scale(ARROW_SHARE * self.size, rows.vectors("f"))
        if self._templates is None:
            self._templates = self._build_templates()
            self._object = _field(2, self._object_entity())
        forces = {prefix: rows.vectors(prefix) for prefix, *_ in ARROWS}
        finite = {p: np.all(np.isfinite(v), axis=(1, 2)) for p, v in forces.items()}
        kind = np.where(~finite["f"], "none", np.where(finite["fm"] & finite["fc"] & (rows.status_array == "ok"),
                                                         "all", "measured"))
        bodies: list[bytes] = [b""] * rows.samples
        for name, template in self._templates.items():
            chosen = np.flatnonzero(kind == name)
            if chosen.size:
                for k, body in zip(chosen.tolist(), template.fill(forces, chosen, self.scale)):
                    bodies[k] = body
        # an update: field 2 (the forces entity: its timestamp, field 1, then the body), and the object
        stamps = entity_timestamps(rows.t_ns)
        heads: dict[int, bytes] = {}
        out = []
        for stamp, body in zip(stamps, bodies):
            size = len(stamp) + len(body)
            head = heads.get(size) or heads.setdefault(size, _varint(2 << 3 | 2) + _varint(size))
            out.append(head + stamp + body + self._object)
        return out

    def _build_templates(self) -> dict[str, _Template]:
        fm = _messages()
        kinds = {"all": [a[0] for a in ARROWS], "measured": ["f"], "none": []}
        metadata = [fm.KeyValuePair(key="scale_m_per_N", value=repr(float(self.scale)))]
        shaft, head = SHAFT_SHARE * self.size, HEAD_WIDTH_SHARE * self.size
        templates = {}
        for name, prefixes in kinds.items():
            arrows, slots = [], []
            for k, position in enumerate(self.positions.tolist()):
                for prefix, _, colour, alpha in ARROWS:
                    if prefix not in prefixes:
                        continue
                    marks = [_SENTINEL + len(slots) * SLOTS + j for j in range(SLOTS)]
                    arrows.append(fm.ArrowPrimitive(
                        pose=fm.Pose(position=fm.Vector3(x=position[0], y=position[1], z=position[2]),
                                     orientation=fm.Quaternion(x=marks[0], y=marks[1], z=marks[2], w=marks[3])),
                        shaft_length=marks[4], head_length=marks[5], shaft_diameter=shaft, head_diameter=head,
                        color=_colour(fm, colour or contact_colour(k), alpha)))
                    slots.append((prefix, k))
            body = fm.SceneEntity(frame_id=OBJECT_FRAME, id="forces", frame_locked=True, metadata=metadata,
                                  arrows=arrows).encode()
            templates[name] = _Template(body, slots)
        return templates

    def _object_entity(self) -> bytes:
        """The object: its cylinder, else the hull of its pads (triangles, or a loop for
        coplanar pads)."""
        fm = _messages()
        colour = _colour(fm, *OBJECT_COLOUR)
        identity = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        z = self.positions[:, 2]
        shapes: dict[str, Any] = {}
        if self.layout.shape == "cylinder" and self.layout.radius_m:
            r = float(self.layout.radius_m)
            height = float(z.max() - z.min()) + 2 * r
            shapes["cylinders"] = [fm.CylinderPrimitive(
                pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=float(z.mean())), orientation=identity),
                size=fm.Vector3(x=2 * r, y=2 * r, z=height), bottom_scale=1.0, top_scale=1.0, color=colour)]
        else:
            triangles = _hull_triangles(self.positions)
            if triangles is not None:
                shapes["triangles"] = [fm.TriangleListPrimitive(
                    points=[fm.Point3(x=p[0], y=p[1], z=p[2]) for p in triangles.tolist()], color=colour)]
            else:
                shapes["lines"] = [fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineLoop, thickness=SHAFT_SHARE * self.size, color=colour,
                    points=[fm.Point3(x=p[0], y=p[1], z=p[2]) for p in _loop(self.positions).tolist()])]
        return fm.SceneEntity(frame_id=OBJECT_FRAME, id="object", frame_locked=True,
                              metadata=[fm.KeyValuePair(key="layout", value=self.layout.name)], **shapes).encode()

    def _transform(self, t_ns: int) -> bytes:
        fm = _messages()
        sec, nsec = divmod(t_ns, 1_000_000_000)
        return fm.FrameTransforms(transforms=[fm.FrameTransform(
            timestamp=fm.Timestamp(sec=sec, nsec=nsec), parent_frame_id=self.parent_frame,
            child_frame_id=OBJECT_FRAME, translation=fm.Vector3(x=0.0, y=0.0, z=0.0),
            rotation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))]).encode()


#: the first of the placeholder doubles a template carries where a sample's numbers go: far
#: from any length or unit quaternion component, so the 8 bytes of each occur once
_SENTINEL = 7.25e5


class _Template:
    """A forces entity encoded by the SDK with placeholders; :meth:`fill` writes the numbers of
    many samples into copies of it (a double is 8 bytes wherever it stands: nothing moves)."""

    def __init__(self, body: bytes, slots: list[tuple[str, int]]):
        self.body = np.frombuffer(body, dtype=np.uint8)
        self.slots = slots
        offsets = []
        for j in range(len(slots) * SLOTS):
            mark = struct.pack("<d", _SENTINEL + j)
            at = body.find(mark)
            if at < 0 or body.find(mark, at + 1) >= 0:
                raise AssertionError("the SDK's encoding of the scene template is not the one expected")
            offsets.append(at)
        self.columns = (np.array(offsets, dtype=np.int64)[:, None] + np.arange(8)).reshape(-1)

    def fill(self, forces: dict[str, np.ndarray], samples: np.ndarray, scale: float) -> list[bytes]:
        if not self.slots:
            return [self.body.tobytes()] * samples.size
        values = np.empty((samples.size, len(self.slots), SLOTS))
        for j, (prefix, k) in enumerate(self.slots):
            values[:, j] = _arrow_numbers(forces[prefix][samples, k], scale)
        copies = np.tile(self.body, (samples.size, 1))
        copies[:, self.columns] = values.reshape(samples.size, -1).view(np.uint8)
        raw, size = copies.tobytes(), self.body.size
        return [raw[k:k + size] for k in range(0, len(raw), size)]


def _arrow_numbers(vectors: np.ndarray, scale: float) -> np.ndarray:
    """(S, 3) forces [N] to (S, 6): the quaternion turning +x onto each force, the shaft and
    head lengths [m] (together |f| x scale). A zero force: no turn, no length."""
    length = np.linalg.norm(vectors, axis=1)
    safe = np.where(length > 0, length, 1.0)
    u = vectors / safe[:, None]
    # the half-way quaternion (1 + u.x, x cross u) normalised; opposite to +x: half a turn about z
    q = np.stack([np.zeros_like(length), -u[:, 2], u[:, 1], 1.0 + u[:, 0]], axis=1)
    norm = np.linalg.norm(q, axis=1)
    flip = norm < 1e-9
    q[flip] = (0.0, 0.0, 1.0, 0.0)
    q[~flip] /= norm[~flip, None]
    q[length == 0] = (0.0, 0.0, 0.0, 1.0)
    total = length * scale
    return np.column_stack([q, (1 - HEAD_SHARE) * total, HEAD_SHARE * total])


class _Rows:
    """The columns of a results chunk the messages need, by sample: (S, N, 3) vectors and
    per-sample values (each sample's first row: they repeat on its contacts)."""

    def __init__(self, batch: pa.RecordBatch, pad_ids: list[int]):
        self.batch = batch
        n = len(pad_ids)
        if batch.num_rows % n:
            raise ValueError(f"a results chunk of {batch.num_rows} rows is not whole samples of {n} contacts")
        self.samples = batch.num_rows // n
        self.n = n
        contacts = self._numbers("contact").reshape(self.samples, n)
        if self.samples and not np.array_equal(contacts, np.broadcast_to(pad_ids, contacts.shape)):
            raise ValueError("a results chunk whose contacts are not the layout's pads, in order, per sample")
        first = np.arange(0, batch.num_rows, n)
        self.first = first
        self.t_ns = self._numbers("t_ns")[first].astype(np.int64)
        self.t = self._numbers("t")[first]
        self.sample = self._numbers("sample")[first].astype(np.int64)
        self.status_array = np.asarray(self._strings("status"), dtype=object)
        self.status = self.status_array.tolist()
        self.method = self._strings("method")

    def has(self, name: str) -> bool:
        return name in self.batch.schema.names

    def _numbers(self, name: str) -> np.ndarray:
        return self.batch.column(name).to_numpy(zero_copy_only=False)

    def _strings(self, name: str) -> list[str]:
        return self.batch.column(name).take(self.first).cast("string").to_pylist()

    def vectors(self, prefix: str) -> np.ndarray:
        """(S, N, 3) from the columns ``<prefix>_x, _y, _z`` (NaN where null)."""
        columns = [self.batch.column(f"{prefix}_{a}").to_numpy(zero_copy_only=False).astype(float) for a in "xyz"]
        return np.stack(columns, axis=-1).reshape(self.samples, self.n, 3)

    def per_sample(self, name: str) -> list[Any]:
        """A per-sample column as Python values (None where null, NaN as None)."""
        values = self.batch.column(name).take(self.first).to_pylist()
        return [None if isinstance(v, float) and not np.isfinite(v) else v for v in values]


def json_objects(template: bytes, rows: list[list[Any]]) -> list[bytes]:
    """One JSON object per row: ``template`` with ``%s`` where each value goes, in order, filled
    with the row's values as msgspec writes them (floats exactly, NaN and None as null). The
    rows are encoded in one call and cut apart, a few times faster than a dict per message;
    string values must hold no ``,``, ``[`` or ``]``."""
    if not rows:
        return []
    text = msgspec.json.encode(rows)
    return [template % tuple(row.split(b",")) for row in text[2:-2].split(b"],[")]


def _breaks_rows(value: Any) -> bool:
    """Whether a string would break :func:`json_objects`'s cutting."""
    return isinstance(value, str) and any(c in value for c in ",[]")


def _xyz(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    return np.pad(values, ((0, 0), (0, 3 - values.shape[1])))


def _object_size(layout: Layout, positions: np.ndarray) -> float:
    """The object's size [m]: its diameter, else the largest distance between two pads."""
    if layout.radius_m:
        return 2 * float(layout.radius_m)
    spread = float(np.max(np.linalg.norm(positions[:, None] - positions[None], axis=-1))) if len(positions) else 0.0
    return spread if spread > 0 else 0.05


def _round_scale(length: float, forces: np.ndarray) -> float:
    """The arrow scale [m/N] that draws a typical force (95th percentile |f| of the chunk) about
    ``length`` long, rounded down to 1, 2 or 5 times a power of ten."""
    magnitudes = np.linalg.norm(forces, axis=-1)
    magnitudes = magnitudes[np.isfinite(magnitudes) & (magnitudes > 0)]
    typical = float(np.percentile(magnitudes, 95)) if magnitudes.size else 10.0
    raw = length / typical
    power = 10.0 ** np.floor(np.log10(raw))
    return float(max(m for m in (1, 2, 5) if m * power <= raw * (1 + 1e-12)) * power)


def _hull_triangles(points: np.ndarray) -> np.ndarray | None:
    """(T*3, 3) triangle corners of the pads' convex hull, None when the pads are coplanar."""
    if len(points) < 4:
        return None
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except QhullError:
        return None
    return points[hull.simplices.reshape(-1)]


def _loop(points: np.ndarray) -> np.ndarray:
    """The pads in order around their centre in the x-y plane (a closed outline)."""
    centre = points.mean(axis=0)
    angles = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
    return points[np.argsort(angles)]


def _colour(fm: Any, colour: str, alpha: float) -> Any:
    r, g, b, a = rgba(colour, alpha)
    return fm.Color(r=r, g=g, b=b, a=a)


#: the varints of 0 .. 2^14 - 1 (lengths, and most numbers of a timestamp's fields)
_SHORT_VARINTS = [bytes([v]) if v < 0x80 else bytes([(v & 0x7F) | 0x80, v >> 7]) for v in range(1 << 14)]


def _varint(value: int) -> bytes:
    """A protobuf varint (7 bits a byte, least significant first)."""
    if value < 1 << 14:
        return _SHORT_VARINTS[value]
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited protobuf field (wire type 2): how an update holds its entities."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def entity_timestamps(t_ns: np.ndarray) -> list[bytes]:
    """Each time [ns] as an entity's timestamp field (field 1 holding a google.protobuf.Timestamp:
    seconds field 1, nanos field 2, zeros left out), the varints built for all at once."""
    sec, nsec = np.divmod(np.asarray(t_ns, dtype=np.int64), 1_000_000_000)
    parts = [_tagged_varints(0x08, sec), _tagged_varints(0x10, nsec)]
    out = []
    for a, b in zip(*parts):
        stamp = a + b
        out.append(b"\x0a" + _SHORT_VARINTS[len(stamp)] + stamp)
    return out


def _tagged_varints(tag: int, values: np.ndarray) -> list[bytes]:
    """A varint field (the tag byte, then the value) per value, b"" for a zero (proto3)."""
    v = values.astype(np.uint64)
    sizes = _varint_sizes(values)
    width = 1 + max(int(sizes.max(initial=0)), 1)
    digits = np.zeros((v.size, width), dtype=np.uint8)
    digits[:, 0] = tag
    for k in range(1, width):
        digits[:, k] = (v & np.uint64(0x7F)).astype(np.uint8)
        v = v >> np.uint64(7)
        digits[v > 0, k] |= 0x80
    raw = digits.tobytes()
    return [raw[width * i: width * i + 1 + n] if n else b"" for i, n in enumerate(sizes.tolist())]


def _varint_sizes(values: np.ndarray) -> np.ndarray:
    """Bytes of each value's varint, 0 for a zero (left out)."""
    v = values.astype(np.uint64)
    sizes = np.zeros(v.size, dtype=np.int64)
    while np.any(v > 0):
        sizes += v > 0
        v = v >> np.uint64(7)
    return sizes
