"""Cost of one environment step (one control period) against the plain loop's per control period.

    taskset -c 1 python benchmarks/bench_envs.py [--scenario detumble] [--steps 2000] [--repeat 5]

Side by side in one process, alternating, best and median of ``--repeat``, CPU time of this
process (other load on the machine does not count; run it on one core): ``Simulation.run``
with the ``none`` controller and no log (the loop), the dm_env ``env.step(zeros)``, the
Gymnasium environment's ``env.step(zeros)`` (``TsrsimEnv``) and the same through
``gymnasium.make`` (with Gymnasium's wrappers: the passive checker, order enforcing) over the
same number of control periods, all of the same scenario (``gymnasium.make`` without the id's
default overrides). The ratio env/loop is printed against issue 14's target
(<= 2 for the detumble), "met" or "NOT met" (on the best times).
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


#: issue 14's target: one env.step of the detumble <= this times the loop's control period
TARGET = 2.0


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

    import gymnasium

    gym = TsrsimEnv(args.scenario, duration=duration)
    env_id = next((i for i, (name, _) in envs.GYM_IDS.items() if name == args.scenario), None)
    # (the scenario itself: not the id's default overrides, so that the three run the same scenario)
    made = gymnasium.make(env_id, overrides=None, duration=duration) if env_id is not None else None
    zero = np.zeros(len(sim.system.actuator_names))
    clock = time.process_time

    def loop():
        t0 = clock()
        sim.run(None)
        return clock() - t0

    def dm_steps():
        ts = dm.reset()
        t0 = clock()
        while not ts.last():
            ts = dm.step(zero)
        return clock() - t0

    def gym_steps(env):
        env.reset(seed=0)
        t0 = clock()
        done = False
        while not done:
            _, _, te, tr, _ = env.step(zero)
            done = te or tr
        return clock() - t0

    runs = {"loop": loop, "dm_env": dm_steps, "gymnasium": lambda: gym_steps(gym)}
    if made is not None:
        runs["gym.make"] = lambda: gym_steps(made)
    times = {k: [] for k in runs}
    for f in runs.values():  # warm-up (compilation)
        f()
    for _ in range(args.repeat):
        for k, f in runs.items():
            times[k].append(f())
    n = args.steps
    per = {k: (min(v) / n * 1e6, statistics.median(v) / n * 1e6) for k, v in times.items()}
    print(f"{args.scenario}: {n} control periods, best / median of {args.repeat}, CPU us per control period "
          f"(target: env <= {TARGET:g} x loop)")
    for k, (best, med) in per.items():
        line = f"  {k:<10} {best:9.1f} {med:9.1f}"
        if k != "loop":
            r_best, r_med = best / per["loop"][0], med / per["loop"][1]
            line += (f"   ratio to the loop {r_best:.2f} (best), {r_med:.2f} (median): "
                     f"{'met' if r_best <= TARGET else 'NOT met'}")
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
