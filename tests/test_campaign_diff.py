"""``tsrsim campaign diff`` (identical tables across worker counts and engines; a changed,
missing or extra value found and named), the two-rate comparison statistics of the report
against independent computations, the report's comparison and grid tables, and the
``tsrsim campaign doc`` page."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate
from scipy import stats as sps

from tsrsim.campaign import load_campaign, run_campaign
from tsrsim.campaign.diff import diff_tables
from tsrsim.campaign.stats import newcombe, prob_greater
from tsrsim.campaign.store import read_results
from tsrsim.cli import main

CAMPAIGN = """\
name: diff_test
scenario: detumble
overrides: {duration_s: 0.1}
samples: 2
seed: 9
dispersions:
  controller.params.gain_set: {dist: grid, values: [tuned, paper]}
  sensors.qd.noise_std: {dist: grid, values: [0.0, 0.01]}
  dual_arm.initial.arm_a_deg[1]: {dist: normal, mean: -102.0, std: 1.0}
metrics: [momentum_reduction]
success:
  - {metric: momentum_reduction, op: ">=", value: 0.0002}
"""


@pytest.fixture(scope="module")
def camp_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("diffc") / "diff_test.yaml"
    p.write_text(CAMPAIGN)
    return p


@pytest.fixture(scope="module")
def one(camp_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("one")
    assert run_campaign(load_campaign(camp_file), out, workers=1).n_rows == 8
    return out


def _write_table(out: Path, table) -> None:
    import pyarrow.parquet as pq

    pq.write_table(table, out / "results.parquet")


def test_two_workers_identical_and_cli_exit_0(camp_file, one, tmp_path, capsys):
    two = tmp_path / "two"
    run_campaign(load_campaign(camp_file), two, workers=2)
    res = diff_tables(one, two)
    assert res.identical and res.rows == 8 and res.columns == len(read_results(one).column_names) - 1
    assert main(["campaign", "diff", str(one), str(two)]) == 0
    assert "identical: yes, 8 rows" in capsys.readouterr().out


@pytest.mark.xdist_group("ray")  # (one local Ray cluster at a time: both on one test worker)
def test_ray_engine_identical(camp_file, one, tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'tsrsim[ray]')")
    ray_out = tmp_path / "ray"
    run_campaign(load_campaign(camp_file), ray_out, engine="ray", workers=2)
    assert diff_tables(one, ray_out).identical


def test_a_changed_value_is_named_exit_1(one, tmp_path, capsys):
    import pyarrow as pa

    other = tmp_path / "other"
    shutil.copytree(one, other)
    t = read_results(other)
    col = "metric.momentum_reduction"
    vals = t.column(col).to_pylist()
    vals[5] = math.nextafter(vals[5], 1.0)  # one ulp: bit for bit, not approximately
    _write_table(other, t.set_column(t.column_names.index(col), col, pa.array(vals)))
    res = diff_tables(one, other)
    assert not res.identical and res.sample == 5 and res.column == col
    assert main(["campaign", "diff", str(one), str(other)]) == 1
    out = capsys.readouterr().out
    assert "sample 5" in out and col in out
    # wall time differs between any two runs and is ignored
    t2 = read_results(one)
    _write_table(other, t2.set_column(t2.column_names.index("wall_time_s"), "wall_time_s",
                                      pa.array([99.0] * t2.num_rows)))
    assert diff_tables(one, other).identical


def test_missing_row_and_column_are_named(one, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(one, other)
    t = read_results(one)
    _write_table(other, t.slice(0, 7))
    res = diff_tables(one, other)
    assert not res.identical and "sample 7 is missing" in res.reason
    _write_table(other, t.drop_columns(["metric.momentum_reduction"]))
    res = diff_tables(one, other)
    assert not res.identical and "'metric.momentum_reduction' is missing" in res.reason


def test_diff_of_a_folder_without_table_one_line_exit_2(one, tmp_path, capsys):
    assert main(["campaign", "diff", str(one), str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "results.parquet" in err


# --- the comparison of two success rates ----------------------------------------------------

def test_newcombe_against_the_published_values():
    # Newcombe (1998), Statistics in Medicine 17, 873-890, Table II, method 10.
    assert newcombe(56, 70, 48, 80) == pytest.approx((0.0524, 0.3339), abs=1e-4)
    assert newcombe(9, 10, 3, 10) == pytest.approx((0.1705, 0.8090), abs=1e-4)
    # equal rates: symmetric about 0
    lo, hi = newcombe(3, 6, 3, 6)
    assert lo == pytest.approx(-hi, abs=1e-15) and hi > 0


@pytest.mark.parametrize("k1, n1, k2, n2", [(20, 25, 10, 25), (3, 6, 3, 6), (0, 5, 5, 5), (12, 25, 14, 30)])
def test_prob_greater_against_numerical_integration(k1, n1, k2, n2):
    x, y = sps.beta(k1 + 1, n1 - k1 + 1), sps.beta(k2 + 1, n2 - k2 + 1)
    p, _ = integrate.quad(lambda t: x.pdf(t) * y.cdf(t), 0.0, 1.0, epsabs=1e-12)
    assert prob_greater(k1, n1, k2, n2) == pytest.approx(p, abs=1e-9)
    assert prob_greater(k1, n1, k2, n2) + prob_greater(k2, n2, k1, n1) == pytest.approx(1.0, abs=1e-12)


def test_report_comparison_and_grid_tables(one):
    from tsrsim.campaign.report import write_report

    rows = read_results(one).to_pylist()
    text = write_report(one).read_text()
    assert "## `controller.params.gain_set`: tuned against paper" in text
    ok = {g: sum(r["success"] for r in rows if r["set.controller.params.gain_set"] == g) for g in ("tuned", "paper")}
    line = next(ln for ln in text.splitlines() if ln.startswith("| all samples |") and "tuned" not in ln
                and f"| {ok['tuned']}/4 | {ok['paper']}/4 |" in ln)
    assert f"{prob_greater(ok['tuned'], 4, ok['paper'], 4):.3f}" in line
    assert "## Success over the grid" in text
    assert "`sensors.qd.noise_std` = 0.01" in text


def test_doc_page_from_two_folders(camp_file, one, tmp_path):
    out_md, images = tmp_path / "docs" / "campaigns.md", tmp_path / "docs" / "images" / "campaigns"
    copy = tmp_path / "copy"
    shutil.copytree(one, copy)
    assert main(["campaign", "doc", str(one), "--out", str(out_md), "--images", str(images),
                 "--diff", str(one), str(copy)]) == 0
    text = out_md.read_text()
    assert "tsrsim campaign run" in text and "--engine local" in text and "Machine:" in text
    assert "Wilson 95 % interval" in text and "## Engines: identical tables" in text
    assert "| yes | 8 |" in text
    links = [ln[ln.index("](") + 2:-1] for ln in text.splitlines() if ln.startswith("![")]
    assert len(links) == 2 and all((out_md.parent / ln).is_file() for ln in links)
