"""Figures of runs from their MCAP logs alone (``tsrsim plot``): the generic machinery.

One log gives the figures of that run; several logs (of one system) give the same figures with
the runs overlaid, plus the comparison figures (``min_runs > 1``). Each run keeps one colour in
every figure; the legend names the runs (``--label``, else ``<scenario> / <controller>`` from the
log's metadata), with ``(truncated)`` after a log the writer did not finish.

This module names no system: each system's plug-in (:class:`tsrsim.systems.SystemPlugin`)
names the modules that register its figures (``figures``), imported when its logs are plotted.

Library use (a notebook too)::

    from tsrsim.analysis.plotting import plot_logs
    paths = plot_logs(["runs/a.mcap", "runs/b.mcap"], "figures", labels=["A", "B"], fmt="pdf", style="paper")

or :func:`load_runs` + :func:`plot_runs` for the report of skipped figures and notes.

Extension point: :data:`FIGURES` maps a system name (metadata ``tsrsim.system``) to its figures,
in output order. A figure is added with the decorator (in the system's figures module)::

    @register_figure("my_system", "fig1_position")        # written as fig1_position.png / .svg / .pdf
    def _position(runs: Sequence[Run], notes: list[str]) -> Figure:
        fig, axes = new_figure(2, 1, "Position and thrust")
        panel(axes[0, 0], "a", "position", "x (m)")
        ...
        return finish(fig, axes, runs)

The function gets every run of the call (all of that system), returns a
:class:`matplotlib.figure.Figure` (made with :func:`new_figure`, so that ``--style`` applies),
appends a line to ``notes`` for each run it leaves out, and raises :class:`SkipFigure` with the
reason when no run has the data it needs. After it returns, every panel with nothing to show
(no finite data, or every value within :data:`ZERO_ATOL` of zero on a linear axis: round-off,
not a signal) is left out with a note (:func:`prune_empty_panels`); a figure left with no panel
is skipped.

Formats: PNG (raster), SVG and PDF (vector; text as paths in SVG, TrueType in PDF). Styles
(:data:`STYLES`): ``default`` (screen) and ``paper`` (two-column journal sizes: one-column
figures 3.5 in wide, wider grids the 7.16 in text width; 8 pt serif text; no figure title, the
caption says it; PNG at 300 dpi).

Headless by construction: figures are :class:`~matplotlib.figure.Figure` objects drawn on an
explicit Agg canvas, never through ``pyplot``. So no display is needed and importing this module
does not switch the backend of the session it is imported into (``matplotlib.use("Agg")`` at
import would break a notebook's inline figures).
"""
from __future__ import annotations

import contextlib
import contextvars
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from tsrsim.errors import LogError, TsrsimError
from tsrsim.io.log import LogReader, read_log

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn: `tsrsim run` need not load it
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

__all__ = ["CONTROLLER_TOPIC", "FIGURES", "FORMATS", "STYLES", "ZERO_ATOL", "FigureSpec", "PlotReport", "Run",
           "SkipFigure", "Style", "add_cli", "axes_without_units", "controlled_runs", "derivative", "draw_figure",
           "finish", "legend_key", "load_runs", "new_figure", "panel", "plot_logs", "plot_runs", "positive",
           "prune_empty_panels", "register_figure"]

#: the loop's controller-state topic (every system's)
CONTROLLER_TOPIC = "/controller/state"
#: output formats: raster PNG, vector SVG and PDF
FORMATS = ("png", "svg", "pdf")
#: a panel whose drawn values are all within this of zero (on a linear axis) shows round-off, not a signal
ZERO_ATOL = 1e-9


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

    def fields(self, topic: str) -> dict:
        """The first message on ``topic`` (its field names), or {} if there is none."""
        return self.log.messages[topic][0][1] if self.has(topic) else {}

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
    """A figure of one system: registered file name (``<stem>.png``), drawing function, runs
    needed (2+: a comparison)."""

    filename: str
    func: FigureFn
    min_runs: int = 1

    @property
    def stem(self) -> str:
        return self.filename[: -len(".png")] if self.filename.endswith(".png") else self.filename

    def file(self, fmt: str = "png") -> str:
        """The output file name in format ``fmt``."""
        return f"{self.stem}.{fmt}"


FIGURES: dict[str, list[FigureSpec]] = {}
"""System name (metadata ``tsrsim.system``) -> its figures, in output order."""


