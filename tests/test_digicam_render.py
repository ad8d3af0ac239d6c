"""Rendered digicam frames: blobs, centroids, background, the LED, determinism, calibration, files."""
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy import stats
from scipy.spatial.transform import Rotation

from hdtsim.core.rundir import RunDir
from hdtsim.render import exposure as ex
from hdtsim.render.calibration import calibrate, render_calibration_images
from hdtsim.render.camera_model import CameraModel
from hdtsim.render.config import DigicamConfig
from hdtsim.render.digicam import DigicamRenderer, light_table
from hdtsim.render.digicam_io import png_bytes, read_frames_table, read_png, read_truth_table
from hdtsim.render.digicam_simulate import frame_rng, render_frame, simulate_digicam
from hdtsim.render.scene import build_scene
from hdtsim.targets.build import build_target_into_run
from hdtsim.targets.config import TargetConfig
from hdtsim.targets.io import read_ply
from stats_helper import assert_counts, bonferroni

ROOT = Path(__file__).resolve().parents[1]
R_MOUNT = Rotation.from_euler("y", -3, degrees=True) * Rotation.from_matrix(np.diag([-1.0, -1, 1]))


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    raw = yaml.safe_load((ROOT / "campaign/scenarios/small.yaml").read_text())
    tcfg = TargetConfig.model_validate(raw["target"])
    run = RunDir(tmp_path_factory.mktemp("dc") / "run")
    res = build_target_into_run(tcfg, run, 1)
    mesh = read_ply(run.truth / "target.ply")
    return tcfg, res, mesh


def _setup(small, scale=0.5, **cfg):
    tcfg, res, mesh = small
    dcfg = DigicamConfig.model_validate(cfg)
    cam = CameraModel.from_config(dcfg.camera).scaled(scale)
    bundle = build_scene(res.scene, lights_emit=False, albedo_scale=0.0)
    r = DigicamRenderer(bundle, cam, light_table(res.truth, tcfg), dcfg.sampling, dcfg.psf)
    return dcfg, cam, r


def straight_poses(z0=60.0, v=70.0, x=1.0, y=1.5):
    def poses(t):
        t = np.atleast_1d(np.asarray(t, float))
        p = np.stack([np.full_like(t, x), np.full_like(t, y), z0 + v * t], axis=1)
        return Rotation.from_quat(np.tile(R_MOUNT.as_quat(), (len(t), 1))), p
    return poses


def test_blobs_saturate_background_stays_dark_centroids_on_truth(small):
    dcfg, cam, r = _setup(small)
    poses = straight_poses()
    img, e, n_sub, _ = render_frame(r, dcfg, poses, 0.0, None, frame_rng(1, 0))
    R, t = poses(np.array([0.5 * dcfg.exposure.exposure_s]))
    lt = r.light_truth(R[0], t[0])
    vis = np.flatnonzero(lt.in_image & ~lt.occluded)
    assert len(vis) >= 6
    uv = lt.uv_px
    # background: far from every light in the frame
    vv, uu = np.indices(img.shape)
    near = np.zeros(img.shape, bool)
    for j in np.flatnonzero(lt.in_front):
        near |= np.hypot(uu - uv[j, 0], vv - uv[j, 1]) < 15 + lt.radius_px[j]
    assert img[~near].max() < 254 and img[~near].mean() < 10
    checked = 0
    for j in vis:
        others = np.delete(uv[vis], np.flatnonzero(vis == j), axis=0)
        if (np.hypot(*(others - uv[j]).T) < 25).any() or not cam.in_image(uv[j:j + 1], 14)[0]:
            continue
        u, v = uv[j]
        i0, j0 = int(round(v)), int(round(u))
        win = img[i0 - 12:i0 + 13, j0 - 12:j0 + 13].astype(float)
        assert (win > 254).sum() >= 9  # saturated, several pixels wide
        w = np.clip(win - dcfg.exposure.black_level_dn, 0, None)
        gv, gu = np.mgrid[i0 - 12:i0 + 13, j0 - 12:j0 + 13]
        c = np.array([(w * gu).sum() / w.sum(), (w * gv).sum() / w.sum()])
        assert np.hypot(*(c - uv[j])) < 0.2, (lt.range_m[j], c - uv[j])
        checked += 1
    assert checked >= 3


