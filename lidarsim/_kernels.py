"""Compiled (numba) inner loops of the LIDAR: the pose from the sled's rotation spline, sub-ray
generation, float64 hit refinement, the lidar equation and cell extents, segment planning, sparse
sampling of each sub-ray's echo over its own support only, peak detection restricted to the kept
segments, and the truth bookkeeping (echo <-> sub-ray assignment, per-echo and per-pulse part shares).

Semantics are those documented in lidarsim/waveform.py; these kernels only replace whole-array
numpy passes (which evaluated every sub-ray on every bin of its support with temporaries) by
one pass per sub-ray / per bin.
"""
from __future__ import annotations

import functools
import math
import os

import numba
import numpy as np

# numba's OpenMP layer spin-waits between parallel regions: next to Dr.Jit's own worker threads (and
# on a shared 2-core machine) that made the parallel kernels 2-4x SLOWER than one thread (measured,
# docs/lidar.md). The built-in work queue sleeps instead; NUMBA_THREADING_LAYER still overrides.
if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "workqueue"

_SQRT2 = math.sqrt(2.0)
_SQRT2PI = math.sqrt(2.0 * math.pi)
_SQRT_PI_2 = math.sqrt(math.pi / 2.0)
ERF_SATURATED = 6.0  # |z| beyond this many sigmas: erf(z / sqrt 2) = +-1 to 2e-9


@numba.njit(cache=True, inline="always")
def rising_crossing(w, lo, k, level):
    """The rising edge's crossing of `level` before the peak bin k, searched back from k down to bin
    lo (exclusive: the segment start or the previous echo's peak): the fractional bin index t with
    W(t) = level, from the log-parabola through the bins q-1, q, q+1 around the first bin q-1 below
    the level (exact for a Gaussian edge), or linear where a bin is <= 0 (noise). Returns -1.0 when
    the waveform does not fall below the level after lo (the edge is masked by the previous echo)."""
    q = k
    while q - 1 > lo and w[q - 1] >= level:
        q -= 1
    a = w[q - 1]
    if a >= level:
        return -1.0
    b = w[q]
    c = w[q + 1]
    t = -1.0 + (level - a) / (b - a) if b > a else 0.0  # linear, the fallback
    if a > 0.0 and c > 0.0:
        ym = math.log(a)
        y0 = math.log(b)
        yp = math.log(c)
        yl = math.log(level)
        bb = 0.5 * (yp - ym)
        cc = 0.5 * (yp + ym) - y0
        dd = y0 - yl  # >= 0; solve cc t^2 + bb t + dd = 0 for t in [-1, 0]
        if abs(cc) < 1e-12 * (abs(bb) + 1e-300):
            tq = -dd / bb if bb > 0 else 1.0
        else:
            disc = bb * bb - 4.0 * cc * dd
            tq = 1.0
            if disc >= 0.0:
                sq = math.sqrt(disc)
                r1 = (-bb + sq) / (2.0 * cc)
                r2 = (-bb - sq) / (2.0 * cc)
                if -1.0 - 1e-9 <= r1 <= 1e-9:
                    tq = r1
                elif -1.0 - 1e-9 <= r2 <= 1e-9:
                    tq = r2
        if -1.0 - 1e-9 <= tq <= 1e-9:
            t = tq
    return q + t


