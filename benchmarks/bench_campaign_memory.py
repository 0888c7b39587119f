"""The campaign driver's peak memory against the number of samples (issue 13's target: flat,
the table streamed to Parquet parts).

    python benchmarks/bench_campaign_memory.py [--samples 100 400 1600] [--duration 0.5] [--engine local]

For each N, in a fresh process: ``run_campaign`` of the detumble with its target mass dispersed
(``--duration`` s runs, logs off, 2 workers), then that process's own peak RSS (``VmHWM`` of
/proc/self/status: the driver alone; the workers are other processes), at the last row and at the
end (after the merge of the parts into results.parquet, which reads the whole table). Printed:
both for each N and their growth per 1,000 samples between the smallest and the largest N,
against the size of the table on disk.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, sys, tempfile
from pathlib import Path
sys.path.insert(0, {bench!r})
from bench_campaign import CAMPAIGN
from tsrsim.campaign import load_campaign, run_campaign
if __name__ == "__main__":
    d = Path(tempfile.mkdtemp())
    (d / "c.yaml").write_text(CAMPAIGN.format(duration={duration}, samples={samples}))
    def hwm_mb():
        return next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:")) / 1024
    during = []
    res = run_campaign(load_campaign(d / "c.yaml"), d / "out", engine={engine!r}, workers=2,
                       on_row=lambda row: during.append(hwm_mb()))
    size = sum(p.stat().st_size for p in (d / "out").rglob("*.parquet"))
    print(json.dumps({{"rows": res.n_rows, "peak_mb": hwm_mb(), "run_peak_mb": during[-1], "table_mb": size / 2**20,
                      "wall_s": res.wall_time_s}}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[100, 400, 1600])
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--engine", default="local")
    args = ap.parse_args()
    if not os.path.exists("/proc/self/status"):
        raise SystemExit("bench_campaign_memory: needs /proc (Linux)")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    results = []
    with tempfile.TemporaryDirectory() as d:
        script = Path(d) / "child.py"  # (a file: the local engine's spawned workers import __main__)
        for n in sorted(args.samples):
            script.write_text(CHILD.format(bench=str(ROOT / "benchmarks"), duration=args.duration, samples=n,
                                           engine=args.engine))
            out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            results.append(r)
            print(f"{args.engine}: {r['rows']:6d} samples: driver peak RSS {r['peak_mb']:7.1f} MB (until the last "
                  f"row {r['run_peak_mb']:7.1f} MB; then the merge into results.parquet), table "
                  f"{r['table_mb']:.2f} MB, wall {r['wall_s']:.1f} s", flush=True)
    lo, hi = results[0], results[-1]
    per_k = (hi["peak_mb"] - lo["peak_mb"]) / (hi["rows"] - lo["rows"]) * 1000
    run_k = (hi["run_peak_mb"] - lo["run_peak_mb"]) / (hi["rows"] - lo["rows"]) * 1000
    table_k = (hi["table_mb"] - lo["table_mb"]) / (hi["rows"] - lo["rows"]) * 1000
    print(f"growth of the driver's peak: {per_k:+.2f} MB per 1,000 samples; until the last row {run_k:+.2f} MB "
          f"(the table itself: {table_k:.2f} MB per 1,000 samples on disk)")


if __name__ == "__main__":
    main()