def test_led_frame_and_not_before(small):
    dcfg, cam, r = _setup(small)
    poses = straight_poses()
    period, exp_s = 1 / dcfg.sequence.fps_hz, dcfg.exposure.exposure_s
    t_led = 0.1 + 0.3 * period
    x, y, z = dcfg.led.position_cam_m
    u0, v0 = cam.normalized_to_pixels(np.array([x / z]), np.array([y / z]))[0]
    lit = []
    for k in range(4):  # exposures start at 0.1 + (k - 2) * period
        t_start = 0.1 + (k - 2) * period
        img, *_ = render_frame(r, dcfg, poses, t_start, t_led, frame_rng(1, k))
        lit.append(bool((img[int(v0) - 5:int(v0) + 6, int(u0) - 5:int(u0) + 6] > 254).all()))
    assert lit == [False, False, False, True]  # the exposure of frame 2 ended before the LED lit
    assert ex.lit_fraction(0.1 + period, exp_s, t_led, dcfg.led.duration_s) == 1.0


def test_same_seed_same_bytes(small):
    dcfg, cam, r = _setup(small, scale=0.25)
    poses = straight_poses()
    a = png_bytes(render_frame(r, dcfg, poses, 0.0, None, frame_rng(7, 3))[0])
    b = png_bytes(render_frame(r, dcfg, poses, 0.0, None, frame_rng(7, 3))[0])
    c = png_bytes(render_frame(r, dcfg, poses, 0.0, None, frame_rng(8, 3))[0])
    assert a == b and a != c


def test_calibration_round_trip():
    dcfg = DigicamConfig()
    cam = CameraModel.from_config(dcfg.camera).scaled(0.5)
    images, views = render_calibration_images(cam, dcfg, np.random.default_rng(1), np.random.default_rng(2))
    res = calibrate(images, dcfg.calibration)
    assert res["n_views"] >= 12
    assert abs(res["K"][0, 0] / cam.fx - 1) < 0.005 and abs(res["K"][1, 1] / cam.fy - 1) < 0.005
    assert abs(res["dist"][0] / cam.dist[0] - 1) < 0.10


def test_sequence_files_and_truth(small, tmp_path):
    tcfg, res, mesh = small
    dcfg = DigicamConfig.model_validate({"camera": {"width_px": 240, "height_px": 160},
                                         "sequence": {"frames_before_led": 2, "max_frames": 6},
                                         "calibration": {"n_views": 2}})
    run = RunDir(tmp_path / "run").create()
    out = simulate_digicam(run, dcfg, res.truth, res.scene, straight_poses(), (0.0, 1.0), 0.1, seed=3,
                           lights=light_table(res.truth, tcfg))
    assert out.n_frames == 6 and out.led_frame in (2, 3)
    frames = read_frames_table(run)
    assert list(frames["frame_index"]) == list(range(6)) and set(frames) == {"frame_index", "file"}
    img = read_png(run.sensors / "digicam" / frames["file"][0])
    assert img.dtype == np.uint8 and img.shape == (160, 240)
    truth = read_truth_table(run)
    L = len(res.truth.light_ids)
    assert len(truth["frame_index"]) == 6 * L
    assert np.allclose(np.diff(truth["t_s"][::L]), 1 / 30)
    # truth centres are OpenCV's projection of the light at the recorded pose
    cam = CameraModel.from_config(dcfg.camera)
    k = 4
    sel = truth["frame_index"] == k
    R_mrf_cam = Rotation.from_quat(np.stack([truth[q][sel][0] for q in ("qx", "qy", "qz", "qw")]))
    t = np.array([truth[c][sel][0] for c in ("cam_x_m", "cam_y_m", "cam_z_m")])
    P = res.truth.light_position_mrf_m
    ref, _ = cv2.projectPoints(P, R_mrf_cam.inv().as_rotvec(), -R_mrf_cam.inv().apply(t), cam.K, cam.dist_coeffs)
    front = truth["in_front"][sel]
    got = np.stack([truth["u_px"][sel], truth["v_px"][sel]], 1)
    assert np.abs(got[front] - ref.reshape(-1, 2)[front]).max() < 1e-6
    assert len(list((run.sensors / "digicam" / "calibration").glob("*.png"))) == 2


