"""MCAP logs of a run: a crash-tolerant writer and a reader that recovers truncated files.

Times: every message is stamped with the *simulation* time ``t_ns`` (integer nanoseconds);
the MCAP ``log_time`` and ``publish_time`` are ``RUN_EPOCH_NS + t_ns`` so that Foxglove shows
a plausible date while the timeline stays the simulated one (SPEC 5, STYLE 4). Channels are
JSON-schema channels (schema encoding ``jsonschema``, message encoding ``json``).

File layout (what survives what):

* header, then every metadata / attachment / schema / channel record is written to the file
  at once, outside chunks, so a crash never loses them;
* messages are collected in an open chunk that is compressed and written when it exceeds
  ``chunk_size`` bytes, when the simulation time reaches the next multiple of
  ``flush_every_s``, on :meth:`LogWriter.flush` and on :meth:`LogWriter.close`;
* :meth:`LogWriter.close` writes the summary (schemas, channels, statistics, chunk /
  attachment / metadata indexes) and the footer.

Why a writer of our own instead of ``mcap.writer.Writer``: an exception raised between two
bytecodes (SIGINT's ``KeyboardInterrupt``, :class:`Terminated`) inside ``Writer.add_message``
or its chunk flush leaves the message index, chunk and statistics out of step, and the file
``finish()`` then writes fails ``pymcap-cli doctor`` (measured: 24 of 40 runs of a write loop
stopped by SIGINT; mcap 1.6's writer also points summary offsets at empty groups, which doctor
flags in every file without attachments or metadata). Here every change of writer state is one
atomic step (``bytearray +=``, one list insert or slice assignment), everything else is derived
from that state when needed, and bytes written to the file but never committed are overwritten
or cut off later, so an interrupted writer can always be closed into a valid file (tested by
interrupting every statement). The ``mcap`` package's record classes encode every record but the
message and message-index records, which are packed directly for speed. Not thread-safe.

A writer killed outright (``kill -9``, power loss aside) leaves a file without a summary;
:func:`read_log` then returns every message up to the last complete chunk with
``truncated=True``.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import struct
import zlib
from dataclasses import dataclass, field
from operator import itemgetter
from typing import Iterable, Iterator

import lz4.frame
import numpy as np
import orjson
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from tsrsim.rowenc import index_records

from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader

from tsrsim.errors import LogError

__all__ = [
    "FRAME_TRANSFORMS_SCHEMA", "RUN_EPOCH_NS", "SCENE_UPDATE_SCHEMA", "LogContents", "LogWriter",
    "Terminated", "install_sigterm_handler", "read_log", "sim_ns",
]

RUN_EPOCH_NS: int = 1_700_000_000 * 10**9
"""Run epoch, ns since the Unix epoch (2023-11-14T22:13:20Z): ``log_time = RUN_EPOCH_NS + t_ns``."""

_MAGIC = b"\x89MCAP0\r\n"
_LIBRARY = "tsrsim.mcaplog"
# Message record: opcode u8, record length u64, channel id u16, sequence u32,
# log_time u64, publish_time u64, then the payload (MCAP spec, "Message").
_MSG_HEAD = struct.Struct("<BQHIQQ")
_pack_head, _unpack_head = _MSG_HEAD.pack, _MSG_HEAD.unpack_from
_MSG_FIELDS_LEN = _MSG_HEAD.size - 9  # record length = this + len(payload)
_OP_MESSAGE = int(Opcode.MESSAGE)
_NO_FLUSH_NS = 2**63
_OPT = orjson.OPT_SERIALIZE_NUMPY


def sim_ns(t_s: float) -> int:
    """Simulation time ``t_s`` (s) as integer nanoseconds, rounded to the nearest ns."""
    return int(round(t_s * 1e9))


def _encode_default(obj):
    """orjson fallback for numpy values it does not serialise natively.

    Non-contiguous arrays (slices with a step, transposes) and dtypes such as float16 go through
    ``tolist()``. (Non-native byte-order arrays are mis-encoded by orjson without an error;
    the simulator only produces native arrays.)
    """
    if isinstance(obj, (np.ndarray, np.generic)):
        return obj.tolist()
    raise TypeError(f"type {type(obj).__name__} is not JSON serialisable")


# --------------------------------------------------------------------------- schemas
def _numbers(title: str, names: str, unit: str = "") -> dict:
    return {"title": title, "type": "object",
            "properties": {n: {"type": "number", **({"description": unit} if unit else {})} for n in names}}


_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_DURATION = {"type": "object", "title": "duration", "properties": {
    "sec": {"type": "integer"},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_VECTOR3 = _numbers("foxglove.Vector3", "xyz", "m")
_POINT3 = _numbers("foxglove.Point3", "xyz", "m")
_QUATERNION = _numbers("foxglove.Quaternion", "xyzw")
_COLOR = _numbers("foxglove.Color", "rgba", "0 to 1")
_POSE = {"title": "foxglove.Pose", "type": "object",
         "properties": {"position": _VECTOR3, "orientation": _QUATERNION}}


def _array(items: dict, description: str) -> dict:
    return {"type": "array", "items": items, "description": description}


def _primitive(title: str, extra: dict | None = None) -> dict:
    props = {"pose": _POSE, "size": _VECTOR3, **(extra or {}), "color": _COLOR}
    return {"title": title, "type": "object", "properties": props}


def _enum(title: str, names: list[str]) -> dict:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


FRAME_TRANSFORMS_SCHEMA: dict = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {"transforms": _array({
        "title": "foxglove.FrameTransform",
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": _VECTOR3,
            "rotation": _QUATERNION,
        },
    }, "Array of transforms")},
}
"""JSON schema of Foxglove's ``foxglove.FrameTransforms`` (use that exact schema name)."""