@numba.njit(cache=True, inline="always")
def segment_peaks(w, o, e, bin0, lo_prev, thr, half, wlen_half, noise, prom_frac, bm, timing, cfd_fraction, sig,
                  out_rng, out_amp, n):
    """The echoes of one segment w[o:e] (absolute range bin of w[o]: bin0), appended to out_rng /
    out_amp from index n; returns the new count. See find_peaks."""
    tiny = 1e-300
    cfd_off = sig * math.sqrt(-2.0 * math.log(cfd_fraction))
    lo = o if lo_prev < 0 else lo_prev
    for k in range(o + 1, e - 1):
        x = w[k]
        if x <= thr or x <= w[k - 1] or x < w[k + 1]:
            continue
        ok = True
        for q in range(max(o, k - half), min(e, k + half + 1)):
            if w[q] > x:
                ok = False
                break
        if not ok:
            continue
        i_min = max(o, k - wlen_half)
        i_max = min(e - 1, k + wlen_half)
        lmin = x
        q = k
        while q >= i_min and w[q] <= x:
            if w[q] < lmin:
                lmin = w[q]
            q -= 1
        rmin = x
        q = k
        while q <= i_max and w[q] <= x:
            if w[q] < rmin:
                rmin = w[q]
            q += 1
        prom = x - max(lmin, rmin)
        if prom < max(3.0 * noise, prom_frac * x):
            continue
        lm = math.log(max(w[k - 1], tiny))
        l0 = math.log(max(x, tiny))
        lp = math.log(max(w[k + 1], tiny))
        den = lm - 2.0 * l0 + lp
        d = 0.5 * (lm - lp) / den if den < 0 else 0.0
        d = min(1.0, max(-1.0, d))
        a_pk = math.exp(l0 - 0.25 * (lm - lp) * d)
        r = (bin0 + (k - o) + d) * bm
        if timing == 1:
            tc = rising_crossing(w, lo, k, cfd_fraction * a_pk)
            if tc >= 0.0:
                r = (bin0 + (tc - o)) * bm + cfd_off
        elif timing == 2:
            tc = rising_crossing(w, lo, k, thr)
            if tc >= 0.0:
                r = (bin0 + (tc - o)) * bm + sig * math.sqrt(2.0 * math.log(max(a_pk / thr, 1.0)))
        out_rng[n] = r
        out_amp[n] = a_pk
        n += 1
        lo = k
    return n


@numba.njit(cache=True)
def find_peaks(w, seg_offset, seg_len, seg_bin0, seg_pulse, thr, half, wlen_half, noise, prom_frac, bm,
               timing=0, cfd_fraction=0.5, sig=0.0):
    """Echoes of every segment: samples above thr that are the maximum within +-half bins (inside
    their segment; a segment's first and last samples are never echoes), with a prominence (as
    scipy.signal.peak_prominences over a window of +-wlen_half bins, clipped to the segment)
    >= max(3 noise, prom_frac * height); amplitude A by the three-point log-parabola. Range by the
    timing discriminator (timing 0 = peak: the log-parabola vertex; 1 = cfd: the rising edge's
    crossing r_c of cfd_fraction * A, range r_c + sig sqrt(-2 ln cfd_fraction); 2 = leading edge:
    the crossing r_c of thr, range r_c + sig sqrt(2 ln(A / thr)), the walk corrected), the crossing
    searched back to the previous echo's peak of the segment (none there: the peak's range).

    Returns (row, range_m, amplitude_w, seg, n)."""
    cap = len(w) // 2 + 1
    row = np.empty(cap, np.int64)
    rng = np.empty(cap)
    amp = np.empty(cap)
    sg = np.empty(cap, np.int64)
    n = 0
    for g in range(len(seg_offset)):
        o = seg_offset[g]
        n1 = segment_peaks(w, o, o + seg_len[g], seg_bin0[g], -1, thr, half, wlen_half, noise, prom_frac, bm,
                           timing, cfd_fraction, sig, rng, amp, n)
        for i in range(n, n1):
            row[i] = seg_pulse[g]
            sg[i] = g
        n = n1
    return row, rng, amp, sg, n


# ------------------------------------------------------------------------------ rays and casting
@numba.njit(cache=True, inline="always")
def beam_axes_l(az, el):
    """Boresight b and the beam's transverse axes e_az, e_el in L (lidarsim.beam.subray_directions_l)."""
    sa, ca = math.sin(az), math.cos(az)
    se, ce = math.sin(el), math.cos(el)
    return sa * ce, se, ca * ce, ca, 0.0, -sa, -se * sa, ce, -se * ca


@numba.njit(cache=True, parallel=True)
def beam_axes_mrf(az, el, R, org, origin_render):
    """Per pulse the boresight and transverse axes rotated into the MRF, (P, 3) float64 each (a sub-
    ray's direction is normalise(b + u e_az + v e_el) with its transverse offset (u, v)), and the
    float32 per-pulse rays Mitsuba expands into sub-rays inside its kernel: (12, P) = origin (render
    frame), b, e_az, e_el."""
    P = len(az)
    B = np.empty((P, 3))
    A = np.empty((P, 3))
    E = np.empty((P, 3))
    f32 = np.empty((12, P), np.float32)
    for p in numba.prange(P):
        b0, b1, b2, a0, a1, a2, e0, e1, e2 = beam_axes_l(az[p], el[p])
        for c in range(3):
            B[p, c] = R[p, c, 0] * b0 + R[p, c, 1] * b1 + R[p, c, 2] * b2
            A[p, c] = R[p, c, 0] * a0 + R[p, c, 1] * a1 + R[p, c, 2] * a2
            E[p, c] = R[p, c, 0] * e0 + R[p, c, 1] * e1 + R[p, c, 2] * e2
            f32[c, p] = org[p, c] - origin_render[c]
            f32[3 + c, p] = B[p, c]
            f32[6 + c, p] = A[p, c]
            f32[9 + c, p] = E[p, c]
    return B, A, E, f32


