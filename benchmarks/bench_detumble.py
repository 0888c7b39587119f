"""Speed of the detumble scenario: full loop vs a bare mj_step loop, in one run.

    python benchmarks/bench_detumble.py [--duration 30] [--controller none] [--repeat 3]
    python benchmarks/bench_detumble.py --scenario vbar_capture --duration 60 --controller artc \
        [--set tsr.contact.model=mujoco]

Prints simulated seconds per wall second of

* the bare loop: ``mj_step`` on the same compiled model, one call per physics step;
* the full loop: ``Simulation.run`` (controller + orbital forces + measurement + MCAP log +
  the summary metrics computed from the log's chunks as they are written; ``--log off``: none);

and their ratio. Both run in this process, alternately, best of ``--repeat``. Times are CPU
time (this process plus the log writer process, if any, reaped after each run), so that other
load on the machine does not count; run it on one core (``taskset -c 0``) so that the writer
process cannot use a second one. ``--clock wall`` measures wall time instead.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import mujoco

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tsrsim.scenario import load_scenario  # noqa: E402
from tsrsim.core.loop import Simulation  # noqa: E402


def cpu_time() -> float:
    """CPU time (user + system), s, of this process and its reaped children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def reap_children() -> None:
    """Wait for the log writer process of the last run (its CPU time counts once reaped)."""
    for p in multiprocessing.active_children():
        p.join()


def bare_loop(model, qpos, qvel, n_steps, clock) -> float:
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    t0 = clock()
    for _ in range(n_steps):
        mujoco.mj_step(model, data)
    return clock() - t0


def full_loop(sim, log_path, duration, clock) -> float:
    t0 = clock()
    res = sim.run(log_path, duration=duration)
    reap_children()
    elapsed = clock() - t0
    assert res.status == "completed", res.status
    return elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="detumble")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--controller", default="none")
    ap.add_argument("--orbit", choices=("on", "off"), default="on")
    ap.add_argument("--log", choices=("on", "off"), default="on")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    args = ap.parse_args(argv)
    overrides = [f"duration_s={args.duration}", f"controller.name={args.controller}",
                 f"orbit.enabled={'true' if args.orbit == 'on' else 'false'}"]
    if args.controller not in ("tde_asmc", "tde"):
        overrides.append("controller.params={}")
    overrides += args.set
    sc = load_scenario(args.scenario, overrides)
    sim = Simulation(sc)
    sim.system.reset()
    qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy()
    n_phys = sc.n_control_steps * sc.substeps
    clock = cpu_time if args.clock == "cpu" else time.perf_counter
    best_bare = best_full = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        log_path = os.path.join(tmp, "bench.mcap") if args.log == "on" else None
        full_loop(sim, log_path, min(1.0, sc.duration_s), clock)  # warm-up (JIT, caches)
        for _ in range(args.repeat):
            best_bare = min(best_bare, bare_loop(sim.model, qpos, qvel, n_phys, clock))
            best_full = min(best_full, full_loop(sim, log_path, sc.duration_s, clock))
        size = os.path.getsize(log_path) if log_path else 0
    print(f"scenario {sc.name}: {sc.duration_s:g} s simulated, dt {sc.physics.timestep_s:g} s "
          f"({sc.physics.integrator}), {n_phys} physics steps, controller {sc.controller.name}, "
          f"orbit {args.orbit}, log {args.log}, {args.clock} time")
    print(f"  bare mj_step loop : {sc.duration_s / best_bare:10.1f} sim s / {args.clock} s "
          f"({best_bare / n_phys * 1e6:.2f} us/step)")
    print(f"  full loop         : {sc.duration_s / best_full:10.1f} sim s / {args.clock} s "
          f"({best_full / n_phys * 1e6:.2f} us/step)")
    ratio = best_full / best_bare
    print(f"  ratio full / bare : {ratio:10.2f}")
    if size:
        print(f"  log size          : {size / 1e6:.2f} MB")
    target = _target(sc, args)
    if target is not None:
        print(f"  target (issue 11) : {target:10.2f}   {'met' if ratio <= target else 'NOT met'}")
    return 0


def _target(sc, args) -> float | None:
    """Issue 11's bound of the logged ratio where this run is the one it names: the detumble with
    tde_asmc, the capture with ARTC and its 20-segment tether, logged, CPU time, no overrides."""
    if args.log != "on" or args.clock != "cpu" or args.set:
        return None
    if sc.system == "dual_arm" and args.scenario == "detumble" and args.controller == "tde_asmc":
        return 1.8
    if sc.system == "tsr" and args.scenario == "vbar_capture" and args.controller == "artc" \
            and sc.tsr.tether.n_segments == 20:
        return 1.6
    return None


if __name__ == "__main__":
    sys.exit(main())
