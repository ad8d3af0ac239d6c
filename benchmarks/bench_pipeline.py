"""Time the detection chain per stage.

With a run directory (an hdt1b run with the LIDAR and digicam stages: `hdtsim run hdt1b --out RUN`),
`process()` runs on its recordings and its own per-stage timings are printed (products/ is rewritten):

    .venv/bin/python benchmarks/bench_pipeline.py RUN

Without one, the chain's pure modules are timed on hdt1b-sized synthetic inputs: 30 s of 400 Hz IMU,
100 Hz LDM over a 760 m track, 300 digicam frames of 30 lights, 70 000 LIDAR samples, a 65 m x 12 m map.

    .venv/bin/python benchmarks/bench_pipeline.py
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hdtsim.core.frames import Pose  # noqa: E402
from hdtsim.pipeline.attitude import estimate_attitudes  # noqa: E402
from hdtsim.pipeline.config import AttitudeConfig, HazardConfig, NavigationConfig  # noqa: E402
from hdtsim.pipeline.hazards import MapFrame, detect_hazards  # noqa: E402
from hdtsim.pipeline.ldm_position import intersect_range_curve, retro_curve  # noqa: E402
from hdtsim.pipeline.motion_correction import motion_correct  # noqa: E402
from hdtsim.pipeline.navigation import navigate  # noqa: E402
from hdtsim.pipeline.site import select_site  # noqa: E402
from hdtsim.pipeline.trajectory import EstimatedTrajectory  # noqa: E402


def timed(label, fn, *a):
    t0 = time.perf_counter()
    out = fn(*a)
    print(f"{label:22s} {time.perf_counter() - t0:8.3f} s")
    return out


def main() -> None:
    import test_pipeline_navigation as tn
    import test_pipeline_truth as tt

    rng = np.random.default_rng(0)
    markers = tt._track(rng)
    curve = retro_curve(markers, markers[3] + [0.05, 1.2, 0.3])
    centre = np.array([1.5, 1.0, 740.0])
    s = rng.uniform(0, 700, 7000)
    p = np.column_stack([np.interp(s, curve.arc_m, curve.vertices_m[:, i]) for i in range(3)])
    timed("ldm position (7000)", intersect_range_curve, curve, centre, np.linalg.norm(p - centre, axis=1))

    lights, T, R_true, px, inside = tt._scene(rng)
    frames = [px[inside]] * 300
    timed("attitude (300 frames)", estimate_attitudes, frames, np.tile(T, (300, 1)), lights, tt.CAM, R_true,
          AttitudeConfig())

    t, dth, dv, T_em = tn.increments(30.0)
    p0, R0 = tn.motion(np.array([t[0] - 1 / 400]))
    navigate(t[:100], dth[:100], dv[:100], Pose(R0[0], p0[0]), np.zeros(3), T_em, NavigationConfig())  # compile
    timed("navigation (12000)", navigate, t, dth, dv, Pose(R0[0], p0[0]), np.zeros(3), T_em, NavigationConfig())

    tk = np.arange(0, 15, 0.01)
    traj = EstimatedTrajectory(tk, np.column_stack([0 * tk, 1.5 + 0 * tk, 60 * tk]),
                               Rotation.from_rotvec(np.outer(np.sin(tk), [0, 0.01, 0])))
    ts = np.sort(rng.uniform(0, 15, 70_000))
    timed("motion correction (70k)", motion_correct, ts, rng.normal(size=(70_000, 3)) * 100, traj, Pose.identity())

    frame = MapFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))
    pts = np.column_stack([rng.uniform(0, 65, 70_000), rng.uniform(0, 12, 70_000), rng.normal(0, 0.05, 70_000)])
    maps = timed("hazards (65 x 12 m)", detect_hazards, pts, frame, (0, 65, 0, 12), HazardConfig())
    timed("site", select_site, maps)


def main_run(root: str) -> None:
    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline.config import PipelineConfig
    from hdtsim.pipeline.process import process

    run = RunDir(root)
    cfg = PipelineConfig.model_validate(run.read_manifest().get("config", {}).get("pipeline") or {})
    t0 = time.perf_counter()
    res = process(run, cfg)
    wall = time.perf_counter() - t0
    for k, v in res.timings_s.items():
        if k != "total":
            print(f"{k:34s} {v:8.3f} s")
    print(f"{'total (stages)':34s} {res.timings_s['total']:8.3f} s   wall {wall:.3f} s")
    for k, why in res.skipped.items():
        print(f"skipped {k}: {why}")
    d = res.summary.get("digicam", {})
    if d:
        print(f"digicam: {d['frames']} frames, LED frame {d['led_frame']}, {d['solved']} solved, "
              f"median rms {d['rms_px_median']:.3f} px")
    for k, v in res.summary.items():
        if k.startswith("hazards."):
            print(f"{k}: {v}")


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main_run(sys.argv[1])
    else:
        main()