@numba.njit(cache=True, inline="always")
def refine_one(o0, o1, o2, d0, d1, d2, tf, s, prim, kind, sph_c, sph_r, pl_n, pl_d, face_offset, face_v0, face_n):
    """The float64 re-solution of one float32 hit (t = tf on shape s, primitive prim) of the unit ray
    o + t d against the primitive it hit. Returns (t, |cos incidence|)."""
    kd = kind[s]
    if kd == 1:  # sphere: the root nearest the float32 hit; n . d = (c . d + t) / |c + t d|
        c0 = o0 - sph_c[s, 0]
        c1 = o1 - sph_c[s, 1]
        c2 = o2 - sph_c[s, 2]
        b = c0 * d0 + c1 * d1 + c2 * d2
        rs = sph_r[s]
        disc = b * b - (c0 * c0 + c1 * c1 + c2 * c2 - rs * rs)
        if disc >= 0:
            sq = math.sqrt(disc)
            r1, r2 = -b - sq, -b + sq
            t = r1 if abs(r1 - tf) <= abs(r2 - tf) else r2
            return t, abs(b + t) / rs  # |c + t d| = rs at a root
        t = tf  # the float32 ray grazed a sphere the float64 ray misses: its closest approach
        q0, q1, q2 = c0 + t * d0, c1 + t * d1, c2 + t * d2
        return t, abs(b + t) / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    if kd == 2:  # the plane of the hit triangle
        f = min(max(face_offset[s] + np.int64(prim), 0), face_v0.shape[0] - 1)
        n0, n1, n2 = face_n[f, 0], face_n[f, 1], face_n[f, 2]
        den = n0 * d0 + n1 * d1 + n2 * d2
        if abs(den) > 1e-12:
            return (n0 * (face_v0[f, 0] - o0) + n1 * (face_v0[f, 1] - o1) + n2 * (face_v0[f, 2] - o2)) / den, abs(den)
        return np.float64(tf), abs(den)
    if kd == 3:  # ground plane
        n0, n1, n2 = pl_n[s, 0], pl_n[s, 1], pl_n[s, 2]
        den = n0 * d0 + n1 * d1 + n2 * d2
        if abs(den) > 1e-12:
            return -(n0 * o0 + n1 * o1 + n2 * o2 + pl_d[s]) / den, abs(den)
        return np.float64(tf), abs(den)
    return np.float64(tf), 0.0


@numba.njit(cache=True, parallel=True)
def refine_hits(o, d, t32, shape, prim, kind, sph_c, sph_r, pl_n, pl_d, face_offset, face_v0, face_n,
                shape_part, rays_per_origin):
    """The float64 re-solution of every float32 hit against the primitive it hit (see cast.py):
    returns hit, range (inf for a miss), part id, |cos incidence|, point (nan for a miss). Ray i starts
    at o[i // rays_per_origin]; t32, shape, prim as Mitsuba returns them (float32, uint32)."""
    M = len(t32)
    S = len(kind)
    hit = np.zeros(M, np.bool_)
    rng = np.full(M, np.inf)
    part = np.zeros(M, np.int32)
    cosi = np.zeros(M)
    pt = np.full((M, 3), np.nan)
    for i in numba.prange(M):
        tf = np.float64(t32[i])
        s = np.int64(shape[i])
        if not (np.isfinite(tf) and s >= 0 and s < S):
            continue
        io = i // rays_per_origin
        hit[i] = True
        d0, d1, d2 = d[i, 0], d[i, 1], d[i, 2]
        t, ci = refine_one(o[io, 0], o[io, 1], o[io, 2], d0, d1, d2, tf, s, prim[i], kind, sph_c, sph_r,
                           pl_n, pl_d, face_offset, face_v0, face_n)
        rng[i] = t
        part[i] = shape_part[s]
        cosi[i] = ci
        pt[i, 0] = o[io, 0] + t * d0
        pt[i, 1] = o[io, 1] + t * d1
        pt[i, 2] = o[io, 2] + t * d2
    return hit, rng, part, cosi, pt


