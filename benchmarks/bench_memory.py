"""Peak memory (RSS) of a long logged run and of the summary of its log.

    python benchmarks/bench_memory.py [--scenario detumble] [--durations 300 3000]

For each simulated duration D, in a fresh process each:

* ``tsrsim run <scenario> --duration D`` (default options, the summary printed: it is computed
  during the run, tsrsim.analysis.summary);
* ``tsrsim summary`` of that log (streamed chunk by chunk);

and the growth of each peak per simulated second between the two longest durations. Peak RSS is the child's ``ru_maxrss`` (``os.wait4``). Targets (issue 11): both
<= 300 MB at 3000 s of detumble.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def peak_rss_mb(cmd: list[str]) -> tuple[float, float, str]:
    """(peak RSS in MB, wall s, stdout) of ``cmd`` run to completion."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    out = p.stdout.read().decode()
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {p.returncode}")
    kb = usage.ru_maxrss if sys.platform != "darwin" else usage.ru_maxrss / 1024
    return kb / 1024, time.perf_counter() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="detumble")
    ap.add_argument("--durations", type=float, nargs="+", default=[300.0, 3000.0], metavar="S")
    ap.add_argument("--keep", metavar="DIR", help="keep the logs in DIR")
    args = ap.parse_args(argv)
    py = [sys.executable, "-m", "tsrsim"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(args.keep or tmp)
        where.mkdir(parents=True, exist_ok=True)
        for d in sorted(args.durations):
            log = where / f"{args.scenario}_{d:g}s.mcap"
            run_mb, run_s, out = peak_rss_mb([*py, "run", args.scenario, "--duration", repr(d), "--out", str(log)])
            assert "momentum_reduction" in out or "duration_s" in out, "no summary printed"
            sum_mb, sum_s, _ = peak_rss_mb([*py, "summary", str(log)])
            rows.append((d, run_mb, run_s, sum_mb, sum_s, log.stat().st_size / 1e6))
            print(f"{args.scenario} {d:g} s: run peak RSS {run_mb:7.1f} MB ({run_s:.0f} s wall), "
                  f"summary peak RSS {sum_mb:7.1f} MB ({sum_s:.1f} s wall), log {rows[-1][5]:.1f} MB", flush=True)
    if len(rows) > 1:  # between the two longest (the shortest may include a first compilation)
        (d0, r0, _, s0, _, _), (d1, r1, _, s1, _, _) = rows[-2], rows[-1]
        print(f"growth per simulated second ({d0:g} s -> {d1:g} s): run {(r1 - r0) / (d1 - d0) * 1e3:.2f} kB/s, "
              f"summary {(s1 - s0) / (d1 - d0) * 1e3:.2f} kB/s")
    for d, run_mb, _, sum_mb, _, _ in rows:
        if args.scenario == "detumble" and d == 3000.0:  # issue 11's targets name this run
            for what, mb in (("tsrsim run detumble --duration 3000", run_mb), ("tsrsim summary of its log", sum_mb)):
                print(f"target (issue 11): {what} <= 300 MB: measured {mb:.1f} MB  "
                      f"{'met' if mb <= 300 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
