"""Scenario loading and validation: every bundled file loads; bad input gets one clear message."""
from __future__ import annotations

import textwrap

import pytest

from tsrsim.errors import ScenarioError
from tsrsim.paths import bundled_scenarios
from tsrsim.scenario import load_scenario

BUNDLED = bundled_scenarios()


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_bundled_scenarios_load(name):
    sc = load_scenario(name)
    assert sc.name == name


def test_case_files_extend_the_nominal():
    nominal = load_scenario("detumble")
    table4 = {"a": (180, 198), "b": (160, 176), "c": (120, 132), "d": (80, 88), "e": (20, 22)}
    for case, (mass, inertia) in table4.items():
        sc = load_scenario(f"detumble_case_{case}")
        assert (sc.dual_arm.target.mass_kg, sc.dual_arm.target.inertia_kg_m2) == (mass, inertia)
        assert sc.dual_arm.initial == nominal.dual_arm.initial
        assert sc.controller == nominal.controller


def _write(tmp_path, text, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


BASE = """\
name: t
system: dual_arm
"""


@pytest.mark.parametrize(
    "body, key, expected",
    [
        ("duration_s: 1\nfoo: 3\n", "foo", "unknown key"),
        ("physics:\n  timestepp_s: 0.01\n", "physics.timestepp_s", "unknown key"),
        ("duration_s: abc\n", "duration_s", "expected a number"),
        ("seed: 1.5\n", "seed", "expected an integer"),
        ("orbit:\n  enabled: 3\n", "orbit.enabled", "expected true or false"),
        ("dual_arm:\n  target:\n    mass_kg: -5\n", "dual_arm.target.mass_kg", "expected a value > 0.0"),
        ("physics:\n  integrator: leapfrog\n", "physics.integrator", "expected one of"),
        ("dual_arm:\n  initial:\n    arm_a_deg: [1, 2]\n", "dual_arm.initial.arm_a_deg", "list of 3"),
        ("control:\n  period_s: 0.0075\n", "control.period_s", "integer multiple"),
        ("duration_s: .inf\n", "duration_s", "finite"),
    ],
)
def test_bad_values_are_rejected_naming_file_key_and_expectation(tmp_path, body, key, expected):
    p = _write(tmp_path, BASE + body)
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert str(p) in msg and key in msg and expected in msg, msg
    assert "\n" not in msg


def test_missing_required_key(tmp_path):
    p = _write(tmp_path, "name: t\n")
    with pytest.raises(ScenarioError, match=r"key 'system': missing value"):
        load_scenario(p)


def test_malformed_yaml_names_line(tmp_path):
    p = _write(tmp_path, "name: t\nsystem: [dual_arm\n")
    with pytest.raises(ScenarioError, match=r"malformed YAML at line \d+"):
        load_scenario(p)


def test_not_a_mapping_and_missing_file(tmp_path):
    p = _write(tmp_path, "- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="expected a mapping"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "nope.yaml")


def test_circular_extends(tmp_path):
    _write(tmp_path, "extends: b.yaml\nname: a\nsystem: dual_arm\n", "a.yaml")
    _write(tmp_path, "extends: a.yaml\n", "b.yaml")
    with pytest.raises(ScenarioError, match="circular"):
        load_scenario(tmp_path / "a.yaml")


def test_overrides():
    sc = load_scenario("detumble", ["duration_s=2.5", "orbit.enabled=true", "dual_arm.target.mass_kg=150"])
    assert sc.duration_s == 2.5 and sc.orbit.enabled and sc.dual_arm.target.mass_kg == 150.0
    with pytest.raises(ScenarioError, match=r"key 'orbit.enabld': unknown key"):
        load_scenario("detumble", ["orbit.enabld=true"])
    with pytest.raises(ScenarioError, match="expected key.path=value"):
        load_scenario("detumble", ["duration_s"])


def test_round_trip_through_yaml(tmp_path):
    sc = load_scenario("detumble_case_c")
    p = tmp_path / "resolved.yaml"
    p.write_text(sc.to_yaml())
    assert load_scenario(p) == sc


def test_exponent_floats_without_a_dot_are_numbers():
    """PyYAML reads 1e-9 as a string (YAML 1.1); a float key accepts it as YAML 1.2 does."""
    sc = load_scenario("vbar_capture", ["tsr.tether.rho_kg_m=1e-9"])
    assert sc.tsr.tether.rho_kg_m == 1e-9
    with pytest.raises(ScenarioError, match="expected a number"):
        load_scenario("vbar_capture", ["tsr.tether.rho_kg_m=1e-9x"])
