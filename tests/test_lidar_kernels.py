"""The compiled LIDAR stages against their numpy/scipy definitions, and thread-count independence."""
import numba
import numpy as np
from scipy.spatial.transform import Rotation

from lidar_helpers import exact_cfg, small_geometry, small_sections, static_pose_fn
from hdtsim.lidarsim._kernels import power_extent, pulse_truth
from hdtsim.lidarsim.config import RadiometryConfig
from hdtsim.lidarsim.pattern import scan_pulses
from hdtsim.lidarsim.scan import simulate_scan
from hdtsim.lidarsim.waveform import cell_range_extent_m, received_power_w


def test_compiled_pose_equals_the_scipy_pose_per_pulse():
    from hdtsim.core.seeds import stream
    from hdtsim.lidarsim.simulate import lidar_pose_fn
    from hdtsim.sled.alignment import exact_alignment
    from hdtsim.sled.trajectory import build_trajectory
    from hdtsim.targets.truth import build_truth

    sc = small_sections()
    traj = build_trajectory(sc.sled, build_truth(sc.target), stream(sc.seed, "sled.trajectory"))
    fn = lidar_pose_fn(traj, exact_alignment(sc.sled))
    assert hasattr(fn, "arrays")
    k = traj.knots_s
    t = np.sort(np.concatenate([np.linspace(traj.t_start_s, traj.t_end_s, 20001),
                                k[(k >= traj.t_start_s) & (k <= traj.t_end_s)]]))
    pose = fn(t)
    R, org, q = fn.arrays(t)
    assert np.abs(org - pose.translation_m).max() < 1e-9
    ang = (Rotation.from_matrix(R[::50]).inv() * pose.rotation[::50]).magnitude()
    assert ang.max() < 1e-12
    assert np.abs(R - pose.rotation.as_matrix()).max() < 1e-12
    assert np.abs(q - pose.rotation.as_quat()).max() < 1e-12


def test_power_and_extent_kernel_equals_the_lidar_equation():
    rc = RadiometryConfig(atmosphere_extinction_per_km=0.3)
    rng = np.random.default_rng(3)
    P, N = 50, 7
    R = rng.uniform(5.0, 600.0, P * N)
    R[::11] = np.inf
    cosi = rng.uniform(0.0, 1.0, P * N)
    part = rng.integers(0, 4, P * N).astype(np.int32)
    refl = np.array([0.0, 0.2, 0.5, 0.9])
    w = rng.uniform(0.05, 0.2, N)
    cw = rng.uniform(1e-4, 1e-3, N)
    k_pow = rc.peak_power_w * (np.pi * rc.receiver_aperture_diameter_m ** 2 / 4) * rc.system_efficiency / np.pi
    gate = 500.0
    pw, ext = power_extent(R, cosi, part, refl, w, cw, k_pow, 2e-3 * rc.atmosphere_extinction_per_km, gate, 200.0)
    want = received_power_w(np.tile(w, P), refl[part], cosi, R, rc)
    want = np.where(R <= gate, want, 0.0)
    np.testing.assert_allclose(pw, want, rtol=1e-13, atol=0)
    np.testing.assert_allclose(ext, cell_range_extent_m(R, cosi, np.tile(cw, P)), rtol=1e-13, atol=0)


def test_pulse_truth_kernel_equals_the_unique_bookkeeping():
    rng = np.random.default_rng(5)
    P, N = 300, 19
    part = rng.integers(0, 5, (P, N)).astype(np.int32)
    part[::7] = 3  # whole pulses on one part
    part[1::9] = 0  # whole misses
    w = rng.uniform(0.01, 0.1, N)
    w /= w.sum()
    krow, kpart, frac, dom_id, dom_f, sec_id, sec_f, miss, n_parts = pulse_truth(part, w)
    for p in range(P):
        ids, inv = np.unique(part[p], return_inverse=True)
        f = np.bincount(inv, w)
        m = krow == p
        np.testing.assert_array_equal(kpart[m], ids)
        np.testing.assert_allclose(frac[m], f, rtol=1e-14)
        hit = ids != 0
        order = np.lexsort((ids[hit], -f[hit]))
        hi, hf = ids[hit][order], f[hit][order]
        assert n_parts[p] == hit.sum()
        assert miss[p] == (f[~hit].sum() if (~hit).any() else 0.0)
        assert (dom_id[p], dom_f[p]) == ((hi[0], hf[0]) if len(hi) else (0, 0.0))
        assert (sec_id[p], sec_f[p]) == ((hi[1], hf[1]) if len(hi) > 1 else (0, 0.0))


