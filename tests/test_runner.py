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
    """In a run, scan and digicam view the target's one scene model and the sled run's exact motion:
    the same bytes as a run of the scan alone, whose runner builds the motion from the seed stream
    without the instruments."""
    res = run_scenario(small_scenario, tmp_path / "r", stages=["simulate", "scan"])
    ctx = res.context
    assert ctx["lidar"].trajectory is ctx["sled"].trajectory
    # a view of the run's scene model (or of an equal one cached in this process by the target key)
    assert ctx["lidar"].geometry.bundle.model.key == ctx["target"].scene.key != ""
    alone = run_scenario(small_scenario, tmp_path / "alone", stages=["scan"])
    assert alone.context.sled_run is None and not (tmp_path / "alone" / "sensors" / "imu.parquet").exists()
    for f in ("sensors/lidar.parquet", "truth/lidar_truth.parquet"):
        assert (tmp_path / "r" / f).read_bytes() == (tmp_path / "alone" / f).read_bytes(), f


def test_scene_views_agree_with_the_model(small_scenario, tmp_path):
    """The Mitsuba scene and the float64 refinement tables are views of one model: every Mitsuba shape
    maps to a model part (or the ground) of the same kind, in both hemisphere modes."""
    import numpy as np

    from hdtsim.core.rundir import RunDir
    from hdtsim.lidarsim.cast import KIND_MESH, KIND_PLANE, KIND_SPHERE
    from hdtsim.lidarsim.simulate import scene_geometry
    from hdtsim.targets.build import build_target_into_run

    tres = build_target_into_run(small_scenario.target, RunDir(tmp_path / "t"), small_scenario.seed)
    model = tres.scene
    by_id = model.part_by_id
    for mode in ("analytic", "mesh"):
        g = scene_geometry(model, mode)
        assert g.bundle.model.key == model.key and scene_geometry(model, mode) is g
        for k, pid in enumerate(g.bundle.shape_part_id):
            if pid == model.ground.part_id:
                assert g.kind[k] == KIND_PLANE and np.isclose(-g.plane_d_m[k], model.ground.y_mrf_m)
            elif by_id[int(pid)].analytic(mode):
                assert g.kind[k] == KIND_SPHERE and g.sphere_radius_m[k] == by_id[int(pid)].sphere_radius_m
            else:
                assert g.kind[k] == KIND_MESH
        assert sorted(set(g.bundle.shape_part_id.tolist())) == sorted(
            [p.part_id for p in model.parts if p.analytic(mode) or len(p.triangles)] + [model.ground.part_id])
