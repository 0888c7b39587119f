"""MCAP logs of a run: written with the ``mcap`` library's Writer, read by streaming.

Times: every message is stamped with the *simulation* time ``t_ns`` (integer nanoseconds);
the MCAP ``log_time`` and ``publish_time`` are ``RUN_EPOCH_NS + t_ns`` so that Foxglove shows
a plausible date while the timeline stays the simulated one.

Encodings (docs/decisions/0201-log-encoding.md). A channel opened with ``fields`` (a template
message whose leaves are floats and float arrays) is a **protobuf** channel: its schema is a
``FileDescriptorSet`` built from the template (field names are the template's keys, so
Foxglove plots ``/dual_arm/state.q.base_x`` as before), and since every message has the same
numbers in the same places, its wire bytes have a fixed layout: a message is the template's
bytes with the numbers copied in, and a chunk's messages are encoded in one numpy pass. Other
channels (``/tf``, ``/scene``, messages with strings or booleans) are JSON (orjson).

Writing (docs/decisions/0202-log-writer.md): ``mcap.writer.Writer`` writes the header,
metadata, attachments, schemas, channels, chunks (compressed), message indexes, the summary
and the footer. Its per-message path (``add_message``, about 10 us a message) costs more than
the physics step, so messages reach it a chunk at a time: :class:`_BlockChunk` stands in for
the Writer's chunk builder (the Writer's private ``_Writer__chunk_builder``; statistics are
added to ``_Writer__statistics``; mcap 1.x, guarded by tests/test_log.py). A chunk is closed
at every simulated second (``flush_every_s``) and when it exceeds ``chunk_size`` bytes.

Crash safety: the file's bytes are written by a writer thread (a bounded queue of blocks);
``kill -9`` loses at most what was not yet in a closed chunk (the last simulated second).
While a chunk or the summary is being written, SIGINT / SIGTERM / SIGHUP are held and
delivered after it; a writer thread that stays inside one write for ``STALL_TIMEOUT_S``
after such a signal is abandoned (a hung disk cannot make Ctrl-C wait forever; the file then
holds what reached the disk). A thread that waits for the CPU is not stalled (issue 12's
test of Ctrl-C at any moment, on a loaded machine, met a 1 s wait without a write under way).

Reading (:func:`read_log`): messages are streamed chunk by chunk through the mcap reader
(through the summary; without a valid summary, record by record up to the first damaged or
missing record, ``truncated=True``); :meth:`LogReader.series` builds one field's array.
"""
from __future__ import annotations

import contextlib
import errno
import os
from itertools import chain
import queue
import signal
import struct
import threading
import time
from typing import Any, Iterable, Iterator

import numpy as np
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader, breakup_chunk
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from tsrsim.errors import LogAbandoned, LogFieldError, LogError, LogWriteError, OutputError
from tsrsim.io.closing import closing, in_closing
from tsrsim.io.foxglove import FRAME_TRANSFORMS_SCHEMA, SCENE_UPDATE_SCHEMA, frame_transforms_message
from tsrsim.io.held import signals_held

with signals_held():  # (an interrupt inside orjson's init is a segfault: tsrsim.io.held)
    import orjson

__all__ = ["Columns", "FRAME_TRANSFORMS_SCHEMA", "RUN_EPOCH_NS", "SCENE_UPDATE_SCHEMA", "LogReader", "LogWriter",
           "STALL_TIMEOUT_S", "Terminated", "install_sigterm_handler", "read_log", "sim_ns"]

RUN_EPOCH_NS: int = 1_700_000_000 * 10**9
"""Run epoch, ns since the Unix epoch (2023-11-14T22:13:20Z): ``log_time = RUN_EPOCH_NS + t_ns``."""

STALL_TIMEOUT_S = 1.0
"""After an interrupt, how long (s) the writer thread may make no progress before the log is
abandoned as it is on disk."""

_MAGIC = b"\x89MCAP0\r\n"
_LIBRARY = "tsrsim.io.log (mcap.writer)"
_ROWS = 256  # steps of a group in a chunk at most (small: the buffer stays in cache)
_HEAD = struct.Struct("<BQHIQQ")  # MCAP Message record: opcode, length, channel, sequence, log/publish time
_OPT = orjson.OPT_SERIALIZE_NUMPY
_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)


def sim_ns(t_s: float) -> int:
    """Simulation time ``t_s`` (s) as integer nanoseconds, rounded to the nearest ns."""
    return int(round(t_s * 1e9))


# --------------------------------------------------------------------------- signals
#: Signals a LogWriter held during its close and dropped there (the file completed instead):
#: the command line still ends such a command as interrupted (exit 130).
DROPPED_SIGNALS: list[int] = []


class Terminated(SystemExit):
    """SIGTERM or SIGHUP turned into an exception by :func:`install_sigterm_handler`.

    A ``SystemExit`` with code 128 + the signal: ``except Exception`` does not swallow it,
    ``finally`` / ``with`` blocks run (so logs get closed).
    """

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(128 + int(signum))


@contextlib.contextmanager
def install_sigterm_handler() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP raise :class:`Terminated` in the main thread.

    Python's default action for them kills the process without running ``finally`` blocks, so
    a log would be left unfinished. The previous handlers are restored on exit. Call from the
    main thread only (a restriction of :func:`signal.signal`).
    """

    def _raise(signum, frame):
        raise Terminated(signum)

    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            previous[sig] = signal.signal(sig, _raise)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def _call_previous(handler, signum, frame) -> None:
    if callable(handler):
        handler(signum, frame)
    elif handler != signal.SIG_IGN:  # SIG_DFL: what that signal's default does, as an exception
        raise KeyboardInterrupt if signum == signal.SIGINT else Terminated(signum)


# --------------------------------------------------------------------------- protobuf layout
def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


class _NotFixed(TypeError):
    """A message that is not floats and float arrays (it goes to a JSON channel)."""


def _float_array(v) -> np.ndarray | None:
    if isinstance(v, np.ndarray):
        return v if v.ndim == 1 and v.dtype.kind == "f" else None
    if isinstance(v, (list, tuple)) and all(type(x) is float for x in v):
        return np.asarray(v, dtype=float)
    return None


class _Layout:
    """The fixed protobuf wire layout of a template message: a ``FileDescriptorSet`` schema,
    the payload bytes with every number zero, and the runs of numbers (payload offset, count,
    key path) in template order; a message's numbers in that order are its *row*."""

    def __init__(self, schema_name: str, template: dict):
        from google.protobuf import descriptor_pb2 as pb

        package, _, name = schema_name.rpartition(".")
        fdp = pb.FileDescriptorProto(name=f"{schema_name}.proto", package=package, syntax="proto3")
        desc = fdp.message_type.add(name=name)
        self.runs: list[tuple[int, int, tuple[str, ...], bool]] = []  # offset, count, path, scalar
        self.payload = bytes(self._build(template, desc, f".{schema_name}", (), 0, pb))
        self.schema = pb.FileDescriptorSet(file=[fdp]).SerializeToString()
        self.n = sum(r[1] for r in self.runs)
        self.cols = []  # (path, first column, count, scalar) per run
        c = 0
        for _, n, path, scalar in self.runs:
            self.cols.append((path, c, n, scalar))
            c += n
        self.record_len = _HEAD.size + len(self.payload)

    def record_template(self, channel_id: int) -> np.ndarray:
        """The record of this channel with every number zero (uint8)."""
        return np.frombuffer(_HEAD.pack(Opcode.MESSAGE, self.record_len - 9, channel_id, 0, 0, 0) + self.payload,
                             dtype=np.uint8)

    def _build(self, obj: dict, desc, type_name: str, prefix: tuple, base: int, pb) -> bytearray:
        F = pb.FieldDescriptorProto
        out = bytearray()
        if not isinstance(obj, dict) or not obj:
            raise _NotFixed("not a non-empty dict")
        for number, (key, value) in enumerate(obj.items(), 1):
            if not (isinstance(key, str) and key.isidentifier() and key.isascii()):
                raise _NotFixed(f"key {key!r} is not an identifier")
            path = prefix + (key,)
            if isinstance(value, dict):
                nested = desc.nested_type.add(name=f"{key}_msg")
                desc.field.add(name=key, number=number, type=F.TYPE_MESSAGE, label=F.LABEL_OPTIONAL,
                               type_name=f"{type_name}.{key}_msg")
                head = bytearray(_varint(number << 3 | 2))
                # The nested bytes' offsets depend on the length prefix: build, then place.
                start = len(self.runs)
                sub = self._build(value, nested, f"{type_name}.{key}_msg", path, 0, pb)
                head += _varint(len(sub))
                shift = base + len(out) + len(head)
                self.runs[start:] = [(off + shift, n, p, sc) for off, n, p, sc in self.runs[start:]]
                out += head + sub
            elif type(value) is float or isinstance(value, np.floating):
                desc.field.add(name=key, number=number, type=F.TYPE_DOUBLE, label=F.LABEL_OPTIONAL)
                out += _varint(number << 3 | 1)
                self.runs.append((base + len(out), 1, path, True))
                out += bytes(8)
            else:
                arr = _float_array(value)
                if arr is None:
                    raise _NotFixed(f"{'.'.join(path)} is {type(value).__name__}, not a float or float array")
                desc.field.add(name=key, number=number, type=F.TYPE_DOUBLE, label=F.LABEL_REPEATED)
                out += _varint(number << 3 | 2) + _varint(8 * arr.size)
                self.runs.append((base + len(out), arr.size, path, False))
                out += bytes(8 * arr.size)
        return out

    def flatten(self, message: dict, out: np.ndarray) -> None:
        """The numbers of ``message`` (shaped as the template) into ``out`` (row order)."""
        for path, c, n, scalar in self.cols:
            v = message
            for k in path:
                v = v[k]
            if scalar:
                out[c] = v
            else:
                out[c:c + n] = v