def test_results_do_not_depend_on_the_thread_count_or_the_coherent_flag():
    geom = small_geometry("analytic")
    cfg = exact_cfg(noise=True, beam={"divergence_mrad": 2.0, "n_subrays": 19},
                    scan={"samples_per_line": 80, "lines_per_frame": 20, "line_period_s": 80 / 8000})
    fn = static_pose_fn([-6.0, 2.5, 215.0], 0.0, 0.0)
    pulses = scan_pulses(cfg.scan, 0.0, 2 * 20 * 80 / 8000 - 1e-6)
    n0 = numba.get_num_threads()
    recs = []
    try:
        for n in sorted({1, n0}):
            numba.set_num_threads(n)
            recs.append(simulate_scan(cfg, geom, pulses, fn, seed=4))
    finally:
        numba.set_num_threads(n0)
    recs.append(simulate_scan(cfg.model_copy(update={"coherent": not cfg.coherent}), geom, pulses, fn, seed=4))
    assert len(recs[0].returns["t"]) > 100
    for a in recs[1:]:
        for tab in ("returns", "truth", "returns_truth", "parts_truth"):
            for k, v in getattr(recs[0], tab).items():
                assert np.asarray(v).tobytes() == np.asarray(getattr(a, tab)[k]).tobytes(), (tab, k)


def test_box_echo_samples_equal_the_closed_form():
    """The lattice table of Phi on the box edges: the sampled echo equals
    P s sqrt(2 pi) / a [Phi((r - R + a/2) / s) - Phi((r - R - a/2) / s)] to 1e-8 of its peak."""
    from scipy.special import ndtr

    from hdtsim.lidarsim.config import WaveformConfig
    from hdtsim.lidarsim.waveform import build_waveforms

    cfg = WaveformConfig()
    rng = np.random.default_rng(8)
    a = np.array([0.2, 0.5, 1.0, 3.0, 7.5, 40.0])
    R = rng.uniform(100.0, 400.0, len(a))
    wf = build_waveforms(R[:, None], np.full((len(a), 1), 1e-6), cfg, a[:, None])
    s = wf.sigma_m
    for g in range(len(wf.seg_len)):
        i = wf.seg_pulse[g]
        r = (wf.seg_bin0[g] + np.arange(wf.seg_len[g])) * wf.bin_m
        got = wf.samples_w[wf.seg_offset[g]:wf.seg_offset[g] + wf.seg_len[g]]
        if a[i] < 0.5 * s:  # sampled as a Gaussian of the same energy
            se = np.sqrt(s * s + a[i] ** 2 / 12)
            want = 1e-6 * s / se * np.exp(-0.5 * ((r - R[i]) / se) ** 2)
        else:
            want = 1e-6 * s * np.sqrt(2 * np.pi) / a[i] * (ndtr((r - R[i] + a[i] / 2) / s) - ndtr((r - R[i] - a[i] / 2) / s))
        assert np.abs(got - want).max() <= 1e-8 * want.max(), (a[i], np.abs(got - want).max() / want.max())


