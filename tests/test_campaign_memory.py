"""A campaign worker's memory: the RSS figures each case reports (executor.rss_mb / peak_rss_mb, written to
events.jsonl), and no growth of a worker's RSS over many cases (docs/campaigns.md "Memory")."""
import json

import numpy as np
import pytest
import yaml


def test_rss_figures_follow_an_allocation():
    from hdtsim.campaign.executor import peak_rss_mb, rss_mb

    before = rss_mb()
    a = np.ones(200 * 2 ** 20 // 8)  # 200 MB, every page touched
    during = rss_mb()
    peak = peak_rss_mb()
    del a
    after = rss_mb()
    assert 180 < during - before < 230, (before, during)
    assert peak >= during - 1
    assert during - after > 150  # numpy returns a large block to the system at once


def _child_peak() -> float:
    from hdtsim.campaign.executor import peak_rss_mb

    return peak_rss_mb()


def test_a_spawned_worker_reports_its_own_peak_not_its_parents():
    """getrusage's ru_maxrss of a spawned process includes the parent's RSS at fork; peak_rss_mb must not."""
    import multiprocessing as mp

    from hdtsim.campaign.executor import peak_rss_mb

    a = np.ones(300 * 2 ** 20 // 8)  # the parent holds 300 MB more than the child will
    with mp.get_context("spawn").Pool(1) as pool:
        child = pool.apply(_child_peak)
    assert peak_rss_mb() - child > 250, (peak_rss_mb(), child)
    del a


@pytest.mark.slow
def test_a_worker_does_not_grow_over_cases(tmp_path):
    """12 Monte Carlo cases of `small` (target, simulate, scan: the Mitsuba scene, Dr.Jit casts and the
    LIDAR kernels) in ONE worker: after the first cases (imports, the scene and kernels loaded) the
    RSS after each case must not grow. Measured over 50 such cases: flat to within a few MB
    (docs/campaigns.md); the bounds leave room for allocator noise, not for a leak of a scan's arrays
    (tens of MB a case)."""
    from hdtsim.campaign.executor import run_campaign
    from hdtsim.campaign.sweep import load_and_expand

    f = tmp_path / "c.yaml"
    f.write_text(yaml.safe_dump({"name": "rss", "base": "small", "seed": 3, "repetitions": 12, "keep": "metrics",
                                 "stages": ["target", "simulate", "scan"]}))
    out = tmp_path / "c"
    s = run_campaign(load_and_expand(f), out, workers=1)
    assert s.n_failed == 0, [r["error"] for r in s.failed]
    ev = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    ev.sort(key=lambda e: e["t_start"])
    assert len(ev) == 12 and len({e["pid"] for e in ev}) == 1
    rss = np.array([e["rss_mb"] for e in ev])
    assert all(e["peak_rss_mb"] >= e["rss_mb"] - 1 and e["cpu_s"] > 0 and e["t_end"] > e["t_start"] for e in ev)
    steady = rss[3:]
    slope = np.polyfit(np.arange(len(steady)), steady, 1)[0]
    assert slope < 2.0, rss  # MB per case
    assert steady.max() - steady[0] < 25.0, rss
