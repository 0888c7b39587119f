"""Figures of TSR capture runs (``tsrsim.systems.tsr.figures``, the chapter's Figs. 9.6-9.24) from brief vbar_capture logs."""
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from tsrsim.analysis import plotting
from tsrsim.systems.tsr import figures as plotting_tsr
from tsrsim.errors import TsrsimError
from tsrsim.analysis.plotting import load_runs, plot_logs, plot_runs

ALL = [
    "fig9_6_trajectory.png", "fig9_7_8_attitude.png", "fig9_9_10_alpha.png", "fig9_11_12_length.png",
    "fig9_13_rates.png", "fig9_14_error_function.png", "fig9_14b_adaptation.png",
    "fig9_15_18_impact_forces.png", "fig9_19_20_overall_contact.png", "fig9_21_control_inputs.png",
    "fig9_21b_generalized_force.png", "fig9_22_target_mrp.png", "fig9_23_target_yaw.png",
    "fig9_24_target_position.png",
]
CONTROLLER = ["fig9_7_8_attitude.png", "fig9_9_10_alpha.png", "fig9_11_12_length.png",
              "fig9_14_error_function.png", "fig9_14b_adaptation.png", "fig9_21b_generalized_force.png"]
NONE = ["duration_s=1.0", "controller.name=none", "controller.params={}"]
#: no contact in the first second: every panel of these is zero, so they are skipped
CONTACT = ["fig9_15_18_impact_forces.png", "fig9_19_20_overall_contact.png"]
DRAWN = [f for f in ALL if f not in CONTACT]
#: planar run: sigma_1, sigma_2, Delta x_t (round-off) and Delta z_t are zero, left out with a note
ZERO_PANELS = {"fig9_22_target_mrp.png": ["(a)", "(b)"], "fig9_24_target_position.png": ["(a)", "(c)"]}


def _panel_notes(report) -> dict:
    """figure -> the letters of the panels left out, from the report's notes."""
    out: dict = {}
    for n in report.notes:
        name, _, rest = n.partition(": ")
        if rest.startswith("panel (") and " left out: " in rest:
            out.setdefault(name, []).append(rest[len("panel "):len("panel (a)")])
    return out


