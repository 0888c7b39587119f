"""A run's summary metrics, computed from its per-step records as they are made.

One implementation per system (its plug-in's ``metrics``, a :class:`Metrics` subclass)
consumes batches of records: per chunk of the log, topic -> :class:`tsrsim.io.log.Columns`.
During a run the loop feeds it live (:meth:`tsrsim.io.log.LogWriter.tap`), so
``RunResult.summary`` needs no re-reading; ``tsrsim summary FILE`` feeds it the same batches
streamed from the file (:meth:`tsrsim.io.log.LogReader.batches`), memory bounded by a chunk
(docs/decisions/0241-metrics-during-the-run.md). A system without metrics gets the common
ones of :class:`Metrics`.
"""
from __future__ import annotations

import math

import numpy as np

from tsrsim.errors import LogError
from tsrsim.io.log import Columns, LogReader, read_log

#: the metadata record the loop writes when a run ends (its status)
RUN_END_METADATA = "tsrsim_run_end"


class Metrics:
    """The common metrics of any system: ``duration_s`` (first to last message), and for a
    ``/<system>/command`` topic with a ``u`` dict of actuators, the peak |u| and the total
    variation per second of each (a chattering measure).

    A system's metrics subclass this: :attr:`topics` are the topics it reads (None: all),
    :meth:`update` takes a chunk's batches (topic -> Columns, the arrays valid during the
    call; the topics of one control step may straddle two chunks), :meth:`result` the dict.
    Memory stays bounded: running values, not the records.
    """

    topics: tuple[str, ...] | None = None
    command_keys = ("command_peak", "command_total_variation")
    #: units of the metrics whose names do not end in theirs (shown by ``tsrsim summary`` and
    #: ``tsrsim run``): ``{name: unit}``, "" for a dimensionless number
    units: dict[str, str] = {}

    def __init__(self, metadata: dict[str, dict[str, str]]):
        self.metadata = metadata
        self.system = metadata.get("tsrsim", {}).get("system", "")
        self.command_topic = f"/{self.system}/command"
        self._t_first = self._t_last = None
        self._names = None  # actuators
        self._peak = self._tv = self._u_last = None
        self._tu = [None, None]  # first and last command time, s

    def wants(self) -> tuple[str, ...] | None:
        """The topics to feed (``topics`` and the command topic)."""
        return None if self.topics is None else (*self.topics, self.command_topic)

    def update(self, batches: dict[str, Columns]) -> None:
        for c in batches.values():
            if len(c):
                a, b = int(c.t_ns[0]), int(c.t_ns[-1])
                self._t_first = a if self._t_first is None else min(self._t_first, a)
                self._t_last = b if self._t_last is None else max(self._t_last, b)
        cmd = batches.get(self.command_topic)
        if cmd is not None and len(cmd):
            self._command(cmd)

    def _command(self, c: Columns) -> None:
        if self._names is None:
            self._names = c.names("u")
            if not self._names:
                return
            self._peak = np.zeros(len(self._names))
            self._tv = np.zeros(len(self._names))
        if not self._names:
            return
        u = np.stack([c[f"u.{n}"] for n in self._names], axis=1)
        t = c["t"] if "t" in c else c.t_ns * 1e-9
        np.maximum(self._peak, np.max(np.abs(u), axis=0), out=self._peak)
        if self._u_last is not None:
            self._tv += np.abs(u[0] - self._u_last)
        self._tv += np.sum(np.abs(np.diff(u, axis=0)), axis=0)
        self._u_last = u[-1].copy()
        if self._tu[0] is None:
            self._tu[0] = float(t[0])
        self._tu[1] = float(t[-1])

    def duration(self) -> float:
        return (self._t_last - self._t_first) / 1e9 if self._t_first is not None else 0.0

    def command_metrics(self) -> dict:
        """Peak |u| and total variation per second per actuator ({} without commands)."""
        if not self._names:
            return {}
        span = self._tu[1] - self._tu[0]
        tv = self._tv / span if span > 0 else np.zeros(len(self._names))
        peak_key, tv_key = self.command_keys
        return {peak_key: {n: float(v) for n, v in zip(self._names, self._peak)},
                tv_key: {n: float(v) for n, v in zip(self._names, tv)}}

    def result(self) -> dict:
        return {"duration_s": self.duration(), **self.command_metrics()}


