"""Kill the campaign process (SIGKILL, workers included) part-way and resume: no case lost, none run
twice after completion, results identical to an uninterrupted run."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from hdtsim.campaign.results import read_results
from hdtsim.core.rundir import PARTIAL_MARKER, PARTIAL_SUFFIX

ROOT = Path(__file__).parent.parent
# six distinct targets, built by the cases themselves (--no-prewarm): a few seconds each
CAMPAIGN = {
    "name": "kill", "base": "small", "seed": 9, "repetitions": 1, "stages": ["target"],
    "sweep": {"axes": [{"path": "target.hemispheres.0.radius_m", "values": [0.7, 0.75, 0.8, 0.85, 0.9, 0.95]}]},
}


def _cmd(file: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "hdtsim", "campaign", str(file), "--out", str(out), "--workers", "2",
            "--quiet", "--no-prewarm"]


def _env(cache: Path) -> dict[str, str]:
    env = dict(os.environ, HDTSIM_CACHE=str(cache))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _comparable(rows):
    return [{k: v for k, v in r.items() if k != "elapsed_s" and not k.startswith("timing_s.")} for r in rows]


def _complete_manifests(out: Path) -> list[Path]:
    """The manifests of complete case directories: a case's run is staged in cases/<id>.partial/ and
    written there manifest last, then renamed; a kill between the two leaves a staging directory with a
    manifest, which is not a done case (and the resume rightly runs that case again)."""
    return [p for p in (out / "cases").glob("*/manifest.json")
            if not p.parent.name.endswith(PARTIAL_SUFFIX) and not (p.parent / PARTIAL_MARKER).exists()]


def test_kill_and_resume(tmp_path):
    file = tmp_path / "campaign_kill.yaml"
    file.write_text(yaml.safe_dump(CAMPAIGN))
    out, ref, cache = tmp_path / "out", tmp_path / "ref", tmp_path / "cache"
    env = _env(cache)
    proc = subprocess.Popen(_cmd(file, out), cwd=ROOT, env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            if len(_complete_manifests(out)) >= 2 or proc.poll() is not None:
                break
            time.sleep(0.05)
        assert proc.poll() is None, f"the campaign finished before it could be killed:\n{proc.stdout.read().decode()}"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the campaign process and its workers, as a crash would
        proc.wait(timeout=30)
    done = {p.parent.name: p.stat().st_mtime_ns for p in _complete_manifests(out)}
    assert 2 <= len(done) < 6
    # an incomplete case directory as a crash leaves it: a partial file, no manifest
    doc = json.loads((out / "campaign.json").read_text())
    undone = [c["case_id"] for c in doc["cases"] if c["case_id"] not in done]
    junk = out / "cases" / undone[0] / "truth" / "target.json"
    junk.parent.mkdir(parents=True, exist_ok=True)
    junk.write_text("{ partial")

    res = subprocess.run(_cmd(file, out), cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"6 ok ({len(done)} done before)" in res.stdout
    # nothing that was complete ran again
    assert {cid: (out / "cases" / cid / "manifest.json").stat().st_mtime_ns for cid in done} == done
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    resumed = [e["case_id"] for e in events[-(6 - len(done)):]]
    assert not set(resumed) & set(done) and sorted(resumed) == sorted(undone)
    assert json.loads(junk.read_text())  # redone from scratch

    res = subprocess.run(_cmd(file, ref), cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    rows, p, m = read_results(out / "results.parquet")
    rows_ref, p_ref, m_ref = read_results(ref / "results.parquet")
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows)
    assert (p, m) == (p_ref, m_ref) and _comparable(rows) == _comparable(rows_ref)
    files = {c.parent.name: json.loads(c.read_text())["files"] for c in (out / "cases").glob("*/manifest.json")}
    files_ref = {c.parent.name: json.loads(c.read_text())["files"] for c in (ref / "cases").glob("*/manifest.json")}
    assert files == files_ref
