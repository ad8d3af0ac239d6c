"""End to end (slow): a campaign over the chain up to the validate stage on `small` (reduced raster),
its results table holding validation/metrics.json's scalars, the report, and regress against itself
and against an injected degradation."""
from __future__ import annotations

import pytest
import yaml

pytestmark = pytest.mark.slow


def test_campaign_through_validate(tmp_path):
    from hdtsim.campaign.campaign_report import write_report
    from hdtsim.campaign.executor import run_campaign
    from hdtsim.campaign.regress import compare
    from hdtsim.campaign.results import read_results, write_results
    from hdtsim.campaign.runner import stage_names
    from hdtsim.campaign.sweep import load_and_expand

    if "validate" not in stage_names():
        pytest.skip("the runner has no validate stage")
    f = tmp_path / "campaign_e2e.yaml"
    f.write_text(yaml.safe_dump({
        "name": "e2e", "base": "small", "seed": 1, "repetitions": 2, "keep": "metrics",
        "stages": ["simulate", "scan", "validate"],
        "overrides": {"lidar.scan.samples_per_line": 40, "lidar.scan.lines_per_frame": 20,
                      "lidar.scan.line_period_s": 0.04}}))
    out = tmp_path / "out"
    s = run_campaign(load_and_expand(f), out, workers=2)
    assert (s.n_ok, s.n_failed) == (2, 0), [r["error"] for r in s.failed]
    rows, params, metrics = read_results(out / "results.parquet")
    assert "lidar.scans_of_target" in metrics and "shape.exact.all.std_m" in metrics
    assert {"timing_s.target", "timing_s.simulate", "timing_s.scan", "timing_s.validate"} <= set(metrics)
    assert all(r["lidar.scans_of_target"] >= 1 for r in rows)
    assert rows[0]["shape.exact.all.std_m"] != rows[1]["shape.exact.all.std_m"]  # the seeds differ
    for r in rows:
        case = out / "cases" / r["case_id"]
        assert (case / "validation" / "metrics.json").exists() and not list(case.glob("sensors/lidar*.parquet"))
    assert write_report(out).exists()
    assert compare(out, out / "results.parquet").passed
    worse = []
    for r in rows:
        worse.append({**{k: r[k] for k in ("case_id", "index", "point", "rep", "seed", "status", "error",
                                              "traceback", "elapsed_s")},
                      "params": {}, "metrics": {m: r[m] for m in metrics}})
    worse[0]["metrics"]["shape.exact.all.std_m"] *= 1.5
    write_results(tmp_path / "worse.parquet", worse, params)
    rep = compare(tmp_path / "worse.parquet", out / "results.parquet")
    assert [m.metric for m in rep.degraded] == ["shape.exact.all.std_m"]
