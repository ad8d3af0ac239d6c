"""The survey of the sled at rest (paper, "Truth Position Generation": "While the sled is on the
track, the position of the sled retro-reflector, the optical bench and a few track markers are
surveyed").

Before release the sled stands still on the track; a total station measures the retro-reflector's
apex and a few track markers near the sled (points, N(0, sigma) per axis), and the bench's pose
(its reference points with the total station, its orientation with the theodolites: a small rotation
N(0, sigma) per axis applied in the bench frame). The pipeline builds the retro-reflector's
piecewise-linear curve from the track markers and this rest position, and takes the ground-truth
starting pose of the navigation from the bench pose. Errors come from the run's `sled.survey` stream.
Draw order: bench orientation, bench position, retro-reflector, markers (nearest first).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.config import ConfigError
from hdtsim.core.frames import Pose
from hdtsim.core.sensors import SledSurvey


def survey_sled(traj, exact_alignment, track_markers_mrf_m: np.ndarray, cfg, rng: np.random.Generator) -> SledSurvey:
    """The measured survey at rest. cfg: SledConfig or SledSurveyConfig; rng: the `sled.survey` stream."""
    sc = getattr(cfg, "survey", cfg)
    t = traj.t_start_s if sc.time_s is None else float(sc.time_s)
    if not (traj.t_start_s - 1e-9 <= t < 0.0):
        raise ConfigError([("sled.survey.time_s", f"{t:.3f} s is not in the static record before release "
                                                  f"[{traj.t_start_s:.3f}, 0) s")])
    pose = traj.pose(np.array([t]))
    R = pose.rotation[0]
    p = np.asarray(pose.translation_m, float).reshape(3)
    retro = p + R.apply(np.asarray(exact_alignment.T_bench_retro.translation_m, float))

    s_rot = sc.bench_orientation_sigma_mrad * 1e-3
    s_pos = sc.bench_position_sigma_mm * 1e-3
    s_retro = sc.retro_position_sigma_mm * 1e-3
    s_mark = sc.marker_position_sigma_mm * 1e-3
    R_meas = R * Rotation.from_rotvec(rng.normal(0.0, 1.0, 3) * s_rot)
    p_meas = p + rng.normal(0.0, 1.0, 3) * s_pos
    retro_meas = retro + rng.normal(0.0, 1.0, 3) * s_retro

    M = np.asarray(track_markers_mrf_m, float).reshape(-1, 3)
    n = min(sc.n_track_markers, len(M))
    near = np.argsort(np.linalg.norm(M - p, axis=1), kind="stable")[:n]
    markers = M[near] + rng.normal(0.0, 1.0, (n, 3)) * s_mark
    return SledSurvey(t_s=float(t), retro_mrf_m=retro_meas, T_mrf_bench=Pose(R_meas, p_meas),
                      marker_ids=tuple(f"T{int(i)}" for i in near), markers_mrf_m=markers,
                      retro_sigma_m=s_retro, bench_position_sigma_m=s_pos, bench_orientation_sigma_rad=s_rot,
                      marker_sigma_m=s_mark)
