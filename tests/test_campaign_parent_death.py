"""Campaign workers die with the campaign process (issue 17): `kill -9` of the parent pid alone (not
its process group) leaves no worker running and nothing more written to the campaign directory; and a
campaign directory holds one campaign (another file is refused unless --overwrite)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import yaml

ROOT = Path(__file__).parent.parent
# distinct targets built by the cases themselves (--no-prewarm): a few seconds each, long enough to kill
CAMPAIGN = {
    "name": "orphans", "base": "small", "seed": 5, "repetitions": 1, "stages": ["target"],
    "sweep": {"axes": [{"path": "target.hemispheres.0.radius_m", "values": [0.61, 0.62, 0.63, 0.64, 0.65, 0.66]}]},
}


def _env(cache: Path) -> dict[str, str]:
    env = dict(os.environ, HDTSIM_CACHE=str(cache))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _cmd(file: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "hdtsim", "campaign", str(file), "--out", str(out), "--workers", "2", "--quiet",
            "--no-prewarm", *extra]


def _tree(out: Path) -> dict[str, tuple[int, int]]:
    snap = {}
    for p in out.rglob("*"):
        try:
            st = p.lstat()
        except FileNotFoundError:
            continue
        snap[p.relative_to(out).as_posix()] = (st.st_size, st.st_mtime_ns)
    return snap


def test_workers_die_with_the_parent(tmp_path):
    file = tmp_path / "c.yaml"
    file.write_text(yaml.safe_dump(CAMPAIGN))
    out = tmp_path / "out"
    # its own session, so that killing the parent alone (below) cannot reach the workers through a group
    proc = subprocess.Popen(_cmd(file, out), cwd=ROOT, env=_env(tmp_path / "cache"), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parent = psutil.Process(proc.pid)
    workers: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:  # two workers busy on cases
            workers = [c for c in parent.children() if "spawn_main" in " ".join(c.cmdline())]
            if len(workers) >= 2 and any((out / "cases").glob("*.partial")):
                break
            assert proc.poll() is None, "the campaign ended before it could be killed"
            time.sleep(0.1)
        assert len(workers) >= 2, f"no workers found: {[c.cmdline() for c in parent.children()]}"
        os.kill(proc.pid, signal.SIGKILL)  # the parent only
        proc.wait(timeout=30)
        gone, alive = psutil.wait_procs(workers, timeout=5)
        assert not alive, f"workers still running 5 s after their parent died: {[p.pid for p in alive]}"
    finally:
        for w in workers:
            try:
                w.kill()
            except psutil.Error:
                pass
    first = _tree(out)
    time.sleep(3)
    assert _tree(out) == first, "something was written after the campaign process died"
    # resume: the cases left half-done are redone, none lost
    r = subprocess.run(_cmd(file, out), cwd=ROOT, env=_env(tmp_path / "cache"), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0 and "6 cases: 6 ok" in r.stdout, r.stdout + r.stderr
    assert not list((out / "cases").glob("*.partial"))


def test_another_campaign_in_the_directory_is_refused(tmp_path):
    one = {**CAMPAIGN, "name": "one", "sweep": {"axes": [{"path": "target.hemispheres.0.radius_m", "values": [0.6]}]}}
    two = {**one, "name": "two", "sweep": {"axes": [{"path": "target.hemispheres.0.radius_m", "values": [0.7]}]}}
    f1, f2 = tmp_path / "one.yaml", tmp_path / "two.yaml"
    f1.write_text(yaml.safe_dump(one))
    f2.write_text(yaml.safe_dump(two))
    out, env = tmp_path / "out", _env(tmp_path / "cache")
    r = subprocess.run(_cmd(f1, out), cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    cases = sorted(p.name for p in (out / "cases").iterdir())
    r = subprocess.run(_cmd(f2, out), cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and r.stderr.count("error:") == 1 and "another campaign" in r.stderr, r.stderr
    assert "--overwrite" in r.stderr and sorted(p.name for p in (out / "cases").iterdir()) == cases
    r = subprocess.run(_cmd(f1, out), cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "(1 done before)" in r.stdout  # the same file resumes
    r = subprocess.run(_cmd(f2, out, "--overwrite"), cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "(0 done before)" in r.stdout, r.stdout + r.stderr
    assert sorted(p.name for p in (out / "cases").iterdir()) != cases and len(list((out / "cases").iterdir())) == 1
