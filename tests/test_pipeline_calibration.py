"""Camera calibration (pipeline.calibration): chessboard views imaged through a known distorted
camera are calibrated back to it; rendered digicam calibration views (slow) likewise."""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.pipeline.attitude import CameraModel
from hdtsim.pipeline.calibration import board_object_points, calibrate, find_corners
from hdtsim.pipeline.config import CalibrationConfig

W, H = 360, 240  # the digicam's 12 degree field at half its resolution (keeps the test fast)
FX = (W / 2) / np.tan(np.radians(6.0))
CX, CY = (W - 1) / 2, (H - 1) / 2
K_TRUE = np.array([[FX, 0, CX], [0, FX, CY], [0, 0, 1.0]])
DIST_TRUE = np.array([-0.35, 0.0, 2e-4, -1e-4, 0.0])
SQUARES = (12, 9)
SQUARE_M = 0.1


@lru_cache(maxsize=2)
def _rays(ss: int) -> np.ndarray:
    """Camera-frame rays of ss x ss stratified, jittered sub-pixel samples of every pixel (the same for
    every view), through cv2.undistortPoints of the true camera."""
    off = (np.arange(ss) + 0.5) / ss - 0.5
    v, u = np.mgrid[0:H, 0:W].astype(float)
    jit = np.random.default_rng(0).uniform(-0.5 / ss, 0.5 / ss, (2, H, W, ss, ss))
    uu = (np.broadcast_to(u[..., None, None] + off[None, None, None, :], (H, W, ss, ss)) + jit[0]).ravel()
    vv = (np.broadcast_to(v[..., None, None] + off[None, None, :, None], (H, W, ss, ss)) + jit[1]).ravel()
    n = cv2.undistortPoints(np.stack([uu, vv], axis=1).reshape(-1, 1, 2), K_TRUE, DIST_TRUE).reshape(-1, 2)
    return np.column_stack([n, np.ones(len(n))])


def _image(R_cam_board: Rotation, t_cam_board: np.ndarray, ss: int = 3) -> np.ndarray:
    """The board (black/white squares on a white margin, dark background) imaged through the distorted
    camera: the sub-pixel rays (`_rays`) intersected with the board plane and shaded, averaged per
    pixel, then a Gaussian blur of 0.8 px."""
    R_bc = R_cam_board.inv()
    o = R_bc.apply(-t_cam_board)
    d = _rays(ss) @ R_bc.as_matrix().T
    s = -o[2] / d[:, 2]
    px = o[0] + s * d[:, 0]
    py = o[1] + s * d[:, 1]
    sx, sy = SQUARES
    ix = np.floor(px / SQUARE_M + sx / 2).astype(int)
    iy = np.floor(py / SQUARE_M + sy / 2).astype(int)
    margin = (np.abs(px) <= SQUARE_M * (sx / 2 + 0.5)) & (np.abs(py) <= SQUARE_M * (sy / 2 + 0.5))
    inside = (ix >= 0) & (ix < sx) & (iy >= 0) & (iy < sy)
    black = inside & ((ix + iy) % 2 == 0)
    val = np.where(margin & (s > 0), np.where(black, 15.0, 220.0), 5.0)
    img = val.reshape(H, W, ss * ss).mean(axis=2)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _views(rng, n=10):
    d0 = SQUARES[0] * SQUARE_M / (0.8 * W / FX)
    out = []
    while len(out) < n:
        R = Rotation.from_euler("xyz", [*rng.uniform(-35, 35, 2), rng.uniform(-10, 10)], degrees=True)
        t = np.array([*rng.uniform(-0.08, 0.08, 2) * d0, d0 * rng.uniform(0.95, 1.3)])
        outline = np.array([[x, y, 0.0] for x in (-1, 1) for y in (-1, 1)]) * 0.5 * SQUARE_M * np.array([13, 10, 0])
        X = R.apply(outline) + t
        uv = CameraModel(K_TRUE, DIST_TRUE, W, H).project_cam(X)
        if (uv[:, 0] > 5).all() and (uv[:, 0] < W - 6).all() and (uv[:, 1] > 5).all() and (uv[:, 1] < H - 6).all():
            out.append((R, t))
    return out


