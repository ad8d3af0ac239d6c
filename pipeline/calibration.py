"""Camera calibration from the chessboard views (paper: "A standard calibration procedure is then
employed to determine the mapping between image pixels and 3D rays").

Per view: `cv2.findChessboardCorners` (adaptive threshold, normalised image), refined with
`cv2.cornerSubPix`; then `cv2.calibrateCamera` (Zhang's method, "A flexible new technique for camera
calibration", 2000, with Brown's distortion model) over the views whose corners were all found.
The model is OpenCV's: K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dist = (k1, k2, p1, p2, k3).
With `fix_k3` (default) k3 stays 0: a 12 deg lens's image corner is at r ~ 0.13, where k3 r^6 is
below 1e-5 and cannot be separated from k1 and k2.

Object points: the inner corners of the board in its own frame (origin at the board centre, x right,
y down), row-major with x fastest — the order findChessboardCorners returns. For a centred grid the
only other order it can return (the board turned by 180 degrees) is the same grid rotated about z,
a valid board pose, so the calibration does not depend on which it picks.
The attitude stage uses what this recovers, never the simulator's configuration.

A narrow lens determines its principal point poorly (it trades against the board poses): with the
digicam's 16 views of a 12 deg camera the one-sigma of (cx, cy) is several pixels (from
`cv2.calibrateCameraExtended`), and a principal point off by d px tilts the camera's rays by about
d / fx rad. The paper's procedure "solves for camera internal parameters ... as well as position and
attitude of the camera in the optical bench coordinate frame", so the rotation absorbs the principal
point's error and the bench-frame rays come out right. `solve_bench_pose` does that from the views'
surveyed board poses T_bench_board_i (calibration/views.json):

1. per view, T_bench_cam_i = T_bench_board_i ∘ T_cam_board_i^-1 with OpenCV's extrinsics (for each view
   the board order findChessboardCorners picked, or the 180 deg turned one, whichever agrees with the
   other views); the rotations averaged on SO(3) (chordal mean), the translations averaged;
2. one least-squares problem (`scipy.optimize.least_squares`, Levenberg-Marquardt) on the
   reprojection error of every corner of every view with T_cam_board_i = T_bench_cam^-1 ∘ T_bench_board_i:
   parameters fx, fy, cx, cy, k1, k2, p1, p2 (k3 with fix_k3 false; the fix_* options hold theirs) and
   the 6-DOF T_bench_cam; with `survey_priors` each board pose is a parameter too, with a Gaussian prior
   at its survey with the survey's sigmas. Corner residuals are weighted by 1 / corner_sigma_px.

The result's K and dist are the joint solve's (they belong with its rotation); the free calibration's
are kept in `zhang`. The one-sigma values come from the joint solve's Jacobian, scaled by its
reduced chi-square.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.core.lens import distort
from hdtsim.pipeline.attitude import CameraModel
from hdtsim.pipeline.config import CalibrationConfig


@dataclass(frozen=True)
class BenchPose:
    """The camera's pose in the bench frame from the calibration views (joint solve)."""

    T_bench_cam: Pose
    T_bench_cam_initial: Pose  # the average of the per-view estimates (step 1)
    sigma_rotation_mrad: tuple[float, float, float]  # one-sigma of a small rotation in the camera frame
    sigma_position_mm: tuple[float, float, float]  # in the bench frame
    rms_px: float  # RMS reprojection error (point distance) of the joint solve
    used: tuple[bool, ...]  # per view offered: in the joint solve
    flipped: tuple[bool, ...]  # per view offered: the board order was the 180 deg turned one
    view_disagreement_mrad: tuple[float, ...]  # per view offered: its step-1 rotation to the average (NaN: none)
    survey_position_sigma_mm: float
    survey_orientation_sigma_mrad: float
    survey_priors: bool
    corner_sigma_px: float
    board_correction_rms: tuple[float, float]  # (mm, mrad) RMS of the solved board-pose corrections to their survey
    nfev: int
    status: str

    def to_json(self) -> dict:
        def pose(T: Pose) -> dict:
            return {"q_bench_cam": [float(c) for c in T.rotation.as_quat()],
                    "t_bench_cam_m": [float(c) for c in np.asarray(T.translation_m, float)]}
        return {"frame": "T_bench_cam: p_bench = R p_cam + t (quaternion qx qy qz qw, scalar last); camera frame "
                         "OpenCV (x right, y down, z forward)",
                **pose(self.T_bench_cam), "initial": pose(self.T_bench_cam_initial),
                "sigma_rotation_cam_mrad": list(self.sigma_rotation_mrad),
                "sigma_position_bench_mm": list(self.sigma_position_mm),
                "rms_px": float(self.rms_px), "n_views": int(sum(self.used)),
                "used": list(self.used), "flipped": list(self.flipped),
                "view_disagreement_mrad": [float(v) for v in self.view_disagreement_mrad],
                "survey_sigma": {"position_mm": self.survey_position_sigma_mm,
                                 "orientation_mrad": self.survey_orientation_sigma_mrad},
                "survey_priors": bool(self.survey_priors), "corner_sigma_px": float(self.corner_sigma_px),
                "board_correction_rms_mm_mrad": list(self.board_correction_rms),
                "nfev": int(self.nfev), "status": self.status}


