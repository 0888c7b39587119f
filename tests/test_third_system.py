"""A third system from tests/ (issue 11, requirement 3): a free-flying box with one thruster
along x (tests/third_system/: its MJCF, its plug-in with the config dataclass of its ``box:``
block, a PD law, a figure), registered with ``tsrsim.systems.register`` and run through the
CLI's ``main`` in this process — ``run``, ``summary``, ``plot`` and ``replay --verify`` — with
no edit to shared code. (An installed package would name its plug-in in the entry-point group
``tsrsim.systems`` instead; a test cannot install one without changing the environment.)

Physics: the only force is the thrust, held constant over each control period (zero-order
hold) and applied at the centroid. Over a period h with thrust u_k the closed form is
x_{k+1} = x_k + v_k h + u_k h^2 / (2 m), v_{k+1} = v_k + u_k h / m; RK4 integrates a constant
acceleration exactly, so the logged x(t), v(t) must follow it from the logged thrust to
round-off (1e-9 m, 1e-9 m/s), with y, z and the attitude untouched.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import controllers
from tsrsim import systems
from tsrsim.analysis import plotting
from tsrsim.cli import main
from tsrsim.io.log import read_log

HERE = Path(__file__).resolve().parent / "third_system"
SCENARIO = HERE / "box_push.yaml"


@pytest.fixture(scope="module")
def box():
    """The box's plug-in registered for this module's tests; gone afterwards (with its law and figure)."""
    from tests.third_system import PLUGIN

    systems.available()  # the bundled systems first
    systems.register(PLUGIN)
    yield PLUGIN
    systems._REGISTRY.pop("box", None)
    controllers._REGISTRY.pop("box_pd", None)
    plotting.FIGURES.pop("box", None)
    for name in [m for m in sys.modules if m.startswith("tests.third_system.")]:
        del sys.modules[name]


@pytest.fixture(scope="module")
def box_log(box, tmp_path_factory):
    out = tmp_path_factory.mktemp("box") / "box_push.mcap"
    assert main(["run", str(SCENARIO), "--out", str(out), "--quiet"]) == 0
    return out


def test_the_shared_code_knows_nothing_of_the_box():
    """No module outside tests/ names the box (it plugs in through the registry alone)."""
    root = Path(__file__).resolve().parents[1]
    for pkg in ("tsrsim", "controllers"):
        for path in (root / pkg).rglob("*.py"):
            text = path.read_text()
            assert "third_system" not in text and "box_pd" not in text, path


def test_run_logs_the_box(box_log, capsys):
    log = read_log(box_log)
    assert log.metadata["tsrsim"]["system"] == "box"
    assert {"/box/state", "/box/command", "/controller/state", "/tf"} <= set(log.topics)
    text = log.attachments["scenario.yaml"]
    assert "\nbox:\n" in (text.decode() if isinstance(text, bytes) else text)


def test_the_box_follows_the_closed_form_under_the_logged_thrust(box_log):
    from tsrsim.scenario import load_scenario

    sc = load_scenario(str(SCENARIO))
    m, h = sc.box.mass_kg, sc.control.period_s
    log = read_log(box_log)
    t, x = log.series("/box/state", "q.x")
    _, v = log.series("/box/state", "qd.vx")
    tu, u = log.series("/box/command", "u.thrust_x")
    t, x, v, u = (np.asarray(a, dtype=float) for a in (t, x, v, u))
    np.testing.assert_array_equal(t, np.asarray(tu, dtype=float))
    assert len(t) == sc.n_control_steps + 1
    np.testing.assert_allclose(np.diff(t), h, rtol=1e-9)
    # The law saturates at the start (|u| = limit) and is within the limit throughout.
    assert np.max(np.abs(u)) == pytest.approx(sc.box.thrust_limit_N)
    assert np.sum(np.abs(u) == sc.box.thrust_limit_N) >= 2
    xs, vs = np.empty_like(x), np.empty_like(v)
    xs[0], vs[0] = sc.box.x0_m, sc.box.v0_m_s
    for k in range(len(t) - 1):
        xs[k + 1] = xs[k] + vs[k] * h + u[k] * h * h / (2 * m)
        vs[k + 1] = vs[k] + u[k] * h / m
    np.testing.assert_allclose(x, xs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(v, vs, rtol=0, atol=1e-9)
    assert abs(x[-1] - 1.0) < 0.05 and np.max(x) < 1.05  # the PD law (damping 0.88) takes it to x_ref = 1 m
    for key in ("q.y", "q.z", "q.qx", "q.qy", "q.qz", "qd.vy", "qd.vz", "qd.wx", "qd.wy", "qd.wz"):
        assert np.max(np.abs(np.asarray(log.series("/box/state", key)[1], dtype=float))) <= 1e-12, key
    np.testing.assert_allclose(np.asarray(log.series("/box/state", "q.qw")[1], dtype=float), 1.0, atol=1e-12)


def test_summary_gives_the_common_metrics(box_log, capsys):
    assert main(["summary", str(box_log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["system"] == "box" and out["scenario"] == "box_push" and out["controller"] == "box_pd"
    assert out["truncated"] is False


def test_plot_draws_the_box_figure_in_every_format(box_log, tmp_path, capsys):
    for fmt in ("png", "svg", "pdf"):
        assert main(["plot", str(box_log), "--out", str(tmp_path), "--format", fmt]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert lines[0] == str(tmp_path / f"box_motion.{fmt}")
        # y(t) is exactly zero: its panel is left out, and said so.
        assert f"note: box_motion.{fmt}: panel (c) position along y (no force: zero) left out: zero throughout" in lines
        assert (tmp_path / f"box_motion.{fmt}").stat().st_size > 5000


def test_replay_verify_reproduces_the_box(box_log, capsys):
    assert main(["replay", str(box_log), "--verify", "--json", "--tolerance", "0"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["verified"] and rep["model_differences"] == []
    assert rep["steps_compared"] == rep["steps_logged"] == 151  # 4.5 s / 0.03 s, and t = 0


def test_compare_varies_a_key_of_the_box(box, tmp_path, capsys):
    """`tsrsim compare --vary KEY=a,b` is generic: two masses, the heavier box lags; the
    logs are plotted overlaid. A system's shorthand (--contact) names its own system."""
    out = tmp_path / "cmp"
    assert main(["compare", str(SCENARIO), "--vary", "box.mass_kg=1,4", "--duration", "1", "--out-dir", str(out),
                 "--json"]) == 0
    text = capsys.readouterr().out
    start = text.index("\n[") + 1  # after the one progress line per variant
    rows = json.loads(text[start: text.rindex("]") + 1])
    assert [r["variant"] for r in rows] == ["box.mass_kg=1", "box.mass_kg=4"]
    x_end = [float(read_log(r["log"]).series("/box/state", "q.x")[1][-1]) for r in rows]
    assert x_end[0] > x_end[1] > 0.1
    assert (out / "figures" / "box_motion.png").is_file()
    assert main(["compare", str(SCENARIO), "--contact", "analytic,mujoco", "--out-dir", str(out), "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert "compare --contact" in err and "tsr.contact.model, a key of system 'tsr'" in err
    assert err.count("\n") == 1
