"""``tsrsim plot``: figures from logs of brief detumble runs (input handling and output files)."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from tsrsim.analysis import plotting
from tsrsim.systems.dual_arm import figures as dual_arm_figures
from tsrsim.errors import LogError, TsrsimError
from tsrsim.io.log import LogWriter
from tsrsim.analysis.plotting import load_runs, plot_logs, plot_runs, register_figure

ROOT = Path(__file__).resolve().parents[1]
SINGLE = ["fig3_base.png", "fig4_target.png", "fig5_momentum.png", "fig6_arm_a.png", "fig7_arm_b.png",
          "fig8_sliding.png", "fig8b_gains.png"]
CONTROLLER_FIGURES = ["fig3_base.png", "fig6_arm_a.png", "fig7_arm_b.png", "fig8_sliding.png", "fig8b_gains.png"]
NONE = ["duration_s=0.5", "controller.name=none", "controller.params={}"]


def _run(path: Path, overrides: list[str]) -> Path:
    from tsrsim.scenario import load_scenario
    from tsrsim.core.loop import Simulation

    result = Simulation(load_scenario("detumble", overrides)).run(path)
    assert result.status == "completed"
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Logs of 0.5 s runs: tde_asmc (default), none, and a tde_asmc log cut short (writer killed)."""
    d = tmp_path_factory.mktemp("logs")
    asmc = _run(d / "asmc.mcap", ["duration_s=0.5"])
    none = _run(d / "none.mcap", NONE)
    # Small chunks, then the file cut at 60 %: what a kill -9 leaves (no summary, last chunk lost).
    full = _run(d / "full.mcap", ["duration_s=0.5", "log.chunk_size_bytes=4096"]).read_bytes()
    cut = d / "cut.mcap"
    cut.write_bytes(full[: int(0.6 * len(full))])
    return {"asmc": asmc, "none": none, "cut": cut}


def _fake_log(path: Path, system: str) -> Path:
    with LogWriter(path) as log:
        log.add_metadata("tsrsim", {"system": system, "scenario": "fake", "controller": "none"})
        ch = log.channel("/fake/state", "fake.State", {"type": "object", "properties": {"x": {"type": "number"}}})
        log.write(ch, 0, {"x": 1.0})
    return path


def _assert_png(path: Path) -> None:
    """A readable PNG of a real figure: not tiny, not one flat colour."""
    assert path.is_file(), path
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300, (path, img.shape)
    assert float(np.std(img[..., :3])) > 0.02, f"{path} looks blank"


def test_one_log_writes_the_figures_of_that_run(logs, tmp_path):
    written = plot_logs([logs["asmc"]], tmp_path / "out")
    assert [p.name for p in written] == SINGLE  # no fig9: one run is not a comparison
    for p in written:
        assert p.parent == tmp_path / "out"
        _assert_png(p)


def test_several_logs_overlay_and_mark_a_truncated_log(logs, tmp_path):
    runs = load_runs([logs["asmc"], logs["cut"]], labels=["full", "crashed"])
    assert [r.label for r in runs] == ["full", "crashed (truncated)"]
    assert runs[0].color != runs[1].color
    report = plot_runs(runs, tmp_path)
    assert [p.name for p in report.written] == SINGLE + ["fig9_cases.png"]
    assert report.skipped == []
    for p in report.written:
        _assert_png(p)


def test_default_labels_from_metadata(logs):
    runs = load_runs([logs["asmc"], logs["none"]])
    assert [r.label for r in runs] == ["detumble / tde_asmc", "detumble / none"]
    # The same scenario and controller twice: told apart by file name.
    twins = load_runs([logs["asmc"], logs["asmc"]])
    assert twins[0].label == "detumble / tde_asmc (asmc.mcap)" == twins[1].label


