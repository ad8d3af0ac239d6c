"""Calibration imagery: a back-lit (self-luminous) checkerboard rendered at several poses through the
same lens, PSF, exposure and noise as the flight frames, and OpenCV's calibration of those views.

The board is a Mitsuba rectangle; the distorted camera rays (render.digicam's inverse lens model,
n x n sub-pixel rays per pixel) are cast at it with `scene.ray_intersect`, and the checker pattern is
evaluated at the hit points in the board frame (exact square edges, no texture filtering).
Board frame b: origin at the board centre, x right, y down, z = 0 the board face (the camera sees
it from -z). Object points are the inner corners, in OpenCV's row-major order.

The fixture's pose in the bench frame is surveyed for every view (the paper's alignment procedure:
"position and attitude of the camera in the optical bench coordinate frame" come out of the same
calibration): `survey_board_poses` composes the exact T_bench_board = T_bench_cam ∘ T_cam_board and
adds the survey's errors; `views_document` is sensors/digicam/calibration/views.json.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit
from scipy.spatial.transform import Rotation

from hdtsim.core.digicam_schema import VIEWS_FORMAT
from hdtsim.core.frames import Pose
from hdtsim.render import exposure as ex
from hdtsim.render.camera_model import CameraModel, RayGrid
from hdtsim.render.variant import mitsuba


@dataclass(frozen=True)
class BoardView:
    R_cam_board: Rotation
    t_cam_board_m: np.ndarray


def board_geometry(cal_cfg) -> dict:
    return {"pattern": "checkerboard", "squares_x": cal_cfg.squares_x, "squares_y": cal_cfg.squares_y,
            "square_m": cal_cfg.square_m, "inner_corners": [cal_cfg.squares_x - 1, cal_cfg.squares_y - 1],
            "frame": "origin at the board centre, x right, y down, z into the board"}


def board_points(cal_cfg) -> np.ndarray:
    """Inner corners (N, 3) in the board frame, row-major (x fastest), as findChessboardCorners orders them."""
    nx, ny, s = cal_cfg.squares_x - 1, cal_cfg.squares_y - 1, cal_cfg.square_m
    gx, gy = np.meshgrid((np.arange(nx) - (nx - 1) / 2) * s, (np.arange(ny) - (ny - 1) / 2) * s, indexing="xy")
    return np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)


def board_distance_m(cam: CameraModel, cal_cfg) -> float:
    if cal_cfg.distance_m > 0:
        return cal_cfg.distance_m
    width = cal_cfg.squares_x * cal_cfg.square_m
    return width / (0.8 * cam.width_px / cam.fx)


def calibration_views(cam: CameraModel, cal_cfg, rng: np.random.Generator) -> list[BoardView]:
    """Board poses that keep the whole board in view: tilts up to max_tilt_deg, a little roll,
    distances 0.9-1.4 times the filling distance, the centre shifted about the image."""
    d0 = board_distance_m(cam, cal_cfg)
    s = cal_cfg.square_m
    outline = np.array([[x, y, 0.0] for x in (-1, 1) for y in (-1, 1)]) * 0.5 * s * \
        np.array([cal_cfg.squares_x + 1, cal_cfg.squares_y + 1, 0])
    views: list[BoardView] = []
    tilt = cal_cfg.max_tilt_deg
    for _ in range(200 * max(1, cal_cfg.n_views)):
        if len(views) >= cal_cfg.n_views:
            break
        ax, ay = rng.uniform(-tilt, tilt, 2)
        roll = rng.uniform(-10, 10)
        R = Rotation.from_euler("xyz", [ax, ay, roll], degrees=True)
        d = d0 * rng.uniform(0.9, 1.4)
        off = rng.uniform(-0.12, 0.12, 2) * d * np.array([cam.width_px / cam.fx, cam.height_px / cam.fy])
        t = np.array([off[0], off[1], d])
        uv, front = cam.project_camera(R.apply(outline) + t)
        if front.all() and cam.in_image(uv, margin_px=4.0).all():
            views.append(BoardView(R, t))
    return views


def exact_board_poses(views: list[BoardView], T_bench_cam: Pose) -> list[Pose]:
    """T_bench_board = T_bench_cam ∘ T_cam_board per view (the exact camera mounting)."""
    return [T_bench_cam @ Pose(v.R_cam_board, np.asarray(v.t_cam_board_m, float)) for v in views]


def survey_board_poses(views: list[BoardView], T_bench_cam: Pose, cal_cfg, rng: np.random.Generator) -> list[Pose]:
    """The surveyed board poses in the bench frame: the exact pose with a small rotation
    N(0, survey_orientation_sigma) per axis applied in the board frame and a position error
    N(0, survey_position_sigma) per bench axis, independent per view. Draw order per view: rotation, position.
    rng: the "digicam.calibration_survey" stream."""
    sr = cal_cfg.survey_orientation_sigma_mrad * 1e-3
    sp = cal_cfg.survey_position_sigma_mm * 1e-3
    out = []
    for T in exact_board_poses(views, T_bench_cam):
        dr = rng.normal(0.0, 1.0, 3) * sr
        dt = rng.normal(0.0, 1.0, 3) * sp
        out.append(Pose(T.rotation * Rotation.from_rotvec(dr), np.asarray(T.translation_m, float) + dt))
    return out


def views_document(measured: list[Pose], cal_cfg, files: list[str] | None = None) -> dict:
    """sensors/digicam/calibration/views.json: per view its file and the surveyed T_bench_board."""
    files = files or [f"{i:02d}.png" for i in range(len(measured))]
    return {"format": VIEWS_FORMAT,
            "frame": "T_bench_board: p_bench = R p_board + t (quaternion qx qy qz qw, scalar last); board frame as "
                     "board.json (origin at the board centre, x right, y down, z into the board)",
            "survey_sigma": {"position_mm": float(cal_cfg.survey_position_sigma_mm),
                             "orientation_mrad": float(cal_cfg.survey_orientation_sigma_mrad),
                             "note": "one-sigma per axis, independent per view; the orientation error is a small "
                                     "rotation in the board frame"},
            "views": [{"file": f, "q_bench_board": [float(c) for c in T.rotation.as_quat()],
                       "t_bench_board_m": [float(c) for c in np.asarray(T.translation_m, float)]}
                      for f, T in zip(files, measured)]}


@njit(cache=True)
def _pixel_means(samples: np.ndarray, S: int) -> np.ndarray:
    """Per pixel the mean (float64) of its S consecutive float32 samples: the sum in sample order,
    then / S, as np.asarray(samples, float64).reshape(-1, S).mean(axis=1) computes it for S < 8
    (bit-identical; from 8 terms on numpy sums pairwise)."""
    n = samples.size // S
    out = np.empty(n)
    for i in range(n):
        acc = np.float64(samples[i * S])
        for k in range(1, S):
            acc += np.float64(samples[i * S + k])
        out[i] = acc / S
    return out


def _board_scene(cal_cfg):
    mi = mitsuba()
    hw = 0.5 * cal_cfg.square_m * (cal_cfg.squares_x + 1)
    hh = 0.5 * cal_cfg.square_m * (cal_cfg.squares_y + 1)
    return mi.load_dict({"type": "scene", "board": {
        "type": "rectangle", "to_world": mi.ScalarTransform4f().scale([hw, hh, 1.0]),
        "bsdf": {"type": "diffuse"}}})


def render_board_radiance(cam: CameraModel, cal_cfg, view: BoardView, samples_axis: int, scene=None,
                          grid: RayGrid | None = None, cull: bool = True) -> np.ndarray:
    """Mean radiance per pixel (H x W float32) of the board seen from the camera at the origin.
    The scene holds the board at the origin (board frame); the rays are moved into it. One Dr.Jit
    wavefront: the n x n sub-pixel rays of every pixel are generated, cast and shaded (the checker at
    the exact hit point) in the kernel; only the radiance comes back. `cull`: cast only the pixels
    that can see the board (`board_pixels`; the others are 0, as their rays would give), else all."""
    mi = mitsuba()
    import drjit as dr

    scene = scene if scene is not None else _board_scene(cal_cfg)
    W, H = cam.width_px, cam.height_px
    grid = grid if grid is not None else RayGrid(cam)
    n = int(samples_axis)
    S = n * n
    R_bc = view.R_cam_board.inv().as_matrix()
    o_board = -R_bc @ np.asarray(view.t_cam_board_m, float)
    # only the pixels that can see the board are cast (about half of a view): the others' rays all
    # miss it and their mean radiance is exactly 0, as a cast would give
    if cull:
        mask = board_outline_pixels(cam, R_bc, o_board, cal_cfg)
        kept = np.flatnonzero(board_pixels(grid, R_bc, o_board, cal_cfg, W, H) if mask is None else mask)
    else:
        kept = np.arange(W * H)
    if not len(kept):  # no pixel sees the board: every ray would miss it
        return np.zeros((H, W), np.float32)
    N = len(kept) * S
    idx = dr.arange(mi.UInt32, N)
    kp = idx // S
    sub = idx - kp * S
    pix = dr.gather(mi.UInt32, mi.UInt32(kept.astype(np.uint32)), kp)
    sv = sub // n
    su = sub - sv * n
    du = (mi.Float(su) + 0.5) / n - 0.5
    dv = (mi.Float(sv) + 0.5) / n - 0.5
    g = grid.drjit_arrays()
    x = dr.gather(mi.Float, g[0], pix) + dr.gather(mi.Float, g[2], pix) * du + dr.gather(mi.Float, g[4], pix) * dv
    y = dr.gather(mi.Float, g[1], pix) + dr.gather(mi.Float, g[3], pix) * du + dr.gather(mi.Float, g[5], pix) * dv
    r = [dr.opaque(mi.Float, float(R_bc[a, c])) for a in range(3) for c in range(3)]
    d = dr.normalize(mi.Vector3f(r[0] * x + r[1] * y + r[2], r[3] * x + r[4] * y + r[5], r[6] * x + r[7] * y + r[8]))
    o = mi.Point3f(*[dr.opaque(mi.Float, float(c)) for c in o_board])
    pi = scene.ray_intersect_preliminary(mi.Ray3f(o, d), coherent=True)  # a pixel grid: coherent rays
    valid = mi.Bool(pi.is_valid())
    t = dr.select(valid, pi.t, 0.0)
    s = cal_cfg.square_m
    ix = mi.Int32(dr.floor((o.x + t * d.x) / s + cal_cfg.squares_x / 2))
    iy = mi.Int32(dr.floor((o.y + t * d.y) / s + cal_cfg.squares_y / 2))
    inside = (ix >= 0) & (ix < cal_cfg.squares_x) & (iy >= 0) & (iy < cal_cfg.squares_y)
    black = inside & (((ix + iy) & 1) == 0)
    L = dr.select(valid, dr.select(black, cal_cfg.black_radiance_w_per_m2_sr, cal_cfg.white_radiance_w_per_m2_sr), 0.0)
    L = np.asarray(L) if N else np.zeros(0, np.float32)
    if S < 8:  # numpy sums fewer than 8 terms in order (pairwise from 8 on)
        Lk = _pixel_means(np.ascontiguousarray(L, np.float32), S)
    else:
        Lk = np.asarray(L, dtype=np.float64).reshape(len(kept), S).mean(axis=1)
    Lp = np.zeros(H * W)
    Lp[kept] = Lk
    return Lp.reshape(H, W).astype(np.float32)


def board_pixels(grid: RayGrid, R_bc: np.ndarray, o_board: np.ndarray, cal_cfg, W: int, H: int) -> np.ndarray:
    """(H, W) bool: the pixels whose sub-pixel rays may meet the board's rectangle. The centre ray of
    every pixel (float64) is intersected with the board plane; a pixel is kept where that point lies
    within the rectangle grown by 1 %, and the mask is then grown by 2 pixels (a sub-pixel ray is
    within 0.71 px of its pixel's centre), so no pixel any of whose rays meets the board is dropped."""
    x, y = grid.xy0[:, 0], grid.xy0[:, 1]
    dx, dy, dz = (R_bc[i, 0] * x + R_bc[i, 1] * y + R_bc[i, 2] for i in range(3))  # centre rays, board frame
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o_board[2] / dz
    px = o_board[0] + t * dx
    py = o_board[1] + t * dy
    hw = 0.5 * cal_cfg.square_m * (cal_cfg.squares_x + 1) * 1.01
    hh = 0.5 * cal_cfg.square_m * (cal_cfg.squares_y + 1) * 1.01
    hit = (t > 0) & (np.abs(px) <= hw) & (np.abs(py) <= hh)
    mask = hit.reshape(H, W).astype(np.uint8)
    return cv2.dilate(mask, np.ones((5, 5), np.uint8)).astype(bool)


OUTLINE_SAMPLES = 64  # points a board edge for the outline mask


def board_outline_pixels(cam: CameraModel, R_bc: np.ndarray, o_board: np.ndarray, cal_cfg) -> np.ndarray | None:
    """(H, W) bool: a superset of board_pixels' mask at a fraction of its cost. The outline of the
    board's rectangle grown by 1 % (OUTLINE_SAMPLES points an edge) is projected through the lens
    (the forward model, whose exact inverse board_pixels casts) and filled: the pixels whose centre
    ray meets the grown rectangle are those inside the projected outline; the chords between outline
    points stray from the curved image of an edge by < 0.01 px, and the mask is grown by 3 pixels,
    one more than board_pixels' 2 (rasterisation and chords), so it keeps every pixel board_pixels
    keeps (test) plus a ring about one pixel wide. None where the outline does not lie wholly in front of the
    camera within the radius out to which the distortion is checked monotonic (CameraConfig: 1.2 x
    the image corner's): use board_pixels there."""
    W, H = cam.width_px, cam.height_px
    hw = 0.5 * cal_cfg.square_m * (cal_cfg.squares_x + 1) * 1.01
    hh = 0.5 * cal_cfg.square_m * (cal_cfg.squares_y + 1) * 1.01
    s = np.linspace(-1.0, 1.0, OUTLINE_SAMPLES, endpoint=False)
    x = np.concatenate([s * hw, np.full_like(s, hw), -s * hw, np.full_like(s, -hw)])
    y = np.concatenate([np.full_like(s, -hh), s * hh, np.full_like(s, hh), -s * hh])
    R_cb = np.asarray(R_bc, float).T
    p_cam = np.stack([x, y, np.zeros_like(x)], axis=1) @ R_cb.T - R_cb @ np.asarray(o_board, float)
    z = p_cam[:, 2]
    if not (z > 1e-6 * np.linalg.norm(p_cam, axis=1)).all():
        return None
    r = np.hypot(p_cam[:, 0] / z, p_cam[:, 1] / z)
    r_corner = np.hypot((W / 2 + 1) / cam.fx, (H / 2 + 1) / cam.fy)
    if r.max() > 1.2 * r_corner:
        return None
    uv, _ = cam.project_camera(p_cam)
    mask = np.zeros((H, W), np.uint8)
    pts = np.round(uv * 16).astype(np.int32).reshape(1, -1, 2)  # 4 fractional bits (shift=4)
    cv2.fillPoly(mask, pts, 1, lineType=cv2.LINE_8, shift=4)
    return cv2.dilate(mask, np.ones((7, 7), np.uint8)).astype(bool)


def render_calibration_images(cam: CameraModel, dcfg, seed_rng_views: np.random.Generator,
                              noise_rng: np.random.Generator, grid: RayGrid | None = None, cache: bool = True
                              ) -> tuple[list[np.ndarray], list[BoardView]]:
    """8-bit calibration frames (and their board poses) for a render.config.DigicamConfig. With
    `cache`, the views' noise-free radiance comes from render.digicam_cache when the same camera,
    board and poses were rendered before (the same bytes: only the noise is drawn per run)."""
    from hdtsim.render import digicam_cache

    cal = dcfg.calibration
    views = calibration_views(cam, cal, seed_rng_views)
    shape = (len(views), cam.height_px, cam.width_px)
    key = digicam_cache.radiance_key(cam, cal, views) if cache and views else None
    radiance = digicam_cache.load(key, shape) if key else None
    if radiance is None:
        scene = _board_scene(cal)
        grid = grid if grid is not None else RayGrid(cam)
        radiance = np.zeros(shape, np.float32)
        for i, view in enumerate(views):
            radiance[i] = render_board_radiance(cam, cal, view, cal.samples_axis, scene, grid)
        if key:
            digicam_cache.store(key, radiance)
    images = []
    for L in radiance:
        e = ex.expected_electrons(L, cam, dcfg.exposure, dcfg.psf)
        images.append(ex.digitize(e, dcfg.exposure, noise_rng))
    return images, views


def find_corners(image_u8: np.ndarray, cal_cfg) -> np.ndarray | None:
    pattern = (cal_cfg.squares_x - 1, cal_cfg.squares_y - 1)
    ok, corners = cv2.findChessboardCorners(image_u8, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    corners = cv2.cornerSubPix(image_u8, corners, (5, 5), (-1, -1), crit)
    return corners.reshape(-1, 2)


def calibrate(images: list[np.ndarray], cal_cfg, flags: int = cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3) -> dict:
    """OpenCV's calibrateCamera on the views whose corners are found: K, dist (k1 k2 p1 p2 k3), rms.
    The default model is the paper's: focal lengths, principal point, k1 radial and p1, p2 tangential
    (k2 and k3 are fixed at 0: a 12 degree lens cannot separate them from k1)."""
    obj = board_points(cal_cfg).astype(np.float32)
    obj_pts, img_pts = [], []
    for img in images:
        c = find_corners(img, cal_cfg)
        if c is not None:
            obj_pts.append(obj)
            img_pts.append(c.astype(np.float32))
    if len(obj_pts) < 3:
        raise ValueError(f"corners found in only {len(obj_pts)} calibration views")
    h, w = images[0].shape[:2]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj_pts, img_pts, (w, h), None, None, flags=flags)
    return {"K": K, "dist": dist.ravel(), "rms_px": float(rms), "n_views": len(obj_pts)}
