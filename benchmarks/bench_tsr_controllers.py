"""Cost of one TSR capture-controller step (tc, artc), compiled kernel vs the numpy reference.

    python benchmarks/bench_tsr_controllers.py [--duration 60] [--controllers tc,artc] [--repeat 5]

Runs the -V-bar capture (``scenarios/vbar_capture.yaml``, 10 ms control period) once per
controller (no log), recording every measurement the controller saw, then replays those
measurements through fresh controllers with ``kernel=True`` and ``kernel=False`` and times
``step`` alone (and ``state()``, which the log reads every step); best of ``--repeat``. The
whole 60 s run includes the contact phase (the impedance filters active from ~36 s). Also
checks that both paths give the same commands, bit for bit.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tsrsim.scenario import load_scenario  # noqa: E402
from tsrsim.sim import Simulation, recorded_measurements  # noqa: E402


def _best(controller, seen, repeat: int) -> tuple[float, float, list[np.ndarray]]:
    """Best per-step seconds of step() and of state() over ``repeat`` replays, and the commands."""
    best_step = best_state = float("inf")
    commands = []
    for _ in range(repeat):
        controller.reset()
        t0 = time.perf_counter()
        commands = [controller.step(t, m) for t, m in seen]
        best_step = min(best_step, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _ in seen:
            controller.state()
        best_state = min(best_state, time.perf_counter() - t0)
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
        t0 = time.perf_counter()
        res, seen = recorded_measurements(sc)
        wall = time.perf_counter() - t0
        contact = sum(bool(np.any(m.contact_wrench_O)) for _, m in seen)
        print(f"{name}: {len(seen)} steps ({res.status}, {contact} with contact), "
              f"run {args.duration / wall:.1f}x real time")
        out = {}
        for kernel in (True, False):
            ctrl = Simulation(sc).controller  # a fresh instance, same gains
            ctrl.kernel = kernel
            assert (ctrl._kargs is not None) == kernel
            ctrl.step(0.0, seen[0][1])  # compile (or load the cached kernels) outside the timing
            step_s, state_s, commands = _best(ctrl, seen, args.repeat)
            out[kernel] = commands
            label = "kernel" if kernel else "numpy "
            print(f"  {label} step {step_s * 1e6:7.2f} us   state() {state_s * 1e6:6.2f} us")
        same = all(np.array_equal(a, b) for a, b in zip(out[True], out[False]))
        print(f"  commands identical (kernel vs numpy): {same}")
        if not same:
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