def register_figure(system: str, filename: str, *, min_runs: int = 1) -> Callable[[FigureFn], FigureFn]:
    """Decorator adding a figure function to :data:`FIGURES` for ``system``; ``filename`` is
    the figure's stem, or the stem with ``.png`` (the format is chosen when plotting)."""
    stem = filename[: -len(".png")] if filename.endswith(".png") else filename
    if not re.fullmatch(r"[A-Za-z0-9_\-]+", stem):
        raise ValueError(f"filename: expected a file stem (letters, digits, _ or -) or <stem>.png, found {filename!r}")
    filename = f"{stem}.png"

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


# --------------------------------------------------------------------------- styles
@dataclass(frozen=True)
class Style:
    """Sizes and fonts of the figures.

    Attributes:
      name: ``--style`` value.
      rc: matplotlib rcParams set while a figure is drawn and saved.
      dpi: resolution of PNG output.
      row_in: height of one row of panels, in.
      header_in: height of the title and legend band, in.
      one_column_in / two_column_in: figure widths (in) for a grid of one column / wider grids
        (None: the figure's own width).
      title: whether the figure title (suptitle) is drawn.
    """

    name: str
    rc: dict
    dpi: int
    row_in: float
    header_in: float
    one_column_in: float | None = None
    two_column_in: float | None = None
    title: bool = True

    def size(self, nrows: int, ncols: int, width_in: float, height_in: float | None) -> tuple[float, float]:
        """Figure size (in) of an ``nrows`` x ``ncols`` grid asked for as ``width_in`` x
        ``height_in`` (None: rows of :attr:`row_in`) in the default style."""
        if self.one_column_in is None:
            return width_in, (self.header_in + self.row_in * nrows if height_in is None else height_in)
        width = self.one_column_in if ncols == 1 else self.two_column_in
        if height_in is not None:  # e.g. x-y panels of equal scales: keep the asked proportions
            return width, height_in * width / width_in
        return width, self.header_in + self.row_in * nrows


#: ``--style`` presets. ``paper``: an IEEE/Elsevier-like two-column page (column 3.5 in, text
#: width 7.16 in), 8 pt text, TrueType fonts in PDF (no Type 3: journals refuse them).
STYLES = {
    "default": Style("default", rc={}, dpi=120, row_in=2.0, header_in=0.9),
    "paper": Style("paper", rc={
        "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 7, "ytick.labelsize": 7,
        "legend.fontsize": 7, "figure.titlesize": 8, "font.family": "serif", "mathtext.fontset": "dejavuserif",
        "lines.linewidth": 1.0, "axes.linewidth": 0.6, "grid.linewidth": 0.4, "xtick.major.width": 0.6,
        "ytick.major.width": 0.6, "xtick.major.size": 2.5, "ytick.major.size": 2.5, "legend.frameon": False,
        "pdf.fonttype": 42, "ps.fonttype": 42, "savefig.pad_inches": 0.02,
    }, dpi=300, row_in=1.25, header_in=0.45, one_column_in=3.5, two_column_in=7.16, title=False),
}
_STYLE: contextvars.ContextVar[Style] = contextvars.ContextVar("tsrsim_plot_style", default=STYLES["default"])


def _style(style: str | Style) -> Style:
    if isinstance(style, Style):
        return style
    try:
        return STYLES[style]
    except KeyError:
        raise TsrsimError(f"plot: unknown style {style!r}; expected one of: {', '.join(STYLES)}") from None


@contextlib.contextmanager
def _styled(style: Style):
    import matplotlib

    token = _STYLE.set(style)
    try:
        with matplotlib.rc_context(style.rc):
            yield
    finally:
        _STYLE.reset(token)


# --------------------------------------------------------------------------- rendering
@dataclass
class PlotReport:
    """What :func:`plot_runs` did: files written, figures skipped ``(filename, reason)``, notes."""

    written: list[Path] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def draw_figure(spec: FigureSpec, runs: Sequence[Run], notes: list[str], style: str | Style = "default") -> Figure:
    """``spec``'s figure of ``runs`` in ``style``, its empty panels left out (noted in ``notes``).

    Raises :class:`SkipFigure` when no run has the data, or no panel is left."""
    st = _style(style)
    with _styled(st):
        fig = spec.func(runs, notes)
        if not prune_empty_panels(fig, notes):
            raise SkipFigure("nothing to show: every panel is empty or zero within "
                             f"{ZERO_ATOL:g} (see the notes)")
    return fig