def _still(R, t):
    def poses(ts):
        ts = np.atleast_1d(np.asarray(ts, float))
        return Rotation.from_quat(np.tile(R.as_quat(), (len(ts), 1))), np.tile(np.asarray(t, float), (len(ts), 1))
    return poses


def test_batch_equals_single_frames(small):
    """Exposures cast together in one wavefront give the same radiance, bit for bit, as one by one."""
    dcfg, cam, r = _setup(small, scale=0.25)
    poses = straight_poses(z0=200.0)
    t0s = np.array([0.0, 0.01, 0.03])
    batch = r.render_exposures(poses, t0s, dcfg.exposure.exposure_s)
    for t0, (img, nsub, rays) in zip(t0s, batch):
        one, nsub1, rays1 = r.render_exposures(poses, np.array([t0]), dcfg.exposure.exposure_s)[0]
        assert rays == rays1 and (nsub == nsub1).all()
        assert np.array_equal(img.binned, one.binned) and np.array_equal(img.core, one.core)


def test_subframes_follow_each_lights_own_motion(small):
    """Near lights sweep across the image faster than far ones (a 10 ms exposure, 60 to 150 m out):
    each light gets the sub-frames its own motion needs, not the fastest light's."""
    dcfg, cam, r = _setup(small)
    poses = straight_poses(z0=150.0)
    exp_s = 0.01
    p = r.plan(poses, np.array([0.0]), exp_s)
    nsub = p["nsub"][0]
    R, t = poses(np.array([0.0, exp_s]))
    uv0 = r.light_truth(R[0], t[0]).uv_px
    uv1 = r.light_truth(R[1], t[1]).uv_px
    lt = r.light_truth(*poses(np.array([0.5 * exp_s])))
    ok = lt.in_front & np.isfinite(uv0).all(1) & np.isfinite(uv1).all(1)
    need = np.clip(np.ceil(np.hypot(*(uv1 - uv0).T) / dcfg.sampling.max_blur_step_px), 1, dcfg.sampling.max_subframes)
    assert (nsub[ok] >= need[ok]).all()  # no light blurs more than the step between sub-frames
    vis = ok & lt.in_image
    assert nsub[vis].max() > 1 and nsub[vis].min() < nsub[vis].max()


def test_oversized_window_of_an_off_axis_light_is_dropped(small):
    """A light 0.7 m away, 45 degrees off axis, has a radius bound of hundreds of pixels about a
    projection far outside the image: the cone test leaves it no rays."""
    tcfg, res, mesh = small
    dcfg, cam, r = _setup(small)
    j = 0
    P = r.lights.position_mrf_m[j]
    t = P + np.array([0.5, 0.0, -0.5])
    R, tt = _still(R_MOUNT, t)(np.array([0.0]))
    _, uv, front, rad = r.light_geometry(R[0], tt[0])
    assert front[j] and rad[j] > 50
    p = r.plan(_still(R_MOUNT, t), np.array([0.0]), dcfg.exposure.exposure_s)
    assert j not in set(p["light"].tolist())


def test_subpixel_light_centroid_on_truth(small):
    """A far, sub-pixel light, noise-free: the flux centroid of its PSF-splatted electrons is within
    0.01 px of the projected centre (the lattice adapts to the disk: >= 100 hits across it)."""
    dcfg, cam, r = _setup(small, scale=1.0)
    poses = straight_poses(z0=-200.0)  # 500 m from the wall
    exp_s = dcfg.exposure.exposure_s
    rad, _, _ = r.exposure_radiance(poses, 0.0, exp_s)
    e = ex.expected_electrons(rad, cam, dcfg.exposure, dcfg.psf)
    lt = r.light_truth(*poses(np.array([0.5 * exp_s])))
    vis = np.flatnonzero(lt.in_image & ~lt.occluded & cam.in_image(np.nan_to_num(lt.uv_px, nan=-1e9), 20))
    checked = 0
    for j in vis:
        others = np.delete(lt.uv_px[vis], np.flatnonzero(vis == j), axis=0)
        if (np.hypot(*(others - lt.uv_px[j]).T) < 30).any():
            continue
        assert lt.radius_px[j] < 0.5
        u, v = lt.uv_px[j]
        i0, j0 = int(round(v)), int(round(u))
        w = e[i0 - 12:i0 + 13, j0 - 12:j0 + 13].astype(float) - dcfg.exposure.dark_current_e_per_s * exp_s
        gv, gu = np.mgrid[i0 - 12:i0 + 13, j0 - 12:j0 + 13]
        c = np.array([(w * gu).sum() / w.sum(), (w * gv).sum() / w.sum()])
        assert np.hypot(*(c - lt.uv_px[j])) < 0.01, c - lt.uv_px[j]
        checked += 1
    assert checked >= 2


