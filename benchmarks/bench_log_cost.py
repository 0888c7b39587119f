"""Where a logged run's per-step log cost goes: CPU time per control step of each part.

    taskset -c 1 python3 benchmarks/bench_log_cost.py [--scenario detumble] [--controller tde_asmc]
        [--duration 30]

Runs the scenario once with and once without a log (after a warm-up run), then once more with
the log's parts wrapped in CPU-time counters: the system's ``log_step`` (its forward pass
included: without a log the physics step runs it instead), the frame transforms, and the
closing of each chunk (inside the step's log_step or /tf write that crosses a simulated
second) with its own parts (assembling the records, the
summary metrics' tap, the mcap Writer's chunk: compression and CRC). The wrapped run is
slower than the plain one (the counters cost); read its figures as shares, the first two
lines as the cost.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tsrsim.core.loop import Simulation  # noqa: E402
from tsrsim.scenario import load_scenario  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="detumble")
    ap.add_argument("--controller", default=None)
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args()
    overrides = {"controller.name": args.controller} if args.controller else None
    sc = load_scenario(args.scenario, overrides=overrides)
    sim = Simulation(sc)
    n = int(round(args.duration / sc.control.period_s))
    out = Path(tempfile.mkdtemp()) / "bench.mcap"
    sim.run(out, duration=min(2.0, args.duration))  # warm-up (caches, first-use imports)

    def cpu(path) -> float:
        c0 = time.process_time()
        sim.run(path, duration=args.duration)
        return time.process_time() - c0

    off, on = cpu(None), cpu(out)
    print(f"scenario {args.scenario}, controller {sc.controller.name}, {args.duration:g} s simulated, {n} control steps")
    print(f"  loop without a log : {1e6 * off / n:8.1f} us/step")
    print(f"  loop with the log  : {1e6 * on / n:8.1f} us/step   (log: {1e6 * (on - off) / n:.1f} us/step, "
          f"{on / off:.2f}x)")

    import lz4.frame
    import mcap.writer
    import zlib

    import tsrsim.io.log as L

    acc, calls, undo, order = defaultdict(float), defaultdict(int), [], []

    def count(owner, name, label):
        original = getattr(owner, name)

        def counted(*a, **k):
            c0 = time.process_time()
            try:
                return original(*a, **k)
            finally:
                acc[label] += time.process_time() - c0
                calls[label] += 1

        setattr(owner, name, counted)
        undo.append((owner, name, original))
        order.append(label)

    count(type(sim.system), "log_step", "system log_step (with its forward pass)")
    count(L.LogWriter, "write_frame_transforms", "frame transforms (/tf)")
    count(L.LogWriter, "_flush_chunk", "  chunk close (inside the log_step that crosses a second)")
    count(L.LogWriter, "_assemble", "    records assembled")
    count(L.LogWriter, "_tap_batches", "    metrics tap: batches built")
    count(mcap.writer.Writer, "flush", "    mcap Writer chunk")
    count(lz4.frame, "compress", "      lz4 compression")
    count(zlib, "crc32", "      CRC32")
    try:
        total = cpu(out)
    finally:
        for owner, name, original in reversed(undo):
            setattr(owner, name, original)
    print(f"  wrapped run        : {1e6 * total / n:8.1f} us/step; of which")
    for label in order:
        print(f"    {label:58s} {1e6 * acc[label] / n:7.2f} us/step  ({calls[label]} calls)")


if __name__ == "__main__":
    main()