# ------------------------------------------------------------------------------ the lidar equation
@numba.njit(cache=True, inline="always")
def power_extent_one(R, ci, rho, w_j, cw_j, k_pow, atm_k, r_gate, max_ext):
    """(P, extent) of one sub-ray; see power_extent."""
    c = min(max(ci, 1e-3), 1.0)
    ext = min(R * math.sqrt(1.0 - c * c) / c * cw_j, max_ext)
    pw = 0.0
    if R > 0.0 and R <= r_gate:
        pw = k_pow * w_j * rho * ci / (R * R)
        if atm_k > 0.0:
            pw *= math.exp(-atm_k * R)
    return pw, ext


@numba.njit(cache=True, parallel=True)
def power_extent(rng, cosi, part, refl, weight, cell_width, k_pow, atm_k, r_gate, max_ext):
    """The lidar equation and the cell's range extent per sub-ray, flat (M = P N, sub-ray j = i % N):
    P = k_pow w_j rho cos(a) exp(-atm_k R) / R^2 (k_pow = P_t A_r eta / pi; 0 for an infinite range or
    one beyond r_gate), extent = min(R tan(a) cell_width_j, max_ext) with cos(a) clipped to [1e-3, 1]
    (waveform.received_power_w / cell_range_extent_m)."""
    M = len(rng)
    N = len(weight)
    pw = np.zeros(M)
    ext = np.zeros(M)
    for i in numba.prange(M):
        R = rng[i]
        if not np.isfinite(R):
            continue
        j = i % N
        pw[i], ext[i] = power_extent_one(R, cosi[i], refl[part[i]], weight[j], cell_width[j], k_pow, atm_k,
                                         r_gate, max_ext)
    return pw, ext


# ------------------------------------------------------------------------------ waveforms
# Every kernel below that runs over numba.prange writes disjoint outputs per iteration and sums
# inside one iteration in a fixed order: its results do not depend on the number of threads.
_CHUNK = 256  # pulses per parallel work item (scratch arrays are allocated per item)


@numba.njit(cache=True, inline="always")
def plan_pulse(rng, pw, ext, i0, N, sig, pad, bm, floor_w, drop_w, tlo, thi, tpk, tj, sj, gb, gl, gn):
    """The segments of one pulse (its sub-rays at rng[i0:i0+N] etc.; see plan_segments): the kept
    sub-rays' j in support order go to sj, per kept segment its first bin, length and sub-ray count
    to gb, gl, gn. Returns (number of kept sub-rays, number of kept segments)."""
    m = 0
    for j in range(N):
        r = rng[i0 + j]
        pp = pw[i0 + j]
        if not (np.isfinite(r) and pp > 0.0):
            continue
        a = ext[i0 + j]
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


