"""Command-line options: one documented order (file -> --controller -> --duration -> --set),
none discarding another, and no option accepted that would change nothing (issue 10, item 4)."""
from __future__ import annotations

import textwrap

import numpy as np
import pytest
import yaml

from tsrsim.cli import main
from tsrsim.errors import ScenarioError
from tsrsim.io.log import read_log
from tsrsim.scenario import load_scenario
from tsrsim.core.loop import Simulation


def _embedded(path) -> dict:
    return yaml.safe_load(read_log(path).attachments["scenario.yaml"])


def test_controller_option_keeps_set_params(tmp_path):
    """--controller tde --set controller.params.gain_set=paper runs the paper's set: the log's
    scenario says so, and the run diverges as the paper's set does in our model (exit 1)."""
    out = tmp_path / "paper.mcap"
    rc = main(["run", "detumble", "--controller", "tde", "--set", "controller.params.gain_set=paper",
               "--duration", "1", "--out", str(out), "--quiet"])
    ctrl = _embedded(out)["controller"]
    assert ctrl == {"name": "tde", "params": {"gain_set": "paper"}}  # the file's T_d (tde_asmc's) dropped
    assert rc == 1


def test_controller_option_drops_only_another_laws_file_params(tmp_path):
    (tmp_path / "base.yaml").write_text(load_scenario("detumble").to_yaml())
    p = tmp_path / "s.yaml"
    p.write_text("extends: base.yaml\ncontroller:\n  name: tde\n  params:\n    T_d: 20.0\n")
    same = load_scenario(p, ["controller.params.gain_set=paper"], controller="tde")
    assert same.controller.params == {"T_d": 20.0, "gain_set": "paper"}  # same law: the file's params stay
    other = load_scenario(p, ["controller.params.gain_set=paper"], controller="tde_asmc")
    assert other.controller.name == "tde_asmc" and other.controller.params == {"gain_set": "paper"}


def test_set_applies_after_duration(tmp_path):
    """--set comes last: --set duration_s=0.3 wins over --duration 0.2 (today the reverse)."""
    out = tmp_path / "d.mcap"
    assert main(["run", "detumble", "--duration", "0.2", "--set", "duration_s=0.3", "--out", str(out),
                 "--quiet"]) == 0
    t_last = read_log(out).messages["/dual_arm/state"][-1][0]
    assert t_last == 300_000_000


def test_option_order_is_in_run_help(capsys):
    from tsrsim.scenario import OPTION_ORDER

    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "options apply in this order" in out
    for step in OPTION_ORDER.splitlines():
        assert " ".join(step.split()) in out