def _dark_dn_pmf(e0: float, exp_cfg) -> np.ndarray:
    """The law of a dark pixel's dN from its definition (docs/digicam.md): e = Poisson(e0) (below the
    full well) + N(0, read noise); dN = clip(floor(gain e + black + 1/2), 0, 255), so dN = k for
    (k - 1/2 - black) / gain <= e < (k + 1/2 - black) / gain; the end bins take the tails."""
    n = np.arange(0, 80)
    pn = stats.poisson.pmf(n, e0)
    e = np.minimum(n, exp_cfg.full_well_e)
    edges = (np.arange(257) - 0.5 - exp_cfg.black_level_dn) / exp_cfg.gain_dn_per_e
    below = stats.norm.cdf(edges[None, :], loc=e[:, None], scale=exp_cfg.read_noise_e)  # P(e < edge)
    below[:, 0], below[:, -1] = 0.0, 1.0
    return pn @ np.diff(below, axis=1)


def test_background_noise_has_the_exact_law():
    """The dark pixels' fast draw (one Bernoulli process + a table) has the law of Poisson shot noise +
    Gaussian read noise + rounding (chi-square goodness of fit over 2.6 million pixels), and so do
    the pixels that get their own Poisson and Gaussian draws; pixels above the dark level get those."""
    dcfg = DigicamConfig()
    e0 = np.float32(dcfg.exposure.dark_current_e_per_s * dcfg.exposure.exposure_s)
    pmf = _dark_dn_pmf(float(e0), dcfg.exposure)
    vals, cdf = ex.background_dn_table(float(e0), dcfg.exposure)
    table = np.zeros(256)
    table[vals] = np.diff(np.r_[0, cdf])
    np.testing.assert_allclose(table, pmf, rtol=0, atol=1e-12)  # the table is that law
    a2 = bonferroni(2)
    # the fast path: a dark image with one bright pixel
    img = np.full((240, 360), e0, np.float32)
    img[5, 5] = 1e6
    dark = img == e0
    rng = np.random.default_rng(3)
    hist = np.zeros(256)
    for _ in range(30):
        dn = ex.digitize(img, dcfg.exposure, rng)
        assert dn[5, 5] == 255
        hist += np.bincount(dn[dark], minlength=256)
    assert_counts(hist, pmf, alpha=a2, what="dN of the dark pixels (table draw)")
    # the pixel-by-pixel path: most of the image above its minimum (0 e here), so every pixel is drawn alone
    img2 = np.full((240, 360), e0, np.float32)
    img2[:, :60] = 0.0
    hist2 = np.zeros(256)
    for _ in range(30):
        dn = ex.digitize(img2, dcfg.exposure, rng)
        hist2 += np.bincount(dn[:, 60:].ravel(), minlength=256)
    assert_counts(hist2, pmf, alpha=a2, what="dN of the dark pixels (own draws)")


