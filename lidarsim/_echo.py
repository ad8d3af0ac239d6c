"""A pulse's echo (numba, the per-pulse steps _fused.pulse_chain inlines): each sub-ray's received
power and cell range extent (the lidar equation), the pulse's segment plan, and the noise-free
waveform of a segment sampled sub-ray by sub-ray over each echo's own support, the box edges read
from the edge lattice (edge_lattice, edge_add). Semantics: lidarsim/waveform.py, docs/lidar.md."""
from __future__ import annotations

import functools
import math

import numpy as np

from hdtsim.lidarsim._numba import numba

_SQRT2PI = math.sqrt(2.0 * math.pi)
_SQRT_PI_2 = math.sqrt(math.pi / 2.0)
ERF_SATURATED = 6.0  # |z| beyond this many sigmas: erf(z / sqrt 2) = +-1 to 2e-9


# ------------------------------------------------------------------------------ the lidar equation
@numba.njit(cache=True, inline="always")
def power_extent_one(R, ci, rho, j, beam):
    """(P, extent) of sub-ray j (beam: BeamParams) with range R, |cos incidence| ci and reflectance
    rho: P = k_pow w_j rho cos(a) exp(-atm_k R) / R^2 (k_pow = P_t A_r eta / pi; 0 for a range beyond
    r_gate or not > 0), extent = min(R tan(a) cell_width_j, max_extent) with cos(a) clipped to
    [1e-3, 1] (waveform.received_power_w / cell_range_extent_m)."""
    c = min(max(ci, 1e-3), 1.0)
    ext = min(R * math.sqrt(1.0 - c * c) / c * beam.cell_width[j], beam.max_extent)
    pw = 0.0
    if R > 0.0 and R <= beam.r_gate:
        pw = beam.k_pow * beam.weight[j] * rho * ci / (R * R)
        atm_k = beam.atm_k
        if atm_k > 0.0:
            pw *= math.exp(-atm_k * R)
    return pw, ext


# ------------------------------------------------------------------------------ the segment plan
@numba.njit(cache=True, inline="always")
def plan_pulse(rng, pw, ext, N, wave, tlo, thi, tpk, tj, sj, gb, gl, gn):
    """The segments of one pulse (its N sub-rays' range, power, extent at rng, pw, ext; wave:
    WaveformParams): the contributing sub-rays (finite range, power > 0, spread peak >= floor_w / N),
    sorted by the start of their support (stable), grouped into segments wherever the next support
    starts after every earlier one ended; a segment whose summed sub-ray peaks (an upper bound of its
    noise-free maximum) is below drop_w is dropped (it cannot give a detection). The kept sub-rays' j
    in support order go to sj, per kept segment its first bin, length and sub-ray count to gb, gl, gn
    (tlo, thi, tpk, tj: scratch, >= N). Returns (number of kept sub-rays, number of kept segments)."""
    sig = wave.sigma
    pad = wave.pad
    bm = wave.bin_m
    floor_w = wave.floor_w
    drop_w = wave.drop_w
    m = 0
    for j in range(N):
        r = rng[j]
        pp = pw[j]
        if not (np.isfinite(r) and pp > 0.0):
            continue
        a = ext[j]
        peak = pp * min(1.0, sig * _SQRT2PI / max(a, 1e-300))
        if peak < floor_w / N:
            continue
        lo = r - a / 2 - pad
        k = m
        while k > 0 and tlo[k - 1] > lo:  # insertion sort, stable
            tlo[k] = tlo[k - 1]
            thi[k] = thi[k - 1]
            tpk[k] = tpk[k - 1]
            tj[k] = tj[k - 1]
            k -= 1
        tlo[k] = lo
        thi[k] = r + a / 2 + pad
        tpk[k] = peak
        tj[k] = j
        m += 1
    i = 0
    ns = 0
    ng = 0
    while i < m:
        s0 = i
        run_hi = thi[i]
        psum = tpk[i]
        i += 1
        while i < m and tlo[i] <= run_hi:
            run_hi = max(run_hi, thi[i])
            psum += tpk[i]
            i += 1
        if psum < drop_w:
            continue
        b0 = np.int64(math.floor(tlo[s0] / bm))
        gb[ng] = b0
        gl[ng] = np.int64(math.ceil(run_hi / bm)) - b0 + 1
        gn[ng] = i - s0
        for q in range(s0, i):
            sj[ns] = tj[q]
            ns += 1
        ng += 1
    return ns, ng


# ------------------------------------------------------------------------------ waveform sampling
@numba.njit(cache=True, boundscheck=False, inline="always")
def edge_add(w, i0, n, zs, c, h, T, D, zmin):
    """w[i0 + i] += c Phi(zs + i h) for i < n, from the edge lattice (edge_lattice: T = Phi and
    D = phi on z = zmin + (col + row / Q) h): the nearest row, then the second-order Taylor step
    Phi(z + e) = Phi(z) + phi(z) e (1 - z e / 2) over |e| <= h / 2Q (error <= (h / 2Q)^3 / 6 max|phi''|
    = 4e-10 at h = 0.47, Q = 128)."""
    Q = T.shape[0] - 1
    u = (zs - zmin) / h
    j = np.int64(math.floor(u))
    fr = u - j
    m = np.int64(fr * Q + 0.5)
    e = (fr - m / Q) * h
    z0 = zmin + (j + m / Q) * h
    Tm = T[m]
    Dm = D[m]
    ju = np.uint64(j)
    iu = np.uint64(i0)
    for i in range(np.uint64(n)):
        w[iu + i] += c * (Tm[ju + i] + Dm[ju + i] * e * (1.0 - 0.5 * e * (z0 + np.float64(i) * h)))