def _field_error_px(cam: CameraModel) -> float:
    """Largest pixel difference to the true camera over the field of view."""
    g = np.stack(np.meshgrid(np.linspace(-0.1, 0.1, 21), np.linspace(-0.066, 0.066, 15)), -1).reshape(-1, 2)
    X = np.column_stack([g, np.ones(len(g))])
    return float(np.abs(cam.project_cam(X) - CameraModel(K_TRUE, DIST_TRUE, W, H).project_cam(X)).max())


def test_corners_are_found_in_opencv_order():
    R, t = Rotation.from_euler("x", 10, degrees=True), np.array([0.0, 0.0, 6.5])
    img = _image(R, t)
    c = find_corners(img, (11, 8))
    assert c is not None and c.shape == (88, 2)
    exp = CameraModel(K_TRUE, DIST_TRUE, W, H).project_cam(R.apply(board_object_points((11, 8), SQUARE_M)) + t)
    err = np.minimum(np.abs(c - exp).max(), np.abs(c - exp[::-1]).max())  # either end may come first
    assert err < 0.3
    assert find_corners(np.zeros((H, W), np.uint8), (11, 8)) is None


def test_calibration_recovers_the_camera_from_synthetic_views():
    rng = np.random.default_rng(3)
    views = _views(rng, 8)
    images = [_image(R, t) for R, t in views]
    images.append(np.full((H, W), 5, np.uint8))  # a view without the board is skipped, not fatal
    cal = calibrate(images, (11, 8), SQUARE_M, CalibrationConfig())
    assert cal.n_used == 8 and cal.used[-1] is False
    assert cal.rms_px < 0.1
    assert abs(cal.K[0, 0] / FX - 1) < 3e-3 and abs(cal.K[1, 1] / FX - 1) < 3e-3
    # a narrow lens pins its principal point down poorly: within 3 sigma of calibrateCameraExtended's own
    assert abs(cal.K[0, 2] - CX) < 3 * cal.std[2] + 0.5 and abs(cal.K[1, 2] - CY) < 3 * cal.std[3] + 0.5
    assert abs(cal.dist[0] - DIST_TRUE[0]) < 0.05 and cal.dist[4] == 0.0  # k3 held at 0
    assert _field_error_px(cal.camera()) < 3 * max(cal.std[2:4]) + 1.0
    doc = cal.to_json()
    assert doc["n_used"] == 8 and len(doc["dist_k1_k2_p1_p2_k3"]) == 5 and abs(doc["hfov_deg"] - 12) < 0.05
    fixed = calibrate(images, (11, 8), SQUARE_M, CalibrationConfig(fix_principal_point=True))
    assert (fixed.K[0, 2], fixed.K[1, 2]) == (CX, CY) and fixed.std[2] == 0.0
    assert abs(fixed.K[0, 0] / FX - 1) < 3e-3 and fixed.rms_px < 0.1
    with pytest.raises(ValueError, match="found in only"):
        calibrate(images[-1:] * 3, (11, 8), SQUARE_M)


@pytest.mark.slow
def test_calibration_of_rendered_digicam_views():
    """The digicam engineer's rendered calibration views (Mitsuba, PSF, noise) calibrate to the
    configured camera (configuration read here only to grade)."""
    from hdtsim.core.seeds import stream
    from hdtsim.render.calibration import render_calibration_images
    from hdtsim.render.camera_model import CameraModel as RenderCamera
    from hdtsim.render.config import DigicamConfig

    dcfg = DigicamConfig.model_validate({"calibration": {"n_views": 10}})
    rc = RenderCamera.from_config(dcfg.camera)
    images, _ = render_calibration_images(rc, dcfg, stream(5, "digicam.calibration"), stream(5, "digicam.calibration.noise"))
    c = dcfg.calibration
    cal = calibrate(images, (c.squares_x - 1, c.squares_y - 1), c.square_m)
    assert cal.n_used >= 8 and cal.rms_px < 0.3
    assert abs(cal.K[0, 0] / rc.fx - 1) < 5e-3
    assert np.hypot(cal.K[0, 2] - rc.cx, cal.K[1, 2] - rc.cy) < 3 * np.hypot(*cal.std[2:4]) + 1.0


