"""The digicam renderer: Mitsuba ray casts of the target lights through the distorted lens.

Why our own rays and not `mi.render`: Mitsuba 3.9 has neither lens distortion nor motion blur. We
generate the distorted camera rays ourselves (the exact inverse of the OpenCV model, precomputed per
pixel with its local Jacobian for sub-pixel samples) and cast them with `scene.ray_intersect_preliminary`;
a ray that first meets a light fixture carries that fixture's radiance, anything else (wall, boards,
ground, poles, the night sky) carries none. For self-luminous fixtures with uniform radiance this is
exactly the emission term of any Mitsuba integrator (`direct`, `path` with max_depth = 1) without the
light-sampling work that cannot change a night frame (benchmarks/bench_digicam.py checks the centroids
against `mi.render` with the `direct` integrator).

Only what is needed is rendered. The image is the sum of the lights' own images (a ray meets at most
one fixture first), so each light is rendered on its own: rays on a regular sub-pixel lattice (spacing
1/n px, n adapted to the light's apparent size) in a window around its projected disk, counting only
the rays that meet *that* light first (occlusion by anything else, another light included, comes from
the casting). Motion blur: each light's exposure is split into as many sub-frames as *its own*
image motion needs (no more than `max_blur_step_px` between two; a light whose window overlaps
another's takes the larger count, so a moving occluder is sampled as finely as it moves), each cast
from the camera pose at its own time. All windows of all sub-frames of a batch of frames go to
Mitsuba as ONE wavefront; the rays are generated inside the Dr.Jit kernel from per-window
parameters (lattice origin, size, camera pose), so no per-ray array is built in numpy and only the
hits come back.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.render.camera_model import CameraModel, RayGrid
from hdtsim.render.digicam_hits import HitAccumulator, scipy_ndtr, splat_psf, view_extent
from hdtsim.render.variant import mitsuba


@dataclass(frozen=True)
class LightTable:
    ids: tuple[str, ...]
    position_mrf_m: np.ndarray  # (L, 3)
    radius_m: np.ndarray  # (L,)
    radiance_w_per_m2_sr: np.ndarray  # (L,)


@dataclass(frozen=True)
class LightTruth:
    """Per light at one instant: exact projected centre and its visibility."""

    uv_px: np.ndarray  # (L, 2), NaN behind the camera
    range_m: np.ndarray  # (L,)
    radius_px: np.ndarray  # (L,) apparent radius bound
    in_front: np.ndarray  # (L,) bool
    in_image: np.ndarray  # (L,) bool: projected centre inside the image
    occluded: np.ndarray  # (L,) bool: the line of sight to the centre meets something else first


@dataclass(frozen=True)
class RadianceImage:
    """Mean scene radiance over the exposure, W/(m^2 sr), in two parts: `binned` (per pixel, the PSF
    core still to apply) and `core` (already blurred by the PSF core and integrated over pixels)."""

    binned: np.ndarray  # (H, W) float32
    core: np.ndarray  # (H, W) float32


class RayCaster:
    """Batched ray casting through a Mitsuba scene (render frame = MRF - origin)."""

    def __init__(self, scene, origin_mrf_m: np.ndarray):
        self.mi = mitsuba()
        import drjit as dr

        self.dr = dr
        self.scene = scene
        self.origin_mrf_m = np.asarray(origin_mrf_m, float)

    def _ray(self, o_mrf: np.ndarray, d: np.ndarray):
        mi, dr = self.mi, self.dr
        o = np.asarray(o_mrf, float) - self.origin_mrf_m
        d = np.asarray(d, np.float32)
        if o.ndim == 1:
            origin = mi.Point3f(*[dr.opaque(mi.Float, float(v)) for v in o])
        else:
            o = o.astype(np.float32)
            origin = mi.Point3f(*[mi.Float(np.ascontiguousarray(o[:, k])) for k in range(3)])
        direction = mi.Vector3f(*[mi.Float(np.ascontiguousarray(d[:, k])) for k in range(3)])
        return mi.Ray3f(origin, direction)

    def shape_index(self, o_mrf: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Index (scene.shapes() order) of the first shape each ray meets, -1 for none."""
        if len(d) == 0:
            return np.zeros(0, np.int64)
        pi = self.scene.ray_intersect_preliminary(self._ray(o_mrf, d))
        valid = self.mi.Bool(pi.is_valid())
        idx = self.dr.select(valid, self.mi.Int(pi.shape_index), -1)
        return np.asarray(idx, dtype=np.int64)


