"""Campaign files, samplers and statistics (no simulation runs: fast)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from tsrsim.campaign import load_campaign, samples
from tsrsim.campaign.runner import _check_folder
from tsrsim.campaign.sampling import latin_hypercube, ppf, sample_seed
from tsrsim.campaign.spec import Choice, LogNormal, Normal, TruncatedNormal, Uniform, bundled_campaigns
from tsrsim.campaign.stats import Z95, describe, wilson
from tsrsim.errors import ScenarioError, TsrsimError

ROOT = Path(__file__).resolve().parent.parent


def _write(tmp_path, text: str, name="c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


BASE = """\
name: t
scenario: detumble
overrides: {duration_s: 0.2}
samples: 6
seed: 5
"""


# --- statistics ------------------------------------------------------------------------

def test_wilson_known_values_and_quadratic():
    # 0/10: upper bound z^2 / (n + z^2) = 0.2775; 10/10 its mirror; 5/10 symmetric about 0.5.
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(Z95 ** 2 / (10 + Z95 ** 2), abs=1e-12)
    assert hi == pytest.approx(0.2775, abs=1e-4)
    assert wilson(10, 10) == pytest.approx((1 - hi, 1.0), abs=1e-12)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    # Independent: the bounds are the roots in p of (p - k/n)^2 = z^2 p (1 - p) / n.
    for k, n in [(1, 7), (81, 263), (37, 40), (500, 1000)]:
        ph = k / n
        a = 1 + Z95 ** 2 / n
        roots = np.sort(np.roots([a, -(2 * ph + Z95 ** 2 / n), ph ** 2]).real)
        assert wilson(k, n) == pytest.approx(tuple(roots), abs=1e-12)
    assert wilson(0, 0) == (0.0, 1.0)


def test_describe_percentiles():
    s = describe([float(v) for v in range(101)] + [None, float("nan")])
    assert s["n"] == 101 and s["p50"] == 50.0 and s["p5"] == 5.0 and s["p95"] == 95.0
    assert s["min"] == 0.0 and s["max"] == 100.0 and s["mean"] == 50.0


# --- samplers --------------------------------------------------------------------------

N = 200_000
U = (np.arange(N) + np.random.default_rng(0).random(N)) / N  # stratified: small sampling error


def _close(x, mean, var, k=5.0):
    """Sample mean within k standard errors, sample variance within 2 %."""
    assert abs(x.mean() - mean) < k * math.sqrt(var / len(x)), (x.mean(), mean)
    assert x.var() == pytest.approx(var, rel=0.02)


def test_uniform_normal_lognormal_moments():
    rng = np.random.default_rng(1)
    u = rng.random(N)
    _close(ppf(Uniform(low=2.0, high=5.0), u), 3.5, 9.0 / 12)
    _close(ppf(Normal(mean=-1.0, std=0.3), u), -1.0, 0.09)
    mu, s = 0.2, 0.25
    x = ppf(LogNormal(mu=mu, sigma=s), u)
    _close(x, math.exp(mu + s * s / 2), (math.exp(s * s) - 1) * math.exp(2 * mu + s * s))
    assert np.median(x) == pytest.approx(math.exp(mu), rel=0.01)


def test_truncated_normal_closed_form():
    mean, std, low, high = 1.0, 0.1, 0.85, 1.3
    a, b = (low - mean) / std, (high - mean) / std
    Z = sps.norm.cdf(b) - sps.norm.cdf(a)
    m = mean + std * (sps.norm.pdf(a) - sps.norm.pdf(b)) / Z
    v = std ** 2 * (1 + (a * sps.norm.pdf(a) - b * sps.norm.pdf(b)) / Z - ((sps.norm.pdf(a) - sps.norm.pdf(b)) / Z) ** 2)
    x = ppf(TruncatedNormal(mean=mean, std=std, low=low, high=high), np.random.default_rng(2).random(N))
    assert x.min() >= low and x.max() <= high
    _close(x, m, v)


def test_choice_frequencies():
    d = Choice(values=("a", "b", "c"), weights=(1.0, 2.0, 7.0))
    x = ppf(d, np.random.default_rng(3).random(N))
    for v, p in zip(d.values, (0.1, 0.2, 0.7)):
        f = sum(1 for y in x if y == v) / N
        assert abs(f - p) < 5 * math.sqrt(p * (1 - p) / N), (v, f)


def test_latin_hypercube_one_point_per_stratum():
    n, dims = 50, 3
    u = latin_hypercube(n, dims, np.random.default_rng(4))
    for j in range(dims):
        assert sorted(np.floor(u[:, j] * n).astype(int)) == list(range(n))
    assert not np.array_equal(np.argsort(u[:, 0]), np.argsort(u[:, 1]))  # dimensions permuted independently


def test_lhs_campaign_stratified_and_sample_seeds(tmp_path):
    p = _write(tmp_path, BASE.replace("samples: 6", "samples: 40") + """\
