"""Figures of runs from their MCAP logs alone (``tsrsim plot``), equivalent to the seeds' figures.

One log gives the figures of that run; several logs (of one system) give the same figures with
the runs overlaid, plus the comparison figures (``min_runs > 1``). Each run keeps one colour in
every figure; the legend names the runs (``--label``, else ``<scenario> / <controller>`` from the
log's metadata), with ``(truncated)`` after a log the writer did not finish.

Library use (a notebook too)::

    from tsrsim.analysis.plotting import plot_logs
    paths = plot_logs(["runs/a.mcap", "runs/b.mcap"], "figures", labels=["A", "B"])

or :func:`load_runs` + :func:`plot_runs` for the report of skipped figures and notes.

Extension point: :data:`FIGURES` maps a system name (metadata ``tsrsim.system``) to its figures,
in output order. A figure is added with the decorator::

    @register_figure("tsr", "fig9_7_tether.png")
    def _tether(runs: Sequence[Run], notes: list[str]) -> Figure: ...

The function gets every run of the call (all of that system), returns a
:class:`matplotlib.figure.Figure`, appends a line to ``notes`` for each run it leaves out, and
raises :class:`SkipFigure` with the reason when no run has the data it needs.

Headless by construction: figures are :class:`~matplotlib.figure.Figure` objects drawn on an
explicit Agg canvas, never through ``pyplot``. So no display is needed and importing this module
does not switch the backend of the session it is imported into (``matplotlib.use("Agg")`` at
import would break a notebook's inline figures).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from tsrsim.errors import LogError, TsrsimError
from tsrsim.io.log import LogReader, read_log

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn: `tsrsim run` need not load it
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

__all__ = ["FIGURES", "FigureSpec", "PlotReport", "Run", "SkipFigure", "add_cli", "load_runs",
           "plot_logs", "plot_runs", "register_figure"]

DPI = 120
_ROW_HEIGHT_IN = 2.0


# --------------------------------------------------------------------------- runs
@dataclass
class Run:
    """One log to plot: its contents, legend label and colour (fixed across all figures)."""

    log: LogReader
    label: str
    color: str
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def path(self) -> Path:
        return Path(self.log.path)

    @property
    def meta(self) -> dict[str, str]:
        return self.log.metadata.get("tsrsim", {})

    @property
    def system(self) -> str:
        return self.meta.get("system", "")

    def has(self, topic: str) -> bool:
        """Whether the log holds at least one message on ``topic``."""
        return bool(self.log.messages.get(topic))

    def series(self, topic: str, key: str, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(t_s, values)`` of ``key`` on ``topic`` as floats (cached); ``width``: the length of a
        list-valued field, so that a topic without messages gives shape ``(0, width)``."""
        cache_key = (topic, key)
        if cache_key not in self._cache:
            if self.has(topic):
                t, v = self.log.series(topic, key)
                v = np.asarray(v, dtype=float)
            else:
                t, v = np.zeros(0), np.zeros((0, width) if width else 0)
            self._cache[cache_key] = (t, v)
        return self._cache[cache_key]

    def gain(self, name: str) -> np.ndarray | None:
        """Controller gain ``name`` from the metadata ``controller_gains`` (JSON), or None."""
        text = self.log.metadata.get("controller_gains", {}).get(name)
        if text is None:
            return None
        try:
            return np.asarray(json.loads(text), dtype=float)
        except (ValueError, TypeError):
            return None


def _default_label(log: LogReader) -> str:
    meta = log.metadata.get("tsrsim", {})
    return f"{meta.get('scenario', '?')} / {meta.get('controller', '?')}"


def _check_one_system(logs: Sequence[LogReader]) -> None:
    systems = {log.metadata["tsrsim"]["system"] for log in logs}
    if len(systems) > 1:
        which = ", ".join(f"{log.path} is {log.metadata['tsrsim']['system']}" for log in logs)
        raise TsrsimError(f"plot: cannot overlay logs of different systems ({which}); plot each system separately")


