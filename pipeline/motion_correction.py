"""Motion correction (paper: "Motion Correction"): every LIDAR sample, measured in the LIDAR frame
L at its own time t, is placed in the MRF with the trajectory interpolated at t and the measured
LIDAR alignment:

    s_mrf = R_mrf_bench(t) (R_bench_L s_L + t_bench_L) + t_mrf_bench(t)

(position: cubic spline, attitude: slerp or a C2 rotation spline; pipeline.trajectory).
Samples outside the trajectory's time span get NaN.
"""
from __future__ import annotations

import numpy as np

from hdtsim.core.frames import Pose
from hdtsim.pipeline.config import MotionCorrectionConfig
from hdtsim.pipeline.plugins import register
from hdtsim.pipeline.trajectory import EstimatedTrajectory


@register("motion_correction", "paper")
def motion_correct(t: np.ndarray, points_lidar_m: np.ndarray, trajectory: EstimatedTrajectory,
                   T_bench_lidar: Pose, cfg: MotionCorrectionConfig = MotionCorrectionConfig(),
                   chunk: int = 500_000) -> np.ndarray:
    """(N, 3) LIDAR-frame samples at times t -> (N, 3) MRF points (vectorised, in chunks)."""
    t = np.asarray(t, float)
    P = np.asarray(points_lidar_m, float)
    out = np.full_like(P, np.nan)
    in_bench = T_bench_lidar.apply(P)
    for i in range(0, len(t), chunk):
        sl = slice(i, i + chunk)
        pose = trajectory.pose_at(t[sl])
        out[sl] = pose.rotation.apply(in_bench[sl]) + pose.translation_m
    out[~trajectory.inside(t)] = np.nan
    return out
