"""`hdtsim run small` end to end, as a user sees it (issue 15): the report's banner counts equal
metrics.json's verdicts, its 3-D views render in headless Chromium without a console error, and
`hdtsim validate` prints the same verdict."""
import json
import os
import re
import subprocess
import sys

import pytest

from chromium_page import chromium, load_page

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def small_run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "run"
    r = subprocess.run([sys.executable, "-m", "hdtsim", "run", "small", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, env=os.environ, timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout == "", r.stdout  # --quiet: nothing on stdout
    return out


def test_metrics_hold_the_verdicts(small_run_dir):
    m = json.loads((small_run_dir / "validation/metrics.json").read_text())
    v = m["verdicts"]
    assert sum(v["counts"].values()) == len(v["rows"]) >= 12
    assert {r["status"] for r in v["rows"]} <= {"pass", "warn", "fail", "skip"}
    assert all(r["reason"] for r in v["rows"])
    ids = {r["id"] for r in v["rows"]}
    assert {"shape.truth_truth.all.std", "hazards.truth_truth.found", "site.truth_truth",
            "trajectory.truth_truth.ldm"} <= ids


@pytest.mark.skipif(chromium() is None, reason="chromium not installed (.ci/run installs it)")
def test_report_banner_and_views(small_run_dir):
    m = json.loads((small_run_dir / "validation/metrics.json").read_text())
    out = load_page(small_run_dir / "validation/report.html")
    a = out["attrs"]
    assert a.get("data-errors", "") == "" and out["console_errors"] == [], (a, out["console_errors"][:3])
    assert a.get("data-images-ok") == a.get("data-images-total")
    # trajectories + one Fig. 14 view per motion-corrected trajectory with maps
    n_maps = sum(1 for k, h in m["hazards"].items() if isinstance(h, dict) and "n_detected" in h)
    assert int(a.get("data-views-total", "0")) == 1 + n_maps and a.get("data-views-ok") == a.get("data-views-total"), a
    tag = re.search(r'<div id="verdict-banner"[^>]*>', out["dom"]).group(0)
    attrs = dict(re.findall(r'data-(pass|warn|fail|skip|overall)="([^"]*)"', tag))
    assert {k: int(attrs[k]) for k in ("pass", "warn", "fail", "skip")} == m["verdicts"]["counts"]
    assert attrs["overall"] == m["verdicts"]["overall"]
    shown = {k: int(n) for k, n in re.findall(r'data-count="(\w+)">(\d+) ', out["dom"])}
    assert shown == m["verdicts"]["counts"]
    # every row of the paper table carries its mark
    marks = re.findall(r'<td class="mark (\w+)[ \w]*" data-status="\w+">', out["dom"])
    paper_rows = [r for r in m["verdicts"]["rows"] if r["section"] in ("paper", "tolerance")]
    assert len(marks) >= len(paper_rows)


def test_validate_prints_the_same_verdict(small_run_dir):
    r = subprocess.run([sys.executable, "-m", "hdtsim", "validate", str(small_run_dir)], capture_output=True,
                       text=True, env=os.environ, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((small_run_dir / "validation/metrics.json").read_text())
    c = m["verdicts"]["counts"]
    assert r.stdout.splitlines()[0] == (f"verdict: {m['verdicts']['overall'].upper()} ({c['pass']} passed, "
                                        f"{c['warn']} warned, {c['fail']} failed, {c['skip']} skipped)")
    # a re-validated run lists the stages recorded in it, not the command that made it (["run"])
    html = (small_run_dir / "validation/report.html").read_text()
    man = json.loads((small_run_dir / "manifest.json").read_text())
    assert "run" in man["stages"] and "stages run," not in html
    assert "stages " + ", ".join(s for s in man["stage_io"] if s != "validate") + ", validate;" in html


def test_figures_drawn_while_grading_give_the_one_process_files(small_run_dir, tmp_path, monkeypatch):
    """The validate stage with its figures in a FigurePool forked before the grading (the maps series
    presubmitted, the others as queued; issue 16) writes the very files of the stage drawn in one
    process: metrics.json, report.html and every PNG, byte for byte."""
    import shutil

    import hdtsim.validation.html as H
    from hdtsim.campaign.scenario import Scenario
    from hdtsim.core.rundir import RunDir
    from hdtsim.validation.stage import validate_and_report

    out = {}
    for workers in (2, 1):
        d = tmp_path / f"w{workers}"
        shutil.copytree(small_run_dir, d, ignore=lambda p, n: ["validation"] if p == str(small_run_dir) else [])
        run = RunDir(d)
        man = run.read_manifest()
        monkeypatch.setattr(H, "figure_workers", lambda n, _w=workers: min(_w, n))
        validate_and_report(run, Scenario.model_validate(man["config"]), manifest=man)
        out[workers] = {p.relative_to(d / "validation").as_posix(): p.read_bytes()
                        for p in sorted((d / "validation").rglob("*")) if p.is_file()}
    assert len([k for k in out[1] if k.endswith(".png")]) >= 10
    assert out[2].keys() == out[1].keys()
    for k in out[1]:
        assert out[2][k] == out[1][k], k
