"""Campaign throughput: samples/s with 1 and 2 workers, on the local pool and on Ray (issue 13's
targets: parallel efficiency >= 90 % on 2 workers against 1; overhead per sample <= 0.1 s beyond
its simulation on the local engine, <= 0.3 s on Ray).

    python benchmarks/bench_campaign.py [--samples 100] [--duration 30.0] [--repeats 2] [--engines local,ray,ray-running]

Engines: ``local`` and ``ray`` as ``tsrsim campaign run`` uses them (a local Ray cluster started
and stopped by the campaign: its start, about 5 s here, is in the wall time), and
``ray-running``: Ray on a cluster started before the campaign with its workers warm (one
untimed task each), as a campaign on a standing cluster (``--address``) runs.

The campaign: the detumble with its target mass dispersed (``--duration`` s runs, logs off),
``--samples`` samples, run ``--repeats`` times per (engine, workers) in fresh output folders,
interleaved in one process. Printed per configuration (min and median over the repeats):

* the wall time of the whole ``run_campaign`` (pool or cluster start-up included), samples/s;
* the overhead per sample, ``(wall x workers - sum of the samples' own wall_time_s) / samples``
  (start-up, scheduling, result collection and idle workers, spread over the samples);
* local engine: the CPU time of the worker processes (``getrusage(RUSAGE_CHILDREN)``, their
  start-up included) and the utilisation ``CPU / (wall x workers)``: below 1 either the
  workers waited (overhead) or the machine's other processes held the CPUs (load).

The parallel efficiency is ``T(1 worker) / (2 T(2 workers))`` on the wall clock. To separate
the load from the campaign's own overhead it is also given from CPU time (local engine):
``CPU(1 worker) / CPU(2 workers)``, 100 % when two workers do no more work than one (their
start-up, the scheduling and the result collection are the extra work); it is the wall-clock
efficiency an idle machine would show if both runs kept their workers busy, and the
utilisations say how far the loaded run was from that. The load average is printed before
and after. The last lines say whether each target is met (on the wall clock, and from CPU
time). The default campaign is CPU-bound: each worker's start-up (imports, MuJoCo, numba's cache;
a few seconds of CPU) is paid once per worker, so with ``W`` seconds of simulation in all the
best wall-clock efficiency is ``(S + W) / (2 S + W)``: 90 % needs ``W >= 8 S``; 100 detumble
runs of 30 s are about 110 s of CPU. About 12 minutes on an idle 2-CPU machine (both engines).
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

CAMPAIGN = """\
name: bench
scenario: detumble
overrides: {{duration_s: {duration}}}
samples: {samples}
seed: 7
dispersions:
  dual_arm.target.mass_kg: {{dist: uniform, low: 150.0, high: 250.0}}