def test_controller_none_skips_the_controller_figures(logs, tmp_path):
    report = plot_runs(load_runs([logs["none"]]), tmp_path)
    assert [p.name for p in report.written] == ["fig4_target.png", "fig5_momentum.png"]
    skipped = dict(report.skipped)
    assert sorted(skipped) == sorted(CONTROLLER_FIGURES + ["fig9_cases.png"])
    assert "/controller/state" in skipped["fig3_base.png"] and "none" in skipped["fig3_base.png"]


def test_mixing_systems_is_an_error(logs, tmp_path):
    tsr = _fake_log(tmp_path / "tsr.mcap", "tsr")
    with pytest.raises(TsrsimError, match="different systems.*dual_arm.*tsr"):
        plot_logs([logs["asmc"], tsr], tmp_path / "out")
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_bad_inputs_are_clear_errors(logs, tmp_path):
    with pytest.raises(TsrsimError, match="1 label.* for 2 log"):
        load_runs([logs["asmc"], logs["none"]], labels=["only one"])
    with pytest.raises(LogError, match="no such log file"):
        load_runs([tmp_path / "missing.mcap"])
    with pytest.raises(TsrsimError, match="no figures defined for system 'no_such_system'"):
        plot_logs([_fake_log(tmp_path / "x.mcap", "no_such_system")], tmp_path)
    bare = tmp_path / "bare.mcap"
    with LogWriter(bare):
        pass
    with pytest.raises(LogError, match="no 'tsrsim' metadata"):
        load_runs([bare])


def test_a_second_system_plugs_in_with_register_figure(tmp_path, monkeypatch):
    monkeypatch.setattr(plotting, "FIGURES", {})
    from matplotlib.figure import Figure

    @register_figure("fake", "fig_x.png")
    def fig_x(runs, notes):
        fig = Figure(figsize=(4, 4))
        ax = fig.subplots()
        for run in runs:
            ax.plot(*run.series("/fake/state", "x"), "o", markersize=40, color=run.color)
        notes.append("drawn")
        return fig

    with pytest.raises(ValueError, match="already has a figure"):
        register_figure("fake", "fig_x.png")(fig_x)
    report = plot_runs(load_runs([_fake_log(tmp_path / "fake.mcap", "fake")]), tmp_path)
    assert [p.name for p in report.written] == ["fig_x.png"]
    assert report.notes == ["fig_x.png: drawn"]
    _assert_png(report.written[0])


def test_target_attitude_rate_matches_the_logged_target_spin(logs):
    """theta_t = base_theta + a1 + a2 + a3 differentiated gives the target's own body rate (MuJoCo cvel)."""
    (run,) = load_runs([logs["none"]])
    t, theta = dual_arm_figures.target_attitude(run)
    tw, w = run.series("/dual_arm/momentum", "target_rate")
    np.testing.assert_array_equal(t, tw)
    rate = np.gradient(theta, t)[1:-1]  # central differences: O(dt^2) error
    np.testing.assert_allclose(rate, w[1:-1], atol=1e-5)
    assert abs(w[0] - (-0.175234)) < 1e-4  # docs/model/parameters.md: the grasped target's spin


def test_derivative_is_exact_for_a_quadratic():
    t = np.linspace(0.0, 2.0, 41)
    np.testing.assert_allclose(plotting.derivative(t, 3 * t**2 - t)[1:-1], (6 * t - 1)[1:-1], atol=1e-12)
    assert np.isnan(plotting.derivative(t[:1], t[:1])).all()


def _cli(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "tsrsim", "plot", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_plots_and_reports(logs, tmp_path):
    out = tmp_path / "figs"
    proc = _cli(logs["none"], "--out", out, "--label", "free drift")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[:2] == [str(out / "fig4_target.png"), str(out / "fig5_momentum.png")]
    assert "skipped fig3_base.png: no log has /controller/state (controller none)" in lines
    for name in ("fig4_target.png", "fig5_momentum.png"):
        _assert_png(out / name)


def test_cli_missing_log_is_one_line_exit_2(tmp_path):
    proc = _cli(tmp_path / "nope.mcap", "--out", tmp_path / "figs")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "no such log file" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "figs").exists()


