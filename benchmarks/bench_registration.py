"""Time the LIDAR registration per frame (pipeline/registration.py) and the LIDAR-aided filter.

With a run directory holding sensors/lidar.parquet and imu.parquet (`hdtsim run hdt1b --out RUN`), every
frame is deskewed with the IMU-only prediction and registered onto the previous frames (scan-to-map,
`lidar_aided`, the map frames labelled as the stochastic-cloning measurement needs them) and onto the
surveyed model (`lidar_trn`); the per-frame wall time (target build: normals + tree; ICP) and iterations
are printed, then the whole LIDAR-aided filter is timed (median of 3, wall and CPU, with the load average):

    .venv/bin/python benchmarks/bench_registration.py RUN

Without one, the synthetic textured wall of tests/test_pipeline_lidar_nav.py (4 frames of 4000 returns,
123-356 m, ~100 m/s) is used. With small_gicp importable (`pip install small_gicp`, not a dependency),
its point-to-plane ICP is timed on the same frames for comparison (docs/pipeline.md, "Registration
libraries").
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hdtsim.core.frames import Pose  # noqa: E402
from hdtsim.pipeline.config import PipelineConfig  # noqa: E402
from hdtsim.pipeline.lidar_nav import deskew, frame_slices  # noqa: E402
from hdtsim.pipeline.registration import make_target, model_target, register  # noqa: E402


def _frames_from_run(root: str):
    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline import chain
    from hdtsim.pipeline import io as pio
    from hdtsim.pipeline.survey_model import survey_model
    run = RunDir(root)
    cfg = PipelineConfig()
    ss, al = pio.read_run_sled_survey(run), pio.read_measured_alignment(run)
    t_imu, dth, dv = pio.read_imu(run)
    lid = pio.read_lidar(run)
    nav, _ = chain.flight(t_imu, dth, dv, ss, al, cfg)
    T_imu_lidar = al.poses["imu"].inverse() @ al.poses["lidar"]
    # the IMU-only history at its output rate (the filter deskews with its own 400 Hz history)
    C, p = nav.rotation.as_matrix(), nav.position_m
    t_l = lid[chain.LIDAR_T]
    sl = [i for _, i in frame_slices(t_l, lid["frame"]) if len(i) >= cfg.lidar_nav.min_returns]
    frames = [deskew(t_l[i], lid["points_l_m"][i], nav.t, C, p, T_imu_lidar) for i in sl]
    # the LIDAR origin at each fire time (lidar_nav's footprint model needs each return's beam)
    origins = [deskew(t_l[i], np.zeros((len(i), 3)), nav.t, C, p, T_imu_lidar) for i in sl]
    sv = pio.read_survey(run)
    bc, hm = sv.select("board_corner"), sv.select("hemisphere")
    P, N = survey_model(bc.id, bc.xyz_m, hm.xyz_m, hm.radius_m, ss.T_mrf_bench.translation_m,
                        cfg.lidar_nav.model_spacing_m)
    return frames, origins, model_target(P, N), run, cfg


def _frames_synthetic():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from tests.test_pipeline_lidar_nav import _history, _model, scan
    t, frame, pts = scan(8.6, 4)
    th = np.arange(8.5, 10.8, 1 / 400)
    p_h, C_h = _history(th)
    sl = [i for _, i in frame_slices(t, frame)]
    return ([deskew(t[i], pts[i], th, C_h, p_h, Pose.identity()) for i in sl],
            [deskew(t[i], np.zeros((len(i), 3)), th, C_h, p_h, Pose.identity()) for i in sl], _model())


def _small_gicp(frames):
    try:
        import small_gicp
    except ImportError:
        print("small_gicp not importable: comparison skipped")
        return
    print("small_gicp point-to-plane ICP (scan-to-previous-frame, no degeneracy handling):")
    for k in range(1, len(frames)):
        t0 = time.perf_counter()
        tgt = small_gicp.PointCloud(frames[k - 1])
        small_gicp.estimate_normals(tgt, num_neighbors=12)
        tree = small_gicp.KdTree(tgt)
        src = small_gicp.PointCloud(frames[k])
        small_gicp.estimate_normals(src, num_neighbors=12)
        res = small_gicp.align(tgt, src, tree, registration_type="PLANE_ICP", max_correspondence_distance=1.0)
        dt = time.perf_counter() - t0
        print(f"  frame {k}: {1e3 * dt:7.1f} ms  iterations {res.iterations:3d}  |t| {np.linalg.norm(res.T_target_source[:3, 3]):.4f} m")


def main(argv: list[str]) -> None:
    if argv:
        frames, origins, model, run, cfg = _frames_from_run(argv[0])
    else:
        (frames, origins, model), run, cfg = _frames_synthetic(), None, PipelineConfig()
    print(f"{len(frames)} frames, {np.mean([len(f) for f in frames]):.0f} returns each on average")
    for label, target_of, rc in (
            ("scan-to-map (lidar_aided)", None, cfg.lidar_nav.registration),
            ("scan-to-map, footprint model off", None, cfg.lidar_nav.registration.model_copy(update={"footprint": "none"})),
            ("onto the surveyed model (lidar_trn)", model, cfg.lidar_nav.registration)):
        print(label)
        tt, ti = [], []
        for k in range(1, len(frames)):
            t0 = time.perf_counter()
            m = frames[max(0, k - cfg.lidar_nav.map_frames):k]  # the map frames, labelled as the clone model does
            tg = target_of if target_of is not None else make_target(
                np.vstack(m), rc, np.concatenate([np.full(len(f), j) for j, f in enumerate(m)]),
                origins_m=np.vstack(origins[max(0, k - cfg.lidar_nav.map_frames):k]))
            t1 = time.perf_counter()
            reg = register(frames[k], tg, rc, origins[k])
            t2 = time.perf_counter()
            tt.append(t1 - t0)
            ti.append(t2 - t1)
            print(f"  frame {k}: target {1e3 * (t1 - t0):7.1f} ms  ICP {1e3 * (t2 - t1):7.1f} ms  iterations "
                  f"{reg.iterations:3d}  pairs {reg.n_pairs:5d}  observed {reg.n_observed}")
        print(f"  mean per frame: target {1e3 * np.mean(tt):.1f} ms, ICP {1e3 * np.mean(ti):.1f} ms")
    _small_gicp(frames)
    if run is not None:
        from hdtsim.pipeline import chain
        from hdtsim.pipeline import io as pio
        t_imu, dth, dv = pio.read_imu(run)
        lid = pio.read_lidar(run)
        ss, al, sv = pio.read_run_sled_survey(run), pio.read_measured_alignment(run), pio.read_survey(run)
        print(f"load average {os.getloadavg()[0]:.1f} (2 cores); the whole filter, median of 3:")
        off = PipelineConfig(lidar_nav={"registration": {"footprint": "none"}})
        for name, c, note in (("lidar_aided", cfg, ""), ("lidar_aided", off, " (footprint model off)"), ("lidar_trn", cfg, "")):
            wall, cpu = [], []
            for _ in range(3):
                t0, c0 = time.perf_counter(), time.process_time()
                chain.lidar_navigation(name, t_imu, dth, dv, lid, sv, ss, al, c)
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            print(f"{name}{note} whole filter: {np.median(wall):.2f} s wall, {np.median(cpu):.2f} s CPU")


if __name__ == "__main__":
    main(sys.argv[1:])