metrics: [momentum_reduction]
"""

TARGET_EFFICIENCY = 0.90
TARGET_OVERHEAD_S = {"local": 0.1, "ray": 0.3, "ray-running": 0.3}
RUNNING = "ray-running"  # Ray on a cluster started before the campaign (as with --address), workers warm


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _one(camp, engine: str, workers: int) -> dict:
    from tsrsim.campaign import run_campaign
    from tsrsim.campaign.store import read_results

    running = engine == RUNNING
    if running:  # a cluster started before the campaign, its workers warm (one task each, untimed)
        import dataclasses

        import ray

        from tsrsim.campaign.runner import init_ray

        init_ray(workers)
    try:
        if running:
            with tempfile.TemporaryDirectory() as d:
                run_campaign(dataclasses.replace(camp, samples=workers), Path(d) / "warm", engine="ray",
                             workers=workers)
        with tempfile.TemporaryDirectory() as d:
            cpu0 = _children_cpu()
            res = run_campaign(camp, Path(d) / "out", engine="ray" if running else engine, workers=workers)
            cpu = _children_cpu() - cpu0  # (the local engine's workers are joined: their CPU is in)
            busy = sum(read_results(res.out).column("wall_time_s").to_pylist())
    finally:
        if running:
            ray.shutdown()
    out = {"wall": res.wall_time_s, "over": (res.wall_time_s * workers - busy) / res.n_rows}
    if engine == "local":
        out["cpu"] = cpu
        out["util"] = cpu / (res.wall_time_s * workers)
    return out


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--engines", default="local,ray,ray-running")
    args = ap.parse_args()
    from tsrsim.campaign import load_campaign

    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "bench.yaml"
        p.write_text(CAMPAIGN.format(duration=args.duration, samples=args.samples))
        camp = load_campaign(p)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {os.cpu_count()} CPUs; "
          f"{args.samples} samples of {args.duration:g} s, {args.repeats} repeats")
    runs: dict[tuple[str, int], list[dict]] = {}
    engines = []
    for engine in args.engines.split(","):
        if engine.startswith("ray"):
            try:
                import ray  # noqa: F401
            except ImportError:
                print("ray: not installed, skipped")
                continue
        engines.append(engine)
        for rep in range(args.repeats):
            for workers in (1, 2):  # interleaved: the load drifts over both alike
                try:
                    r = _one(camp, engine, workers)
                except Exception as exc:  # (a Ray cluster that does not start on a loaded machine)
                    print(f"{engine} {workers} worker(s): failed: {exc}")
                    continue
                cpu = f", worker CPU {r['cpu']:.2f} s (utilisation {r['util']:.0%})" if "cpu" in r else ""
                print(f"  {engine} {workers} worker(s), repeat {rep}: {r['wall']:.2f} s, overhead/sample "
                      f"{r['over']:.3f} s{cpu}; load {os.getloadavg()[0]:.2f}", flush=True)
                runs.setdefault((engine, workers), []).append(r)
    verdicts = []
    for engine in engines:
        for workers in (1, 2):
            rs = runs.get((engine, workers), [])
            if not rs:
                continue
            ws, ov = [r["wall"] for r in rs], [r["over"] for r in rs]
            print(f"{engine:<6} {workers} worker(s): wall min {min(ws):7.2f} s median {statistics.median(ws):7.2f} s | "
                  f"{args.samples / min(ws):6.2f} samples/s | overhead/sample min {min(ov):.3f} s "
                  f"median {statistics.median(ov):.3f} s")
        one, two = runs.get((engine, 1), []), runs.get((engine, 2), [])
        pairs = list(zip(one, two))  # (the same repeat: side by side)
        if not pairs:
            continue
        eff = [a["wall"] / (2 * b["wall"]) for a, b in pairs]
        best = max(eff)
        print(f"{engine:<6} parallel efficiency, wall clock (per repeat): {', '.join(f'{e:.0%}' for e in eff)}")
        verdicts.append(f"TARGET {engine} parallel efficiency >= {TARGET_EFFICIENCY:.0%} (wall clock): "
                        f"{_verdict(best >= TARGET_EFFICIENCY)} (best {best:.0%}, median {statistics.median(eff):.0%})")
        if all("cpu" in a and "cpu" in b for a, b in pairs):
            work = [a["cpu"] / b["cpu"] for a, b in pairs]
            u1 = ", ".join(f"{a['util']:.0%}" for a, _ in pairs)
            u2 = ", ".join(f"{b['util']:.0%}" for _, b in pairs)
            print(f"{engine:<6} parallel efficiency from CPU time, CPU(1)/CPU(2) (per repeat): "
                  f"{', '.join(f'{w:.0%}' for w in work)}; utilisation 1 worker {u1}, 2 workers {u2}")
            verdicts.append(f"TARGET {engine} parallel efficiency >= {TARGET_EFFICIENCY:.0%} (from CPU time, load "
                            f"removed): {_verdict(max(work) >= TARGET_EFFICIENCY)} (best {max(work):.0%})")
        ovs = [r["over"] for r in one + two]
        target = TARGET_OVERHEAD_S[engine]
        verdicts.append(f"TARGET {engine} overhead per sample <= {target:g} s: {_verdict(min(ovs) <= target)} "
                        f"(min {min(ovs):.3f} s, median {statistics.median(ovs):.3f} s)")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"benchmark {time.perf_counter() - t_start:.0f} s")
    for v in verdicts:
        print(v)


if __name__ == "__main__":
    main()
