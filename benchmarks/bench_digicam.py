"""Digicam benchmark: time per frame at the default resolution and sampling, and the integrator check
(the emission-only windowed renderer against Mitsuba's `direct` integrator).

    HDTSIM_CACHE=/tmp/hc .venv/bin/python benchmarks/bench_digicam.py [--frames 30] [--repeat 3] [--spp 256]

Speed: wall and CPU (user + sys of the process, Dr.Jit's threads included) per frame at three
ranges, each repeated (`--repeat`, interleaved) so the spread on a shared machine shows.

Integrator check, three parts (a still camera 450 m from the wall, distortion-free lens):
  1. same rays: the rays our renderer casts for the frame, evaluated by `direct`'s own
     `integrator.sample` in the scene with the fixtures as area emitters, against our per-ray
     radiance table (first shape hit -> its fixture's radiance, else 0). Equal per ray means equal
     images and centroids moved by exactly 0 px by the integrator choice.
  2. sampling: our default lattice against a dense one (4x the lattice points per axis), flux
     centroids of the noise-free electrons before saturation (continuous in the input) and the
     pipeline's measure (threshold 254 dN on the saturated blob, which jumps with single pixels).
  3. independent reference: `mi.render(direct, --spp, box filter)` against ours binned per pixel
     with no PSF, flux centroids of the radiance images per light window (the residual is the
     reference's own sampling noise; it shrinks as --spp grows).
The whole hdt1b sequence: `time hdtsim digicam hdt1b --out RUN` (its manifest holds the timings).

    HDTSIM_CACHE=/tmp/hc .venv/bin/python benchmarks/bench_digicam.py --parts [--repeat 2]

The parts of the hdt1b digicam stage as a run does it (target cached, the sled simulated, in one
process, the stage repeated: the first repeat pays the imports and the scene, the later ones are a
campaign worker's steady state): the stage's wall and CPU (the process's, all threads) and, per part,
wall and the calling thread's CPU (Dr.Jit's worker threads run the casts: their CPU is in the stage's
total, not in `cast`'s), with the call counts. `finish` runs on the finishing threads (render.digicam_simulate.FINISH_THREADS: exposure, noise,
PNG of each frame); the main thread waits for it only when it falls two batches behind.

    HDTSIM_CACHE=/tmp/hc .venv/bin/python benchmarks/bench_digicam.py --cast [--repeat 5] [--batches 10]

Batches of hdt1b frames cast with and without the sphere cull (DigicamRenderer.CULL), interleaved:
the rays traced, the hits (the same, index for index) and the median CPU and wall of a pass.

    HDTSIM_CACHE=/tmp/hc .venv/bin/python benchmarks/bench_digicam.py --calibration [--repeat 3]

The hdt1b calibration views' parts: the noise-free radiance, PSF + noise, the radiance cache's store
and hit (render.digicam_cache; skipped where it does not exist, e.g. run with main's code).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def flux_centroids(img: np.ndarray, uv: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Flux-weighted centroids of `img` in square windows (centre uv, half-size half) per light."""
    out = np.full((len(uv), 2), np.nan)
    H, W = img.shape
    for k, ((u, v), h) in enumerate(zip(uv, half)):
        i0, i1 = max(0, int(v - h)), min(H, int(v + h) + 1)
        j0, j1 = max(0, int(u - h)), min(W, int(u + h) + 1)
        w = img[i0:i1, j0:j1].astype(np.float64)
        if w.sum() > 0:
            gv, gu = np.mgrid[i0:i1, j0:j1]
            out[k] = [(w * gu).sum() / w.sum(), (w * gv).sum() / w.sum()]
    return out


