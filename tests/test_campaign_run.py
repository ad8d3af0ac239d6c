"""Campaigns on the `small` scenario (target stage only): 2 axes x 2 seeds with 2 workers; the same
through a Dask LocalCluster; resume; failures; keep=metrics; report; the CLI."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

from hdtsim.campaign.executor import FAULT_ENV, run_campaign
from hdtsim.campaign.results import read_results
from hdtsim.campaign.sweep import load_and_expand

CAMPAIGN = {
    "name": "t2x2", "description": "2 axes x 2 seeds", "base": "small", "seed": 5, "repetitions": 2,
    "stages": ["target"],
    "sweep": {"axes": [{"path": "target.survey.point_sigma_m", "values": [0.002, 0.02]},
                       {"path": "target.hemispheres.0.radius_m", "values": [0.9, 1.0]}]},
}
NONDETERMINISTIC = ("elapsed_s",)


def comparable(rows):
    """Rows without the columns that measure time."""
    return [{k: v for k, v in r.items() if k not in NONDETERMINISTIC and not k.startswith("timing_s.")}
            for r in rows]


def case_files(out: Path) -> dict[str, dict[str, str]]:
    """Per case, the manifest's hashes of every file (not the manifest: it holds timings and versions)."""
    return {p.parent.name: json.loads(p.read_text())["files"] for p in sorted((out / "cases").glob("*/manifest.json"))}


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    p = d / "campaign_t2x2.yaml"
    p.write_text(yaml.safe_dump(CAMPAIGN))
    return p