SCENE_UPDATE_SCHEMA: dict = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": _array({
            "title": "foxglove.SceneEntityDeletion", "type": "object",
            "properties": {"timestamp": _TIME, "type": _enum("foxglove.SceneEntityDeletionType",
                                                             ["MATCHING_ID", "ALL"]),
                           "id": {"type": "string"}},
        }, "Scene entities to delete"),
        "entities": _array({
            "title": "foxglove.SceneEntity", "type": "object",
            "properties": {
                "timestamp": _TIME,
                "frame_id": {"type": "string"},
                "id": {"type": "string"},
                "lifetime": _DURATION,
                "frame_locked": {"type": "boolean"},
                "metadata": _array({"title": "foxglove.KeyValuePair", "type": "object", "properties": {
                    "key": {"type": "string"}, "value": {"type": "string"}}}, "User metadata"),
                "arrows": _array({"title": "foxglove.ArrowPrimitive", "type": "object", "properties": {
                    "pose": _POSE, **{k: {"type": "number"} for k in (
                        "shaft_length", "shaft_diameter", "head_length", "head_diameter")},
                    "color": _COLOR}}, "Arrow primitives"),
                "cubes": _array(_primitive("foxglove.CubePrimitive"), "Cube primitives"),
                "spheres": _array(_primitive("foxglove.SpherePrimitive"), "Sphere primitives"),
                "cylinders": _array(_primitive("foxglove.CylinderPrimitive", {
                    "bottom_scale": {"type": "number"}, "top_scale": {"type": "number"}}),
                    "Cylinder primitives"),
                "lines": _array({"title": "foxglove.LinePrimitive", "type": "object", "properties": {
                    "type": _enum("foxglove.LineType", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
                    "pose": _POSE,
                    "thickness": {"type": "number"},
                    "scale_invariant": {"type": "boolean"},
                    "points": _array(_POINT3, "Points along the line"),
                    "color": _COLOR,
                    "colors": _array(_COLOR, "Per-point colors"),
                    "indices": _array({"type": "integer", "minimum": 0}, "Indices into points"),
                }}, "Line primitives"),
            },
        }, "Scene entities to add or replace"),
    },
}
"""JSON schema of ``foxglove.SceneUpdate``, the subset tsrsim uses: deletions and entities with
arrows, cubes, spheres, cylinders and lines. Other SceneEntity fields (triangles, texts, models)
are not described but allowed (no ``additionalProperties: false``)."""


# --------------------------------------------------------------------------- signals
class Terminated(SystemExit):
    """SIGTERM turned into an exception by :func:`install_sigterm_handler`.

    A ``SystemExit`` with code 143 (128 + SIGTERM): ``except Exception`` does not swallow it,
    ``finally`` / ``with`` blocks run (so logs get closed), and if nothing catches it the
    process exits with the conventional status of a SIGTERM death.
    """

    def __init__(self) -> None:
        super().__init__(128 + signal.SIGTERM)


@contextlib.contextmanager
def install_sigterm_handler() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread.

    Python's default SIGTERM action kills the process without running ``finally`` blocks, so a
    log would be left unfinished. The previous handler is restored on exit. Call from the main
    thread only (a restriction of :func:`signal.signal`).
    """

    def _raise(signum, frame):
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        # None means the previous handler was not installed from Python: restore the default.
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


# --------------------------------------------------------------------------- writer
class _OpenChunk:
    """Message records not yet in a chunk (uncompressed chunk payload)."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray()