def parts(repeat: int) -> None:
    """The digicam stage of hdt1b, its parts timed (see the module's docstring)."""
    import shutil
    import threading
    from collections import defaultdict

    from hdtsim.campaign import runner
    from hdtsim.campaign.scenario import load_scenario
    from hdtsim.core.rundir import RunDir
    from hdtsim.render import digicam as dg
    from hdtsim.render import digicam_hits as dh
    from hdtsim.render import digicam_simulate as ds

    wall, cpu, calls = defaultdict(float), defaultdict(float), defaultdict(int)
    lock = threading.Lock()

    def timed(owner, name, label):
        fn = getattr(owner, name)

        def wrapper(*a, **k):
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                with lock:
                    wall[label] += time.perf_counter() - t0
                    cpu[label] += time.thread_time() - c0
                    calls[label] += 1
        setattr(owner, name, wrapper)

    R = dg.DigicamRenderer
    for owner, name, label in ((ds, "build_scene", "scene (shared with the scan)"), (R, "__init__", "renderer set-up (ray grid)"),
                               (R, "plan", "plan"), (R, "_cast_windows", "cast (Mitsuba)"), (dh.HitAccumulator, "add", "hits to bins"),
                               (R, "_splat", "PSF-core splat"), (R, "light_truths", "light truth (one cast a batch)"),
                               (ds, "_finish_and_write", "finish (finishing threads)"), (ds, "render_calibration_images", "calibration views")):
        timed(owner, name, label)
    sc = load_scenario("hdt1b")
    for rep in range(repeat):
        out = Path(tempfile.mkdtemp()) / "run"
        run = RunDir(out).create()
        ctx = runner.RunContext(sc, run)
        runner._stage_target(ctx)
        runner._stage_simulate(ctx)
        wall.clear(), cpu.clear(), calls.clear()
        w0, c0 = time.perf_counter(), _cpu()
        extra = runner._stage_digicam(ctx)
        w, c = time.perf_counter() - w0, _cpu() - c0
        print(f"repeat {rep + 1}: digicam stage {w:.2f} s wall, {c:.2f} s CPU ({extra['digicam']['n_frames']} frames), "
              f"load {os.getloadavg()[0]:.2f}")
        for k in wall:
            print(f"  {k:32s} {wall[k]:7.3f} s wall {cpu[k]:7.3f} s thread CPU  x{calls[k]}")
        shutil.rmtree(out.parent, ignore_errors=True)


