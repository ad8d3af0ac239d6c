"""The whole per-pulse chain after the Mitsuba cast, as one compiled pass per pulse (numba).

For each pulse, with its sub-rays' float32 hits from Mitsuba: the float64 sub-ray directions and
hit refinement (_refine.refine_one), the lidar equation and cell extents (_echo.power_extent_one),
the segment plan (_echo.plan_pulse), the sampled waveform of each kept segment (_echo.sample_subray,
close_segment) plus receiver noise, detection (_peaks.segment_peaks), the echo truth
(_truth.assign_segment), the boresight hit and the pulse's energy split over parts
(_truth.pulse_parts). The steps are small inline functions called per pulse on scratch arrays: no
(sub-ray)-sized array is written to memory besides Mitsuba's own (t, shape, primitive) outputs.
This is the only implementation of the LIDAR's waveform chain: the closed-form tests run it on
hand-built scenes and hits (tests/lidar_helpers.py), and can ask it to record the sampled waveforms.

Receiver noise is counter-based: the noise of range bin k of pulse p is a standard normal computed
from hash(key, p, k) (a SplitMix64 finaliser chain feeding a 128-layer ziggurat, Doornik's ZIGNOR,
layer index and uniform from disjoint bits). It depends only on the seed, the pulse and the bin:
not on batching, segmentation or threads.
"""
from __future__ import annotations

import math

import numpy as np

from hdtsim.lidarsim._echo import close_segment, plan_pulse, power_extent_one, sample_subray
from hdtsim.lidarsim._numba import numba
from hdtsim.lidarsim._peaks import segment_peaks
from hdtsim.lidarsim._refine import refine_one
from hdtsim.lidarsim._tables import ChainResult
from hdtsim.lidarsim._truth import assign_segment, pulse_parts

# ------------------------------------------------------------------------------ counter-based normals
_ZIG_C = 128
_ZIG_R = 3.442619855899
_ZIG_V = 9.91256303526217e-3


