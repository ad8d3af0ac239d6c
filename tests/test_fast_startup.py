"""Issue 16's speed changes keep every value: the shared Mitsuba scene, the shared bench kinematics,
the culled calibration casts, the digicam's coherent casts, Parquet columns from their buffers; and a
scan's stage record imports neither the chain nor matplotlib."""
from __future__ import annotations

import dataclasses
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml
from scipy.spatial.transform import Rotation

from hdtsim.core.rundir import RunDir
from hdtsim.core.schemas import _np_array
from hdtsim.render import scene as scene_mod
from hdtsim.render.calibration import _board_scene, board_pixels, calibration_views, render_board_radiance
from hdtsim.render.camera_model import CameraModel, RayGrid
from hdtsim.render.config import DigicamConfig
from hdtsim.render.digicam import DigicamRenderer, light_table
from hdtsim.render.scene import build_scene
from hdtsim.targets.build import build_target_into_run
from hdtsim.targets.config import TargetConfig

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, timeout: float) -> subprocess.CompletedProcess:
    """`code` in a fresh interpreter that imports this checkout's hdtsim (what a user's first command
    pays), its output captured."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    raw = yaml.safe_load((ROOT / "campaign/scenarios/small.yaml").read_text())
    tcfg = TargetConfig.model_validate(raw["target"])
    run = RunDir(tmp_path_factory.mktemp("fs") / "run")
    return tcfg, build_target_into_run(tcfg, run, 1)


def test_scene_built_once_per_target_and_arguments(small):
    _, res = small
    a = build_scene(res.scene)
    assert build_scene(res.scene) is a  # the same model (by its content key): the cached scene
    assert build_scene(res.scene, albedo_scale=0.0) is not a  # other arguments: another scene
    assert build_scene(res.scene, hemisphere_mode="mesh") is not a
    unkeyed = dataclasses.replace(res.scene, key="")
    assert build_scene(unkeyed) is not build_scene(unkeyed)  # no content key: built each call
    assert len(scene_mod._SCENE_CACHE) <= scene_mod._SCENE_CACHE_SIZE


def test_digicam_hits_do_not_depend_on_the_scene_bsdfs_or_coherence(small):
    """The digicam shares the LIDAR's scene (albedo 1) and casts coherently: the hits are those of
    the night scene (albedo 0) cast incoherently, ray for ray."""
    tcfg, res = small
    dcfg = DigicamConfig()
    cam = CameraModel.from_config(dcfg.camera).scaled(0.5)
    R = Rotation.from_euler("y", -3, degrees=True) * Rotation.from_matrix(np.diag([-1.0, -1, 1]))

    def poses(t):
        t = np.atleast_1d(np.asarray(t, float))
        p = np.stack([np.full_like(t, 1.0), np.full_like(t, 1.5), 60.0 + 70.0 * t], axis=1)
        return Rotation.from_quat(np.tile(R.as_quat(), (len(t), 1))), p

    lights = light_table(res.truth, tcfg)
    out = {}
    for label, bundle in (("shared", build_scene(res.scene)), ("night", build_scene(res.scene, albedo_scale=0.0))):
        r = DigicamRenderer(bundle, cam, lights, dcfg.sampling, dcfg.psf)
        p = r.plan(poses, np.array([0.0, 0.05]), dcfg.exposure.exposure_s)
        sel = np.arange(len(p["n"]))
        ray, want = r.window_rays(p, sel)
        mi, dr = r.caster.mi, r.caster.dr
        for coherent in (False, True):
            pi = bundle.scene.ray_intersect_preliminary(ray, coherent=coherent)
            hit = mi.Bool(pi.is_valid()) & (mi.Int32(pi.shape_index) == want)
            out[label, coherent] = np.asarray(dr.compress(hit), np.int64)
    ref = out["night", False]
    assert len(ref) > 1000  # the lights are seen
    for k, v in out.items():
        np.testing.assert_array_equal(v, ref, err_msg=str(k))


def test_a_view_where_no_pixel_sees_the_board_is_black():
    """The board behind the camera: no pixel is kept by the cull, and the view is all zeros, as the
    full cast gives (it used to fail in Dr.Jit on an empty wavefront)."""
    import dataclasses

    dcfg = DigicamConfig()
    cam = CameraModel.from_config(dcfg.camera).scaled(0.1)
    v = calibration_views(cam, dcfg.calibration, np.random.default_rng(3))[0]
    behind = dataclasses.replace(v, t_cam_board_m=-np.asarray(v.t_cam_board_m, float))
    scene, grid = _board_scene(dcfg.calibration), RayGrid(cam)
    for n in (1, 3):
        culled = render_board_radiance(cam, dcfg.calibration, behind, n, scene, grid)
        full = render_board_radiance(cam, dcfg.calibration, behind, n, scene, grid, cull=False)
        assert culled.shape == (cam.height_px, cam.width_px) and culled.dtype == np.float32
        np.testing.assert_array_equal(culled, full)
        assert not culled.any()


def test_calibration_cull_keeps_every_lit_pixel():
    """The culled cast equals the full cast bit for bit, at 1 and 4 sub-rays a pixel (the kernels'
    two summation paths), and the mask drops about half the image of a typical view."""
    dcfg = DigicamConfig()
    cam = CameraModel.from_config(dcfg.camera).scaled(0.5)
    grid = RayGrid(cam)
    scene = _board_scene(dcfg.calibration)
    views = calibration_views(cam, dcfg.calibration, np.random.default_rng(3))[:3]
    kept = []
    for v in views:
        for n in (1, 2, 3):
            full = render_board_radiance(cam, dcfg.calibration, v, n, scene, grid, cull=False)
            culled = render_board_radiance(cam, dcfg.calibration, v, n, scene, grid)
            assert (full > 0).mean() > 0.2
            np.testing.assert_array_equal(culled, full)
        R_bc = v.R_cam_board.inv().as_matrix()
        kept.append(board_pixels(grid, R_bc, -R_bc @ np.asarray(v.t_cam_board_m, float), dcfg.calibration,
                                 cam.width_px, cam.height_px).mean())
    assert max(kept) < 0.9


def test_bench_kinematics_shared_by_sensors_is_the_same(tmp_path):
    from hdtsim.campaign.scenario import load_scenario
    from hdtsim.sled.alignment import bench_kinematics, exact_alignment, sensor_kinematics
    from hdtsim.sled.simulate import exact_motion
    from hdtsim.targets.build import build_target_into_run as build

    sc = load_scenario("small")
    truth = build(sc.target, RunDir(tmp_path / "run"), 1).truth
    traj = exact_motion(sc.sled, truth, 1).trajectory
    al = exact_alignment(sc.sled)
    t = np.linspace(traj.t_start_s, traj.t_end_s, 997)
    bench = bench_kinematics(traj, t)
    for T in al.T_bench_accel[:3]:
        a, b = sensor_kinematics(traj, T, t), sensor_kinematics(traj, T, t, bench)
        for k in a:
            va = a[k].as_quat() if isinstance(a[k], Rotation) else a[k]
            vb = b[k].as_quat() if isinstance(b[k], Rotation) else b[k]
            np.testing.assert_array_equal(va, vb, err_msg=k)


def _parquet_bytes(arr: pa.Array) -> bytes:
    buf = io.BytesIO()
    pq.write_table(pa.table({"x": arr}), buf, compression="zstd", write_statistics=False)
    return buf.getvalue()


@pytest.mark.parametrize("values", [np.array([1.0, np.nan, -3.5]), np.arange(7, dtype=np.int32), np.arange(5),
                                    np.array([True, False, True, True, False, False, True, False, True]),
                                    np.array([], float), np.arange(9.0)[::2], np.float32([1, 2]),
                                    np.arange(3, dtype=np.uint8), ["a", "bé", ""], []])
def test_arrow_columns_from_buffers_are_pa_array(values):
    ours = _np_array(values)
    theirs = pa.array(values, type=pa.string()) if isinstance(values, list) else pa.array(values)
    assert ours.type == theirs.type and len(ours) == len(theirs) and ours.null_count == theirs.null_count == 0
    assert _parquet_bytes(ours) == _parquet_bytes(theirs)


def test_a_scan_record_imports_neither_pandas_nor_the_chain_nor_matplotlib(tmp_path):
    code = (
        "import sys\n"
        "import numpy as np\n"
        "from hdtsim.core.rundir import RunDir\n"
        "from hdtsim.core.schemas import write_table\n"
        "from hdtsim.core.sensors import LDM_SCHEMA\n"
        "from hdtsim.campaign.runner import stage_record\n"
        f"run = RunDir({str(tmp_path / 'run')!r}).create()\n"
        "write_table(run.sensors / 'ldm.parquet', LDM_SCHEMA, {'t_s': np.arange(3.0), 'range_m': np.ones(3)})\n"
        "for st in ('target', 'simulate', 'scan', 'digicam'):\n"
        "    stage_record(run, st)\n"
        "bad = [m for m in ('pandas', 'matplotlib', 'hdtsim.validation.stage', 'hdtsim.pipeline.process') if m in sys.modules]\n"
        "print('IMPORTED', bad)\n"
        "from hdtsim.campaign.runner import _stage_inputs_of, stage_names\n"
        "assert {n: _stage_inputs_of(n) for n in stage_names()}.keys() == "
        "{'target', 'simulate', 'scan', 'digicam', 'process', 'validate'}\n")
    res = _python(code, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "IMPORTED []" in res.stdout, res.stdout


@pytest.mark.slow
def test_a_scan_of_a_cached_target_imports_no_cad_kernel(tmp_path, small_run):
    """`hdtsim scan` with the target in the cache (small_run built it into the session's cache) loads it
    from there: neither CadQuery nor its OpenCascade bindings (OCP) are imported, nor matplotlib or
    pandas; the scan's pulses are built batch by batch (no whole-scan pulse table)."""
    code = (
        "import sys\n"
        "import hdtsim.lidarsim.pattern as P\n"
        "def refuse(*a, **k):\n"
        "    raise AssertionError('the whole-scan pulse table was built')\n"
        "P.scan_pulses = refuse\n"
        "from hdtsim.campaign.cli import main\n"
        f"sys.argv = ['hdtsim', 'scan', 'small', '--out', {str(tmp_path / 'run')!r}, '--quiet']\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as e:\n"
        "    assert not e.code, e.code\n"
        "print('IMPORTED', [m for m in ('cadquery', 'OCP', 'matplotlib', 'pandas') if m in sys.modules])\n")
    res = _python(code, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    import json
    assert json.loads((tmp_path / "run" / "manifest.json").read_text())["extra"]["target_cached"] is True
    assert "IMPORTED []" in res.stdout, res.stdout
