"""LIDAR-aided navigation (issue 18): point-to-plane registration against analytic truth, its
degenerate directions, and the IMU + LIDAR filter on a synthetic textured wall scanned from an
analytic sled-like motion (the noise-free IMU of tests/test_pipeline_navigation.py)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.pipeline.config import LidarNavConfig, NavigationConfig, PipelineConfig, RegistrationConfig
from hdtsim.pipeline.lidar_nav import deskew, frame_slices, lidar_aided, measurement
from hdtsim.pipeline.navigation import navigate
from hdtsim.pipeline.registration import make_target, model_target, register
from tests.test_pipeline_navigation import increments, motion

WALL_Z = 800.0  # the wall's face (normal toward -z, the oncoming sensor)
# hemispheres on the face: a jittered grid, radii 0.5-1.5 m (the texture that makes in-plane motion observable)
_rng = np.random.default_rng(7)
_gx, _gy = np.meshgrid(np.arange(-30.0, 31.0, 4.0), np.arange(-12.0, 15.0, 4.0))
HEMI_C = np.column_stack([_gx.ravel() + _rng.uniform(-1, 1, _gx.size), _gy.ravel() + _rng.uniform(-1, 1, _gx.size),
                          np.full(_gx.size, WALL_Z)])
HEMI_R = _rng.uniform(0.5, 1.5, _gx.size)


def cast(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Range along unit rays d from o to the wall plane z = WALL_Z with hemispheres bulging toward -z."""
    t_plane = (WALL_Z - o[:, 2]) / d[:, 2]
    best = t_plane.copy()
    for c, r in zip(HEMI_C, HEMI_R):
        oc = o - c
        b = np.einsum("ij,ij->i", oc, d)
        disc = b * b - (np.einsum("ij,ij->i", oc, oc) - r * r)
        hit = disc >= 0
        t1 = -b - np.sqrt(np.where(hit, disc, 0.0))
        front = hit & (o[:, 2] + t1 * d[:, 2] <= WALL_Z) & (t1 > 0)
        best = np.where(front & (t1 < best), t1, best)
    return best