@numba.njit(cache=True, parallel=True)
def plan_segments(rng, pw, ext, sig, pad, bm, floor_w, drop_w):
    """Per pulse row: the contributing sub-rays (finite range, power > 0, spread peak >= floor_w / N),
    sorted by the start of their support (stable), grouped into segments wherever the next support
    starts after every earlier one ended; a segment whose summed sub-ray peaks (an upper bound of its
    noise-free maximum) is below drop_w is dropped (it cannot give a detection). Two parallel passes
    over pulses: each pulse's sorted sub-rays and kept segments go to per-pulse slots, then to the
    flat outputs at prefix-summed offsets.

    Returns (sub_index, sub_row, sub_seg, seg_pulse, seg_bin0, seg_len, seg_sub0 (G+1))."""
    P, N = rng.shape
    fr = rng.ravel()
    fp = pw.ravel()
    fa = ext.ravel()
    sj = np.empty((P, N), np.int64)  # kept sub-rays, sorted, per pulse
    gb = np.empty((P, N), np.int64)  # kept segments per pulse: first bin, length, sub-ray count
    gl = np.empty((P, N), np.int64)
    gn = np.empty((P, N), np.int64)
    nsub = np.zeros(P, np.int64)
    nseg = np.zeros(P, np.int64)
    nchunk = (P + _CHUNK - 1) // _CHUNK
    for ch in numba.prange(nchunk):
        tlo = np.empty(N)
        thi = np.empty(N)
        tpk = np.empty(N)
        tj = np.empty(N, np.int64)
        for p in range(ch * _CHUNK, min(P, (ch + 1) * _CHUNK)):
            nsub[p], nseg[p] = plan_pulse(fr, fp, fa, p * N, N, sig, pad, bm, floor_w, drop_w, tlo, thi, tpk, tj,
                                          sj[p], gb[p], gl[p], gn[p])
    sub0 = np.zeros(P + 1, np.int64)
    seg0 = np.zeros(P + 1, np.int64)
    for p in range(P):
        sub0[p + 1] = sub0[p] + nsub[p]
        seg0[p + 1] = seg0[p] + nseg[p]
    S = sub0[P]
    G = seg0[P]
    sub_index = np.empty(S, np.int64)
    sub_row = np.empty(S, np.int64)
    sub_seg = np.empty(S, np.int64)
    seg_pulse = np.empty(G, np.int64)
    seg_bin0 = np.empty(G, np.int64)
    seg_len = np.empty(G, np.int64)
    seg_sub0 = np.empty(G + 1, np.int64)
    seg_sub0[G] = S
    for p in numba.prange(P):
        s = sub0[p]
        for q in range(nsub[p]):
            sub_index[s + q] = p * N + sj[p, q]
            sub_row[s + q] = p
        for h in range(nseg[p]):
            g = seg0[p] + h
            seg_pulse[g] = p
            seg_bin0[g] = gb[p, h]
            seg_len[g] = gl[p, h]
            seg_sub0[g] = s
            for q in range(gn[p, h]):
                sub_seg[s + q] = g
            s += gn[p, h]
    return sub_index, sub_row, sub_seg, seg_pulse, seg_bin0, seg_len, seg_sub0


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
def sample_subray(w, dif, base, end, r, a, p, sig, pad, bm, box_as_gauss, T, D, zmin):
    """Add one sub-ray's echo (range r, cell extent a, power p) to w over its support
    [floor(lo / bm), ceil(hi / bm)] (absolute bins, w[base + k]); a box's plateau goes to the
    difference array dif (same indexing; entries at or past `end`, the segment's end, are not
    written: the plateau's running sum stops there). See sample_echoes."""
    inv_bm = 1.0 / bm
    lo = r - a / 2 - pad
    hi = r + a / 2 + pad
    k0 = np.int64(math.floor(lo * inv_bm))
    k1 = np.int64(math.ceil(hi * inv_bm))
    if a < box_as_gauss * sig:  # a narrow box: a Gaussian of variance s^2 + a^2/12 (same energy)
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


@numba.njit(cache=True, parallel=True, boundscheck=False)
def sample_echoes(fr, fp, fa, sub_index, seg_sub0, seg_offset, seg_bin0, seg_len, L, sig, pad, bm,
                  box_as_gauss, T, D, zmin):
    """The noise-free waveform buffer: each sub-ray's echo (a Gaussian, or the Gaussian convolved with
    the box of its cell's range extent a) summed over its own support [floor(lo/bm), ceil(hi/bm)];
    fr, fp, fa are the flat range, power, extent of every sub-ray, sub_index the contributing ones
    grouped by segment (seg_sub0). Parallel over segments (each segment's samples are its own); the
    box's plateau (both erf terms saturated) goes to a difference array, its two edges read Phi from
    the edge lattice T, D, zmin = edge_lattice(bm / sig) (edge_add: error <= 4e-10), a narrow-box
    sub-ray's Gaussian is evaluated by the exact recurrence g_{k+1} = g_k q_k, q_{k+1} = q_k e^{-h^2}
    (h = bm / s_e: two multiplications a bin instead of an exp; relative error ~ k ulp)."""
    w = np.zeros(L)
    dif = np.zeros(L + 1)
    G = len(seg_offset)
    for g0 in numba.prange(G):
        base = seg_offset[g0] - seg_bin0[g0]
        for q in range(seg_sub0[g0], seg_sub0[g0 + 1]):
            i = sub_index[q]
            sample_subray(w, dif, base, seg_offset[g0] + seg_len[g0], fr[i], fa[i], fp[i], sig, pad, bm, box_as_gauss,
                          T, D, zmin)
        close_segment(w, dif, seg_offset[g0], seg_len[g0])
    return w