class DigicamRenderer:
    """Mean scene radiance per pixel over an exposure, for the lights of a SceneBundle."""

    MAX_RAYS_PER_CAST = 6_000_000
    COARSE_STEP_PX = 8  # the coarse direction grid that clips oversized windows
    # a lattice ray is traced only if it passes within radius * (1 + CULL_REL) + CULL_ABS_M +
    # CULL_RANGE_REL * range of its light's sphere centre (tested in float64 on the float32 ray Mitsuba
    # gets), and only up to the sphere's far side: a ray farther out cannot meet the sphere as Mitsuba
    # tests it. Its float32 sphere and test reach a few um beyond the exact radius (measured on all of
    # hdt1b's batches: no margin loses 99 of 7 666 404 hits; 1e-5 m alone, or radius * 1e-3 alone, keeps
    # every one); the margin (1.4 mm for a 3 cm light 500 m out) is over 100x that: the hits, and the
    # images, are those of tracing every lattice ray to infinity (test; hdt1b byte-identical), with
    # 44 % of hdt1b's lattice rays traced (docs/digicam.md)
    CULL = True
    CULL_REL = 1e-2
    CULL_ABS_M = 1e-4
    CULL_RANGE_REL = 2e-6  # per metre of range: 1.2 mm at 600 m (~50 float32 ulps)
    TRIM_REL, TRIM_PX = 0.01, 0.01  # the plan's rows: the culled sphere's image bound grown by these (docs)

    def __init__(self, bundle, cam: CameraModel, lights: LightTable, sampling_cfg, psf_cfg):
        self.cam = cam
        self.psf = psf_cfg
        self.lights = lights
        self.cfg = sampling_cfg
        self.caster = RayCaster(bundle.scene, bundle.origin_mrf_m)
        n_shapes = len(bundle.shape_part_id)
        self.light_of_shape = np.full(n_shapes, -1, np.int64)
        self.shape_of_light = np.full(len(lights.ids), -2, np.int64)  # -2: no shape (never hit)
        for j, pid in enumerate(bundle.light_part_ids):
            sel = np.flatnonzero(bundle.shape_part_id == pid)
            self.light_of_shape[sel] = j
            if len(sel):
                self.shape_of_light[j] = sel[0]
        # each light's analytic sphere in the render frame (float64), as the scene holds it: a lattice
        # ray that passes farther from it than its radius plus the CULL margin cannot meet it and is not
        # traced (`_cast_windows`); a light that is no analytic sphere (mesh mode) is never culled
        self.light_sphere = np.zeros((len(lights.ids), 4))
        self.light_sphere[:, 3] = np.inf
        parts = {p.part_id: p for p in bundle.model.parts} if bundle.model is not None else {}
        for j, pid in enumerate(bundle.light_part_ids):
            part = parts.get(int(pid))
            if part is not None and part.analytic(bundle.hemisphere_mode) and part.sphere_center_mrf_m is not None:
                self.light_sphere[j, :3] = np.asarray(part.sphere_center_mrf_m, float) - bundle.origin_mrf_m
                self.light_sphere[j, 3] = float(part.sphere_radius_m)
        self.radiance_of_shape = np.zeros(n_shapes + 1)  # last slot: a miss (index -1)
        ok = self.light_of_shape >= 0
        self.radiance_of_shape[:n_shapes][ok] = lights.radiance_w_per_m2_sr[self.light_of_shape[ok]]
        self.rays = RayGrid.of(cam)  # per-pixel undistorted rays and their Jacobian (once per camera)
        self._pix_scratch = np.zeros(0, np.int64)  # HitAccumulator's pixel slots, kept between batches
        self._grid_dr = self.rays.drjit_arrays()  # made once per grid (shared with the calibration views)
        # coarse grid of pixel directions (camera frame, unit) for clipping oversized windows
        s = self.COARSE_STEP_PX
        W, H = cam.width_px, cam.height_px
        cu = np.unique(np.r_[np.arange(0, W, s), W - 1])
        cv = np.unique(np.r_[np.arange(0, H, s), H - 1])
        gv, gu = np.meshgrid(cv, cu, indexing="ij")
        self._coarse_uv = np.stack([gu.ravel(), gv.ravel()], 1).astype(float)
        self._coarse_dir = cam.pixel_rays(self._coarse_uv[:, 0], self._coarse_uv[:, 1])
        self._coarse_halfdiag_rad = (s / math.sqrt(2) + 1.0) * 1.1 / min(cam.fx, cam.fy)

    # ------------------------------------------------------------------ geometry
    def light_geometry(self, R_mrf_cam: Rotation, t_mrf_cam: np.ndarray):
        p_cam = R_mrf_cam.inv().apply(self.lights.position_mrf_m - np.asarray(t_mrf_cam, float))
        uv, front = self.cam.project_camera(p_cam)
        rad = self.cam.apparent_radius_px(p_cam, self.lights.radius_m)
        return p_cam, uv, front, rad

    def light_truth(self, R_mrf_cam: Rotation, t_mrf_cam: np.ndarray) -> LightTruth:
        R = Rotation.from_quat(np.atleast_2d(R_mrf_cam.as_quat()))
        return self.light_truths(R, np.atleast_2d(np.asarray(t_mrf_cam, float)))[0]

    def light_truths(self, R_mrf_cam: Rotation, t_mrf_cam: np.ndarray) -> list[LightTruth]:
        """light_truth for F poses (Rotation[F], (F, 3)) with one ray cast for all of them."""
        t = np.asarray(t_mrf_cam, float).reshape(-1, 3)
        F, L = len(t), len(self.lights.ids)
        p_cam, uv, front, rad = self._project(R_mrf_cam.as_matrix(), t, np.tile(np.arange(L), F), np.repeat(np.arange(F), L))
        d = np.tile(self.lights.position_mrf_m, (F, 1)) - np.repeat(t, L, axis=0)
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        hit = self.caster.shape_index(np.repeat(t, L, axis=0), d)
        hit_light = np.where(hit >= 0, self.light_of_shape[np.clip(hit, 0, None)], -1)
        occluded = hit_light != np.tile(np.arange(L), F)
        inimg = front & self.cam.in_image(np.nan_to_num(uv, nan=-1e9))
        out = []
        for f in range(F):
            s = slice(f * L, (f + 1) * L)
            out.append(LightTruth(uv_px=uv[s], range_m=np.linalg.norm(p_cam[s], axis=1),
                                  radius_px=np.where(front[s], rad[s], np.nan), in_front=front[s],
                                  in_image=inimg[s], occluded=occluded[s]))
        return out

    def _project(self, Rm: np.ndarray, t: np.ndarray, light: np.ndarray, pose: np.ndarray):
        """Camera-frame positions, pixels, in-front flags and radius bounds of lights `light` seen
        from poses `pose` (indices into Rm (P, 3, 3) = R_mrf_cam and t (P, 3))."""
        p_cam = np.einsum("nji,nj->ni", Rm[pose], self.lights.position_mrf_m[light] - t[pose])
        uv, front = self.cam.project_camera(p_cam)
        rad = self.cam.apparent_radius_px(p_cam, self.lights.radius_m[light])
        return p_cam, uv, front, rad

    # ------------------------------------------------------------------ sampling plan
    def _samples_axis(self, rad_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lattice points per pixel axis for each light (its apparent radius), and whether the light is
        small (splatted through the PSF core) rather than resolved (binned per pixel)."""
        c = self.cfg
        r = np.maximum(np.nan_to_num(rad_px, nan=0.0), 1e-3)
        want = np.ceil(c.samples_across_disk / (2 * r))
        small = r <= c.large_radius_px
        n = np.where(small, np.clip(want, c.samples_axis_small, max(c.samples_axis_small, c.samples_axis_max)),
                     np.clip(want, min(c.samples_axis_min_large, c.samples_axis_large), c.samples_axis_large))
        return n.astype(np.int64), small

    def _clip_to_view(self, axis_cam: np.ndarray, half_angle: np.ndarray, box: np.ndarray, margin_px: np.ndarray) -> np.ndarray:
        """Shrink pixel boxes (M, 4: u0 u1 v0 v1) to the coarse-grid points whose rays come within the
        light's cone (axis, half angle) plus the grid's half-diagonal; empty boxes get u0 > u1."""
        a = axis_cam / np.linalg.norm(axis_cam, axis=1, keepdims=True)
        lim = half_angle + self._coarse_halfdiag_rad + margin_px / min(self.cam.fx, self.cam.fy)
        ok = (self._coarse_dir @ a.T) >= np.cos(np.minimum(lim, np.pi))[None, :]  # (G, M): within the cone
        out = box.copy()
        s = self.COARSE_STEP_PX
        ext = view_extent(np.ascontiguousarray(ok), self._coarse_uv[:, 0].copy(), self._coarse_uv[:, 1].copy(), 1e9)
        u0, u1, v0, v1 = ext[:, 0] - s, ext[:, 1] + s, ext[:, 2] - s, ext[:, 3] + s
        out[:, 0] = np.maximum(out[:, 0], u0)
        out[:, 1] = np.minimum(out[:, 1], u1)
        out[:, 2] = np.maximum(out[:, 2], v0)
        out[:, 3] = np.minimum(out[:, 3], v1)
        return out

    def plan(self, poses, t0s: np.ndarray, exposure_s: float) -> dict:
        """The windows of a batch of exposures starting at t0s: per (frame, light, sub-frame) a lattice
        box and the pose it is cast from ("R", "t"; per box), and per (frame, light) its sub-frame
        count ("nsub"). The rays cast are the box's lattice points within the disk of the window radius
        (`disc_rows`): one window per box row, "box" its box."""
        c = self.cfg
        t0s = np.atleast_1d(np.asarray(t0s, float))
        B, L = len(t0s), len(self.lights.ids)
        W, H = self.cam.width_px, self.cam.height_px
        # each light's image motion over the exposure (ends) and its size at mid-exposure
        R3, t3 = poses(np.concatenate([t0s, t0s + exposure_s, t0s + 0.5 * exposure_s]))
        Rm3 = R3.as_matrix()
        lj = np.tile(np.arange(L), 3 * B)
        pj = np.repeat(np.arange(3 * B), L)
        _, uv3, front3, rad3 = self._project(Rm3, t3, lj, pj)
        uv3 = uv3.reshape(3, B, L, 2)
        front3 = front3.reshape(3, B, L)
        rad_mid = rad3.reshape(3, B, L)[2]
        with np.errstate(invalid="ignore"):
            disp = np.linalg.norm(uv3[1] - uv3[0], axis=2)
        disp = np.where(front3[0] & front3[1] & np.isfinite(disp), disp, 0.0)
        nsub = np.clip(np.ceil(disp / c.max_blur_step_px), 1, c.max_subframes).astype(np.int64)
        n_axis, small = self._samples_axis(rad_mid)
        margin = np.where(small, c.window_margin_small_px, c.window_margin_px)
        # a light whose (blurred) window overlaps another's takes the larger sub-frame count
        reach = np.where(front3[2], np.nan_to_num(rad_mid) + margin + disp, np.nan)
        u, v = uv3[2][..., 0], uv3[2][..., 1]
        with np.errstate(invalid="ignore"):
            ov = ((np.abs(u[:, :, None] - u[:, None, :]) <= reach[:, :, None] + reach[:, None, :])
                  & (np.abs(v[:, :, None] - v[:, None, :]) <= reach[:, :, None] + reach[:, None, :]))
        nsub = np.max(np.where(ov, nsub[:, None, :], 1), axis=2).clip(1, None) if L else nsub
        # the (frame, light, sub-frame) triples and their times
        fb = np.repeat(np.arange(B * L), nsub.ravel())
        k = np.arange(len(fb)) - np.repeat(np.cumsum(nsub.ravel()) - nsub.ravel(), nsub.ravel())
        ns = nsub.ravel()[fb]
        b, j = fb // L, fb % L
        ts = t0s[b] + (k + 0.5) / ns * exposure_s
        R, t = poses(ts)
        Rm = R.as_matrix()
        p_cam, uvk, frontk, radk = self._project(Rm, t, j, np.arange(len(ts)))
        n = n_axis.ravel()[fb]
        rwin = np.nan_to_num(radk) + margin.ravel()[fb]
        box = np.stack([uvk[:, 0] - rwin, uvk[:, 0] + rwin, uvk[:, 1] - rwin, uvk[:, 1] + rwin], axis=1)
        box = np.where(frontk[:, None], box, np.array([1e9, -1e9, 1e9, -1e9]))
        box = np.nan_to_num(box, nan=1e9)
        box[:, 0] = np.maximum(box[:, 0], -0.5)
        box[:, 1] = np.minimum(box[:, 1], W - 0.5)
        box[:, 2] = np.maximum(box[:, 2], -0.5)
        box[:, 3] = np.minimum(box[:, 3], H - 0.5)
        # oversized windows (a near light far off axis has a huge radius bound): keep only what its
        # cone of directions can reach in the field of view
        big = frontk & ((box[:, 1] - box[:, 0]) * (box[:, 3] - box[:, 2]) > 4 * (2 * self.COARSE_STEP_PX) ** 2)
        if big.any():
            dist = np.linalg.norm(p_cam[big], axis=1)
            half = np.arcsin(np.clip(self.lights.radius_m[j[big]] / np.maximum(dist, 1e-9), 0, 1))
            box[big] = self._clip_to_view(p_cam[big], half, box[big], margin.ravel()[fb][big])
        # lattice points (l + 0.5) / n - 0.5 inside each box
        lu0 = np.ceil((box[:, 0] + 0.5) * n - 0.5).astype(np.int64)
        lu1 = np.floor((box[:, 1] + 0.5) * n - 0.5).astype(np.int64)
        lv0 = np.ceil((box[:, 2] + 0.5) * n - 0.5).astype(np.int64)
        lv1 = np.floor((box[:, 3] + 0.5) * n - 0.5).astype(np.int64)
        lu0, lv0 = np.maximum(lu0, 0), np.maximum(lv0, 0)
        lu1, lv1 = np.minimum(lu1, n * W - 1), np.minimum(lv1, n * H - 1)
        nu, nv = np.maximum(lu1 - lu0 + 1, 0), np.maximum(lv1 - lv0 + 1, 0)
        keep = (nu > 0) & (nv > 0) & frontk & (self.shape_of_light[j] >= 0)
        rdisc = rwin
        if self.CULL:
            # the rows keep only the lattice points whose rays can pass the cast's cull: within the
            # image of the light's sphere grown by the cull margin (apparent_radius_px's bound, grown
            # by TRIM_REL and TRIM_PX for its first-order approximations and the ray grid's
            # linearisation), never beyond the window
            sph_r = self.light_sphere[j, 3]
            rng_m = np.linalg.norm(p_cam, axis=1)
            reach_m = sph_r * (1.0 + self.CULL_REL) + self.CULL_ABS_M + self.CULL_RANGE_REL * rng_m
            with np.errstate(invalid="ignore"):
                tight = self.cam.apparent_radius_px(p_cam, np.where(np.isfinite(reach_m), reach_m, 0.0))
            tight = tight * (1.0 + self.TRIM_REL) + self.TRIM_PX
            rdisc = np.where(np.isfinite(sph_r) & np.isfinite(tight), np.minimum(rwin, tight), rwin)
        rows = disc_rows(lu0[keep], lu1[keep], lv0[keep], nv[keep], n[keep], uvk[keep], rdisc[keep])
        k = np.flatnonzero(keep)[rows["box"]]
        weight = self.lights.radiance_w_per_m2_sr[j] / (n.astype(float) ** 2 * ns)
        return {"B": B, "nsub": nsub, "R": Rm[keep], "t": t[keep], **rows, "frame": b[k], "light": j[k], "n": n[k],
                "nv": np.ones(len(k), np.int64), "small": small.ravel()[fb][k], "weight": weight[k]}

    # ------------------------------------------------------------------ casting
    def window_rays(self, p: dict, sel: np.ndarray, cull: bool = False):
        """The lattice rays (a Dr.Jit Ray3f in the render frame, window-major, lattice row-major) of
        windows `sel` of a plan, and per ray the scene shape index of its window's light. A ray reads
        its window's (run's) parameters and, through the run's box, the box's (lattice origin and
        spacing, pose, light). With `cull`, also per ray whether it can meet its light's sphere
        (a Dr.Jit Bool; see CULL): (ray, want, keep)."""
        mi, dr = self.caster.mi, self.caster.dr
        counts = (p["nu"][sel] * p["nv"][sel]).astype(np.int64)
        N = int(counts.sum())
        starts = np.cumsum(counts) - counts
        gid = np.repeat(np.arange(len(sel), dtype=np.uint32), counts)
        U = lambda a: mi.UInt32(np.ascontiguousarray(a, np.uint32))  # noqa: E731
        Fl = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))  # noqa: E731
        g = U(gid)
        gat = lambda arr: dr.gather(type(arr), arr, g)  # noqa: E731
        boxes, box_of_run = np.unique(p["box"][sel], return_inverse=True)
        gb = gat(U(box_of_run))
        gatb = lambda arr: dr.gather(type(arr), arr, gb)  # noqa: E731
        local = dr.arange(mi.UInt32, N) - gat(U(starts))
        nu_g = dr.maximum(gat(U(p["nu"][sel])), 1)  # masked tail lanes gather 0: no division by it
        iv = local // nu_g
        iu = local - iv * nu_g
        # the lattice point's column and row in its box (a window is a run of a box row)
        iu = iu + gat(U(p["iu_off"][sel]))
        iv = iv + gat(U(p["iv_off"][sel]))
        first = np.searchsorted(p["box"][sel], boxes)  # a run of each box: the box's own values
        n = p["n"][sel][first].astype(np.float64)
        h = gatb(Fl(1.0 / n))
        # lattice coordinate relative to the box's first pixel keeps float32 exact enough
        box_lu0, box_lv0 = p["box_lu0"][sel][first], p["box_lv0"][sel][first]
        pu0 = np.floor((box_lu0 + 0.5) / n)  # pixel of the lattice column 0 (approx.)
        pv0 = np.floor((box_lv0 + 0.5) / n)
        fu0 = (box_lu0 + 0.5) / n - 0.5 - pu0
        fv0 = (box_lv0 + 0.5) / n - 0.5 - pv0
        du_ = gatb(Fl(fu0)) + mi.Float(iu) * h  # u - pu0
        dv_ = gatb(Fl(fv0)) + mi.Float(iv) * h
        cu = dr.floor(du_ + 0.5)
        cvv = dr.floor(dv_ + 0.5)
        du = du_ - cu
        dv = dv_ - cvv
        W, H = self.cam.width_px, self.cam.height_px
        pj = dr.clip(mi.Int32(cu) + gatb(mi.Int32(pu0.astype(np.int32))), 0, W - 1)
        pi = dr.clip(mi.Int32(cvv) + gatb(mi.Int32(pv0.astype(np.int32))), 0, H - 1)
        pix = mi.UInt32(pi * W + pj)
        x0, y0, j0, j1, j2, j3 = self._grid_dr
        x = dr.gather(mi.Float, x0, pix) + dr.gather(mi.Float, j0, pix) * du + dr.gather(mi.Float, j2, pix) * dv
        y = dr.gather(mi.Float, y0, pix) + dr.gather(mi.Float, j1, pix) * du + dr.gather(mi.Float, j3, pix) * dv
        Rs = p["R"][boxes]
        r = [gatb(Fl(Rs[:, a, c])) for a in range(3) for c in range(3)]
        d = mi.Vector3f(r[0] * x + r[1] * y + r[2], r[3] * x + r[4] * y + r[5], r[6] * x + r[7] * y + r[8])
        o = p["t"][boxes] - self.caster.origin_mrf_m
        org = mi.Point3f(gatb(Fl(o[:, 0])), gatb(Fl(o[:, 1])), gatb(Fl(o[:, 2])))
        lights = p["light"][sel][first]
        want = gatb(mi.Int32(self.shape_of_light[lights].astype(np.int32)))
        ray = mi.Ray3f(org, dr.normalize(d))
        if not cull:
            return ray, want
        # the cull test (float64): squared distance of the light's centre from the ray's line
        sph = self.light_sphere[lights]
        rng_m = np.linalg.norm(sph[:, :3] - o, axis=1)  # camera to the light's centre, per box
        reach = sph[:, 3] * (1.0 + self.CULL_REL) + self.CULL_ABS_M + self.CULL_RANGE_REL * rng_m
        F64 = lambda a: mi.Float64(np.ascontiguousarray(a, np.float64))  # noqa: E731
        wx = gatb(F64(sph[:, 0])) - mi.Float64(ray.o.x)
        wy = gatb(F64(sph[:, 1])) - mi.Float64(ray.o.y)
        wz = gatb(F64(sph[:, 2])) - mi.Float64(ray.o.z)
        dx, dy, dz = mi.Float64(ray.d.x), mi.Float64(ray.d.y), mi.Float64(ray.d.z)
        wd = wx * dx + wy * dy + wz * dz
        perp2 = (wx * wx + wy * wy + wz * wz) - wd * wd / (dx * dx + dy * dy + dz * dz)
        R = gatb(F64(np.where(np.isfinite(reach), reach, 1e300)))
        keep = perp2 <= dr.square(R)
        # and nothing beyond the sphere's far side can make a ray a hit of its own light (its first
        # hit is the light or something in front of it): the ray ends there, so Embree prunes the
        # wall and boards behind the light (the first hit in front of maxt is unchanged)
        tfar = mi.Float((wd / dr.sqrt(dx * dx + dy * dy + dz * dz) + R) * (1.0 + 1e-6) + 1e-3)
        ray.maxt = dr.minimum(tfar, ray.maxt)
        return ray, want, keep

    def _cast_windows(self, p: dict, sel: np.ndarray) -> np.ndarray:
        """Cast the lattice rays of windows `sel` (one Dr.Jit wavefront); return the flat ray index
        (within the windows' concatenation) of every ray whose first hit is the window's own light."""
        mi, dr = self.caster.mi, self.caster.dr
        if int((p["nu"][sel] * p["nv"][sel]).sum()) == 0:
            return np.zeros(0, np.int64)
        # coherent: the lattice rays of a window are neighbours (Embree's coherent traversal; the
        # same first hits, 10-20 % less time on the 2-core machine, docs/digicam.md)
        if not self.CULL:
            ray, want = self.window_rays(p, sel)
            pint = self.caster.scene.ray_intersect_preliminary(ray, coherent=True)
            hit = mi.Bool(pint.is_valid()) & (mi.Int32(pint.shape_index) == want)
        else:  # only the rays that can meet their light are traced (inactive lanes cost Embree nothing)
            ray, want, keep = self.window_rays(p, sel, cull=True)
            pint = self.caster.scene.ray_intersect_preliminary(ray, coherent=True, active=keep)
            hit = keep & mi.Bool(pint.is_valid()) & (mi.Int32(pint.shape_index) == want)
        idx = np.asarray(dr.compress(hit), dtype=np.int64)
        if len(idx) > 1 and not (np.diff(idx) > 0).all():  # the summation order must not depend on threads
            idx.sort()
        return idx

    def render_exposures(self, poses, t0s: np.ndarray, exposure_s: float) -> list[tuple["RadianceImage", np.ndarray, int]]:
        """Mean radiance over [t0, t0 + exposure_s] for every t0 of a batch; `poses(t)` ->
        (Rotation[N], (N, 3)) gives R_mrf_cam, t_mrf_cam. Per exposure: (image, sub-frames per light, rays)."""
        p = self.plan(poses, t0s, exposure_s)
        B = p["B"]
        W, H = self.cam.width_px, self.cam.height_px
        HW = W * H
        counts = (p["nu"] * p["nv"]).astype(np.int64)
        rays = np.bincount(p["frame"], weights=counts, minlength=B).astype(np.int64)
        if len(self._pix_scratch) < B * HW:
            self._pix_scratch = np.full(B * HW, -1, np.int64)
        acc = HitAccumulator(p, W, H, self._pix_scratch)
        # cast in chunks of whole windows
        order = np.arange(len(counts))
        chunk = (np.cumsum(counts) - counts) // self.MAX_RAYS_PER_CAST
        bounds = np.r_[0, np.flatnonzero(np.diff(chunk)) + 1, len(counts)]
        for a, b_ in zip(bounds[:-1], bounds[1:]):
            sel = order[a:b_]
            if len(sel) == 0:
                continue
            idx = self._cast_windows(p, sel)
            if len(idx):
                acc.add(idx, sel, counts[sel])
        binned = acc.binned
        splat = np.zeros(B * HW)
        if acc.n_touched:
            # the hits of each quarter-pixel cell merged at their flux-weighted mean position (the splat
            # is linear: the merged centroid is exact, the PSF shape error is second order)
            self._splat(*acc.small_samples(), splat)
        acc.release()
        out = []
        shape = (H, W)
        for f in range(B):
            s = slice(f * HW, (f + 1) * HW)
            img = RadianceImage(binned[s].reshape(shape).astype(np.float32), splat[s].reshape(shape).astype(np.float32))
            out.append((img, p["nsub"][f].copy(), int(rays[f])))
        return out

    def _splat(self, f: np.ndarray, u: np.ndarray, v: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
        """Samples of frames f at focal-plane points (u, v) with weights w, blurred by the PSF's Gaussian
        core and integrated exactly over each pixel (erf differences), summed into `out` (flat F*H*W,
        zero on entry)."""
        if len(u) == 0:
            return
        s = float(self.psf.core_sigma_px)
        splat_psf(scipy_ndtr(), np.ascontiguousarray(f, np.int64), np.ascontiguousarray(u, np.float64),
                  np.ascontiguousarray(v, np.float64), np.ascontiguousarray(w, np.float64), s,
                  int(math.ceil(4.0 * s)), self.cam.width_px, self.cam.height_px, out)

    def exposure_radiance(self, poses: "callable", t0: float, exposure_s: float) -> tuple["RadianceImage", int, int]:
        """Mean radiance over [t0, t0 + exposure_s]; `poses(t)` -> (Rotation[N], (N, 3))
        gives R_mrf_cam, t_mrf_cam. Returns (image, the most sub-frames of any light, rays)."""
        img, nsub, rays = self.render_exposures(poses, np.array([t0]), exposure_s)[0]
        return img, int(nsub.max(initial=1)), rays


def disc_rows(lu0: np.ndarray, lu1: np.ndarray, lv0: np.ndarray, nv: np.ndarray, n: np.ndarray, uv: np.ndarray,
              radius_px: np.ndarray) -> dict[str, np.ndarray]:
    """Split lattice boxes (columns lu0..lu1, rows lv0..lv0 + nv - 1, n points a pixel, centred on
    `uv` with half-size `radius_px`) into row runs that keep the lattice points within radius_px + 1/n
    of the centre: the box's corners hold no point of the light's image (its radius bound plus the
    window margin is radius_px), so their rays cannot meet it. Per run: "box", "lu0", "lv0", "nu"
    (its lattice points), "iu_off", "iv_off" (its first point's column and row in the box),
    "box_lu0", "box_lv0"; runs in box order, rows in increasing order."""
    box = np.repeat(np.arange(len(nv)), nv)
    iv = np.arange(len(box)) - np.repeat(np.cumsum(nv) - nv, nv)
    nf = n[box].astype(np.float64)
    lv = lv0[box] + iv
    dv = (lv + 0.5) / nf - 0.5 - uv[box, 1]
    reach = radius_px[box] + 1.0 / nf
    half = np.sqrt(np.maximum(reach * reach - dv * dv, 0.0))
    uc = uv[box, 0]
    lo = np.maximum(np.ceil((uc - half + 0.5) * nf - 0.5).astype(np.int64), lu0[box])
    hi = np.minimum(np.floor((uc + half + 0.5) * nf - 0.5).astype(np.int64), lu1[box])
    ok = (np.abs(dv) <= reach) & (hi >= lo)
    box, lo, hi, lv, iv = box[ok], lo[ok], hi[ok], lv[ok], iv[ok]
    return {"box": box, "lu0": lo, "lv0": lv, "nu": hi - lo + 1, "iu_off": lo - lu0[box], "iv_off": iv,
            "box_lu0": lu0[box], "box_lv0": lv0[box]}


def light_table(truth, target_cfg=None) -> LightTable:
    """Lights from a TargetTruth, with radiance from the target configuration when given."""
    n = len(truth.light_ids)
    if target_cfg is not None and len(target_cfg.lights) == n:
        rad = np.array([lt.radiance_w_per_m2_sr for lt in target_cfg.lights], float)
    else:
        from hdtsim.targets.config import LightConfig

        rad = np.full(n, LightConfig.model_fields["radiance_w_per_m2_sr"].default, float)
    return LightTable(tuple(truth.light_ids), np.asarray(truth.light_position_mrf_m, float),
                      np.asarray(truth.light_radius_m, float), rad)


def intensity_centroids(image: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Connected components above `threshold` and their intensity centroids (u, v) in pixels,
    (n, 2), their pixel counts and bounding boxes (x, y, w, h). A helper for tests and benchmarks."""
    import cv2

    mask = (image >= threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    img = image.astype(np.float64)
    vv, uu = np.indices(image.shape)
    lab = labels.ravel()
    w = np.bincount(lab, weights=img.ravel(), minlength=n)
    cu = np.bincount(lab, weights=(img * uu).ravel(), minlength=n) / np.maximum(w, 1e-300)
    cv = np.bincount(lab, weights=(img * vv).ravel(), minlength=n) / np.maximum(w, 1e-300)
    return np.stack([cu[1:], cv[1:]], axis=1), stats[1:, cv2.CC_STAT_AREA], stats[1:, :4]