def load_runs(paths: Sequence[str | os.PathLike], labels: Sequence[str] | None = None) -> list[Run]:
    """Read the logs and label them; all must be tsrsim logs of one system.

    Raises:
      LogError: a log is missing, corrupt, or has no ``tsrsim`` metadata naming its system.
      TsrsimError: no paths, a label count that differs from the log count, or logs of
        different systems.
    """
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise TsrsimError("plot: give at least one log file")
    if labels is not None and len(labels) != len(paths):
        raise TsrsimError(f"plot: {len(labels)} label(s) for {len(paths)} log(s); give one --label per log, in order")
    logs = [read_log(p) for p in paths]
    for log in logs:
        if not log.metadata.get("tsrsim", {}).get("system"):
            raise LogError(f"{log.path}: no 'tsrsim' metadata naming the system; not a tsrsim run log")
    _check_one_system(logs)
    if labels is None:
        names = [_default_label(log) for log in logs]
        # Two runs of one scenario and controller (e.g. a parameter study): tell them apart by file.
        names = [f"{n} ({Path(log.path).name})" if names.count(n) > 1 else n for n, log in zip(names, logs)]
    else:
        names = list(labels)
    return [Run(log=log, label=name + (" (truncated)" if log.truncated else ""), color=f"C{i % 10}")
            for i, (log, name) in enumerate(zip(logs, names))]


# --------------------------------------------------------------------------- registry
class SkipFigure(Exception):
    """Raised by a figure function when no run has the data it needs; the message says why."""


FigureFn = Callable[[Sequence[Run], list], "Figure"]


@dataclass(frozen=True)
class FigureSpec:
    """A figure of one system: output file name, drawing function, runs needed (2+: a comparison)."""

    filename: str
    func: FigureFn
    min_runs: int = 1


FIGURES: dict[str, list[FigureSpec]] = {}
"""System name (metadata ``tsrsim.system``) -> its figures, in output order."""


def register_figure(system: str, filename: str, *, min_runs: int = 1) -> Callable[[FigureFn], FigureFn]:
    """Decorator adding a figure function to :data:`FIGURES` for ``system``."""
    if not filename.endswith(".png"):
        raise ValueError(f"filename: expected a .png name, found {filename!r}")

    def decorate(func: FigureFn) -> FigureFn:
        specs = FIGURES.setdefault(system, [])
        if any(s.filename == filename for s in specs):
            raise ValueError(f"system {system!r} already has a figure {filename!r}")
        specs.append(FigureSpec(filename, func, min_runs))
        return func

    return decorate


def _load_figures(system: str) -> None:
    """Import the modules that register ``system``'s figures (its plug-in's ``figures``)."""
    import importlib

    from tsrsim import systems

    try:
        plugin = systems.get(system)
    except systems.UnknownSystemError:
        return
    for module in plugin.figures:
        importlib.import_module(module)


# --------------------------------------------------------------------------- rendering
@dataclass
class PlotReport:
    """What :func:`plot_runs` did: files written, figures skipped ``(filename, reason)``, notes."""

    written: list[Path] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def plot_runs(runs: Sequence[Run], out_dir: str | os.PathLike) -> PlotReport:
    """Draw every registered figure of the runs' system into ``out_dir`` (created if needed).

    Raises:
      TsrsimError: no runs, runs of different systems, a system without figures, or an
        output directory / file that cannot be written.
    """
    if not runs:
        raise TsrsimError("plot: no runs to plot")
    _check_one_system([run.log for run in runs])
    system = runs[0].system
    _load_figures(system)
    specs = FIGURES.get(system)
    if not specs:
        known = ", ".join(sorted(FIGURES)) or "none"
        raise TsrsimError(f"plot: no figures defined for system {system!r} (known: {known})")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TsrsimError(f"{out}: cannot create the output directory: {exc.strerror}") from None
    report = PlotReport()
    for spec in specs:
        if len(runs) < spec.min_runs:
            report.skipped.append((spec.filename, f"needs {spec.min_runs} or more logs"))
            continue
        notes: list[str] = []
        try:
            fig = spec.func(runs, notes)
        except SkipFigure as exc:
            report.skipped.append((spec.filename, str(exc)))
            continue
        finally:
            report.notes.extend(f"{spec.filename}: {n}" for n in notes)
        path = out / spec.filename
        try:
            fig.savefig(path, dpi=DPI)
        except OSError as exc:
            raise TsrsimError(f"{path}: cannot write the figure: {exc.strerror}") from None
        report.written.append(path)
    return report