sampling: lhs
dispersions:
  dual_arm.target.mass_kg: {dist: uniform, low: 100.0, high: 300.0}
""")
    s = samples(load_campaign(p))
    m = np.array([x["values"]["dual_arm.target.mass_kg"] for x in s])
    assert sorted(np.floor((m - 100.0) / 200.0 * 40).astype(int)) == list(range(40))
    assert [x["seed"] for x in s] == [sample_seed(5, i) for i in range(40)]
    assert len({x["seed"] for x in s}) == 40


# --- campaign files --------------------------------------------------------------------

DISP = """\
dispersions:
  dual_arm.target.mass_kg: {dist: normal, mean: 1.0, std: 0.05, relative: true}
  controller.name: {dist: choice, values: [tde_asmc, tde]}
  dual_arm.target.inertia_kg_m2: {dist: grid, values: [150.0, 250.0]}
"""


def test_random_samples_reproducible_and_independent_of_count(tmp_path):
    p = _write(tmp_path, BASE + DISP)
    a, b = samples(load_campaign(p)), samples(load_campaign(p))
    assert a == b
    more = samples(load_campaign(p, samples=9))
    assert len(a) == 12 and len(more) == 18
    # sample i takes grid point i % n_grid (the points in turn); random draw i depends on i only
    assert [x["values"]["dual_arm.target.inertia_kg_m2"] for x in a] == [150.0, 250.0] * 6
    assert [x["values"]["dual_arm.target.mass_kg"] for x in a[:6]] == [x["values"]["dual_arm.target.mass_kg"] for x in more[:6]]
    other = samples(load_campaign(_write(tmp_path, (BASE + DISP).replace("seed: 5", "seed: 6"), "d.yaml")))
    assert [x["values"] for x in other] != [x["values"] for x in a]


def test_relative_dispersion_multiplies_the_base_value(tmp_path):
    c = load_campaign(_write(tmp_path, BASE + DISP))
    u = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(0, 3))).random(2)
    assert samples(c, [3])[0]["values"]["dual_arm.target.mass_kg"] == pytest.approx(
        200.0 * (1.0 + 0.05 * sps.norm.ppf(u[0])), rel=1e-12)


def test_bundled_campaigns_load():
    names = bundled_campaigns()
    assert {"detumble_inertia", "capture_artc_vs_tc", "capture_contact_sweep"} <= set(names)
    sweep = load_campaign("capture_contact_sweep")
    assert sweep.n_total == 2 * 4 * 3
    cap = load_campaign("capture_artc_vs_tc")
    assert cap.n_total == 4 * 25
    assert cap.overrides["sensors.xi.delay_steps"] == 1 and "tsr.target.position_m[0]" in cap.dispersions
    det = load_campaign("detumble_inertia")
    assert det.n_total == 5 * 3 * 8 and {s["scenario"] for s in samples(det, range(0, 120, 24))} == {
        str((ROOT / "scenarios" / f"detumble_case_{c}.yaml").resolve()) for c in "abcde"}
    assert [s["values"]["sensors.qd.noise_std"] for s in samples(det, range(3))] == [0.0, 1e-4, 5e-4]
    assert det.overrides["sensors.q.noise_std"] == 1e-4


@pytest.mark.parametrize("text, key, expected", [
    (BASE + "bogus: 1\n", "bogus", "unknown key"),
    (BASE + "dispersions:\n  dual_arm.target.mass_kg: {dist: gamma}\n", "dispersions.dual_arm.target.mass_kg.dist",
     "expected one of: uniform"),
    (BASE + "dispersions:\n  dual_arm.target.mass_kg: {dist: uniform, low: 3, high: 2}\n",
     "dispersions.dual_arm.target.mass_kg", "high > low"),
    (BASE + "dispersions:\n  dual_arm.target.mass_kg: {dist: normal, mean: 1}\n",
     "dispersions.dual_arm.target.mass_kg.std", "missing value"),
    (BASE + "dispersions:\n  dual_arm.target.mas_kg: {dist: uniform, low: 1, high: 2}\n",
     "dispersions.dual_arm.target.mas_kg", "unknown key"),
    (BASE + "dispersions:\n  controller.name: {dist: choice, values: [tde, 3]}\n", "dispersions.controller.name",
     "value 3"),
    (BASE + "dispersions:\n  dual_arm.target.mass_kg: {dist: choice, values: [1, 2], weights: [1]}\n",
     "dispersions.dual_arm.target.mass_kg", "2 weights"),
    (BASE + "dispersions:\n  seed: {dist: choice, values: [1]}\n", "dispersions.seed", "per-sample seed"),
    (BASE.replace("duration_s: 0.2", "duration_s: -1"), "overrides.duration_s", "> 0"),
    (BASE.replace("scenario: detumble", "scenario: nowhere.yaml"), "scenario", "file not found"),
    (BASE.replace("samples: 6", "samples: 0"), "samples", ">= 1"),
    (BASE + "sampling: sobol\n", "sampling", "one of"),
    (BASE + "success:\n  - {metric: x, op: '=>', value: 1}\n", "success[0].op", "one of"),
])
def test_bad_campaign_files_name_the_file_and_key(tmp_path, text, key, expected):
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load_campaign(p)
    assert err.value.source == str(p) and err.value.key == key, str(err.value)
    assert expected in str(err.value)
    assert "\n" not in str(err.value)


def test_cli_bad_campaign_exit_2_one_line(tmp_path):
    p = _write(tmp_path, BASE + "dispersions:\n  dual_arm.target.mass_kg: {dist: gamma}\n")
    r = subprocess.run([sys.executable, "-m", "tsrsim", "campaign", "run", str(p), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert str(p) in r.stderr and "dispersions.dual_arm.target.mass_kg.dist" in r.stderr
    r = subprocess.run([sys.executable, "-m", "tsrsim", "campaign", "report", str(tmp_path / "none")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and "not found" in r.stderr and "Traceback" not in r.stderr


def test_folder_of_another_campaign_is_refused(tmp_path):
    p = _write(tmp_path, BASE + DISP)
    c = load_campaign(p)
    out = tmp_path / "out"
    out.mkdir()
    (out / "campaign.json").write_text(json.dumps({"campaign": {**c.to_data(), "seed": 99}}))
    with pytest.raises(TsrsimError, match="another campaign .*'seed'"):
        _check_folder(c, out)
    (out / "campaign.json").write_text(json.dumps({"campaign": {**c.to_data(), "samples": 99}}))
    _check_folder(c, out)  # random sampling: more (or fewer) samples extend the same table


def test_a_random_campaign_with_a_grid_extends_to_the_same_rows(tmp_path):
    """Extending with --samples keeps the first rows (a resumed folder runs only the new ones):
    every sample of the smaller campaign is, point and draws and seed, the larger one's."""
    grid = ("dispersions:\n  controller.name: {dist: grid, values: [tde, tde_asmc]}\n"
            "  dual_arm.target.b_t_m: {dist: grid, values: [0.2, 0.3, 0.4]}\n"
            "  dual_arm.target.mass_kg: {dist: uniform, low: 150.0, high: 250.0}\n")
    small = load_campaign(_write(tmp_path, BASE.replace("samples: 6", "samples: 2") + grid, "s.yaml"))
    large = load_campaign(_write(tmp_path, BASE.replace("samples: 6", "samples: 5") + grid, "l.yaml"))
    a, b = samples(small), samples(large)
    assert len(a) == 12 and len(b) == 30
    assert a == b[:12]
    for n, camp in ((12, small), (30, large)):  # each point equally often
        points = [(s["values"]["controller.name"], s["values"]["dual_arm.target.b_t_m"]) for s in samples(camp)]
        assert {points.count(p) for p in set(points)} == {n // 6} and len(set(points)) == 6


def test_unknown_success_metric_is_the_campaign_files_error(tmp_path):
    from tsrsim.campaign.runner import _check_metrics

    p = _write(tmp_path, BASE + "success:\n  - {metric: momentum_reductio, op: '>=', value: 0.9}\n")
    row = {"sample": 0, "status": "completed", "metric.momentum_reduction": 0.5}
    with pytest.raises(ScenarioError) as err:
        _check_metrics(load_campaign(p), row)
    assert err.value.source == str(p) and err.value.key == "success[0].metric"
    assert "momentum_reduction" in str(err.value)


def test_store_keeps_columns_a_first_row_lacks_and_merges_in_sample_order(tmp_path):
    from tsrsim.campaign.store import ResultStore, read_results

    st = ResultStore(tmp_path, flush_rows=2)
    st.add({"sample": 3, "seed": 1, "status": "error", "error": "bad", "success": False, "t_end_s": None,
            "set.k": 1.0, "wall_time_s": 0.1})
    st.add({"sample": 1, "seed": 2, "status": "completed", "error": None, "success": True, "t_end_s": 0.2,
            "set.k": 2.0, "metric.m": 5, "metric.ok": True, "wall_time_s": 0.2})  # -> a part
    st.add({"sample": 0, "seed": 3, "status": "completed", "error": None, "success": True, "t_end_s": 0.2,
            "set.k": 3.0, "metric.m": 2.5, "metric.ok": False, "wall_time_s": 0.3})
    assert st.done() == {1, 3}
    assert st.merge(["k"]) == 3 and not (tmp_path / "parts").exists()
    t = read_results(tmp_path)
    assert t.column_names == ["sample", "seed", "status", "error", "success", "t_end_s", "set.k", "metric.m",
                              "metric.ok", "wall_time_s"]
    assert t.column("sample").to_pylist() == [0, 1, 3]
    assert t.column("metric.m").to_pylist() == [2.5, 5.0, None]  # int and float: float
    assert t.column("metric.ok").to_pylist() == [False, True, None]


def test_store_merges_block_by_block_from_many_parts_the_last_row_of_each_sample(tmp_path, monkeypatch):
    """The merge streams (blocks of MERGE_BLOCK rows from a cache of a few parts): many one-row
    parts out of order, a sample written twice (the later row wins), blocks of 3 rows, and
    a column whose kinds differ between parts (int and float: float; with text: text)."""
    import random

    from tsrsim.campaign import store as store_mod
    from tsrsim.campaign.store import ResultStore, read_results

    monkeypatch.setattr(store_mod, "MERGE_BLOCK", 3)
    rng = random.Random(3)
    order = list(range(40))
    rng.shuffle(order)
    rows = [{"sample": i, "seed": i, "status": "completed", "error": None, "success": i % 3 == 0, "t_end_s": 1.0,
             "set.k": float(i), "metric.m": i if i % 2 else i + 0.5, "metric.t": "x" if i == 7 else i,
             "wall_time_s": 0.1} for i in order]
    rows.append({**rows[5], "metric.m": -1.0, "success": True})  # the same sample again: this row wins
    st = ResultStore(tmp_path, flush_rows=1)
    for r in rows:
        st.add(r)
    assert st.merge(["k"]) == 40
    t = read_results(tmp_path)
    expected = {r["sample"]: r for r in rows}  # (later rows replace earlier ones)
    assert t.column("sample").to_pylist() == list(range(40))
    assert t.column("metric.m").type == "double"
    assert t.column("metric.m").to_pylist() == [float(expected[i]["metric.m"]) for i in range(40)]
    assert t.column("metric.t").to_pylist() == [str(expected[i]["metric.t"]) for i in range(40)]
    assert t.column("success").to_pylist() == [expected[i]["success"] for i in range(40)]
    assert st.successes() == sum(expected[i]["success"] for i in range(40))


@pytest.mark.parametrize("sampling", ["random", "lhs"])
def test_tasks_made_in_chunks_are_the_tasks_of_the_whole_campaign(tmp_path, sampling):
    """The driver makes the workers' tasks a chunk at a time (memory flat in the number of
    samples): a sample's task is the same whichever chunk asks for it, also for a Latin
    hypercube (whose strata span the whole campaign) and for the samples left by a resume."""
    from tsrsim.campaign.runner import _tasks_in_chunks, tasks

    p = _write(tmp_path, BASE.replace("samples: 6", "samples: 23") + f"""\
sampling: {sampling}
dispersions:
  dual_arm.target.mass_kg: {{dist: uniform, low: 100.0, high: 300.0}}
  dual_arm.target.inertia_kg_m2: {{dist: normal, mean: 100.0, std: 5.0}}
""")
    camp = load_campaign(p)
    left = [i for i in range(23) if i % 4]  # (as after a resume)
    whole = tasks(camp, left)
    assert list(_tasks_in_chunks(camp, left, "none", None, chunk=5)) == whole
    assert len({t["values"]["dual_arm.target.mass_kg"] for t in whole}) == len(left)
