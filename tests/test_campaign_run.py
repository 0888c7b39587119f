"""Campaign runs: the same table for 1 and 2 workers and on Ray, a failing and a diverging sample
recorded as rows, resume after an interruption, the report and its rerun commands."""
from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from tsrsim.campaign import CampaignInterrupted, load_campaign, run_campaign, samples
from tsrsim.campaign.report import rerun_command, write_report
from tsrsim.campaign.store import read_results
from tsrsim.cli import main

# Short detumble runs (0.2 s). The mass is dispersed over a range that holds negative values
# (an invalid scenario: an 'error' row); gain_set 'paper' diverges at 0.15 s (a 'diverged' row).
CAMPAIGN = """\
name: run_test
scenario: detumble
overrides: {duration_s: 0.2}
samples: 3
seed: 11
dispersions:
  controller.params.gain_set: {dist: grid, values: [tuned, paper]}
  dual_arm.target.mass_kg: {dist: uniform, low: -100.0, high: 400.0}
metrics: [momentum_reduction]
success:
  - {metric: momentum_reduction, op: ">=", value: 0.0004}
"""


@pytest.fixture(scope="module")
def camp_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("campaign") / "run_test.yaml"
    p.write_text(CAMPAIGN)
    return p


def _table(out):
    t = read_results(out)
    return t.drop_columns(["wall_time_s"]).to_pylist()


@pytest.fixture(scope="module")
def reference(camp_file, tmp_path_factory):
    """The campaign on one local worker."""
    out = tmp_path_factory.mktemp("ref")
    res = run_campaign(load_campaign(camp_file), out, workers=1)
    assert res.n_run == res.n_rows == 6
    return out


def test_rows_statuses_and_failures_recorded(camp_file, reference):
    rows = read_results(reference).to_pylist()
    assert [r["sample"] for r in rows] == list(range(6))
    camp = load_campaign(camp_file)
    masses = [s["values"]["dual_arm.target.mass_kg"] for s in samples(camp)]
    assert any(m <= 0 for m in masses) and any(m > 0 for m in masses)  # (the seed gives both)
    assert {r["success"] for r in rows} == {True, False}
    for r, m in zip(rows, masses):
        assert r["set.dual_arm.target.mass_kg"] == m
        assert r["wall_time_s"] > 0
        if m <= 0:
            assert r["status"] == "error" and "dual_arm.target.mass_kg" in r["error"] and not r["success"]
            assert r["metric.momentum_reduction"] is None
        elif r["set.controller.params.gain_set"] == "paper":
            assert r["status"] == "diverged" and r["t_end_s"] == pytest.approx(0.15) and not r["success"]
            assert "simulation failed" in r["error"]
        else:
            assert r["status"] == "completed" and r["t_end_s"] == pytest.approx(0.2)
            assert r["success"] == (r["metric.momentum_reduction"] >= 0.0004)


def test_two_workers_via_cli_same_table_and_report(camp_file, reference, tmp_path, capsys):
    out = tmp_path / "two"
    assert main(["campaign", "run", str(camp_file), "--out", str(out), "--workers", "2"]) == 0
    assert _table(out) == _table(reference)
    assert "success" in capsys.readouterr().out
    assert main(["campaign", "report", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "Wilson 95 % interval" in text and "## Success by `controller.params.gain_set`" in text
    assert (out / "figures" / "hist_momentum_reduction.png").stat().st_size > 0
    assert (out / "figures" / "scatter_momentum_reduction.png").stat().st_size > 0


def test_resume_after_interrupt_runs_only_the_missing(camp_file, reference, tmp_path):
    out = tmp_path / "resume"
    seen = []

    def stop_after_two(row):
        seen.append(row["sample"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(CampaignInterrupted, match="2 of 6 samples"):
        run_campaign(load_campaign(camp_file), out, workers=1, on_row=stop_after_two)
    assert sorted(read_results(out).column("sample").to_pylist()) == sorted(seen)
    res = run_campaign(load_campaign(camp_file), out, workers=1)
    assert res.n_before == 2 and res.n_run == 4
    assert _table(out) == _table(reference)
    assert run_campaign(load_campaign(camp_file), out, workers=1).n_run == 0


def test_rerun_command_reproduces_the_sample(camp_file, reference):
    import tsrsim

    camp = load_campaign(camp_file)
    row = next(r for r in read_results(reference).to_pylist() if r["status"] == "completed")
    words = shlex.split(rerun_command(camp.to_data(), row))
    assert words[:3] == ["tsrsim", "run", "detumble"]
    sets = [w for prev, w in zip(words, words[1:]) if prev == "--set"]
    sc = tsrsim.load_scenario(words[2], sets)
    assert sc.seed == row["seed"] and sc.dual_arm.target.mass_kg == row["set.dual_arm.target.mass_kg"]
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        summary = tsrsim.Simulation(sc).run(Path(d) / "x.mcap").summary
        assert summary["momentum_reduction"] == row["metric.momentum_reduction"]


@pytest.mark.xdist_group("ray")  # (one local Ray cluster at a time: both on one test worker)
def test_ray_engine_same_table(camp_file, reference, tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'tsrsim[ray]')")
    out = tmp_path / "ray"
    res = run_campaign(load_campaign(camp_file), out, engine="ray", workers=2)
    assert res.n_run == 6
    assert _table(out) == _table(reference)


def test_ctrl_c_writes_the_table_and_exits_130(camp_file, reference, tmp_path):
    """SIGINT to the driver of ``tsrsim campaign run`` (its workers ignore it): exit 130, one
    line, the table so far readable; the same command then completes the table."""
    import os
    import signal
    import subprocess
    import sys
    import time

    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "sigint"
    cmd = [sys.executable, "-m", "tsrsim", "campaign", "run", str(camp_file), "--out", str(out), "--workers", "1"]
    env = {**os.environ, "PYTHONPATH": str(root)}
    proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "campaign.json").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().count("\n") == 0 and "interrupted:" in err and "Traceback" not in err
    first = set(read_results(out).column("sample").to_pylist())
    assert len(first) < 6
    # The rest, keeping the logs of failures (not a change of the campaign: the folder is resumed).
    r = subprocess.run(cmd + ["--keep-logs", "failures"], cwd=root, env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"({len(first)} already there)" in r.stdout or not first
    assert _table(out) == _table(reference)
    # A log for each sample run now that ran (not an 'error' before the run) and did not succeed.
    expected = {f"sample_{row['sample']:06d}.mcap" for row in read_results(out).to_pylist()
                if row["sample"] not in first and row["status"] != "error" and not row["success"]}
    assert expected and {p.name for p in (out / "logs").glob("*.mcap")} == expected


def test_an_interrupted_campaign_leaves_no_worker_process(camp_file, tmp_path):
    """The local engine's workers are all ended when the campaign is interrupted (its pool
    replaced multiprocessing.Pool, whose terminate() could hang on a replaced worker)."""
    import multiprocessing as mp

    def stop_at_first(row):
        raise KeyboardInterrupt

    with pytest.raises(CampaignInterrupted):
        run_campaign(load_campaign(camp_file), tmp_path / "stop", workers=2, on_row=stop_at_first)
    assert mp.active_children() == []
