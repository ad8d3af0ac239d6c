"""Reading the digicam record (paper: "Truth Attitude Generation", image timing): the LED frame, the
frame times and the camera positions at those times. Pure functions on arrays.

* LED: the LED in front of the lens is out of focus, so the camera records it as a large saturated
  disk at a fixed place. Per frame, `led_blob` finds the largest connected component at or above the
  LED threshold; the LED frame is the first frame whose largest component has at least
  `led_min_area_px` pixels (inside `led_region_px` where given). Frames whose large component overlaps
  the LED frame's disk are "LED lit"; centroids inside that disk are not lights and are dropped.
* Timing: t_k = t_LED + (k - k_LED) / fps for k >= k_LED (the paper's rule); earlier frames are untimed
  (NaN). The free-running camera exposes the LED frame up to one frame period after t_LED, so every time
  carries one constant offset dt: `offset_sensitivity` (how much a time shift moves a frame's lights
  beyond what its attitude absorbs), `select_offset_frames` and `search_offset` (grid, then bounded
  Brent) are the pieces of its estimate (chain.frame_time_offset composes them with the attitude
  plug-in; docs/pipeline.md, "Frame timing").
* Merged blobs (optional, pipeline.centroids.merged): a blob bigger than one light can make at the
  distance of its nearest projected light (area or second moment) is two or more lights fused; it is
  dropped, not split (drop_merged_blobs). The paper's rule (the aspect-ratio test alone) is the default.
* Camera position: the retro-reflector position from the LDM fixes, interpolated linearly at the frame
  time (only between fixes at most `max_position_gap_s` apart), plus the lever arm
  R_mrf_bench (t_bench_cam - t_bench_retro).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.pipeline.centroids import connected_components
from hdtsim.pipeline.config import DigicamReadConfig


@dataclass(frozen=True)
class Blob:
    area_px: int
    bbox: tuple[int, int, int, int]  # left, top, width, height (0 area: none)
    # the frame's light centroids' areas (M,) and central second moments (M, 3), when the merged-blob
    # rule needs them (chain.frame_centroids keeps them here, frame by frame)
    light_area_px: np.ndarray | None = None
    light_moments_px2: np.ndarray | None = None


def single_light_radius_px(distance_m: np.ndarray, fx_px: float, cfg) -> np.ndarray:
    """The largest blob radius one light gives at distance D: its image disc fx r / D plus the saturated
    spread of a point light (cfg: pipeline.config.MergedBlobConfig)."""
    return fx_px * cfg.light_radius_m / np.maximum(np.asarray(distance_m, float), 1e-6) + cfg.point_blob_radius_px


def merged_blob_mask(area_px: np.ndarray, moments_px2: np.ndarray, radius_px: np.ndarray, cfg) -> np.ndarray:
    """(M,) True where a blob is larger than one light of predicted blob radius `radius_px` can make:
    area > area_factor pi (r + 0.5)^2 or the larger second moment > moment_factor (r + 0.5)^2 / 4."""
    from hdtsim.pipeline.centroids import major_moment

    r = np.asarray(radius_px, float) + 0.5
    a = np.asarray(area_px, float)
    lam = major_moment(moments_px2) if len(a) else np.zeros(0)
    return (a > cfg.area_factor * np.pi * r * r) | (lam > cfg.moment_factor * r * r / 4.0)


def drop_merged_blobs(centroids_xy: list[np.ndarray], blobs: list[Blob], cam_position_mrf: np.ndarray,
                      R_cam_mrf, lights_mrf: np.ndarray, camera, cfg) -> tuple[list[np.ndarray], np.ndarray]:
    """Per frame, the centroids with merged blobs dropped, and the number dropped (F,). Each blob is
    compared with one light at the distance of the light whose projection (prior attitude R_cam_mrf, a
    Rotation stack, and the camera positions; frames without a position are left as they are) lies
    nearest to its centroid. camera: pipeline.attitude.CameraModel."""
    F = len(centroids_xy)
    out = list(centroids_xy)
    dropped = np.zeros(F, np.int64)
    lights = np.asarray(lights_mrf, float)
    if not len(lights):
        return out, dropped
    fx = float(camera.K[0, 0])
    for k in range(F):
        c = np.asarray(centroids_xy[k], float).reshape(-1, 2)
        b = blobs[k]
        T = np.asarray(cam_position_mrf[k], float)
        if not len(c) or b.light_area_px is None or not np.all(np.isfinite(T)):
            continue
        p, z = camera.project(lights, R_cam_mrf[k], T)
        front = z > 0
        if not front.any():
            continue
        d2 = np.where(front[None, :], np.sum((c[:, None, :] - p[None, :, :]) ** 2, axis=2), np.inf)
        nearest = np.argmin(d2, axis=1)
        dist = np.linalg.norm(lights[nearest] - T, axis=1)
        bad = merged_blob_mask(b.light_area_px, b.light_moments_px2, single_light_radius_px(dist, fx, cfg), cfg)
        out[k] = c[~bad]
        dropped[k] = int(bad.sum())
    return out, dropped


def led_blob(image: np.ndarray, cfg: DigicamReadConfig = DigicamReadConfig()) -> Blob:
    """The largest bright connected component of a frame (inside the LED search region)."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = img.max(axis=2)
    x0 = y0 = 0
    if cfg.led_region_px is not None:
        x0, y0, x1, y1 = cfg.led_region_px
        img = img[y0:y1, x0:x1]
    if img.size == 0:
        return Blob(0, (0, 0, 0, 0))
    binary = (img >= cfg.led_threshold_dn).astype(np.uint8)
    n, _, stats, _, _ = connected_components(binary, connectivity=8)
    if n <= 1:
        return Blob(0, (0, 0, 0, 0))
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    l, t, w, h, a = (int(v) for v in stats[k, :5])
    return Blob(a, (l + x0, t + y0, w, h))


