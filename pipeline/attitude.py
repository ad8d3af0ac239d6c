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

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import leastsq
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


@njit(cache=True)
def _nearest(c_xy: np.ndarray, p_xy: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per centroid, the nearest of the projected lights p_xy[idx] and its squared distance: the
    distances as numpy's ((c - p) ** 2).sum(axis=1) (dx*dx + dy*dy), the first minimum (a NaN first)
    as np.argmin picks it; bit-identical to the array form, without the (M, L, 2) temporaries."""
    n = c_xy.shape[0]
    m = np.empty(n, dtype=np.int64)
    dm = np.empty(n)
    for i in range(n):
        best, bd = 0, np.inf
        for jj in range(idx.size):
            j = idx[jj]
            dx = c_xy[i, 0] - p_xy[j, 0]
            dy = c_xy[i, 1] - p_xy[j, 1]
            d = dx * dx + dy * dy
            if d != d:  # argmin: the first NaN
                best, bd = jj, d
                break
            if jj == 0 or d < bd:
                best, bd = jj, d
        m[i] = idx[best]
        dm[i] = bd
    return m, dm


def _match(c_xy: np.ndarray, p_xy: np.ndarray, cand: np.ndarray, gate_px: float | None,
           unique: bool = False) -> np.ndarray:
    """m(i): the nearest candidate projected light to each centroid (-1 beyond the gate or none).
    With `unique`, the one-to-one assignment of least total squared distance (Hungarian)."""
    m = np.full(len(c_xy), -1, dtype=int)
    idx = np.nonzero(cand)[0]
    if len(idx) == 0 or len(c_xy) == 0:
        return m
    if unique:
        from scipy.optimize import linear_sum_assignment

        d2 = ((c_xy[:, None, :] - p_xy[None, idx, :]) ** 2).sum(axis=2)
        rows, cols = linear_sum_assignment(d2)
        m[rows] = idx[cols]
        dm = np.full(len(c_xy), np.inf)
        dm[rows] = d2[rows, cols]
    else:
        m, dm = _nearest(np.ascontiguousarray(c_xy, dtype=float), np.ascontiguousarray(p_xy, dtype=float), idx)
    if gate_px is not None:
        m = np.where(dm <= gate_px ** 2, m, -1)
    return m


@njit(cache=True)
def _pixel(Xc: np.ndarray, i: int, K: np.ndarray, dist: np.ndarray) -> tuple[float, float]:
    """Pixel (u, v) of camera-frame point Xc[i]: the operations of CameraModel.project_cam and
    core.lens.distort in their order (_project_candidates and _pixel_residuals)."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    x = Xc[i, 0] / Xc[i, 2]
    y = Xc[i, 1] / Xc[i, 2]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]


@njit(cache=True, error_model="numpy")
def _project_candidates(D: np.ndarray, M: np.ndarray, K: np.ndarray, dist: np.ndarray, margin: float,
                        width: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """CameraModel.project of the lights (D = P - T, M = R_cam_mrf.as_matrix(): Rotation.apply is the
    BLAS product D @ M.T) and the candidate mask of solve_frame (in front of the camera, within
    `margin` of the image), each operation as project_cam / core.lens.distort do it (bit-identical)."""
    Xc = D @ M.T
    n = D.shape[0]
    p = np.empty((n, 2))
    cand = np.empty(n, dtype=np.bool_)
    for i in range(n):
        u, v = _pixel(Xc, i, K, dist)
        p[i, 0], p[i, 1] = u, v
        cand[i] = (Xc[i, 2] > 0) & (u > -margin) & (u < width + margin) & (v > -margin) & (v < height + margin)
    return p, cand


@njit(cache=True)
def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation.from_quat(q).as_matrix(), operation for operation as scipy's Cython backend (normalise
    with sqrt(x²+y²+z²+w²), then the quaternion's matrix), so that the result is bit-identical."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = np.empty((3, 3))
    m[0, 0], m[0, 1], m[0, 2] = x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)
    m[1, 0], m[1, 1], m[1, 2] = 2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)
    m[2, 0], m[2, 1], m[2, 2] = 2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2
    return m


@njit(cache=True)
def _pixel_residuals(Xc: np.ndarray, c: np.ndarray, K: np.ndarray, dist: np.ndarray, tail: float) -> np.ndarray:
    """(project_cam(Xc) - c).ravel() with `tail` appended: the same operations in the same order as
    CameraModel.project_cam and core.lens.distort (bit-identical)."""
    n = Xc.shape[0]
    out = np.empty(2 * n + 1)
    for i in range(n):
        u, v = _pixel(Xc, i, K, dist)
        out[2 * i] = u - c[i, 0]
        out[2 * i + 1] = v - c[i, 1]
    out[2 * n] = tail
    return out


_FD_REL_STEP = np.finfo(np.float64).eps ** 0.5  # scipy's '2-point' relative step


@njit(cache=True)
def _residuals(D: np.ndarray, c: np.ndarray, K: np.ndarray, dist: np.ndarray, q: np.ndarray) -> np.ndarray:
    """r(q) of one frame: Rotation.from_quat(q / |q|).apply(D) projected, minus the centroids, with
    |q|² - 1 appended. |q| as math.sqrt(q.dot(q)) and the rotation as the BLAS product D @ M.T, which
    numba's np.dot calls as numpy does (bit-identical; tests/test_pipeline_attitude_fast.py)."""
    n = math.sqrt(np.dot(q, q))
    Xc = D @ _quat_matrix(q / n).T
    return _pixel_residuals(Xc, c, K, dist, n * n - 1.0)


