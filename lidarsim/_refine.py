"""Float64 hit refinement (numba): every float32 Mitsuba hit re-solved against the primitive it hit,
the analytic sphere, the plane of the hit triangle or the ground plane, from the SceneTables of
cast.SceneGeometry. refine_one is the per-ray step the fused chain (_fused.pulse_chain) inlines;
refine_hits runs it over the rays of SceneGeometry.cast."""
from __future__ import annotations

import math

import numpy as np

from hdtsim.lidarsim._numba import numba


@numba.njit(cache=True, inline="always")
def refine_one(o0, o1, o2, d0, d1, d2, tf, s, prim, scene):
    """The float64 re-solution of one float32 hit (t = tf on shape s, primitive prim) of the unit ray
    o + t d against the primitive it hit (scene: SceneTables). Returns (t, |cos incidence|)."""
    kd = scene.kind[s]
    if kd == 1:  # sphere: the root nearest the float32 hit; n . d = (c . d + t) / |c + t d|
        sph_c = scene.sphere_center
        c0 = o0 - sph_c[s, 0]
        c1 = o1 - sph_c[s, 1]
        c2 = o2 - sph_c[s, 2]
        b = c0 * d0 + c1 * d1 + c2 * d2
        rs = scene.sphere_radius[s]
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
        face_v0 = scene.face_v0
        face_n = scene.face_normal
        f = min(max(scene.face_offset[s] + np.int64(prim), 0), face_v0.shape[0] - 1)
        n0, n1, n2 = face_n[f, 0], face_n[f, 1], face_n[f, 2]
        den = n0 * d0 + n1 * d1 + n2 * d2
        if abs(den) > 1e-12:
            return (n0 * (face_v0[f, 0] - o0) + n1 * (face_v0[f, 1] - o1) + n2 * (face_v0[f, 2] - o2)) / den, abs(den)
        return np.float64(tf), abs(den)
    if kd == 3:  # ground plane
        pl_n = scene.plane_normal
        n0, n1, n2 = pl_n[s, 0], pl_n[s, 1], pl_n[s, 2]
        den = n0 * d0 + n1 * d1 + n2 * d2
        if abs(den) > 1e-12:
            return -(n0 * o0 + n1 * o1 + n2 * o2 + scene.plane_d[s]) / den, abs(den)
        return np.float64(tf), abs(den)
    return np.float64(tf), 0.0


@numba.njit(cache=True, parallel=True)
def refine_hits(o, d, t32, shape, prim, scene, rays_per_origin):
    """The float64 re-solution of every float32 hit against the primitive it hit (SceneGeometry.cast):
    returns hit, range (inf for a miss), part id, |cos incidence|, point (nan for a miss). Ray i starts
    at o[i // rays_per_origin]; t32, shape, prim as Mitsuba returns them (float32, uint32)."""
    M = len(t32)
    S = len(scene.kind)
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
        t, ci = refine_one(o[io, 0], o[io, 1], o[io, 2], d0, d1, d2, tf, s, prim[i], scene)
        rng[i] = t
        part[i] = scene.shape_part[s]
        cosi[i] = ci
        pt[i, 0] = o[io, 0] + t * d0
        pt[i, 1] = o[io, 1] + t * d1
        pt[i, 2] = o[io, 2] + t * d2
    return hit, rng, part, cosi, pt