# --------------------------------------------------------------------------- formats and styles (issue 15)
def test_linear_momentum_zero_to_round_off_is_left_out_with_a_note(logs):
    """|P| is conserved at 0 (the base velocity zeroes it): its 1e-12 noise is not plotted."""
    runs = load_runs([logs["asmc"]])
    spec = next(s for s in plotting.FIGURES["dual_arm"] if s.filename == "fig5_momentum.png")
    notes = []
    fig = plotting.draw_figure(spec, runs, notes)
    assert len(notes) == 1 and notes[0].startswith("panel (b) linear momentum magnitude") and "zero within 1e-09" in notes[0]
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert [t[:3] for t in titles] == ["(a)", "(c)"]
    assert fig.axes[-1].get_xlabel() == "t (s)"  # the new bottom panel has the time axis
    assert fig.get_size_inches()[1] == pytest.approx(0.9 + 2 * 2.0)  # one row shorter


def _synthetic(tmp_path, panels):
    """A figure of the fake system from ``panels``: (ylabel, y values, log y axis) per row."""
    from tsrsim.analysis.plotting import finish, new_figure, panel

    def fig_fn(runs, notes):
        fig, axes = new_figure(len(panels), 1, "synthetic")
        for i, (label, y, log) in enumerate(panels):
            panel(axes[i, 0], "abcd"[i], f"row {i}", label)
            if log:
                axes[i, 0].set_yscale("log")
            axes[i, 0].plot(np.arange(len(y)), y)
            axes[i, 0].axhline(1.0, linestyle="--")  # a reference line is not data
        return finish(fig, axes, runs)

    return fig_fn


def test_empty_and_zero_panels_are_left_out_and_an_empty_figure_skipped(tmp_path, monkeypatch):
    monkeypatch.setattr(plotting, "FIGURES", {})
    n = 50
    rng = np.random.default_rng(0)
    register_figure("fake", "mixed")(_synthetic(tmp_path, [
        ("noise (N)", 1e-11 * rng.standard_normal(n), False),   # round-off: left out
        ("nothing (m)", np.full(n, np.nan), False),              # no finite data: left out
        ("signal (m)", np.sin(np.arange(n) / 5), False),         # kept
        ("small (rad)", 1e-12 * (1 + np.arange(n)), True),        # tiny but a signal on a log axis: kept
    ]))
    register_figure("fake", "all_zero")(_synthetic(tmp_path, [("zero (N)", np.zeros(n), False)]))
    report = plot_runs(load_runs([_fake_log(tmp_path / "f.mcap", "fake")]), tmp_path / "out")
    assert [p.name for p in report.written] == ["mixed.png"]
    assert report.skipped == [("all_zero.png", "nothing to show: every panel is empty or zero within 1e-09 "
                                                "(see the notes)")]
    assert report.notes[0].startswith("mixed.png: panel (a) row 0 left out: zero within 1e-09 throughout (round-off")
    assert report.notes[1] == "mixed.png: panel (b) row 1 left out: no data"
    assert report.notes[2] == "all_zero.png: panel (a) row 0 left out: zero throughout"
    assert len(report.notes) == 3
    _assert_png(report.written[0])


def test_a_wide_grid_keeps_the_cell_with_the_note(tmp_path):
    from tsrsim.analysis.plotting import finish, new_figure, panel

    fig, axes = new_figure(2, 2, "grid")
    for i, ax in enumerate(axes.flat):
        panel(ax, "abcd"[i], f"cell {i}", "v (m/s)")
        ax.plot([0, 1], [0, 0] if i == 3 else [0, i + 1])
    finish(fig, axes, [])
    notes = []
    assert plotting.prune_empty_panels(fig, notes) == 3
    assert notes == ["panel (d) cell 3 left out: zero throughout"]
    assert not axes[1, 1].axison and "left out: zero throughout" in axes[1, 1].texts[0].get_text()
    assert axes[0, 1].get_xlabel() == "t (s)"  # the lowest panel left in its column has the time axis


