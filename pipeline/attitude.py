"""Truth attitude from the digicam's light centroids (paper: "Truth Attitude Generation").

For each frame, with the camera position T from the LDM and the surveyed light positions P_j:
  1. project every P_j with the current attitude estimate (initially the resting attitude, or the
     previous frame's solution): p_j = p(P_j, q, T);
  2. match each centroid c_i to the nearest projected light: m(i) = argmin_j |c_i - p_j|;
  3. Levenberg-Marquardt on the attitude quaternion q (scipy least_squares, method "lm", MINPACK):
        min_q  sum_i |c_i - p(P_m(i), q, T)|^2  (+ (|q|^2 - 1)^2 to fix the quaternion's scale)
  4. repeat from 1 until the correspondences stop changing (an ICP-like loop, Besl & McKay).
p is the calibrated pinhole camera with OpenCV's distortion model (k1, k2, p1, p2, k3).
A frame with fewer than `min_lights` matches, a failed fit, or a residual RMS above `max_rms_px`
is marked unsolved (NaN attitude), never guessed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from hdtsim.core.lens import distort
from hdtsim.pipeline.config import AttitudeConfig


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics in OpenCV's convention: K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]], dist = (k1, k2, p1, p2, k3)."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        d = np.zeros(5)
        dd = np.asarray(self.dist, float).ravel()[:5]
        d[: len(dd)] = dd
        object.__setattr__(self, "K", np.asarray(self.K, float))
        object.__setattr__(self, "dist", d)

    def project_cam(self, X_cam: np.ndarray) -> np.ndarray:
        """(N, 3) points in the camera frame -> (N, 2) pixels (the same model as cv2.projectPoints)."""
        X = np.asarray(X_cam, float)
        x = X[:, 0] / X[:, 2]
        y = X[:, 1] / X[:, 2]
        xd, yd = distort(x, y, self.dist)
        K = self.K
        return np.column_stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]])

    def project(self, P_mrf: np.ndarray, R_cam_mrf: Rotation, T_mrf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of MRF points seen from a camera at T with attitude R_cam_mrf, and the depth z_cam."""
        Xc = R_cam_mrf.apply(np.asarray(P_mrf, float) - np.asarray(T_mrf, float))
        return self.project_cam(Xc), Xc[:, 2]


@dataclass(frozen=True)
class FrameSolution:
    R_cam_mrf: Rotation | None  # None where unsolved
    match: np.ndarray  # (M,) light index per centroid (-1: unmatched)
    rms_px: float
    n_lights: int
    loops: int
    nfev: int
    solved: bool
    reason: str = ""


@dataclass(frozen=True)
class AttitudeSeries:
    """Per digicam frame: R_cam_mrf (scalar-last quaternion, NaN where unsolved) and diagnostics."""

    quat_cam_mrf: np.ndarray  # (F, 4)
    solved: np.ndarray  # (F,) bool
    rms_px: np.ndarray  # (F,)
    n_lights: np.ndarray  # (F,) int
    loops: np.ndarray  # (F,) int
    nfev: np.ndarray  # (F,) int (least-squares function evaluations, all loops)
    reason: tuple[str, ...]

    def rotations(self) -> Rotation:
        q = np.where(self.solved[:, None], self.quat_cam_mrf, np.array([0, 0, 0, 1.0]))
        return Rotation.from_quat(q)


def _match(c_xy: np.ndarray, p_xy: np.ndarray, cand: np.ndarray, gate_px: float | None,
           unique: bool = False) -> np.ndarray:
    """m(i): the nearest candidate projected light to each centroid (-1 beyond the gate or none).
    With `unique`, the one-to-one assignment of least total squared distance (Hungarian)."""
    m = np.full(len(c_xy), -1, dtype=int)
    idx = np.nonzero(cand)[0]
    if len(idx) == 0 or len(c_xy) == 0:
        return m
    d2 = ((c_xy[:, None, :] - p_xy[None, idx, :]) ** 2).sum(axis=2)
    if unique:
        from scipy.optimize import linear_sum_assignment

        rows, cols = linear_sum_assignment(d2)
        m[rows] = idx[cols]
        dm = np.full(len(c_xy), np.inf)
        dm[rows] = d2[rows, cols]
    else:
        best = np.argmin(d2, axis=1)
        m = idx[best]
        dm = d2[np.arange(len(c_xy)), best]
    if gate_px is not None:
        m = np.where(dm <= gate_px ** 2, m, -1)
    return m


