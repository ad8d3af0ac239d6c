"""The LN-200 model: exact increments against a reference strapdown integration, static increments
against Earth rate and gravity, the error model's Allan deviation, quantisation."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.core.seeds import stream
from hdtsim.sled.alignment import exact_alignment, sensor_kinematics
from hdtsim.sled.allan import allan_deviation
from hdtsim.sled.config import ImuConfig
from hdtsim.sled.earth import Site, normal_gravity_m_s2
from hdtsim.sled.imu import DEG_PER_H, DEG_PER_SQRT_H, FLICKER_ALLAN_FACTOR, MICRO_G, apply_imu_errors, exact_increments, quantise
from hdtsim.sled.trajectory import Trajectory
from test_sled_helpers import scenario_trajectory, strapdown


@pytest.mark.parametrize("window", [(0.0, 10.0), (3.5, 13.5)])
def test_strapdown_of_exact_increments_reproduces_trajectory(window):
    """Errors off: integrating the increments (same gravity and Earth-rate models) recovers the IMU's
    exact pose to < 1 mm and < 1 urad over 10 s of burn, coast, vibration and braking."""
    traj, _, sc, _, _ = scenario_trajectory("small")
    al = exact_alignment(sc)
    site = Site.from_config(sc.site)
    t0, t1 = window
    tb = np.arange(round(t0 * 400), round(t1 * 400) + 1) / 400.0
    dth, dv = exact_increments(traj, al.T_bench_imu, site, tb)
    k0 = sensor_kinematics(traj, al.T_bench_imu, tb[:1])
    C, v, p = strapdown(dth, dv, 1 / 400.0, k0["rotation"][0], k0["velocity_m_s"][0], k0["position_m"][0],
                        site.omega_ie_mrf, site.gravity_mrf)
    k = sensor_kinematics(traj, al.T_bench_imu, tb[1:])
    pos_err = np.linalg.norm(p - k["position_m"], axis=1).max()
    att_err = (C.inv() * k["rotation"]).magnitude().max()
    assert pos_err < 1e-3, pos_err
    assert att_err < 1e-6, att_err
    # and the test is sensitive: leaving out the Earth rate costs far more than the tolerance
    C2, _, p2 = strapdown(dth, dv, 1 / 400.0, k0["rotation"][0], k0["velocity_m_s"][0], k0["position_m"][0],
                          np.zeros(3), site.gravity_mrf)
    assert (C2.inv() * k["rotation"]).magnitude().max() > 1e-5
    assert np.linalg.norm(p2 - k["position_m"], axis=1).max() > 1e-2


def test_static_increments_are_earth_rate_and_gravity():
    site = Site(35.69, -117.69, 680.0, 30.0)
    t = np.linspace(-1.0, 3.0, 41)
    R0 = Rotation.from_euler("xyz", [0.01, 0.02, -0.03])
    p0 = np.array([0.3, 1.5, 12.0])
    traj = Trajectory.from_samples(t, np.tile(p0, (len(t), 1)), Rotation.concatenate([R0] * len(t)))
    T_imu = Pose(Rotation.from_euler("z", 90, degrees=True), np.array([0.1, 0.0, 0.2]))
    tb = np.arange(0, 401) / 400.0
    dth, dv = exact_increments(traj, T_imu, site, tb)
    R = R0 * T_imu.rotation
    h = 1 / 400.0
    np.testing.assert_allclose(dth, np.tile(R.inv().apply(site.omega_ie_mrf) * h, (400, 1)), atol=1e-15)
    g = site.gravity_mrf(traj.position_m([0.0]) + R0.apply(T_imu.translation_m))[0]
    np.testing.assert_allclose(dv, np.tile(-R.inv().apply(g) * h, (400, 1)), atol=1e-13)
    # gravity: Somigliana + height at China Lake, about 9.796 m/s^2
    assert np.linalg.norm(g) == pytest.approx(9.7958, abs=2e-3)


def test_normal_gravity_reference_values():
    assert normal_gravity_m_s2(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert normal_gravity_m_s2(np.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-9)
    # free-air gradient about 3.086e-6 s^-2
    assert (normal_gravity_m_s2(0.6, 0.0) - normal_gravity_m_s2(0.6, 100.0)) / 100.0 == pytest.approx(3.086e-6, rel=3e-3)


def _static_record(cfg: ImuConfig, seconds: float, seed: int):
    dt = 1.0 / cfg.rate_hz
    n = int(seconds / dt)
    ideal_th = np.tile([1e-7, 2e-7, -3e-7], (n, 1))
    ideal_dv = np.tile([0.0, 9.796 * dt, 0.0], (n, 1))
    th, dv, _ = apply_imu_errors(ideal_th, ideal_dv, dt, cfg, stream(seed, "sled.imu"))
    return dt, th - ideal_th, dv - ideal_dv


def test_allan_deviation_recovers_arw_and_bias_instability():
    """A 4 h static record (at 100 Hz to keep the test quick): the ADEV at 1 s gives the random walk,
    the flat floor inside the flicker band gives 0.664 x the bias instability."""
    cfg = ImuConfig.model_validate({
        "rate_hz": 100.0,
        "gyro": {"angle_random_walk_deg_per_sqrt_h": 0.07, "bias_instability_deg_per_h": 1.0},
        "accel": {"velocity_random_walk_ug_per_sqrt_hz": 50.0, "bias_instability_ug": 20.0},
        "flicker_band_s": [2.0, 5000.0],
    })
    dt, eth, edv = _static_record(cfg, 4 * 3600.0, seed=11)
    m = np.array([100, 3000, 5000, 10000, 20000])
    tau, ad_g = allan_deviation(eth, dt, m)
    _, ad_a = allan_deviation(edv, dt, m)
    arw = ad_g[0].mean() * np.sqrt(tau[0]) / DEG_PER_SQRT_H
    vrw = ad_a[0].mean() * np.sqrt(tau[0]) / MICRO_G
    print(f"ARW {arw:.4f} deg/sqrt(h), VRW {vrw:.1f} ug/sqrt(Hz)")
    assert arw == pytest.approx(0.07, rel=0.15)
    assert vrw == pytest.approx(50.0, rel=0.15)
    # floor over tau = 30 .. 200 s, averaged over the three axes; remove the white part in quadrature
    white_g = (arw * DEG_PER_SQRT_H) ** 2 / tau[1:]  # the measured random walk
    white_a = (vrw * MICRO_G) ** 2 / tau[1:]
    floor_g = np.sqrt(np.mean(ad_g[1:] ** 2, axis=1) - white_g).mean() / FLICKER_ALLAN_FACTOR / DEG_PER_H
    floor_a = np.sqrt(np.mean(ad_a[1:] ** 2, axis=1) - white_a).mean() / FLICKER_ALLAN_FACTOR / MICRO_G
    print(f"bias instability: gyro {floor_g:.3f} deg/h, accel {floor_a:.2f} ug")
    assert floor_g == pytest.approx(1.0, rel=0.15)
    assert floor_a == pytest.approx(20.0, rel=0.15)


def test_turn_on_bias_and_errors_off():
    cfg = ImuConfig()
    dt, eth, _ = _static_record(cfg, 10.0, seed=5)
    # the mean rate error over 10 s is the turn-on bias (about 1 deg/h) plus small terms
    assert np.abs(eth.sum(axis=0) / 10.0).max() < 5 * 1.0 * DEG_PER_H
    traj, _, sc, ic, seed = scenario_trajectory("small")
    from hdtsim.sled.imu import simulate_imu

    off = simulate_imu(traj, exact_alignment(sc).T_bench_imu, Site.from_config(sc.site),
                       ic.imu.model_copy(update={"errors_on": False}), stream(seed, "sled.imu"))
    assert np.array_equal(off["dtheta"], off["dtheta_exact"])
    assert len(off["t_s"]) == round((traj.t_end_s - traj.t_start_s) * 400)


def test_quantisation_carries_the_residual():
    rng = np.random.default_rng(2)
    x = rng.normal(0.0, 1e-5, (10000, 3))
    q = 2.0 ** -19
    y = quantise(x, q)
    assert np.allclose(y / q, np.round(y / q))
    np.testing.assert_array_less(np.abs(np.cumsum(y - x, axis=0)), q / 2 + 1e-15)
