"""A user's own controller (issue 14): loaded by file path, module path and entry point;
the example's log is what its law implies; a faulty controller stops the run with its name,
the time and the problem (exit 1), the log complete up to there."""
from __future__ import annotations

import importlib
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import controllers
from tsrsim.cli import main
from tsrsim.core.loop import Simulation
from tsrsim.errors import ControllerError
from tsrsim.io.log import read_log
from tsrsim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "my_laws.py"
REF = f"{EXAMPLE}:PDDetumble"


def _run_pd(tmp_path, duration):
    sc = load_scenario("detumble", controller=REF, duration=duration)
    out = tmp_path / "pd.mcap"
    res = Simulation(sc).run(out)
    assert res.status == "completed", res.error
    return sc, res, out


def test_example_runs_logs_and_its_summary_is_what_the_law_implies(tmp_path):
    sc, res, out = _run_pd(tmp_path, 30.0)
    log = read_log(out)
    s = res.summary
    assert s["controller"] == REF
    # Euler's law for the compound system (orbit off): only the base torque is external, so
    # L_z(T) - L_z(0) = sum of the held base torque x period (zero-order hold, exact up to
    # the integrator's error; RK4 at 5 ms).
    t, (tau_base,) = log.columns("/dual_arm/command", ["u.base_torque"])
    _, (L,) = log.columns("/dual_arm/momentum", ["L_z"])
    dt = sc.control.period_s
    impulse = float(np.sum(tau_base[:-1]) * dt)  # the last row is the final state (command held, not applied)
    assert L[-1] - L[0] == pytest.approx(impulse, rel=1e-6, abs=1e-6 * abs(L[0]))
    # The commands are the law at the logged states: tau = -M (wn^2 (q - q0) + 2 zeta wn qd).
    from tsrsim.systems.dual_arm.system import COORD_NAMES

    mod = controllers.load_reference(REF)
    _, q = log.columns("/dual_arm/state", [f"q.{n}" for n in COORD_NAMES])
    _, qd = log.columns("/dual_arm/state", [f"qd.{n}" for n in COORD_NAMES])
    _, u = log.columns("/dual_arm/command", [f"u.{n}" for n in ("base_torque", "tau_a1", "tau_a2", "tau_a3",
                                                                "tau_b1", "tau_b2", "tau_b3")])
    q, qd, u = np.array(q).T, np.array(qd).T, np.array(u).T
    sim = Simulation(sc)
    M = sim._context().extra["effective_inertia_nominal"]
    wn, zeta = 0.5, 1.0  # the example's defaults
    expect = -(wn**2 * (q - q[0]) + 2 * zeta * wn * qd) @ M.T
    np.testing.assert_allclose(u[:-1], expect[:-1], rtol=1e-12, atol=1e-12)
    assert mod.__name__ == "PDDetumble"
    # Critically damped near q0 with wn = 0.5 rad/s: the rates decay like (1 + wn t) e^(-wn t)
    # (1e-5 of the start by 30 s); the momentum goes with them.
    assert s["momentum_reduction"] > 0.999
    assert abs(s["target_rate_final"]) < 1e-3 * abs(s["target_rate_initial"])


def test_cli_loads_by_file_path_and_by_module_path(tmp_path, capsys, monkeypatch):
    out = tmp_path / "a.mcap"
    assert main(["run", "detumble", "--controller", "examples/my_laws.py:PDDetumble" if Path.cwd() == ROOT else REF,
                 "--duration", "0.5", "--out", str(out), "--quiet"]) == 0
    assert "completed at t = 0.500 s" in capsys.readouterr().out
    pkg = tmp_path / "mypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "laws.py").write_text(EXAMPLE.read_text())
    monkeypatch.syspath_prepend(str(tmp_path))
    out2 = tmp_path / "b.mcap"
    assert main(["run", "detumble", "--controller", "mypkg.laws:PDDetumble", "--duration", "0.5",
                 "--out", str(out2), "--quiet"]) == 0
    a, b = read_log(out), read_log(out2)
    np.testing.assert_array_equal(a.series("/dual_arm/state", "qd.a1")[1], b.series("/dual_arm/state", "qd.a1")[1])
    assert a.first("/dual_arm/state") is not None