def _fails(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def test_empty_controller_is_an_error_naming_the_key(capsys):
    _fails(capsys, ["validate", "detumble", "--set", "controller="], "key 'controller'", "expected a mapping")


@pytest.mark.parametrize("scenario, key", [
    ("detumble", "tsr.contact.model=mujoco"),
    ("detumble", "tsr.tether.n_segments=5"),
    ("vbar_capture", "dual_arm.target.mass_kg=150"),
])
def test_other_systems_keys_are_errors(capsys, scenario, key):
    name = key.split("=")[0]
    _fails(capsys, ["validate", scenario, "--set", key], f"key '{name}'", "applies to system")


def test_other_systems_section_in_a_file(tmp_path):
    p = tmp_path / "mixed.yaml"
    p.write_text("name: m\nsystem: dual_arm\ntsr:\n  contact:\n    model: mujoco\n")
    with pytest.raises(ScenarioError, match=r"key 'tsr.contact.model': applies to system 'tsr'") as info:
        load_scenario(p)
    assert str(p) in str(info.value)


def test_compare_contact_on_a_dual_arm_scenario_is_refused(tmp_path, capsys):
    out_dir = tmp_path / "cmp"
    err = _fails(capsys, ["compare", "detumble", "--contact", "analytic,mujoco", "--duration", "0.1",
                          "--out-dir", str(out_dir), "--no-plot"], "compare --contact", "tsr.contact.model")
    assert "dual_arm" in err or "not 'tsr'" in err
    assert not list(out_dir.glob("*.mcap"))  # nothing ran


def test_compare_controller_variants_keep_set_params(tmp_path):
    from tsrsim.analysis.compare import load_variants

    (label_a, a), (label_b, b) = load_variants(
        "detumble", [("controller=tde", "tde", []), ("controller=tde_asmc", "tde_asmc", [])],
        ["controller.params.gain_set=paper"], duration=0.5)
    assert a.controller.params == {"gain_set": "paper"}  # tde: the file's (tde_asmc's) T_d dropped
    assert b.controller.params == {"gain_set": "paper", "T_d": 15.0}  # the file's own law keeps its params
    assert a.duration_s == b.duration_s == 0.5


def test_H_bar_ignored_by_the_default_estimate_is_an_error(capsys):
    _fails(capsys, ["validate", "detumble", "--set", "controller.params.H_bar=[1, 1, 1, 1, 1, 1, 1]"],
           "'H_bar'", "inertia_estimate: diagonal")
    _fails(capsys, ["validate", "detumble", "--controller", "tde", "--set",
                    "controller.params.H_bar=[1, 1, 1, 1, 1, 1, 1]"], "'H_bar'", "inertia_estimate")


def test_H_bar_acts_under_the_diagonal_estimate():
    H = [1.0, 0.5, 0.25, 0.125, 2.0, 3.0, 4.0]
    sc = load_scenario("detumble", [f"controller.params.H_bar={H}", "controller.params.inertia_estimate=diagonal",
                                    "duration_s=0.01"])
    ctrl = Simulation(sc).controller
    np.testing.assert_array_equal(ctrl.gains.H_bar, H)
    assert ctrl.H_bar.ndim == 1 and not ctrl.constants[0]["full_H"]  # the diagonal acts


def test_H_bar_scale_ignored_by_the_diagonal_estimate_is_an_error(capsys):
    _fails(capsys, ["validate", "detumble", "--set", "controller.params.gain_set=paper", "--set",
                    "controller.params.H_bar_scale=0.1"], "'H_bar_scale'", "inertia_estimate: nominal_model")


@pytest.mark.parametrize("text, value", [("1e6", 1e6), ("2.5E-3", 2.5e-3), ("-1e+1", -10.0), ("15", 15)])
def test_exponent_numbers_in_set_are_numbers(text, value):
    sc = load_scenario("detumble", [f"controller.params.T_d={text}"])
    got = sc.controller.params["T_d"]
    assert got == value and isinstance(got, (int, float)) and not isinstance(got, bool)


def test_exponent_T_d_is_accepted_by_the_controller(capsys):
    assert main(["validate", "detumble", "--set", "controller.params.T_d=1e2"]) == 0


def test_exponent_numbers_in_a_file_and_in_a_set_list(tmp_path):
    p = tmp_path / "e.yaml"
    p.write_text("extends: %s\ncontroller:\n  params:\n    T_d: 2e1\n" % (tmp_path / "base.yaml"))
    (tmp_path / "base.yaml").write_text(load_scenario("detumble").to_yaml())
    assert load_scenario(p).controller.params["T_d"] == 20.0
    sc = load_scenario("detumble", ["controller.params.K_lambda=[1e-3, 2e-3, 3e-3, 4e-3, 5e-3, 6e-3, 7e-3]"])
    assert sc.controller.params["K_lambda"] == [1e-3, 2e-3, 3e-3, 4e-3, 5e-3, 6e-3, 7e-3]


@pytest.mark.parametrize("body, key, line", [
    ("name: t\nsystem: dual_arm\nduration_s: 1\nduration_s: 2\n", "duration_s", 4),
    ("name: t\nsystem: dual_arm\ncontroller:\n  name: tde\n  params:\n    T_d: 10\n    T_d: 20\n",
     "controller.params.T_d", 7),
    ("name: t\nsystem: dual_arm\ndual_arm:\n  target:\n    mass_kg: 1\n  target:\n    b_t_m: 0.3\n",
     "dual_arm.target", 6),
])
def test_duplicate_keys_in_a_file_are_errors(tmp_path, body, key, line):
    p = tmp_path / "dup.yaml"
    p.write_text(textwrap.dedent(body))
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert str(p) in msg and f"key '{key}'" in msg and "duplicate" in msg and f"line {line}" in msg, msg


def test_duplicate_keys_in_a_set_value():
    with pytest.raises(ScenarioError, match=r"gives key 'T_d' twice"):
        load_scenario("detumble", ["controller.params={T_d: 1, T_d: 2}"])


def test_every_key_of_validate_keys_is_settable_on_its_system(capsys):
    """Each leaf key `validate --keys` lists, set to its listed default, is accepted by --set on a
    scenario of the system it belongs to (the other system's keys are refused)."""
    from tsrsim.scenario.typed import describe
    from tsrsim.scenario import Scenario

    from tsrsim import systems

    assert main(["validate", "--keys"]) == 0
    printed = [line.split()[0] for line in capsys.readouterr().out.splitlines() if line.strip()]
    rows = describe(Scenario)
    for name in ("dual_arm", "tsr"):  # each system's block, from its plug-in
        rows += [(name, "mapping", None, "")] + describe(systems.get(name).config, name)
    assert printed == [key for key, *_ in rows]
    for key, tp, default, _ in rows:
        if tp == "mapping" and key != "controller.params" or default == "(required)":
            continue
        value = yaml.safe_dump(default, default_flow_style=True).strip().removesuffix("...").strip()
        scenario = "vbar_capture" if key.startswith("tsr.") else "detumble"
        load_scenario(scenario, [f"{key}={value}"])
        other = "detumble" if key.startswith("tsr.") else "vbar_capture"
        if key.split(".")[0] in ("tsr", "dual_arm"):
            with pytest.raises(ScenarioError, match="applies to system"):
                load_scenario(other, [f"{key}={value}"])