def fit_attitude(c_xy: np.ndarray, P_mrf: np.ndarray, T_mrf: np.ndarray, camera: CameraModel,
                 R_init: Rotation) -> tuple[Rotation, float, int, bool]:
    """Levenberg-Marquardt on the quaternion of R_cam_mrf for matched centroid/light pairs."""
    D = np.asarray(P_mrf, float) - np.asarray(T_mrf, float)
    c = np.asarray(c_xy, float)

    def resid(q: np.ndarray) -> np.ndarray:
        n = np.linalg.norm(q)
        Xc = Rotation.from_quat(q / n).apply(D)
        r = (camera.project_cam(Xc) - c).ravel()
        return np.append(r, n * n - 1.0)

    q0 = R_init.as_quat()
    res = least_squares(resid, q0, method="lm", x_scale=1.0, xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        max_nfev=2000)
    q = res.x / np.linalg.norm(res.x)
    rms = float(np.sqrt(np.mean(res.fun[:-1] ** 2)))
    return Rotation.from_quat(q), rms, int(res.nfev), bool(res.success or res.status > 0)


def solve_frame(c_xy: np.ndarray, lights_mrf: np.ndarray, T_mrf: np.ndarray, camera: CameraModel,
                R_init: Rotation, cfg: AttitudeConfig = AttitudeConfig()) -> FrameSolution:
    """The correspondence / LM loop for one frame."""
    c_xy = np.asarray(c_xy, float).reshape(-1, 2)
    R = R_init
    prev = None
    nfev = 0
    rms = np.nan
    loops = 0
    m = np.full(len(c_xy), -1)
    margin = cfg.image_margin_px
    for loops in range(1, cfg.max_loops + 1):
        p, z = camera.project(lights_mrf, R, T_mrf)
        cand = (z > 0) & (p[:, 0] > -margin) & (p[:, 0] < camera.width + margin) \
            & (p[:, 1] > -margin) & (p[:, 1] < camera.height + margin)
        m = _match(c_xy, p, cand, cfg.max_match_px, cfg.matching == "unique")
        if prev is not None and np.array_equal(m, prev):
            break
        used = m >= 0
        if used.sum() < cfg.min_lights:
            return FrameSolution(None, m, np.nan, int(used.sum()), loops, nfev, False,
                                 f"{int(used.sum())} matched lights < min_lights {cfg.min_lights}")
        R, rms, nf, ok = fit_attitude(c_xy[used], lights_mrf[m[used]], T_mrf, camera, R)
        nfev += nf
        if not ok:
            return FrameSolution(None, m, rms, int(used.sum()), loops, nfev, False, "least squares failed")
        prev = m
    else:
        return FrameSolution(None, m, rms, int((m >= 0).sum()), loops, nfev, False,
                             f"correspondences still changing after {cfg.max_loops} loops")
    used = m >= 0
    if cfg.max_rms_px is not None and not rms <= cfg.max_rms_px:
        return FrameSolution(None, m, rms, int(used.sum()), loops, nfev, False,
                             f"residual RMS {rms:.2f} px > max_rms_px {cfg.max_rms_px}")
    return FrameSolution(R, m, rms, int(used.sum()), loops, nfev, True)


def estimate_attitudes(centroids_xy: list[np.ndarray], cam_position_mrf: np.ndarray, lights_mrf: np.ndarray,
                       camera: CameraModel, R_cam_mrf_rest: Rotation,
                       cfg: AttitudeConfig = AttitudeConfig()) -> AttitudeSeries:
    """Attitude of the camera for every frame; frames whose position is unknown (NaN) are unsolved."""
    F = len(centroids_xy)
    quat = np.full((F, 4), np.nan)
    solved = np.zeros(F, bool)
    rms = np.full(F, np.nan)
    n_l = np.zeros(F, int)
    loops = np.zeros(F, int)
    nfev = np.zeros(F, int)
    reasons: list[str] = []
    T = np.asarray(cam_position_mrf, float).reshape(F, 3)
    lights = np.asarray(lights_mrf, float)
    last = R_cam_mrf_rest
    for f in range(F):
        if not np.all(np.isfinite(T[f])):
            reasons.append("no camera position (LDM) at this time")
            continue
        init = last if cfg.initial == "previous" else R_cam_mrf_rest
        sol = solve_frame(centroids_xy[f], lights, T[f], camera, init, cfg)
        rms[f], n_l[f], loops[f], nfev[f] = sol.rms_px, sol.n_lights, sol.loops, sol.nfev
        reasons.append(sol.reason)
        if sol.solved:
            quat[f] = sol.R_cam_mrf.as_quat()
            solved[f] = True
            last = sol.R_cam_mrf
    return AttitudeSeries(quat, solved, rms, n_l, loops, nfev, tuple(reasons))
