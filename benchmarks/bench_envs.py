"""Cost of one environment step (one control period) against the plain loop's per control period.

    taskset -c 0 python benchmarks/bench_envs.py [--scenario detumble] [--steps 2000] [--repeat 5]

Side by side in one process, alternating, best and median of ``--repeat``: ``Simulation.run``
with the ``none`` controller and no log (the loop), the dm_env ``env.step(zeros)`` and the
Gymnasium ``env.step(zeros)`` over the same number of control periods. The ratio env/loop is
printed (issue 14's target: <= 2 for the detumble).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

import tsrsim.envs as envs  # noqa: E402
from tsrsim.core.loop import Simulation  # noqa: E402
from tsrsim.scenario import load_scenario  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="detumble")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    sc = load_scenario(args.scenario, controller="none")
    duration = args.steps * sc.control.period_s
    sim = Simulation(load_scenario(args.scenario, controller="none", duration=duration))
    dm = envs.make_dm_env(args.scenario, duration=duration)
    from tsrsim.envs.gym import TsrsimEnv

    gym = TsrsimEnv(args.scenario, duration=duration)
    zero = np.zeros(len(sim.system.actuator_names))

    def loop():
        t0 = time.perf_counter()
        sim.run(None)
        return time.perf_counter() - t0

    def dm_steps():
        ts = dm.reset()
        t0 = time.perf_counter()
        while not ts.last():
            ts = dm.step(zero)
        return time.perf_counter() - t0

    def gym_steps():
        gym.reset(seed=0)
        t0 = time.perf_counter()
        done = False
        while not done:
            _, _, te, tr, _ = gym.step(zero)
            done = te or tr
        return time.perf_counter() - t0

    times = {"loop": [], "dm_env": [], "gymnasium": []}
    for f in (loop, dm_steps, gym_steps):  # warm-up (compilation)
        f()
    for _ in range(args.repeat):
        times["loop"].append(loop())
        times["dm_env"].append(dm_steps())
        times["gymnasium"].append(gym_steps())
    n = args.steps
    per = {k: (min(v) / n * 1e6, statistics.median(v) / n * 1e6) for k, v in times.items()}
    print(f"{args.scenario}: {n} control periods, best / median of {args.repeat}, us per control period")
    for k, (best, med) in per.items():
        ratio = "" if k == "loop" else f"   ratio to the loop {best / per['loop'][0]:.2f} (best), {med / per['loop'][1]:.2f} (median)"
        print(f"  {k:<10} {best:9.1f} {med:9.1f}{ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