def test_sphere_cull_gives_the_images_of_every_lattice_ray(small):
    """The cull (DigicamRenderer.CULL: the plan's rows trimmed to the image of the light's sphere grown
    by the cull margin, the rays outside the grown sphere masked, the others traced only to its far
    side) leaves the hits, and so the images, bit for bit those of tracing every lattice ray of the
    untrimmed windows to infinity: far sub-pixel lights, near resolved ones, moving lights with
    sub-frames, a pole light in front of wall lights. The trim drops no ray the mask keeps, and the cull
    traces fewer rays (62-43 % of the lattice rays here and in hdt1b)."""
    dcfg, cam, r = _setup(small, scale=0.5)
    mi = r.caster.mi
    for z0, exp_s in ((-300.0, 1e-3), (60.0, 1e-3), (150.0, 0.01)):
        poses = straight_poses(z0=z0)
        t0s = np.array([0.0, 0.02])
        imgs, plans = {}, {}
        for cull in (False, True):
            r.CULL = cull
            try:
                imgs[cull] = r.render_exposures(poses, t0s, exp_s)
                plans[cull] = r.plan(poses, t0s, exp_s)
            finally:
                r.CULL = True
        for (a, na, ra), (b, nb, rb) in zip(imgs[False], imgs[True]):
            assert rb <= ra and (na == nb).all()
            assert np.array_equal(a.binned, b.binned) and np.array_equal(a.core, b.core)
        assert sum(float(i.binned.sum() + i.core.sum()) for i, _, _ in imgs[True]) > 0  # lights are seen
        traced = {}
        for cull, p in plans.items():  # the mask on the untrimmed and on the trimmed rows
            traced[cull] = int(np.count_nonzero(np.asarray(r.window_rays(p, np.arange(len(p["n"])), cull=True)[2])))
        assert traced[True] == traced[False]  # the trim drops no ray the mask keeps
        lattice = int((plans[False]["nu"] * plans[False]["nv"]).sum())
        assert int((plans[True]["nu"] * plans[True]["nv"]).sum()) < lattice and traced[True] < 0.8 * lattice
        # every hit of the full cast is a ray the mask keeps
        p = plans[False]
        sel = np.arange(len(p["n"]))
        ray, want = r.window_rays(p, sel)
        _, _, keep = r.window_rays(p, sel, cull=True)
        pi = r.caster.scene.ray_intersect_preliminary(ray, coherent=True)
        hit = np.asarray(mi.Bool(pi.is_valid()) & (mi.Int32(pi.shape_index) == want))
        assert hit.any() and not (hit & ~np.asarray(keep)).any()


def test_expected_electrons_on_the_lit_box_equal_the_whole_image(small):
    """expected_electrons works on the box of the non-zero inputs grown by the PSF's reach: the same
    electrons, bit for bit, as the camera equation, the PSF and the dark charge over the whole image
    (far and near lights, the LED, a plain radiance image, an all-dark one, a light at the image edge)."""
    dcfg, cam, r = _setup(small, scale=0.5)
    exp_cfg, psf = dcfg.exposure, dcfg.psf
    k = np.float32(ex.electrons_per_radiance_s(cam, exp_cfg) * exp_cfg.exposure_s)
    dark = np.float32(exp_cfg.dark_current_e_per_s * exp_cfg.exposure_s)
    cases = []
    for z0 in (-200.0, 60.0):
        rad, _, _ = r.exposure_radiance(straight_poses(z0=z0), 0.0, exp_cfg.exposure_s)
        cases.append((rad, ex.led_electrons(cam, exp_cfg, dcfg.led, 0.5)))
        cases.append((rad, None))
    edge = np.zeros((cam.height_px, cam.width_px), np.float32)
    edge[0, -1], edge[5, 3] = 30.0, 2.0
    cases += [(edge, None), (np.zeros_like(edge), None)]
    lit = 0
    for rad, led in cases:
        got = ex.expected_electrons(rad, cam, exp_cfg, psf, led)
        if hasattr(rad, "binned"):
            binned, core = rad.binned * k, rad.core * k
        else:
            binned, core = rad * k, None
        if led is not None:
            binned = binned + led
        want = ex.apply_psf(binned, psf, core) + dark
        assert got.dtype == np.float32 and np.array_equal(got, want)
        lit += int((got > dark).any())
    assert lit == len(cases) - 1