# ------------------------------------------------------------------ the camera's bench pose (joint solve)
def _bench_problem(seed: int, noise_px: float = 0.05, flip_every: int = 5):
    """Synthetic corners of 16 board views projected through a known 720 x 480, 12 deg camera whose
    principal point is off centre (cx - 4, cy + 6 px), with its surveyed board poses in the bench frame
    (0.5 mm, 0.05 mrad); every `flip_every`-th view's corners come in the 180 deg turned order."""
    from hdtsim.core.frames import Pose
    from hdtsim.pipeline.calibration import project_points

    w, h = 720, 480
    fx = (w / 2) / np.tan(np.radians(6.0))
    intr = np.array([fx, fx * 1.001, (w - 1) / 2 - 4, (h - 1) / 2 + 6, -0.3, 0.0, 2e-4, -1e-4, 0.0])
    obj = board_object_points((11, 8), SQUARE_M)
    T_bench_cam = Pose(Rotation.from_euler("xyz", [1.0, 2.0, 179.0], degrees=True), np.array([0.1, 0.2, 0.3]))
    rng = np.random.default_rng(seed)
    d0 = 1.2 / (0.8 * w / fx)
    views = []
    while len(views) < 16:
        R = Rotation.from_euler("xyz", [*rng.uniform(-40, 40, 2), rng.uniform(-10, 10)], degrees=True)
        t = np.array([*rng.uniform(-0.1, 0.1, 2) * d0, d0 * rng.uniform(0.9, 1.4)])
        uv = project_points(R.apply(obj) + t, intr)
        if (uv > 5).all() and (uv[:, 0] < w - 6).all() and (uv[:, 1] < h - 6).all():
            views.append(Pose(R, t))
    img = [project_points(v.apply(obj), intr) + rng.normal(0, noise_px, (len(obj), 2)) for v in views]
    img = [u[::-1] if i % flip_every == 2 else u for i, u in enumerate(img)]
    survey = []
    for v in views:
        T = T_bench_cam @ v
        survey.append(Pose(T.rotation * Rotation.from_rotvec(rng.normal(0, 5e-5, 3)), T.translation_m + rng.normal(0, 5e-4, 3)))
    return (w, h), intr, obj, T_bench_cam, img, survey


def _bench_rays(K, dist, R_bench_cam, px):
    n = cv2.undistortPoints(np.asarray(px, float).reshape(-1, 1, 2), K, dist).reshape(-1, 2)
    r = np.column_stack([n, np.ones(len(n))])
    return R_bench_cam.apply(r / np.linalg.norm(r, axis=1)[:, None])


def test_joint_bench_solve_points_central_rays_right_where_the_principal_point_is_off():
    from hdtsim.pipeline.calibration import initial_bench_pose, solve_bench_pose
    from hdtsim.core.frames import Pose

    (w, h), intr, obj, T_bc, img, survey = _bench_problem(9)
    op = [obj.astype(np.float32)] * len(img)
    ip = [u.astype(np.float32).reshape(-1, 1, 2) for u in img]
    rms, K0, d0, rv, tv = cv2.calibrateCamera(op, ip, (w, h), None, None, flags=cv2.CALIB_FIX_K3)[:5]
    K_true = np.array([[intr[0], 0, intr[2]], [0, intr[1], intr[3]], [0, 0, 1.0]])
    assert abs(K0[1, 2] - intr[3]) > 3.0  # the free calibration's cy is off by several px
    K, dist, std, det = solve_bench_pose(obj, img, K0, d0.ravel(), [r.ravel() for r in rv], [t.ravel() for t in tv],
                                         survey, (w, h), CalibrationConfig(), rms, 0.5, 0.05)
    assert det["used"].all() and list(np.nonzero(det["flipped"])[0]) == [2, 7, 12]
    assert det["rms"] < 0.1 and std[8] == 0.0 and dist[4] == 0.0
    g = np.stack(np.meshgrid(np.linspace(w / 2 - 60, w / 2 + 60, 5), np.linspace(h / 2 - 60, h / 2 + 60, 5)), -1).reshape(-1, 2)
    true = _bench_rays(K_true, intr[4:9], T_bc.rotation, g)

    def err_mrad(Kx, dx, R):
        return 1e3 * np.arccos(np.clip(np.sum(_bench_rays(Kx, dx, R, g) * true, axis=1), -1, 1)).max()

    assert err_mrad(K, dist, det["T"].rotation) < 0.05  # the joint solve: rotation absorbs the principal point
    # the independent approach (free intrinsics + even an exact theodolite rotation) is off by ~ dcy / fx
    assert err_mrad(K0, d0.ravel(), T_bc.rotation) > 0.5
    assert np.linalg.norm(det["T"].translation_m - T_bc.translation_m) < 0.01
    # step 1 alone on the exact extrinsics is exact, and a view whose survey is wrong is left out
    Tc = [Pose(Rotation.from_rotvec(r.ravel()), t.ravel()) for r, t in zip(rv, tv)]
    bad = list(survey)
    bad[4] = Pose(bad[4].rotation * Rotation.from_rotvec([0.02, 0, 0]), bad[4].translation_m)
    _, used, flipped, dis = initial_bench_pose(Tc, bad, 5.0)
    assert not used[4] and used.sum() == 15 and dis[4] > 15 and list(np.nonzero(flipped)[0]) == [2, 7, 12]


