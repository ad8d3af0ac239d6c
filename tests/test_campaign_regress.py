"""`regress`: passes against its own baseline, fails on an injected degradation, prints what moved."""
from __future__ import annotations

import copy

import pytest
import yaml
from typer.testing import CliRunner

from hdtsim.campaign.cli import app
from hdtsim.campaign.regress import Tolerances, compare, format_table, load_tolerances
from hdtsim.campaign.results import write_results

PARAMS = ["target.hemispheres.0.radius_m"]


def rows(n_detected=(20, 19), std=(0.06, 0.1), safe=(True, True), status=("ok", "ok"), cid="x"):
    out = []
    for i in range(2):
        out.append({"case_id": f"{cid}{i}", "index": i, "point": i, "rep": 0, "seed": 7, "status": status[i],
                    "error": None if status[i] == "ok" else "RuntimeError: boom",
                    "params": {PARAMS[0]: [0.5, 1.0][i]},
                    "metrics": {} if status[i] != "ok" else {
                        "hazards.truth_truth.n_detected": n_detected[i],
                        "shape.truth_truth.near_hazard.std_m": std[i],
                        "site.truth_truth.truly_safe": safe[i],
                        "timing_s.process": 10.0 + i * 3.3}})
    return out


@pytest.fixture
def base(tmp_path):
    return write_results(tmp_path / "base.parquet", rows(), PARAMS)


def test_passes_against_itself(base, tmp_path):
    cur = write_results(tmp_path / "cur.parquet", rows(cid="other"), PARAMS)  # other ids, same cases
    rep = compare(cur, base)
    assert rep.passed and rep.n_cases == 2 and not rep.missing_cases
    assert "REGRESSION: PASS" in format_table(rep)


def test_timings_are_ignored(base, tmp_path):
    r = rows()
    r[0]["metrics"]["timing_s.process"] = 1e6
    assert compare(write_results(tmp_path / "cur.parquet", r, PARAMS), base).passed


@pytest.mark.parametrize("change, metric", [
    (dict(n_detected=(19, 19)), "hazards.truth_truth.n_detected"),
    (dict(std=(0.06, 0.2)), "shape.truth_truth.near_hazard.std_m"),
    (dict(safe=(False, True)), "site.truth_truth.truly_safe"),
    (dict(status=("ok", "failed")), "status"),
])
def test_fails_on_injected_degradation(base, tmp_path, change, metric):
    cur = write_results(tmp_path / "cur.parquet", rows(**change), PARAMS)
    rep = compare(cur, base)
    assert not rep.passed
    assert [m.metric for m in rep.degraded] == [metric]
    table = format_table(rep)
    assert "DEGRADED" in table and metric in table and "REGRESSION: FAIL" in table


def test_improvements_pass_and_tolerances(base, tmp_path):
    cur = write_results(tmp_path / "cur.parquet", rows(n_detected=(20, 20), std=(0.05, 0.1)), PARAMS)
    rep = compare(cur, base)
    assert rep.passed and {m.verdict for m in rep.moves if m.verdict != "equal"} == {"improved"}
    worse = write_results(tmp_path / "worse.parquet", rows(std=(0.065, 0.1)), PARAMS)
    assert not compare(worse, base).passed
    tol_file = tmp_path / "tol.yaml"
    tol_file.write_text(yaml.safe_dump({"metrics": {"shape.*.std_m": {"direction": "lower", "rel": 0.1}}}))
    tol = load_tolerances(tol_file)
    assert compare(worse, base, tol).passed  # 0.005 within 10 % of 0.06
    assert compare(worse, base, Tolerances.model_validate({"metrics": {"shape.*": {"direction": "ignore"}}})).passed


def test_missing_case_is_a_degradation(base, tmp_path):
    cur = write_results(tmp_path / "cur.parquet", rows()[:1], PARAMS)
    rep = compare(cur, base)
    assert not rep.passed and rep.missing_cases


def test_cli_exit_codes(base, tmp_path):
    d = tmp_path / "camp"
    d.mkdir()
    write_results(d / "results.parquet", rows(), PARAMS)
    r = CliRunner().invoke(app, ["regress", str(d), "--baseline", str(tmp_path / "b2.parquet"), "--save-baseline"])
    assert r.exit_code == 0 and (tmp_path / "b2.parquet").exists()
    r = CliRunner().invoke(app, ["regress", str(d), "--baseline", str(tmp_path / "b2.parquet")])
    assert r.exit_code == 0 and "REGRESSION: PASS" in r.output
    write_results(d / "results.parquet", rows(n_detected=(18, 19)), PARAMS)
    r = CliRunner().invoke(app, ["regress", str(d), "--baseline", str(tmp_path / "b2.parquet")])
    assert r.exit_code == 1 and "DEGRADED" in r.output and "hazards.truth_truth.n_detected" in r.output
    bad = tmp_path / "bad_tol.yaml"
    bad.write_text("default: {direction: sideways}\n")
    r = CliRunner().invoke(app, ["regress", str(d), "--baseline", str(base), "--tolerances", str(bad)])
    assert r.exit_code == 2 and "default.direction" in r.output


def test_regress_real_campaign_with_an_injected_failure(tmp_path, monkeypatch):
    """A real (target-only) campaign regressed against its own baseline passes; the same campaign with
    one case failing is caught."""
    from hdtsim.campaign.executor import FAULT_ENV, run_campaign
    from hdtsim.campaign.sweep import load_and_expand

    f = tmp_path / "campaign_r.yaml"
    f.write_text(yaml.safe_dump({"base": "small", "seed": 2, "repetitions": 2, "stages": ["target"],
                                 "sweep": {"axes": [{"path": "target.survey.point_sigma_m",
                                                     "values": [0.001, 0.004]}]}}))
    exp = load_and_expand(f)
    run_campaign(exp, tmp_path / "a", workers=0)
    run_campaign(exp, tmp_path / "b", workers=0)
    assert compare(tmp_path / "b", tmp_path / "a/results.parquet").passed
    monkeypatch.setenv(FAULT_ENV, "2")
    run_campaign(copy.deepcopy(exp), tmp_path / "c", workers=0)
    rep = compare(tmp_path / "c", tmp_path / "a/results.parquet")
    assert [m.metric for m in rep.degraded] == ["status"]
