"""Campaign throughput: samples/s with 1 and 2 workers, on the local pool and on Ray (issue 13's
targets: parallel efficiency >= 90 % on 2 workers against 1; overhead per sample <= 0.1 s beyond
its simulation on the local engine, <= 0.3 s on Ray).

    python benchmarks/bench_campaign.py [--samples 16] [--duration 2.0] [--repeats 2] [--engines local,ray]

The campaign: the detumble with its target mass dispersed (``--duration`` s runs, logs off),
``--samples`` samples, run ``--repeats`` times per (engine, workers) in fresh output folders,
side by side in one process. Printed per configuration (min and median over the repeats):
the wall time of the whole ``run_campaign`` (pool or cluster start-up included), samples/s,
and the overhead per sample, ``(wall x workers - sum of the samples' own wall_time_s) / samples``
(start-up, scheduling, result collection and idle workers, spread over the samples). The
parallel efficiency is ``T(1 worker) / (2 T(2 workers))``. On a shared machine the figures carry
the others' load (printed): compare the ratios of one run.
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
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


def _one(camp, engine: str, workers: int) -> tuple[float, float]:
    from tsrsim.campaign import run_campaign
    from tsrsim.campaign.store import read_results

    with tempfile.TemporaryDirectory() as d:
        res = run_campaign(camp, Path(d) / "out", engine=engine, workers=workers)
        busy = sum(read_results(res.out).column("wall_time_s").to_pylist())
    return res.wall_time_s, (res.wall_time_s * workers - busy) / res.n_rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--engines", default="local,ray")
    args = ap.parse_args()
    from tsrsim.campaign import load_campaign

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "bench.yaml"
        p.write_text(CAMPAIGN.format(duration=args.duration, samples=args.samples))
        camp = load_campaign(p)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {os.cpu_count()} CPUs; "
          f"{args.samples} samples of {args.duration:g} s, {args.repeats} repeats")
    walls: dict[tuple[str, int], list[float]] = {}
    for engine in args.engines.split(","):
        if engine == "ray":
            try:
                import ray  # noqa: F401
            except ImportError:
                print("ray: not installed, skipped")
                continue
        for rep in range(args.repeats):
            for workers in (1, 2):  # interleaved: the load drifts over both alike
                try:
                    wall, over = _one(camp, engine, workers)
                except Exception as exc:  # (a Ray cluster that does not start on a loaded machine)
                    print(f"{engine} {workers} worker(s): failed: {exc}")
                    continue
                print(f"  {engine} {workers} worker(s), repeat {rep}: {wall:.2f} s, overhead/sample {over:.3f} s",
                      flush=True)
                walls.setdefault((engine, workers), []).append(wall)
                walls.setdefault((engine, workers, "over"), []).append(over)
    for key, ws in walls.items():
        if len(key) == 3:
            continue
        engine, workers = key
        ov = walls[(engine, workers, "over")]
        print(f"{engine:<6} {workers} worker(s): wall min {min(ws):7.2f} s median {statistics.median(ws):7.2f} s | "
              f"{args.samples / min(ws):6.2f} samples/s | overhead/sample min {min(ov):.3f} s "
              f"median {statistics.median(ov):.3f} s")
        if workers == 2 and (engine, 1) in walls and len(walls[(engine, 1)]) == len(ws):
            eff = [a / (2 * b) for a, b in zip(walls[(engine, 1)], ws)]
            print(f"{engine:<6} parallel efficiency (same repeat): {', '.join(f'{e:.0%}' for e in eff)}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
