"""Throughput of tsrsim.mcaplog.LogWriter.write for the messages a run logs.

    python benchmarks/bench_log_writer.py [--n 200000] [--repeat 3] [--compression zstd]

Writes ``--n`` messages to a temporary file and prints messages/s and MB/s (of message records
before compression, and of file bytes) for

* a per-control-step state message: ``t``, ``q`` (9), ``qd`` (9), ``tau`` (7), ``momentum`` (3),
  ``energy`` as numpy arrays / floats, as the simulation passes them;
* the same state message as block-encoded rows (``write_rows`` with a
  :class:`tsrsim.rowenc.RowTemplate`, blocks of 64: what the writer process does for the
  dual-arm);
* a ``foxglove.FrameTransforms`` message of 9 body frames (``write_frame_transforms``).

The clock covers the ``write`` calls and ``close`` (final chunk, summary); the inputs are made
beforehand, as the simulation has them ready. Best of ``--repeat``. Target: >= 100k state
messages/s.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tsrsim.mcaplog import FRAME_TRANSFORMS_SCHEMA, LogWriter  # noqa: E402

STATE_SCHEMA = {"type": "object", "properties": {k: {"type": "array"} for k in ("q", "qd", "tau", "momentum")}}
DT_NS = 1_000_000  # 1 kHz control


def uncompressed_bytes(path: str) -> int:
    """Bytes of message records (JSON payload + 31-byte record header) before compression."""
    with open(path, "rb") as f:
        return sum(c.uncompressed_size for c in make_reader(f).get_summary().chunk_indexes)


def bench_state(path: str, n: int, compression: str) -> float:
    """Seconds to write and close ``n`` state messages."""
    rng = np.random.default_rng(0)
    q, qd = rng.normal(size=(n, 9)), rng.normal(size=(n, 9))  # rows are C-contiguous arrays
    tau, momentum = rng.normal(size=(n, 7)), rng.normal(size=(n, 3))
    energy = rng.random(n)
    w = LogWriter(path, compression=compression)
    ch = w.channel("/bench/state", "tsrsim.BenchState", STATE_SCHEMA)
    write = w.write
    t0 = time.perf_counter()
    for k in range(n):
        write(ch, k * DT_NS, {"t": k * 1e-3, "q": q[k], "qd": qd[k], "tau": tau[k],
                              "momentum": momentum[k], "energy": energy[k]})
    w.close()
    return time.perf_counter() - t0


def bench_state_rows(path: str, n: int, compression: str) -> float:
    """Seconds to write and close ``n`` state messages as block-encoded rows (64 a block)."""
    from tsrsim.rowenc import NUM, RowTemplate

    rng = np.random.default_rng(0)
    values = rng.normal(size=(n, 30))
    values[:, 0] = np.arange(n) * 1e-3
    t_ns = np.arange(n, dtype=np.int64) * DT_NS
    w = LogWriter(path, compression=compression)
    ch = w.channel("/bench/state", "tsrsim.BenchState", STATE_SCHEMA)
    tmpl = RowTemplate([(ch, {"t": NUM, "q": [NUM] * 9, "qd": [NUM] * 9, "tau": [NUM] * 7,
                              "momentum": [NUM] * 3, "energy": NUM})])
    t0 = time.perf_counter()
    for i in range(0, n, 64):
        w.write_rows(tmpl, t_ns[i:i + 64], values[i:i + 64])
    w.close()
    return time.perf_counter() - t0


def bench_frames(path: str, n: int, compression: str) -> float:
    """Seconds to write and close ``n`` FrameTransforms messages of 9 frames."""
    rng = np.random.default_rng(1)
    names = [f"link{i}" for i in range(9)]
    pos = rng.normal(size=(256, 9, 3)).tolist()  # lists, as BodyFrames.transforms() gives them
    quat = rng.normal(size=(256, 9, 4)).tolist()
    frames = [[("world", names[b], pos[j][b], quat[j][b]) for b in range(9)] for j in range(256)]
    w = LogWriter(path, compression=compression)
    ch = w.channel("/tf", "foxglove.FrameTransforms", FRAME_TRANSFORMS_SCHEMA)
    write = w.write_frame_transforms
    t0 = time.perf_counter()
    for k in range(n):
        write(ch, k * DT_NS, frames[k & 255])
    w.close()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000, help="messages per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs; the best is reported")
    ap.add_argument("--compression", default="zstd", choices=("zstd", "lz4", ""))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.mcap")
        for label, fn in (("state (6 keys, 29 numbers)", bench_state),
                          ("state as rows (write_rows)", bench_state_rows),
                          ("FrameTransforms (9 frames)", bench_frames)):
            elapsed = min(fn(path, args.n, args.compression) for _ in range(args.repeat))
            raw, size = uncompressed_bytes(path), os.path.getsize(path)
            print(f"{label:28s} {args.n / elapsed:10,.0f} msg/s  {raw / elapsed / 1e6:6.1f} MB/s records"
                  f"  {size / elapsed / 1e6:5.1f} MB/s to file  ({raw / args.n:.0f} -> {size / args.n:.0f}"
                  f" B/msg, {elapsed:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
