"""CPU cost of logging (tsrsim.io.log) per control step, for each system.

    python benchmarks/bench_log_writer.py [--duration 10] [--repeat 3]

For each scenario (detumble: dual-arm; vbar_capture: TSR) prints

* the writer alone: the run's per-step messages (rows of its protobuf channels, the JSON
  messages, /tf at its rate) written to a LogWriter, CPU us per control step and messages/s,
  including chunk packing, compression, the mcap Writer and the writer thread;
* in the loop: ``Simulation.run`` with a log minus without, CPU us per control step (what the
  log adds: the system's log_step, the controller state, frames, the writer), and the bare
  ``mj_step`` cost per control step beside it.

CPU time (``time.process_time``: every thread of this process), best of ``--repeat``, runs
interleaved. Run on one core (``taskset -c 0``) for the figures of the issue.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tsrsim.io.log import LogWriter, read_log  # noqa: E402
from tsrsim.scenario import load_scenario  # noqa: E402
from tsrsim.core.loop import Simulation  # noqa: E402


def writer_alone(source: str, path: str) -> tuple[float, int, int]:
    """CPU s to write the messages of log ``source`` again (rows / dicts as the run made them),
    steps, messages."""
    log = read_log(source)
    topics = list(log.topics)
    per_topic = {t: log.load(t) for t in topics}
    steps = len(per_topic[next(t for t in topics if t.endswith("/state"))])
    events = sorted(((t_ns, i, topic, m) for topic in topics for i, (t_ns, m) in enumerate(per_topic[topic])),
                    key=lambda e: e[0])
    w = LogWriter(path)
    ids = {t: w.channel(t, log.topics[t], {}, fields=per_topic[t][0][1] if per_topic[t] else None) for t in topics}
    rows = {}
    for t in topics:  # what a system hands a protobuf channel: its numbers as one row
        if w.is_fixed(ids[t]):
            layout = w._channels[ids[t]].layout
            for t_ns, m in per_topic[t]:
                r = np.empty(layout.n)
                layout.flatten(m, r)
                rows[t, t_ns] = r
    plan = [(ids[topic], t_ns, rows.get((topic, t_ns)), m) for t_ns, _, topic, m in events]
    write, write_row = w.write, w.write_row
    t0 = time.process_time()
    for cid, t_ns, row, m in plan:
        if row is not None:
            write_row(cid, t_ns, row)
        else:
            write(cid, t_ns, m)
    w.close()
    return time.process_time() - t0, steps, len(plan)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for name, overrides in (("detumble", ["orbit.enabled=false"]), ("vbar_capture", [])):
            dur = args.duration if name == "detumble" else min(args.duration, 2.0)
            sc = load_scenario(name, overrides + [f"duration_s={dur}"])
            sim = Simulation(sc)
            n = sc.n_control_steps
            src = os.path.join(tmp, f"{name}.mcap")
            sim.run(src, duration=min(1.0, dur))  # warm-up
            best = {"bare": 1e9, "nolog": 1e9, "log": 1e9, "writer": 1e9}
            for _ in range(args.repeat):
                d = mujoco.MjData(sim.model)
                sim.system.reset()
                d.qpos[:], d.qvel[:] = sim.data.qpos, sim.data.qvel
                t0 = time.process_time()
                for _ in range(n):
                    mujoco.mj_step(sim.model, d, sc.substeps)
                best["bare"] = min(best["bare"], time.process_time() - t0)
                t0 = time.process_time()
                sim.run(None)
                best["nolog"] = min(best["nolog"], time.process_time() - t0)
                t0 = time.process_time()
                sim.run(src)
                best["log"] = min(best["log"], time.process_time() - t0)
                cpu, steps, msgs = writer_alone(src, os.path.join(tmp, "again.mcap"))
                best["writer"] = min(best["writer"], cpu)
            us = {k: v / n * 1e6 for k, v in best.items()}
            print(f"{name}: {n} control steps ({dur:g} s), {msgs / steps:.2f} messages per step, "
                  f"{os.path.getsize(src) / 1e6:.2f} MB")
            print(f"  writer alone      : {us['writer']:8.2f} us per control step "
                  f"({msgs / best['writer']:,.0f} messages/s)")
            print(f"  log in the loop   : {us['log'] - us['nolog']:8.2f} us per control step "
                  f"(run {us['log']:.2f} with log, {us['nolog']:.2f} without)")
            print(f"  bare mj_step      : {us['bare']:8.2f} us per control step; "
                  f"run with log / bare = {us['log'] / us['bare']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