def _zignor_tables() -> tuple[np.ndarray, np.ndarray]:
    """X (C+1,) layer edges and R (C,) = X[i+1] / X[i] of the 128-layer normal ziggurat (Doornik 2005)."""
    x = np.zeros(_ZIG_C + 1)
    f = math.exp(-0.5 * _ZIG_R * _ZIG_R)
    x[0] = _ZIG_V / f
    x[1] = _ZIG_R
    for i in range(2, _ZIG_C):
        x[i] = math.sqrt(-2.0 * math.log(_ZIG_V / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    x[_ZIG_C] = 0.0
    return x, x[1:] / x[:-1]


ZIG_X, ZIG_RATIO = _zignor_tables()
_G1 = np.uint64(0x9E3779B97F4A7C15)
_G2 = np.uint64(0xD1B54A32D192ED03)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@numba.njit(cache=True, inline="always")
def mix64(z):
    """The SplitMix64 finaliser (a bijection of uint64 with full avalanche)."""
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, inline="always")
def pulse_key(key, pulse):
    return mix64(np.uint64(key) + np.uint64(pulse) * _G1)


_SC = 2.0 ** 53
ZIG_KN = np.floor(ZIG_RATIO * _SC).astype(np.int64)  # |j| < KN[i]  <=>  |j / 2^53| < X[i+1] / X[i]
ZIG_WN = ZIG_X[:-1] / _SC


@numba.njit(cache=True, inline="always")
def _u01(z):
    """A uniform in (0, 1) from the top 53 bits."""
    return (np.float64(np.int64(z >> np.uint64(11))) + 0.5) / _SC


@numba.njit(cache=True, inline="always")
def counter_normal(pkey, k):
    """The standard normal of counter k under the pulse key pkey (ZIGNOR: from one 64-bit word
    h = mix64(pkey + k G), the layer i from the low 7 bits and a signed 54-bit j from the top bits;
    |j| < KN[i] (98.8 %) returns j WN[i]; rejections and the tail draw words mix64(h + c G'))."""
    h = mix64(pkey + np.uint64(k) * _G2)
    j = np.int64(h) >> np.int64(10)
    i = np.int64(h & np.uint64(127))
    if abs(j) < ZIG_KN[i]:
        return j * ZIG_WN[i]
    return _zig_slow(h, j, i)


@numba.njit(cache=True)
def _zig_slow(h, j, i):
    c = np.uint64(1)
    while True:
        u = j / _SC
        if abs(u) < ZIG_RATIO[i]:
            return u * ZIG_X[i]
        if i == 0:  # the tail beyond R (Marsaglia 1964)
            while True:
                x = math.log(_u01(mix64(h + c * _G1))) / _ZIG_R
                y = math.log(_u01(mix64(h + (c + np.uint64(1)) * _G1)))
                c += np.uint64(2)
                if -2.0 * y >= x * x:
                    return x - _ZIG_R if u < 0 else _ZIG_R - x
        x = u * ZIG_X[i]
        f0 = math.exp(-0.5 * (ZIG_X[i] * ZIG_X[i] - x * x))
        f1 = math.exp(-0.5 * (ZIG_X[i + 1] * ZIG_X[i + 1] - x * x))
        uu = _u01(mix64(h + c * _G1))
        c += np.uint64(1)
        if f1 + uu * (f0 - f1) < 1.0:
            return x
        z = mix64(h + c * _G1)
        c += np.uint64(1)
        j = np.int64(z) >> np.int64(10)
        i = np.int64(z & np.uint64(127))


@numba.njit(cache=True, parallel=True)
def counter_normals(key, pulse, k):
    """Standard normals for (pulse[i], k[i]) pairs (the receiver noise of those bins)."""
    out = np.empty(len(k))
    for i in numba.prange(len(k)):
        out[i] = counter_normal(pulse_key(key, pulse[i]), k[i])
    return out


# ------------------------------------------------------------------------------ the fused pulse chain
_CHUNK = 64  # pulses per parallel work item (scratch arrays are allocated per item)


@numba.njit(cache=True)
def _segment_scratch(cap_w, N):
    """Scratch of one pulse's waveform (cap_w bins), its echoes (at most one per two bins, plus one
    per sub-ray) and their truth: w, dif, xr, xa, xpart, xfrac, xtr, xxyz, pe, pq, chosen, parts, pows."""
    cap_x = cap_w // 2 + N + 1
    return (np.empty(cap_w), np.empty(cap_w + 1), np.empty(cap_x), np.empty(cap_x), np.zeros(cap_x, np.int32),
            np.zeros(cap_x), np.zeros(cap_x), np.zeros((cap_x, 3)), np.empty(N + cap_x, np.int64),
            np.empty(N + cap_x, np.int64), np.empty(cap_x, np.bool_), np.empty(N + cap_x, np.int32),
            np.empty(N + cap_x))


@numba.njit(cache=True)
def _chain_outputs(R_, N, cap_e, cap_wf):
    """The ChainResult arrays of R_ rows (allocated outside the parallel kernel: one serial pass, no
    parallel region per array)."""
    return ChainResult(
        n_echo=np.zeros(R_, np.int64), echo_range=np.zeros((R_, cap_e)), echo_amplitude=np.zeros((R_, cap_e)),
        echo_part=np.zeros((R_, cap_e), np.int32), echo_fraction=np.zeros((R_, cap_e)),
        echo_true_range=np.zeros((R_, cap_e)), echo_xyz=np.zeros((R_, cap_e, 3)),
        bore_hit=np.zeros(R_, np.bool_), bore_range=np.empty(R_), bore_part=np.zeros(R_, np.int32),
        bore_xyz=np.empty((R_, 3)), n_slots=np.zeros(R_, np.int64), slot_part=np.empty((R_, N), np.int32),
        slot_weight=np.empty((R_, N)), dominant_id=np.zeros(R_, np.int32), dominant_fraction=np.zeros(R_),
        second_id=np.zeros(R_, np.int32), second_fraction=np.zeros(R_), miss_fraction=np.zeros(R_),
        n_parts=np.zeros(R_, np.int32), n_wf=np.zeros(R_, np.int64), wf=np.zeros((R_, cap_wf)),
        wf_bin=np.zeros((R_, cap_wf), np.int64))


@numba.njit(cache=True, parallel=True, boundscheck=False)
def pulse_chain(rows, batch, scene, beam, wave, det, cap_e, cap_wf):
    """Pulses rows[r] of a batch (batch: PulseBatch, its sub-rays' hits at batch.t32[p N : p N + N]
    etc.; scene: SceneTables, beam: BeamParams, wave: WaveformParams, det: DetectionParams), each
    taken from its Mitsuba hits to its echoes and truth. Returns a ChainResult: per processed row r
    the echoes (n_echo, and up to cap_e of them: range, amplitude, part, part fraction, true range,
    MRF point), the boresight (sub-ray 0) hit (hit, range, part, MRF point), the energy split (the
    part slots and the dominant and second part and share, miss share, parts touched) and, with
    cap_wf > 0, the waveform detection saw (noise included; its first cap_wf samples, segment by
    segment, with their absolute range bins; n_wf samples in all)."""
    R_ = len(rows)
    N = beam.offsets.shape[0]
    S = len(scene.kind)
    off = beam.offsets
    weight = beam.weight
    org = batch.origin
    B = batch.boresight
    A = batch.e_az
    E = batch.e_el
    t32 = batch.t32
    shape = batch.shape
    prim = batch.prim
    shape_part = scene.shape_part
    refl = scene.reflectance
    sig = wave.sigma
    bm = wave.bin_m
    noise_w = wave.noise_w
    out = _chain_outputs(R_, N, cap_e, cap_wf)
    n_echo, e_rng, e_amp, e_part = out.n_echo, out.echo_range, out.echo_amplitude, out.echo_part
    e_frac, e_tr, e_xyz = out.echo_fraction, out.echo_true_range, out.echo_xyz
    b_hit, b_rng, b_part, b_xyz = out.bore_hit, out.bore_range, out.bore_part, out.bore_xyz
    nk, kp, kf = out.n_slots, out.slot_part, out.slot_weight
    dom_id, dom_f, sec_id, sec_f = out.dominant_id, out.dominant_fraction, out.second_id, out.second_fraction
    miss, n_parts = out.miss_fraction, out.n_parts
    n_wf, wf, wf_bin = out.n_wf, out.wf, out.wf_bin
    nchunk = (R_ + _CHUNK - 1) // _CHUNK
    for ch in numba.prange(nchunk):
        inv_norm = np.empty(N)  # b, e_az, e_el are orthonormal: |b + u e_az + v e_el| = sqrt(1 + u^2 + v^2)
        for j in range(N):
            inv_norm[j] = 1.0 / math.sqrt(1.0 + off[j, 0] * off[j, 0] + off[j, 1] * off[j, 1])
        fr = np.empty(N)
        fp = np.empty(N)
        fa = np.empty(N)
        fpart = np.empty(N, np.int32)
        pt = np.empty((N, 3))
        tlo = np.empty(N)
        thi = np.empty(N)
        tpk = np.empty(N)
        tj = np.empty(N, np.int64)
        sj = np.empty(N, np.int64)
        gb = np.empty(N, np.int64)
        gl = np.empty(N, np.int64)
        gn = np.empty(N, np.int64)
        cap_w = 512
        w, dif, xr, xa, xpart, xfrac, xtr, xxyz, pe, pq, chosen, parts, pows = _segment_scratch(cap_w, N)
        for r in range(ch * _CHUNK, min(R_, (ch + 1) * _CHUNK)):
            p = rows[r]
            o0, o1, o2 = org[p, 0], org[p, 1], org[p, 2]
            # ---- sub-rays: float64 direction, refined hit, lidar equation, cell extent
            for j in range(N):
                i = p * N + j
                u, v, c = off[j, 0], off[j, 1], inv_norm[j]
                d0 = (B[p, 0] + u * A[p, 0] + v * E[p, 0]) * c
                d1 = (B[p, 1] + u * A[p, 1] + v * E[p, 1]) * c
                d2 = (B[p, 2] + u * A[p, 2] + v * E[p, 2]) * c
                tf = np.float64(t32[i])
                s = np.int64(shape[i])
                if np.isfinite(tf) and s >= 0 and s < S:
                    t, ci = refine_one(o0, o1, o2, d0, d1, d2, tf, s, prim[i], scene)
                    pid = shape_part[s]
                    fr[j] = t
                    fpart[j] = pid
                    pt[j, 0] = o0 + t * d0
                    pt[j, 1] = o1 + t * d1
                    pt[j, 2] = o2 + t * d2
                    fp[j], fa[j] = power_extent_one(t, ci, refl[pid], j, beam)
                    if j == 0:
                        b_hit[r] = True
                else:
                    fr[j] = np.inf
                    fpart[j] = 0
                    fp[j] = 0.0
                    fa[j] = 0.0
                    pt[j, 0] = pt[j, 1] = pt[j, 2] = np.nan
            b_rng[r] = fr[0]
            b_part[r] = fpart[0]
            b_xyz[r, 0], b_xyz[r, 1], b_xyz[r, 2] = pt[0, 0], pt[0, 1], pt[0, 2]
            nk[r], dom_id[r], dom_f[r], sec_id[r], sec_f[r], miss[r], n_parts[r] = pulse_parts(
                fpart, N, weight, kp[r], kf[r])
            # ---- segments, waveforms, noise, echoes, echo truth
            ns, ng = plan_pulse(fr, fp, fa, N, wave, tlo, thi, tpk, tj, sj, gb, gl, gn)
            if ng == 0:
                continue
            L = 0
            for h in range(ng):
                L += gl[h]
            if L > cap_w:
                cap_w = 2 * L
                w, dif, xr, xa, xpart, xfrac, xtr, xxyz, pe, pq, chosen, parts, pows = _segment_scratch(cap_w, N)
            pk = pulse_key(wave.noise_key, batch.pulse_id[p])
            o = 0
            s0 = 0
            ne = 0
            for h in range(ng):
                n_ = gl[h]
                for k in range(o, o + n_ + 1):
                    w[k] = 0.0
                    dif[k] = 0.0
                base = o - gb[h]
                for q in range(s0, s0 + gn[h]):
                    j = sj[q]
                    sample_subray(w, dif, base, o + n_, fr[j], fa[j], fp[j], wave)
                close_segment(w, dif, o, n_)
                if noise_w > 0.0:
                    for k in range(n_):
                        w[o + k] += noise_w * counter_normal(pk, gb[h] + k)
                ne1 = segment_peaks(w, o, o + n_, gb[h], bm, sig, det, xr, xa, ne)
                if ne1 > ne:
                    for x in range(ne, ne1):
                        xpart[x] = 0
                        xfrac[x] = 0.0
                        xtr[x] = 0.0
                        xxyz[x, 0] = xxyz[x, 1] = xxyz[x, 2] = 0.0
                    assign_segment(sj, s0, gn[h], fr, fp, fpart, pt, xr, ne, ne1 - ne, pe, pq, chosen, parts, pows,
                                   xpart, xfrac, xtr, xxyz)
                ne = ne1
                o += n_
                s0 += gn[h]
            n_echo[r] = ne
            for x in range(min(ne, cap_e)):
                e_rng[r, x] = xr[x]
                e_amp[r, x] = xa[x]
                e_part[r, x] = xpart[x]
                e_frac[r, x] = xfrac[x]
                e_tr[r, x] = xtr[x]
                e_xyz[r, x, 0] = xxyz[x, 0]
                e_xyz[r, x, 1] = xxyz[x, 1]
                e_xyz[r, x, 2] = xxyz[x, 2]
            if cap_wf > 0:  # the waveform as detection saw it, for tests and diagnostics
                n_wf[r] = L
                x = 0
                for h in range(ng):
                    for k in range(gl[h]):
                        if x < cap_wf:
                            wf[r, x] = w[x]
                            wf_bin[r, x] = gb[h] + k
                        x += 1
    return out