# ------------------------------------------------------------------------------ truth
@numba.njit(cache=True, inline="always")
def assign_segment(sub_index, s0, ns, fr, fp, fpart, pt, ech_range, e0, ne, pe, pq, chosen, parts, pows,
                   e_part, e_frac, e_r, e_xyz):
    """What made each echo of one segment (its sub-rays sub_index[s0:s0+ns] into the flat fr, fp,
    fpart, pt; its echoes ech_range[e0:e0+ne], results to e_*[e0:e0+ne]); pe, pq (>= ns + ne),
    chosen (>= ne), parts, pows (>= ns + ne) are scratch. See echo_truth."""
    for e in range(ne):
        chosen[e] = False
    for q in range(ns):
        r = fr[sub_index[s0 + q]]
        best = 0
        bd = abs(ech_range[e0] - r)
        for e in range(1, ne):
            dd = abs(ech_range[e0 + e] - r)
            if dd <= bd:
                bd = dd
                best = e
        pe[q] = best
        pq[q] = q
        chosen[best] = True
    n = ns
    for e in range(ne):
        if chosen[e] or ns == 0:
            continue
        re = ech_range[e0 + e]
        best = 0
        bd = abs(fr[sub_index[s0]] - re)
        bup = fr[sub_index[s0]] >= re
        for q in range(1, ns):
            rq = fr[sub_index[s0 + q]]
            dd = abs(rq - re)
            up = rq >= re
            if dd < bd or (dd == bd and up and not bup):
                bd = dd
                best = q
                bup = up
        pe[n] = e
        pq[n] = best
        n += 1
    for e in range(ne):
        ps = 0.0
        pr = 0.0
        px = 0.0
        py = 0.0
        pz = 0.0
        m = 0
        for u in range(n):
            if pe[u] != e:
                continue
            i = sub_index[s0 + pq[u]]
            p = fp[i]
            ps += p
            pr += p * fr[i]
            px += p * pt[i, 0]
            py += p * pt[i, 1]
            pz += p * pt[i, 2]
            pid = fpart[i]
            k = 0
            while k < m and parts[k] != pid:
                k += 1
            if k == m:
                parts[m] = pid
                pows[m] = 0.0
                m += 1
            pows[k] += p
        if m == 0:
            continue
        kb = 0
        for k in range(1, m):
            if pows[k] > pows[kb] or (pows[k] == pows[kb] and parts[k] < parts[kb]):
                kb = k
        den = ps if ps > 0 else 1.0
        ge = e0 + e
        e_part[ge] = parts[kb]
        e_frac[ge] = pows[kb] / den
        e_r[ge] = pr / den
        e_xyz[ge, 0] = px / den
        e_xyz[ge, 1] = py / den
        e_xyz[ge, 2] = pz / den


@numba.njit(cache=True, parallel=True)
def echo_truth(sub_index, seg_sub0, fr, fp, fpart, pt, ech_seg0, ech_range):
    """What made each echo. Every contributing sub-ray of a segment belongs to the segment's echo
    nearest in range (a tie goes to the farther echo); an echo no sub-ray chose (a peak on a smeared
    echo) also takes the segment's sub-ray nearest to it. Per echo: the received power, the power-
    weighted range and MRF point of its sub-rays, the part with the largest power share (a tie goes
    to the smaller part id) and that share. Parallel over segments.

    Returns (part (E,) int32, fraction (E,), range (E,), xyz (E, 3))."""
    E = len(ech_range)
    G = len(seg_sub0) - 1
    e_part = np.zeros(E, np.int32)
    e_frac = np.zeros(E)
    e_r = np.zeros(E)
    e_xyz = np.zeros((E, 3))
    for g in numba.prange(G):
        e0 = ech_seg0[g]
        ne = ech_seg0[g + 1] - e0
        if ne == 0:
            continue
        s0 = seg_sub0[g]
        ns = seg_sub0[g + 1] - s0
        pe = np.empty(ns + ne, np.int64)
        pq = np.empty(ns + ne, np.int64)
        chosen = np.empty(ne, np.bool_)
        parts = np.empty(ns + ne, np.int32)
        pows = np.empty(ns + ne)
        assign_segment(sub_index, s0, ns, fr, fp, fpart, pt, ech_range, e0, ne, pe, pq, chosen, parts, pows,
                       e_part, e_frac, e_r, e_xyz)
    return e_part, e_frac, e_r, e_xyz