class SettleTime:
    """The time after which |err| stays within ``band`` to the end, fed in batches: the first
    time if never outside, None if outside at the end. ``strict``: within means ``< band``
    (else ``<= band``); NaN is outside. ``err`` (n,) or (n, k) with ``band`` broadcast."""

    def __init__(self, band, strict: bool = False):
        self.band, self.strict = band, strict
        self.t0 = None
        self.settle = None
        self.pending = False  # the last row seen was outside: the settle time is the next row's

    def update(self, t: np.ndarray, err: np.ndarray) -> None:
        if not len(t):
            return
        if self.t0 is None:
            self.t0 = self.settle = float(t[0])
        a = np.abs(err)
        outside = ~(a < self.band) if self.strict else ~(a <= self.band)
        if outside.ndim > 1:
            outside = np.any(outside, axis=1)
        if self.pending:
            self.settle, self.pending = float(t[0]), False
        hits = np.flatnonzero(outside)
        if hits.size:
            last = int(hits[-1])
            if last + 1 < len(t):
                self.settle = float(t[last + 1])
            else:
                self.pending = True

    def result(self):
        return None if self.pending or self.t0 is None else self.settle


def make_metrics(metadata: dict[str, dict[str, str]]) -> Metrics:
    """The metrics of the system named in ``metadata`` (its plug-in's, or the common ones)."""
    from tsrsim import systems

    system = metadata.get("tsrsim", {}).get("system")
    try:
        ref = systems.get(system).metrics
    except systems.UnknownSystemError:
        raise LogError(f"unknown system {system!r} in metadata") from None
    return (systems.load(ref) if ref else Metrics)(metadata)


def assemble(metadata: dict[str, dict[str, str]], metrics: Metrics, *, truncated: bool,
             status: str | None) -> dict:
    """The summary dict: the run's names, status, whether the log is truncated, the metrics
    (non-finite numbers as None)."""
    meta = metadata.get("tsrsim", {})
    out = {"scenario": meta.get("scenario"), "system": meta.get("system"), "controller": meta.get("controller"),
           "status": status, "truncated": truncated}
    out.update(metrics.result())
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def summarize_log(log: LogReader) -> dict:
    """Metrics of the run in ``log``, streamed chunk by chunk (see the module docstring)."""
    if log.metadata.get("tsrsim") is None:
        raise LogError(f"{log.path}: no 'tsrsim' metadata record; not a tsrsim log")
    try:
        metrics = make_metrics(log.metadata)
    except LogError as exc:
        raise LogError(f"{log.path}: {exc}") from None
    try:
        for batch in log.batches(metrics.wants()):
            metrics.update(batch)
    except LogError as exc:  # a message its schema or the metrics do not accept: named, one line
        raise LogError(str(exc) if str(exc).startswith(str(log.path)) else f"{log.path}: {exc}") from None
    try:
        out_metrics = assemble(log.metadata, metrics, truncated=log.truncated,
                               status=log.metadata.get(RUN_END_METADATA, {}).get("status"))
    except LogError as exc:
        raise LogError(f"{log.path}: {exc}") from None
    return out_metrics


def summarize(path) -> dict:
    """Metrics of the run logged in ``path`` (a dict of JSON-ready values)."""
    return summarize_log(read_log(path))


def units_of(metrics: dict) -> dict[str, str]:
    """The units of the summary's metrics whose names do not end in one (their system's
    ``Metrics.units``; "" for a dimensionless number); {} for an unknown system."""
    from tsrsim import systems

    try:
        ref = systems.get(metrics.get("system")).metrics
    except systems.UnknownSystemError:
        return {}
    return dict(getattr(systems.load(ref), "units", {}) if ref else {})


def format_table(metrics: dict, units: dict[str, str] | None = None) -> str:
    """A two-column plain-text table of ``metrics``, each number with its unit (``units``, by
    default the system's :attr:`Metrics.units`; names that end in a unit, ``_s``, ``_N``, ...,
    carry theirs)."""
    units = units_of(metrics) if units is None else units
    rows = []
    for k, v in metrics.items():
        if isinstance(v, float):
            s = f"{v:.6g}"
        elif isinstance(v, dict):
            s = ", ".join(f"{a}={b:.4g}" if isinstance(b, float) else f"{a}={b}" for a, b in v.items())
        else:
            s = str(v)
        if units.get(k) and v is not None and not isinstance(v, (bool, str)):
            s += f" {units[k]}" if isinstance(v, (int, float)) else f" ({units[k]})"
        rows.append((k, s))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {s}" for k, s in rows)
