"""The exact trajectory: derivatives against finite differences, splines against analytic motion,
the hdt1b profile facts, and the configuration checks."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.core.config import ConfigError
from hdtsim.core.seeds import stream
from hdtsim.sled.trajectory import Trajectory, build_profile, build_trajectory
from hdtsim.targets.truth import build_truth
from test_sled_helpers import load_sections, scenario_trajectory


@pytest.mark.parametrize("name", ["small", "hdt1b"])
def test_derivatives_match_finite_differences(name):
    traj = scenario_trajectory(name)[0]
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(traj.t_start_s + 0.01, traj.t_end_s - 0.01, 400))
    # small h: the rotation spline is C2, so its angular jerk jumps at knots and a difference
    # straddling a knot errs by O(h * jump)
    h = 1e-6
    p_fd = (traj.position_m(t + h) - traj.position_m(t - h)) / (2 * h)
    np.testing.assert_allclose(traj.velocity_m_s(t), p_fd, atol=1e-6)
    a_fd = (traj.velocity_m_s(t + h) - traj.velocity_m_s(t - h)) / (2 * h)
    np.testing.assert_allclose(traj.acceleration_m_s2(t), a_fd, atol=1e-5)
    # angular velocity (bench frame): R(t+h) = R(t) exp(w h) to first order, centred
    R_p, R_m = traj.rotation(t + h), traj.rotation(t - h)
    w_fd = (R_m.inv() * R_p).as_rotvec() / (2 * h)
    np.testing.assert_allclose(traj.angular_velocity_rad_s(t), w_fd, atol=1e-6)
    al_fd = (traj.angular_velocity_rad_s(t + h) - traj.angular_velocity_rad_s(t - h)) / (2 * h)
    np.testing.assert_allclose(traj.angular_acceleration_rad_s2(t), al_fd, atol=1e-4)


def test_pose_stack_matches_components():
    traj = scenario_trajectory("small")[0]
    t = np.linspace(0.0, 5.0, 11)
    pose = traj.pose(t)
    np.testing.assert_allclose(pose.translation_m, traj.position_m(t))
    assert np.allclose((pose.rotation.inv() * traj.rotation(t)).magnitude(), 0.0)
    with pytest.raises(ValueError, match="outside the trajectory"):
        traj.position_m(np.array([traj.t_end_s + 1.0]))


def test_from_samples_reproduces_analytic_motion():
    """A synthetic trajectory: helix-like position and a constant body rate about a tilted axis."""
    t = np.linspace(0.0, 4.0, 4001)
    P = np.column_stack([np.sin(t), 0.5 * t ** 2, np.cos(2 * t)])
    w_body = np.array([0.1, -0.2, 0.3])
    R = Rotation.from_rotvec(np.outer(t, w_body))
    traj = Trajectory.from_samples(t, P, R)
    q = np.linspace(0.5, 3.5, 97)
    np.testing.assert_allclose(traj.position_m(q), np.column_stack([np.sin(q), 0.5 * q ** 2, np.cos(2 * q)]), atol=1e-12)
    np.testing.assert_allclose(traj.velocity_m_s(q), np.column_stack([np.cos(q), q, -2 * np.sin(2 * q)]), atol=1e-9)
    np.testing.assert_allclose(traj.acceleration_m_s2(q), np.column_stack([-np.sin(q), np.ones_like(q), -4 * np.cos(2 * q)]),
                               atol=1e-6)
    np.testing.assert_allclose(traj.angular_velocity_rad_s(q), np.tile(w_body, (len(q), 1)), atol=1e-9)
    np.testing.assert_allclose(traj.angular_acceleration_rad_s2(q), 0.0, atol=1e-6)
    with pytest.raises(ValueError):
        Trajectory.from_samples(t[:5], P[:5], R[:5])


def test_hdt1b_profile_facts():
    traj, truth, sc, _, _ = scenario_trajectory("hdt1b")
    t = np.arange(traj.t_start_s, traj.t_end_s, 1e-3)
    speed = traj.speed_m_s(t)
    z = traj.position_m(t)[:, 2]
    z_target = truth.t_mrf_wall_m[2]
    assert 55.0 <= speed.max() <= 65.0  # about 60 m/s
    v500 = speed[np.searchsorted(z, z_target - 500.0)]
    assert 50.0 <= v500 <= 100.0
    ev = traj.events
    assert ev["window_start"] < ev["target_pass"] < ev["window_end"] < ev["brake_start"] < ev["rest"] < traj.t_end_s
    # the sled passes the target at speed, then comes to rest on the track and stays there
    assert traj.speed_m_s([ev["target_pass"]])[0] > 50.0
    assert np.all(traj.speed_m_s(np.linspace(ev["rest"] + 1e-3, traj.t_end_s, 50)) < 1e-6)
    assert z[-1] < truth.track_marker_mrf_m[:, 2].max()
    # the bench follows the track: x, y near the marker line (mm deviations, vibration), level attitude
    p = traj.position_m(t)
    assert np.abs(p[:, 0]).max() < 0.02
    assert np.abs(p[:, 1] - (0.15 + sc.bench.height_above_rail_m)).max() < 0.02
    assert traj.rotation(t).magnitude().max() < 5e-3


def test_attitude_responds_to_thrust_and_braking():
    traj, _, sc, _, _ = scenario_trajectory("hdt1b")
    ev = traj.events
    fwd = lambda tt: traj.rotation(np.array([tt])).apply([0.0, 0.0, 1.0])[0]
    at_rest = fwd(-1.0)
    burn = np.mean([fwd(tt)[1] for tt in np.linspace(1.0, 3.5, 40)])
    brake = np.mean([fwd(tt)[1] for tt in np.linspace(ev["brake_start"] + 1, ev["rest"] - 1, 40)])
    k = sc.attitude.pitch_per_accel_mrad_per_m_s2 * 1e-3
    assert abs(at_rest[1]) < 1e-9  # no vibration at rest, level track
    assert burn == pytest.approx(k * sc.profile.burn_accel_m_s2, rel=0.3)  # nose up under thrust
    assert brake == pytest.approx(-k * sc.profile.brake_decel_m_s2, rel=0.3)  # nose down braking


def test_profile_closed_form_is_consistent():
    tc, sc, _, _ = load_sections("hdt1b")
    prof = build_profile(sc.profile, 700.0, 1000.0)
    t = np.linspace(-1.0, prof.events["rest"] + 1.0, 20001)
    h = 1e-4
    np.testing.assert_allclose(prof.v(t), (prof.s(t + h) - prof.s(t - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(prof.a(t), (prof.v(t + h) - prof.v(t - h)) / (2 * h), atol=1e-5)
    assert abs(prof.v(prof.events["rest"])[0]) < 1e-9
    assert prof.s(prof.events["brake_start"])[0] == pytest.approx(700.0 + sc.profile.brake_start_after_target_m, abs=1e-6)


def test_profile_that_overruns_the_track_fails_with_its_path():
    tc, sc, _, _ = load_sections("hdt1b", sled_overrides={"profile": {"brake_decel_m_s2": 2.0}})
    with pytest.raises(ConfigError) as exc:
        build_trajectory(sc, build_truth(tc), stream(1, "sled.trajectory"))
    assert exc.value.errors[0][0] == "sled.profile.brake_decel_m_s2"


def test_trajectory_is_deterministic_and_seeded():
    tc, sc, _, _ = load_sections("small")
    truth = build_truth(tc)
    a = build_trajectory(sc, truth, stream(3, "sled.trajectory"))
    b = build_trajectory(sc, truth, stream(3, "sled.trajectory"))
    c = build_trajectory(sc, truth, stream(4, "sled.trajectory"))
    t = np.linspace(0, 10, 1001)
    assert np.array_equal(a.position_m(t), b.position_m(t))
    assert not np.array_equal(a.position_m(t), c.position_m(t))
