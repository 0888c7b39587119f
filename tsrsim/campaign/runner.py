"""Running a campaign: the samples still missing from DIR, on an engine, streamed to the table.

Engines: ``local``, a pool of ``workers`` processes on this machine (spawned, so a worker
holds nothing of the driver); ``ray``, Ray tasks on a cluster (``ray.init()`` starts a local
one, ``address`` joins an existing one). Both run :func:`tsrsim.campaign.worker.run_task`, so
the table is the same, but for ``wall_time_s``.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Iterator

from tsrsim.campaign.sampling import samples
from tsrsim.campaign.spec import Campaign
from tsrsim.campaign.store import ResultStore
from tsrsim.campaign.worker import run_task
from tsrsim.errors import ScenarioError, TsrsimError

ENGINES = ("local", "ray")
KEEP_LOGS = ("none", "all", "failures")


class CampaignInterrupted(TsrsimError):
    """Ctrl-C: the table so far is written; running the campaign again resumes it."""

    exit_code = 130


class EngineError(TsrsimError):
    """The engine could not start (a Ray cluster that does not come up or cannot be joined)."""

    exit_code = 1


@dataclass
class CampaignRun:
    out: Path
    n_total: int
    n_before: int     # samples already in DIR (resumed)
    n_run: int        # samples run now
    n_success: int    # successes among all rows
    n_rows: int
    wall_time_s: float


def default_out(camp: Campaign) -> Path:
    return Path("runs") / "campaigns" / camp.name


def tasks(camp: Campaign, indices, keep_logs: str = "none", log_dir: Path | None = None) -> list[dict]:
    """The worker's input for the samples ``indices`` (plain data: picklable, Ray-serialisable)."""
    common = {"overrides": dict(camp.overrides), "keep_logs": keep_logs,
              "log_dir": str(log_dir) if log_dir else None,
              "success": [{"metric": c.metric, "op": c.op, "value": c.value} for c in camp.success]}
    return [{**common, **s} for s in samples(camp, indices)]


def _tasks_in_chunks(camp: Campaign, indices: list[int], keep_logs: str, log_dir: Path | None,
                     chunk: int = 4096) -> Iterator[dict]:
    """:func:`tasks` made ``chunk`` samples at a time (the driver holds a chunk, not the
    campaign's every task; a sample's task does not depend on the others asked with it)."""
    for a in range(0, len(indices), chunk):
        yield from tasks(camp, indices[a:a + chunk], keep_logs, log_dir)


def versions(engine: str) -> dict:
    from tsrsim.core.loop import versions as run_versions

    out = dict(run_versions())
    for mod in ("pyarrow", "ray") if engine == "ray" else ("pyarrow",):
        try:
            out[mod] = __import__(mod).__version__
        except ImportError:
            pass
    return out


def _comparable(data: dict, sampling: str) -> dict:
    d = {k: v for k, v in data.items() if k not in ("source",)}
    if sampling == "random":  # rows do not depend on the number of samples: extending is allowed
        d.pop("samples", None)
        d.pop("n_total", None)
    return d


def _check_folder(camp: Campaign, out: Path) -> None:
    meta = out / "campaign.json"
    if not meta.exists():
        return
    try:
        old = json.loads(meta.read_text())["campaign"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TsrsimError(f"{meta}: not a campaign record ({exc}); give another --out") from None
    new = json.loads(json.dumps(camp.to_data()))
    a, b = _comparable(old, camp.sampling), _comparable(new, camp.sampling)
    if a != b:
        key = next(k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k))
        raise TsrsimError(f"{out}: holds the results of another campaign (key '{key}' differs: "
                          f"{old.get(key)!r} there, {new.get(key)!r} now); give another --out")


