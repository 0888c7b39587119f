"""One sample: its scenario, run, its row of the results table (in a worker process)."""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

_SUMMARY_NEEDS_LOG: bool | None = None  # learnt once per process (see _needs_log)


def flatten(summary: dict | None, prefix: str = "") -> dict:
    """A run's summary as flat columns: nested mappings dotted, lists indexed (``x[0]``)."""
    out = {}
    for k, v in (summary or {}).items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                out.update(flatten({f"[{i}]": x}, name) if isinstance(x, (dict, list, tuple)) else {f"{name}[{i}]": x})
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[name] = v
        else:  # numpy scalars
            out[name] = v.item() if hasattr(v, "item") else str(v)
    return out


def _needs_log(sc) -> bool:
    """Whether a run's summary needs its log: probed once per process on a one-step run of
    a separate simulation (so the sample's own simulation is untouched)."""
    global _SUMMARY_NEEDS_LOG
    if _SUMMARY_NEEDS_LOG is None:
        from tsrsim.core.loop import Simulation

        _SUMMARY_NEEDS_LOG = Simulation(sc).run(None, duration=sc.control.period_s).summary is None
    return _SUMMARY_NEEDS_LOG


def overrides_of(task: dict) -> dict:
    """The scenario overrides of a sample: the campaign's fixed ones, its dispersed values, its seed."""
    vals = {k: v for k, v in task["values"].items() if k != "scenario"}
    return {**task["overrides"], **vals, "seed": task["seed"]}


def run_task(task: dict) -> dict:
    """Run sample ``task`` (a dict from :func:`tsrsim.campaign.runner.tasks`) and return its row.
    Never raises for the sample's own failure: a bad value or a crash is status ``error``."""
    from tsrsim.campaign.spec import Condition

    t0 = time.perf_counter()
    row = {"sample": task["sample"], "seed": task["seed"], "status": "error", "error": None,
           "success": False, "t_end_s": None}
    row.update({f"set.{k}": v for k, v in task["values"].items()})
    metrics: dict = {}
    log_path, temp = None, False
    try:
        from tsrsim.core.loop import Simulation
        from tsrsim.scenario import load_scenario

        sc = load_scenario(task["scenario"], overrides_of(task))
        keep = task["keep_logs"]
        if keep != "none":
            log_path = Path(task["log_dir"]) / f"sample_{task['sample']:06d}.mcap"
        elif _needs_log(sc):
            fd, name = tempfile.mkstemp(prefix=f"tsrsim_sample_{task['sample']}_", suffix=".mcap")
            os.close(fd)
            log_path, temp = Path(name), True
        result = Simulation(sc).run(log_path)
        metrics = flatten(result.summary)
        row["status"], row["t_end_s"] = result.status, result.t_end
        if result.error is not None:
            row["error"] = str(result.error)
    except Exception as exc:  # the sample's failure is its row (a TsrsimError's message is one line)
        row["status"], row["error"] = "error", f"{type(exc).__name__}: {exc}".splitlines()[0]
    conditions = [Condition(**c) for c in task["success"]]
    row["success"] = row["status"] == "completed" and all(c.holds(metrics.get(c.metric)) for c in conditions)
    if log_path is not None and (temp or (task["keep_logs"] == "failures" and row["success"])):
        log_path.unlink(missing_ok=True)
    row.update({f"metric.{k}": v for k, v in metrics.items()})
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def init_worker() -> None:
    """A pool worker leaves Ctrl-C to the driver (which stops the pool)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("MUJOCO_GL", "egl")


def worker_loop(tasks, rows) -> None:
    """A campaign worker process: run each task from ``tasks`` and put its row on ``rows``,
    until a None (the sentinel)."""
    init_worker()
    while True:
        task = tasks.get()
        if task is None:
            return
        rows.put(run_task(task))
