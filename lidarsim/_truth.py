"""Truth bookkeeping (numba): what made each echo of a segment (assign_segment) and how a pulse's
energy split over parts (pulse_parts), the per-pulse steps _fused.pulse_chain inlines, and the
per-pulse part slots as flat rows (compact_parts, for lidar_truth_parts)."""
from __future__ import annotations

import numpy as np

from hdtsim.lidarsim._numba import numba


@numba.njit(cache=True, inline="always")
def assign_segment(sub_index, s0, ns, fr, fp, fpart, pt, ech_range, e0, ne, pe, pq, chosen, parts, pows,
                   e_part, e_frac, e_r, e_xyz):
    """What made each echo of one segment (its sub-rays sub_index[s0:s0+ns] into the flat fr, fp,
    fpart, pt; its echoes ech_range[e0:e0+ne], results to e_*[e0:e0+ne]); pe, pq (>= ns + ne),
    chosen (>= ne), parts, pows (>= ns + ne) are scratch.

    Every contributing sub-ray of the segment belongs to the segment's echo nearest in range (a tie
    goes to the farther echo); an echo no sub-ray chose (a peak on a smeared echo) also takes the
    segment's sub-ray nearest to it. Per echo: the power-weighted range and MRF point of its
    sub-rays, the part with the largest power share (a tie goes to the smaller part id) and that
    share."""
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


@numba.njit(cache=True, inline="always")
def pulse_parts(part, N, weight, kp, kf):
    """The split of one pulse's energy over parts (its N sub-rays' parts at part, their weights at
    weight): part ids ascending to kp, summed weights to kf. Returns (m, dominant id, its share,
    second id, its share, miss share, parts touched): the dominant and second part are the parts other
    than 0 (= nothing) by share descending (a tie goes to the smaller id)."""
    m = 0
    for j in range(N):
        pid = part[j]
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