def _local(todo: Iterator[dict], n_todo: int, workers: int):
    """The samples on ``workers`` spawned processes; their rows in completion order.

    Not multiprocessing.Pool: its terminate() can hang for good when its worker handler
    replaces a worker it has just terminated (seen here when a campaign is interrupted). Here
    the tasks are fed as rows come back (at most two in flight per worker), every worker exits
    on its sentinel, and on an interrupt (or when the consumer stops) every worker is
    terminated and joined, killed after 5 s: no process outlives the campaign."""
    import multiprocessing as mp

    from tsrsim.campaign.worker import worker_loop

    ctx = mp.get_context("spawn")
    tasks_q, rows_q = ctx.SimpleQueue(), ctx.SimpleQueue()
    n = max(1, min(workers, n_todo))
    procs = [ctx.Process(target=worker_loop, args=(tasks_q, rows_q), daemon=True) for _ in range(n)]
    for proc in procs:
        proc.start()
    pending = iter(todo)

    def feed(k: int) -> None:
        for _ in range(k):
            task = next(pending, None)
            tasks_q.put(task)  # (None: a worker's sentinel)

    finished = False
    try:
        feed(2 * n)
        for _ in range(n_todo):
            while rows_q.empty():
                if not any(proc.is_alive() for proc in procs):
                    raise TsrsimError("campaign: every worker process ended before the campaign did "
                                      f"(exit codes {[proc.exitcode for proc in procs]})")
                time.sleep(0.02)
            yield rows_q.get()
            feed(1)
        finished = True
    finally:
        if finished:
            for _ in range(n):
                tasks_q.put(None)
            for proc in procs:
                proc.join(5)
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join(5)
            if proc.is_alive():
                proc.kill()
                proc.join()


def init_ray(workers: int, address: str | None = None) -> bool:
    """Start a local Ray cluster of ``workers`` CPUs for campaign tasks (or join the one at
    ``address``) unless Ray is initialised already; whether it was started here."""
    try:
        import ray
    except ImportError:
        raise TsrsimError("--engine ray needs Ray: pip install 'tsrsim[ray]'") from None
    if ray.is_initialized():
        return False
    import os

    # Workers of a local cluster import tsrsim from where the driver does.
    path = os.pathsep.join(p for p in sys.path if p)
    kwargs = {"address": address} if address else {"num_cpus": workers}
    if not address:
        # Ray runs its workers 15 nice levels below the driver (to keep a busy driver
        # responsive); a campaign's driver only waits, its workers are the work: they run
        # at the driver's priority, as the local engine's do (docs/decisions/0357).
        os.environ.setdefault("RAY_worker_niceness", "0")
    try:
        ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR",
                 runtime_env={"env_vars": {"PYTHONPATH": path, "MUJOCO_GL": "egl"}} if not address else None,
                 **kwargs)
    except Exception as exc:  # (Ray raises plain Exceptions, ConnectionErrors, ...)
        where = f"join the Ray cluster at {address}" if address else "start a local Ray cluster"
        raise EngineError(f"--engine ray: could not {where}: {str(exc).splitlines()[0]}") from None
    return True