def test_calibration_outline_mask_keeps_every_pixel_of_the_exact_mask():
    """The projected-outline mask (board_outline_pixels) is a superset of the per-pixel ray mask
    (board_pixels) over many views, full size and a quarter size, tilted up to 60 degrees and off
    centre; it adds no more than a thin ring; and a view rendered through it equals the full cast."""
    from hdtsim.render.calibration import (_board_scene, board_outline_pixels, board_pixels, calibration_views,
                                           render_board_radiance)
    from hdtsim.render.camera_model import RayGrid

    n_views = 0
    for scale, tilt in ((1.0, 40.0), (0.25, 60.0)):
        dcfg = DigicamConfig.model_validate({"calibration": {"n_views": 24, "max_tilt_deg": tilt}})
        cam = CameraModel.from_config(dcfg.camera).scaled(scale)
        grid = RayGrid(cam)
        for v in calibration_views(cam, dcfg.calibration, np.random.default_rng(11)):
            R_bc = v.R_cam_board.inv().as_matrix()
            o = -R_bc @ np.asarray(v.t_cam_board_m, float)
            exact = board_pixels(grid, R_bc, o, dcfg.calibration, cam.width_px, cam.height_px)
            fast = board_outline_pixels(cam, R_bc, o, dcfg.calibration)
            assert fast is not None and exact.any()
            assert not (exact & ~fast).any()
            assert fast.sum() - exact.sum() < 4 * (cam.width_px + cam.height_px)
            n_views += 1
    assert n_views == 48
    # the board behind the camera: no outline mask (the exact mask is used)
    assert board_outline_pixels(cam, R_bc, -o, dcfg.calibration) is None
    dcfg = DigicamConfig()
    cam = CameraModel.from_config(dcfg.camera).scaled(0.5)
    grid, scene = RayGrid(cam), _board_scene(dcfg.calibration)
    for v in calibration_views(cam, dcfg.calibration, np.random.default_rng(5))[:2]:
        for n in (2, 3):
            np.testing.assert_array_equal(render_board_radiance(cam, dcfg.calibration, v, n, scene, grid),
                                          render_board_radiance(cam, dcfg.calibration, v, n, scene, grid, cull=False))


def test_calibration_radiance_cache_gives_the_same_bytes(tmp_path, monkeypatch):
    """The views' noise-free radiance is cached by content (render.digicam_cache): a second render of
    the same camera, board and poses renders nothing and records the same images, byte for byte, as
    rendering without the cache; the noise is still the run's own; another pose or camera is another
    key; a damaged entry is a miss."""
    from hdtsim.render import calibration as cal_mod
    from hdtsim.render import digicam_cache

    monkeypatch.setenv("HDTSIM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(digicam_cache, "_MEMORY", {})
    dcfg = DigicamConfig.model_validate({"calibration": {"n_views": 3}})
    cam = CameraModel.from_config(dcfg.camera).scaled(0.25)
    calls = []
    real = cal_mod.render_board_radiance

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(cal_mod, "render_board_radiance", counted)

    def images(cache, views_seed=1, noise_seed=2, camera=cam):
        return cal_mod.render_calibration_images(camera, dcfg, np.random.default_rng(views_seed),
                                                 np.random.default_rng(noise_seed), cache=cache)[0]

    ref = images(cache=False)
    assert len(calls) == 3
    first = images(cache=True)  # a miss: rendered and stored
    assert len(calls) == 6 and len(list(digicam_cache.cache_dir().glob("*.npy.z"))) == 1
    monkeypatch.setattr(digicam_cache, "_MEMORY", {})  # a new process: from the disk
    second = images(cache=True)
    assert len(calls) == 6
    for a, b, c in zip(ref, first, second):
        assert png_bytes(a) == png_bytes(b) == png_bytes(c)
    other_noise = images(cache=True, noise_seed=3)
    assert len(calls) == 6 and any(not np.array_equal(a, b) for a, b in zip(ref, other_noise))
    images(cache=True, views_seed=4)  # other poses
    images(cache=True, camera=CameraModel.from_config(dcfg.camera.model_copy(update={"k1": -0.3})).scaled(0.25))
    assert len(calls) == 12 and len(list(digicam_cache.cache_dir().glob("*.npy.z"))) == 3
    for p in digicam_cache.cache_dir().glob("*.npy.z"):
        p.write_bytes(p.read_bytes()[:100])  # damaged on disk
    monkeypatch.setattr(digicam_cache, "_MEMORY", {})
    again = images(cache=True)
    assert len(calls) == 15 and all(png_bytes(a) == png_bytes(b) for a, b in zip(ref, again))