@dataclass(frozen=True)
class Calibration:
    K: np.ndarray  # (3, 3)
    dist: np.ndarray  # (5,) k1, k2, p1, p2, k3
    rms_px: float  # cv2.calibrateCamera's overall RMS reprojection error
    width: int
    height: int
    pattern_size: tuple[int, int]  # inner corners (columns, rows)
    square_m: float
    views: tuple[str, ...]  # names of all views offered
    used: tuple[bool, ...]  # corners found (and used) per view
    view_rms_px: tuple[float, ...]  # per used view
    flags: int
    # one-sigma of (fx, fy, cx, cy, k1, k2, p1, p2, k3): the joint solve's where there is one, else
    # calibrateCameraExtended's (0 where held fixed)
    std: tuple[float, ...] = ()
    bench: BenchPose | None = None  # the camera's bench pose from the surveyed views (None: no survey)
    zhang: dict | None = None  # the free calibration (cv2.calibrateCameraExtended): K, dist, rms_px, std

    @property
    def n_used(self) -> int:
        return int(sum(self.used))

    def camera(self) -> CameraModel:
        return CameraModel(self.K, self.dist, self.width, self.height)

    def to_json(self) -> dict:
        return {
            "model": "OpenCV pinhole + Brown distortion: K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "
                     "dist = (k1, k2, p1, p2, k3); pixel centres at integer coordinates",
            "K": self.K.tolist(), "fx_px": float(self.K[0, 0]), "fy_px": float(self.K[1, 1]),
            "cx_px": float(self.K[0, 2]), "cy_px": float(self.K[1, 2]),
            "dist_k1_k2_p1_p2_k3": [float(v) for v in self.dist],
            "rms_px": float(self.rms_px), "width_px": int(self.width), "height_px": int(self.height),
            "pattern_inner_corners": list(self.pattern_size), "square_m": float(self.square_m),
            "n_views": len(self.views), "n_used": self.n_used,
            "views": [{"file": v, "used": bool(u)} for v, u in zip(self.views, self.used)],
            "view_rms_px": [float(v) for v in self.view_rms_px],
            "sigma_fx_fy_cx_cy_px": [float(v) for v in self.std[:4]],
            "sigma_k1_k2_p1_p2_k3": [float(v) for v in self.std[4:9]],
            "hfov_deg": float(np.degrees(2 * np.arctan2(self.width / 2, self.K[0, 0]))),
            "solution": "joint (intrinsics and T_bench_cam from the surveyed views)" if self.bench is not None
                        else "free (cv2.calibrateCameraExtended)",
            "bench": self.bench.to_json() if self.bench is not None else None,
            "zhang": self.zhang,
        }


def board_object_points(pattern_size: tuple[int, int], square_m: float) -> np.ndarray:
    """(N, 3) inner corners in the board frame, centred, row-major with x fastest."""
    nx, ny = pattern_size
    gx, gy = np.meshgrid((np.arange(nx) - (nx - 1) / 2) * square_m, (np.arange(ny) - (ny - 1) / 2) * square_m,
                         indexing="xy")
    return np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)