@dataclass
class _Written:
    """Bytes committed to the file: the file offset just past them and their summary records."""

    end: int
    records: list[McapRecord] = field(default_factory=list)
    message_counts: dict[int, int] = field(default_factory=dict)
    key: tuple | None = None  # (kind, name, content...) of a metadata or attachment record


def _pwrite_all(fd: int, data: bytes, offset: int) -> None:
    view = memoryview(data)
    while view:
        n = os.pwrite(fd, view, offset)
        view, offset = view[n:], offset + n


def _record_bytes(*records: McapRecord) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


class LogWriter:
    """Writes one MCAP log; see the module docstring for the layout and crash behaviour.

    Args:
      path: output file (created or truncated).
      profile: MCAP header profile.
      chunk_size: uncompressed size (bytes) above which the open chunk is written.
      compression: chunk compression, ``"zstd"``, ``"lz4"`` or ``""`` (none).
      flush_every_s: simulation seconds between forced chunk writes, or None. Simulation time,
        not wall time, so that identical runs give byte-identical files. A ``kill -9`` loses at
        most the messages of the last ``flush_every_s`` or ``chunk_size``, whichever is less;
        flushing more often costs compression ratio.

    ``messages_written`` counts the messages accepted by :meth:`write` (exact after ``close``,
    also when a write was interrupted).
    """

    def __init__(self, path, *, profile: str = "tsrsim", chunk_size: int = 256 * 1024,
                 compression: str = "zstd", flush_every_s: float | None = 1.0):
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0 bytes, got {chunk_size}")
        if compression == "zstd":
            # Level 1: on tsrsim's float-heavy JSON it compresses as well as the default level 3
            # (measured 0.43 vs 0.44 of the size) in half the time.
            self._compress = zstandard.ZstdCompressor(level=1).compress
        elif compression == "lz4":
            self._compress = lz4.frame.compress
        elif compression == "":
            self._compress = bytes
        else:
            raise ValueError(f"compression must be 'zstd', 'lz4' or '', got {compression!r}")
        if flush_every_s is not None and not flush_every_s > 0:
            raise ValueError(f"flush_every_s must be > 0 s or None, got {flush_every_s}")
        self.path = os.fspath(path)
        self.messages_written = 0
        self._compression = compression
        self._chunk_size = chunk_size
        self._flush_period_ns = None if flush_every_s is None else sim_ns(flush_every_s)
        self._next_flush_ns = _NO_FLUSH_NS if flush_every_s is None else self._flush_period_ns
        self._t_last_ns = 0
        # Cache of registered topics: topic -> (channel id, schema name, schema).
        self._topics: dict[str, tuple[int, str, bytes]] = {}
        self._sequence: dict[int, int] = {}  # channel id -> sequence number of its last message
        self._closed = False
        head = _MAGIC + _record_bytes(Header(profile=profile, library=_LIBRARY))
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        _pwrite_all(self._fd, head, 0)
        # Everything committed, in file order; the last item is always the open chunk.
        self._items: list[_Written | _OpenChunk] = [_Written(end=len(head)), _OpenChunk()]

    # ---------------------------------------------------------------- records outside chunks
    def _commit(self, data: bytes, records: list[McapRecord], key: tuple | None = None) -> None:
        """Write ``data`` after the last committed bytes, then commit it (one atomic insert)."""
        start = self._items[-2].end
        _pwrite_all(self._fd, data, start)
        self._items.insert(-1, _Written(end=start + len(data), records=records, key=key))

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: LogWriter is closed")

    def _already_written(self, kind: str, name: str, content: tuple) -> bool:
        """Whether ``kind`` record ``name`` is committed with ``content``; ValueError if with other.

        Writing the same record again is then a no-op (e.g. a retry after an interrupt), and a
        name stays unique in the file, as the reader's by-name dicts require.
        """
        for item in self._items[:-1]:
            if item.key is not None and item.key[:2] == (kind, name):
                if item.key[2:] != content:
                    raise ValueError(f"{kind} {name!r} is already in the log with other contents")
                return True
        return False

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record ``name`` (string keys and values) to the file at once."""
        self._check_open()
        bad = [k for k, v in data.items() if not (isinstance(k, str) and isinstance(v, str))]
        if bad:
            raise TypeError(f"metadata {name!r}: keys and values must be str; not so for {bad[0]!r}")
        content = (tuple(data.items()),)
        if self._already_written("metadata", name, content):
            return
        data_bytes = _record_bytes(Metadata(name=name, metadata=dict(data)))
        index = MetadataIndex(offset=self._items[-2].end, length=len(data_bytes), name=name)
        self._commit(data_bytes, [index], ("metadata", name, *content))

    def add_attachment(self, name: str, data: bytes, media_type: str, t_ns: int = 0) -> None:
        """Write attachment ``name`` (bytes, MIME ``media_type``) stamped at simulation time ``t_ns``."""
        self._check_open()
        data = bytes(data)
        log_time = RUN_EPOCH_NS + t_ns
        content = (media_type, log_time, hashlib.sha256(data).digest())
        if self._already_written("attachment", name, content):
            return
        data_bytes = _record_bytes(Attachment(create_time=log_time, log_time=log_time, name=name,
                                              media_type=media_type, data=data))
        index = AttachmentIndex(offset=self._items[-2].end, length=len(data_bytes), log_time=log_time,
                                create_time=log_time, data_size=len(data), name=name,
                                media_type=media_type)
        self._commit(data_bytes, [index], ("attachment", name, *content))

    def channel(self, topic: str, schema_name: str, schema: dict) -> int:
        """Channel id of ``topic`` with JSON ``schema`` named ``schema_name``, registering it once.

        Asking again for the same topic with the same schema returns the same id; with another
        schema it is a ``ValueError``.
        """
        self._check_open()
        schema_bytes = orjson.dumps(schema, option=orjson.OPT_SORT_KEYS)
        found = self._topics.get(topic) or self._registered(topic)
        if found is None:
            self._register(topic, schema_name, schema_bytes)
            found = self._registered(topic)
        channel_id, known_name, known_bytes = found
        if (known_name, known_bytes) != (schema_name, schema_bytes):
            raise ValueError(f"topic {topic!r} is already registered with schema {known_name!r} "
                             f"and a different schema than the one given now ({schema_name!r})")
        self._sequence.setdefault(channel_id, 0)
        self._topics[topic] = found
        return channel_id

    def _committed_records(self) -> Iterator[McapRecord]:
        for item in self._items[:-1]:
            yield from item.records

    def _registered(self, topic: str) -> tuple[int, str, bytes] | None:
        """(channel id, schema name, schema) of ``topic`` from the committed records.

        The committed records, not a cache, decide: a registration interrupted just after its
        commit is then found, not registered twice.
        """
        schemas: dict[int, Schema] = {}
        for record in self._committed_records():
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel) and record.topic == topic:
                schema = schemas[record.schema_id]
                return record.id, schema.name, schema.data
        return None

    def _register(self, topic: str, schema_name: str, schema_bytes: bytes) -> None:
        """Write a channel record for ``topic``, and a schema record unless an equal one exists."""
        n_schemas = n_channels = 0
        schema_id = None
        for record in self._committed_records():
            if isinstance(record, Schema):
                n_schemas += 1
                if (record.name, record.data) == (schema_name, schema_bytes):
                    schema_id = record.id
            elif isinstance(record, Channel):
                n_channels += 1
        records: list[McapRecord] = []
        if schema_id is None:
            schema_id = n_schemas + 1
            records.append(Schema(id=schema_id, name=schema_name, encoding="jsonschema", data=schema_bytes))
        records.append(Channel(id=n_channels + 1, topic=topic, message_encoding="json", metadata={},
                               schema_id=schema_id))
        self._commit(_record_bytes(*records), records)

    # ---------------------------------------------------------------- messages
    def write(self, channel_id: int, t_ns: int, message: dict) -> None:
        """Append ``message`` (JSON via orjson; numpy arrays and scalars allowed) at simulation
        time ``t_ns`` (int ns, >= 0, non-decreasing). NaN and inf are written as null."""
        try:
            data = orjson.dumps(message, _encode_default, _OPT)
        except TypeError as exc:
            raise TypeError(f"message on channel {channel_id} at t_ns={t_ns} is not JSON serialisable: {exc}") from None
        sequence = self._sequence.get(channel_id)
        if sequence is None:  # also the case of every id once the writer is closed
            self._check_open()
            raise ValueError(f"unknown channel id {channel_id}; register it with channel() first")
        if t_ns < self._t_last_ns:
            raise ValueError(f"t_ns must be >= 0 and non-decreasing: {t_ns} after {self._t_last_ns}")
        log_time = RUN_EPOCH_NS + t_ns
        sequence = (sequence + 1) & 0xFFFFFFFF
        chunk = self._items[-1]
        # One `+=` appends the whole record: it is either in the chunk or not (see module doc).
        chunk.buf += _pack_head(_OP_MESSAGE, _MSG_FIELDS_LEN + len(data), channel_id, sequence,
                                log_time, log_time) + data
        self._sequence[channel_id] = sequence
        self._t_last_ns = t_ns
        self.messages_written += 1
        if len(chunk.buf) > self._chunk_size:
            self._finish_chunk()
        if t_ns >= self._next_flush_ns:
            self._finish_chunk()
            self._next_flush_ns = (t_ns // self._flush_period_ns + 1) * self._flush_period_ns

    def write_rows(self, template, t_ns, values, inserts=()) -> None:
        """Append the messages of ``template`` (a :class:`tsrsim.rowenc.RowTemplate`) for each
        row of ``values`` (rows x ``template.n_numbers``) at simulation times ``t_ns`` (int ns,
        non-decreasing, one per row): the same records :meth:`write` makes of the equivalent
        dicts, encoded as a block. ``inserts``: ``(row, channel_id, message dict)`` written just
        before that row's messages (rows in increasing order). The chunk size and flush period
        are checked after the block."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if t_ns.size == 0:
            return
        seq = np.empty(template.n_messages, dtype=np.int64)
        for j, c in enumerate(template.channels.tolist()):
            q = self._sequence.get(c)
            if q is None:
                self._check_open()
                raise ValueError(f"unknown channel id {c}; register it with channel() first")
            seq[j] = q
        if t_ns[0] < self._t_last_ns or (t_ns.size > 1 and bool((t_ns[1:] < t_ns[:-1]).any())):
            raise ValueError(f"t_ns must be >= 0 and non-decreasing: {int(t_ns[0])} after {self._t_last_ns}")
        records = []
        for row, channel_id, message in inserts:
            records.append((row, self._record(channel_id, int(t_ns[row]), message)))
        data, offsets = template.encode(values, RUN_EPOCH_NS + t_ns, seq)
        starts = offsets[::template.n_messages].tolist()  # where each row's records begin
        if records:
            view, parts, prev = memoryview(data), [], 0
            added = [0] * len(starts)  # bytes inserted before each row's start
            for row, record in records:
                parts += [view[prev:starts[row]], record]
                prev = starts[row]
                if row + 1 < len(added):
                    added[row + 1] += len(record)
            parts.append(view[prev:])
            data = b"".join(parts)
            total = 0
            for i in range(len(starts)):  # an insert belongs to (opens) its row
                total += added[i]
                starts[i] += total
        # Row by row into chunks, a chunk written once it is over the size (as write() does).
        view = memoryview(data)
        starts.append(len(data))
        chunk, i0 = self._items[-1], 0
        for i in range(1, len(starts)):
            if len(chunk.buf) + starts[i] - starts[i0] > self._chunk_size:
                chunk.buf += view[starts[i0]:starts[i]]
                self._finish_chunk()
                chunk, i0 = self._items[-1], i
        chunk.buf += view[starts[i0]:]
        for c, q in zip(template.channels.tolist(), seq.tolist()):
            self._sequence[c] = q
        self._t_last_ns = int(t_ns[-1])
        self.messages_written += t_ns.size * template.n_messages
        if len(chunk.buf) > self._chunk_size:
            self._finish_chunk()
        if self._t_last_ns >= self._next_flush_ns:
            self._finish_chunk()
            self._next_flush_ns = (self._t_last_ns // self._flush_period_ns + 1) * self._flush_period_ns

    def _record(self, channel_id: int, t_ns: int, message: dict) -> bytes:
        """One Message record of ``message`` (next sequence number of its channel, counted)."""
        try:
            data = orjson.dumps(message, _encode_default, _OPT)
        except TypeError as exc:
            raise TypeError(f"message on channel {channel_id} at t_ns={t_ns} is not JSON serialisable: {exc}") from None
        sequence = self._sequence.get(channel_id)
        if sequence is None:
            self._check_open()
            raise ValueError(f"unknown channel id {channel_id}; register it with channel() first")
        sequence = (sequence + 1) & 0xFFFFFFFF
        self._sequence[channel_id] = sequence
        self.messages_written += 1
        log_time = RUN_EPOCH_NS + t_ns
        return _pack_head(_OP_MESSAGE, _MSG_FIELDS_LEN + len(data), channel_id, sequence, log_time, log_time) + data

    def frame_transforms_message(self, t_ns: int, transforms) -> dict:
        """The ``foxglove.FrameTransforms`` message :meth:`write_frame_transforms` writes."""
        sec, nsec = divmod(RUN_EPOCH_NS + t_ns, 1_000_000_000)
        stamp = {"sec": sec, "nsec": nsec}
        return {"transforms": [
            {"timestamp": stamp, "parent_frame_id": parent, "child_frame_id": child,
             "translation": {"x": x, "y": y, "z": z},
             "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}
            for parent, child, (x, y, z), (qw, qx, qy, qz) in transforms]}

    def write_frame_transforms(self, channel_id: int, t_ns: int, transforms) -> None:
        """Write a ``foxglove.FrameTransforms`` message at simulation time ``t_ns``.

        ``transforms``: iterable of ``(parent, child, translation (3,) m, rotation (4,) quaternion
        w, x, y, z)``; each transform's timestamp is the message's log time as ``{sec, nsec}``.
        """
        self.write(channel_id, t_ns, self.frame_transforms_message(t_ns, transforms))

    def _finish_chunk(self) -> None:
        """Compress the open chunk, write it with its message indexes, commit it."""
        raw = bytes(self._items[-1].buf)
        if not raw:
            return
        # The message index is derived from the payload itself, so it cannot disagree with it:
        # channel id -> [log_time, offset, log_time, offset, ...] (offsets within the chunk).
        chan, ltime, off = index_records(np.frombuffer(raw, dtype=np.uint8))
        ids, first_at = np.unique(chan, return_index=True)
        index: dict[int, np.ndarray] = {}
        for c in ids[np.argsort(first_at)]:
            sel = chan == c
            pairs = np.empty(2 * int(sel.sum()), dtype="<u8")
            pairs[0::2], pairs[1::2] = ltime[sel], off[sel]
            index[int(c)] = pairs
        first = int(min(entries[0] for entries in index.values()))
        last = int(max(entries[-2] for entries in index.values()))
        compressed, compression = self._compress(raw), self._compression
        if len(compressed) >= len(raw):  # small chunks (a flush, the last one): store them as they are
            compressed, compression = raw, ""
        start = self._items[-2].end
        chunk = _record_bytes(Chunk(compression=compression, data=compressed, message_start_time=first,
                                    message_end_time=last, uncompressed_crc=zlib.crc32(raw),
                                    uncompressed_size=len(raw)))
        parts, index_offsets, position = [chunk], {}, start + len(chunk)
        for channel_id, entries in index.items():
            # MessageIndex record packed at once (mcap's MessageIndex.write costs ~2 us a message):
            # opcode, record length, channel id, byte length of the (log_time, offset) pairs, pairs.
            n = len(entries)
            parts.append(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + 8 * n, channel_id, 8 * n)
                         + entries.tobytes())
            index_offsets[channel_id] = position
            position += len(parts[-1])
        data = b"".join(parts)
        chunk_index = ChunkIndex(
            message_start_time=first, message_end_time=last, chunk_start_offset=start,
            chunk_length=len(chunk), message_index_offsets=index_offsets,
            message_index_length=len(data) - len(chunk), compression=compression,
            compressed_size=len(compressed), uncompressed_size=len(raw))
        _pwrite_all(self._fd, data, start)
        written = _Written(end=start + len(data), records=[chunk_index],
                           message_counts={c: len(e) // 2 for c, e in index.items()})
        self._items[-1:] = [written, _OpenChunk()]  # the commit: one atomic list operation

    def flush(self) -> None:
        """Write the open chunk now, so that a crash cannot lose the messages written so far."""
        self._check_open()
        self._finish_chunk()

    def detach(self) -> None:
        """Close this process's descriptor without writing anything (after a fork, the other
        process owns the file and closes it). The writer refuses further writes."""
        if self._closed:
            return
        self._closed = True
        self._sequence = {}
        os.close(self._fd)

    # ---------------------------------------------------------------- summary
    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file. Idempotent.

        A close that is itself interrupted leaves what a ``kill -9`` leaves: a file that
        :func:`read_log` recovers up to its last complete chunk.
        """
        if self._closed:
            return
        try:
            self._finish_chunk()
            self._write_summary()
        finally:
            self._closed = True
            self._sequence = {}  # makes write() refuse every channel id
            os.close(self._fd)

    def _write_summary(self) -> None:
        committed = self._items[:-1]
        groups: dict[type, list[McapRecord]] = {t: [] for t in (
            Schema, Channel, ChunkIndex, AttachmentIndex, MetadataIndex)}
        counts: dict[int, int] = {}
        for item in committed:
            for record in item.records:
                groups[type(record)].append(record)
            for channel_id, n in item.message_counts.items():
                counts[channel_id] = counts.get(channel_id, 0) + n
        chunks = groups[ChunkIndex]
        stats = Statistics(
            message_count=sum(counts.values()), schema_count=len(groups[Schema]),
            channel_count=len(groups[Channel]), attachment_count=len(groups[AttachmentIndex]),
            metadata_count=len(groups[MetadataIndex]), chunk_count=len(chunks),
            message_start_time=min((c.message_start_time for c in chunks), default=0),
            message_end_time=max((c.message_end_time for c in chunks), default=0),
            channel_message_counts=counts)
        self.messages_written = stats.message_count

        data_end = _record_bytes(DataEnd(data_section_crc=0))  # 0: CRC not computed
        summary_start = committed[-1].end + len(data_end)
        builder = RecordBuilder()
        offsets = []
        for opcode, records in ((Opcode.SCHEMA, groups[Schema]), (Opcode.CHANNEL, groups[Channel]),
                                (Opcode.STATISTICS, [stats]), (Opcode.CHUNK_INDEX, chunks),
                                (Opcode.ATTACHMENT_INDEX, groups[AttachmentIndex]),
                                (Opcode.METADATA_INDEX, groups[MetadataIndex])):
            if not records:  # a summary offset must not point at an empty group
                continue
            group_start = builder.count
            for record in records:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                         group_length=builder.count - group_start))
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        # The footer CRC covers the summary and the footer fields before the CRC itself.
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start),
                         zlib.crc32(summary))
        tail = data_end + summary + _record_bytes(Footer(
            summary_start=summary_start, summary_offset_start=summary_offset_start,
            summary_crc=crc)) + _MAGIC
        _pwrite_all(self._fd, tail, committed[-1].end)
        # Cut off bytes of an interrupted, never committed write that may lie beyond the end.
        os.ftruncate(self._fd, committed[-1].end + len(tail))

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


# --------------------------------------------------------------------------- reader
@dataclass
class LogContents:
    """Everything in a log, decoded. Times are simulation times in ns (``log_time - RUN_EPOCH_NS``).

    ``messages`` holds, for every channel of the file that was asked for, its messages in time
    order (an empty list if it has none). ``truncated`` says the file ended early (writer
    killed) or was damaged, and its contents are what was complete; ``truncation_reason`` says
    what stopped the reading.
    """

    path: str
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    attachment_media_types: dict[str, str]
    topics: dict[str, str]  # topic -> schema name, for every channel in the file
    messages: dict[str, list[tuple[int, dict]]]
    truncated: bool
    truncation_reason: str = ""

    def series(self, topic: str, key: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t_s, values)`` of field ``key`` over the messages of ``topic``.

        ``t_s``: simulation time, s. ``key`` may walk nested objects with dots (``"P.0"`` indexes
        a list, ``"q.joint1"`` a dict). Values are stacked with ``np.asarray``: a list-valued
        field gives a 2-D array; nulls (NaN / inf when written) become NaN in numeric fields.
        """
        if topic not in self.messages:
            raise KeyError(f"{self.path}: no topic {topic!r} read; topics: {sorted(self.messages)}")
        msgs = self.messages[topic]
        parts = key.split(".")
        values = []
        for t_ns, msg in msgs:
            value = msg
            try:
                for part in parts:
                    value = value[int(part)] if isinstance(value, list) else value[part]
            except (KeyError, IndexError, ValueError, TypeError):
                raise KeyError(f"{self.path}: {topic} message at t = {t_ns * 1e-9:.9g} s "
                               f"has no field {key!r}") from None
            values.append(value)
        t_s = np.array([t for t, _ in msgs], dtype=np.int64) * 1e-9
        array = np.asarray(values)
        if array.dtype == object:  # nulls among numbers: make them NaN
            with contextlib.suppress(TypeError, ValueError):
                array = np.asarray(values, dtype=float)
        return t_s, array


# Everything the mcap readers raise on a damaged or truncated file: their own errors, short
# reads that reach struct.unpack, CRC mismatches (ValueError), bad UTF-8 (ValueError),
# decompressor errors (zstd's own class, RuntimeError from lz4) and summary lookups.
_DAMAGE = (McapError, struct.error, ValueError, EOFError, zstandard.ZstdError, RuntimeError, KeyError)


@dataclass
class _Raw:
    """Undecoded contents, as either reading path finds them."""

    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, Attachment] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # channel id, log_time, data
    complete: bool = False
    reason: str = ""


def _read_indexed(f, wanted: set[str] | None) -> _Raw | None:
    """Read a complete file through its summary; None if it has no usable one."""
    f.seek(0)
    reader = SeekingReader(f, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None:
        return None
    raw = _Raw(schemas=dict(summary.schemas), channels=dict(summary.channels), complete=True)
    raw.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    raw.attachments = {a.name: a for a in reader.iter_attachments()}
    # File order is time order for tsrsim logs; log_time_order=True would heap-sort every message.
    raw.messages = [(m.channel_id, m.log_time, m.data)
                    for _, _, m in reader.iter_messages(topics=wanted, log_time_order=False)]
    return raw


def _read_linear(f) -> _Raw:
    """Read records in file order until the end or the first damaged / missing record."""
    raw = _Raw()
    f.seek(0)
    try:
        for record in StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Message):
                raw.messages.append((record.channel_id, record.log_time, record.data))
            elif isinstance(record, Channel):
                raw.channels[record.id] = record
            elif isinstance(record, Schema):
                raw.schemas[record.id] = record
            elif isinstance(record, Metadata):
                raw.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                raw.attachments[record.name] = record
        raw.complete = True
    except _DAMAGE as exc:
        raw.reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return raw


def read_log(path, *, topics: Iterable[str] | None = None) -> LogContents:
    """Read the MCAP log ``path``; only the messages of ``topics`` if given (all otherwise).

    A complete file is read through its index. A file without a valid summary (writer killed)
    is read record by record: everything up to the last complete chunk is returned with
    ``truncated=True``.

    Raises:
      LogError: the file is missing, unreadable, empty, not MCAP, ends before its first complete
        message, or holds a channel whose messages are not JSON.
    """
    path = os.fspath(path)
    wanted = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        raise LogError(f"{path}: no such log file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot open log file: {exc.strerror}") from None
    with f:
        try:
            magic = f.read(len(_MAGIC))
            if not magic:
                raise LogError(f"{path}: empty file (0 bytes), not an MCAP log")
            if magic != _MAGIC:
                if _MAGIC.startswith(magic):
                    raise LogError(f"{path}: truncated inside the MCAP magic ({len(magic)} bytes)")
                raise LogError(f"{path}: not an MCAP file (starts with {magic!r}, expected {_MAGIC!r})")
            try:
                raw = _read_indexed(f, wanted)
            except (*_DAMAGE, OSError):  # OSError: seeking to a footer before the file start
                raw = None
            if raw is None:
                raw = _read_linear(f)
        except OSError as exc:
            raise LogError(f"{path}: cannot read log file: {exc}") from None
    if not raw.complete and not raw.messages:
        raise LogError(f"{path}: log ends before its first complete message (truncated or damaged: {raw.reason})")
    return _decode(path, raw, wanted)


def _decode(path: str, raw: _Raw, wanted: set[str] | None) -> LogContents:
    topics = {c.topic: (raw.schemas[c.schema_id].name if c.schema_id in raw.schemas else "")
              for c in raw.channels.values()}
    by_channel: dict[int, list[tuple[int, dict]]] = {}
    messages: dict[str, list[tuple[int, dict]]] = {}
    for channel in raw.channels.values():
        if wanted is None or channel.topic in wanted:
            if channel.message_encoding != "json":
                raise LogError(f"{path}: topic {channel.topic!r} has message encoding "
                               f"{channel.message_encoding!r}; only 'json' is supported")
            by_channel[channel.id] = messages.setdefault(channel.topic, [])
    for channel_id, log_time, data in raw.messages:
        out = by_channel.get(channel_id)
        if out is None:
            if channel_id not in raw.channels:
                raise LogError(f"{path}: message at log time {log_time} on undefined channel id {channel_id}")
            continue
        try:
            out.append((log_time - RUN_EPOCH_NS, orjson.loads(data)))
        except orjson.JSONDecodeError as exc:
            topic = raw.channels[channel_id].topic
            raise LogError(f"{path}: message on {topic!r} at log time {log_time} is not valid JSON: {exc}") from None
    for msgs in messages.values():
        msgs.sort(key=itemgetter(0))  # stable; already in order for tsrsim logs, so O(n)
    return LogContents(
        path=path, metadata=raw.metadata,
        attachments={n: a.data for n, a in raw.attachments.items()},
        attachment_media_types={n: a.media_type for n, a in raw.attachments.items()},
        topics=topics, messages=messages, truncated=not raw.complete, truncation_reason=raw.reason)