def test_default_log_name_uses_the_class_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "detumble", "--controller", REF, "--duration", "0.05", "--quiet"]) == 0
    assert (tmp_path / "runs" / "detumble_PDDetumble.mcap").is_file()


@pytest.mark.parametrize("ref, expected", [
    ("examples/no_such_file.py:PDDetumble", "no file examples/no_such_file.py"),
    (f"{EXAMPLE}:NoSuchClass", "has no attribute 'NoSuchClass'"),
    ("no_such_pkg_xyz.laws:PD", "cannot import module 'no_such_pkg_xyz.laws'"),
])
def test_bad_reference_is_one_line_exit_2(ref, expected, capsys):
    assert main(["run", "detumble", "--controller", ref, "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err and "controller.name" in err, err


def test_controller_for_another_system_is_refused(capsys):
    assert main(["run", "vbar_capture", "--controller", REF, "--duration", "0.1"]) == 2
    assert "is for system(s) dual_arm, not 'tsr'" in capsys.readouterr().err


@pytest.mark.parametrize("drop", ["state", "reset", "step"])
def test_a_controller_without_a_protocol_method_is_one_line_exit_2(tmp_path, capsys, drop):
    """Built, but without reset/step/state: named at the start (not a traceback mid-run)."""
    methods = {"reset": "    def reset(self): pass", "step": "    def step(self, t, m): return np.zeros(7)",
               "state": "    def state(self): return {}"}
    body = "\n".join(v for k, v in methods.items() if k != drop)
    path = tmp_path / "partial.py"
    path.write_text(f"import numpy as np\nclass Partial:\n    def __init__(self, ctx): pass\n{body}\n")
    out = tmp_path / "p.mcap"
    assert main(["run", "detumble", "--controller", f"{path}:Partial", "--duration", "0.1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"has no {drop}()" in err and "controller.name" in err, err
    assert not out.exists()


def test_bad_params_of_a_user_controller_exit_2(capsys):
    assert main(["run", "detumble", "--controller", REF, "--set", "controller.params.kp=1", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "controller.params" in err and "takes wn and zeta" in err


_FAULTY = textwrap.dedent('''
    import time
    import numpy as np

    class _Base:
        def __init__(self, context):
            self.n = len(context.actuator_names)
            self.dt = context.control_dt
        def reset(self):
            pass
        def state(self):
            return {}

    class Raises(_Base):
        def step(self, t, m):
            if t >= 0.1 - 1e-12:
                raise ZeroDivisionError("my bug")
            return np.zeros(self.n)

    class WrongShape(_Base):
        def step(self, t, m):
            return np.zeros(self.n + 1 if t >= 0.1 - 1e-12 else self.n)

    class NotNumbers(_Base):
        def step(self, t, m):
            return None if t >= 0.1 - 1e-12 else np.zeros(self.n)

    class NaN(_Base):
        def step(self, t, m):
            u = np.zeros(self.n)
            if t >= 0.1 - 1e-12:
                u[2] = np.nan
            return u

    class Slow(_Base):
        def step(self, t, m):
            if t >= 0.1 - 1e-12:
                time.sleep(0.3)
            return np.zeros(self.n)
''')


@pytest.mark.parametrize("cls, problem", [
    ("Raises", "raised ZeroDivisionError: my bug"),
    ("WrongShape", "returned a command of shape (8,), expected (7,)"),
    ("NotNumbers", "returned NoneType None, expected a float array of shape (7,)"),
    ("NaN", "command u.tau_a2 = nan N m is not finite (controller '"),
    ("Slow", "step took"),
])
def test_faulty_controller_is_reported_with_name_time_problem(tmp_path, capsys, monkeypatch, cls, problem):
    path = tmp_path / "faulty.py"
    path.write_text(_FAULTY)
    ref = f"{path}:{cls}"
    out = tmp_path / "f.mcap"
    if cls == "Slow":
        import tsrsim.core.loop as loop

        monkeypatch.setattr(loop.Simulation.run, "__kwdefaults__",
                            {**loop.Simulation.run.__kwdefaults__, "controller_timeout_s": 0.2})
    code = main(["run", "detumble", "--controller", ref, "--duration", "1.0", "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    assert code == 1
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and problem in err[0], cap.err
    assert ref in err[0] and "t = 0.1 s" in err[0], err[0]
    assert "failed at t = 0.100 s" in cap.out or "diverged at t = 0.100 s" in cap.out, cap.out
    log = read_log(out)
    assert not log.truncated
    t, _ = log.series("/dual_arm/state", "q.a1")
    assert t[-1] == pytest.approx(0.1, abs=1e-9)  # complete up to the faulty step
    assert len(t) == 21  # steps 0..19 and the state at the faulty step


def test_faulty_controller_result_from_python(tmp_path):
    path = tmp_path / "faulty.py"
    path.write_text(_FAULTY)
    res = Simulation(load_scenario("detumble", controller=f"{path}:Raises", duration=1.0)).run(None)
    assert res.status == "failed" and isinstance(res.error, ControllerError)
    assert res.error.t == res.t_end == pytest.approx(0.1) and "my bug" in res.error.problem


def test_python_use_and_register():
    ctx_sc = load_scenario("detumble", controller=REF, duration=0.2)
    sim = Simulation(ctx_sc)
    assert type(sim.controller).__name__ == "PDDetumble"
    factory = controllers.load_reference(REF)

    controllers.register("my_pd_test", systems=("dual_arm",), summary="test PD")(factory)
    try:
        listed = {c["name"]: c for c in controllers.describe("dual_arm")}
        assert listed["my_pd_test"]["origin"] == f"registered by {factory.__module__}"
        res = Simulation(load_scenario("detumble", controller="my_pd_test", duration=0.2)).run(None, record_states=True)
        ref = sim.run(None, record_states=True)
        np.testing.assert_array_equal(res.states, ref.states)
    finally:
        controllers._REGISTRY.pop("my_pd_test", None)


def test_entry_point_group_and_list_shows_origin(tmp_path):
    """A package publishing a controller through ``tsrsim.controllers``: a dist-info with the
    entry point on the path (what pip install writes), seen by a fresh interpreter."""
    site = tmp_path / "site"
    (site / "pdpkg").mkdir(parents=True)
    (site / "pdpkg" / "__init__.py").write_text("")
    (site / "pdpkg" / "laws.py").write_text(EXAMPLE.read_text())
    dist = site / "pdpkg-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: pdpkg\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[tsrsim.controllers]\npd_detumble = pdpkg.laws:PDDetumble\n")
    env = {"PYTHONPATH": f"{site}:{ROOT}", "PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl"}
    out = subprocess.run([sys.executable, "-m", "tsrsim", "list"], capture_output=True, text=True, env=env,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    line = next(x for x in out.stdout.splitlines() if x.strip().startswith("pd_detumble"))
    assert "PD detumble" in line and "entry point pd_detumble = pdpkg.laws:PDDetumble (pdpkg)" in line
    assert "[dual_arm;" in line
    tde = next(x for x in out.stdout.splitlines() if x.strip().startswith("tde "))
    assert tde.rstrip().endswith("[dual_arm; tsrsim]")
    run = subprocess.run([sys.executable, "-m", "tsrsim", "run", "detumble", "--controller", "pd_detumble",
                          "--duration", "0.2", "--out", str(tmp_path / "ep.mcap"), "--quiet"],
                         capture_output=True, text=True, env=env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "controller pd_detumble | completed" in run.stdout