def find_corners(image: np.ndarray, pattern_size: tuple[int, int], window_px: int = 5) -> np.ndarray | None:
    """Sub-pixel inner corners (N, 2) of one 8-bit view, or None when the board is not found whole."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    img = np.ascontiguousarray(img, np.uint8)
    ok, corners = cv2.findChessboardCorners(img, tuple(int(v) for v in pattern_size),
                                            flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    corners = cv2.cornerSubPix(img, corners, (window_px, window_px), (-1, -1), crit)
    return corners.reshape(-1, 2).astype(float)


def calibrate(images: Sequence[np.ndarray], pattern_size: tuple[int, int], square_m: float,
              cfg: CalibrationConfig = CalibrationConfig(), names: Sequence[str] | None = None,
              board_poses: Sequence[Pose | None] | None = None, survey_sigma: dict | None = None) -> Calibration:
    """Calibrate from chessboard views; raises ValueError when fewer than `min_views` boards are found.
    With `board_poses` (per image its surveyed T_bench_board, or None) the intrinsics and the camera's
    bench pose are solved together (`solve_bench_pose`); survey_sigma: {"position_mm", "orientation_mrad"}
    (views.json's; the config's survey_* override)."""
    names = tuple(names) if names is not None else tuple(f"{i:02d}" for i in range(len(images)))
    if not images:
        raise ValueError("no calibration views")
    obj = board_object_points(pattern_size, square_m).astype(np.float32)
    obj_pts, img_pts, used = [], [], []
    for img in images:
        c = find_corners(img, pattern_size)
        used.append(c is not None)
        if c is not None:
            obj_pts.append(obj)
            img_pts.append(c.astype(np.float32).reshape(-1, 1, 2))
    if len(obj_pts) < cfg.min_views:
        raise ValueError(f"chessboard {pattern_size[0]}x{pattern_size[1]} found in only {len(obj_pts)} of "
                         f"{len(images)} calibration views (min_views {cfg.min_views})")
    flags = cv2.CALIB_FIX_K3 if cfg.fix_k3 else 0
    if cfg.zero_tangent:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    h, w = np.asarray(images[0]).shape[:2]
    K0 = None
    if cfg.fix_aspect_ratio or cfg.fix_principal_point:
        # constraints on K need a starting K: a free calibration's, with the constrained entries set
        _, K0, _, _, _ = cv2.calibrateCamera(obj_pts, img_pts, (w, h), None, None, flags=flags)
        if cfg.fix_aspect_ratio:
            K0[1, 1] = K0[0, 0]
            flags |= cv2.CALIB_FIX_ASPECT_RATIO
        if cfg.fix_principal_point:
            K0[0, 2], K0[1, 2] = (w - 1) / 2.0, (h - 1) / 2.0
            flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    rms, K, dist, rvecs, tvecs, std_intr, _, _ = cv2.calibrateCameraExtended(obj_pts, img_pts, (w, h), K0, None,
                                                                            flags=flags)
    std_intr = np.asarray(std_intr, float).ravel()
    view_rms = []
    for o, p, rv, tv in zip(obj_pts, img_pts, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, rv, tv, K, dist)
        view_rms.append(float(np.sqrt(np.mean(np.sum((proj - p) ** 2, axis=2)))))
    d = np.zeros(5)
    dd = np.asarray(dist, float).ravel()[:5]
    d[: len(dd)] = dd
    K = np.asarray(K, float)
    std9 = tuple(float(v) for v in std_intr[:9])
    zhang = {"K": K.tolist(), "dist_k1_k2_p1_p2_k3": [float(v) for v in d], "rms_px": float(rms),
             "sigma_fx_fy_cx_cy_px": list(std9[:4]), "sigma_k1_k2_p1_p2_k3": list(std9[4:9])}
    bench = None
    if board_poses is not None:
        bp = list(board_poses)
        if len(bp) != len(images):
            raise ValueError(f"{len(bp)} board poses for {len(images)} calibration views")
        idx = [i for i, u in enumerate(used) if u]
        sig = dict(survey_sigma or {})
        sp = cfg.survey_position_sigma_mm if cfg.survey_position_sigma_mm is not None else float(sig.get("position_mm", 0.5))
        sr = cfg.survey_orientation_sigma_mrad if cfg.survey_orientation_sigma_mrad is not None \
            else float(sig.get("orientation_mrad", 0.05))
        if sum(bp[i] is not None for i in idx) >= cfg.min_views:
            K, d, std_j, bench_u = solve_bench_pose(
                obj.astype(float), [np.asarray(p, float).reshape(-1, 2) for p in img_pts], K, d,
                [np.asarray(r, float).ravel() for r in rvecs], [np.asarray(t, float).ravel() for t in tvecs],
                [bp[i] for i in idx], (w, h), cfg, float(rms), sp, sr)
            std9 = std_j
            # per offered view
            def spread(a, fill):
                out = [fill] * len(images)
                for j, i in enumerate(idx):
                    out[i] = a[j]
                return tuple(out)
            bench = BenchPose(bench_u["T"], bench_u["T0"], bench_u["sig_rot"], bench_u["sig_pos"], bench_u["rms"],
                              spread(bench_u["used"], False), spread(bench_u["flipped"], False),
                              spread(bench_u["disagree"], float("nan")), float(sp), float(sr), bool(cfg.survey_priors),
                              bench_u["corner_sigma"], bench_u["corr_rms"], bench_u["nfev"], bench_u["status"])
            view_rms = list(bench_u["view_rms"])
    return Calibration(K, d, float(rms if bench is None else bench.rms_px), int(w), int(h),
                       (int(pattern_size[0]), int(pattern_size[1])), float(square_m), names, tuple(used),
                       tuple(view_rms), int(flags), tuple(std9), bench, zhang)


# ------------------------------------------------------------------------------ joint bench solve
_Z180 = Rotation.from_rotvec([0.0, 0.0, np.pi])


def project_points(X_cam: np.ndarray, intr: np.ndarray) -> np.ndarray:
    """(..., 3) camera-frame points -> (..., 2) pixels; intr = (fx, fy, cx, cy, k1, k2, p1, p2, k3)
    (OpenCV's model, as pipeline.attitude.CameraModel.project_cam)."""
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = intr
    x = X_cam[..., 0] / X_cam[..., 2]
    y = X_cam[..., 1] / X_cam[..., 2]
    xd, yd = distort(x, y, (k1, k2, p1, p2, k3))
    return np.stack([fx * xd + cx, fy * yd + cy], axis=-1)


def initial_bench_pose(T_cam_board: Sequence[Pose], T_bench_board: Sequence[Pose], max_disagreement_mrad: float
                       ) -> tuple[Pose, np.ndarray, np.ndarray, np.ndarray]:
    """Step 1: T_bench_cam_i = T_bench_board_i ∘ T_cam_board_i^-1 for each view, with the board taken in
    the order it was detected or turned by 180 deg about its normal (findChessboardCorners may return
    either for a centred grid; the right one makes the views agree). The candidate with the most
    candidates of other views within `max_disagreement_mrad` sets the cluster; its members are averaged
    (rotation: chordal mean on SO(3); translation: mean). Returns (T_bench_cam, used, flipped,
    disagreement_mrad) per view."""
    n = len(T_cam_board)
    cands = []  # (view, flipped, Pose)
    for i, (Tc, Tb) in enumerate(zip(T_cam_board, T_bench_board)):
        for flip in (False, True):
            Tcb = Tc if not flip else Pose(Tc.rotation * _Z180, Tc.translation_m)
            cands.append((i, flip, Tb @ Tcb.inverse()))
    R = Rotation.concatenate([c[2].rotation for c in cands])
    tol = max_disagreement_mrad * 1e-3
    best, best_n = 0, -1
    for k, (_, _, T) in enumerate(cands):
        ang = (T.rotation.inv() * R).magnitude()
        views_near = {cands[j][0] for j in np.nonzero(ang < tol)[0]}
        if len(views_near) > best_n:
            best, best_n = k, len(views_near)
    ref = cands[best][2].rotation
    used = np.zeros(n, bool)
    flipped = np.zeros(n, bool)
    dis = np.full(n, np.nan)
    chosen: list[Pose] = [None] * n  # type: ignore[list-item]
    for i in range(n):
        a, b = cands[2 * i][2], cands[2 * i + 1][2]
        da, db = (ref.inv() * a.rotation).magnitude(), (ref.inv() * b.rotation).magnitude()
        flipped[i] = db < da
        chosen[i] = b if flipped[i] else a
        used[i] = min(da, db) < tol
    if used.sum() == 0:
        raise ValueError("no calibration view's surveyed board pose agrees with the others")
    for _ in range(2):  # average, then re-measure each view against the average
        Rm = Rotation.concatenate([chosen[i].rotation for i in np.nonzero(used)[0]]).mean()
        for i in range(n):
            dis[i] = (Rm.inv() * chosen[i].rotation).magnitude() * 1e3
        used = dis < max_disagreement_mrad
    t = np.mean([chosen[i].translation_m for i in np.nonzero(used)[0]], axis=0)
    return Pose(Rm, t), used, flipped, dis


def solve_bench_pose(obj: np.ndarray, img_pts: Sequence[np.ndarray], K: np.ndarray, dist: np.ndarray,
                     rvecs: Sequence[np.ndarray], tvecs: Sequence[np.ndarray], T_bench_board: Sequence[Pose | None],
                     size: tuple[int, int], cfg: CalibrationConfig, rms_zhang_px: float,
                     survey_position_sigma_mm: float, survey_orientation_sigma_mrad: float):
    """The paper's calibration: intrinsics and T_bench_cam from the views' corners (img_pts, (N, 2) per
    view, `obj` the board's (N, 3) corners) and surveyed board poses, starting from the free
    calibration (K, dist and its per-view extrinsics rvecs/tvecs). Returns (K, dist, std9, details)."""
    w, h = size
    V = len(img_pts)
    have = np.array([T is not None for T in T_bench_board])
    Tc = [Pose(Rotation.from_rotvec(r), np.asarray(t, float)) for r, t in zip(rvecs, tvecs)]
    sel = np.nonzero(have)[0]
    T0, used_s, flip_s, dis_s = initial_bench_pose([Tc[i] for i in sel], [T_bench_board[i] for i in sel],
                                                   cfg.max_view_disagreement_mrad)
    used = np.zeros(V, bool)
    flipped = np.zeros(V, bool)
    dis = np.full(V, np.nan)
    used[sel], flipped[sel], dis[sel] = used_s, flip_s, dis_s
    if used.sum() < cfg.min_views:
        raise ValueError(f"only {int(used.sum())} calibration views with a consistent surveyed board pose "
                         f"(min_views {cfg.min_views})")
    vi = np.nonzero(used)[0]
    U = np.stack([np.asarray(img_pts[i], float)[::-1] if flipped[i] else np.asarray(img_pts[i], float) for i in vi])
    Rm = Rotation.concatenate([T_bench_board[i].rotation for i in vi])
    Rm_mat = Rm.as_matrix()
    tm = np.stack([np.asarray(T_bench_board[i].translation_m, float) for i in vi])
    nv = len(vi)

    # intrinsic parameters: which are free
    intr0 = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *np.asarray(dist, float)[:5]])
    free = np.ones(9, bool)
    if cfg.fix_aspect_ratio:
        free[1] = False  # fy follows fx
    if cfg.fix_principal_point:
        free[2:4] = False
    if cfg.zero_tangent:
        free[6:8] = False
        intr0[6:8] = 0.0
    if cfg.fix_k3:
        free[8] = False
        intr0[8] = 0.0
    nf = int(free.sum())
    sig_px = cfg.corner_sigma_px if cfg.corner_sigma_px is not None else max(0.02, rms_zhang_px / np.sqrt(2))
    sp = survey_position_sigma_mm * 1e-3
    sr = survey_orientation_sigma_mrad * 1e-3
    priors = bool(cfg.survey_priors) and sp > 0 and sr > 0
    R0 = T0.rotation.as_matrix()

    memo: dict[str, tuple[bytes, np.ndarray]] = {}

    def rotated(key: str, rotvec: np.ndarray, left: np.ndarray) -> np.ndarray:
        """left @ Rotation.from_rotvec(rotvec).as_matrix(), kept for the last rotvec: the Jacobian's
        differences move one parameter at a time, so most calls repeat the rotations (same bits)."""
        b = rotvec.tobytes()
        hit = memo.get(key)
        if hit is None or hit[0] != b:
            hit = memo[key] = (b, left @ Rotation.from_rotvec(rotvec).as_matrix())
        return hit[1]

    def unpack(x):
        intr = intr0.copy()
        intr[free] = x[:nf]
        if cfg.fix_aspect_ratio:
            intr[1] = intr[0] * intr0[1] / intr0[0]
        R_bc = rotated("bc", x[nf:nf + 3], R0)
        t_bc = x[nf + 3:nf + 6]
        if priors:
            db = x[nf + 6:].reshape(nv, 6)
            R_bb = rotated("bb", np.ascontiguousarray(db[:, :3]), Rm_mat)
            t_bb = tm + db[:, 3:]
        else:
            db, R_bb, t_bb = None, Rm_mat, tm
        return intr, R_bc, t_bc, db, R_bb, t_bb

    def residuals(x):
        intr, R_bc, t_bc, db, R_bb, t_bb = unpack(x)
        R_cb = np.einsum("ji,vjk->vik", R_bc, R_bb)  # R_bc^T R_bb
        t_cb = (t_bb - t_bc) @ R_bc  # R_bc^T (t_bb - t_bc)
        Xc = np.einsum("vij,nj->vni", R_cb, obj) + t_cb[:, None, :]
        r = ((project_points(Xc, intr) - U) / sig_px).ravel()
        if priors:
            r = np.concatenate([r, (db[:, :3] / sr).ravel(), (db[:, 3:] / sp).ravel()])
        return r

    x0 = np.concatenate([intr0[free], np.zeros(3), np.asarray(T0.translation_m, float),
                         np.zeros(6 * nv) if priors else np.zeros(0)])
    ng = nf + 6
    npx = nv * len(obj) * 2
    scale = np.concatenate([np.maximum(np.abs(intr0[free]), 1e-3), np.full(3, 1e-4), np.full(3, 1e-3),
                            np.tile(np.r_[np.full(3, 1e-4), np.full(3, 1e-3)], nv) if priors else np.zeros(0)])

    def jacobian(x):
        """Central differences, with the block structure: the global parameters one by one, the k-th
        parameter of every board pose at once (a board pose moves only its own view's corners and prior)."""
        J = np.zeros((len(residuals(x)), len(x)))
        hs = 1e-4 * scale
        for j in range(ng):
            e = np.zeros(len(x))
            e[j] = hs[j]
            J[:, j] = (residuals(x + e) - residuals(x - e)) / (2 * hs[j])
        if priors:
            rows = np.arange(npx).reshape(nv, -1)
            for k in range(6):
                e = np.zeros(len(x))
                cols = ng + 6 * np.arange(nv) + k
                e[cols] = hs[cols]
                d = (residuals(x + e) - residuals(x - e)) / (2 * hs[cols[0]])
                for v in range(nv):
                    J[rows[v], cols[v]] = d[rows[v]]
                    J[npx + 3 * v + (k % 3) + (0 if k < 3 else 3 * nv), cols[v]] = \
                        d[npx + 3 * v + (k % 3) + (0 if k < 3 else 3 * nv)]
        return J

    res = least_squares(residuals, x0, jac=jacobian, method="lm", x_scale=scale, xtol=1e-12, ftol=1e-12,
                        gtol=1e-12, max_nfev=100)
    intr, R_bc, t_bc, db, _, _ = unpack(res.x)
    r = res.fun
    m_px = nv * len(obj) * 2
    e = r[:m_px].reshape(nv, len(obj), 2) * sig_px
    dof = max(1, len(r) - len(res.x))
    chi2 = float(np.sum(r ** 2) / dof)
    J = res.jac
    try:
        cov = np.linalg.pinv(J.T @ J) * chi2
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        sd = np.full(len(res.x), np.nan)
    std9 = np.zeros(9)
    std9[free] = sd[:nf]
    if cfg.fix_aspect_ratio:
        std9[1] = std9[0] * intr0[1] / intr0[0]
    K_out = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    corr = (np.sqrt(np.mean(np.sum(db[:, 3:] ** 2, axis=1))) * 1e3, np.sqrt(np.mean(np.sum(db[:, :3] ** 2, axis=1))) * 1e3) \
        if priors else (0.0, 0.0)
    view_rms = np.full(V, np.nan)
    view_rms[vi] = np.sqrt(np.mean(np.sum(e ** 2, axis=2), axis=1))
    details = {"T": Pose(Rotation.from_matrix(R_bc), np.asarray(t_bc, float)), "T0": T0,
               "sig_rot": tuple(float(v) * 1e3 for v in sd[nf:nf + 3]),
               "sig_pos": tuple(float(v) * 1e3 for v in sd[nf + 3:nf + 6]),
               "rms": float(np.sqrt(np.mean(np.sum(e ** 2, axis=2)))), "used": used, "flipped": flipped,
               "disagree": dis, "corner_sigma": float(sig_px), "corr_rms": tuple(float(v) for v in corr),
               "nfev": int(res.nfev), "status": str(res.message), "view_rms": view_rms}
    return K_out, intr[4:9].copy(), tuple(float(v) for v in std9), details