def cast(repeat: int, batches: int) -> None:
    """The hdt1b digicam's casts with and without the sphere cull (DigicamRenderer.CULL: the plan's
    rows trimmed to the culled sphere's image, the rays outside it masked, the kept ones ended at its
    far side): `batches` batches of frames spread over the run, each cast both ways `repeat` times,
    interleaved; per way the lattice rays generated, the rays traced, the hits and the median process
    CPU and wall of a pass; and whether the batches' radiance images are the same, bit for bit."""
    from hdtsim.campaign import runner
    from hdtsim.campaign.scenario import load_scenario
    from hdtsim.core.rundir import RunDir
    from hdtsim.render import digicam as dg
    from hdtsim.render import digicam_simulate as ds
    from hdtsim.render.camera_model import CameraModel
    from hdtsim.render.scene import build_scene

    sc = load_scenario("hdt1b")
    run = RunDir(Path(tempfile.mkdtemp()) / "run").create()
    ctx = runner.RunContext(sc, run)
    runner._stage_target(ctx)
    runner._stage_simulate(ctx)
    dcfg, m = sc.digicam, ctx.motion
    poses = ds.sled_pose_fn(m.trajectory, m.alignment)
    cam = CameraModel.from_config(dcfg.camera)
    lights = dg.light_table(ctx.target.truth, sc.target)
    r = dg.DigicamRenderer(build_scene(ctx.target.scene, hemisphere_mode="analytic"), cam, lights, dcfg.sampling, dcfg.psf)
    wz = float(ctx.target.truth.t_mrf_wall_m[2])
    ft = ds.frame_times(dcfg, ctx.led_t_s, (m.trajectory.t_start_s, m.trajectory.t_end_s),
                        lambda t: poses(t)[1][:, 2] > wz + dcfg.sequence.stop_after_wall_m, np.random.default_rng(0))
    nb = dcfg.sampling.batch_frames
    starts = np.linspace(0, len(ft.t_exposure_start_s) - nb, batches).astype(int)
    t0s = [ft.t_exposure_start_s[k:k + nb] for k in starts]
    plans, images, n_gen, n_cast, n_hit = {}, {}, {}, {}, {}
    for cull in (False, True):
        r.CULL = cull
        plans[cull] = [r.plan(poses, t, ft.exposure_s) for t in t0s]
        images[cull] = [r.render_exposures(poses, t, ft.exposure_s) for t in t0s]
        n_gen[cull] = sum(int((p["nu"] * p["nv"]).sum()) for p in plans[cull])
        n_cast[cull] = n_gen[cull] if not cull else sum(
            int(np.count_nonzero(np.asarray(r.window_rays(p, np.arange(len(p["n"])), cull=True)[2]))) for p in plans[cull])
        n_hit[cull] = sum(len(r._cast_windows(p, np.arange(len(p["n"])))) for p in plans[cull])
    same = all(np.array_equal(a.binned, b.binned) and np.array_equal(a.core, b.core)
               for ia, ib in zip(images[False], images[True]) for (a, _, _), (b, _, _) in zip(ia, ib))
    wall, cpu = {True: [], False: []}, {True: [], False: []}
    for rep in range(repeat):
        for cull in (False, True):
            r.CULL = cull
            w0, c0 = time.perf_counter(), _cpu()
            for p in plans[cull]:
                r._cast_windows(p, np.arange(len(p["n"])))
            wall[cull].append(time.perf_counter() - w0)
            cpu[cull].append(_cpu() - c0)
    r.CULL = True
    print(f"{len(t0s)} batches of {nb} frames; radiance images the same, bit for bit, with and without the cull: "
          f"{same}; load {os.getloadavg()[0]:.2f}")
    for cull in (False, True):
        print(f"  cull {str(cull):5s}: {n_gen[cull]:9d} lattice rays generated, {n_cast[cull]:9d} traced, {n_hit[cull]:9d} hits; "
              f"median CPU {np.median(cpu[cull]):.3f} s [{min(cpu[cull]):.3f}-{max(cpu[cull]):.3f}], "
              f"wall {np.median(wall[cull]):.3f} s over {repeat} passes")


