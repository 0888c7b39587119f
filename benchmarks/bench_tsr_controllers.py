"""Cost of one TSR capture-controller step (tc, artc), in microseconds of CPU time.

    python benchmarks/bench_tsr_controllers.py [--duration 60] [--controllers tc,artc] [--repeat 5]

Runs the -V-bar capture (``scenarios/vbar_capture.yaml``) once per controller (no log),
recording every measurement the controller saw, then replays those measurements through a
fresh controller and times ``step`` alone and ``state()`` (which the log reads every step)
in process CPU time (``time.process_time``: robust to other processes on the core); best
of ``--repeat``. The whole 60 s run includes the contact phase (the impedance filters
active from ~36 s). Also checks that the replay gives the run's commands.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tsrsim.scenario import load_scenario  # noqa: E402
from tsrsim.core.loop import Simulation, recorded_measurements  # noqa: E402


def _best(controller, seen, repeat: int) -> tuple[float, float, list[np.ndarray]]:
    """Best per-step seconds of step() and of state() over ``repeat`` replays, and the commands."""
    best_step = best_state = float("inf")
    commands = []
    for _ in range(repeat):
        controller.reset()
        t0 = time.process_time()
        commands = [controller.step(t, m) for t, m in seen]
        best_step = min(best_step, time.process_time() - t0)
        t0 = time.process_time()
        for _ in seen:
            controller.state()
        best_state = min(best_state, time.process_time() - t0)
    return best_step / len(seen), best_state / len(seen), commands


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="vbar_capture")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--controllers", default="tc,artc")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    for name in args.controllers.split(","):
        sc = load_scenario(args.scenario, [f"controller.name={name}", "controller.params={}",
                                           f"duration_s={args.duration}"])
        sim = Simulation(sc)
        seen, commands = [], []
        original = sim.controller.step

        def recording(t, m, original=original):
            seen.append((t, m))
            commands.append(original(t, m))
            return commands[-1]

        sim.controller.step = recording
        t0 = time.perf_counter()
        res = sim.run(None)
        wall = time.perf_counter() - t0
        contact = sum(bool(np.any(m.contact_wrench_O)) for _, m in seen)
        print(f"{name}: {len(seen)} steps ({res.status}, {contact} with contact), "
              f"run {args.duration / wall:.1f}x real time")
        ctrl = Simulation(sc).controller  # a fresh instance, same gains
        step_s, state_s, replayed = _best(ctrl, seen, args.repeat)
        print(f"  step {step_s * 1e6:7.2f} us   state() {state_s * 1e6:6.2f} us  (CPU time, best of {args.repeat})")
        same = all(np.array_equal(a, b) for a, b in zip(commands, replayed))
        print(f"  replay reproduces the run's commands: {same}")
        if not same:
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
