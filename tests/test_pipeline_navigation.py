"""Noise-free LN-200 increments from an analytic motion through the strapdown + ESKF."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.pipeline.config import NavigationConfig
from hdtsim.pipeline.navigation import earth_rate_mrf, navigate
from hdtsim.core.geodesy import WGS84_A_M, WGS84_E2
from hdtsim.pipeline.strapdown import gravity_mrf

LAT, LON, H = np.radians(35.69), np.radians(-117.69), 680.0


def site_pose(az_deg: float = 8.0) -> Pose:
    n = WGS84_A_M / np.sqrt(1 - WGS84_E2 * np.sin(LAT) ** 2)
    r0 = np.array([(n + H) * np.cos(LAT) * np.cos(LON), (n + H) * np.cos(LAT) * np.sin(LON),
                   (n * (1 - WGS84_E2) + H) * np.sin(LAT)])
    E = np.array([-np.sin(LON), np.cos(LON), 0])
    N = np.array([-np.sin(LAT) * np.cos(LON), -np.sin(LAT) * np.sin(LON), np.cos(LAT)])
    U = np.cross(E, N)
    az = np.radians(az_deg)
    z = np.cos(az) * N + np.sin(az) * E
    x = np.cross(U, z)
    return Pose(Rotation.from_matrix(np.column_stack([x, U, z])), r0)


def motion(t):
    """Bench-like motion: rest until t=0, then a smooth acceleration with wobbles."""
    t = np.asarray(t, float)
    tp = np.clip(t, 0, None)
    ramp = np.where(t > 0, 1 - np.exp(-tp * 2.0), 0.0)
    z = 2.0 + 6.0 * tp ** 2 * ramp ** 3
    x = 0.02 * ramp ** 3 * np.sin(0.8 * tp)
    y = 1.3 + 0.005 * ramp ** 3 * np.sin(2.1 * tp)
    rv = np.stack([0.002 + 0.004 * ramp ** 3 * np.sin(1.7 * tp), -0.01 + 0.01 * ramp ** 3 * np.sin(0.9 * tp),
                   0.003 * ramp ** 3 * np.sin(3.1 * tp)], axis=-1)
    return np.stack([x, y, z], axis=-1), Rotation.from_rotvec(rv)


def increments(t_end, rate=400.0, nodes=6):
    T_em = site_pose()
    R_em, t_em = T_em.rotation.as_matrix(), np.asarray(T_em.translation_m)
    w_ie = earth_rate_mrf(R_em)
    dt = 1.0 / rate
    ends = np.arange(1, int(round(t_end * rate)) + 1) * dt - 1.0
    xg, wg = np.polynomial.legendre.leggauss(nodes)
    tq = (ends[:, None] - dt / 2 + xg[None, :] * dt / 2).ravel()
    h = 1e-4
    p0, R0 = motion(tq)
    pp, Rp = motion(tq + h)
    pm, Rm = motion(tq - h)
    v = (pp - pm) / (2 * h)
    a = (pp - 2 * p0 + pm) / h ** 2
    h2 = 1e-3  # second derivative: a wider step (round-off)
    pp2, _ = motion(tq + h2)
    pm2, _ = motion(tq - h2)
    a = (pp2 - 2 * p0 + pm2) / h2 ** 2
    w_eb_b = (Rm.inv() * Rp).as_rotvec() / (2 * h)
    g = np.array([gravity_mrf(p, R_em, t_em) for p in p0])
    w_ib_b = w_eb_b + R0.inv().apply(w_ie)
    f_b = R0.inv().apply(a - g + 2 * np.cross(w_ie, v))
    wq = np.tile(wg * dt / 2, len(ends))
    dth = (w_ib_b * wq[:, None]).reshape(len(ends), nodes, 3).sum(axis=1)
    dv = (f_b * wq[:, None]).reshape(len(ends), nodes, 3).sum(axis=1)
    return ends, dth, dv, T_em


@pytest.fixture(scope="module")
def imu():
    return increments(12.0)


def test_noise_free_imu_reproduces_exact_trajectory(imu):
    t, dth, dv, T_em = imu
    p0, R0 = motion(np.array([t[0] - 1 / 400]))
    nav = navigate(t, dth, dv, Pose(R0[0], p0[0]), np.zeros(3), T_em,
                   NavigationConfig(stationary_until_s=None, output_rate_hz=100.0))
    p_true, R_true = motion(nav.t)
    pos_err = np.linalg.norm(nav.position_m - p_true, axis=1)
    att_err = (nav.rotation * R_true.inv()).magnitude()
    assert p_true[-1, 2] > 700  # a sled-like run: ~100 m/s at the end
    assert pos_err.max() < 2e-3, pos_err.max()
    assert att_err.max() < 1e-7, att_err.max()
    np.testing.assert_allclose(nav.t[1:], t[3::4][: len(nav.t) - 1], atol=1e-12)


def test_zero_velocity_updates_keep_exact_state_and_bias_errors_diverge(imu):
    t, dth, dv, T_em = imu
    p0, R0 = motion(np.array([t[0] - 1 / 400]))
    nav = navigate(t, dth, dv, Pose(R0[0], p0[0]), np.zeros(3), T_em, NavigationConfig(stationary_until_s=0.0))
    p_true, _ = motion(nav.t)
    assert np.linalg.norm(nav.position_m - p_true, axis=1).max() < 5e-3
    assert np.abs(nav.accel_bias_m_s2).max() < 1e-4
    # a 300 ug accelerometer bias (along track) after release makes the IMU-alone position drift
    dv_b = dv + np.array([0.0, 0.0, 300e-6 * 9.80665 / 400])
    nav_b = navigate(t, dth, dv_b, Pose(R0[0], p0[0]), np.zeros(3), T_em, NavigationConfig(stationary_until_s=None))
    drift = np.linalg.norm(nav_b.position_m[-1] - p_true[-1])
    assert 0.5 * 0.5 * 300e-6 * 9.8 * 11 ** 2 < drift < 2 * 0.5 * 300e-6 * 9.8 * 13 ** 2
    assert nav.sigma.shape[1] == 15 and np.all(np.diff(nav_b.sigma[:, 0]) > 0)
