"""The runner: stages in order, prerequisites pulled in, manifest last."""
import json

import pytest

from hdtsim.campaign.runner import run_scenario, stage_names


def test_stage_order_and_prerequisites(tmp_path, small_scenario):
    names = stage_names()
    assert names[:2] == ["target", "simulate"] and names[-1] == "validate"
    res = run_scenario(small_scenario, tmp_path / "r", stages=["simulate"])
    assert list(res.timings_s) == ["target", "simulate"]
    m = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert m["extra"]["stages_run"] == ["target", "simulate"]
    assert "sensors/imu.parquet" in m["files"] and "truth/target.json" in m["files"]
    with pytest.raises(ValueError, match="unknown stages"):
        run_scenario(small_scenario, tmp_path / "x", stages=["nope"])
    assert not (tmp_path / "x").exists()


def test_optical_stages_reuse_the_runs_target_and_trajectory_with_identical_outputs(tmp_path, small_scenario):
    """In a run, scan reuses the target and exact trajectory of the earlier stages: same bytes as the
    standalone `hdtsim scan`, which rebuilds them from the cache and the seed stream."""
    from hdtsim.core.rundir import RunDir
    from hdtsim.lidarsim.simulate import scan_into_run

    res = run_scenario(small_scenario, tmp_path / "r", stages=["simulate", "scan"])
    assert res.context["lidar"].trajectory is res.context["sled"].trajectory
    alone = RunDir(tmp_path / "alone")
    scan_into_run(small_scenario, alone)
    for f in ("sensors/lidar.parquet", "truth/lidar_truth.parquet"):
        assert (tmp_path / "r" / f).read_bytes() == (alone.root / f).read_bytes(), f
