"""docs/results.md's capture section is generated from the runs' metrics: the table has a row
per run and the sentences follow the numbers (synthetic metrics, no simulation)."""
from __future__ import annotations

from tsrsim.analysis.results import Variant, result_sets
from tsrsim.systems.tsr.results import _capture_sentences, _capture_table, capture_variants


def _row(label, **m):
    base = {"status": "completed", "contact_count": {"a0a1": 2}, "contact_count_after_20s": {"a0a1": 1},
            "caged": True, "captured": True, "capture_detail": "d"}
    base.update(m)
    return {"variant": Variant("vbar_capture", label, ()), **base}


def test_capture_sentences_follow_the_metrics():
    rows = [
        _row("artc analytic", length_settle_before_grasp_s=11.0, alpha_settle_before_grasp_s=1.3,
             psi_settle_before_grasp_s=None, target_yaw_final_deg=40.0),
        _row("tc analytic", length_settle_before_grasp_s=14.0, alpha_settle_before_grasp_s=1.3,
             psi_settle_before_grasp_s=None, target_yaw_final_deg=25.0, captured=False, caged=False),
        _row("artc literal K", caged=False, captured=False),
    ]
    text = "\n".join(_capture_sentences(rows))
    assert "l before the grasp (band 0.01 deg / 0.01 m): ARTC 11 s, TC 14 s; ARTC settles first" in text
    assert "alpha before the grasp (band 0.01 deg / 0.01 m): ARTC 1.3 s, TC 1.3 s; both at the same time" in text
    assert "psi before the grasp (band 0.01 deg / 0.01 m): ARTC never s, TC never s; neither settles" in text
    assert "Caged at the end: artc analytic; not caged: tc analytic." in text
    assert "ARTC captured (d); TC not caged (d)" in text
    assert "artc literal K: not caged" in text
    rows[0]["length_settle_before_grasp_s"] = 20.0
    assert "TC settles first or ARTC never does" in "\n".join(_capture_sentences(rows))


def test_capture_table_has_a_row_per_run_and_the_seed():
    rows = [_row(v.label) for v in capture_variants()]
    lines = _capture_table(rows)
    assert len(lines) == 2 + 2 + len(rows)  # header, rule, chapter ARTC / TC, runs
    assert all(line.count("|") == lines[0].count("|") for line in lines)
    assert len({v.label for v in capture_variants()}) == len(rows)  # labels are unique (file stems)


def test_the_result_sets_come_from_the_plugins():
    """`tsrsim results detumble` / `capture`: each set is its system's (SystemPlugin.results)."""
    sets = result_sets()
    assert list(sets) == ["detumble", "capture"]
    assert sets["detumble"].run.__module__ == "tsrsim.systems.dual_arm.results"
    assert sets["capture"].run.__module__ == "tsrsim.systems.tsr.results"


def test_results_cli_keeps_its_options():
    from tsrsim.cli import build_parser

    args = build_parser("results").parse_args(["results", "detumble", "--duration", "2", "--torque-limit", "3"])
    assert (args.which, args.duration, args.torque_limit, args.out) == ("detumble", 2.0, 3.0, "docs/results.md")
    args = build_parser("results").parse_args(["results", "capture"])
    assert args.which == "capture" and args.runs == "runs/results"