@pytest.fixture(scope="module")
def local_run(campaign_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "out"
    events = []
    s = run_campaign(load_and_expand(campaign_file), out, workers=2, progress=lambda e, r, s: events.append(e))
    return out, s, events


def test_local_two_workers(local_run):
    out, s, events = local_run
    assert (s.n_cases, s.n_ok, s.n_failed, s.workers) == (8, 8, 0, 2)
    assert events[0] == "start" and events.count("ok") == 8
    rows, params, metrics = read_results(out / "results.parquet")
    assert params == ["target.survey.point_sigma_m", "target.hemispheres.0.radius_m"]
    assert "timing_s.target" in metrics
    assert [r["case_id"] for r in rows] == sorted(r["case_id"] for r in rows)
    assert all(r["status"] == "ok" and r["error"] is None for r in rows)
    assert len({r["seed"] for r in rows}) == 2
    for r in rows:
        assert (out / "cases" / r["case_id"] / "manifest.json").exists()
    # the survey depends on the seed: same parameters, other repetition -> other survey.csv
    by = {(r["target.survey.point_sigma_m"], r["target.hemispheres.0.radius_m"], r["rep"]): r["case_id"] for r in rows}
    a = (out / "cases" / by[(0.02, 1.0, 0)] / "sensors" / "survey.csv").read_bytes()
    b = (out / "cases" / by[(0.02, 1.0, 1)] / "sensors" / "survey.csv").read_bytes()
    assert a != b
    # the pool ran the cases in other processes than this one (spawned workers)
    pids = {json.loads(line)["pid"] for line in (out / "events.jsonl").read_text().splitlines()}
    assert os.getpid() not in pids and len(pids) >= 1


def test_dask_local_cluster_identical(local_run, campaign_file, tmp_path):
    out, _, _ = local_run
    out2 = tmp_path / "dask"
    s = run_campaign(load_and_expand(campaign_file), out2, workers=2, scheduler="local")
    assert (s.n_ok, s.n_failed, s.backend) == (8, 0, "dask")
    rows1, p1, m1 = read_results(out / "results.parquet")
    rows2, p2, m2 = read_results(out2 / "results.parquet")
    assert (p1, m1) == (p2, m2)
    assert comparable(rows1) == comparable(rows2)
    assert case_files(out) == case_files(out2)


def test_resume_of_a_complete_campaign_runs_nothing(local_run, campaign_file):
    out, _, _ = local_run
    before = {p: p.stat().st_mtime_ns for p in (out / "cases").glob("*/manifest.json")}
    rows_before, _, _ = read_results(out / "results.parquet")
    s = run_campaign(load_and_expand(campaign_file), out, workers=2)
    assert (s.n_already_done, s.n_ok, s.n_failed) == (8, 8, 0)
    assert {p: p.stat().st_mtime_ns for p in before} == before
    rows_after, _, _ = read_results(out / "results.parquet")
    assert rows_after == rows_before


def test_failing_case_recorded_and_campaign_finishes(campaign_file, tmp_path, monkeypatch):
    out = tmp_path / "fail"
    exp = load_and_expand(campaign_file)
    bad = exp.cases[3]
    monkeypatch.setenv(FAULT_ENV, str(bad.index))
    s = run_campaign(exp, out, workers=2)
    assert (s.n_ok, s.n_failed) == (7, 1)
    rows, _, _ = read_results(out / "results.parquet")
    (row,) = [r for r in rows if r["status"] == "failed"]
    assert row["case_id"] == bad.case_id and "injected failure" in row["error"]
    assert "Traceback" in row["traceback"] and "run_case" in row["traceback"]
    err = json.loads((out / "cases" / bad.case_id / "error.json").read_text())
    assert "injected failure" in err["error"]
    assert not (out / "cases" / bad.case_id / "manifest.json").exists()
    # a restart redoes the failed case (no manifest) and only it
    monkeypatch.delenv(FAULT_ENV)
    s = run_campaign(exp, out, workers=0)
    assert (s.n_already_done, s.n_ok, s.n_failed) == (7, 8, 0)
    assert not (out / "cases" / bad.case_id / "error.json").exists()


def test_keep_metrics_prunes_bulky_files(campaign_file, tmp_path):
    doc = {**CAMPAIGN, "keep": "metrics", "repetitions": 1,
           "sweep": {"axes": [{"path": "target.survey.point_sigma_m", "values": [0.002, 0.02]}]}}
    p = tmp_path / "campaign_keep.yaml"
    p.write_text(yaml.safe_dump(doc))
    out = tmp_path / "keep"
    s = run_campaign(load_and_expand(p), out, workers=0)
    assert s.n_ok == 2
    for d in (out / "cases").iterdir():
        assert (d / "manifest.json").exists() and (d / "result.json").exists()
        assert (d / "sensors" / "survey.csv").exists() and (d / "truth" / "target.json").exists()
        assert not list(d.glob("truth/*.ply")) and not list(d.glob("truth/*.step"))
    rows, _, _ = read_results(out / "results.parquet")
    assert all(r["status"] == "ok" and r["timing_s.target"] > 0 for r in rows)
    # resuming a pruned campaign reads the stored rows
    s = run_campaign(load_and_expand(p), out, workers=0)
    assert s.n_already_done == 2 and comparable(read_results(out / "results.parquet")[0]) == comparable(rows)


def test_report_html(local_run, tmp_path):
    from hdtsim.campaign.campaign_report import write_report

    out, _, _ = local_run
    path = write_report(out, tmp_path / "report.html")
    text = path.read_text()
    assert "Campaign t2x2" in text and "target.survey.point_sigma_m" in text
    assert "timing_s.target against" in text and text.count("<img") >= 1
    from tests.chromium_page import chromium, load_page

    if chromium() is None:
        pytest.skip("chromium not installed")
    page = load_page(path)
    assert page["attrs"].get("data-images-ok") == page["attrs"].get("data-images-total") != "0"
    assert not page["attrs"].get("data-errors") and not page["console_errors"]


def test_cli(local_run, campaign_file, tmp_path):
    from typer.testing import CliRunner

    from hdtsim.campaign.cli import app

    out, _, _ = local_run
    r = CliRunner().invoke(app, ["campaign", str(campaign_file), "--out", str(out), "--workers", "2", "--quiet"])
    assert r.exit_code == 0, r.output
    assert "8 ok (8 done before)" in r.output
    r = CliRunner().invoke(app, ["campaign", "run", str(campaign_file), "--out", str(out), "--dry-run"])
    assert r.exit_code == 0 and "8 cases" in r.output
    r = CliRunner().invoke(app, ["campaign", "report", str(out)])
    assert r.exit_code == 0 and (out / "report.html").exists()
    bad = tmp_path / "campaign_bad.yaml"
    bad.write_text(yaml.safe_dump({**CAMPAIGN, "sweep": {"axes": [{"path": "target.survey.sigma_m",
                                                                    "values": [1.0]}]}}))
    r = CliRunner().invoke(app, ["campaign", str(bad), "--out", str(tmp_path / "never")])
    assert r.exit_code == 2 and "target.survey.sigma_m" in r.output
    assert not (tmp_path / "never").exists()