@numba.njit(cache=True, inline="always")
def pulse_parts(part, i0, N, weight, kp, kf):
    """The split of one pulse's energy over parts (its sub-rays' parts at part[i0:i0+N]): part ids
    ascending to kp, summed weights to kf. Returns (m, dominant id, its share, second id, its share,
    miss share, parts touched); see pulse_truth."""
    m = 0
    for j in range(N):
        pid = part[i0 + j]
        k = 0
        while k < m and kp[k] < pid:
            k += 1
        if k < m and kp[k] == pid:
            kf[k] += weight[j]
            continue
        for u in range(m, k, -1):
            kp[u] = kp[u - 1]
            kf[u] = kf[u - 1]
        kp[k] = pid
        kf[k] = weight[j]
        m += 1
    d, s = -1, -1
    miss = 0.0
    n_parts = 0
    for k in range(m):
        if kp[k] == 0:
            miss = kf[k]
            continue
        n_parts += 1
        if d < 0 or kf[k] > kf[d]:  # ascending ids: a tie keeps the smaller id
            s = d
            d = k
        elif s < 0 or kf[k] > kf[s]:
            s = k
    dom_id, dom_f, sec_id, sec_f = 0, 0.0, 0, 0.0
    if d >= 0:
        dom_id = kp[d]
        dom_f = kf[d]
    if s >= 0:
        sec_id = kp[s]
        sec_f = kf[s]
    return m, dom_id, dom_f, sec_id, sec_f, miss, n_parts


@numba.njit(cache=True)
def pulse_parts_arrays(P, N):
    """The outputs of pulse_parts for P pulses of N sub-rays: nk, kp, kf, dominant id and share,
    second id and share, miss share, parts touched."""
    return (np.zeros(P, np.int64), np.empty((P, N), np.int32), np.empty((P, N)), np.zeros(P, np.int32), np.zeros(P),
            np.zeros(P, np.int32), np.zeros(P), np.zeros(P), np.zeros(P, np.int32))


@numba.njit(cache=True, parallel=True)
def pulse_truth(part, weight):
    """The split of each pulse's energy over parts: part (P, N) of each sub-ray, weight (N,).
    Returns the rows (pulse row, part id ascending, summed weight) and per pulse the dominant and
    second part (parts other than 0 = nothing, by share descending, a tie to the smaller id), the
    miss share and the number of parts touched."""
    P, N = part.shape
    fpart = part.ravel()
    nk, kp, kf, dom_id, dom_f, sec_id, sec_f, miss, n_parts = pulse_parts_arrays(P, N)
    for p in numba.prange(P):
        nk[p], dom_id[p], dom_f[p], sec_id[p], sec_f[p], miss[p], n_parts[p] = pulse_parts(
            fpart, p * N, N, weight, kp[p], kf[p])
    return compact_parts(kp, kf, nk) + (dom_id, dom_f, sec_id, sec_f, miss, n_parts)


@numba.njit(cache=True, parallel=True)
def compact_parts(kp, kf, nk):
    """The per-pulse part slots (kp, kf: (P, N), nk used) as flat rows (pulse row, part, share)."""
    P = len(nk)
    off = np.zeros(P + 1, np.int64)
    for p in range(P):
        off[p + 1] = off[p] + nk[p]
    K = off[P]
    krow = np.empty(K, np.int64)
    kpart = np.empty(K, np.int32)
    frac = np.empty(K)
    for p in numba.prange(P):
        for k in range(nk[p]):
            krow[off[p] + k] = p
            kpart[off[p] + k] = kp[p, k]
            frac[off[p] + k] = kf[p, k]
    return krow, kpart, frac


