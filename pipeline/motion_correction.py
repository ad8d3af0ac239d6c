"""Motion correction (paper: "Motion Correction"): every LIDAR sample, measured in the LIDAR frame
L at its own time t, is placed in the MRF with the trajectory interpolated at t and the measured
LIDAR alignment:

    s_mrf = R_mrf_bench(t) (R_bench_L s_L + t_bench_L) + t_mrf_bench(t)

(position: cubic spline, attitude: slerp or a C2 rotation spline; core.trajectory, whose
`place_samples` does the arithmetic and is shared with validation's exact correction).
Samples outside the trajectory's time span get NaN.
"""
from __future__ import annotations

import numpy as np

from hdtsim.core.frames import Pose
from hdtsim.core.trajectory import EstimatedTrajectory, place_samples
from hdtsim.pipeline.config import MotionCorrectionConfig


def motion_correct(t: np.ndarray, points_lidar_m: np.ndarray, trajectory: EstimatedTrajectory,
                   T_bench_lidar: Pose, cfg: MotionCorrectionConfig = MotionCorrectionConfig(),
                   chunk: int = 500_000) -> np.ndarray:
    """(N, 3) LIDAR-frame samples at times t -> (N, 3) MRF points (vectorised, in chunks)."""
    return place_samples(t, points_lidar_m, trajectory, T_bench_lidar, chunk)