def test_calibrate_with_board_poses_and_config_options():
    """calibrate() on images with surveyed poses: the joint solution, its JSON, survey_priors off."""
    from hdtsim.core.frames import Pose

    rng = np.random.default_rng(3)
    views = _views(rng, 8)
    images = [_image(R, t) for R, t in views]
    T_bc = Pose(Rotation.from_euler("y", 90, degrees=True), np.array([0.0, 0.1, 0.0]))
    poses = [T_bc @ Pose(R, t) for R, t in views]
    cal = calibrate(images, (11, 8), SQUARE_M, CalibrationConfig(), board_poses=poses,
                    survey_sigma={"position_mm": 0.5, "orientation_mrad": 0.05})
    assert cal.bench is not None and cal.bench.used == (True,) * 8
    g = np.array([[W / 2, H / 2], [W / 2 - 40, H / 2 + 30]])
    true = _bench_rays(K_TRUE, DIST_TRUE, T_bc.rotation, g)
    def err(K, d, R):
        return np.arccos(np.clip(np.sum(_bench_rays(K, d, R, g) * true, 1), -1, 1)).max()

    z = cal.zhang
    e_free = err(np.array(z["K"]), np.array(z["dist_k1_k2_p1_p2_k3"]), T_bc.rotation)
    e = err(cal.K, cal.dist, cal.bench.T_bench_cam.rotation)
    print(f"bench rays: joint {e * 1e3:.3f} mrad, free + exact rotation {e_free * 1e3:.3f} mrad")
    assert e < 0.5e-3 and e < e_free  # 8 views at half resolution (fx 1712 px): 0.5 mrad is 0.9 px
    doc = cal.to_json()
    assert doc["bench"]["n_views"] == 8 and doc["zhang"]["rms_px"] > 0 and doc["solution"].startswith("joint")
    fixed = calibrate(images, (11, 8), SQUARE_M, CalibrationConfig(survey_priors=False), board_poses=poses)
    assert fixed.bench.board_correction_rms == (0.0, 0.0) and not fixed.bench.survey_priors
    assert calibrate(images, (11, 8), SQUARE_M).bench is None


