"""Start-up figures of the ``tsrsim`` command (issue 11's targets), whole processes.

    python benchmarks/bench_startup.py [--runs 5] [--cold-runs 2] [--skip-cold]

Each command runs ``--runs`` times after one warm-up (not counted), in a fresh interpreter;
printed: wall and CPU seconds (user + sys of the finished child, from ``resource``), min and
median. "cold" runs get an empty numba cache each (``NUMBA_CACHE_DIR`` set to a new
directory: what a first run after a fresh install sees); "warm" ones share the cache the
first run filled. "import mujoco" runs with the caller's MUJOCO_GL (unset: GLFW is probed);
the row after it with MUJOCO_GL=disable, which ``tsrsim run`` sets (docs/decisions/0281).
Targets: ``tsrsim --version`` <= 0.5 s; a warm ``tsrsim run detumble
--duration 0.1`` <= 1.0 s; its cold run <= 2 s more than a warm one. On a shared machine
the wall figures carry the others' load: compare the CPU column, and against the bare
interpreter of the first row. The last lines print each target beside its measured figure.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

PY = sys.executable
# numba's start-up in a process (its first compilation or cache load), paid by whatever numba
# function comes first: here a kernel of the callback's module, on empty arrays
_FIRST_KERNEL = ("import numpy as np; from tsrsim.core import _external_kernels as k; z = np.zeros((0, 6)); "
                 "i = np.zeros(0, dtype=np.int64); k._project_wrenches(i, i, i, z, z, z, z, z, np.zeros(0))")


def _once(cmd, env: dict, cwd: str) -> tuple[float, float]:
    if isinstance(cmd, tuple):  # (extra environment, command)
        env, cmd = {**env, **cmd[0]}, cmd[1]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def measure(cmd: list[str], runs: int, cold: bool, cwd: str, cache: str) -> tuple[list[float], list[float]]:
    walls, cpus = [], []
    for i in range(runs + (0 if cold else 1)):
        env = dict(os.environ)
        env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(dir=cwd, prefix="numba-cold-") if cold else cache
        wall, cpu = _once(cmd, env, cwd)
        if cold or i > 0:  # warm: the first run fills the cache (not counted)
            walls.append(wall)
            cpus.append(cpu)
    return walls, cpus


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--cold-runs", type=int, default=2, help="runs with an empty numba cache (each compiles "
                                                              "everything: slow)")
    ap.add_argument("--skip-cold", action="store_true", help="no runs with an empty numba cache")
    args = ap.parse_args()
    tsrsim = [PY, "-m", "tsrsim"]
    with tempfile.TemporaryDirectory(prefix="tsrsim-startup-") as tmp:
        cache = os.path.join(tmp, "numba-warm")
        log = os.path.join(tmp, "run.mcap")
        rows = [
            ("python -c pass (the interpreter alone)", [PY, "-c", "pass"], False),
            ("tsrsim --version", tsrsim + ["--version"], False),
            ("tsrsim --help", tsrsim + ["--help"], False),
            ("import mujoco", [PY, "-c", "import mujoco"], False),
            ("import mujoco, MUJOCO_GL=disable (tsrsim run)", ({"MUJOCO_GL": "disable"}, [PY, "-c", "import mujoco"]),
             False),
            ("import numba", [PY, "-c", "import numba"], False),
            ("numba's first use: one cached kernel", [PY, "-c", _FIRST_KERNEL], False),
            ("... and then the orbital passive callback", [PY, "-c", _FIRST_KERNEL + "; k.passive_callback()"],
             False),
            ("... its build with the analytic contact", [PY, "-c", _FIRST_KERNEL + "; k.passive_callback('tsrsim.systems.tsr.contact:_analytic_kernel')"],
             False),
            ("tsrsim run detumble --duration 0.1", tsrsim + ["run", "detumble", "--duration", "0.1", "--out", log],
             False),
            ("tsrsim run vbar_capture --duration 0.1", tsrsim + ["run", "vbar_capture", "--duration", "0.1",
                                                                  "--out", log], False),
            ("tsrsim summary of that log", tsrsim + ["summary", log], False),
        ]
        compiled = [name for name, _, _ in rows[7:-1]]  # the rows a cold run repeats
        if not args.skip_cold:
            rows += [(name, cmd, True) for name, cmd, _ in rows[7:-1]]
        version, detumble = "tsrsim --version", "tsrsim run detumble --duration 0.1"
        print(f"{'command':<46} {'cache':<5} {'wall min':>9} {'wall med':>9} {'cpu min':>8} {'cpu med':>8}")
        medians = {}
        for name, cmd, cold in rows:
            walls, cpus = measure(cmd, args.cold_runs if cold else args.runs, cold, tmp, cache)
            medians[(name, cold)] = statistics.median(cpus)
            print(f"{name:<46} {'cold' if cold else 'warm':<5} {min(walls):9.3f} {statistics.median(walls):9.3f} "
                  f"{min(cpus):8.3f} {statistics.median(cpus):8.3f}")
        if not args.skip_cold:
            for name in compiled:
                print(f"first run after install, cpu median, cold - warm: {name}: "
                      f"{medians[(name, True)] - medians[(name, False)]:+.3f} s")
        print(f"load average at the end: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
        targets = [(f"{version} <= 0.5 s (cpu median)", medians[(version, False)], 0.5),
                   (f"warm {detumble} <= 1.0 s (cpu median)", medians[(detumble, False)], 1.0)]
        if not args.skip_cold:
            for name in (detumble, "tsrsim run vbar_capture --duration 0.1"):
                targets.append((f"first {name} after install <= warm + 2 s (cpu medians)",
                                medians[(name, True)] - medians[(name, False)], 2.0))
        for what, value, bound in targets:
            print(f"target: {what:<78} measured {value:7.3f} s  {'met' if value <= bound else 'NOT met'}")


if __name__ == "__main__":
    main()
