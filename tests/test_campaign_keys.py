"""One element of a list key (``name[i]``) in ``--set``, in scenario overrides and in campaign
dispersions: set, validated (one line, exit 2), and reproduced by a worst case's rerun command."""
from __future__ import annotations

import shlex
from pathlib import Path

import pytest

import tsrsim
from tsrsim.campaign import load_campaign, run_campaign, samples
from tsrsim.campaign.report import rerun_command
from tsrsim.campaign.store import read_results
from tsrsim.cli import main
from tsrsim.errors import ScenarioError
from tsrsim.scenario.loader import get_key, key_text, split_key


def test_split_key_steps_and_inverse():
    assert split_key("tsr.target.inertia_kg_m2[2]") == ["tsr", "target", "inertia_kg_m2", 2]
    assert split_key("a[0][1].b") == ["a", 0, 1, "b"]
    assert key_text(split_key("a[0][1].b")) == "a[0][1].b"
    assert get_key({"a": [{"b": 3}]}, ["a", 0, "b"]) == 3 and get_key({"a": [1]}, ["a", 1]) is None
    for bad in ("a..b", "a[x]", "a[-1]", "[0]", "a[0", "a]0[", "a. b"):
        with pytest.raises(ScenarioError, match="dotted key path"):
            split_key(bad)


def test_set_one_element_of_a_list():
    sc = tsrsim.load_scenario("vbar_capture", ["tsr.target.inertia_kg_m2[2]=50", "tsr.target.position_m[0]=0.25"])
    assert sc.tsr.target.inertia_kg_m2 == (40.0, 40.0, 50.0)
    assert sc.tsr.target.position_m == (0.25, 200.0, 0.0)
    sc = tsrsim.load_scenario("detumble", {"dual_arm.initial.arm_a_deg[1]": -100.0})
    assert sc.dual_arm.initial.arm_a_deg == (144.0, -100.0, -34.0)
    # A later --set of the whole list wins, and an element after it edits the new list.
    sc = tsrsim.load_scenario("vbar_capture", ["tsr.target.inertia_kg_m2[0]=30", "tsr.target.inertia_kg_m2=[41,42,43]",
                                               "tsr.target.inertia_kg_m2[1]=44"])
    assert sc.tsr.target.inertia_kg_m2 == (41.0, 44.0, 43.0)


def test_element_of_a_list_the_file_leaves_to_its_default(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("name: s\nsystem: tsr\n")
    sc = tsrsim.load_scenario(p, ["tsr.target.inertia_kg_m2[2]=50"])
    assert sc.tsr.target.inertia_kg_m2 == (40.0, 40.0, 50.0)  # the others: the defaults


@pytest.mark.parametrize("setting, needles", [
    ("tsr.target.inertia_kg_m2[3]=1", ["'tsr.target.inertia_kg_m2[3]'", "index 3 out of range", "3 elements"]),
    ("tsr.target.mass_kg[0]=1", ["'tsr.target.mass_kg[0]'", "'tsr.target.mass_kg' is not a list"]),
    ("tsr.target.inertia_kg_m2[x]=1", ["name[i]"]),
    ("tsr.target.inertia_kg_m2[0][0]=1", ["'tsr.target.inertia_kg_m2[0]' is not a list"]),
    ("tsr.target.inertia_kg_m2[2]=-5", ["tsr.target.inertia_kg_m2"]),  # the element validated as the list
])
def test_bad_element_keys_one_line_exit_2(capsys, setting, needles):
    assert main(["validate", "vbar_capture", "--set", setting]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err


def _campaign(tmp_path, dispersions: str, extra: str = "") -> Path:
    p = tmp_path / "c.yaml"
    p.write_text("name: keys_test\nscenario: detumble\noverrides: {duration_s: 0.2" + extra + "}\n"
                 "samples: 3\nseed: 4\ndispersions:\n" + dispersions
                 + "metrics: [momentum_reduction]\nsuccess:\n  - {metric: momentum_reduction, op: '>=', value: 0.0}\n")
    return p


@pytest.mark.parametrize("key, needle", [
    ("dual_arm.initial.arm_a_deg[3]", "index 3 out of range"),
    ("dual_arm.target.mass_kg[0]", "is not a list"),
    ("dual_arm.initial.arm_a_deg[", "name[i]"),
])
def test_bad_element_dispersion_is_the_campaign_files_error(tmp_path, capsys, key, needle):
    p = _campaign(tmp_path, f"  {key}: {{dist: uniform, low: 1.0, high: 2.0}}\n")
    with pytest.raises(ScenarioError) as e:
        load_campaign(p)
    assert e.value.source == str(p) and key in e.value.key and needle in str(e.value)
    assert main(["campaign", "run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and needle in err, err


def test_relative_element_dispersion_multiplies_that_element(tmp_path):
    p = _campaign(tmp_path, "  dual_arm.initial.arm_a_deg[1]: {dist: uniform, low: 0.9, high: 1.1, relative: true}\n")
    vals = [s["values"]["dual_arm.initial.arm_a_deg[1]"] for s in samples(load_campaign(p))]
    assert len(vals) == 3 and all(-102.0 * 1.1 <= v <= -102.0 * 0.9 for v in vals) and len(set(vals)) == 3


def test_element_dispersion_rerun_command_reproduces_the_sample(tmp_path):
    """A list element and sensor noise dispersed: the worst case's rerun command (its --set
    values) gives the sample's scenario and metrics exactly."""
    p = _campaign(tmp_path, "  dual_arm.initial.arm_a_rate_rad_s[1]: {dist: normal, mean: 0.4, std: 0.05}\n"
                            "  sensors.qd.noise_std: {dist: uniform, low: 0.001, high: 0.01}\n",
                  ", sensors.q.noise_std: 0.002")
    camp = load_campaign(p)
    out = tmp_path / "out"
    run_campaign(camp, out, workers=1)
    rows = read_results(out).to_pylist()
    assert [r["status"] for r in rows] == ["completed"] * 3
    assert len({r["metric.momentum_reduction"] for r in rows}) == 3  # (the dispersion matters)
    for row in rows:
        words = shlex.split(rerun_command(camp.to_data(), row))
        assert words[:3] == ["tsrsim", "run", "detumble"]
        sets = [w for prev, w in zip(words, words[1:]) if prev == "--set"]
        assert "dual_arm.initial.arm_a_rate_rad_s[1]=" + repr(row["set.dual_arm.initial.arm_a_rate_rad_s[1]"]) in sets
        sc = tsrsim.load_scenario(words[2], sets)
        assert sc.dual_arm.initial.arm_a_rate_rad_s[1] == row["set.dual_arm.initial.arm_a_rate_rad_s[1]"]
        summary = tsrsim.Simulation(sc).run(tmp_path / f"r{row['sample']}.mcap").summary
        assert summary["momentum_reduction"] == row["metric.momentum_reduction"]
        assert summary["angular_momentum_norm_final"] == row["metric.angular_momentum_norm_final"]