def plot_runs(runs: Sequence[Run], out_dir: str | os.PathLike, fmt: str = "png",
              style: str | Style = "default") -> PlotReport:
    """Draw every registered figure of the runs' system into ``out_dir`` (created if needed),
    as ``fmt`` (:data:`FORMATS`) in ``style`` (:data:`STYLES`).

    Raises:
      TsrsimError: no runs, runs of different systems, a system without figures, an unknown
        format or style, or an output directory / file that cannot be written.
    """
    if not runs:
        raise TsrsimError("plot: no runs to plot")
    if fmt not in FORMATS:
        raise TsrsimError(f"plot: unknown format {fmt!r}; expected one of: {', '.join(FORMATS)}")
    st = _style(style)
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
        name = spec.file(fmt)
        if len(runs) < spec.min_runs:
            report.skipped.append((name, f"needs {spec.min_runs} or more logs"))
            continue
        notes: list[str] = []
        try:
            fig = draw_figure(spec, runs, notes, st)
        except SkipFigure as exc:
            report.skipped.append((name, str(exc)))
            continue
        finally:
            report.notes.extend(f"{name}: {n}" for n in notes)
        path = out / name
        try:
            with _styled(st):
                fig.savefig(path, format=fmt, dpi=st.dpi, metadata=_metadata(fmt))
        except OSError as exc:
            raise TsrsimError(f"{path}: cannot write the figure: {exc.strerror}") from None
        report.written.append(path)
    return report


def _metadata(fmt: str) -> dict:
    """File metadata without the creation date, so that one log gives the same file twice."""
    if fmt == "pdf":
        return {"Creator": "tsrsim", "Producer": None, "CreationDate": None}
    if fmt == "svg":
        return {"Creator": "tsrsim", "Date": None}
    return {"Software": "tsrsim"}


def plot_logs(paths: list, out_dir, labels: list[str] | None = None, fmt: str = "png",
              style: str | Style = "default") -> list[Path]:
    """Write the figures of the logs ``paths`` (overlaid if several) to ``out_dir``.

    Returns the files written. Figures whose data no log holds are skipped (:func:`plot_runs`
    reports which and why). Raises as :func:`load_runs` and :func:`plot_runs`.
    """
    return plot_runs(load_runs(paths, labels), out_dir, fmt, style).written