def test_every_axis_of_every_figure_has_its_unit(logs):
    runs = load_runs([logs["asmc"], logs["none"]])
    for spec in plotting.FIGURES["dual_arm"]:
        fig = plotting.draw_figure(spec, runs, [])
        assert plotting.axes_without_units(fig) == [], spec.filename
    # and the check finds an axis without one
    from tsrsim.analysis.plotting import new_figure

    fig, axes = new_figure(1, 1, "x")
    axes[0, 0].plot([0, 1], [0, 1])
    axes[0, 0].set_ylabel("speed")
    axes[0, 0].set_xlabel("t (s)")
    assert plotting.axes_without_units(fig) == ["?: y 'speed'"]


def test_svg_and_pdf_are_vector(logs, tmp_path):
    for fmt in ("svg", "pdf"):
        written = plot_logs([logs["none"]], tmp_path / fmt, fmt=fmt)
        assert [p.name for p in written] == [f"fig4_target.{fmt}", f"fig5_momentum.{fmt}"]
        for p in written:
            data = p.read_bytes()
            if fmt == "svg":
                assert b"<svg" in data[:1000] and b"<path" in data and b"<image" not in data
            else:
                assert data.startswith(b"%PDF") and b"/Subtype /Image" not in data
    # One log, the same file twice: no creation date inside.
    again = plot_logs([logs["none"]], tmp_path / "again", fmt="pdf")
    assert again[0].read_bytes() == (tmp_path / "pdf" / "fig4_target.pdf").read_bytes()


def test_paper_style_sizes_and_fonts(logs, tmp_path):
    runs = load_runs([logs["asmc"]])
    by = {s.filename: s for s in plotting.FIGURES["dual_arm"]}
    fig = plotting.draw_figure(by["fig4_target.png"], runs, [], style="paper")
    assert tuple(fig.get_size_inches()) == pytest.approx((3.5, 0.45 + 3 * 1.25))  # one column
    assert fig._suptitle is None  # the caption says it
    fig.canvas.draw()
    ax = fig.axes[0]
    assert ax.yaxis.label.get_fontsize() == 8 and ax.get_yticklabels()[0].get_fontsize() == 7
    assert ax.yaxis.label.get_fontfamily() == ["serif"]
    wide = plotting.draw_figure(by["fig6_arm_a.png"], runs, [], style="paper")
    assert wide.get_size_inches()[0] == pytest.approx(7.16)  # a 3-column grid: the text width
    report = plot_runs(runs, tmp_path, style="paper")
    img = imread(tmp_path / "fig4_target.png")
    assert img.shape[1] == 1050  # 3.5 in at 300 dpi
    assert imread(tmp_path / "fig6_arm_a.png").shape[1] == 2148  # 7.16 in
    assert len(report.written) == len(SINGLE)


def test_register_figure_names(monkeypatch):
    monkeypatch.setattr(plotting, "FIGURES", {})
    register_figure("fake", "fig_a")(lambda runs, notes: None)
    register_figure("fake", "fig_b.png")(lambda runs, notes: None)
    assert [s.file("pdf") for s in plotting.FIGURES["fake"]] == ["fig_a.pdf", "fig_b.pdf"]
    with pytest.raises(ValueError, match="expected a file stem"):
        register_figure("fake", "fig_c.svg")
    with pytest.raises(ValueError, match="already has a figure"):
        register_figure("fake", "fig_a.png")(lambda runs, notes: None)


def test_cli_format_and_style(logs, tmp_path):
    proc = _cli(logs["none"], "--out", tmp_path, "--format", "pdf", "--style", "paper")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[:2] == [str(tmp_path / "fig4_target.pdf"), str(tmp_path / "fig5_momentum.pdf")]
    bad = _cli(logs["none"], "--out", tmp_path, "--format", "jpg")
    assert bad.returncode == 2 and "invalid choice: 'jpg'" in bad.stderr and "Traceback" not in bad.stderr
