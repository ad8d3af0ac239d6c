"""Each local worker's compute threads: the cores shared out among the workers (executor.worker_threads,
limit_threads), and outputs that do not depend on it (docs/campaigns.md, "Running": threads per worker)."""
import json

import pytest
import yaml


def test_worker_threads_share_the_cores_out():
    from hdtsim.campaign.executor import worker_threads

    assert worker_threads(0, cpus=2) is None and worker_threads(1, cpus=2) is None  # one worker: no limit
    assert worker_threads(2, cpus=2) == 1
    assert worker_threads(3, cpus=2) == 1  # never below one thread
    assert worker_threads(4, cpus=16) == 4
    assert worker_threads(3, cpus=16) == 5


def test_worker_threads_share_this_process_cpus_not_the_host(monkeypatch):
    """The cores shared out are the process's affinity mask (taskset, a container's cpuset), not the
    host's count: 2 workers restricted to 2 of 16 cores get 1 thread each, not 8."""
    import os

    from hdtsim.campaign.executor import usable_cpus, worker_threads

    monkeypatch.setattr(os, "cpu_count", lambda: 16)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {4, 5}, raising=False)
    assert usable_cpus() == 2 and worker_threads(2) == 1 and worker_threads(1) is None


def test_limit_threads_none_changes_nothing(monkeypatch):
    from hdtsim.campaign.executor import limit_threads

    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    assert limit_threads(None) == {}
    import os

    assert "NUMBA_NUM_THREADS" not in os.environ


@pytest.mark.slow
def test_two_workers_with_one_thread_each_write_the_same_files(tmp_path):
    """2 cases of `small` (target, simulate, scan) with 1 worker (threads not limited) and with 2 workers
    of 1 numba / 1 Dr.Jit thread each: the workers report the limit, and every file hash of every case's
    manifest is the same."""
    from hdtsim.campaign.executor import run_campaign
    from hdtsim.campaign.sweep import load_and_expand

    f = tmp_path / "c.yaml"
    f.write_text(yaml.safe_dump({"name": "thr", "base": "small", "seed": 5, "repetitions": 2,
                                 "stages": ["target", "simulate", "scan"]}))
    exp = load_and_expand(f)
    files = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        s = run_campaign(exp, out, workers=w)
        assert s.n_failed == 0, [r["error"] for r in s.failed]
        ev = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
        if w == 2:
            assert s.worker_threads is not None
            assert all(e["threads"] == {"numba": s.worker_threads, "drjit": s.worker_threads} for e in ev), ev
        files[w] = {c.case_id: json.loads((out / "cases" / c.case_id / "manifest.json").read_text())["files"]
                    for c in exp.cases}
    assert files[1] == files[2]
    assert any(k.endswith("lidar.parquet") for k in next(iter(files[1].values())))


def test_capping_threads_after_numba_started_keeps_it_compiling():
    """numba already imported (its pool size read): limit_threads must not change NUMBA_NUM_THREADS,
    or every later compile in the process fails ('Cannot set NUMBA_NUM_THREADS to a different value')."""
    import subprocess
    import sys

    code = ("import numba, numba.np.ufunc.parallel as p; from hdtsim.campaign.executor import limit_threads; "
            "numba.njit(parallel=True)(lambda n: n)(1); limit_threads(1, drjit=False); "
            "print(numba.njit(lambda x: x + 1)(1), numba.get_num_threads())")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["2", "1"]