# --------------------------------------------------------------------------- figure helpers
def new_figure(nrows: int, ncols: int, title: str, width_in: float = 8.0, *, height_in: float | None = None,
               sharex: bool = True):
    """A constrained-layout figure on an Agg canvas and its axes as a 2-D array, sized by the
    current style (``width_in`` / ``height_in``: the default style's size)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    st = _STYLE.get()
    fig = Figure(figsize=st.size(nrows, ncols, width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    if st.title:
        fig.suptitle(title)
    return fig, axes


def finish(fig: Figure, axes: np.ndarray, runs: Sequence[Run], extra: Sequence[Line2D] = (),
           xlabel: str | None = "t (s)") -> Figure:
    """Grid, ``xlabel`` on the bottom row, one figure legend naming the runs drawn."""
    for ax in axes.flat:
        if ax.axison:
            ax.grid(True, alpha=0.3)
    if xlabel is not None:
        for ax in axes[-1]:
            ax.set_xlabel(xlabel)
    handles = [legend_key(r.color, r.label) for r in runs] + list(extra)
    narrow = _STYLE.get().one_column_in is not None and axes.shape[1] == 1
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 2 if narrow else 3),
               fontsize="small")
    return fig


def legend_key(color: str, label: str, linestyle: str = "-") -> Line2D:
    """A legend entry (a line not drawn in any axes)."""
    from matplotlib.lines import Line2D

    return Line2D([], [], color=color, linestyle=linestyle, label=label)


def panel(ax, letter: str, title: str, ylabel: str) -> None:
    """Title ``(letter) title`` and the y label (with its unit: ``name (unit)``, ``(-)`` if none)."""
    text = f"({letter}) {title}"
    st = _STYLE.get()
    if st.one_column_in is not None:  # narrow panels: break the title into lines that fit
        ss = ax.get_subplotspec()
        ncols = ss.get_gridspec().ncols if ss is not None else 1
        width_in = ax.figure.get_size_inches()[0] / ncols - 0.55  # less the y label and ticks
        text = _wrap(text, max(20, int(width_in * 72 / (0.6 * st.rc.get("axes.titlesize", 10)))))
    ax.set_title(text, fontsize="medium", loc="left")
    ax.set_ylabel(ylabel)


def _wrap(text: str, width: int) -> str:
    """``text`` in lines of at most ``width`` characters, never breaking inside ``$...$``;
    a line's length counts the math as its source (an overestimate)."""
    words, cur, inside = [], "", False
    for ch in text:
        if ch == "$":
            inside = not inside
        if ch == " " and not inside:
            words.append(cur)
            cur = ""
        else:
            cur += ch
    words.append(cur)
    lines, line = [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            lines.append(line)
            line = w
        else:
            line = f"{line} {w}" if line else w
    lines.append(line)
    return "\n".join(lines)


def positive(y: np.ndarray) -> np.ndarray:
    """``y`` with non-positive entries as NaN, so that a log axis leaves them out."""
    y = np.array(y, dtype=float)
    y[~(y > 0)] = np.nan
    return y


def derivative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """dy/dt by central differences (one-sided at the ends); NaN if fewer than 2 samples."""
    if len(t) < 2:
        return np.full(len(t), np.nan)
    return np.gradient(y, t, axis=0)


def controlled_runs(runs: Sequence[Run], notes: list[str], need: str = "e", needs_what: str | None = None) -> list[Run]:
    """The runs whose log has :data:`CONTROLLER_TOPIC` with field ``need``; notes the others.

    Raises :class:`SkipFigure` when none has it: ``no log has <needs_what>`` (default: the
    topic and the runs' controllers)."""
    keep = []
    for run in runs:
        if need in run.fields(CONTROLLER_TOPIC):
            keep.append(run)
        else:
            ctrl = run.meta.get("controller", "?")
            what = f"no field '{need}' on {CONTROLLER_TOPIC}" if run.has(CONTROLLER_TOPIC) else f"no {CONTROLLER_TOPIC}"
            notes.append(f"{run.label}: {what} (controller {ctrl}); not drawn")
    if not keep:
        ctrls = ", ".join(dict.fromkeys(run.meta.get("controller", "?") for run in runs))
        raise SkipFigure(f"no log has {needs_what or f'{CONTROLLER_TOPIC} (controller {ctrls})'}")
    return keep


# --------------------------------------------------------------------------- empty panels
def _data_lines(ax):
    """The lines of ``ax`` drawn in data coordinates (not reference lines such as axhline)."""
    return [line for line in ax.get_lines() if line.get_transform() is ax.transData]


def _emptiness(ax) -> str | None:
    """Why panel ``ax`` has nothing to show (None: it has)."""
    ys = []
    for line in _data_lines(ax):
        x = np.asarray(line.get_xdata(orig=False), dtype=float)
        y = np.asarray(line.get_ydata(orig=False), dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            ys.append(y[ok])
    for coll in ax.collections:
        if len(coll.get_paths()) or len(coll.get_offsets()):
            return None
    if not ys:
        return "no data"
    peak = max(float(np.max(np.abs(y))) for y in ys)
    if peak == 0.0:
        return "zero throughout"
    if ax.get_yscale() == "linear" and peak <= ZERO_ATOL:
        return f"zero within {ZERO_ATOL:g} throughout (round-off {peak:.1g}, not plotted)"
    return None


def _title(ax) -> str:
    """The panel's title on one line (``?`` if it has none)."""
    return " ".join((ax.get_title(loc="left") or ax.get_title() or "?").split())


def prune_empty_panels(fig: Figure, notes: list[str]) -> int:
    """Leave out the panels of ``fig`` with nothing to show (:func:`_emptiness`), each with a
    note; returns the number of panels left.

    A one-column grid closes up (the figure gets shorter); in a wider grid the cell stays, with
    the note in it. The lowest panel left in each column gets the time axis labels.
    """
    axes = [ax for ax in fig.axes if ax.get_subplotspec() is not None and ax.axison]
    empty = [(ax, why) for ax in axes if (why := _emptiness(ax)) is not None]
    if not empty:
        return len(axes)
    bottom_label = {}
    for ax in axes:  # the time label of each column, from its bottom panel
        ss = ax.get_subplotspec()
        col = (id(ss.get_gridspec()), ss.colspan.start)
        if ss.rowspan.stop == ss.get_gridspec().nrows and ax.get_xlabel():
            bottom_label[col] = ax.get_xlabel()
    for ax, why in empty:
        notes.append(f"panel {_title(ax)} left out: {why}")
    keep = [ax for ax in axes if all(ax is not e for e, _ in empty)]
    grids = {id(ax.get_subplotspec().get_gridspec()): ax.get_subplotspec().get_gridspec() for ax in axes}
    for gid, gs in grids.items():
        members = [ax for ax in axes if id(ax.get_subplotspec().get_gridspec()) == gid]
        gone = [ax for ax in members if all(ax is not k for k in keep)]
        left = [ax for ax in members if any(ax is k for k in keep)]
        if not gone:
            continue
        if gs.ncols == 1 and left:
            from matplotlib.gridspec import GridSpec

            for ax in gone:
                ax.remove()
            w, h = fig.get_size_inches()
            st = _STYLE.get()
            fig.set_size_inches(w, max(h - st.row_in * len(gone), st.header_in + st.row_in * 0.8))
            new = GridSpec(len(left), 1, figure=fig)
            for i, ax in enumerate(sorted(left, key=lambda a: a.get_subplotspec().rowspan.start)):
                ax.set_subplotspec(new[i, 0])
        else:
            for ax, why in empty:
                if any(ax is g for g in gone):
                    title = _title(ax)
                    ax.set_axis_off()
                    ax.text(0.5, 0.5, f"{title}\nleft out: {why}", transform=ax.transAxes, ha="center",
                            va="center", fontsize="small", color="0.4", wrap=True)
    # The time axis on the lowest panel left of each column.
    cols: dict = {}
    for ax in keep:
        ss = ax.get_subplotspec()
        key = (id(ss.get_gridspec()), ss.colspan.start)
        if key not in cols or ss.rowspan.start > cols[key].get_subplotspec().rowspan.start:
            cols[key] = ax
    for ax in cols.values():
        ss = ax.get_subplotspec()
        key = next((k for k in bottom_label if k[1] == ss.colspan.start), None)
        ax.xaxis.set_tick_params(labelbottom=True)
        if not ax.get_xlabel() and key is not None:
            ax.set_xlabel(bottom_label[key])
    return len(keep)


_UNIT = re.compile(r"\(\s*[^()]+\)\s*$|\([^()]*\([^()]*\)[^()]*\)\s*$")


def axes_without_units(fig: Figure) -> list[str]:
    """The axis labels of ``fig`` that do not end with a unit in parentheses (``(m)``,
    ``(rad/s)``, ``(-)`` for a pure number): ``"<panel title>: y"`` or ``": x"``. Every y axis
    of a shown panel needs one, and every x axis whose tick labels are shown."""
    fig.canvas.draw()
    bad = []
    for ax in fig.axes:
        if not ax.axison:
            continue
        title = _title(ax)
        if not _UNIT.search(ax.get_ylabel()):
            bad.append(f"{title}: y {ax.get_ylabel()!r}")
        ticks = [t for t in ax.get_xticklabels() if t.get_visible() and t.get_text()]
        if ticks and not _UNIT.search(ax.get_xlabel()):
            bad.append(f"{title}: x {ax.get_xlabel()!r}")
    return bad


# --------------------------------------------------------------------------- CLI
def cmd_plot(args) -> int:
    runs = load_runs(args.logs, args.label)
    report = plot_runs(runs, args.out, args.format, args.style)
    for path in report.written:
        print(path)
    for name, reason in report.skipped:
        print(f"skipped {name}: {reason}")
    for note in report.notes:
        print(f"note: {note}")
    return 0


def add_cli(sub) -> None:
    """Register ``tsrsim plot`` on the CLI's subparsers."""
    p = sub.add_parser("plot", help="figures (PNG, SVG or PDF) of one log, or of several logs overlaid")
    p.add_argument("logs", nargs="+", metavar="FILE.mcap", help="run logs, all of one system")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if needed)")
    p.add_argument("--label", action="append", metavar="NAME",
                   help="legend name of a log, once per log in order (default: <scenario> / <controller>)")
    p.add_argument("--format", choices=FORMATS, default="png",
                   help="png (raster) or svg / pdf (vector); default png")
    p.add_argument("--style", choices=tuple(STYLES), default="default",
                   help="default (screen) or paper (two-column journal sizes and fonts)")
    p.set_defaults(fn=cmd_plot)
