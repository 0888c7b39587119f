"""Cost of one controller step, in microseconds, on the measurements of a real run.

    python benchmarks/bench_controllers.py [--scenario detumble] [--duration 30]

Runs the scenario once per controller (no log), recording every measurement the controller
saw, then replays those measurements through a fresh controller and times ``step`` alone.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tsrsim.scenario import load_scenario  # noqa: E402
from tsrsim.sim import Simulation  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="detumble")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--controllers", default="tde,tde_asmc")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    for name in args.controllers.split(","):
        sc = load_scenario(args.scenario, [f"controller.name={name}", f"duration_s={args.duration}"])
        sim = Simulation(sc)
        seen = []
        original = sim.controller.step

        def recording(t, m, _step=original):
            seen.append((t, m))
            return _step(t, m)

        sim.controller.step = recording
        res = sim.run(None)
        controller = Simulation(sc).controller  # a fresh instance, same gains
        best = float("inf")
        for _ in range(args.repeat):
            controller.reset()
            t0 = time.perf_counter()
            for t, m in seen:
                controller.step(t, m)
            best = min(best, time.perf_counter() - t0)
        print(f"{name:<10} {len(seen)} steps ({res.status}): {best / len(seen) * 1e6:7.2f} us per step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