def _run(path: Path, scenario: str, overrides: list[str]) -> Path:
    from tsrsim.scenario import load_scenario
    from tsrsim.core.loop import Simulation

    result = Simulation(load_scenario(scenario, overrides)).run(path)
    assert result.status == "completed"
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Logs of 1 s capture runs: artc (the scenario's default) and none; a 0.05 s detumble log."""
    d = tmp_path_factory.mktemp("tsr_logs")
    return {
        "artc": _run(d / "artc.mcap", "vbar_capture", ["duration_s=1.0"]),
        "none": _run(d / "none.mcap", "vbar_capture", NONE),
        "dual_arm": _run(d / "dual_arm.mcap", "detumble", ["duration_s=0.05"]),
    }


def _assert_png(path: Path) -> None:
    """A readable PNG of a real figure: not tiny, not one flat colour."""
    assert path.is_file(), path
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300, (path, img.shape)
    assert float(np.std(img[..., :3])) > 0.02, f"{path} looks blank"


def test_the_figures_are_registered_by_importing_the_plugins_figures_module():
    assert [s.filename for s in plotting.FIGURES["tsr"]] == ALL
    assert all(s.min_runs == 1 for s in plotting.FIGURES["tsr"])


def test_one_artc_log_writes_every_figure(logs, tmp_path):
    report = plot_runs(load_runs([logs["artc"]]), tmp_path / "out")
    assert [p.name for p in report.written] == DRAWN
    assert [name for name, _ in report.skipped] == CONTACT
    assert all(why.startswith("nothing to show: every panel is empty or zero") for _, why in report.skipped)
    left_out = _panel_notes(report)
    assert {k: v for k, v in left_out.items() if k not in CONTACT} == ZERO_PANELS
    assert left_out["fig9_15_18_impact_forces.png"] == [f"({c})" for c in "abcdefgh"]
    assert all(" left out: " in n for n in report.notes)  # nothing else to say of a full ARTC log
    for p in report.written:
        _assert_png(p)


def test_two_logs_overlay_and_the_none_run_is_noted(logs, tmp_path):
    runs = load_runs([logs["artc"], logs["none"]], labels=["ARTC", "free"])
    report = plot_runs(runs, tmp_path)
    assert [p.name for p in report.written] == DRAWN
    assert [name for name, _ in report.skipped] == CONTACT
    for p in report.written:
        _assert_png(p)
    noted = {n.split(":")[0] for n in report.notes if "free: no /controller/state (controller none)" in n}
    # Left out of every controller figure, and its desired values of the trajectory and rates.
    assert noted == set(CONTROLLER) | {"fig9_6_trajectory.png", "fig9_13_rates.png"}
    assert not any("ARTC" in n and "left out" not in n for n in report.notes)


def test_controller_none_skips_the_controller_figures(logs, tmp_path):
    report = plot_runs(load_runs([logs["none"]]), tmp_path)
    # Controller none commands zero: its control-input figure has nothing to show either.
    zero = ["fig9_21_control_inputs.png"]
    assert [p.name for p in report.written] == [f for f in DRAWN if f not in CONTROLLER + zero]
    skipped = dict(report.skipped)
    assert sorted(skipped) == sorted(CONTROLLER + CONTACT + zero)
    assert skipped["fig9_21_control_inputs.png"].startswith("nothing to show")
    assert "fig9_21_control_inputs.png: panel (a) reel tension (pulls A toward the platform) left out: zero throughout" \
        in report.notes
    assert skipped["fig9_7_8_attitude.png"] == "no log has /controller/state (controller none)"
    assert skipped["fig9_14b_adaptation.png"] == "no log has rho_hat (controller artc)"
    assert "fig9_13_rates.png: vbar_capture / none: no /controller/state (controller none); measured rates only" \
        in report.notes
    for p in report.written:
        _assert_png(p)


def test_mixing_with_a_dual_arm_log_is_an_error(logs, tmp_path):
    with pytest.raises(TsrsimError, match=r"cannot overlay logs of different systems \(.*tsr.*dual_arm"):
        plot_logs([logs["artc"], logs["dual_arm"]], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_derived_quantities_agree_with_the_simulator(logs):
    """The centroid A + R(psi) d_b equals the gripper body's logged pose (/tf); the desired rates
    xi' + r - Lambda e are the time derivative of the logged xi_d; the chapter's bands are those of
    tsrsim.analysis.summary."""
    (run,) = load_runs([logs["artc"]])
    rb = plotting_tsr.gripper_centroid(run)
    t, _ = run.series("/tsr/state", "xi.l")
    frames = run.log.messages["/tf"]
    tf_t = np.array([t_ns for t_ns, _ in frames]) * 1e-9
    tf_xy = np.array([[(f["translation"]["x"], f["translation"]["y"]) for f in m["transforms"]
                       if f["child_frame_id"] == "gripper"][0] for _, m in frames])
    idx = np.searchsorted(t, tf_t)
    np.testing.assert_allclose(rb[idx], tf_xy, atol=1e-9)

    tc, xid_d = plotting_tsr.desired_rates(run)
    t_ctrl, xi_d = run.series("/controller/state", "xi_d", 3)
    assert np.array_equal(tc, t_ctrl)
    numeric = np.gradient(xi_d, tc, axis=0)[1:-1]  # central differences of the logged xi_d
    err = np.median(np.abs(numeric - xid_d[1:-1]), axis=0)
    assert (err < 0.02 * np.median(np.abs(xid_d), axis=0)).all(), err
    assert plotting_tsr._BAND == {"l": 0.01, "alpha": 0.01, "psi": 0.01}


def test_a_start_up_spike_is_left_outside_the_axis():
    from matplotlib.figure import Figure

    ax = Figure().subplots()
    t = np.linspace(0.0, 10.0, 1001)
    y = np.where(t < 0.1, 600.0, np.sin(t))
    ax.plot(t, y)
    plotting_tsr._zoom_past_startup(ax, [(t, y)], "N")
    assert ax.get_ylim() == pytest.approx((-1.2, 1.2), abs=1e-3)
    assert "600 N at t = 0.00 s" in ax.texts[0].get_text()
    calm = Figure().subplots()
    calm.plot(t, np.sin(t))
    plotting_tsr._zoom_past_startup(calm, [(t, np.sin(t))], "N")
    assert not calm.texts


def test_every_axis_of_every_figure_has_its_unit(logs):
    runs = load_runs([logs["artc"], logs["none"]])
    for spec in plotting.FIGURES["tsr"]:
        try:
            fig = plotting.draw_figure(spec, runs, [])
        except plotting.SkipFigure:
            assert spec.filename in CONTACT
            continue
        assert plotting.axes_without_units(fig) == [], spec.filename


def test_paper_style_pdf_is_vector_with_truetype_fonts(logs, tmp_path):
    report = plot_runs(load_runs([logs["artc"]]), tmp_path, fmt="pdf", style="paper")
    assert [p.name for p in report.written] == [f.replace(".png", ".pdf") for f in DRAWN]
    for p in report.written:
        data = p.read_bytes()
        assert data.startswith(b"%PDF")
        assert b"/Subtype /Image" not in data  # vector: no raster image inside
        assert b"/FontFile2" in data and b"/Type3" not in data  # embedded TrueType (pdf.fonttype 42)
