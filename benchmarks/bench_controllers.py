"""Cost of one controller step, in microseconds, on the measurements of a real run.

    python benchmarks/bench_controllers.py [--scenario detumble] [--duration 30]

Runs the scenario once per controller (no log), recording every measurement the controller
saw, then replays those measurements through a fresh controller and times ``step`` alone
(best of ``--repeat``); ``state()`` and ``record_applied`` are timed where the controller
has them.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tsrsim.scenario import load_scenario  # noqa: E402
from tsrsim.core.loop import Simulation, recorded_measurements  # noqa: E402


def _best_per_call(fn, seen, repeat, reset):
    """Best over ``repeat`` passes of the mean cost (s) of ``fn(t, m)`` over ``seen``."""
    best = float("inf")
    for _ in range(repeat):
        reset()
        t0 = time.perf_counter()
        for t, m in seen:
            fn(t, m)
        best = min(best, time.perf_counter() - t0)
    return best / len(seen)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="detumble")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--controllers", default="tde,tde_asmc")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    for name in args.controllers.split(","):
        sc = load_scenario(args.scenario, [f"controller.name={name}", f"duration_s={args.duration}"])
        res, seen = recorded_measurements(sc)
        controller = Simulation(sc).controller  # a fresh instance, same gains
        controller.reset()
        controller.step(*seen[0])  # (compiles or loads the kernel, outside the timing)
        step = _best_per_call(controller.step, seen, args.repeat, controller.reset)
        line = f"{name:<10} {len(seen)} steps ({res.status}): {step * 1e6:7.2f} us per step"
        print(line)
        extras = []
        if hasattr(controller, "state"):
            st = _best_per_call(lambda t, m: controller.state(), seen, args.repeat, lambda: None)
            extras.append(f"state() {st * 1e6:5.2f} us")
        if hasattr(controller, "record_applied"):
            controller.reset()
            u = controller.step(*seen[0])  # a command of the right shape
            rec = _best_per_call(lambda t, m: controller.record_applied(u), seen, args.repeat, lambda: None)
            extras.append(f"record_applied {rec * 1e6:5.2f} us")
        if extras:
            print(f"{'':<10} " + ", ".join(extras))
    return 0


if __name__ == "__main__":
    sys.exit(main())