def _ray(todo: Iterator[dict], workers: int, address: str | None):
    started = init_ray(workers, address)
    import ray

    remote = ray.remote(num_cpus=1, max_retries=0)(run_task)
    pending: list = []
    queue = iter(todo)
    limit = max(2 * workers, 2)
    try:
        while True:
            pending.extend(remote.remote(task) for task in islice(queue, limit - len(pending)))
            if not pending:
                break
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield ray.get(ref)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def run_campaign(camp: Campaign, out: str | Path | None = None, *, engine: str = "local", workers: int = 2,
                 address: str | None = None, keep_logs: str = "none", progress: bool = False,
                 on_row=None) -> CampaignRun:
    """Run the samples of ``camp`` that ``out`` does not hold yet (all of them in a new folder).

    ``on_row(row)`` is called in the driver for each finished sample (a KeyboardInterrupt it
    raises stops the campaign as Ctrl-C does). On Ctrl-C the rows so far are written to
    ``results.parquet`` and :class:`CampaignInterrupted` is raised."""
    if engine not in ENGINES:
        raise ScenarioError("--engine", "", f"expected one of: {', '.join(ENGINES)}, got {engine!r}")
    if keep_logs not in KEEP_LOGS:
        raise ScenarioError("--keep-logs", "", f"expected one of: {', '.join(KEEP_LOGS)}, got {keep_logs!r}")
    if not isinstance(workers, int) or workers < 1:
        raise ScenarioError("--workers", "", f"expected an integer >= 1, got {workers!r}")
    out = default_out(camp) if out is None else Path(out)
    _check_folder(camp, out)
    out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out)
    done = store.done()
    todo_idx = [i for i in range(camp.n_total) if i not in done]
    log_dir = out / "logs" if keep_logs != "none" else None
    if log_dir:
        log_dir.mkdir(exist_ok=True)
    meta = {"campaign": camp.to_data(), "engine": engine, "workers": workers, "address": address,
            "keep_logs": keep_logs, "versions": versions(engine),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "resumed_with": len(done & set(range(camp.n_total))),
            "machine": _machine()}
    (out / "campaign.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    set_cols = list(camp.dispersions)
    t0 = time.perf_counter()
    n_run = n_ok = 0
    bar = _bar(len(todo_idx)) if progress else None
    checked = False
    todo = _tasks_in_chunks(camp, todo_idx, keep_logs, log_dir)  # (made as the workers take them)
    try:
        if todo_idx:
            rows = _local(todo, len(todo_idx), workers) if engine == "local" else _ray(todo, workers, address)
            # (closed in the finally below: ending the workers must not wait for the garbage collector)
            for row in rows:
                if row["status"] == "interrupted":  # (a worker stopped from outside): no row, rerun on resume
                    raise KeyboardInterrupt
                if not checked and row["status"] == "completed":
                    _check_metrics(camp, row)
                    checked = True
                store.add(row)
                n_run += 1
                n_ok += bool(row["success"])
                if bar is not None:
                    bar.set_postfix_str(f"success {n_ok}/{n_run} ({100.0 * n_ok / n_run:.0f} %)", refresh=False)
                    bar.update(1)
                if on_row is not None:
                    on_row(row)
    except KeyboardInterrupt:
        n_rows = store.merge(set_cols)
        raise CampaignInterrupted(f"interrupted: {n_rows} of {camp.n_total} samples in {store.path}; "
                                  f"run the campaign again with --out {out} to run the rest") from None
    finally:
        if todo_idx:
            rows.close()  # the engine's workers ended (an interrupt, a bad metric, or the last row)
        if bar is not None:
            bar.close()
    n_rows = store.merge(set_cols)
    n_success = store.successes()
    wall = time.perf_counter() - t0
    meta.update({"finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "wall_time_s": wall, "samples_run": n_run,
                 "load_average_end": _machine()["load_average"]})
    (out / "campaign.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return CampaignRun(out=out, n_total=camp.n_total, n_before=camp.n_total - len(todo_idx), n_run=n_run,
                       n_success=n_success, n_rows=n_rows, wall_time_s=wall)


def _machine() -> dict:
    """The machine a campaign ran on: CPUs, the processor, the load average (1, 5, 15 min)."""
    import os
    import platform

    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except (OSError, AttributeError):  # (no load average on Windows)
        load = None
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"cpu_count": os.cpu_count(), "cpu": cpu, "load_average": load}


def _check_metrics(camp: Campaign, row: dict) -> None:
    """The first completed sample shows the summary's metrics: a success or report metric it
    does not have is the campaign file's error (a typo would otherwise fail every sample)."""
    have = sorted(k.removeprefix("metric.") for k in row if k.startswith("metric."))
    for where, names in (("success", [c.metric for c in camp.success]), ("metrics", list(camp.metrics))):
        for i, name in enumerate(names):
            if name not in have:
                raise ScenarioError(camp.source, f"{where}[{i}]" + (".metric" if where == "success" else ""),
                                    f"unknown metric {name!r}; the summary has: {', '.join(have)}")


def _bar(total: int):
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="sample", file=sys.stderr, leave=False)