def test_survey_board_poses_and_views_json_round_trip(tmp_path):
    from hdtsim.core.digicam_schema import CALIBRATION_DIR, DIGICAM_DIR, VIEWS_JSON
    from hdtsim.core.frames import Pose
    from hdtsim.core.rundir import RunDir, write_json_atomic
    from hdtsim.pipeline.io import read_calibration_board_poses
    from hdtsim.render.calibration import BoardView, exact_board_poses, survey_board_poses, views_document
    from hdtsim.render.config import CalibrationConfig as RenderCal

    cc = RenderCal()
    views = [BoardView(Rotation.from_euler("x", 10.0 * i, degrees=True), np.array([0.0, 0.1 * i, 7.0])) for i in range(400)]
    T_bc = Pose(Rotation.from_euler("z", 30, degrees=True), np.array([0.1, 0.2, 0.3]))
    exact = exact_board_poses(views, T_bc)
    meas = survey_board_poses(views, T_bc, cc, np.random.default_rng(0))
    dt = np.array([m.translation_m - e.translation_m for m, e in zip(meas, exact)])
    dr = np.array([(e.rotation.inv() * m.rotation).as_rotvec() for m, e in zip(meas, exact)])
    assert abs(dt.std() / 0.5e-3 - 1) < 0.1 and abs(dr.std() / 0.05e-3 - 1) < 0.1
    run = RunDir(tmp_path / "run").create()
    write_json_atomic(run.sensors / DIGICAM_DIR / CALIBRATION_DIR / VIEWS_JSON, views_document(meas[:3], cc))
    poses, sig = read_calibration_board_poses(run)
    assert list(poses) == ["00.png", "01.png", "02.png"] and sig["position_mm"] == 0.5
    assert np.allclose(poses["01.png"].translation_m, meas[1].translation_m)
    assert (poses["02.png"].rotation.inv() * meas[2].rotation).magnitude() < 1e-12


def test_joint_calibration_of_rendered_digicam_views():
    """Rendered calibration views (Mitsuba, PSF, noise) with their surveyed board poses: the bench-frame
    rays of the jointly solved camera point right to a few hundredths of a mrad across the field."""
    from hdtsim.core.frames import Pose
    from hdtsim.core.seeds import stream
    from hdtsim.render.calibration import render_calibration_images, survey_board_poses
    from hdtsim.render.camera_model import CameraModel as RenderCamera
    from hdtsim.render.config import DigicamConfig

    dcfg = DigicamConfig()
    rc = RenderCamera.from_config(dcfg.camera)
    images, views = render_calibration_images(rc, dcfg, stream(5, "digicam.calibration"), stream(5, "digicam.calibration.noise"))
    T_bc = Pose(Rotation.from_euler("xyz", [0.5, -1.0, 180.0], degrees=True), np.array([0.3, 0.5, 1.0]))
    survey = survey_board_poses(views, T_bc, dcfg.calibration, stream(5, "digicam.calibration_survey"))
    c = dcfg.calibration
    cal = calibrate(images, (c.squares_x - 1, c.squares_y - 1), c.square_m, board_poses=survey,
                    survey_sigma={"position_mm": c.survey_position_sigma_mm, "orientation_mrad": c.survey_orientation_sigma_mrad})
    assert cal.bench is not None and sum(cal.bench.used) >= 14
    K_true = np.array([[rc.fx, rc.skew, rc.cx], [0, rc.fy, rc.cy], [0, 0, 1.0]])
    z = cal.zhang

    def err(span_x, span_y):
        g = np.stack(np.meshgrid(np.linspace(rc.cx - span_x, rc.cx + span_x, 7),
                                 np.linspace(rc.cy - span_y, rc.cy + span_y, 5)), -1).reshape(-1, 2)
        true = _bench_rays(K_true, np.asarray(rc.dist, float), T_bc.rotation, g)
        e = np.arccos(np.clip(np.sum(_bench_rays(cal.K, cal.dist, cal.bench.T_bench_cam.rotation, g) * true, 1), -1, 1))
        e_free = np.arccos(np.clip(np.sum(_bench_rays(np.array(z["K"]), np.array(z["dist_k1_k2_p1_p2_k3"]),
                                                      T_bc.rotation, g) * true, 1), -1, 1))
        return e.max() * 1e3, e_free.max() * 1e3

    (c_j, c_f), (f_j, f_f) = err(60, 60), err(rc.cx - 60, rc.cy - 60)
    print(f"rendered: centre joint {c_j:.3f} / free + exact rotation {c_f:.3f} mrad; field {f_j:.3f} / {f_f:.3f} mrad; "
          f"cx, cy {cal.K[0, 2]:.2f} {cal.K[1, 2]:.2f} (free {z['K'][0][2]:.2f} {z['K'][1][2]:.2f}, true {rc.cx} {rc.cy})")
    assert c_j < 0.1 and f_j < 0.15 and c_f > 10 * c_j  # measured 0.086 / 0.114 mrad (hdt1b: 0.024 / 0.043)