@numba.njit(cache=True, boundscheck=False, inline="always")
def sample_subray(w, dif, base, end, r, a, p, wave):
    """Add one sub-ray's echo (range r, cell extent a, power p; wave: WaveformParams) to w over its
    support [floor(lo / bm), ceil(hi / bm)] (absolute bins, w[base + k]): the pulse convolved with the
    box of the cell's range extent, h(r) = P s sqrt(2 pi) / a [Phi((r - R + a/2) / s) - Phi((r - R - a/2) / s)].
    A box narrower than box_as_gauss sigmas is a Gaussian of variance s^2 + a^2/12 (same energy),
    evaluated by the exact recurrence g_{k+1} = g_k q_k, q_{k+1} = q_k e^{-h^2} (h = bm / s_e: two
    multiplications a bin instead of an exp; relative error ~ k ulp). A wider box's two edges read Phi
    from the edge lattice (edge_add: error <= 4e-10), its plateau (both erf terms saturated) goes to
    the difference array dif (same indexing; entries at or past `end`, the segment's end, are not
    written: the plateau's running sum stops there; close_segment adds it)."""
    sig = wave.sigma
    pad = wave.pad
    bm = wave.bin_m
    T = wave.lattice_phi
    D = wave.lattice_pdf
    zmin = wave.lattice_zmin
    inv_bm = 1.0 / bm
    lo = r - a / 2 - pad
    hi = r + a / 2 + pad
    k0 = np.int64(math.floor(lo * inv_bm))
    k1 = np.int64(math.ceil(hi * inv_bm))
    if a < wave.box_as_gauss * sig:  # a narrow box: a Gaussian of variance s^2 + a^2/12 (same energy)
        inv_se = 1.0 / math.sqrt(sig * sig + a * a / 12.0)
        h = bm * inv_se
        x0 = (k0 * bm - r) * inv_se
        gk = p * sig * inv_se * math.exp(-0.5 * x0 * x0)
        cq = math.exp(-h * h)
        qk = math.exp(-x0 * h - 0.5 * h * h)
        iu = np.uint64(base + k0)
        for n in range(np.uint64(k1 - k0 + 1)):
            w[iu + n] += gk
            gk *= qk
            qk *= cq
        return
    # h(r) = c2 [Phi(z1) - Phi(z2)], z1 = (r - R + a/2) / s, z2 = (r - R - a/2) / s: the leading edge on
    # its window up to where Phi(z1) saturates (z1 > ERF_SATURATED, then 1 through the difference
    # array), the trailing edge from where Phi(z2) leaves 0 (z2 >= -ERF_SATURATED)
    sat = ERF_SATURATED * sig
    h = bm / sig
    c2 = 2.0 * p * sig * _SQRT_PI_2 / a
    p0 = np.int64(math.floor((r - a / 2 + sat) * inv_bm)) + 1  # first bin with Phi(z1) = 1
    p1 = np.int64(math.ceil((r + a / 2 - sat) * inv_bm)) - 1  # last bin with Phi(z2) = 0
    e1 = min(p0, k1 + 1)
    edge_add(w, base + k0, e1 - k0, (k0 * bm - r + a / 2) / sig, c2, h, T, D, zmin)
    if p0 <= k1:
        dif[base + p0] += c2
        if base + k1 + 1 < end:
            dif[base + k1 + 1] -= c2
    s1 = max(p1 + 1, k0)
    edge_add(w, base + s1, k1 - s1 + 1, (s1 * bm - r - a / 2) / sig, -c2, h, T, D, zmin)


@numba.njit(cache=True, inline="always")
def close_segment(w, dif, o, n):
    """Add the plateaus (the running sum of dif) to w[o:o+n]."""
    acc = 0.0
    for k in range(o, o + n):
        acc += dif[k]
        w[k] += acc


@functools.lru_cache(maxsize=8)
def edge_lattice(h: float, q: int = 128) -> tuple[np.ndarray, np.ndarray, float]:
    """(T, D, zmin): T[m, n] = Phi(z), D[m, n] = phi(z) at z = zmin + (n + m / q) h, zmin =
    -ERF_SATURATED - 2h, for the columns an edge window of sample_subray can reach (z up to
    ERF_SATURATED + 2h): the box edges of sample_subray on the bin lattice (edge_add)."""
    from scipy.special import ndtr

    zmin = -ERF_SATURATED - 2.0 * h
    nl = int(math.ceil((2 * ERF_SATURATED + 4 * h) / h)) + 2
    z = zmin + (np.arange(nl + 1)[None, :] + np.arange(q + 1)[:, None] / q) * h
    T = np.ascontiguousarray(ndtr(z))
    D = np.ascontiguousarray(np.exp(-0.5 * z * z) / _SQRT2PI)
    T.setflags(write=False)
    D.setflags(write=False)
    return T, D, float(zmin)