def test_fused_chain_equals_the_array_kernels():
    """lidarsim._fused.pulse_chain (per pulse: refine, lidar equation, waveform, peaks, truth) gives
    what the array kernels give on the same Mitsuba hits (noise off): refine_hits, power_extent,
    build_waveforms(skip_undetectable), detect, echo_truth and pulse_truth."""
    from hdtsim.lidarsim._fused import pulse_chain
    from hdtsim.lidarsim._kernels import beam_axes_mrf, echo_truth, refine_hits
    from hdtsim.lidarsim.beam import beam_layout
    from hdtsim.lidarsim.scan import chain_constants
    from hdtsim.lidarsim.waveform import build_waveforms, detect

    geom = small_geometry("analytic")
    cfg = exact_cfg(beam={"divergence_mrad": 3.0, "n_subrays": 19},
                    scan={"samples_per_line": 80, "lines_per_frame": 40, "line_period_s": 80 / 8000})
    fn = static_pose_fn([-6.0, 2.5, 215.0], 0.0, 0.0)
    pulses = scan_pulses(cfg.scan, 0.0, 40 * 80 / 8000 - 1e-6)
    P = len(pulses)
    lay = beam_layout(cfg.beam.divergence_mrad * 1e-3, cfg.beam.n_subrays, cfg.beam.truncation)
    N = lay.n
    pose = fn(pulses.t)
    R = pose.rotation.as_matrix().reshape(P, 3, 3)
    org = np.ascontiguousarray(np.broadcast_to(pose.translation_m, (P, 3)), dtype=float)
    B, A, E, beams32 = beam_axes_mrf(pulses.az_cmd_rad, pulses.el_cmd_rad, R, org,
                                     np.asarray(geom.bundle.origin_mrf_m, float))
    scene, det = chain_constants(cfg, geom, lay, np.uint64(0))
    off = scene[10]
    t32, shape, prim = geom.trace_beams(beams32, off)
    pid = np.arange(P, dtype=np.int64)
    (n_echo, e_rng, e_amp, e_part, e_frac, e_tr, e_xyz, b_hit, b_rng, b_part, b_xyz,
     nk, kp, kf, dom_id, dom_f, sec_id, sec_f, miss, n_parts) = pulse_chain(
        np.arange(P, dtype=np.int64), org, B, A, E, t32, shape, prim, *scene, pid, *det, 8)

    # the array path on the same hits
    d = B[:, None, :] + off[None, :, 0, None] * A[:, None, :] + off[None, :, 1, None] * E[:, None, :]
    d = (d / np.linalg.norm(d, axis=2, keepdims=True)).reshape(-1, 3)
    hit, rng, part, cosi, pt = refine_hits(org, d, t32, shape, prim, *scene[:8], scene[8], N)
    k_pow, atm_k, r_gate, max_ext = scene[13:17]
    pw, ext = power_extent(rng, cosi, part, scene[9], lay.weight, lay.cell_width_rad, k_pow, atm_k, r_gate, max_ext)
    wf = build_waveforms(rng.reshape(P, N), pw.reshape(P, N), cfg.waveform, ext.reshape(P, N),
                         skip_undetectable=True)
    ech = detect(wf, cfg.waveform)
    seg0 = np.searchsorted(ech.seg, np.arange(len(wf.seg_len) + 1))
    t_part, t_frac, t_rng, t_xyz = echo_truth(wf.sub_index, wf.seg_sub0, rng, pw, part, pt, seg0, ech.range_m)

    assert n_echo.max() <= 8 and len(ech.row) > 1000
    assert (np.bincount(ech.row, minlength=P) == n_echo).all()
    assert (n_echo >= 2).sum() > 10  # pulses straddling an edge, split into two echoes
    valid = np.arange(8)[None, :] < n_echo[:, None]
    np.testing.assert_allclose(e_rng[valid], ech.range_m, rtol=0, atol=1e-9)
    np.testing.assert_allclose(e_amp[valid], ech.amplitude_w, rtol=1e-9, atol=0)
    assert (e_part[valid] == t_part).all()
    np.testing.assert_allclose(e_frac[valid], t_frac, rtol=0, atol=1e-9)  # directions differ by ulps
    np.testing.assert_allclose(e_tr[valid], t_rng, rtol=0, atol=1e-9)
    np.testing.assert_allclose(e_xyz[valid], t_xyz, rtol=0, atol=1e-9)
    assert (b_hit == hit[::N]).all() and (b_part == part[::N]).all()
    np.testing.assert_allclose(b_rng[b_hit], rng[::N][b_hit], rtol=0, atol=1e-9)
    want = pulse_truth(part.reshape(P, N), lay.weight)
    for got, w in zip((dom_id, dom_f, sec_id, sec_f, miss, n_parts), want[-6:]):
        np.testing.assert_allclose(got, w, rtol=0, atol=1e-12)


def test_counter_normals_are_standard_normal_and_independent():
    """The receiver noise of bin k of pulse p is a pure function of (key, p, k): standard normal
    (mean, variance, Kolmogorov-Smirnov and tail mass within their sampling tolerances), uncorrelated
    between neighbouring bins and pulses and between keys, and the same whatever the order or
    batching of the calls."""
    from scipy import stats

    from hdtsim.lidarsim._fused import counter_normals

    n_p, n_k = 2000, 500
    pulse = np.repeat(np.arange(n_p, dtype=np.int64), n_k)
    k = np.tile(np.arange(n_k, dtype=np.int64) + 3000, n_p)
    z = counter_normals(np.uint64(12345), pulse, k)
    n = len(z)  # 1e6
    assert abs(z.mean()) < 5 / np.sqrt(n)
    assert abs(z.var() - 1) < 5 * np.sqrt(2 / n)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    tail = np.mean(np.abs(z) > 3.0)
    p3 = 2 * stats.norm.sf(3.0)
    assert abs(tail - p3) < 5 * np.sqrt(p3 / n)
    zz = z.reshape(n_p, n_k)
    for a, b in ((zz[:, :-1], zz[:, 1:]), (zz[:-1], zz[1:])):
        assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 5 / np.sqrt(a.size)
    z2 = counter_normals(np.uint64(12346), pulse, k)
    assert abs(np.corrcoef(z, z2)[0, 1]) < 5 / np.sqrt(n)
    perm = np.random.default_rng(0).permutation(n)[: n // 10]
    assert counter_normals(np.uint64(12345), pulse[perm], k[perm]).tobytes() == z[perm].tobytes()