@njit(cache=True)
def _forward_jacobian_t(D: np.ndarray, c: np.ndarray, K: np.ndarray, dist: np.ndarray, x0: np.ndarray,
                        f0: np.ndarray) -> np.ndarray:
    """(n, m) transposed forward-difference Jacobian of _residuals at x0 (f0 = r(x0)): the steps and
    the operations of scipy.optimize._numdiff's dense '2-point' difference (unbounded), in one call
    instead of one Python call per parameter."""
    nx, m = x0.size, f0.size
    J_t = np.empty((nx, m))
    for i in range(nx):
        a = abs(x0[i])
        sign = 1.0 if x0[i] >= 0 else -1.0
        h = _FD_REL_STEP * sign * (a if (a > 1.0 or a != a) else 1.0)  # np.maximum(1, |x0|): NaN propagates
        x1 = x0.copy()
        x1[i] = x0[i] + h
        f1 = _residuals(D, c, K, dist, x1)
        dx = (x0[i] + h) - x0[i]
        for k in range(m):
            J_t[i, k] = (f1[k] - f0[k]) / dx
    return J_t


class _AttitudeResiduals:
    """The LM problem of one frame: residuals r(q) = (p(P_j, q/|q|, T) - c_j ..., |q|² - 1) and their
    forward-difference Jacobian, each the same floating-point operations as the scipy reference
    (Rotation.from_quat(q / |q|).apply(D), CameraModel.project_cam, least_squares' jac="2-point"), so
    that MINPACK walks the same iterates; the rotation is applied with the same BLAS product
    (D @ M.T) scipy uses. Both are single numba calls (_residuals, _forward_jacobian_t). The last
    evaluation is kept: MINPACK asks for the Jacobian where it has just evaluated the residuals."""

    def __init__(self, D: np.ndarray, c: np.ndarray, camera: CameraModel):
        self.D, self.c = np.ascontiguousarray(D, dtype=float), np.ascontiguousarray(c, dtype=float)
        self.K, self.dist = np.ascontiguousarray(camera.K, dtype=float), np.ascontiguousarray(camera.dist, dtype=float)
        self._last_x: bytes | None = None
        self._last_f: np.ndarray | None = None

    def __call__(self, q: np.ndarray) -> np.ndarray:
        key = q.tobytes()
        if key == self._last_x:
            return self._last_f.copy()
        f = _residuals(self.D, self.c, self.K, self.dist, np.ascontiguousarray(q, dtype=float))
        self._last_x, self._last_f = key, f
        return f.copy()

    def jac(self, x0: np.ndarray) -> np.ndarray:
        """scipy.optimize._numdiff's dense '2-point' difference at x0 (unbounded)."""
        x0 = np.ascontiguousarray(x0, dtype=float)
        return _forward_jacobian_t(self.D, self.c, self.K, self.dist, x0, self(x0)).T


# MINPACK's termination codes -> success, as least_squares(method="lm") maps them (1-4 converged,
# 0 improper input, 5 too many evaluations; 6-8, tolerances too small, are unmapped there too)
_MINPACK_CONVERGED = {0: False, 1: True, 2: True, 3: True, 4: True, 5: False}
_UNIT_DIAG = np.ones(4)  # least_squares' x_scale=1.0 as MINPACK's diag (mode 2)


def fit_attitude(c_xy: np.ndarray, P_mrf: np.ndarray, T_mrf: np.ndarray, camera: CameraModel,
                 R_init: Rotation) -> tuple[Rotation, float, int, bool]:
    """Levenberg-Marquardt on the quaternion of R_cam_mrf for matched centroid/light pairs: MINPACK's
    lmder through scipy.optimize.leastsq with the arguments least_squares(method="lm", x_scale=1.0,
    tolerances 1e-15, max_nfev=2000) passes it, without least_squares' per-evaluation wrappers."""
    D = np.asarray(P_mrf, float) - np.asarray(T_mrf, float)
    c = np.ascontiguousarray(c_xy, dtype=float)
    resid = _AttitudeResiduals(D, c, camera)
    x, _, info, _, ier = leastsq(resid, R_init.as_quat(), Dfun=resid.jac, full_output=True, col_deriv=False,
                                 ftol=1e-15, xtol=1e-15, gtol=1e-15, maxfev=2000, factor=100.0,
                                 diag=_UNIT_DIAG.copy())
    q = x / np.linalg.norm(x)
    rms = float(np.sqrt(np.mean(info["fvec"][:-1] ** 2)))
    return Rotation.from_quat(q), rms, int(info["nfev"]), _MINPACK_CONVERGED[ier]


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
    margin = float(cfg.image_margin_px)
    D = np.ascontiguousarray(np.asarray(lights_mrf, float) - np.asarray(T_mrf, float))
    K, dist = np.ascontiguousarray(camera.K, dtype=float), np.ascontiguousarray(camera.dist, dtype=float)
    for loops in range(1, cfg.max_loops + 1):
        p, cand = _project_candidates(D, np.ascontiguousarray(R.as_matrix()), K, dist, margin, float(camera.width),
                                      float(camera.height))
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

