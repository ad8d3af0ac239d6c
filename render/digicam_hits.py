"""From the digicam's ray hits to radiance images (compiled kernels of render.digicam).

A cast returns, per chunk of windows, the sorted flat indices of the lattice rays that met their
window's light. Each hit is decoded to its window, lattice point (lu, lv) and pixel; a resolved
light's hit adds its weight to its pixel (`binned`); a small light's hits are merged per
quarter-pixel cell of their pixel at their flux-weighted mean position before the PSF splat.

The kernels reproduce, operation for operation and in the same order, the numpy reference they
replace (np.searchsorted to find the window, np.bincount to sum in hit order, np.unique to order
the merged cells by key = pixel * 16 + cell): the images are bit-identical. A pixel touched by a
small light gets a slot of 16 cells on its first hit; the slots are emitted in increasing key order.
"""
from __future__ import annotations

import ctypes
import math
from functools import lru_cache

import numpy as np
from numba import njit
from numba.extending import get_cython_function_address


@njit(cache=True, inline="always")
def _pixel_of(lu: int, lv: int, n: float, W: int, H: int) -> tuple[float, float, int, int]:
    """Lattice point -> focal-plane position (u, v) and its pixel (pj, pi), clipped to the image."""
    u = (lu + 0.5) / n - 0.5
    v = (lv + 0.5) / n - 0.5
    pj = min(max(int(math.floor(u + 0.5)), 0), W - 1)
    pi = min(max(int(math.floor(v + 0.5)), 0), H - 1)
    return u, v, pj, pi