def plot_logs(paths: list, out_dir, labels: list[str] | None = None) -> list[Path]:
    """Write the figures of the logs ``paths`` (overlaid if several) to ``out_dir`` as PNG.

    Returns the files written. Figures whose data no log holds are skipped (:func:`plot_runs`
    reports which and why). Raises as :func:`load_runs`.
    """
    return plot_runs(load_runs(paths, labels), out_dir).written


# --------------------------------------------------------------------------- figure helpers
def _figure(nrows: int, ncols: int, title: str, width_in: float = 8.0):
    """A constrained-layout figure on an Agg canvas and its axes as a 2-D array."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, 0.9 + _ROW_HEIGHT_IN * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes


def _finish(fig: Figure, axes: np.ndarray, runs: Sequence[Run], extra: Sequence[Line2D] = ()) -> Figure:
    """Grid, time labels on the bottom row, one figure legend naming the runs drawn."""
    for ax in axes.flat:
        if ax.axison:
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    handles = [_key(r.color, r.label) for r in runs] + list(extra)
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 3), fontsize="small")
    return fig


def _key(color: str, label: str, linestyle: str = "-") -> Line2D:
    """A legend entry (a line not drawn in any axes)."""
    from matplotlib.lines import Line2D

    return Line2D([], [], color=color, linestyle=linestyle, label=label)


def _panel(ax, letter: str, title: str, ylabel: str) -> None:
    ax.set_title(f"({letter}) {title}", fontsize="medium", loc="left")
    ax.set_ylabel(ylabel)


def _positive(y: np.ndarray) -> np.ndarray:
    """``y`` with non-positive entries as NaN, so that a log axis leaves them out."""
    y = np.array(y, dtype=float)
    y[~(y > 0)] = np.nan
    return y


def _derivative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """dy/dt by central differences (one-sided at the ends); NaN if fewer than 2 samples."""
    if len(t) < 2:
        return np.full(len(t), np.nan)
    return np.gradient(y, t, axis=0)


# --------------------------------------------------------------------------- dual-arm figures
# Seed 001 (Zhang et al. 2017), section 5: Figs. 3-9; docs/model/dual-arm.md.
_DA = "dual_arm"
_STATE, _COMMAND, _MOMENTUM, _CTRL = "/dual_arm/state", "/dual_arm/command", "/dual_arm/momentum", "/controller/state"
_Q = ("base_theta", "a1", "a2", "a3", "b1", "b2", "b3")  # order of the controller's vectors
_N = len(_Q)
_BAND_ZOOM = 5.0  # a band wider than this times the peak |s| is left outside the axis
_Q_TEX = (r"\theta_b", "a_1", "a_2", "a_3", "b_1", "b_2", "b_3")


def _controlled(runs: Sequence[Run], notes: list[str], need: str = "e", needs_what: str | None = None) -> list[Run]:
    """The runs whose log has ``/controller/state`` with field ``need``; notes the others.

    ``needs_what`` names what is missing in the skip message when no run has ``need``
    (default: the dual-arm wording)."""
    keep = []
    for run in runs:
        if run.has(_CTRL) and need in run.log.messages[_CTRL][0][1]:
            keep.append(run)
        else:
            ctrl = run.meta.get("controller", "?")
            what = f"no field '{need}' on {_CTRL}" if run.has(_CTRL) else f"no {_CTRL}"
            notes.append(f"{run.label}: {what} (controller {ctrl}); not drawn")
    if not keep:
        what = needs_what or ("adaptive gains k (controller tde_asmc)" if need == "k" else None)
        raise SkipFigure(f"no log has {what or f'{_CTRL} (controller none)'}")
    return keep


def _ctrl(run: Run, key: str) -> tuple[np.ndarray, np.ndarray]:
    return run.series(_CTRL, key, _N)


@register_figure(_DA, "fig3_base.png")
def fig3_base(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Base attitude tracking errors and base torque (seed Fig. 3 (a)-(d))."""
    runs = _controlled(runs, notes)
    fig, axes = _figure(4, 1, "Base tracking errors and base torque (cf. seed Fig. 3)")
    ax = axes[:, 0]
    _panel(ax[0], "a", "base attitude error", r"$e_{\theta_b}$ (rad)")
    _panel(ax[1], "b", "base angular-rate error", r"$\dot e_{\theta_b}$ (rad/s)")
    _panel(ax[2], "c", r"base angular-acceleration error (numerical $d/dt$ of $\dot e$)",
           r"$\ddot e_{\theta_b}$ (rad/s$^2$)")
    _panel(ax[3], "d", "torque on the base centroid", r"$\tau_b$ (N m)")
    for run in runs:
        t, e = _ctrl(run, "e")
        _, ed = _ctrl(run, "e_dot")
        tu, tau = run.series(_COMMAND, "u.base_torque")
        ax[0].plot(t, e[:, 0], color=run.color)
        ax[1].plot(t, ed[:, 0], color=run.color)
        ax[2].plot(t, _derivative(t, ed[:, 0]), color=run.color)
        ax[3].plot(tu, tau, color=run.color)
    return _finish(fig, axes, runs)


