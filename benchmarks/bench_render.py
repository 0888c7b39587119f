"""Speed of ``tsrsim render``: frames per second at 640x480, in one run, side by side.

    MUJOCO_GL=egl python benchmarks/bench_render.py [--log F.mcap] [--frames 90] [--repeat 3]
    MUJOCO_GL=egl taskset -c 0 python benchmarks/bench_render.py      # one core

Without ``--log`` it first logs a short capture run (``vbar_capture``, 35-38 s: the gripper,
the handle and contact forces in view). Then, alternately, best and median of ``--repeat``:

* ``mujoco-default``: a bare ``mujoco.Renderer`` frame of the default camera with MuJoCo's
  default quality (shadows, reflections, 4x multisampling);
* ``frame``: a frame as ``tsrsim render`` makes it (fast quality, markers, every overlay);
* ``mp4``: the whole command, ``render_log`` to an H.264 MP4 (state, frame, encoder).

Wall time (the GL rasteriser's threads and the ffmpeg process are not this process's CPU
time). The machine's load average is printed: on a shared machine, compare the rows of one run.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import tsrsim.render as R  # noqa: E402
from tsrsim.analysis.replay import load_embedded  # noqa: E402
from tsrsim.systems import make_system  # noqa: E402


def make_log(path: Path, t_end: float) -> None:
    from tsrsim.core.loop import Simulation
    from tsrsim.scenario import load_scenario

    Simulation(load_scenario("vbar_capture", {"duration_s": t_end})).run(path)


def bench_default(system, spec, times, states) -> float:
    m = system.model
    r = mujoco.Renderer(m, 480, 640)
    cam = spec.cameras[0] if spec.cameras else -1
    t0 = time.perf_counter()
    for t in times:
        states.set_state(system.data, t)
        R.kinematics(m, system.data)
        r.update_scene(system.data, cam)
        r.render()
    wall = time.perf_counter() - t0
    r.close()
    return len(times) / wall


def bench_frame(system, spec, times, states) -> float:
    fr = R.FrameRenderer(system, spec)
    t0 = time.perf_counter()
    for t in times:
        states.set_state(system.data, t)
        R.kinematics(system.model, system.data)
        fr.render(R.Frame(float(t), system, states.samples(float(t))))
    wall = time.perf_counter() - t0
    fr.close()
    return len(times) / wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", help="a tsrsim log (default: a capture run logged to a temporary file)")
    ap.add_argument("--from", dest="t_from", type=float, default=35.0)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    tmp = tempfile.TemporaryDirectory()
    log = Path(args.log) if args.log else Path(tmp.name) / "capture.mcap"
    if not args.log:
        make_log(log, args.t_from + args.frames / 30.0 + 0.1)
    t_to = args.t_from + (args.frames - 1) / 30.0
    results: dict[str, list[float]] = {"mujoco-default": [], "frame": [], "mp4": []}
    for _ in range(args.repeat):
        # a fresh model from the log each time (the fast path changes the renderer's copy)
        for name in ("mujoco-default", "frame"):
            scenario, model, _xml, reader, _src = load_embedded(log)
            system = make_system(scenario, model=model)
            spec = R.render_spec(system)
            states = R.LoggedStates(reader, model, system.state_topic,
                                    [n for o in spec.overlays.values() for n in o.needs])
            times = np.linspace(args.t_from, t_to, args.frames)
            fn = bench_default if name == "mujoco-default" else bench_frame
            results[name].append(fn(system, spec, times, states))
        rep = R.render_log(log, Path(tmp.name) / "out.mp4", t_from=args.t_from, t_to=t_to, progress=False)
        results["mp4"].append(rep["frames"] / rep["wall_s"])
    cpus = len(os.sched_getaffinity(0))
    print(f"640x480, {args.frames} frames from t = {args.t_from:g} s of {log.name}; {cpus} CPU(s) allowed; "
          f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}; {args.repeat} repeats")
    print(f"{'':16s} {'best':>8s} {'median':>8s}  frames/s (wall)")
    for name, v in results.items():
        print(f"{name:16s} {max(v):8.1f} {statistics.median(v):8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
