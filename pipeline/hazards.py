"""Hazard detection (paper: "Hazard Detection"; algorithm of Johnson, Klumpp, Collier & Wolf,
"Lidar-based hazard avoidance for safe landing on Mars", AAS 01-120 / JGCD 25(6), 2002).

1. Map frame: a plane fit to the surveyed target (board corners and hemisphere centres), normal n
   toward the sled; u horizontal in the plane, v = n x u (up the wall), height h = n.(s - o).
2. Elevation map: bins of `bin_m`; per bin the mean height and the sample count (np.bincount).
3. Slope and roughness over the lander footprint: for every bin, a robust plane h = a + b du + c dv
   is fit to the elevation bins inside the lander-sized disc around it — least trimmed squares
   (Rousseeuw 1984: keep the `lts_coverage` fraction of bins with the smallest residuals, refit,
   repeat: "C-steps", Rousseeuw & Van Driessen 2006), so a rock covering up to half the disc does
   not tilt the plane. slope = atan(|(b, c)|); roughness (`roughness_from`):
   "paper" — the largest |residual| of the disc's *bin means* from the plane (the paper: "averaging
   of samples in each terrain map bin"); "max_sample" — the highest / lowest *sample* of each bin
   against the plane where that sample lies (reaches a hemisphere's apex; noise-sensitive: the
   maximum of n noisy samples is biased high by about sigma * sqrt(2 ln n)).
   A bin is unknown where it has fewer than `min_samples_per_bin` samples or its disc has data in
   fewer than `min_disc_coverage` of its bins. Holes (`holes_are_hazards`): a sample deeper than the
   height window's lower bound is a return from behind the face (a gap between vans, beyond the
   wall's edge); a known footprint holding one is at least as rough as that sample is deep.
4. Cost = roughness / 0.5 m + slope / 15 deg; every bin within `dilation_radius_m` (default the
   lander radius: the paper's "all bins ... within the size of the lander") of a bin that exceeds
   either threshold gets 2.0.
5. Safety: 0 safe, 1 unsafe (cost 2.0: within reach of an exceeding bin), 2 unknown.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.lib.stride_tricks import sliding_window_view
from scipy import ndimage

from hdtsim.core.geometry import fit_plane
from hdtsim.pipeline.config import HazardConfig

SAFE, UNSAFE, UNKNOWN = 0, 1, 2


@dataclass(frozen=True)
class MapFrame:
    origin_m: np.ndarray  # (3,) MRF
    e_u: np.ndarray
    e_v: np.ndarray
    normal: np.ndarray

    @staticmethod
    def from_points(points_m: np.ndarray, toward_m: np.ndarray = np.zeros(3),
                    up: np.ndarray = np.array([0.0, 1.0, 0.0])) -> "MapFrame":
        """Plane fit to surveyed target points. n points toward `toward_m` (the sled, which is on the
        track); u is horizontal in the plane with its sign chosen so that u increases with distance
        from `toward_m` (the wall's near edge, next to the track, at low u: the wall's own u and the
        paper's maps, dense near part on the left); v is the up direction projected into the plane.
        The frame (u, v, n) is right- or left-handed depending on which side of the track the target
        stands; to_map/to_mrf only use the three orthonormal vectors, so either is consistent."""
        P = np.asarray(points_m, float)
        if len(P) < 3:
            raise ValueError("the target plane needs at least 3 surveyed points")
        c = P.mean(axis=0)
        toward = np.asarray(toward_m, float)
        n = fit_plane(P, toward).normal  # total least squares, oriented toward the sled (core.geometry)
        up = np.asarray(up, float)
        u = np.cross(up, n)
        if np.linalg.norm(u) < 1e-6:  # a horizontal target: u along MRF +z projected
            u = np.cross(n, np.cross(np.array([0.0, 0.0, 1.0]), n))
        u /= np.linalg.norm(u)
        if u @ (c - toward) < 0:  # u grows away from the track (the sled's side)
            u = -u
        v = up - (up @ n) * n - (up @ u) * u
        if np.linalg.norm(v) < 1e-6:
            v = np.cross(n, u)
        v /= np.linalg.norm(v)
        return MapFrame(c, u, v, n)

    def to_map(self, p_mrf: np.ndarray) -> np.ndarray:
        d = np.asarray(p_mrf, float) - self.origin_m
        return np.column_stack([d @ self.e_u, d @ self.e_v, d @ self.normal])

    def to_mrf(self, u, v, h=0.0) -> np.ndarray:
        u, v, h = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float), np.asarray(h, float))
        return self.origin_m + u[..., None] * self.e_u + v[..., None] * self.e_v + h[..., None] * self.normal


@dataclass(frozen=True)
class ElevationMap:
    u0_m: float  # lower edge of bin column 0
    v0_m: float
    bin_m: float
    height_m: np.ndarray  # (nv, nu), NaN where empty
    count: np.ndarray  # (nv, nu) int
    height_max_m: np.ndarray | None = None  # (nv, nu) highest sample per bin, NaN where empty
    height_min_m: np.ndarray | None = None  # (nv, nu) lowest sample per bin
    # (2, nv, nu): (du, dv) of the highest / lowest sample from its bin's centre, so its residual
    # from a tilted plane is taken where it lies, not at the bin centre
    offset_max_m: np.ndarray | None = None
    offset_min_m: np.ndarray | None = None
    n_rejected: int = 0  # samples inside the extent dropped by the height window (not terrain)
    # (nv, nu) the depth below the target plane (m, > 0) of the deepest sample under the height window's
    # lower bound in each bin (NaN: none): a return from behind the face -- a hole (the 1 m gaps between
    # vans, the space beyond the wall's edge), deeper than the window allows any relief to be
    hole_depth_m: np.ndarray | None = None

    @property
    def u_centres(self) -> np.ndarray:
        return self.u0_m + (np.arange(self.height_m.shape[1]) + 0.5) * self.bin_m

    @property
    def v_centres(self) -> np.ndarray:
        return self.v0_m + (np.arange(self.height_m.shape[0]) + 0.5) * self.bin_m


def elevation_map(uvh: np.ndarray, bin_m: float, extent: tuple[float, float, float, float],
                  height_window_m: tuple[float, float] | None = None) -> ElevationMap:
    """Bin (u, v, h) samples over extent (umin, umax, vmin, vmax): mean, highest and lowest height
    and count per bin. Samples with h outside `height_window_m` = (lo, hi) (relative to the target
    plane) are not terrain samples and are dropped: a bin holding only such samples has no data."""
    umin, umax, vmin, vmax = extent
    nu = max(1, int(np.ceil((umax - umin) / bin_m)))
    nv = max(1, int(np.ceil((vmax - vmin) / bin_m)))
    X = np.asarray(uvh, float)
    X = X[np.all(np.isfinite(X), axis=1)]
    iu = np.floor((X[:, 0] - umin) / bin_m).astype(int)
    iv = np.floor((X[:, 1] - vmin) / bin_m).astype(int)
    m = (iu >= 0) & (iu < nu) & (iv >= 0) & (iv < nv)
    n_rej = 0
    hole = np.full(nu * nv, np.nan)
    if height_window_m is not None:
        lo, hi = height_window_m
        inwin = (X[:, 2] >= lo) & (X[:, 2] <= hi)
        n_rej = int(np.sum(m & ~inwin))
        deep = m & (X[:, 2] < lo)
        np.fmax.at(hole, iv[deep] * nu + iu[deep], -X[deep, 2])
        m &= inwin
    flat = iv[m] * nu + iu[m]
    hm = X[m, 2]
    cnt = np.bincount(flat, minlength=nu * nv)
    s = np.bincount(flat, hm, minlength=nu * nv)
    # highest and lowest sample per bin, and where in the bin it lies
    du = X[m, 0] - (umin + (iu[m] + 0.5) * bin_m)
    dv = X[m, 1] - (vmin + (iv[m] + 0.5) * bin_m)
    order = np.lexsort((hm, flat))  # by bin, then by height
    fs = flat[order]
    first = np.r_[True, fs[1:] != fs[:-1]] if len(fs) else np.zeros(0, bool)
    last = np.r_[fs[1:] != fs[:-1], True] if len(fs) else np.zeros(0, bool)
    hmax, hmin = np.full(nu * nv, np.nan), np.full(nu * nv, np.nan)
    omax, omin = np.full((2, nu * nv), np.nan), np.full((2, nu * nv), np.nan)
    for sel, hh, oo in ((last, hmax, omax), (first, hmin, omin)):
        k = order[sel]
        hh[flat[k]] = hm[k]
        oo[0, flat[k]], oo[1, flat[k]] = du[k], dv[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)
    shape = (nv, nu)
    return ElevationMap(float(umin), float(vmin), float(bin_m), h.reshape(shape), cnt.reshape(shape),
                        hmax.reshape(shape), hmin.reshape(shape), omax.reshape(2, *shape), omin.reshape(2, *shape),
                        n_rej, hole.reshape(shape))


def disc_offsets(radius_m: float, bin_m: float) -> tuple[np.ndarray, int]:
    r = int(np.floor(radius_m / bin_m + 1e-9))
    di, dj = np.mgrid[-r:r + 1, -r:r + 1]
    return (np.hypot(di, dj) * bin_m <= radius_m + 1e-9), r


def _solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched 3x3 solves; singular systems give NaN."""
    det = np.linalg.det(A)
    ok = np.abs(det) > 1e-12
    x = np.full(b.shape, np.nan)
    if ok.any():
        x[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return x


@njit(cache=True)
def _normal_equations(Hz: np.ndarray, sel: np.ndarray, A1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row n of (N, m) disc heights, the weighted normal equations of h = a + b du + c dv over the
    selected bins: M = sum_k sel A_k A_k^T and y = sum_k sel Hz_k A_k, summed in k order (the order of
    np.einsum's reduction loop, so y is bit-identical to einsum("...k,ki->...i", sel * Hz, A1); M's
    terms are small multiples of bin_m² and sum exactly in any order). Unselected bins add exactly 0."""
    N = Hz.shape[0]
    M = np.empty((N, 3, 3))
    y = np.empty((N, 3))
    for n in range(N):
        _row_normal_equations(Hz, n, sel, n, A1, M, y, n)
    return M, y


@njit(cache=True)
def _row_normal_equations(Hz: np.ndarray, n: int, sel: np.ndarray, r: int, A1: np.ndarray, M: np.ndarray,
                          y: np.ndarray, i: int) -> None:
    """The normal equations of row n of Hz over the bins sel[r] selects, summed in k order, into M[i]
    and y[i] (_normal_equations and _normal_equations_rows)."""
    s0 = su = sv = suu = suv = svv = 0.0
    y0 = y1 = y2 = 0.0
    for k in range(Hz.shape[1]):
        if sel[r, k]:
            h, u, v = Hz[n, k], A1[k, 1], A1[k, 2]
            y0 += h * A1[k, 0]
            y1 += h * u
            y2 += h * v
            s0 += A1[k, 0] * A1[k, 0]
            su += A1[k, 0] * u
            sv += A1[k, 0] * v
            suu += u * u
            suv += u * v
            svv += v * v
    M[i, 0, 0], M[i, 0, 1], M[i, 0, 2] = s0, su, sv
    M[i, 1, 0], M[i, 1, 1], M[i, 1, 2] = su, suu, suv
    M[i, 2, 0], M[i, 2, 1], M[i, 2, 2] = sv, suv, svv
    y[i, 0], y[i, 1], y[i, 2] = y0, y1, y2


@njit(cache=True)
def _trimmed_selection_rows(Hz: np.ndarray, plane: np.ndarray, valid: np.ndarray, keep_n: np.ndarray,
                            rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For row rows[r] of (N, m) Hz / valid / keep_n (and row r of the (len(rows), m) plane): the
    `keep_n` valid bins of smallest |Hz - plane| (the LTS C-step's kept set), read in place (no copies
    of the active rows). Where the keep_n-th and the next smallest residual tie, or a residual is NaN,
    the set depends on how a sort breaks ties: such rows are flagged (`undecided`) for np.argsort to
    decide, as the reference does."""
    R = rows.size
    m = Hz.shape[1]
    sel = np.zeros((R, m), dtype=np.bool_)
    undecided = np.zeros(R, dtype=np.bool_)
    res = np.empty(m)
    buf = np.empty(m)
    for r in range(R):
        n = rows[r]
        kn = keep_n[n]
        cnt = 0
        nan = False
        for k in range(m):
            if valid[n, k]:
                e = abs(Hz[n, k] - plane[r, k])
                nan |= np.isnan(e)
                res[k] = e
                buf[cnt] = e
                cnt += 1
        if kn <= 0 or cnt == 0:
            continue
        if nan:
            undecided[r] = True
            continue
        if kn >= cnt:  # every valid bin ranks below keep_n
            for k in range(m):
                sel[r, k] = valid[n, k]
            continue
        t = _kth_smallest(buf, cnt, kn - 1)
        if buf[kn:cnt].min() == t:
            undecided[r] = True
            continue
        for k in range(m):
            if valid[n, k] and res[k] <= t:
                sel[r, k] = True
    return sel, undecided


@njit(cache=True)
def _normal_equations_rows(Hz: np.ndarray, sel: np.ndarray, A1: np.ndarray, rows: np.ndarray, w: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The C-step's refit of rows `rows` of (N, m) Hz read in place: per row r, the normal equations
    over its selected bins sel[r] (summed as _normal_equations sums them: bit-identical), and whether
    the kept set changed from w[rows[r]], which it then replaces. Returns (M, y, changed)."""
    R = rows.size
    m = Hz.shape[1]
    changed = np.zeros(R, dtype=np.bool_)
    M = np.empty((R, 3, 3))
    y = np.empty((R, 3))
    for r in range(R):
        n = rows[r]
        _row_normal_equations(Hz, n, sel, r, A1, M, y, r)
        for k in range(m):
            if sel[r, k] != w[n, k]:
                changed[r] = True
                w[n, k] = sel[r, k]
    return M, y, changed


@njit(cache=True, nogil=True)
def _kth_smallest_in(a: np.ndarray, lo: int, hi: int, k: int) -> float:
    """The k-th smallest (0-based) of a[:n] given that a[lo:hi + 1] holds it and every value before lo
    (after hi) is below (not below) the ones in it: quickselect (median-of-three pivot) on a[lo:hi + 1]."""
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < a[lo]:
            a[mid], a[lo] = a[lo], a[mid]
        if a[hi] < a[lo]:
            a[hi], a[lo] = a[lo], a[hi]
        if a[hi] < a[mid]:
            a[hi], a[mid] = a[mid], a[hi]
        pivot = a[mid]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


@njit(cache=True, nogil=True)
def _kth_smallest(a: np.ndarray, n: int, k: int) -> float:
    """The k-th smallest (0-based) of a[:n], by quickselect (reorders a[:n]: afterwards a[k+1:n] >= it)."""
    return _kth_smallest_in(a, 0, n - 1, k)


@njit(cache=True, nogil=True)
def _disc_plane(coef: np.ndarray, A1: np.ndarray, mode: int) -> np.ndarray:
    """(N, m) a + b du + c dv at the disc's bins, summed in the order `mode` names (_plane_mode)."""
    N, m = coef.shape[0], A1.shape[0]
    out = np.empty((N, m))
    for n in range(N):
        c0, c1, c2 = coef[n, 0], coef[n, 1], coef[n, 2]
        for k in range(m):
            if mode == 1:
                out[n, k] = (c0 * A1[k, 0] + c2 * A1[k, 2]) + c1 * A1[k, 1]
            else:
                out[n, k] = (c0 * A1[k, 0] + c1 * A1[k, 1]) + c2 * A1[k, 2]
    return out


@njit(cache=True, nogil=True)
def _disc_roughness(Hz: np.ndarray, valid: np.ndarray, coef: np.ndarray, A1: np.ndarray, mode: int) -> np.ndarray:
    """Per row n: max over the disc's valid bins of |Hz - plane| (0 where none; NaN where the plane is
    NaN), the plane of coef[n] summed as np.einsum sums it (`mode` 1 or 2 of _plane_mode): the same
    values as np.abs(np.where(valid, Hz - einsum(coef, A1), 0.0)).max(axis=-1)."""
    N, m = Hz.shape
    out = np.zeros(N)
    for n in range(N):
        c0, c1, c2 = coef[n, 0], coef[n, 1], coef[n, 2]
        acc = 0.0
        for k in range(m):
            if valid[n, k]:
                if mode == 1:
                    p = (c0 * A1[k, 0] + c2 * A1[k, 2]) + c1 * A1[k, 1]
                else:
                    p = (c0 * A1[k, 0] + c1 * A1[k, 1]) + c2 * A1[k, 2]
                e = abs(Hz[n, k] - p)
                if np.isnan(e):
                    acc = np.nan
                    break
                if e > acc:
                    acc = e
        out[n] = acc
    return out


_PLANE_MODE: list[int] = []


def _plane_mode() -> int:
    """How this machine's numpy sums np.einsum("...i,ki->...k", coef, A1) (a 3-term dot product whose
    order numpy's SIMD dispatch picks): 1 = (c0 a0 + c2 a2) + c1 a1 (the reduction of a 4-lane vector,
    measured with numpy's AVX2 / X86_V3 loops), 2 = (c0 a0 + c1 a1) + c2 a2 (left to right), found
    once per process by comparing _disc_plane with einsum bit for bit on random inputs; 0 where
    neither agrees: the LTS step and the roughness then use einsum's own plane."""
    if not _PLANE_MODE:
        rng = np.random.default_rng(12345)
        A1 = np.column_stack([np.ones(4096), rng.normal(size=4096) * 3, rng.normal(size=4096) * 3])
        A1[::7, 1] = 0.0
        A1[::5, 2] = 0.0
        coef = rng.normal(size=(64, 3)) * np.array([2.0, 0.3, 0.3])
        ref = np.einsum("...i,ki->...k", coef, A1)
        mode = 0
        for cand in (1, 2):
            if np.array_equal(_disc_plane(coef, A1, cand), ref):
                mode = cand
                break
        _PLANE_MODE.append(mode)  # two threads racing here append the same mode: [0] is it
    return _PLANE_MODE[0]


@njit(cache=True, nogil=True)
def _lts_step_rows(Hz: np.ndarray, coef: np.ndarray, A1: np.ndarray, mode: int, plane: np.ndarray,
                   valid: np.ndarray, keep_n: np.ndarray, rows: np.ndarray, t_prev: np.ndarray,
                   w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One C-step of the rows `rows` of (N, m) Hz / valid read in place: per row n, the plane of coef[n]
    at the disc's bins (summed as np.einsum sums it, `mode` of _plane_mode; mode 0: row r of `plane`,
    einsum's), the `keep_n[n]` valid bins of smallest |Hz - plane| (_trimmed_selection_rows' set: the
    k-th smallest residual by quickselect, first partitioned around the row's previous threshold
    t_prev[n], which it then updates), the normal equations over them (_row_normal_equations: the same
    sums in the same order) and whether the set changed from w[n], which it then replaces. Rows where
    a tie at the keep_n-th residual or a NaN leaves the set to how a sort breaks ties are flagged
    `undecided` (M, y, changed and w not set): the caller ranks them with np.argsort, as the reference.
    Returns (M, y, changed, undecided)."""
    R = rows.size
    m = Hz.shape[1]
    M = np.zeros((R, 3, 3))
    y = np.zeros((R, 3))
    changed = np.zeros(R, dtype=np.bool_)
    undecided = np.zeros(R, dtype=np.bool_)
    sel = np.zeros((1, m), dtype=np.bool_)
    res = np.empty(m)
    buf = np.empty(m)
    for r in range(R):
        n = rows[r]
        kn = keep_n[n]
        c0, c1, c2 = coef[n, 0], coef[n, 1], coef[n, 2]
        cnt = 0
        nan = False
        for k in range(m):
            if valid[n, k]:
                if mode == 1:
                    p = (c0 * A1[k, 0] + c2 * A1[k, 2]) + c1 * A1[k, 1]
                elif mode == 2:
                    p = (c0 * A1[k, 0] + c1 * A1[k, 1]) + c2 * A1[k, 2]
                else:
                    p = plane[r, k]
                e = abs(Hz[n, k] - p)
                nan |= np.isnan(e)
                res[k] = e
                buf[cnt] = e
                cnt += 1
        if cnt > 0 and kn > 0 and nan:
            undecided[r] = True
            continue
        if kn <= 0 or cnt == 0:  # nothing kept
            for k in range(m):
                sel[0, k] = False
        elif kn >= cnt:  # every valid bin ranks below keep_n
            for k in range(m):
                sel[0, k] = valid[n, k]
        else:
            kk = kn - 1
            lo, hi = 0, cnt - 1
            tp = t_prev[n]
            if tp == tp:  # the previous threshold splits the residuals first (the result is the same)
                i = 0
                for j in range(cnt):
                    if buf[j] < tp:
                        buf[i], buf[j] = buf[j], buf[i]
                        i += 1
                if kk < i:
                    hi = i - 1
                else:
                    lo = i
            t = _kth_smallest_in(buf, lo, hi, kk)
            t_prev[n] = t
            c = 0
            for k in range(m):
                s = valid[n, k] and res[k] <= t
                sel[0, k] = s
                if s:
                    c += 1
            if c > kn:  # the keep_n-th and a later residual tie
                undecided[r] = True
                continue
        _row_normal_equations(Hz, n, sel, 0, A1, M, y, r)
        for k in range(m):
            if sel[0, k] != w[n, k]:
                changed[r] = True
                w[n, k] = sel[0, k]
    return M, y, changed, undecided


def _lts_keep(Hz: np.ndarray, plane: np.ndarray, valid: np.ndarray, keep_n: np.ndarray,
              rows: np.ndarray | None = None) -> np.ndarray:
    """(rank of |Hz - plane| along each row < keep_n) & valid, the rank by np.argsort (invalid bins
    ranked last), computed with a selection where ties cannot matter. Hz, valid (N, m), keep_n (N,);
    `rows` (default all) the rows to decide, plane (len(rows), m) at them; returns (len(rows), m)."""
    rows = np.arange(len(Hz)) if rows is None else rows
    keep_n = np.asarray(keep_n, np.int64)
    sel, undecided = _trimmed_selection_rows(Hz, plane, valid, keep_n, rows)
    und = np.nonzero(undecided)[0]
    if len(und):
        n = rows[und]
        res = np.where(valid[n], np.abs(Hz[n] - plane[und]), np.inf)
        rank = np.argsort(np.argsort(res, axis=1), axis=1)
        sel[und] = (rank < keep_n[n, None]) & valid[n]
    return sel


def _plane_fit(Hz: np.ndarray, sel: np.ndarray, A1: np.ndarray) -> np.ndarray:
    """(N, 3) plane coefficients (a, b, c) per row of (N, m) disc heights over the selected bins."""
    M, y = _normal_equations(Hz, sel, A1)
    return _solve3(M, y)


def _lts_plane_fit(Hz: np.ndarray, valid: np.ndarray, A1: np.ndarray, coverage: float, steps: int
                   ) -> np.ndarray:
    """Least trimmed squares by C-steps, started from the plain fit: keep the ceil(coverage * n) bins
    of smallest residual, refit, until the kept set stops changing or after `steps` C-steps. Each row
    is its own problem, so a row whose kept set stopped changing (a fixed point) leaves the iteration;
    the result is the one of iterating all rows together until all have stopped. A step is one kernel
    over the active rows (`_lts_step_rows`: the plane at the disc's bins, the kept set, its normal
    equations and whether it changed), read in place from C-ordered copies of Hz and valid (a row's
    bins contiguous); rows whose kept set a tie or a NaN leaves to np.argsort go through `_lts_keep`'s
    rank. The 3x3 solves stay numpy's batched LAPACK call."""
    Hz = np.ascontiguousarray(Hz)
    valid = np.ascontiguousarray(valid)
    coef = _plane_fit(Hz, valid, A1)
    keep_n = np.ceil(coverage * valid.sum(axis=1)).astype(np.int64)
    w = valid.copy()
    active = np.arange(len(Hz))
    mode = _plane_mode()
    t_prev = np.full(len(Hz), np.nan)  # each row's last trimming threshold: the next step's first pivot
    no_plane = np.zeros((0, Hz.shape[1]))
    for _ in range(steps):
        plane = no_plane if mode else np.einsum("...i,ki->...k", coef[active], A1)
        M, y, changed, undecided = _lts_step_rows(Hz, coef, A1, mode, plane, valid, keep_n, active, t_prev, w)
        und = np.nonzero(undecided)[0]
        if len(und):  # ties or NaN residuals: the kept set by np.argsort's rank, as the reference
            n = active[und]
            sel = _lts_keep(Hz, np.einsum("...i,ki->...k", coef[n], A1), valid, keep_n, n)
            M[und], y[und], changed[und] = _normal_equations_rows(Hz, sel, A1, n, w)
        coef[active] = _solve3(M, y)  # numpy's batched LAPACK solve, as the plain fit
        active = active[changed]
        if not len(active):
            break
    return coef


def slope_roughness(emap: ElevationMap, lander_diameter_m: float, cfg: HazardConfig = HazardConfig()
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per bin: slope (deg), roughness (m), and the known mask, from a robust plane over the lander disc."""
    h = np.where(emap.count >= cfg.min_samples_per_bin, emap.height_m, np.nan)
    disc, r = disc_offsets(lander_diameter_m / 2.0, emap.bin_m)
    hp = np.pad(h, r, constant_values=np.nan)
    win = sliding_window_view(hp, (2 * r + 1, 2 * r + 1))  # (nv, nu, k, k)
    H = win[..., disc]  # (nv, nu, m)
    di, dj = np.mgrid[-r:r + 1, -r:r + 1]
    dv = di[disc] * emap.bin_m
    du = dj[disc] * emap.bin_m
    valid = np.isfinite(H)
    nval = valid.sum(axis=2)
    known = nval >= 3
    if cfg.min_disc_coverage is not None:
        known &= np.isfinite(h) & (nval >= cfg.min_disc_coverage * disc.sum())
    if cfg.max_data_gap_m is not None:
        # every point of the footprint within max_data_gap_m of a bin with data (outside the map: none),
        # so a hazard of that radius cannot lie between the samples unseen
        has = np.pad(np.isfinite(h), 1, constant_values=False)
        gap = ndimage.distance_transform_edt(~has)[1:-1, 1:-1] * emap.bin_m
        gwin = sliding_window_view(np.pad(gap, r, constant_values=np.inf), (2 * r + 1, 2 * r + 1))[..., disc]
        known &= gwin.max(axis=2) <= cfg.max_data_gap_m + 1e-9
    Hz = np.where(valid, H, 0.0)
    A1 = np.stack([np.ones_like(du), du, dv], axis=1)  # (m, 3)
    rows = (-1, Hz.shape[-1])
    Hz_rows = np.ascontiguousarray(Hz.reshape(rows))  # a disc's bins contiguous (the kernels' rows)
    valid_rows = np.ascontiguousarray(valid.reshape(rows))
    if cfg.robust == "lts":
        coef_rows = _lts_plane_fit(Hz_rows, valid_rows, A1, cfg.lts_coverage, cfg.lts_steps)
    else:
        coef_rows = _plane_fit(Hz_rows, valid_rows, A1)
    coef = coef_rows.reshape(*Hz.shape[:-1], 3)
    mode = _plane_mode()
    if cfg.roughness_from != "max_sample" and mode:  # as the einsum branch below, in one pass (same bits)
        rough = _disc_roughness(Hz_rows, valid_rows, coef_rows, A1, mode).reshape(Hz.shape[:-1])
    elif cfg.roughness_from == "max_sample" and emap.height_max_m is not None and emap.offset_max_m is not None:
        plane = np.einsum("...i,ki->...k", coef, A1)  # the fitted plane at the disc's bin centres
        # the highest and the lowest *sample* of each bin against the plane (evaluated where the sample
        # lies): the tallest protrusion (or deepest hole) the lander's footprint would meet, not its
        # bin-averaged value
        def disc_of(a):
            a = np.where(np.isfinite(h), a, np.nan)  # same bins as the plane fit
            return np.nan_to_num(sliding_window_view(np.pad(a, r, constant_values=np.nan),
                                                     (2 * r + 1, 2 * r + 1))[..., disc])
        b_, c_ = coef[..., 1:2], coef[..., 2:3]
        top = disc_of(emap.height_max_m) - plane - b_ * disc_of(emap.offset_max_m[0]) - c_ * disc_of(emap.offset_max_m[1])
        bot = plane + b_ * disc_of(emap.offset_min_m[0]) + c_ * disc_of(emap.offset_min_m[1]) - disc_of(emap.height_min_m)
        rough = np.where(valid, np.maximum(top, bot), 0.0).max(axis=2)
    else:
        res = np.where(valid, Hz - np.einsum("...i,ki->...k", coef, A1), 0.0)
        rough = np.abs(res).max(axis=2)
    slope = np.degrees(np.arctan(np.hypot(coef[..., 1], coef[..., 2])))
    known &= np.isfinite(slope)
    if cfg.holes_are_hazards and emap.hole_depth_m is not None and np.isfinite(emap.hole_depth_m).any():
        # a footprint holding a hole is as rough as the hole is deep (at least the window's lower bound)
        hole_r = ndimage.maximum_filter(np.nan_to_num(emap.hole_depth_m, nan=0.0), footprint=disc,
                                        mode="constant", cval=0.0)
        rough = np.where(hole_r > 0, np.maximum(rough, hole_r), rough)
    return np.where(known, slope, np.nan), np.where(known, rough, np.nan), known


def exceedance(slope_deg: np.ndarray, roughness_m: np.ndarray, cfg: HazardConfig) -> np.ndarray:
    """The detector's hazard decision per bin, before the lander-size dilation: roughness or slope at
    or over its threshold (a protrusion as tall as the tolerance is a hazard: the paper counts
    radius >= 0.5 m as hazards). Unknown bins (NaN) do not exceed."""
    known = np.isfinite(slope_deg) & np.isfinite(roughness_m)
    return known & ((np.nan_to_num(roughness_m, nan=0.0) >= cfg.roughness_threshold_m)
                    | (np.nan_to_num(slope_deg, nan=0.0) >= cfg.slope_threshold_deg))


def dilation_radius(cfg: HazardConfig, lander_diameter_m: float) -> float:
    """The cost map's dilation radius (m): the configured one, else the lander radius."""
    return lander_diameter_m / 2.0 if cfg.dilation_radius_m is None else float(cfg.dilation_radius_m)


def cost_map(slope_deg: np.ndarray, roughness_m: np.ndarray, bin_m: float, cfg: HazardConfig,
             lander_diameter_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Cost and safety maps from slope and roughness (NaN: unknown)."""
    known = np.isfinite(slope_deg) & np.isfinite(roughness_m)
    cost = roughness_m / cfg.roughness_threshold_m + slope_deg / cfg.slope_threshold_deg
    exceed = exceedance(slope_deg, roughness_m, cfg)
    disc, _ = disc_offsets(dilation_radius(cfg, lander_diameter_m), bin_m)
    dil = ndimage.binary_dilation(exceed, structure=disc) if exceed.any() else exceed
    cost = np.where(dil, 2.0, np.where(known, cost, np.nan))
    safety = np.full(cost.shape, UNKNOWN, np.int8)
    safety[known & ~dil] = SAFE
    safety[dil] = UNSAFE
    return cost, safety


@dataclass(frozen=True)
class HazardMaps:
    frame: MapFrame
    elevation: ElevationMap
    slope_deg: np.ndarray
    roughness_m: np.ndarray
    cost: np.ndarray
    safety: np.ndarray  # int8: 0 safe, 1 unsafe, 2 unknown
    lander_diameter_m: float
    exceeds: np.ndarray | None = None  # the detector's own per-bin hazard decision before dilation
    dilation_radius_m: float = float("nan")  # the cost map's dilation radius (NaN: not said)

    def arrays(self) -> dict[str, np.ndarray]:
        e = self.elevation
        extra = {} if e.height_max_m is None else {"height_max_m": e.height_max_m, "height_min_m": e.height_min_m}
        if e.hole_depth_m is not None:
            extra["hole_depth_m"] = e.hole_depth_m
        if self.exceeds is not None:
            extra["exceeds"] = np.asarray(self.exceeds, bool)
        return {"height_m": e.height_m, "count": e.count, **extra, "n_rejected": np.array(e.n_rejected),
                "slope_deg": self.slope_deg,
                "roughness_m": self.roughness_m, "cost": self.cost, "safety": self.safety,
                "u_centres_m": e.u_centres, "v_centres_m": e.v_centres, "bin_m": np.array(e.bin_m),
                "frame_origin_m": self.frame.origin_m, "frame_e_u": self.frame.e_u,
                "frame_e_v": self.frame.e_v, "frame_normal": self.frame.normal,
                "lander_diameter_m": np.array(self.lander_diameter_m),
                "dilation_radius_m": np.array(self.dilation_radius_m)}


def detect_hazards(points_mrf: np.ndarray, frame: MapFrame, extent: tuple[float, float, float, float],
                   cfg: HazardConfig = HazardConfig()) -> HazardMaps:
    emap = elevation_map(frame.to_map(points_mrf), cfg.bin_m, extent, cfg.height_window_m)
    slope, rough, _ = slope_roughness(emap, cfg.lander_diameter_m, cfg)
    cost, safety = cost_map(slope, rough, cfg.bin_m, cfg, cfg.lander_diameter_m)
    return HazardMaps(frame, emap, slope, rough, cost, safety, cfg.lander_diameter_m,
                      exceedance(slope, rough, cfg), dilation_radius(cfg, cfg.lander_diameter_m))