def target_attitude(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, theta_t)``: the target's attitude in the orbital frame, rad.

    The target's axes are those of arm a's link 3 and the joint angles are relative
    (docs/model/dual-arm.md), so ``theta_t = base_theta + a1 + a2 + a3``.
    """
    t, theta = run.series(_STATE, "q.base_theta")
    for joint in ("a1", "a2", "a3"):
        theta = theta + run.series(_STATE, f"q.{joint}")[1]
    return t, theta


@register_figure(_DA, "fig4_target.png")
def fig4_target(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Target spin-rate error, spin rate and attitude (seed Fig. 4)."""
    fig, axes = _figure(3, 1, "Motion of the grasped target (cf. seed Fig. 4)")
    ax = axes[:, 0]
    _panel(ax[0], "a", r"target spin-rate error $|\omega_t - 0|$ (desired: at rest)", r"$|\omega_t|$ (rad/s)")
    _panel(ax[1], "b", "target absolute spin rate", r"$\omega_t$ (rad/s)")
    _panel(ax[2], "c", r"target attitude $\theta_b + a_1 + a_2 + a_3$", r"$\theta_t$ (rad)")
    ax[0].set_yscale("log")
    for run in runs:
        t, w = run.series(_MOMENTUM, "target_rate")
        ax[0].plot(t, _positive(np.abs(w)), color=run.color)
        ax[1].plot(t, w, color=run.color)
        ax[2].plot(*target_attitude(run), color=run.color)
    return _finish(fig, axes, runs)