def _overlap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]


@dataclass(frozen=True)
class LedDetection:
    frame: int | None  # index (position in the record) of the LED frame, None if never seen
    lit: np.ndarray  # (F,) bool: the LED's disk is recorded in the frame
    bbox: tuple[int, int, int, int] | None  # the LED frame's disk (left, top, width, height)
    area_px: np.ndarray  # (F,) largest bright component per frame


def detect_led(blobs: list[Blob], cfg: DigicamReadConfig = DigicamReadConfig()) -> LedDetection:
    area = np.array([b.area_px for b in blobs], dtype=np.int64)
    big = area >= cfg.led_min_area_px
    if not big.any():
        return LedDetection(None, np.zeros(len(blobs), bool), None, area)
    k = int(np.argmax(big))
    box = blobs[k].bbox
    lit = np.array([bool(g) and _overlap(b.bbox, box) for b, g in zip(blobs, big)], dtype=bool)
    return LedDetection(k, lit, box, area)


def drop_led_centroids(xy_px: np.ndarray, bbox: tuple[int, int, int, int], margin_px: float) -> np.ndarray:
    """Mask of centroids outside the LED's disk (its bounding box grown by the margin)."""
    xy = np.asarray(xy_px, float).reshape(-1, 2)
    l, t, w, h = bbox
    inside = (xy[:, 0] >= l - margin_px) & (xy[:, 0] <= l + w - 1 + margin_px) \
        & (xy[:, 1] >= t - margin_px) & (xy[:, 1] <= t + h - 1 + margin_px)
    return ~inside


def frame_times(n_frames: int, led_frame: int | None, t_led_s: float, fps_hz: float) -> np.ndarray:
    """t_k = t_LED + (k - k_LED) / fps for k >= k_LED, NaN before (and everywhere without an LED frame)."""
    k = np.arange(n_frames, dtype=float)
    if led_frame is None:
        return np.full(n_frames, np.nan)
    t = t_led_s + (k - led_frame) / fps_hz
    t[: led_frame] = np.nan
    return t