def scan(t0: float, n_frames: int, lines: int = 40, samples: int = 100, prf_hz: float = 8000.0,
         fov_deg=(10.0, 5.0)):
    """A raster LIDAR (boresight +z of the moving frame, which is the IMU frame) from the exact motion:
    per pulse (t, frame, point in the sensor frame)."""
    n = lines * samples
    k = np.arange(n_frames * n)
    t = t0 + k / prf_hz
    frame = k // n
    az = np.radians(fov_deg[0]) * ((k % samples) / (samples - 1) - 0.5)
    el = np.radians(fov_deg[1]) * (0.5 - ((k // samples) % lines) / (lines - 1))
    d_l = np.column_stack([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    p, R = motion(t)
    d = R.apply(d_l)
    rng = cast(p, d)
    return t, frame, d_l * rng[:, None]


@pytest.fixture(scope="module")
def imu():
    return increments(12.0)


@pytest.fixture(scope="module")
def lidar():
    return scan(8.6, 4)


def _history(t_hist: np.ndarray):
    p, R = motion(t_hist)
    return p, R.as_matrix()


# ------------------------------------------------------------------------------- registration
def _model(spacing_m: float = 0.1):
    """The synthetic wall as a surveyed model: a sampled plane and hemisphere caps with exact normals."""
    from hdtsim.pipeline.survey_model import survey_model
    ids = np.array(["W:0", "W:1", "W:2", "W:3"])
    corners = np.array([[-40, -16, WALL_Z], [40, -16, WALL_Z], [40, 18, WALL_Z], [-40, 18, WALL_Z]], float)
    P, N = survey_model(ids, corners, HEMI_C, HEMI_R, np.array([0.0, 1.3, 0.0]), spacing_m)
    return model_target(P, N)


@pytest.fixture(scope="module")
def model():
    return _model()


@pytest.fixture(scope="module")
def frames(lidar):
    """The four frames deskewed with the exact motion (MRF)."""
    t, frame, pts = lidar
    th = np.arange(8.5, 10.8, 1 / 400)
    p_h, C_h = _history(th)
    return [deskew(t[i], pts[i], th, C_h, p_h, Pose.identity()) for _, i in frame_slices(t, frame)]


def test_noise_free_frames_deskewed_with_the_exact_trajectory_register_exactly(frames, model):
    """Noise-free frames of the textured wall (123-356 m, ~100 m/s), deskewed with the exact motion,
    onto the analytic model (0.1 m samples, exact normals): the correction is the identity to 1.5 mm
    and 0.05 mrad, all six directions observed; a known rigid motion is recovered as exactly."""
    cfg = RegistrationConfig(range_sigma_m=0.001)
    for b in frames:
        reg = register(b, model, cfg)
        assert reg.converged and reg.n_observed == 6
        assert np.abs(reg.delta[:3]).max() < 1.5e-3, reg.delta
        assert np.abs(reg.delta[3:]).max() < 5e-5, reg.delta
    b = frames[1]
    c = b.mean(axis=0)
    dR, dt = Rotation.from_rotvec([4e-4, -3e-4, 2e-4]), np.array([0.12, -0.08, 0.15])
    moved = c + dR.apply(b - c) + dt
    reg = register(moved, model, cfg)
    assert reg.converged and reg.n_observed == 6
    assert np.abs(reg.apply(moved) - b).max() < 3e-3
    np.testing.assert_allclose(reg.rotation.as_rotvec(), dR.inv().as_rotvec(), atol=5e-5)


def test_noise_free_scan_to_scan_relative_pose(frames):
    """Frame k+1 onto frame k (both exact): the relative pose is the identity to the limit the
    0.4-0.6 m sample spacing and PCA normals of a sampled map set (15 mm, 1.5 mrad about the boresight)."""
    cfg = RegistrationConfig(range_sigma_m=0.001)
    for a, b in zip(frames[:-1], frames[1:]):
        reg = register(b, make_target(a, cfg), cfg)
        assert reg.converged and reg.n_observed == 6
        assert np.abs(reg.delta[:3]).max() < 0.015, reg.delta
        assert np.abs(reg.delta[3:]).max() < 1.5e-3, reg.delta


def test_exact_prediction_offset_in_translation_is_measured(lidar, model):
    """A prediction shifted by a known translation: the registration returns minus the shift."""
    t, frame, pts = lidar
    th = np.arange(8.5, 10.8, 1 / 400)
    p_h, C_h = _history(th)
    i = frame_slices(t, frame)[2][1]
    off = np.array([0.2, -0.15, 0.3])
    b = deskew(t[i], pts[i], th, C_h, p_h + off, Pose.identity())
    reg = register(b, model, RegistrationConfig(range_sigma_m=0.001))
    assert reg.converged and reg.n_observed == 6
    np.testing.assert_allclose(reg.delta[:3], -off, atol=2e-3)


def test_flat_plane_translation_degenerate_directions_detected_and_not_fed():
    """A flat wall constrains the normal translation and the two tilts only: the in-plane translations
    and the rotation about the normal are detected as unobserved and are not fed to the filter."""
    rng = np.random.default_rng(3)
    P = np.column_stack([rng.uniform(-20, 20, 6000), rng.uniform(-8, 8, 6000), np.full(6000, 300.0)])
    Q = P[:3000] + np.array([0.3, -0.2, 0.05])  # slid along the plane, and 5 cm off it
    cfg = RegistrationConfig()
    reg = register(Q, model_target(P, np.tile([0.0, 0.0, -1.0], (len(P), 1))), cfg)
    assert reg.converged
    assert reg.n_observed == 3
    V = reg.eigenvectors[:, reg.observed]  # observed directions: tz, rx, ry (scaled parameters)
    for axis in (0, 1, 5):  # tx, ty, rz
        assert np.linalg.norm(V[axis]) < 1e-6
    assert abs(reg.delta[2] + 0.05) < 1e-6  # the normal offset is recovered exactly
    assert np.abs(reg.delta[[0, 1, 5]]).max() < 1e-9  # no motion along what the plane does not observe
    H, z, R = measurement(reg, np.array([0.0, 1.0, 0.0]), LidarNavConfig(), None)
    assert H.shape == (3, 15) and len(z) == 3
    assert np.abs(H[:, 0:2]).max() < 1e-6  # nothing fed on the in-plane position error
    assert np.all(np.linalg.eigvalsh(R) > 0)


# ------------------------------------------------------------------------------- the filter
def _window_errors(nav, t0, t1):
    m = (nav.t >= t0) & (nav.t <= t1)
    p_true, R_true = motion(nav.t[m])
    return (np.linalg.norm(nav.position_m[m] - p_true, axis=1),
            (nav.rotation[np.nonzero(m)[0]] * R_true.inv()).magnitude())


def _run(imu, lidar, dv_bias=np.zeros(3), reference=None, **lcfg):
    t, dth, dv, T_em = imu
    p0, R0 = motion(np.array([t[0] - 1 / 400]))
    tl, fl, pl = lidar
    nav_cfg = NavigationConfig(stationary_until_s=None)
    # the synthetic LIDAR (scan/cast) is a pencil beam: its returns carry no footprint bias to model
    cfg = PipelineConfig(lidar_nav=dict(registration=dict(range_sigma_m=0.005, beam_divergence_mrad=0.0), **lcfg)).lidar_nav
    return lidar_aided(t, dth, dv + dv_bias, Pose(R0[0], p0[0]), np.zeros(3), T_em, Pose.identity(), Pose.identity(),
                       tl, fl, pl, nav_cfg, cfg, reference)


@pytest.mark.parametrize("model_name", ["clone", "absolute"])
def test_noise_free_imu_and_lidar_stay_on_the_exact_trajectory(imu, lidar, model_name):
    res = _run(imu, lidar, relative_model=model_name)
    assert sum(f.fed for f in res.frames) >= 3
    pos, att = _window_errors(res.nav, 8.6, 10.6)
    # bounds: the noise-free IMU alone is within 2 mm (test_pipeline_navigation). The registration of
    # 0.4-0.6 m-spaced samples against PCA normals errs by up to ε = 15 mm between frames
    # (test_noise_free_scan_to_scan_relative_pose). Fed as what it is, a relative pose over Δt = 0.5 s,
    # that is a velocity error up to ε/Δt = 3 cm/s, i.e. ε + ε/Δt·1.5 s ≈ 6 cm by the end of the window;
    # fed as an absolute pose with the map's start covariance added ("absolute"), the filter gives it
    # little weight and the error stays at the few-mm level of a single registration
    bound = 0.06 if model_name == "clone" else 0.01
    assert pos.max() < bound, pos.max()
    assert att.max() < 5e-5, att.max()


def test_relative_pose_measurement_with_cloning_converges_to_exact(imu):
    """The measurement model alone (no registration): an exact measurement of the pose DIFFERENCE
    between each update epoch and the previous one (the cloned state), every 0.5 s, on an IMU with a
    300 ug along-track and 200 ug vertical accelerometer bias. The position error the bias has built by
    the first epoch (½ b t² ≈ 0.11 m at 8.6 s) is not observed by a relative measurement directly, but it
    is correlated with the bias, which the differences observe: the filter's estimate converges to the
    exact trajectory (≤ 5 mm after the last update, the bias to 10 ug), while feeding the same difference
    as an absolute measurement of the current error leaves the error of the first epoch (> 5 cm)."""
    from hdtsim.pipeline.navigation import _skew
    t, dth, dv, T_em = imu
    bias = np.array([0.0, 200e-6, 300e-6]) * 9.80665
    p0, R0 = motion(np.array([t[0] - 1 / 400]))
    # the filter told the truth: an exact start and a noise-free IMU whose only error is a constant bias
    # (with the LN-200's bias instability and random walks as process noise, four differences pin the bias
    # only to ~10 ug and the error stays at ~6 mm)
    cfg = NavigationConfig(stationary_until_s=None, initial_position_sigma_m=1e-3, initial_velocity_sigma_m_s=1e-4,
                           initial_attitude_sigma_mrad=1e-3, accel_bias_ug=300.0, accel_bias_instability_ug=1e-3,
                           gyro_bias_instability_deg_per_h=1e-4, accel_vrw_ug_per_sqrt_hz=1e-3,
                           gyro_arw_deg_per_sqrt_h=1e-4)

    def errors(t_s, p_est, C_est):
        p_true, R_true = motion(np.array([t_s]))
        return p_true[0] - p_est, (R_true * Rotation.from_matrix(C_est).inv()).as_rotvec()[0]

    class ExactRelative:
        max_clones = 1

        def __init__(self, cloned: bool):
            self.cloned = cloned
            self.prev = None

        def __call__(self, t_now, t_hist, C_hist, p_hist, P, clones=()):
            dp, psi = errors(t_now, p_hist[-1], C_hist[-1])
            c = p_hist[-1]
            if not clones:
                self.prev = (dp, psi)
                return None, None, None, None, True
            cl = clones[-1]
            dpc, psic = errors(cl.t, cl.p, cl.C) if self.cloned else self.prev
            z = np.concatenate([dp + _skew(p_hist[-1] - c) @ psi - dpc - _skew(cl.p - c) @ psic, psi - psic])
            H = np.zeros((6, P.shape[0]))
            H[0:3, 0:3], H[0:3, 6:9], H[3:6, 6:9] = np.eye(3), _skew(p_hist[-1] - c), np.eye(3)
            if self.cloned:
                H[0:3, 15:18], H[0:3, 21:24], H[3:6, 21:24] = -np.eye(3), -_skew(cl.p - c), -np.eye(3)
            self.prev = (dp, psi)
            return H, z, np.diag([1e-12] * 3 + [1e-14] * 3), None, True

    aid_t = np.arange(8.6, 10.61, 0.5)
    nav = navigate(t, dth, dv + bias / 400, Pose(R0[0], p0[0]), np.zeros(3), T_em, cfg, aid=ExactRelative(True),
                   aid_times=aid_t)
    absolute = navigate(t, dth, dv + bias / 400, Pose(R0[0], p0[0]), np.zeros(3), T_em, cfg,
                        aid=ExactRelative(False), aid_times=aid_t)
    imu_only = navigate(t, dth, dv + bias / 400, Pose(R0[0], p0[0]), np.zeros(3), T_em, cfg)
    e_c, _ = _window_errors(nav, 10.15, 12.0)
    e_a, _ = _window_errors(absolute, 10.15, 12.0)
    e_i, _ = _window_errors(imu_only, 10.15, 12.0)
    assert e_i.min() > 0.15  # the bias matters
    assert e_c.max() < 5e-3, e_c.max()
    assert e_a.min() > 0.05, e_a.min()
    # the IMU frame is the motion's frame here: the bias estimate in the IMU frame
    b_est = nav.accel_bias_m_s2
    R_end = motion(np.array([t[-1]]))[1][0]
    np.testing.assert_allclose(R_end.apply(b_est), R_end.apply(bias), atol=10e-6 * 9.80665)


@pytest.mark.parametrize("mode", ["lidar_aided", "lidar_trn"])
def test_with_imu_errors_lidar_aided_beats_imu_only(imu, lidar, model, mode):
    """A 300 ug along-track and 200 ug vertical accelerometer bias (the LN-200's turn-on bias):
    the IMU alone drifts; the LIDAR-aided filter's window error is smaller (scan-to-map keeps the error
    it had at the first frame, onto the model the absolute error is removed)."""
    t, dth, dv, T_em = imu
    bias = np.array([0.0, 200e-6, 300e-6]) * 9.80665 / 400
    p0, R0 = motion(np.array([t[0] - 1 / 400]))
    imu_only = navigate(t, dth, dv + bias, Pose(R0[0], p0[0]), np.zeros(3), T_em, NavigationConfig(stationary_until_s=None))
    ref = model if mode == "lidar_trn" else None
    res = _run(imu, lidar, dv_bias=bias, reference=ref)
    e_imu, _ = _window_errors(imu_only, 9.1, 10.6)
    e_lid, _ = _window_errors(res.nav, 9.1, 10.6)
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))  # noqa: E731
    assert rms(e_imu) > 0.1  # the bias really matters over the window
    if mode == "lidar_trn":  # absolute: the error is removed (the first frames pull it in over ~2 updates)
        late = res.nav.t[(res.nav.t >= 9.1) & (res.nav.t <= 10.6)] >= 9.6
        assert rms(e_lid) < rms(e_imu) / 2, (rms(e_lid), rms(e_imu))
        assert rms(e_lid[late]) * 3 < rms(e_imu[late]), (rms(e_lid[late]), rms(e_imu[late]))
    else:  # map-free: the error the first frame (done at 9.1 s) had stays; its growth is held back
        assert rms(e_lid) < rms(e_imu)
        assert (e_lid[-1] - e_lid[0]) < 0.7 * (e_imu[-1] - e_imu[0]), (e_lid[[0, -1]], e_imu[[0, -1]])
    tab = res.table()
    assert len(tab["frame"]) == 4 and tab["fed"].sum() >= 3 - (mode == "lidar_aided")
    assert np.all(tab["n_observed"][tab["fed"]] >= 3)


def test_survey_model_boards_hemispheres_and_ground():
    """The surveyed model: board samples on the quad (none under a hemisphere's base), cap samples on
    the sphere with radial normals toward the sled; the ground through the monuments."""
    from hdtsim.pipeline.survey_model import ground_model, survey_model
    ids = np.array(["B:0", "B:1", "B:2", "B:3"])
    corners = np.array([[0, 0, 50.0], [4, 0, 50.0], [4, 3, 50.0], [0, 3, 50.0]])
    c, r = np.array([[2.0, 1.5, 50.0]]), np.array([0.6])
    P, N = survey_model(ids, corners, c, r, np.zeros(3), 0.05)
    board = np.isclose(N[:, 2], -1.0, atol=1e-12) & np.isclose(P[:, 2], 50.0, atol=1e-9)  # caps lie off the base plane
    on_cap = ~board
    np.testing.assert_allclose(np.linalg.norm(P[on_cap] - c[0], axis=1), r[0], atol=1e-12)
    assert np.allclose(P[board, 2], 50.0) and np.allclose(N[board], [0, 0, -1])  # turned toward the sled
    assert np.all(np.linalg.norm(P[board, :2] - c[0, :2], axis=1) >= r[0] - 1e-9)
    np.testing.assert_allclose(N[on_cap], (P[on_cap] - c[0]) / r[0], atol=1e-12)
    assert np.all(P[on_cap, 2] <= 50.0 + 1e-12)  # the cap bulges toward the sled
    assert abs(board.sum() * 0.05 ** 2 - (12 - np.pi * 0.36)) < 0.6  # about one sample per spacing^2
    mon = np.column_stack([np.full(20, 1.2), 0.1 + 0.001 * np.arange(20) * 5, np.arange(20) * 5.0])
    G, NG = ground_model(mon, np.array([-10, 0, 0.0]), np.array([10, 0, 95.0]), 0.5)
    np.testing.assert_allclose(G[:, 1], 0.1 + 0.001 * G[:, 2], atol=1e-9)
    np.testing.assert_allclose(NG @ np.array([0, 0.001, 1]), 0.0, atol=1e-9)  # normal to the slope along z


def test_label_information_splits_the_registration_information_and_the_relative_measurement(frames):
    """A map of two labelled frames: the per-frame information sums to the registration's; with the
    whole map from one epoch (one label), the clone's block of the relative measurement is minus the
    current frame's with the clone's position (z = V_oᵀ D (A e_now - A e_clone))."""
    from hdtsim.pipeline.lidar_nav import frame_motion, relative_measurement
    cfg = PipelineConfig(lidar_nav=dict(registration=dict(range_sigma_m=0.005))).lidar_nav
    m = np.vstack(frames[:2])
    lab = np.r_[np.zeros(len(frames[0]), int), np.ones(len(frames[1]), int)]
    reg = register(frames[2], make_target(m, cfg.registration, lab), cfg.registration)
    assert reg.converged and reg.label_information.shape == (2, 6, 6)
    D = np.diag([1.0, 1.0, 1.0, reg.scale_m, reg.scale_m, reg.scale_m])
    np.testing.assert_allclose(D @ reg.label_information.sum(axis=0) @ D, reg.information, rtol=1e-9, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(reg.label_information[0]) > -1e-9)
    one = register(frames[2], make_target(m, cfg.registration, np.zeros(len(m), int)), cfg.registration)
    p_now, p_cl = np.array([0.0, 1.3, 560.0]), np.array([0.0, 1.3, 500.0])
    H, z, R = relative_measurement(one, p_now, 0.4, [(p_cl, 0.4)], cfg)
    U, S = one.observed_projection()
    np.testing.assert_allclose(H[:, :9], U.T @ frame_motion(p_now, one.centre_m, 0.4), atol=1e-9)
    np.testing.assert_allclose(H[:, 15:24], -U.T @ frame_motion(p_cl, one.centre_m, 0.4), atol=1e-7)
    np.testing.assert_allclose(z, U.T @ one.delta)
    np.testing.assert_allclose(np.diag(R), cfg.covariance_inflation * S)
