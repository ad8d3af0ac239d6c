"""Batched ray casting against the shared Mitsuba scene, with float64 range refinement.

One `ray_intersect_preliminary` per wavefront (a frame or more of sub-rays). Dr.Jit's LLVM variant
traces in float32 in the render frame (MRF - origin); every hit is then re-solved in float64 in the
MRF against the exact primitive it hit: the analytic sphere (hemispheres and light fixtures in
"analytic" mode), the plane of the hit triangle of a mesh (the tessellated CAD surface), or the
ground plane. Ranges are therefore exact to float64 against the traced geometry, not float32
(~1e-4 m at 500 m). The hit's part comes from `shape_index` (SceneBundle.shape_part_id).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hdtsim.lidarsim._tables import SceneTables
from hdtsim.render.scene import SceneBundle
from hdtsim.render.variant import mitsuba


def mi_dr():
    import drjit

    return drjit


def park_drjit_workers() -> None:
    """Put Dr.Jit's CPU worker threads to sleep now. After a kernel they spin for tens of
    milliseconds before sleeping (nanothread's idle spin), and on a 2-core machine that slows the
    numba kernels which follow by ~40 % (measured: pulse_chain 33 -> 24 ms per 4 hdt1b frames).
    Recreating the pool at the same size starts its workers parked; the thread count is unchanged
    (and nothing happens on a GPU variant, whose pool is idle)."""
    dr = mi_dr()
    n = dr.thread_count()
    if n > 1:
        dr.set_thread_count(1)
        dr.set_thread_count(n)


KIND_NONE, KIND_SPHERE, KIND_MESH, KIND_PLANE = 0, 1, 2, 3


@dataclass(frozen=True)
class CastResult:
    hit: np.ndarray  # (M,) bool
    range_m: np.ndarray  # (M,) float64, inf for a miss
    part_id: np.ndarray  # (M,) int32, 0 for a miss
    cos_incidence: np.ndarray  # (M,) |n . d|, 0 for a miss
    point_mrf_m: np.ndarray  # (M, 3), nan for a miss
    trace_s: float = 0.0  # wall time of the Mitsuba call (conversions included)


@dataclass(frozen=True)
class SceneGeometry:
    """The float64 description of every shape of a SceneBundle, by shape index."""

    bundle: SceneBundle
    kind: np.ndarray  # (S,) KIND_*
    sphere_center_mrf_m: np.ndarray  # (S, 3)
    sphere_radius_m: np.ndarray  # (S,)
    plane_normal: np.ndarray  # (S, 3) for KIND_PLANE
    plane_d_m: np.ndarray  # (S,) n.p + d = 0
    face_offset: np.ndarray  # (S,) start of the shape's triangles in `faces`
    face_v0: np.ndarray  # (F, 3) first vertex of each triangle (MRF, float64)
    face_normal: np.ndarray  # (F, 3) unit normal

    @staticmethod
    def build(bundle: SceneBundle) -> "SceneGeometry":
        """The float64 view of the bundle's scene model (core.scene_model), shape by shape in the
        bundle's Mitsuba shape order: the same parts, spheres and ground as the Mitsuba view."""
        model = bundle.model
        if model is None:
            raise ValueError("SceneGeometry.build needs a SceneBundle made from a SceneModel (render.scene.build_scene)")
        by_id = model.part_by_id
        S = len(bundle.shape_part_id)
        kind = np.zeros(S, np.int8)
        cen, rad = np.zeros((S, 3)), np.zeros(S)
        pn, pd = np.zeros((S, 3)), np.zeros(S)
        offs = np.zeros(S, np.int64)
        tri_lists, n_tri = [], 0
        for k, pid in enumerate(bundle.shape_part_id):
            pid = int(pid)
            offs[k] = n_tri
            if model.ground is not None and pid == model.ground.part_id:
                kind[k] = KIND_PLANE
                pn[k] = model.ground.normal
                pd[k] = model.ground.d_m
            elif pid in by_id and by_id[pid].analytic(bundle.hemisphere_mode):
                kind[k] = KIND_SPHERE
                cen[k], rad[k] = by_id[pid].sphere_center_mrf_m, by_id[pid].sphere_radius_m
            elif pid in by_id:
                tri = by_id[pid].triangles
                kind[k] = KIND_MESH
                tri_lists.append(tri)
                n_tri += len(tri)
        tris = np.concatenate(tri_lists) if tri_lists else np.zeros(0, np.int64)
        mesh = model.mesh
        f = mesh.faces[tris]
        v = np.asarray(mesh.vertices_m, float)
        v0, v1, v2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        n = np.cross(v1 - v0, v2 - v0)
        nn = np.linalg.norm(n, axis=1, keepdims=True)
        n = n / np.where(nn > 0, nn, 1.0)
        return SceneGeometry(bundle, kind, cen, rad, pn, pd, offs, v0, n)

    def tables(self) -> SceneTables:
        """The compiled kernels' view of the geometry (refinement, lidar equation): the tables above by
        shape index, each shape's part (bundle.shape_part_id) and the parts' reflectance at 1064 nm
        (bundle.reflectance_1064), as a lidarsim._tables.SceneTables."""
        return SceneTables(kind=self.kind, sphere_center=self.sphere_center_mrf_m, sphere_radius=self.sphere_radius_m,
                           plane_normal=self.plane_normal, plane_d=self.plane_d_m, face_offset=self.face_offset,
                           face_v0=self.face_v0, face_normal=self.face_normal,
                           shape_part=np.asarray(self.bundle.shape_part_id, np.int32),
                           reflectance=np.ascontiguousarray(self.bundle.reflectance_1064, dtype=float))

    # ------------------------------------------------------------------------------ casting
    def _hits(self, ray, coherent: bool):
        """(t, shape_index, prim_index) numpy arrays of one Dr.Jit ray batch: one traversal kernel for
        all three outputs (one dr.eval), then the workers parked for the numba code that follows."""
        dr = mi_dr()
        pi = self.bundle.scene.ray_intersect_preliminary(ray, coherent=coherent)
        dr.eval(pi.t, pi.shape_index, pi.prim_index)
        out = pi.t.numpy(), pi.shape_index.numpy(), pi.prim_index.numpy()
        park_drjit_workers()
        return out

    def trace_beams(self, beams32: np.ndarray, offsets: np.ndarray, coherent: bool = False):
        """(t, shape_index, prim_index) numpy arrays for the N sub-rays of each of P pulses (ray
        i = p N + j), expanded inside the traversal kernel: beams32 (12, P) float32 = per pulse the
        render-frame origin, boresight b, and transverse axes e_az, e_el (all MRF); offsets (N, 2)
        the sub-rays' transverse offsets (u, v): direction normalise(b + u e_az + v e_el). Only the
        per-pulse arrays cross from numpy (12 P floats instead of 6 P N)."""
        mi = mitsuba()
        dr = mi_dr()
        P = beams32.shape[1]
        N = len(offsets)
        col = [mi.Float(np.ascontiguousarray(beams32[c])) for c in range(12)]
        ou = mi.Float(np.ascontiguousarray(offsets[:, 0], dtype=np.float32))
        ov = mi.Float(np.ascontiguousarray(offsets[:, 1], dtype=np.float32))
        idx = dr.arange(mi.UInt32, P * N)
        p = idx // N
        j = idx - p * N
        g = [dr.gather(mi.Float, c, p) for c in col]
        u = dr.gather(mi.Float, ou, j)
        v = dr.gather(mi.Float, ov, j)
        d = dr.normalize(mi.Vector3f(g[3] + u * g[6] + v * g[9], g[4] + u * g[7] + v * g[10],
                                     g[5] + u * g[8] + v * g[11]))
        return self._hits(mi.Ray3f(mi.Point3f(g[0], g[1], g[2]), d), coherent)

    def trace_f32(self, origins_mrf: np.ndarray, dirs_mrf: np.ndarray, coherent: bool = False):
        """(t float32-derived, shape_index, prim_index) numpy arrays for M rays (one Dr.Jit call)."""
        mi = mitsuba()
        o = np.asarray(origins_mrf, float) - self.bundle.origin_mrf_m
        o32 = [mi.Float(np.ascontiguousarray(o[:, i], dtype=np.float32)) for i in range(3)]
        d32 = [mi.Float(np.ascontiguousarray(dirs_mrf[:, i], dtype=np.float32)) for i in range(3)]
        return self._hits(mi.Ray3f(mi.Point3f(*o32), mi.Vector3f(*d32)), coherent)

    def cast(self, origins_mrf: np.ndarray, dirs_mrf: np.ndarray, coherent: bool = False) -> CastResult:
        """M rays (MRF origins and unit directions, (M, 3) each): the Mitsuba trace, then every hit
        re-solved in float64 against the primitive it hit."""
        import time

        from hdtsim.lidarsim._refine import refine_hits

        o = np.ascontiguousarray(origins_mrf, dtype=float)
        d = np.ascontiguousarray(dirs_mrf, dtype=float)
        t_start = time.perf_counter()
        t32, shape, prim = self.trace_f32(o, d, coherent)
        trace_s = time.perf_counter() - t_start
        hit, t, part, cosi, point = refine_hits(o, d, t32, shape, prim, self.tables(), 1)
        return CastResult(hit=hit, range_m=t, part_id=part, cos_incidence=cosi, point_mrf_m=point, trace_s=trace_s)