@numba.njit(cache=True, parallel=True)
def spline_pose(t, idx, knots, coeff, quat_knots, pos, qs, ts):
    """The LIDAR pose at each time from the sled's rotation spline (scipy RotationSpline: a cubic in
    the rotation vector from knot idx, r(t) = ((c0 u + c1) u + c2) u + c3, u = t - knot; R_bench =
    R_knot exp(r), normalised as scipy does), composed with the LIDAR's mounting (qs, ts):
    R_mrf_l = R_mrf_bench R_bench_l, t_mrf_l = pos + R_mrf_bench ts. The same arithmetic as
    lidarsim.simulate.lidar_pose_fn's scipy path, per pulse (agreement ~1e-16).

    Returns (R (P, 3, 3), t (P, 3), quaternion (P, 4) scalar last) of R_mrf_l."""
    P = len(t)
    R = np.empty((P, 3, 3))
    org = np.empty((P, 3))
    quat = np.empty((P, 4))
    sx, sy, sz, sw = qs[0], qs[1], qs[2], qs[3]
    for p in numba.prange(P):
        i = idx[p]
        u = t[p] - knots[i]
        v0 = ((coeff[0, i, 0] * u + coeff[1, i, 0]) * u + coeff[2, i, 0]) * u + coeff[3, i, 0]
        v1 = ((coeff[0, i, 1] * u + coeff[1, i, 1]) * u + coeff[2, i, 1]) * u + coeff[3, i, 1]
        v2 = ((coeff[0, i, 2] * u + coeff[1, i, 2]) * u + coeff[2, i, 2]) * u + coeff[3, i, 2]
        ang = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)  # Rotation.from_rotvec
        if ang <= 1e-3:
            a2 = ang * ang
            sc = 0.5 - a2 / 48 + a2 * a2 / 3840
        else:
            sc = math.sin(ang / 2) / ang
        bx, by, bz, bw = v0 * sc, v1 * sc, v2 * sc, math.cos(ang / 2)
        ax, ay, az, aw = quat_knots[i, 0], quat_knots[i, 1], quat_knots[i, 2], quat_knots[i, 3]
        # R_knot * exp(r) (compose_quat), normalised
        x = aw * bx + bw * ax + (ay * bz - az * by)
        y = aw * by + bw * ay + (az * bx - ax * bz)
        z = aw * bz + bw * az + (ax * by - ay * bx)
        w = aw * bw - ax * bx - ay * by - az * bz
        nq = math.sqrt(x * x + y * y + z * z + w * w)
        x, y, z, w = x / nq, y / nq, z / nq, w / nq
        # R_mrf_bench as a matrix (Rotation.as_matrix), then t_mrf_l
        m00 = x * x - y * y - z * z + w * w
        m01 = 2 * (x * y - z * w)
        m02 = 2 * (x * z + y * w)
        m10 = 2 * (x * y + z * w)
        m11 = -x * x + y * y - z * z + w * w
        m12 = 2 * (y * z - x * w)
        m20 = 2 * (x * z - y * w)
        m21 = 2 * (y * z + x * w)
        m22 = -x * x - y * y + z * z + w * w
        org[p, 0] = pos[p, 0] + (m00 * ts[0] + m01 * ts[1] + m02 * ts[2])
        org[p, 1] = pos[p, 1] + (m10 * ts[0] + m11 * ts[1] + m12 * ts[2])
        org[p, 2] = pos[p, 2] + (m20 * ts[0] + m21 * ts[1] + m22 * ts[2])
        # q_bench * q_mount, normalised (Rotation.from_quat), and its matrix
        qx = w * sx + x * sw + y * sz - z * sy
        qy = w * sy - x * sz + y * sw + z * sx
        qz = w * sz + x * sy - y * sx + z * sw
        qw = w * sw - x * sx - y * sy - z * sz
        nq = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        qx, qy, qz, qw = qx / nq, qy / nq, qz / nq, qw / nq
        quat[p, 0], quat[p, 1], quat[p, 2], quat[p, 3] = qx, qy, qz, qw
        R[p, 0, 0] = qx * qx - qy * qy - qz * qz + qw * qw
        R[p, 0, 1] = 2 * (qx * qy - qz * qw)
        R[p, 0, 2] = 2 * (qx * qz + qy * qw)
        R[p, 1, 0] = 2 * (qx * qy + qz * qw)
        R[p, 1, 1] = -qx * qx + qy * qy - qz * qz + qw * qw
        R[p, 1, 2] = 2 * (qy * qz - qx * qw)
        R[p, 2, 0] = 2 * (qx * qz - qy * qw)
        R[p, 2, 1] = 2 * (qy * qz + qx * qw)
        R[p, 2, 2] = -qx * qx - qy * qy + qz * qz + qw * qw
    return R, org, quat


@functools.lru_cache(maxsize=8)
def edge_lattice(h: float, q: int = 128) -> tuple[np.ndarray, np.ndarray, float]:
    """(T, D, zmin): T[m, n] = Phi(z), D[m, n] = phi(z) at z = zmin + (n + m / q) h, zmin =
    -ERF_SATURATED - 2h, for the columns an edge window of sample_subray can reach (z up to
    ERF_SATURATED + 2h): the box edges of sample_echoes on the bin lattice (edge_add)."""
    from scipy.special import ndtr

    zmin = -ERF_SATURATED - 2.0 * h
    nl = int(math.ceil((2 * ERF_SATURATED + 4 * h) / h)) + 2
    z = zmin + (np.arange(nl + 1)[None, :] + np.arange(q + 1)[:, None] / q) * h
    T = np.ascontiguousarray(ndtr(z))
    D = np.ascontiguousarray(np.exp(-0.5 * z * z) / _SQRT2PI)
    T.setflags(write=False)
    D.setflags(write=False)
    return T, D, float(zmin)