def calibration(repeat: int) -> None:
    """The hdt1b calibration views: the 16 views' noise-free radiance (render_board_radiance), their
    PSF and noise, and (where render.digicam_cache exists) the cache's hit path; process CPU and wall,
    median of `repeat` passes after one untimed."""
    from hdtsim.campaign.scenario import load_scenario
    from hdtsim.core.seeds import stream
    from hdtsim.render import exposure as ex
    from hdtsim.render.calibration import _board_scene, calibration_views, render_board_radiance
    from hdtsim.render.camera_model import CameraModel, RayGrid

    sc = load_scenario("hdt1b")
    dcfg = sc.digicam
    cal = dcfg.calibration
    cam = CameraModel.from_config(dcfg.camera)
    grid = RayGrid.of(cam)
    views = calibration_views(cam, cal, stream(sc.seed, "digicam.calibration"))
    scene = _board_scene(cal)
    try:
        from hdtsim.render import digicam_cache
    except ImportError:
        digicam_cache = None
    parts = {"radiance (render_board_radiance)": lambda: [render_board_radiance(cam, cal, v, cal.samples_axis, scene, grid)
                                                          for v in views]}
    Ls = parts["radiance (render_board_radiance)"]()
    parts["PSF + noise"] = lambda: [ex.digitize(ex.expected_electrons(L, cam, dcfg.exposure, dcfg.psf), dcfg.exposure,
                                                np.random.default_rng(0)) for L in Ls]
    if digicam_cache is not None:
        key = digicam_cache.radiance_key(cam, cal, views)
        stack = np.stack(Ls)
        parts["cache store (compress + write)"] = lambda: digicam_cache.store(key, stack)
        parts["cache hit (key + decompress)"] = lambda: digicam_cache.load(digicam_cache.radiance_key(cam, cal, views),
                                                                           stack.shape)
    res = {k: ([], []) for k in parts}
    for rep in range(repeat + 1):
        for k, fn in parts.items():
            w0, c0 = time.perf_counter(), _cpu()
            fn()
            if rep:
                res[k][0].append(_cpu() - c0)
                res[k][1].append(time.perf_counter() - w0)
    print(f"hdt1b calibration, {len(views)} views, {cam.width_px}x{cam.height_px}, load {os.getloadavg()[0]:.2f}")
    for k, (c, w) in res.items():
        print(f"  {k:34s} CPU {np.median(c):.3f} s [{min(c):.3f}-{max(c):.3f}], wall {np.median(w):.3f} s")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--spp", type=int, default=256, help="spp of the mi.render reference")
    ap.add_argument("--parts", action="store_true", help="time the parts of the hdt1b digicam stage (--repeat times)")
    ap.add_argument("--cast", action="store_true", help="hdt1b casts with and without the sphere cull (--repeat passes)")
    ap.add_argument("--batches", type=int, default=8, help="with --cast: batches of frames spread over the run")
    ap.add_argument("--calibration", action="store_true", help="time the hdt1b calibration views' parts (--repeat passes)")
    args = ap.parse_args()
    if args.calibration:
        calibration(args.repeat)
        return
    if args.cast:
        cast(args.repeat, args.batches)
        return
    if args.parts:
        parts(args.repeat)
        return

    from hdtsim.core.rundir import RunDir
    from hdtsim.render import exposure as ex
    from hdtsim.render.camera_model import CameraModel
    from hdtsim.render.config import DigicamConfig
    from hdtsim.render.digicam import DigicamRenderer, intensity_centroids, light_table
    from hdtsim.render.digicam_simulate import frame_rng, render_frame
    from hdtsim.render.scene import build_scene
    from hdtsim.render.variant import mitsuba
    from hdtsim.targets.build import build_target_into_run
    from hdtsim.targets.config import TargetConfig
    from hdtsim.core.scene_model import SceneModel

    raw = yaml.safe_load((ROOT / "campaign/scenarios/hdt1b.yaml").read_text())
    tcfg = TargetConfig.model_validate(raw["target"])
    run = RunDir(Path(tempfile.mkdtemp()) / "run")
    res = build_target_into_run(tcfg, run, 1)
    dcfg = DigicamConfig()
    cam = CameraModel.from_config(dcfg.camera)
    lights = light_table(res.truth, tcfg)
    t0 = time.perf_counter()
    bundle = build_scene(res.scene, lights_emit=False, albedo_scale=0.0)
    r = DigicamRenderer(bundle, cam, lights, dcfg.sampling, dcfg.psf)
    print(f"setup (scene + ray grid) {time.perf_counter() - t0:.2f} s")
    R = Rotation.from_euler("y", -4, degrees=True) * Rotation.from_matrix(np.diag([-1.0, -1, 1]))

    def poses_at(z0, v=65.0):
        def poses(t):
            t = np.atleast_1d(np.asarray(t, float))
            p = np.stack([np.full_like(t, 0.3), np.full_like(t, 1.6), z0 + v * t], 1)
            return Rotation.from_quat(np.tile(R.as_quat(), (len(t), 1))), p
        return poses

    # ---- speed
    render_frame(r, dcfg, poses_at(200.0), 0.0, None, frame_rng(1, 0))  # compile
    ranges = (200.0, 450.0, 640.0)
    wall = {z: [] for z in ranges}
    cpu = {z: [] for z in ranges}
    nsub = {z: [] for z in ranges}
    for _ in range(args.repeat):
        for z0 in ranges:
            w0, c0 = time.perf_counter(), _cpu()
            for k in range(args.frames):
                _, _, n, _ = render_frame(r, dcfg, poses_at(z0), k / 30.0 * 0.02, None, frame_rng(1, k))
                nsub[z0].append(n)
            wall[z0].append((time.perf_counter() - w0) / args.frames * 1e3)
            cpu[z0].append((_cpu() - c0) / args.frames * 1e3)
    for z0 in ranges:
        print(f"{cam.width_px}x{cam.height_px}, camera {700 - z0:.0f} m from the wall: wall {np.median(wall[z0]):.1f} ms/frame "
              f"[{min(wall[z0]):.1f}-{max(wall[z0]):.1f}], CPU {np.median(cpu[z0]):.1f} ms/frame "
              f"[{min(cpu[z0]):.1f}-{max(cpu[z0]):.1f}] over {args.repeat} repeats; most sub-frames of a light {np.mean(nsub[z0]):.1f}")

    # ---- the integrator check
    mi = mitsuba()
    import drjit as dr

    doc = dict(res.document)
    doc["lights"] = [dict(lt, radiance_w_per_m2_sr=float(lc.radiance_w_per_m2_sr))
                     for lt, lc in zip(res.document["lights"], tcfg.lights)]
    cam0 = CameraModel.from_config(DigicamConfig.model_validate(
        {"camera": {"k1": 0, "k2": 0, "p1": 0, "p2": 0, "k3": 0}}).camera)
    z0 = 250.0
    Rm, tm = poses_at(z0)(np.array([0.0]))

    def still(t):
        t = np.atleast_1d(np.asarray(t, float))
        return Rotation.from_quat(np.tile(Rm[0].as_quat(), (len(t), 1))), np.tile(tm[0], (len(t), 1))

    to_world = np.eye(4)
    to_world[:3, :3] = (Rm[0] * Rotation.from_matrix(np.diag([-1.0, -1, 1]))).as_matrix()  # Mitsuba: x left, y up
    to_world[:3, 3] = tm[0] - bundle.origin_mrf_m
    sensor = {"type": "perspective", "fov": dcfg.camera.hfov_deg, "fov_axis": "x",
              "to_world": mi.ScalarTransform4f(to_world.tolist()),
              "film": {"type": "hdrfilm", "width": cam0.width_px, "height": cam0.height_px,
                       "rfilter": {"type": "box"}, "pixel_format": "luminance"},
              "sampler": {"type": "stratified", "sample_count": args.spp}}
    ref_bundle = build_scene(SceneModel.from_target(res.mesh, doc), lights_emit=True, albedo_scale=0.0, extra_objects={"cam": sensor})
    integ = mi.load_dict({"type": "direct"})
    r0 = DigicamRenderer(bundle, cam0, lights, dcfg.sampling, dcfg.psf)
    lt = r0.light_truth(Rm[0], tm[0])
    vis = np.flatnonzero(lt.in_image & ~lt.occluded & cam0.in_image(np.nan_to_num(lt.uv_px, nan=-1e9), 12))

    # 1. same rays
    plan = r0.plan(still, np.array([0.0]), dcfg.exposure.exposure_s)
    ray, _ = r0.window_rays(plan, np.arange(len(plan["n"])))
    n_rays = dr.width(ray.o)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(0, n_rays)
    L_direct = np.asarray(integ.sample(ref_bundle.scene, sampler, ray)[0][0], np.float64)
    pi = bundle.scene.ray_intersect_preliminary(ray)
    shape = np.asarray(dr.select(mi.Bool(pi.is_valid()), mi.Int(pi.shape_index), -1), np.int64)
    L_ours = r0.radiance_of_shape[shape]
    lit = L_ours > 0
    rel = np.abs(L_direct - L_ours)[lit] / L_ours[lit]
    print(f"1. same rays ({n_rays} rays of the frame's windows, {lit.sum()} on a fixture): direct vs ours, "
          f"max relative radiance difference {rel.max():.2e} on fixture rays, max radiance on the other rays "
          f"{np.abs(L_direct[~lit]).max(initial=0.0):.2e} W/(m^2 sr): the integrator choice moves no centroid")

    # 2. sampling: default vs 4x denser lattice
    dense = dcfg.sampling.model_copy(update={
        k: 4 * getattr(dcfg.sampling, k) for k in ("samples_axis_small", "samples_axis_max", "samples_axis_large",
                                                    "samples_axis_min_large")} | {
        "samples_across_disk": 4 * dcfg.sampling.samples_across_disk, "window_margin_small_px": 1.5})
    imgs = {}
    for label, scfg in (("default", dcfg.sampling), ("dense", dense)):
        rr = DigicamRenderer(bundle, cam0, lights, scfg, dcfg.psf)
        rr.exposure_radiance(still, 0.0, dcfg.exposure.exposure_s)
        t0 = time.perf_counter()
        rad, _, rays = rr.exposure_radiance(still, 0.0, dcfg.exposure.exposure_s)
        imgs[label] = (ex.expected_electrons(rad, cam0, dcfg.exposure, dcfg.psf), rays, time.perf_counter() - t0)
    half = 6 + np.nan_to_num(lt.radius_px[vis])
    dark = dcfg.exposure.dark_current_e_per_s * dcfg.exposure.exposure_s
    fc = {k: flux_centroids(v[0] - dark, lt.uv_px[vis], half) for k, v in imgs.items()}
    d_flux = np.hypot(*(fc["default"] - fc["dense"]).T)
    d_truth = np.hypot(*(fc["default"] - lt.uv_px[vis]).T)
    thr = {k: intensity_centroids(ex.noiseless_dn(v[0], dcfg.exposure), 254)[0] for k, v in imgs.items()}
    near = np.linalg.norm(thr["default"][:, None] - thr["dense"][None], axis=2).min(axis=1)
    gap = np.sort(np.linalg.norm(lt.uv_px[vis][:, None] - lt.uv_px[lt.in_front][None], axis=2), axis=1)[:, 1]
    iso = gap > 2 * half
    flux = {k: np.array([(v[0] - dark)[max(0, int(b - h)):int(b + h) + 1, max(0, int(a - h)):int(a + h) + 1].sum()
                         for (a, b), h in zip(lt.uv_px[vis], half)]) for k, v in imgs.items()}
    fr = flux["default"] / flux["dense"]
    print(f"2. sampling, {len(vis)} visible lights: default ({imgs['default'][1]} rays, {imgs['default'][2]:.3f} s) vs "
          f"dense ({imgs['dense'][1]} rays, {imgs['dense'][2]:.3f} s): flux centroid difference median "
          f"{np.median(d_flux):.4f} max {d_flux.max():.4f} px ({iso.sum()} isolated lights: max {d_flux[iso].max(initial=0):.4f} px; "
          f"the others share their window with a light 3-8 px away), flux ratio {fr.min():.4f}-{fr.max():.4f}; "
          f"isolated default vs projected truth median {np.median(d_truth[iso]):.4f} max {d_truth[iso].max(initial=0):.4f} px; "
          f"254-dN blob centroids median {np.median(near):.4f} max {near.max():.4f} px")

    # 3. mi.render(direct) vs ours binned, no PSF
    t0 = time.perf_counter()
    ref = np.array(mi.render(ref_bundle.scene, integrator=integ, spp=args.spp))[..., 0]
    t_ref = time.perf_counter() - t0
    binned = dcfg.sampling.model_copy(update={"large_radius_px": 1e-3, "samples_axis_large": 16,
                                              "samples_axis_min_large": 16})
    rb = DigicamRenderer(bundle, cam0, lights, binned, dcfg.psf)
    ours = rb.exposure_radiance(still, 0.0, dcfg.exposure.exposure_s)[0].binned
    half = 3 + np.nan_to_num(lt.radius_px[vis])
    c_ref = flux_centroids(ref, lt.uv_px[vis], half)
    c_ours = flux_centroids(ours, lt.uv_px[vis], half)
    d = np.hypot(*(c_ours - c_ref).T)
    flux_ratio = ours.sum() / ref.sum()
    print(f"3. mi.render(direct, {args.spp} spp, box filter) {t_ref:.1f} s vs ours binned (16 x 16 a pixel), "
          f"{len(vis)} lights: flux centroid difference median {np.median(d):.4f} max {d.max():.4f} px, "
          f"total flux ratio {flux_ratio:.5f}")


if __name__ == "__main__":
    main()
