"""Motion correction with the exact trajectory puts noise-free samples on the analytic surface."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.pipeline.motion_correction import motion_correct
from hdtsim.pipeline.trajectory import EstimatedTrajectory, combine

PLANE_Z = 700.0  # the wall: z = 700, facing the sled (-z)
SPHERE_C = np.array([-38.0, 2.0, 700.0])
SPHERE_R = 3.0


def bench(t):
    t = np.asarray(t, float)
    p = np.column_stack([0.01 * np.sin(3 * t), 1.45 + 0.003 * np.sin(7 * t), 200.0 + 60.0 * t + 2 * t ** 2])
    R = Rotation.from_rotvec(np.column_stack([0.004 * np.sin(5 * t), -0.06 + 0.003 * np.cos(4 * t), 0.002 * np.sin(9 * t)]))
    return p, R


def residual(s):
    d_plane = PLANE_Z - s[:, 2]
    d_sph = np.linalg.norm(s - SPHERE_C, axis=1) - SPHERE_R
    return np.minimum(np.abs(d_plane), np.abs(d_sph))


def test_motion_correction_exact_trajectory_on_analytic_surface():
    T_bench_lidar = Pose(Rotation.from_rotvec([0.0, np.radians(-5.0), 0.0]) * Rotation.from_rotvec([0.001, 0, 0.002]),
                         np.array([0.0, 0.15, 0.4]))
    # a 50 x 100 raster over 1 s, twice
    n = 10_000
    t = np.linspace(0.0, 2.0, n)
    az = np.radians(np.tile(np.linspace(-5, 5, 100), n // 100))
    el = np.radians(np.repeat(np.linspace(-2.5, 2.5, 50), 2)[np.arange(n) % 100] * 0 + np.repeat(np.linspace(-2.5, 2.5, n // 100), 100))
    d_L = np.column_stack([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    p_b, R_b = bench(t)
    T_mrf_L = Pose(R_b, p_b) @ T_bench_lidar
    o = T_mrf_L.translation_m
    d = T_mrf_L.rotation.apply(d_L)
    s_plane = (PLANE_Z - o[:, 2]) / d[:, 2]
    w = o - SPHERE_C
    b = np.einsum("ij,ij->i", w, d)
    disc = b * b - (np.einsum("ij,ij->i", w, w) - SPHERE_R ** 2)
    s_sph = np.where(disc > 0, -b - np.sqrt(np.clip(disc, 0, None)), np.inf)
    rng_ = np.minimum(s_plane, s_sph)
    assert np.isfinite(s_sph).sum() > 5
    pts_L = d_L * rng_[:, None]
    # the exact trajectory sampled at 1 kHz (as truth/trajectory.parquet), interpolated per sample
    tk = np.arange(-0.1, 2.1, 0.001)
    pk, Rk = bench(tk)
    traj = EstimatedTrajectory(tk, pk, Rk, attitude_interp="spline")
    s = motion_correct(t, pts_L, traj, T_bench_lidar)
    assert residual(s).max() < 1e-4  # the target mesh's tessellation tolerance is 1 mm
    # combine(): 100 Hz positions and 30 Hz attitudes into one trajectory
    tp = np.arange(0.0, 2.0, 0.01)
    ta = np.arange(0.0, 2.0, 1 / 30)
    tr = combine(tp, bench(tp)[0], ta, bench(ta)[1], name="truth_truth")
    assert tr.t[0] == 0.0 and tr.t[-1] <= ta[-1]
    np.testing.assert_allclose(tr.position_m, bench(tr.t)[0])
    assert (tr.rotation_at(tr.t) * bench(tr.t)[1].inv()).magnitude().max() < 4e-5  # slerp between 30 Hz samples: A (w h)^2 / 8 = 2.8e-5 rad
    assert np.isnan(motion_correct(np.array([5.0]), pts_L[:1], tr, T_bench_lidar)).all()