# --------------------------------------------------------------------------- writer
def _write(f, data) -> None:
    """Write all of ``data`` to the raw file ``f`` (the writer thread's one system call site)."""
    view = memoryview(data)
    while view:
        view = view[f.write(view):]


class _Stalled(Exception):
    """The writer thread was inside one write for STALL_TIMEOUT_S after an interrupt."""


def _lock_file(fd: int) -> None:
    """An exclusive lock of the open file ``fd``, without waiting (OSError where another open
    file holds it): ``flock`` where there is ``fcntl`` (Linux, macOS), else ``msvcrt``'s lock of
    its first byte (Windows). Either ends when the file is closed or the process ends."""
    try:
        import fcntl
    except ImportError:
        import msvcrt

        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        return
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


def _head(fd: int, n: int) -> bytes:
    """The first ``n`` bytes of the open file ``fd`` (empty where they cannot be read: Windows'
    locks keep other processes from reading the locked byte)."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        return os.read(fd, n)
    except OSError:
        return b""


class _Output:
    """The file a LogWriter writes (docs/decisions/0301-output-files.md): the bytes go to
    ``<target>.partial`` beside the target, renamed over it by :meth:`commit` once complete
    (a previous log survives until then; a killed run leaves the partial file, readable);
    ``<target>.lock`` is held (:func:`_lock_file`) meanwhile and names the run, so that a second run
    on the same target is refused at start. Symbolic links are not followed for writing."""

    def __init__(self, target: str):
        from tsrsim.paths import LOCK_SUFFIX, PARTIAL_SUFFIX, check_output_target

        check_output_target(target)
        self.target, self.partial, self.lock_path = target, target + PARTIAL_SUFFIX, target + LOCK_SUFFIX
        self._lock_fd = self._lock()
        try:
            self.replaced_partial = os.path.lexists(self.partial)
            if self.replaced_partial:  # left by a run that did not finish; we hold the lock
                os.unlink(self.partial)
            fd = os.open(self.partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
                         | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as exc:
            self.release()
            raise OutputError(f"{self.target}: cannot write the log: {exc.strerror}") from None
        self.file = os.fdopen(fd, "wb", buffering=0)
        if self.replaced_partial:
            import warnings

            warnings.warn(f"{self.partial}: replaced the partial log an earlier run on this file left "
                          f"(it did not finish)", stacklevel=3)

    def _lock(self) -> int:
        import sys

        for _ in range(10):
            try:
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
                             | getattr(os, "O_CLOEXEC", 0), 0o644)
            except OSError as exc:
                raise OutputError(f"{self.target}: cannot write the log: {exc.strerror}") from None
            try:
                _lock_file(fd)
            except OSError:
                holder = _head(fd, 300).decode("utf-8", "replace").strip() or "another run"
                os.close(fd)
                raise OutputError(f"{self.target}: is being written by another run ({holder}); wait for "
                                  f"it to end or give another --out") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.lock_path).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the holder removed the file between our open and our lock: again
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            command = " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))[:200]
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, f"pid {os.getpid()}: {command}\n".encode())
            return fd
        raise OutputError(f"{self.target}: cannot lock {self.lock_path} (it keeps being replaced)")

    def commit(self) -> None:
        """The complete log replaces the target (atomically)."""
        os.replace(self.partial, self.target)

    def release(self) -> None:
        if self._lock_fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.lock_path)
            os.close(self._lock_fd)
            self._lock_fd = None


_DISK_FULL = {getattr(errno, n) for n in ("ENOSPC", "EDQUOT") if hasattr(errno, n)}


class _Sink:
    """The stream the mcap Writer writes to: bytes are buffered here and handed, one block per
    :meth:`flush`, to a writer thread through a bounded queue (back-pressure)."""

    def __init__(self, path, give_up, max_blocks: int = 64):
        # a path, or an open raw file (an _Output's); a bad path fails here, in the caller
        self._file = path if hasattr(path, "write") else open(path, "wb", buffering=0)
        self.name = str(getattr(path, "name", "log")) if hasattr(path, "write") else os.fspath(path)
        self._buf = bytearray()
        self._pos = 0
        self._queue: queue.Queue = queue.Queue(max_blocks)
        self.error: BaseException | None = None
        self.writing_since: float | None = None  # monotonic time the thread entered its current write
        self._give_up = give_up
        self._thread = threading.Thread(target=self._run, name="tsrsim-log-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while (block := self._queue.get()) is not None:
                self.writing_since = time.monotonic()
                _write(self._file, block)
                self.writing_since = None
        except BaseException as exc:  # noqa: BLE001 - reported to the simulation's thread
            self.error = exc
        finally:
            with contextlib.suppress(OSError):
                self._file.close()

    def write(self, data) -> int:
        self._buf += data
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def _check(self) -> None:
        if self.error is not None:
            if isinstance(self.error, OSError) and self.error.errno in _DISK_FULL:
                raise LogWriteError(f"{self.name}: disk full: the log holds every chunk that fitted "
                                    f"(readable as it is)")
            raise LogWriteError(f"{self.name}: writing the log failed: {self.error}")

    def flush(self) -> None:
        self._check()
        if not self._buf:
            return
        block, self._buf = bytes(self._buf), bytearray()
        self._put(block)

    def _put(self, item) -> None:
        while True:
            self._check()
            try:
                self._queue.put(item, timeout=0.05)
                return
            except queue.Full:
                if self._give_up():
                    while self._queue.full():
                        if self._stalled():
                            raise _Stalled from None
                        time.sleep(0.01)

    def _stalled(self) -> bool:
        """The writer thread has been inside one write for STALL_TIMEOUT_S (a disk that does not
        return; a thread that waits for the CPU on a loaded machine is not stalled)."""
        since = self.writing_since
        return since is not None and time.monotonic() - since > STALL_TIMEOUT_S

    def close(self) -> None:
        """Hand over what is buffered and end the thread; wait until the file is closed."""
        self.flush()
        self._put(None)
        while self._thread.is_alive():
            self._thread.join(0.05)
            if self._give_up() and self._stalled():
                raise _Stalled
        self._check()


class _Index:
    """A MessageIndex record of one channel in a chunk, packed at once (duck-types mcap's)."""

    def __init__(self, channel_id: int, pairs: np.ndarray):
        self.channel_id, self.pairs = channel_id, pairs

    def write(self, builder) -> None:
        builder.start_record(Opcode.MESSAGE_INDEX)
        builder.write2(self.channel_id)
        builder.write4(self.pairs.nbytes)
        builder.write(self.pairs.tobytes())
        builder.finish_record()


class _BlockChunk:
    """Stands in for mcap's ChunkBuilder: the Writer registers schemas and channels into it,
    and :meth:`LogWriter._flush_chunk` loads a whole chunk's message records at once."""

    def __init__(self) -> None:
        from mcap.data_stream import RecordBuilder

        self._records = RecordBuilder()  # schema / channel records of the open chunk
        self._data = b""
        self.message_indices: dict[int, _Index] = {}
        self.message_start_time = self.message_end_time = 0
        self.num_messages = 0

    @property
    def count(self) -> int:
        return self._records.count + len(self._data)

    #: Where schema and channel records go: the file's data section outside chunks (the
    #: Writer's own record builder, set by LogWriter), so that a damaged chunk cannot take the
    #: channel definitions of a log without a summary with it (docs/decisions/0308).
    outside = None

    def add_schema(self, schema: Schema) -> None:
        schema.write(self._records if self.outside is None else self.outside)

    def add_channel(self, channel: Channel) -> None:
        channel.write(self._records if self.outside is None else self.outside)

    def add_message(self, message: Message) -> None:  # pragma: no cover - guarded
        raise RuntimeError("LogWriter writes messages a chunk at a time (LogWriter.write)")

    def load(self, data: bytes, offsets: np.ndarray, log_times: np.ndarray, channels: np.ndarray) -> int:
        """The chunk's message records (``data``; record offsets in it, log times, channels).
        Returns the byte offset of the records in the chunk (after schemas and channels)."""
        base = self._records.count
        self._data = data
        self.num_messages = len(offsets)
        self.message_start_time, self.message_end_time = int(log_times.min()), int(log_times.max())
        self.message_indices = {}
        order = np.argsort(channels, kind="stable")  # per channel, in file order
        pairs = np.empty((len(order), 2), dtype="<u8")
        pairs[:, 0], pairs[:, 1] = log_times[order], base + offsets[order]
        ids, first = np.unique(channels[order], return_index=True)
        bounds = [*first.tolist(), len(order)]
        for i, c in enumerate(ids.tolist()):
            self.message_indices[c] = _Index(c, pairs[bounds[i]:bounds[i + 1]])
        return base

    def end(self) -> bytes:
        return self._records.end() + self._data

    def reset(self) -> None:
        self._records.end()
        self._data = b""
        self.message_indices = {}
        self.message_start_time = self.message_end_time = 0
        self.num_messages = 0


class _Channel:
    """A registered channel and its messages not yet in a chunk."""

    def __init__(self, channel_id: int, layout: _Layout | None):
        self.id, self.layout = channel_id, layout
        self.seq = 1  # the next message's sequence number
        self.group = None
        if layout is not None:
            self.scratch = np.empty(layout.n)
            self.template = layout.record_template(channel_id)
            self.group_id = None
        else:
            self.json: list[tuple[int, bytes]] = []


class _Group:
    """Protobuf channels written together (LogWriter.group): one row buffer for all."""

    def __init__(self, channels: list):
        self.channels = channels
        width = sum(ch.layout.n for ch in channels)
        self.rows = np.empty((_ROWS, width), dtype="<f8")
        self.t_ns = np.empty(_ROWS, dtype=np.int64)
        self.k = 0
        self.template = np.concatenate([ch.template for ch in channels])
        starts = [int(x) for x in np.cumsum([0] + [ch.layout.record_len for ch in channels])[:-1]]
        # A row's numbers and their places in the records, as two structured dtypes of the same
        # fields (one per number): one assignment copies them all.
        offsets = [s0 + _HEAD.size + off + 8 * i for s0, ch in zip(starts, channels)
                   for off, count, _, _ in ch.layout.runs for i in range(count)]
        names = [f"n{i}" for i in range(width)]
        self._in_records = np.dtype({"names": names, "formats": ["<f8"] * width, "offsets": offsets,
                                     "itemsize": self.template.size})
        self._in_row = np.dtype({"names": names, "formats": ["<f8"] * width, "offsets": [8 * i for i in range(width)],
                                 "itemsize": 8 * width})
        self.seq_pos = [s0 + 11 for s0 in starts]  # each record's sequence number (u32)
        self.time_pos = [p for s0 in starts for p in (s0 + 15, s0 + 23)]  # log and publish times (u64)
        self.lengths = np.array([ch.layout.record_len for ch in channels], dtype=np.int64)
        self.ids = np.array([ch.id for ch in channels], dtype=np.int64)
        self.row_bytes = int(self.lengths.sum())

    def records(self) -> bytes:
        """The MCAP Message records of the group's pending rows, step after step: per row the
        group's record template with, little-endian, the log and publish times
        ``RUN_EPOCH_NS + t_ns``, each record's sequence number and the row's numbers."""
        n = self.k
        out = np.empty((n, self.template.size), dtype=np.uint8)
        out[:] = self.template
        if self.rows.shape[1]:
            out.view(self._in_records)[:, 0] = self.rows[:n].view(self._in_row)[:, 0]
        times = (RUN_EPOCH_NS + self.t_ns[:n]).astype("<u8").view(np.uint8).reshape(n, 8)
        for p in self.time_pos:
            out[:, p:p + 8] = times
        steps = np.arange(n, dtype=np.int64)
        for p, ch in zip(self.seq_pos, self.channels):
            out[:, p:p + 4] = ((ch.seq + steps) & 0xFFFFFFFF).astype("<u4").view(np.uint8).reshape(n, 4)
            ch.seq += n
        return out.tobytes()


class LogWriter:
    """Writes one MCAP log (see the module docstring).

    Args:
      path: output file: written as ``<path>.partial`` and renamed to ``path`` by :meth:`close`
        (a previous file survives until then); ``<path>.lock`` refuses a second writer
        (:class:`~tsrsim.errors.OutputError`).
      chunk_size: uncompressed bytes above which the open chunk is closed.
      compression: ``"lz4"`` (default: measured cheaper than zstd for these records,
        docs/decisions/0202-log-writer.md), ``"zstd"`` or ``""``.
      flush_every_s: simulation seconds between chunk closes (``kill -9`` loses at most this
        much simulated time); simulation time, so identical runs give identical files.

    ``channel()`` returns a channel id; ``write(id, t_ns, message)`` and, for a channel with
    ``fields``, ``write_row(id, t_ns, numbers)`` add a message (times non-decreasing).
    """

    def __init__(self, path, *, chunk_size: int = 1024 * 1024, compression: str = "lz4",
                 flush_every_s: float = 1.0, profile: str = "tsrsim"):
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
        if compression not in comp:
            raise ValueError(f"compression must be 'zstd', 'lz4' or '', got {compression!r}")
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0 bytes, got {chunk_size}")
        if not flush_every_s > 0:
            raise ValueError(f"flush_every_s must be > 0 s, got {flush_every_s}")
        self.path = os.fspath(path)
        self._pending_signal = None
        self._signalled = False
        # Signals are held from before the file exists until the end of the caller's first
        # block (its header, inside the caller's try/close): an interrupt while the file is
        # created can neither leave a file that is not a log nor lose the writer on its way
        # to the caller (docs/decisions/0306-interrupts-while-a-log-is-created.md).
        self._critical = self._starting = True
        self._abandoned = False
        self._closed = False
        self._output = self._sink = None
        self._previous_handlers = {}
        try:
            if threading.current_thread() is threading.main_thread():
                for sig in _SIGNALS:  # (a signal the process ignores stays ignored: nohup, `cmd &`)
                    if signal.getsignal(sig) != signal.SIG_IGN:
                        self._previous_handlers[sig] = signal.signal(sig, self._on_signal)
            self._output = _Output(self.path)
            self._sink = _Sink(self._output.file, lambda: self._signalled)
            self._sink.name = self._output.partial
            self._create(compression, comp, chunk_size, flush_every_s, profile)
        except BaseException:
            self._discard()
            raise

    def _discard(self) -> None:
        """Creation failed: no file is left (what was written is a header at most), the lock
        released, the handlers put back. A held signal is dropped: the exception goes on."""
        self._closed = True
        try:
            if self._sink is not None:
                with contextlib.suppress(Exception, _Stalled):
                    self._sink._buf = bytearray()
                    self._sink.close()
            if self._output is not None:
                with contextlib.suppress(OSError):
                    self._output.file.close()
                with contextlib.suppress(OSError):
                    os.unlink(self._output.partial)
                self._output.release()
        finally:
            self._restore_handlers()
            self._pending_signal = None

    def _create(self, compression, comp, chunk_size, flush_every_s, profile) -> None:
        self._writer = Writer(self._sink, chunk_size=2**62, compression=comp[compression])
        self._chunk = _BlockChunk()
        self._writer._Writer__chunk_builder = self._chunk  # see the module docstring
        self._chunk.outside = self._writer._Writer__record_builder
        self._stats = self._writer._Writer__statistics
        self._writer.start(profile=profile, library=_LIBRARY)
        self._sink.flush()
        self._channels: dict[int, _Channel] = {}
        self._groups: list[_Group] = []
        self._topics: dict[str, int] = {}
        self._schemas: dict[tuple, int] = {}
        self._chunk_size = chunk_size
        self._period_ns = sim_ns(flush_every_s)
        self._next_flush_ns = self._period_ns
        self._pending_bytes = 0
        self._t_last_ns = 0
        self._t_flushed_ns = 0  # the latest message time in a closed chunk
        self.messages_written = 0
        self.metadata: dict[str, dict[str, str]] = {}  # the metadata records written, by name
        self._taps: list[tuple[Any, set[str] | None]] = []

    # ---------------------------------------------------------------- signals
    def _on_signal(self, signum, frame) -> None:
        self._signalled = True
        if self._critical or (not self._closed and in_closing(frame)):
            if self._pending_signal is None:
                self._pending_signal = signum
            return
        _call_previous(self._previous_handlers.get(signum), signum, frame)

    @contextlib.contextmanager
    def _held_signals(self, deliver: bool = True):
        """SIGINT / SIGTERM / SIGHUP wait until the block's end; then their handler runs unless
        ``deliver`` is False (dropped). A writer stalled after a signal abandons the log.
        Nested blocks are part of the outermost one."""
        if self._critical and not self._starting:
            yield
            return
        self._starting = False  # (the first block: it ends the hold of the creation)
        self._critical = True
        try:
            yield
        except _Stalled:
            self._abandon()
        finally:
            self._critical = False
        signum, self._pending_signal = self._pending_signal, None
        if signum is not None and deliver:
            _call_previous(self._previous_handlers.get(signum), signum, None)
        elif signum is not None:
            DROPPED_SIGNALS.append(signum)

    def _restore_handlers(self) -> None:
        for sig, handler in self._previous_handlers.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        self._previous_handlers = {}

    def _abandon(self) -> None:
        self._abandoned = self._closed = True
        self._next_flush_ns = -1
        handlers = dict(self._previous_handlers)
        self._restore_handlers()
        self._previous_handlers = handlers  # to deliver the held signal with

    # ---------------------------------------------------------------- records outside chunks
    def _check_open(self) -> None:
        if self._closed:
            self._closed_error()

    def _closed_error(self):
        if self._abandoned:  # (the disk stalled after a signal whose handler did not end the run)
            raise LogAbandoned(f"{self._output.partial}: the disk stopped accepting writes; the log could not "
                               f"be completed (what reached the disk is in this file; {self.path} is unchanged)")
        raise ValueError(f"{self.path}: LogWriter is closed")

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record ``name`` (string keys and values), written to the file at once."""
        self._check_open()
        bad = [k for k, v in data.items() if not (isinstance(k, str) and isinstance(v, str))]
        if bad:
            raise TypeError(f"metadata {name!r}: keys and values must be str; not so for {bad[0]!r}")
        with self._held_signals():
            self._writer.add_metadata(name, dict(data))
            self._sink.flush()
        self.metadata[name] = dict(data)

    def add_attachment(self, name: str, data: bytes, media_type: str, t_ns: int = 0) -> None:
        """Attachment ``name`` (bytes, MIME ``media_type``) stamped at simulation time ``t_ns``."""
        self._check_open()
        with self._held_signals():
            self._writer.add_attachment(RUN_EPOCH_NS + t_ns, RUN_EPOCH_NS + t_ns, name, media_type, bytes(data))
            self._sink.flush()

    def channel(self, topic: str, schema_name: str, schema: dict, *, fields: dict | None = None) -> int:
        """Channel id of ``topic``, registering it once.

        ``schema``: the JSON schema of the messages (a JSON channel). ``fields``: a template
        message of floats, float arrays and dicts of them (e.g. the first message): then the
        channel is protobuf with that fixed layout (``schema`` documents it); a template that
        is not such falls back to JSON.
        """
        self._check_open()
        if topic in self._topics:
            return self._topics[topic]
        layout = None
        if fields is not None:
            try:
                layout = _Layout(schema_name, fields)
            except _NotFixed:
                layout = None
        if layout is not None:
            key = ("protobuf", schema_name, layout.schema)
        else:
            key = ("jsonschema", schema_name, orjson.dumps(schema, option=orjson.OPT_SORT_KEYS))
        with self._held_signals():
            schema_id = self._schemas.get(key)
            if schema_id is None:
                schema_id = self._schemas[key] = self._writer.register_schema(schema_name, key[0], key[2])
            cid = self._writer.register_channel(topic, "protobuf" if layout else "json", schema_id)
            ch = self._channels[cid] = _Channel(cid, layout)
            self._topics[topic] = cid
            if layout is not None:
                ch.group = _Group([ch])
                ch.group_id = len(self._groups)
                self._groups.append(ch.group)
        return cid

    def controller_row(self, channel_id: int, controller, first: dict):
        """A function ``f(t_ns)`` that logs the controller's state on protobuf channel
        ``channel_id`` (template ``{**first, "t"}``) through ``controller.log_into(out)`` (its
        logged values flattened in key order, without a dict), or None where the controller
        has no ``log_into``, the channel is JSON, or ``log_into`` does not write the numbers of
        ``first`` (e.g. a subclass that logs other ``log_keys`` than the class it inherits
        log_into from): then the caller logs the state's dicts."""
        ch = self._channels[channel_id]
        log_into = getattr(controller, "log_into", None)
        if log_into is None or ch.layout is None:
            return None
        row = np.zeros(ch.layout.n)
        expected = np.zeros(ch.layout.n)
        ch.layout.flatten({**first, "t": 0.0}, expected)
        try:
            log_into(row[:-1])
        except (ValueError, IndexError, TypeError):
            return None
        if not np.array_equal(row, expected, equal_nan=True):
            return None
        head, write_row = row[:-1], self.write_row

        def write(t_ns: int) -> None:
            log_into(head)
            row[-1] = t_ns * 1e-9
            write_row(channel_id, t_ns, row)

        return write

    def group(self, channel_ids: list[int]) -> int:
        """A group of protobuf channels written together, one message each per
        :meth:`write_group` call (one row: their rows one after the other); their messages are
        interleaved step by step in the file. Returns the group id."""
        chans = [self._channels[c] for c in channel_ids]
        if any(ch.layout is None or len(ch.group.channels) > 1 or ch.group.k for ch in chans):
            raise ValueError("group: protobuf channels with no messages yet, in no other group")
        for ch in chans:  # their own groups go
            self._groups[self._groups.index(ch.group)] = None
        g = _Group(chans)
        for ch in chans:
            ch.group, ch.group_id = g, None  # (write_row on it: an error)
        self._groups.append(g)
        return len(self._groups) - 1

    def write_group(self, group_id: int, t_ns: int, row) -> None:
        """One message on each channel of group ``group_id`` at ``t_ns``: ``row`` holds their
        numbers (each channel's in its template order), channel after channel."""
        if t_ns >= self._next_flush_ns:
            self._before(t_ns)
        g = self._groups[group_id]
        k = g.k
        g.rows[k] = row  # (a TypeError here: group_id is not a group of this writer)
        g.t_ns[k] = t_ns
        g.k = k + 1  # the commit: the step's messages are in, or not at all
        self._pending_bytes += g.row_bytes
        if k + 1 == _ROWS or self._pending_bytes > self._chunk_size:
            self._flush_chunk()

    def tap(self, fn, topics: Iterable[str] | None = None) -> None:
        """Call ``fn(batches)`` with every chunk's messages as it is closed: ``batches`` maps
        each topic of ``topics`` (None: all) with messages in the chunk to its
        :class:`Columns` (the arrays are valid during the call only). The reader's
        :meth:`LogReader.batches` gives the same batches from the file."""
        self._taps.append((fn, None if topics is None else set(topics)))

    def _tap_batches(self, wanted: set[str] | None) -> dict[str, Columns]:
        out: dict[str, Columns] = {}
        topic_of = {cid: topic for topic, cid in self._topics.items()}
        for g in self._groups:
            if g is None or not g.k:
                continue
            n, c0 = g.k, 0
            for ch in g.channels:
                topic, w = topic_of[ch.id], ch.layout.n
                if wanted is None or topic in wanted:
                    rows = g.rows[:n, c0:c0 + w]
                    out[topic] = Columns(topic, g.t_ns[:n], {
                        ".".join(path): rows[:, c] if scalar else rows[:, c:c + k]
                        for path, c, k, scalar in ch.layout.cols})
                c0 += w
        for ch in self._channels.values():
            if ch.layout is None and ch.json:
                topic = topic_of[ch.id]
                if wanted is None or topic in wanted:
                    t_ns = np.fromiter((t for t, _ in ch.json), dtype=np.int64, count=len(ch.json))
                    out[topic] = Columns(topic, t_ns, message_columns([orjson.loads(d) for _, d in ch.json]))
        return out

    def is_fixed(self, channel_id: int) -> bool:
        """Whether the channel takes :meth:`write_row` (a protobuf channel)."""
        return self._channels[channel_id].layout is not None

    # ---------------------------------------------------------------- messages
    def _before(self, t_ns: int) -> None:
        """The checks of a message at ``t_ns``; closes the chunk at a flush time."""
        if self._closed:
            self._closed_error()
        if t_ns < self._t_last_ns:
            raise ValueError(f"t_ns must be >= 0 and non-decreasing: {t_ns} after {self._t_last_ns}")
        if t_ns >= self._next_flush_ns or self._pending_bytes > self._chunk_size:
            self._flush_chunk()
            if t_ns >= self._next_flush_ns:
                self._next_flush_ns = (t_ns // self._period_ns + 1) * self._period_ns
        self._t_last_ns = t_ns

    def write_row(self, channel_id: int, t_ns: int, values) -> None:
        """A message of a protobuf channel given as its numbers in the template's order.

        The per-step path: a row copy. Times are checked when the chunk is closed (and by
        :meth:`write`)."""
        self.write_group(self._channels[channel_id].group_id, t_ns, values)

    def write(self, channel_id: int, t_ns: int, message: dict) -> None:
        """Append ``message`` at simulation time ``t_ns`` (int ns, >= 0, non-decreasing).

        JSON channels: orjson (numpy arrays and scalars allowed; NaN and inf written as null).
        Protobuf channels: the message must have the template's keys and sizes."""
        ch = self._channels.get(channel_id)
        if ch is None:
            self._check_open()
            raise ValueError(f"unknown channel id {channel_id}; register it with channel() first")
        if ch.layout is not None:
            try:
                ch.layout.flatten(message, ch.scratch)
            except (KeyError, IndexError, TypeError, ValueError) as exc:
                raise ValueError(f"message on channel {channel_id} at t_ns={t_ns} does not fit its "
                                 f"fixed layout: {exc!r}") from None
            self.write_row(channel_id, t_ns, ch.scratch)
            return
        try:
            data = orjson.dumps(message, _default, _OPT)
        except TypeError as exc:
            raise TypeError(f"message on channel {channel_id} at t_ns={t_ns} is not JSON serialisable: {exc}") from None
        self._before(t_ns)
        ch.json.append((t_ns, data))
        self._pending_bytes += len(data) + _HEAD.size

    def write_frame_transforms(self, channel_id: int, t_ns: int, transforms) -> None:
        """A ``foxglove.FrameTransforms`` message at ``t_ns`` (see
        :func:`tsrsim.io.foxglove.frame_transforms_message`)."""
        self.write(channel_id, t_ns, frame_transforms_message(RUN_EPOCH_NS + t_ns, transforms))

    # ---------------------------------------------------------------- chunks
    def _assemble(self):
        """Every pending message's record, in time order (ties: channel order): the chunk's
        bytes, record offsets, log times, channel ids."""
        blocks, times, lengths, chans = [], [], [], []
        for g in self._groups:
            if g is None or not g.k:
                continue
            n, m = g.k, len(g.channels)
            times.append(np.repeat(g.t_ns[:n], m))
            blocks.append(g.records())  # step after step: each row holds one step's records
            lengths.append(np.tile(g.lengths, n))
            chans.append(np.tile(g.ids, n))
        for ch in self._channels.values():
            if ch.layout is None:
                if not ch.json:
                    continue
                n = len(ch.json)
                parts = []
                for i, (t, data) in enumerate(ch.json):
                    lt = RUN_EPOCH_NS + t
                    parts.append(_HEAD.pack(Opcode.MESSAGE, len(data) + 22, ch.id, (ch.seq + i) & 0xFFFFFFFF, lt, lt))
                    parts.append(data)
                blocks.append(b"".join(parts))
                times.append(np.fromiter((t for t, _ in ch.json), dtype=np.int64, count=n))
                lengths.append(np.fromiter((len(d) + _HEAD.size for _, d in ch.json), dtype=np.int64, count=n))
                ch.seq += n
                chans.append(np.full(n, ch.id, dtype=np.int64))
        if not blocks:
            return None
        t = np.concatenate(times)
        if any(np.any(x[1:] < x[:-1]) for x in times):
            raise ValueError(f"{self.path}: message times must be non-decreasing")
        if t.size and t.min() < self._t_flushed_ns:
            raise ValueError(f"{self.path}: a message at t_ns={int(t.min())} after one at {self._t_flushed_ns}")
        self._t_flushed_ns = int(t.max())
        ln = np.concatenate(lengths)
        chan = np.concatenate(chans)
        # Channel after channel, each in time order (MCAP orders chunks, not the messages in a
        # chunk: readers that want log-time order merge them; per topic, file order is time order).
        data = b"".join(blocks)
        starts = np.cumsum(ln) - ln
        return data, starts, RUN_EPOCH_NS + t, chan

    def _clear_pending(self) -> None:
        for g in self._groups:
            if g is not None:
                g.k = 0
        for ch in self._channels.values():
            if ch.layout is None:
                ch.json = []
        self._pending_bytes = 0

    def _flush_chunk(self) -> None:
        """Close the open chunk: its records go through the mcap Writer to the writer thread."""
        with self._held_signals():
            built = self._assemble()
            if built is None:
                return
            data, offsets, log_times, chans = built
            self._chunk.load(data, offsets, log_times, chans)
            for fn, wanted in self._taps:
                fn(self._tap_batches(wanted))
            self._clear_pending()
            st = self._stats
            if st.message_count == 0:
                st.message_start_time = int(log_times[0])
            st.message_start_time = min(st.message_start_time, int(log_times.min()))
            st.message_end_time = max(st.message_end_time, int(log_times.max()))
            ids, counts = np.unique(chans, return_counts=True)
            for c, n in zip(ids.tolist(), counts.tolist()):
                st.channel_message_counts[c] += n
            st.message_count += len(offsets)
            self.messages_written = st.message_count
            self._writer.flush()  # the Writer compresses and writes the chunk and its indexes

    def flush(self) -> None:
        """Close the open chunk now (what was written so far survives a crash)."""
        self._check_open()
        self._flush_chunk()

    @closing
    def close(self) -> None:
        """Write the last chunk, the summary and the footer; wait for the writer thread.
        Idempotent. Signals during the close (from its first instruction) are held and
        dropped (the file completes), unless the writer stalls (see the module docstring)."""
        if self._closed:
            return
        if self._previous_handlers:  # (main thread) the handlers may have changed since __init__
            for sig in _SIGNALS:     # (a caller's context ended): hold the signals here again,
                current = signal.getsignal(sig)  # and put back what is current afterwards
                if current not in (self._on_signal, signal.SIG_IGN):
                    self._previous_handlers[sig] = current
                    signal.signal(sig, self._on_signal)
        try:
            with self._held_signals(deliver=False):
                self._flush_chunk()
                self._writer.finish()
                self._sink.close()
                self._output.commit()  # complete: it replaces the target (not after a stall)
                self._output.release()
        finally:
            self._closed = True
            self._next_flush_ns = -1
            self._output.release()
            self._restore_handlers()

    @property
    def partial_path(self) -> str:
        """Where the log is while it is written (and stays if the run did not complete it)."""
        return self._output.partial

    @property
    def abandoned(self) -> bool:
        """The writer stalled after an interrupt and the log was left as it is on disk."""
        return self._abandoned

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def _default(obj):
    if isinstance(obj, (np.ndarray, np.generic)):
        return obj.tolist()
    raise TypeError(f"type {type(obj).__name__} is not JSON serialisable")


# --------------------------------------------------------------------------- batches
class Columns:
    """One topic's messages of one chunk as arrays (what :meth:`LogWriter.tap` and
    :meth:`LogReader.batches` give).

    ``t_ns``: the messages' simulation times (int64 ns). ``cols``: one array per leaf field,
    named by its dotted path (``"u.tau_a1"``, ``"P"``); a list field is a 2-D array (one row
    per message), booleans and strings keep their dtype, JSON nulls among numbers are NaN.
    ``columns["P.1"]`` indexes a list field's column.
    """

    __slots__ = ("topic", "t_ns", "cols")

    def __init__(self, topic: str, t_ns: np.ndarray, cols: dict[str, np.ndarray]):
        self.topic, self.t_ns, self.cols = topic, t_ns, cols

    def __len__(self) -> int:
        return len(self.t_ns)

    def __contains__(self, key: str) -> bool:
        try:
            self[key]
        except KeyError:
            return False
        return True

    def __getitem__(self, key: str) -> np.ndarray:
        """The field's values (numbers, booleans or text of every message); a field that is
        not there, or mixed values, a :class:`LogFieldError` naming the message and the value."""
        v = self.cols.get(key)
        if v is None:
            head, _, idx = key.rpartition(".")
            a = self.cols.get(head)
            if a is not None and idx.isdigit() and a.ndim == 2 and int(idx) < a.shape[1]:
                v = a[:, int(idx)]
        if v is None:
            t = f"{self.t_ns[0] / 1e9:.9g}" if len(self.t_ns) else "?"
            raise LogFieldError(f"channel {self.topic} message at t={t} s: field {key!r} expected a number, "
                                f"got nothing (its fields: {', '.join(list(self.cols)[:8]) or 'none'})")
        if v.dtype.kind == "O":  # (mixed: numbers and text, lists of several lengths)
            self._not_numbers(key, v)
        return v

    def _not_numbers(self, key: str, v: np.ndarray):
        for i, x in enumerate(v.reshape(len(v), -1) if v.ndim > 1 else v):
            values = x.tolist() if isinstance(x, np.ndarray) else [x]
            if not all(type(e) in (int, float, bool) or e is None for e in values):
                got = next(e for e in values if not (type(e) in (int, float, bool) or e is None))
                raise LogFieldError(f"channel {self.topic} message at t={self.t_ns[i] / 1e9:.9g} s: field {key!r} "
                                    f"expected a number, got {type(got).__name__} {repr(got)[:40]}")
        raise LogFieldError(f"channel {self.topic}: field {key!r} expected numbers of one shape, got {v.dtype}")

    def names(self, prefix: str) -> list[str]:
        """The fields directly under dict field ``prefix`` (``names("u")``: the actuators)."""
        n = len(prefix) + 1
        return [k[n:] for k in self.cols if k.startswith(prefix + ".") and "." not in k[n:]]


def _leaves(msg: dict, prefix: str, out: list) -> list:
    for k, v in msg.items():
        if isinstance(v, dict):
            _leaves(v, f"{prefix}{k}.", out)
        else:
            out.append((prefix + k, v))
    return out


_FAST = {float: float, bool: bool}


def _array(values: list) -> np.ndarray:
    first = values[0] if values else None
    try:  # the common shapes, without numpy's list discovery: numbers, lists of floats
        kind = _FAST.get(type(first))
        if kind is float or kind is bool and all(type(v) is bool for v in values):
            return np.fromiter(values, kind, count=len(values))  # (float: a None or str raises)
        if type(first) is list and first and type(first[0]) is float:
            k = len(first)
            if all(len(v) == k for v in values):
                return np.fromiter(chain.from_iterable(values), float, count=k * len(values)).reshape(-1, k)
    except (TypeError, ValueError):  # (a None, a ragged or mixed list: the general path)
        pass
    try:
        a = np.asarray(values)
    except ValueError:  # ragged lists
        a = None
    if a is None or a.dtype == object:
        try:
            return np.asarray(values, dtype=float)  # nulls among numbers: NaN
        except (TypeError, ValueError):
            pass
        a = np.empty(len(values), dtype=object)
        for i, v in enumerate(values):
            a[i] = v
    return a


def message_columns(messages: list[dict]) -> dict[str, np.ndarray]:
    """The leaf fields of decoded messages as arrays (see :class:`Columns`); a field that a
    message lacks is None there."""
    if not messages:
        return {}
    # Messages shaped as the first (tsrsim's every step): one pass per field.
    first = messages[0]
    n0 = len(first)
    if all(len(m) == n0 for m in messages):
        try:
            cols = {}
            for key, _ in _leaves(first, "", []):
                parts = key.split(".")
                if len(parts) == 1:
                    values = [m[key] for m in messages]
                elif len(parts) == 2:
                    a, b = parts
                    values = [m[a][b] for m in messages]
                else:
                    values = []
                    for m in messages:
                        for p in parts:
                            m = m[p]
                        values.append(m)
                cols[key] = _array(values)
            return cols
        except (KeyError, TypeError, IndexError):
            pass
    cols: dict[str, list] = {}
    for i, m in enumerate(messages):
        for key, v in _leaves(m, "", []):
            lst = cols.get(key)
            if lst is None:
                lst = cols[key] = [None] * i
            lst.append(v)
        for lst in cols.values():
            if len(lst) <= i:
                lst.append(None)
    return {k: _array(v) for k, v in cols.items()}


# --------------------------------------------------------------------------- reader
# What the mcap readers raise on a damaged or truncated file.
_DAMAGE = (McapError, struct.error, ValueError, EOFError, RuntimeError, KeyError, IndexError)
try:
    import zstandard

    _DAMAGE = (*_DAMAGE, zstandard.ZstdError)
except ImportError:  # pragma: no cover
    pass


MAX_CHUNK_BYTES = 128 * 2**20
"""The largest decompressed chunk the reader accepts (twice the largest chunk a scenario may
ask for): a chunk declaring more, or inflating beyond what it declares, is a bad chunk,
skipped and reported (docs/decisions/0304-hostile-logs.md)."""


class _BadChunk(Exception):
    pass


def _inflate(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed to at most its declared size (itself at most
    MAX_CHUNK_BYTES): memory is bounded whatever the compressed bytes expand to."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise _BadChunk(f"declares {size} bytes decompressed (at most {MAX_CHUNK_BYTES} are read)")
    if chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    elif chunk.compression == "zstd":
        import io

        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as reader:
            data = reader.read(size + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise _BadChunk(f"compression {chunk.compression[:20]!r} is not lz4, zstd or none")
    if len(data) != size:
        raise _BadChunk(f"decompresses to {'more' if len(data) > size else len(data)} bytes, "
                        f"not the {size} it declares")
    return data


def _chunk_records(chunk: Chunk) -> list:
    """The records of ``chunk`` (bounded decompression, CRC checked); _BadChunk if damaged."""
    import dataclasses

    try:
        raw = _inflate(chunk)
        return breakup_chunk(dataclasses.replace(chunk, compression="", data=raw), validate_crc=True)
    except _BadChunk:
        raise
    except (*_DAMAGE, MemoryError) as exc:
        raise _BadChunk(f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__) from None


class _FieldError(LogError, KeyError):
    """A topic or field a log does not have (a KeyError as before, and a LogError: one line)."""

    __str__ = Exception.__str__


def _read_varint(data, pos: int) -> tuple[int, int]:
    shift = result = 0
    while True:
        b = data[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7


_PB_TYPE = {1: "double", 2: "float", 3: "int64", 5: "int32", 8: "bool", 9: "string", 11: "message", 12: "bytes"}


class _Decoder:
    """Decodes the protobuf messages tsrsim writes (doubles, packed doubles, nested messages)
    from the channel's FileDescriptorSet; learns the fixed layout from the first message."""

    def __init__(self, schema: Schema):
        from google.protobuf import descriptor_pb2 as pb

        fds = pb.FileDescriptorSet.FromString(schema.data)
        types = {}

        def collect(prefix, messages):
            for m in messages:
                name = f"{prefix}.{m.name}"
                types[name] = m
                collect(name, m.nested_type)

        for f in fds.file:
            collect(f".{f.package}" if f.package else "", f.message_type)
        root = types.get(f".{schema.name}")
        if root is None:
            raise LogError(f"schema {schema.name!r}: its FileDescriptorSet has no such message")
        self._types = types
        self._root = root
        self._fields = {}
        self.length = None  # the fixed message length, once seen
        self.runs: dict[tuple[str, ...], tuple[int, int]] = {}  # path -> (offset, count)

    def _fields_of(self, desc):
        f = self._fields.get(id(desc))
        if f is None:
            f = self._fields[id(desc)] = {fd.number: fd for fd in desc.field}
        return f

    def decode(self, data: bytes) -> dict:
        runs: dict = {} if self.length is None else None
        msg = self._walk(data, 0, len(data), self._root, (), runs)
        if runs is not None:
            self.length, self.runs = len(data), runs
        return msg

    def _walk(self, data, pos, end, desc, prefix, runs) -> dict:
        from google.protobuf.descriptor_pb2 import FieldDescriptorProto as F

        fields = self._fields_of(desc)
        out: dict[str, Any] = {}
        while pos < end:
            tag, pos = _read_varint(data, pos)
            fd = fields.get(tag >> 3)
            wire = tag & 7
            if fd is None:
                raise LogError(f"field number {tag >> 3} expected one of the schema's "
                               f"({', '.join(str(n) for n in sorted(fields))}), got {tag >> 3}")
            path = prefix + (fd.name,)
            if wire == 1 and fd.type == F.TYPE_DOUBLE:
                out[fd.name] = struct.unpack_from("<d", data, pos)[0]
                if runs is not None:
                    runs[path] = (pos, 1)
                pos += 8
            elif wire == 2:
                n, pos = _read_varint(data, pos)
                if fd.type == F.TYPE_MESSAGE:
                    out[fd.name] = self._walk(data, pos, pos + n, self._types[fd.type_name], path, runs)
                elif fd.type == F.TYPE_DOUBLE:
                    out[fd.name] = np.frombuffer(data, "<f8", n // 8, pos).tolist()
                    if runs is not None:
                        runs[path] = (pos, -(n // 8))  # negative: an array
                else:
                    raise LogError(f"field {fd.name!r}: protobuf type {_PB_TYPE.get(fd.type, fd.type)} is not supported")
                pos += n
            else:
                raise LogError(f"field {fd.name!r} expected {_PB_TYPE.get(fd.type, fd.type)}, got protobuf wire type {wire}")
        if len(out) < len(desc.field):  # proto3: a field left out has its default value
            out = {fd.name: out[fd.name] if fd.name in out else self._default(fd) for fd in desc.field}
        return out

    def _default(self, fd):
        from google.protobuf.descriptor_pb2 import FieldDescriptorProto as F

        if fd.label == F.LABEL_REPEATED:
            return []
        if fd.type == F.TYPE_MESSAGE:
            return self._walk(b"", 0, 0, self._types[fd.type_name], (), None)
        return 0.0


_JSON_TYPES = {"number": (int, float), "integer": (int,), "string": (str,), "boolean": (bool,),
               "array": (list,), "object": (dict,), "null": (type(None),)}


def _json_problem(value, schema: dict, where: str) -> str | None:
    """What in ``value`` breaks ``schema`` (its ``type``, an object's ``required`` fields and
    ``properties``, an array's ``items``), or None. Other keywords are not checked."""
    kind = schema.get("type")
    if kind is not None:
        kinds = kind if isinstance(kind, list) else [kind]
        ok = False
        for k in kinds:
            types = _JSON_TYPES.get(k)
            if types is None or (isinstance(value, types) and not (k in ("number", "integer") and type(value) is bool)):
                ok = True
                break
        if not ok:
            got = "null" if value is None else type(value).__name__
            return f"field {where or '(message)'!r} expected {' or '.join(map(str, kinds))}, got {got} {repr(value)[:40]}"
    if isinstance(value, dict):
        for name in schema.get("required", ()):
            if name not in value:
                return f"field {where + name!r} expected (required), got nothing"
        props = schema.get("properties")
        if isinstance(props, dict):
            for name, sub in props.items():
                if name in value and isinstance(sub, dict):
                    problem = _json_problem(value[name], sub, f"{where}{name}.")
                    if problem:
                        return problem.replace(f"'{where}{name}.'", f"'{where}{name}'")
    elif isinstance(value, list) and isinstance(schema.get("items"), dict):
        for i, item in enumerate(value[:10_000]):
            problem = _json_problem(item, schema["items"], f"{where.rstrip('.')}.{i}.")
            if problem:
                return problem.replace(f".{i}.'", f".{i}'")
    return None


class _Topic:
    """The messages of one topic as a lazy sequence: ``len``, iteration, indexing stream from
    the file; nothing is held."""

    __hash__ = None

    def __init__(self, log: LogReader, topic: str):
        self._log, self._topic = log, topic

    def __iter__(self):
        return self._log.iter_messages(self._topic)

    def __len__(self) -> int:
        return self._log.count(self._topic)

    def __bool__(self) -> bool:
        return self._log.first(self._topic) is not None

    def __getitem__(self, i: int):
        if i == 0:
            first = self._log.first(self._topic)
            if first is None:
                raise IndexError("no messages")
            return first
        if i == -1:
            last = None
            for last in self:
                pass
            if last is None:
                raise IndexError("no messages")
            return last
        return self._log.load(self._topic)[i]  # (a pass over the topic)

    def __eq__(self, other) -> bool:
        return list(self) == list(other)


class _Messages:
    """``log.messages``: topic -> its messages (lazy, :class:`_Topic`), for every topic."""

    __hash__ = None

    def __init__(self, log: LogReader):
        self._log = log

    def __eq__(self, other) -> bool:
        return (set(self) == set(other)) and all(self[t] == other[t] for t in self)

    def __getitem__(self, topic: str) -> _Topic:
        if topic not in self._log.topics:
            raise KeyError(topic)
        return _Topic(self._log, topic)

    def get(self, topic: str, default=None):
        return _Topic(self._log, topic) if topic in self._log.topics else default

    def __contains__(self, topic) -> bool:
        return topic in self._log.topics

    def __iter__(self):
        return iter(self._log.topics)

    def __len__(self) -> int:
        return len(self._log.topics)

    def keys(self):
        return self._log.topics.keys()

    def items(self):
        return ((t, _Topic(self._log, t)) for t in self._log.topics)

    def values(self):
        return (_Topic(self._log, t) for t in self._log.topics)


class LogReader:
    """A log opened by :func:`read_log`: its records outside chunks, read at once (metadata,
    attachments, channels), and its messages, streamed on demand. Times are simulation times
    in ns (``log_time - RUN_EPOCH_NS``).

    ``truncated`` says the file ended early (writer killed) or was damaged: what is returned
    is what was complete (``truncation_reason`` says what stopped the reading). Damage inside a
    chunk of a file whose summary is intact is found when the messages are read: ``truncated``
    is then set.
    """

    def __init__(self, path: str):
        self.path = path
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.attachment_media_types: dict[str, str] = {}
        self.topics: dict[str, str] = {}  # topic -> schema name
        self.truncated = False
        self.truncation_reason = ""
        self.bad_chunks: dict[int, str] = {}  # file offset -> why it was skipped
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._decoders: dict[int, _Decoder] = {}
        self._counts: dict[str, int] | None = None
        self._indexed = False
        self._open()

    # ------------------------------------------------------------ opening
    def _file(self):
        try:
            return open(self.path, "rb")
        except FileNotFoundError:
            raise LogError(f"{self.path}: no such log file") from None
        except OSError as exc:
            raise LogError(f"{self.path}: cannot open log file: {exc.strerror}") from None

    def _open(self) -> None:
        with self._file() as f:
            try:
                magic = f.read(len(_MAGIC))
                if not magic:
                    raise LogError(f"{self.path}: empty file (0 bytes), not an MCAP log")
                if magic != _MAGIC:
                    if _MAGIC.startswith(magic):
                        raise LogError(f"{self.path}: truncated inside the MCAP magic ({len(magic)} bytes)")
                    raise LogError(f"{self.path}: not an MCAP file (starts with {magic!r}, expected {_MAGIC!r})")
                try:
                    self._indexed = self._open_indexed(f)
                except (*_DAMAGE, OSError):
                    self._indexed = False
                if not self._indexed:
                    self._open_linear(f)
            except OSError as exc:
                raise LogError(f"{self.path}: cannot read log file: {exc}") from None
        for c in self._channels.values():
            schema = self._schemas.get(c.schema_id)
            self.topics[c.topic] = schema.name if schema is not None else ""
            if c.message_encoding not in ("json", "protobuf"):
                raise LogError(f"{self.path}: topic {c.topic!r} has message encoding "
                               f"{c.message_encoding!r}; only 'json' and 'protobuf' are supported")

    def _open_indexed(self, f) -> bool:
        f.seek(0)
        reader = SeekingReader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            return False
        self._schemas, self._channels = dict(summary.schemas), dict(summary.channels)
        self._chunk_indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        for m in reader.iter_metadata():
            self.metadata[m.name] = dict(m.metadata)
        for a in reader.iter_attachments():
            self.attachments[a.name] = a.data
            self.attachment_media_types[a.name] = a.media_type
        if summary.statistics is not None:
            counts = summary.statistics.channel_message_counts
            self._counts = {}
            for cid, c in self._channels.items():
                self._counts[c.topic] = self._counts.get(c.topic, 0) + counts.get(cid, 0)
        return True

    def _open_linear(self, f) -> None:
        """No usable summary: one pass over the records (chunks decompressed one at a time)."""
        n_messages = 0
        for record in self._linear_records(f):
            if isinstance(record, Message):
                n_messages += 1
            elif isinstance(record, Channel):
                self._channels[record.id] = record
            elif isinstance(record, Schema):
                self._schemas[record.id] = record
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                self.attachments[record.name] = record.data
                self.attachment_media_types[record.name] = record.media_type
        if self.truncated and not n_messages:
            raise LogError(f"{self.path}: log ends before its first complete message "
                           f"(truncated or damaged: {self.truncation_reason})")

    def _skip_chunk(self, offset: int, why: str) -> None:
        """A damaged chunk is skipped and reported; the records after it are read."""
        import warnings

        if offset not in self.bad_chunks:
            self.bad_chunks[offset] = why
            warnings.warn(f"{self.path}: damaged chunk at byte {offset} skipped ({why[:120]}); "
                          f"the rest of the log is read", stacklevel=3)
        self.truncated = True
        self.truncation_reason = self.truncation_reason or f"damaged chunk at byte {offset}: {why[:200]}"

    def _linear_groups(self, f):
        """The records of an unindexed file in order, grouped: a chunk's records as one list
        (a damaged chunk skipped and reported), a record outside chunks as a list of one."""
        f.seek(0)
        try:
            reader = StreamReader(f, validate_crcs=True, emit_chunks=True, record_size_limit=MAX_CHUNK_BYTES)
            where = f.tell()
            for record in reader.records:
                if isinstance(record, Chunk):
                    try:
                        yield True, _chunk_records(record)
                    except _BadChunk as exc:
                        self._skip_chunk(where, str(exc))
                else:
                    yield False, [record]
                where = f.tell()
        except _DAMAGE as exc:
            self._damaged(exc)

    def _linear_records(self, f):
        for _, records in self._linear_groups(f):
            yield from records

    # ------------------------------------------------------------ messages
    def _damaged(self, exc) -> None:
        self.truncated = True
        self.truncation_reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__

    def _chunks(self, topics: set[str] | None) -> Iterator[list[tuple[Channel, Message]]]:
        """Per chunk, in file order (time order for tsrsim logs), its (channel, message) pairs
        of ``topics`` (None: all); one chunk decompressed at a time; a damaged chunk is
        skipped and reported (:meth:`_skip_chunk`), the others are read."""
        wanted = None if topics is None else {cid for cid, c in self._channels.items() if c.topic in topics}
        with self._file() as f:
            if self._indexed:
                # Chunk by chunk in file order (mcap's SeekingReader.iter_messages without
                # log-time order decompresses every chunk before it yields a message).
                for index in self._chunk_indexes:
                    if wanted is not None and not wanted & index.message_index_offsets.keys():
                        continue
                    try:
                        f.seek(index.chunk_start_offset + 1 + 8)
                        chunk = Chunk.read(ReadDataStream(f))
                        records = _chunk_records(chunk)
                        undefined = [r.channel_id for r in records
                                     if isinstance(r, Message) and r.channel_id not in self._channels]
                        if undefined:
                            raise _BadChunk(f"message on undefined channel id {undefined[0]}")
                    except (_BadChunk, *_DAMAGE, OSError) as exc:
                        self._skip_chunk(index.chunk_start_offset, str(exc) or type(exc).__name__)
                        continue
                    yield [(self._channels[r.channel_id], r) for r in records
                           if isinstance(r, Message) and (wanted is None or r.channel_id in wanted)]
                return
            loose: list = []  # messages outside chunks
            for in_chunk, records in self._linear_groups(f):
                batch = []
                for r in records:
                    if isinstance(r, Message) and (wanted is None or r.channel_id in wanted):
                        channel = self._channels.get(r.channel_id)
                        if channel is None:
                            raise LogError(f"{self.path}: message at log time {r.log_time} on "
                                           f"undefined channel id {r.channel_id}")
                        batch.append((channel, r))
                if not in_chunk:
                    loose += batch
                    if len(loose) >= 4096:
                        yield loose
                        loose = []
                    continue
                if loose:
                    yield loose
                    loose = []
                yield batch
            if loose:
                yield loose

    def _raw(self, topics: set[str] | None) -> Iterator[tuple[Channel, Message]]:
        """(channel, message) in file order (time order for tsrsim logs), one chunk at a time."""
        for batch in self._chunks(topics):
            yield from batch

    def batches(self, topics: Iterable[str] | None = None) -> Iterator[dict[str, Columns]]:
        """Per chunk, in file order, topic -> its messages as :class:`Columns` (the batches a
        :meth:`LogWriter.tap` was given while the log was written), for ``topics`` (None:
        all) with messages in the chunk. Memory: one chunk."""
        for pairs in self._chunks(None if topics is None else set(topics)):
            per: dict[int, list[Message]] = {}
            for channel, message in pairs:
                per.setdefault(channel.id, []).append(message)
            out = {}
            for cid, messages in per.items():
                channel = self._channels[cid]
                out[channel.topic] = self._batch(channel, messages)
            if out:
                yield out

    def _batch(self, channel: Channel, messages: list[Message]) -> Columns:
        t_ns = np.fromiter((m.log_time for m in messages), dtype=np.int64, count=len(messages)) - RUN_EPOCH_NS
        if channel.message_encoding == "protobuf":
            dec = self._decoder(channel)
            if dec.length is None:
                self._decode(channel, messages[0])  # learns the layout
            if all(len(m.data) == dec.length for m in messages):
                raw = np.frombuffer(b"".join(m.data for m in messages), dtype=np.uint8).reshape(len(messages), -1)
                cols = {}
                for path, (off, k) in dec.runs.items():
                    if k == 1:
                        cols[".".join(path)] = raw[:, off:off + 8].copy().view("<f8")[:, 0]
                    else:
                        cols[".".join(path)] = raw[:, off:off - 8 * k].copy().view("<f8")
                return Columns(channel.topic, t_ns, cols)
        return Columns(channel.topic, t_ns, message_columns([self._decode(channel, m) for m in messages]))

    def _decoder(self, channel: Channel) -> _Decoder:
        dec = self._decoders.get(channel.id)
        if dec is None:
            dec = self._decoders[channel.id] = _Decoder(self._schemas[channel.schema_id])
        return dec

    def _decode(self, channel: Channel, message: Message) -> dict:
        """The message as a dict, checked against its channel's schema as it is decoded
        (protobuf: the FileDescriptorSet's field numbers, wire types and types; JSON: the JSON
        schema's required fields and types, :func:`_json_problem`)."""
        try:
            if channel.message_encoding == "json":
                msg = orjson.loads(message.data)
                problem = _json_problem(msg, self._json_schema(channel), "")
                if problem:
                    raise LogFieldError(problem)
                return msg
            return self._decoder(channel).decode(message.data)
        except (orjson.JSONDecodeError, struct.error, IndexError, ValueError, LogError) as exc:
            raise LogFieldError(f"{self.path}: channel {channel.topic} message at t="
                                f"{(message.log_time - RUN_EPOCH_NS) / 1e9:.9g} s: {exc}") from None

    def _json_schema(self, channel: Channel) -> dict:
        cache = self.__dict__.setdefault("_json_schemas", {})
        schema = cache.get(channel.schema_id)
        if schema is None:
            record = self._schemas.get(channel.schema_id)
            try:
                schema = orjson.loads(record.data) if record is not None and record.data else {}
            except orjson.JSONDecodeError:
                raise LogError(f"{self.path}: channel {channel.topic}: its JSON schema is not JSON") from None
            cache[channel.schema_id] = schema = schema if isinstance(schema, dict) else {}
        return schema

    def iter_messages(self, topics: str | Iterable[str] | None = None) -> Iterator[tuple[int, dict]]:
        """``(t_ns, message)`` of one topic (a str), in time order, streamed; with several
        topics (or None: all) ``(topic, t_ns, message)``."""
        if isinstance(topics, str):
            for channel, message in self._raw({topics}):
                yield message.log_time - RUN_EPOCH_NS, self._decode(channel, message)
            return
        wanted = None if topics is None else set(topics)
        for channel, message in self._raw(wanted):
            yield channel.topic, message.log_time - RUN_EPOCH_NS, self._decode(channel, message)

    def first(self, topic: str) -> tuple[int, dict] | None:
        """The first ``(t_ns, message)`` of ``topic``, or None."""
        for item in self.iter_messages(topic):
            return item
        return None

    def count(self, topic: str) -> int:
        """Messages on ``topic`` (from the summary's statistics where there is one)."""
        if self._counts is not None and not self.truncated:
            return self._counts.get(topic, 0)
        return sum(1 for _ in self._raw({topic}))

    @property
    def messages(self) -> _Messages:
        """topic -> its messages, lazily (``len``, iteration, ``[0]``, ``[-1]``)."""
        return _Messages(self)

    def load(self, topic: str) -> list[tuple[int, dict]]:
        """Every ``(t_ns, message)`` of ``topic`` in a list (memory: the whole topic)."""
        return list(self.iter_messages(topic))

    def series(self, topic: str, key: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t_s, values)`` of field ``key`` over the messages of ``topic``, built chunk by chunk.

        ``t_s``: simulation time, s. ``key`` may walk nested objects with dots (``"P.0"``
        indexes a list, ``"q.joint1"`` a dict). A list-valued field gives a 2-D array; nulls
        (NaN / inf in JSON) become NaN in numeric fields.
        """
        t_s, (values,) = self.columns(topic, [key])
        return t_s, values

    def columns(self, topic: str, keys: list[str]) -> tuple[np.ndarray, list[np.ndarray]]:
        """``(t_s, [values of each key])`` in one pass over ``topic`` (see :meth:`series`)."""
        if topic not in self.topics:
            raise _FieldError(f"{self.path}: no topic {topic!r}; topics: {sorted(self.topics)}")
        paths = [k.split(".") for k in keys]
        times: list[int] = []
        values: list[list] = [[] for _ in keys]  # the general path: one value per message
        blocks: list[list[np.ndarray]] = [[] for _ in keys]  # the fixed-layout path
        payloads: list[bytes] = []
        fast = None  # [(offset, count, scalar) per key], message length

        def drain():
            if payloads:
                raw = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), -1)
                for i, (off, k, scalar) in enumerate(fast[0]):
                    cols = raw[:, off:off + 8 * k].copy().view("<f8")
                    blocks[i].append(cols[:, 0] if scalar else cols)
                payloads.clear()

        for channel, message in self._raw({topic}):
            t_ns = message.log_time - RUN_EPOCH_NS
            if fast is not None:
                if len(message.data) == fast[1]:
                    times.append(t_ns)
                    payloads.append(message.data)
                    if len(payloads) >= 4096:
                        drain()
                    continue
                drain()  # a message off the layout: lists from here on
                for i in range(len(keys)):
                    values[i] = np.concatenate(blocks[i]).tolist() if blocks[i] else []
                    blocks[i] = []
                fast = None
            msg = self._decode(channel, message)
            if channel.message_encoding == "protobuf" and not times:
                dec = self._decoder(channel)
                found = [_fast_column(dec, p) for p in paths]
                if all(f is not None for f in found) and dec.length == len(message.data):
                    fast = (found, dec.length)
                    times.append(t_ns)
                    payloads.append(message.data)
                    continue
            for i, parts in enumerate(paths):
                value = msg
                try:
                    for part in parts:
                        value = value[int(part)] if isinstance(value, list) else value[part]
                except (KeyError, IndexError, ValueError, TypeError):
                    raise _FieldError(f"{self.path}: {topic} message at t = {t_ns * 1e-9:.9g} s "
                                      f"has no field {keys[i]!r}") from None
                values[i].append(value)
            times.append(t_ns)
        drain()
        t_s = np.array(times, dtype=np.int64) * 1e-9
        out = []
        for i in range(len(keys)):
            if blocks[i]:
                out.append(np.concatenate(blocks[i]))
                continue
            array = np.asarray(values[i])
            if array.dtype == object:  # nulls among numbers: make them NaN
                with contextlib.suppress(TypeError, ValueError):
                    array = np.asarray(values[i], dtype=float)
            out.append(array)
        return t_s, out


def _fast_column(dec: _Decoder, parts: list[str]):
    """(payload offset, count, scalar) of field ``parts`` in a fixed-layout protobuf channel
    (as learnt from its first message), or None (a dict-valued key: the general path)."""
    path = tuple(parts)
    if path in dec.runs:
        off, n = dec.runs[path]
        return (off, 1, True) if n == 1 else (off, -n, False)
    if len(path) > 1 and path[:-1] in dec.runs and path[-1].isdigit():
        off, n = dec.runs[path[:-1]]
        if n <= 0 and int(path[-1]) < -n:
            return off + 8 * int(path[-1]), 1, True
    return None


def read_log(path) -> LogReader:
    """Open the MCAP log ``path`` for streaming (see :class:`LogReader`).

    A complete file is read through its summary. A file without a valid summary (writer
    killed) is read record by record: every message up to the last complete chunk, with
    ``truncated=True``.

    Raises:
      LogError: the file is missing, unreadable, empty, not MCAP, ends before its first
        complete message, or holds a channel of another message encoding.
    """
    return LogReader(os.fspath(path))
