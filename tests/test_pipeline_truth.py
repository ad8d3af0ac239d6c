"""Truth position (LDM) and truth attitude (digicam): analytic checks."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.pipeline.attitude import CameraModel, estimate_attitudes, fit_attitude, solve_frame
from hdtsim.pipeline.centroids import extract_centroids
from hdtsim.pipeline.config import AttitudeConfig, CentroidConfig
from hdtsim.pipeline.ldm_position import Polyline, intersect_range_curve, retro_curve, sensor_positions


# ------------------------------------------------------------------------------------ LDM position
def _track(rng):
    z = np.arange(0.0, 760.0, 1.0)
    x = 0.02 * np.sin(z / 90.0) + rng.normal(0, 0.002, z.size)
    y = 0.15 + 0.01 * np.cos(z / 130.0)
    return np.column_stack([x, y, z])


def test_ldm_position_exact_from_noise_free_ranges():
    rng = np.random.default_rng(0)
    markers = _track(rng)
    retro_rest = markers[3] + np.array([0.05, 1.2, 0.3])
    curve = retro_curve(markers[rng.permutation(len(markers))], retro_rest)  # order is recovered
    centre = np.array([1.5, 1.0, 740.0])
    # exact retro positions: points on the curve (vertices and interior points of segments)
    V = curve.vertices_m
    seg = rng.integers(0, 600, 500)
    s = rng.random(500)
    p_true = V[seg] + s[:, None] * (V[seg + 1] - V[seg])
    ranges = np.linalg.norm(p_true - centre, axis=1)
    fix = intersect_range_curve(curve, centre, ranges, t=np.arange(500) / 100.0)
    assert fix.valid.all()
    np.testing.assert_allclose(fix.retro_mrf_m, p_true, atol=1e-6, rtol=0)
    # the curve at rest passes through the surveyed rest position
    q, _, _ = curve.closest_point(retro_rest)
    assert np.linalg.norm(q - retro_rest) < 1e-7


def test_ldm_out_of_reach_is_invalid_and_lever_arm():
    curve = Polyline(np.array([[0, 1, 0], [0, 1, 100.0], [0, 1, 200.0]]))
    centre = np.array([2.0, 1.0, 250.0])
    fix = intersect_range_curve(curve, centre, np.array([300.0, 100.0, np.nan, 10.0]), max_range_m=260)
    assert fix.valid.tolist() == [False, True, False, False]
    np.testing.assert_allclose(fix.retro_mrf_m[1], [0, 1, 250 - np.sqrt(100 ** 2 - 4)], atol=1e-9)
    R = Rotation.from_rotvec([0, 0.1, 0])
    p = sensor_positions(fix.retro_mrf_m[1:2], R, np.array([0, 0, 1.0]), np.array([0, 0.2, 0.4]))
    np.testing.assert_allclose(p[0], fix.retro_mrf_m[1] + R.apply([0, 0.2, -0.6]))


# ------------------------------------------------------------------------------------ centroids
def test_centroids_threshold_aspect_and_raster_order():
    img = np.zeros((100, 120), np.uint8)
    img[10:15, 80:85] = 255  # round-ish light (5x5), first in raster order
    img[40:44, 10:14] = 255  # 4x4
    img[70:72, 50:60] = 255  # elongated streak (10x2): rejected
    img[60:63, 100:103] = 253  # below threshold
    c = extract_centroids(img, CentroidConfig())
    assert c.n_components == 2 + 1
    np.testing.assert_allclose(c.xy_px, [[82.0, 12.0], [11.5, 41.5]])
    c2 = extract_centroids(img, CentroidConfig(threshold_dn=250))
    assert len(c2) == 3


# ------------------------------------------------------------------------------------ attitude
CAM = CameraModel(K=np.array([[3000.0, 0.0, 322.0], [0.0, 3010.0, 238.0], [0, 0, 1]]),
                  dist=np.array([-0.12, 0.3, 2e-4, -1e-4, 0.0]), width=640, height=480)
R_REST = Rotation.from_matrix(np.diag([-1.0, -1.0, 1.0]))  # camera looking down +z of the MRF


def _lights(rng, n=30):
    return np.column_stack([rng.uniform(-20, 15, n), rng.uniform(0, 10, n), rng.uniform(290, 310, n)])


def _scene(rng, angle_deg=0.5):
    lights = _lights(rng)
    T = np.array([0.3, 1.5, 20.0])
    R_true = Rotation.from_rotvec(rng.normal(size=3) / np.sqrt(3) * np.radians(angle_deg)) * R_REST
    rvec = R_true.as_rotvec()
    tvec = R_true.apply(-T)
    px, _ = cv2.projectPoints(lights.reshape(-1, 1, 3), rvec, tvec, CAM.K, CAM.dist)
    px = px.reshape(-1, 2)
    inside = (px[:, 0] > 0) & (px[:, 0] < CAM.width) & (px[:, 1] > 0) & (px[:, 1] < CAM.height)
    return lights, T, R_true, px, inside


def test_projection_matches_opencv():
    rng = np.random.default_rng(1)
    lights, T, R, px, _ = _scene(rng)
    mine, _ = CAM.project(lights, R, T)
    np.testing.assert_allclose(mine, px, atol=1e-9)


def test_attitude_exact_from_noise_free_centroids_and_agrees_with_solvepnp():
    rng = np.random.default_rng(2)
    lights, T, R_true, px, inside = _scene(rng)
    c = px[inside][rng.permutation(inside.sum())]  # raster order differs from the survey's order
    sol = solve_frame(c, lights, T, CAM, R_REST, AttitudeConfig())
    assert sol.solved and sol.rms_px < 1e-6
    err = (sol.R_cam_mrf * R_true.inv()).magnitude()
    assert err < 1e-6
    # OpenCV on the same data (its own position estimate too)
    P = lights[sol.match]
    ok, rvec, tvec = cv2.solvePnP(P.reshape(-1, 1, 3), c.reshape(-1, 1, 2), CAM.K, CAM.dist,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    R_cv = Rotation.from_rotvec(rvec.ravel())
    assert (R_cv * sol.R_cam_mrf.inv()).magnitude() < 1e-6
    np.testing.assert_allclose(-R_cv.inv().apply(tvec.ravel()), T, atol=1e-3)


def test_correspondence_loop_converges_from_several_degrees_off():
    # the paper's nearest-projection rule from 1 deg off (docs/pipeline.md: its success rate falls with the offset), on a scene whose lights fill the 12 deg view
    rng = np.random.default_rng(3)
    lights, T, R_true, px, inside = _scene(rng, angle_deg=0.3)
    start = Rotation.from_rotvec(np.radians([0.6, -0.5, 0.6])) * R_true  # 1 deg off
    sol = solve_frame(px[inside], lights, T, CAM, start, AttitudeConfig())
    assert sol.solved and sol.loops >= 2
    assert (sol.R_cam_mrf * R_true.inv()).magnitude() < 1e-6
    # one-to-one matching converges from 4 deg off on every one of 10 random scenes
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        lights, T, R_true, px, inside = _scene(rng, angle_deg=0.3)
        ax = rng.normal(size=3)
        start = Rotation.from_rotvec(ax / np.linalg.norm(ax) * np.radians(4.0)) * R_true
        sol = solve_frame(px[inside], lights, T, CAM, start, AttitudeConfig(matching="unique"))
        assert sol.solved and sol.loops >= 2, seed
        assert (sol.R_cam_mrf * R_true.inv()).magnitude() < 1e-6, seed


def test_fit_attitude_lm_and_series_marks_unsolvable_frames():
    rng = np.random.default_rng(4)
    lights, T, R_true, px, inside = _scene(rng)
    R, rms, _, ok = fit_attitude(px[inside], lights[inside], T, CAM, R_REST)
    assert ok and (R * R_true.inv()).magnitude() < 1e-7
    frames = [px[inside], px[inside][:2], px[inside]]
    pos = np.vstack([T, T, [np.nan] * 3])
    series = estimate_attitudes(frames, pos, lights, CAM, R_REST, AttitudeConfig())
    assert series.solved.tolist() == [True, False, False]
    assert np.isnan(series.quat_cam_mrf[1]).all() and "min_lights" in series.reason[1]
    assert series.n_lights[0] == inside.sum() and series.rms_px[0] < 1e-6