@register_figure(_DA, "fig5_momentum.png")
def fig5_momentum(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Compound-system momentum and kinetic energy (seed Fig. 5)."""
    fig, axes = _figure(3, 1, "Momentum of the compound system (cf. seed Fig. 5)")
    ax = axes[:, 0]
    _panel(ax[0], "a", "angular momentum about the system CoM, z", r"$L_z$ (kg m$^2$/s)")
    _panel(ax[1], "b", "linear momentum magnitude (conserved: no force on the base)", r"$|P|$ (kg m/s)")
    _panel(ax[2], "c", "kinetic energy", r"$T$ (J)")
    for run in runs:
        t, Lz = run.series(_MOMENTUM, "L_z")
        _, P = run.series(_MOMENTUM, "P", 3)
        _, ke = run.series(_MOMENTUM, "kinetic_energy")
        ax[0].plot(t, Lz, color=run.color)
        ax[1].plot(t, np.linalg.norm(P, axis=1), color=run.color)
        ax[2].plot(t, ke, color=run.color)
    return _finish(fig, axes, runs)


def _arm_figure(runs: Sequence[Run], notes: list[str], arm: str, seed_fig: int) -> Figure:
    """Tracking errors e, e_dot and joint torques of arm ``arm`` ('a' or 'b'): joints in rows."""
    runs = _controlled(runs, notes)
    role = "mission arm a (holds the target)" if arm == "a" else "auxiliary arm b"
    fig, axes = _figure(3, 3, f"Tracking errors and joint torques of the {role} (cf. seed Fig. {seed_fig})",
                        width_in=12.0)
    letters = iter("abcdefghi")
    for row, j in enumerate((1, 2, 3)):
        i = _Q.index(f"{arm}{j}")
        name = _Q_TEX[i]
        _panel(axes[row, 0], next(letters), f"joint {arm}{j} angle error", rf"$e_{{{name}}}$ (rad)")
        _panel(axes[row, 1], next(letters), f"joint {arm}{j} rate error", rf"$\dot e_{{{name}}}$ (rad/s)")
        _panel(axes[row, 2], next(letters), f"joint {arm}{j} torque", rf"$\tau_{{{name}}}$ (N m)")
        for run in runs:
            t, e = _ctrl(run, "e")
            _, ed = _ctrl(run, "e_dot")
            tu, tau = run.series(_COMMAND, f"u.tau_{arm}{j}")
            axes[row, 0].plot(t, e[:, i], color=run.color)
            axes[row, 1].plot(t, ed[:, i], color=run.color)
            axes[row, 2].plot(tu, tau, color=run.color)
    return _finish(fig, axes, runs)


@register_figure(_DA, "fig6_arm_a.png")
def fig6_arm_a(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Arm a tracking errors and joint torques (seed Fig. 6)."""
    return _arm_figure(runs, notes, "a", 6)


@register_figure(_DA, "fig7_arm_b.png")
def fig7_arm_b(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Arm b tracking errors and joint torques (seed Fig. 7)."""
    return _arm_figure(runs, notes, "b", 7)


def _per_coordinate(runs: Sequence[Run], key: str, title: str, ylabel: str, bands: bool) -> Figure:
    """One panel per controlled coordinate of controller vector ``key``; ±eps bands if asked."""
    fig, axes = _figure(4, 2, title, width_in=11.0)
    axes[-1, -1].set_axis_off()
    eps = {run.label: run.gain("eps") for run in runs} if bands else {}
    eps = {k: v for k, v in eps.items() if v is not None and v.shape == (_N,)}
    shared = len({tuple(v) for v in eps.values()}) == 1
    extra = []
    for i, ax in enumerate(axes.flat[:_N]):
        _panel(ax, "abcdefg"[i], _Q[i], ylabel.format(_Q_TEX[i]))
        peak = 0.0
        for run in runs:
            t, v = _ctrl(run, key)
            ax.plot(t, v[:, i], color=run.color)
            if len(t) and np.isfinite(v[:, i]).any():
                peak = max(peak, float(np.nanmax(np.abs(v[:, i]))))
        # One black band when all runs share eps, else one band per run in its colour.
        colors = {"k": next(iter(eps.values()))} if shared else {r.color: eps[r.label] for r in runs if r.label in eps}
        for color, band in colors.items():
            for sign in (1, -1):
                ax.axhline(sign * band[i], color=color, linestyle="--", linewidth=1)
        widest = max((float(band[i]) for band in colors.values()), default=0.0)
        if peak > 0 and widest > _BAND_ZOOM * peak:
            # Far inside the band: a band-scaled axis would flatten s to a line; zoom on s
            # and say where the band is.
            ax.set_ylim(-1.2 * peak, 1.2 * peak)
            ax.text(0.99, 0.95, rf"$\pm\varepsilon$ = {widest:g} rad/s, beyond this axis", transform=ax.transAxes,
                    ha="right", va="top", fontsize="small")
    if eps:
        extra.append(_key("k" if shared else "grey", linestyle="--",
                          label=r"$\pm\varepsilon_i$ (adaptive-law band)"))
    # The last cell is empty: its neighbour above is the bottom of its column, so it gets the
    # time ticks and label that sharex hid.
    axes[-2, -1].xaxis.set_tick_params(labelbottom=True)
    axes[-2, -1].set_xlabel("t (s)")
    return _finish(fig, axes, runs, extra)


@register_figure(_DA, "fig8_sliding.png")
def fig8_sliding(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Sliding variables s_i with their ±eps_i bands (seed Fig. 8)."""
    runs = _controlled(runs, notes, "s")
    for run in runs:
        if run.gain("eps") is None:
            notes.append(f"{run.label}: no eps in its controller gains; no band drawn")
    return _per_coordinate(runs, "s", r"Sliding variables $s_i = \dot e_i + K_{\lambda,i} e_i$ (cf. seed Fig. 8)",
                           r"$s_{{{}}}$ (rad/s)", bands=True)


@register_figure(_DA, "fig8b_gains.png")
def fig8b_gains(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Adaptive switching gains k_i (with seed Fig. 8: they drive s_i back into the band)."""
    runs = _controlled(runs, notes, "k")
    return _per_coordinate(runs, "k", r"Adaptive switching gains $k_i$ (companion of seed Fig. 8)",
                           r"$k_{{{}}}$ (rad/s$^2$)", bands=False)


@register_figure(_DA, "fig9_cases.png", min_runs=2)
def fig9_cases(runs: Sequence[Run], notes: list[str]) -> Figure:
    """Angular momentum and worst normalised sliding variable of every run (seed Fig. 9)."""
    fig, axes = _figure(2, 1, "Robustness: momentum reduction and sliding variables of every run (cf. seed Fig. 9)")
    ax = axes[:, 0]
    _panel(ax[0], "a", "compound-system angular momentum", r"$L_z$ (kg m$^2$/s)")
    _panel(ax[1], "b", r"worst sliding variable relative to its band (< 1: inside every band)",
           r"$\max_i |s_i| / \varepsilon_i$ (-)")
    ax[1].set_yscale("log")
    ax[1].axhline(1.0, color="k", linestyle="--", linewidth=1)
    for run in runs:
        t, Lz = run.series(_MOMENTUM, "L_z")
        ax[0].plot(t, Lz, color=run.color)
    # A run without eps (controller tde) is measured against the band of the others when they
    # all share one, so that tde and tde_asmc compare on the seed's criterion.
    known = [e for e in (r.gain("eps") for r in runs) if e is not None and e.shape == (_N,)]
    common = known[0] if known and all(np.array_equal(e, known[0]) for e in known) else None
    drawn = []
    for run in runs:
        if not (run.has(_CTRL) and "s" in run.log.messages[_CTRL][0][1]):
            notes.append(f"{run.label}: no sliding variables logged (controller {run.meta.get('controller', '?')}); "
                         "panel (b) leaves it out")
            continue
        eps = run.gain("eps")
        if eps is None or eps.shape != (_N,):
            if common is None:
                notes.append(f"{run.label}: no eps and no common eps of the other runs; panel (b) leaves it out")
                continue
            eps = common
            notes.append(f"{run.label}: no eps of its own; panel (b) uses the other runs' eps {eps.tolist()}")
        t, s = _ctrl(run, "s")
        ax[1].plot(t, _positive(np.max(np.abs(s) / eps, axis=1, initial=0.0)), color=run.color)
        drawn.append(run)
    if not drawn:
        ax[1].text(0.5, 0.5, "no log has sliding variables", transform=ax[1].transAxes, ha="center")
    edge = _key("k", linestyle="--", label=r"band edge $|s_i| = \varepsilon_i$")
    return _finish(fig, axes, runs, [edge])


# --------------------------------------------------------------------------- CLI
def cmd_plot(args) -> int:
    runs = load_runs(args.logs, args.label)
    report = plot_runs(runs, args.out)
    for path in report.written:
        print(path)
    for name, reason in report.skipped:
        print(f"skipped {name}: {reason}")
    for note in report.notes:
        print(f"note: {note}")
    return 0


def add_cli(sub) -> None:
    """Register ``tsrsim plot`` on the CLI's subparsers."""
    p = sub.add_parser("plot", help="PNG figures of one log, or of several logs overlaid")
    p.add_argument("logs", nargs="+", metavar="FILE.mcap", help="run logs, all of one system")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if needed)")
    p.add_argument("--label", action="append", metavar="NAME",
                   help="legend name of a log, once per log in order (default: <scenario> / <controller>)")
    p.set_defaults(fn=cmd_plot)