@njit(cache=True, nogil=True)
def touch_small_pixels(idx, st, sel, lu0, lv0, nu, n_axis, frame, small, W, H, pix_id, touched, n_touched):
    """First pass over a chunk's hits (idx sorted, st the windows' first ray): give every pixel a small
    light's hit falls in a slot on its first touch (pix_id[flat] = slot, touched[slot] = flat).
    Returns the number of slots used."""
    HW = W * H
    g = 0
    for x in idx:
        while g + 1 < len(st) and st[g + 1] <= x:
            g += 1
        w = sel[g]
        if not small[w]:
            continue
        loc = x - st[g]
        _, _, pj, pi = _pixel_of(lu0[w] + loc % nu[w], lv0[w] + loc // nu[w], float(n_axis[w]), W, H)
        flat = frame[w] * HW + pi * W + pj
        if pix_id[flat] < 0:
            pix_id[flat] = n_touched
            touched[n_touched] = flat
            n_touched += 1
    return n_touched


@njit(cache=True, nogil=True)
def accumulate_hits(idx, st, sel, lu0, lv0, nu, n_axis, frame, weight, small, W, H, binned, pix_id,
                    cell_w, cell_u, cell_v, cell_n):
    """Second pass: resolved lights' weights into `binned` (flat frame*H*W); small lights' weight,
    weight * offset u and v into their pixel slot's quarter-pixel cell (slot * 16 + cell)."""
    HW = W * H
    g = 0
    for x in idx:
        while g + 1 < len(st) and st[g + 1] <= x:
            g += 1
        w = sel[g]
        loc = x - st[g]
        u, v, pj, pi = _pixel_of(lu0[w] + loc % nu[w], lv0[w] + loc // nu[w], float(n_axis[w]), W, H)
        flat = frame[w] * HW + pi * W + pj
        wt = weight[w]
        if not small[w]:
            binned[flat] += wt
            continue
        ou = u - pj
        ov = v - pi
        cell = int(math.floor((ou + 0.5) * 4)) * 4 + int(math.floor((ov + 0.5) * 4))
        k = pix_id[flat] * 16 + min(max(cell, 0), 15)
        cell_w[k] += wt
        cell_u[k] += wt * ou
        cell_v[k] += wt * ov
        cell_n[k] += 1


@njit(cache=True, nogil=True)
def merged_cells(touched, n_touched, cell_w, cell_u, cell_v, cell_n, W, H):
    """The merged small-light samples in increasing key order (pixel, then cell): frame, u, v
    (focal-plane position: pixel + flux-weighted mean offset) and weight."""
    HW = W * H
    order = np.argsort(touched[:n_touched])
    m = 0
    for s in range(n_touched):
        for c in range(16):
            if cell_n[s * 16 + c] > 0:
                m += 1
    f = np.empty(m, np.int64)
    u = np.empty(m)
    v = np.empty(m)
    sw = np.empty(m)
    i = 0
    for s in order:
        flat = touched[s]
        for c in range(16):
            k = s * 16 + c
            if cell_n[k] > 0:
                f[i] = flat // HW
                u[i] = (flat % HW) % W + cell_u[k] / cell_w[k]
                v[i] = (flat % HW) // W + cell_v[k] / cell_w[k]
                sw[i] = cell_w[k]
                i += 1
    return f, u, v, sw


class HitAccumulator:
    """The images of one batch of exposures, built chunk by chunk from the casts' hits."""

    def __init__(self, plan: dict, W: int, H: int, pix_id: np.ndarray | None = None):
        """`pix_id`: a reusable int64 scratch of at least B*H*W entries, all -1 (left so by `release`)."""
        self.p = plan
        self.W, self.H = W, H
        size = plan["B"] * W * H
        self.binned = np.zeros(size)
        self.pix_id = pix_id if pix_id is not None and len(pix_id) >= size else np.full(size, -1, np.int64)
        self.touched = np.empty(size, np.int64)  # a slot per pixel at most
        self.n_touched = 0
        self.cells = [np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, np.int64)]  # w, w*du, w*dv, count

    def _grow_cells(self) -> None:
        """Room for the cells of every slot in use (amortised doubling)."""
        cap = len(self.cells[0]) // 16
        if self.n_touched <= cap:
            return
        new = max(2 * cap, self.n_touched, 1024)
        self.cells = [np.concatenate([a, np.zeros(16 * (new - cap), a.dtype)]) for a in self.cells]

    def add(self, idx: np.ndarray, sel: np.ndarray, counts: np.ndarray) -> None:
        """The hits `idx` (sorted flat ray indices) of a cast of windows `sel` (rays per window `counts`)."""
        p, W, H = self.p, self.W, self.H
        st = np.cumsum(counts) - counts
        args = (idx, st, sel, p["lu0"], p["lv0"], p["nu"], p["n"], p["frame"])
        self.n_touched = touch_small_pixels(*args, p["small"], W, H, self.pix_id, self.touched, self.n_touched)
        self._grow_cells()
        accumulate_hits(*args, p["weight"], p["small"], W, H, self.binned, self.pix_id, *self.cells)

    def release(self) -> None:
        """Reset the pixel slots in the scratch (for the next batch)."""
        self.pix_id[self.touched[:self.n_touched]] = -1
        self.n_touched = 0

    def small_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(frame, u, v, weight) of the merged small-light samples, in key order."""
        return merged_cells(self.touched, self.n_touched, *self.cells, self.W, self.H)


@lru_cache(maxsize=1)
def scipy_ndtr():
    """scipy.special.ndtr's own C function for doubles (the one the ufunc loops over), callable from
    compiled code (passed as an argument, so the kernels stay cacheable)."""
    addr = get_cython_function_address("scipy.special.cython_special", "__pyx_fuse_1ndtr")
    return ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_double, ctypes.c_int)(addr)


@njit(cache=True, nogil=True)
def _pixel_weights(ndtr, c: float, s: float, k: int, size: int, out: np.ndarray) -> int:
    """The PSF core integrated over the 2k+1 pixels about c (Gaussian sigma s): out[b] =
    ndtr((p - c + 0.5) / s) - ndtr((p - c - 0.5) / s) for pixel p = p0 + b - k, 0 outside [0, size).
    Returns p0 = floor(c + 0.5)."""
    p0 = int(math.floor(c + 0.5))
    for b in range(2 * k + 1):
        p = p0 + b - k
        d = p - c
        out[b] = ndtr((d + 0.5) / s, 0) - ndtr((d - 0.5) / s, 0) if 0 <= p < size else 0.0
    return p0


@njit(cache=True, nogil=True)
def splat_psf(ndtr, f, u, v, w, s, k, W, H, out):
    """Accumulate samples (frame f, focal-plane point (u, v), weight w) blurred by the PSF core
    (sigma s px, 2k+1 pixels a side, each pixel's exact integral) into `out` (flat F*H*W, zero on
    entry): sample q adds w wy[a] wx[b] to pixel (i0 + a - k, j0 + b - k) (clipped to the image,
    where the weights are 0) in (sample, row, column) order: bit-identical to the numpy reference
    (ndtr on the offset arrays, then np.bincount of the outer products)."""
    HW = W * H
    wx = np.empty(2 * k + 1)
    wy = np.empty(2 * k + 1)
    for q in range(len(w)):
        j0 = _pixel_weights(ndtr, u[q], s, k, W, wx)
        i0 = _pixel_weights(ndtr, v[q], s, k, H, wy)
        base = f[q] * HW
        for a in range(2 * k + 1):
            ii = min(max(i0 + a - k, 0), H - 1)
            wa = w[q] * wy[a]
            for b in range(2 * k + 1):
                jj = min(max(j0 + b - k, 0), W - 1)
                out[base + ii * W + jj] += wa * wx[b]


@njit(cache=True, nogil=True)
def view_extent(ok, cu, cv, big):
    """Per column m of ok (G, M): the least and largest u and v of the coarse-grid points cu, cv (G,)
    with ok[:, m] (big / -big where none), i.e. np.where(ok, cu, big).min(axis=0) and its kin."""
    G, M = ok.shape
    out = np.empty((M, 4))
    for m in range(M):
        u0, u1, v0, v1 = big, -big, big, -big
        for g in range(G):
            if ok[g, m]:
                u0 = min(u0, cu[g])
                u1 = max(u1, cu[g])
                v0 = min(v0, cv[g])
                v1 = max(v1, cv[g])
        out[m, 0], out[m, 1], out[m, 2], out[m, 3] = u0, u1, v0, v1
    return out