def interpolate_fixes(t_fix: np.ndarray, p_fix: np.ndarray, t: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Linear interpolation of (N, 3) fixes at times t; NaN outside the fixes, across gaps longer than
    `max_gap_s`, or where a bracketing fix is invalid (NaN)."""
    tf = np.asarray(t_fix, float)
    pf = np.asarray(p_fix, float)
    ok = np.isfinite(tf) & np.all(np.isfinite(pf), axis=1)
    tf, pf = tf[ok], pf[ok]
    t = np.asarray(t, float)
    out = np.full((len(t), 3), np.nan)
    if len(tf) < 2:
        return out
    j = np.searchsorted(tf, t, side="right")
    good = np.isfinite(t) & (j > 0) & (j < len(tf))
    jj = np.clip(j, 1, len(tf) - 1)
    gap = tf[jj] - tf[jj - 1]
    good &= gap <= max_gap_s
    w = np.where(gap > 0, (t - tf[jj - 1]) / np.where(gap > 0, gap, 1.0), 0.0)
    p = pf[jj - 1] + w[:, None] * (pf[jj] - pf[jj - 1])
    out[good] = p[good]
    # a time on a fix takes that fix, whatever the gaps around it
    k = np.clip(np.searchsorted(tf, t, side="left"), 0, len(tf) - 1)
    exact = np.isfinite(t) & (tf[k] == t)
    out[exact] = pf[k[exact]]
    return out


def camera_positions(retro_mrf_m: np.ndarray, R_mrf_bench: Rotation, t_bench_cam_m: np.ndarray,
                     t_bench_retro_m: np.ndarray) -> np.ndarray:
    """t_mrf_cam = p_retro + R_mrf_bench (t_bench_cam - t_bench_retro); NaN rows stay NaN."""
    lever = np.asarray(t_bench_cam_m, float) - np.asarray(t_bench_retro_m, float)
    return np.asarray(retro_mrf_m, float) + R_mrf_bench.apply(np.tile(lever, (len(retro_mrf_m), 1)))


# ------------------------------------------------------------------------------------- frame timing offset
@dataclass(frozen=True)
class TimeOffsetEstimate:
    """The frame timing's constant offset: true frame time = t_LED + (k - k_LED) / fps + offset_s."""

    method: str  # "paper" (offset 0 by rule) or "estimate_offset"
    offset_s: float  # dt (s); 0 under the paper's rule or a fallback
    sigma_s: float  # 1-sigma of dt from the cost's curvature (s); NaN when not estimated
    predicted_sigma_s: float  # 1-sigma predicted from the frames' sensitivity and the fit residual (s)
    frames: np.ndarray  # record positions of the frames searched over
    grid_offset_s: np.ndarray  # the coarse grid's dt values (s)
    grid_cost_px2: np.ndarray  # total squared residual at each (px^2)
    cost_px2: float  # total squared residual at dt (px^2)
    n_residuals: int  # centroid coordinates in the cost at dt
    evaluations: int  # attitude solves over the frames
    note: str = ""  # why the estimate fell back to dt = 0 (empty: it did not)

    def to_json(self) -> dict:
        f = lambda v: None if not np.isfinite(v) else float(v)  # noqa: E731
        return {"method": self.method, "frame_time_offset_s": float(self.offset_s),
                "frame_time_offset_sigma_s": f(self.sigma_s),
                "frame_time_offset_predicted_sigma_s": f(self.predicted_sigma_s),
                "frames_used": int(len(self.frames)), "cost_px2": f(self.cost_px2),
                "n_residuals": int(self.n_residuals), "evaluations": int(self.evaluations),
                "grid_offset_s": [float(v) for v in self.grid_offset_s],
                "grid_cost_px2": [f(v) for v in self.grid_cost_px2], "note": self.note}


def paper_timing() -> TimeOffsetEstimate:
    return TimeOffsetEstimate("paper", 0.0, np.nan, np.nan, np.zeros(0, np.int64), np.zeros(0), np.zeros(0),
                              np.nan, 0, 0)


def velocity_from_fixes(t_fix: np.ndarray, p_fix: np.ndarray, t: np.ndarray, max_gap_s: float,
                        h_s: float = 0.01) -> np.ndarray:
    """(F, 3) velocity of the interpolated fix track at t: central difference over +-h_s (NaN where either
    side has no position)."""
    t = np.asarray(t, float)
    return (interpolate_fixes(t_fix, p_fix, t + h_s, max_gap_s)
            - interpolate_fixes(t_fix, p_fix, t - h_s, max_gap_s)) / (2.0 * h_s)


def _project_stack(camera, M_cam_mrf: np.ndarray, P_mrf: np.ndarray, T_mrf: np.ndarray):
    """Pixels (F, L, 2) and depths (F, L) of L points seen from F cameras (rotation matrices (F, 3, 3))."""
    Xc = np.einsum("fij,flj->fli", M_cam_mrf, P_mrf[None, :, :] - T_mrf[:, None, :])
    F, L = Xc.shape[:2]
    z = Xc[..., 2]
    safe = np.where(z[..., None] > 1e-9, Xc, np.array([0.0, 0.0, 1.0]))
    return camera.project_cam(safe.reshape(-1, 3)).reshape(F, L, 2), z


def offset_sensitivity(cam_mrf: np.ndarray, vel_mrf: np.ndarray, R_cam_mrf: Rotation, lights_mrf: np.ndarray,
                       camera, margin_px: float = 0.0, step_rad: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, how much a time shift moves the lights in its image beyond what an attitude change can
    absorb (linearised): with u = d(pixels)/dt of the lights in view (the camera moving at v, attitude
    held) and A = d(pixels)/d(rotation) (2n x 3), the part of u outside A's column space,
    s = |(I - A A+) u|^2 (px^2/s^2). A time error dt then adds about s dt^2 to the frame's squared
    residual once its attitude is refitted. Returns (s (F,), lights in view (F,)); NaN/0 where the
    position or velocity is unknown."""
    T = np.asarray(cam_mrf, float)
    V = np.asarray(vel_mrf, float)
    P = np.asarray(lights_mrf, float)
    F, L = len(T), len(P)
    s = np.full(F, np.nan)
    n_in = np.zeros(F, np.int64)
    ok = np.all(np.isfinite(T), axis=1) & np.all(np.isfinite(V), axis=1)
    if not ok.any() or L == 0:
        return s, n_in
    idx = np.nonzero(ok)[0]
    M = np.repeat(R_cam_mrf.as_matrix().reshape(1, 3, 3), len(idx), axis=0) if R_cam_mrf.single \
        else R_cam_mrf[idx].as_matrix()
    T, V = T[idx], V[idx]
    p0, z = _project_stack(camera, M, P, T)
    vis = (z > 0) & (p0[..., 0] > -margin_px) & (p0[..., 0] < camera.width + margin_px) \
        & (p0[..., 1] > -margin_px) & (p0[..., 1] < camera.height + margin_px)
    h = 1e-3  # s: the camera moves |v| h, millimetres
    u = (_project_stack(camera, M, P, T + V * h)[0] - p0) / h  # (n, L, 2) px/s
    A = np.empty((len(idx), L, 2, 3))
    for a in range(3):  # small rotations of the camera about its own axes: R' = exp(w) R_cam_mrf
        w = np.zeros(3)
        w[a] = step_rad
        Ma = np.einsum("ij,fjk->fik", Rotation.from_rotvec(w).as_matrix(), M)
        A[..., a] = (_project_stack(camera, Ma, P, T)[0] - p0) / step_rad
    m = vis[..., None]  # lights out of view (a light almost beside the lens projects to inf) count nothing
    u = np.where(m, u, 0.0).reshape(len(idx), 2 * L)
    A = np.where(m[..., None], A, 0.0).reshape(len(idx), 2 * L, 3)
    n_vis = vis.sum(axis=1)
    few = n_vis < 2  # no parallax to measure: s = 0 (and a solvable normal matrix)
    AtA = np.einsum("fri,frj->fij", A, A) + 1e-12 * np.eye(3) + few[:, None, None] * np.eye(3)
    Atu = np.einsum("fri,fr->fi", A, u)
    x = np.linalg.solve(AtA, Atu[..., None])[..., 0]
    r = u - np.einsum("fri,fi->fr", A, x)
    s[idx] = np.where(few, 0.0, np.sum(r * r, axis=1))
    n_in[idx] = n_vis
    return s, n_in


def select_offset_frames(sensitivity: np.ndarray, usable: np.ndarray, n: int) -> np.ndarray:
    """Record positions of the (at most) n usable frames with the largest sensitivity, in record order."""
    s = np.where(np.asarray(usable, bool) & np.isfinite(sensitivity), sensitivity, -np.inf)
    order = np.argsort(-s, kind="stable")[:n]
    return np.sort(order[np.isfinite(s[order]) & (s[order] > 0)])


def search_offset(cost, lo_s: float, hi_s: float, grid_points: int, xatol_s: float, after_grid=None):
    """Minimise a scalar cost(dt) on [lo, hi]: the best of an even grid, then a bounded Brent search
    (scipy.optimize.minimize_scalar) on the grid cell either side of it. `after_grid(dt_best)` is called
    between the two (the caller may refine what its cost holds fixed). Returns (dt, cost(dt), grid,
    grid costs, evaluations)."""
    from scipy.optimize import minimize_scalar

    grid = np.linspace(lo_s, hi_s, grid_points)
    gc = np.array([cost(float(g)) for g in grid])
    evals = len(grid)
    j = int(np.nanargmin(gc)) if np.isfinite(gc).any() else 0
    c_j = float(gc[j])
    if after_grid is not None:  # the cost may have changed: compare Brent's minimum with the same cost
        after_grid(float(grid[j]))
        c_j = float(cost(float(grid[j])))
        evals += 1
    a, b = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
    res = minimize_scalar(cost, bounds=(a, b), method="bounded", options={"xatol": xatol_s})
    evals += int(res.nfev)
    dt, c = float(res.x), float(res.fun)
    if not c <= c_j:  # the grid point itself is better (a cost with steps)
        dt, c = float(grid[j]), c_j
    return dt, c, grid, gc, evals
