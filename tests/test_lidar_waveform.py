"""Waveform, detection and the lidar equation against closed forms: the production chain
(lidarsim._fused.pulse_chain) on hand-built scenes and hits (lidar_helpers.chain_on_subrays,
run_chain)."""
import numpy as np
import pytest

from lidar_helpers import chain_on_subrays, hand_scene, run_chain
from hdtsim.lidarsim.config import RadiometryConfig, WaveformConfig
from hdtsim.lidarsim.waveform import C_M_S, bin_m, range_sigma_m, received_power_w

CFG = WaveformConfig(noise_power_w=0.0, range_noise_m=0.0)


def _returns(ranges, powers, cfg=CFG, extents=None, cap_wf=0):
    """(ChainResult, Echoes, Returns) of pulses whose sub-rays' ranges, powers and cell extents are given."""
    r = np.atleast_2d(np.asarray(ranges, float))
    p = np.atleast_2d(np.asarray(powers, float))
    a = None if extents is None else np.atleast_2d(np.asarray(extents, float))
    return chain_on_subrays(r, p, cfg, a, cap_wf=cap_wf)


def test_single_echo_range_is_exact_at_any_sub_bin_position():
    rng = np.random.default_rng(3)
    R = rng.uniform(5, 495, 2000)
    _, ech, ret = _returns(R[:, None], np.full((2000, 1), 1e-6))
    assert len(ret.row) == 2000
    np.testing.assert_allclose(ech.range_m[ret.echo], R[ret.row], atol=1e-9)
    np.testing.assert_allclose(ech.amplitude_w[ret.echo], 1e-6, rtol=1e-9)


def test_echo_energy_is_kept_for_any_cell_extent():
    sig = range_sigma_m(CFG)
    # a threshold low enough that the chain samples the 20 m box (peak 4e-8 W): an echo that cannot
    # reach the threshold is not sampled at all
    cfg = CFG.model_copy(update={"threshold_w": 1e-8})
    for a in (0.0, 0.1, 0.5, 3.0, 20.0):
        res, _, _ = _returns([[100.0]], [[1e-6]], cfg, extents=[[a]], cap_wf=1024)
        n = res.n_wf[0]
        assert 0 < n <= 1024
        assert res.wf[0, :n].sum() * bin_m(CFG) == pytest.approx(1e-6 * sig * np.sqrt(2 * np.pi), rel=2e-3)


def _predicted_peaks(ranges, powers, cfg):
    """The closed-form noise-free waveform on a 1 mm grid: its local maxima above threshold, and the
    range the configured discriminator gives each (peak: the maximum; cfd: the rising edge's crossing
    of f x the peak, searched back to the previous maximum, + s sqrt(-2 ln f); none: the maximum)."""
    sig = range_sigma_m(cfg)
    x = np.arange(min(ranges) - 5, max(ranges) + 5, 1e-3)
    w = sum(p * np.exp(-0.5 * ((x - r) / sig) ** 2) for r, p in zip(ranges, powers))
    k = np.flatnonzero((w[1:-1] > w[:-2]) & (w[1:-1] >= w[2:]) & (w[1:-1] > cfg.threshold_w)) + 1
    if cfg.timing == "peak":
        return x[k]
    out, lo = [], 0
    for kk in k:
        below = np.flatnonzero(w[lo:kk] < cfg.cfd_fraction * w[kk])
        # a rising edge masked by the previous echo (the valley above f A): timed at its peak
        out.append(x[lo + below[-1]] + sig * np.sqrt(-2 * np.log(cfg.cfd_fraction)) if len(below) else x[kk])
        lo = kk
    return np.array(out)


@pytest.mark.parametrize("timing", ["peak", "cfd"])
@pytest.mark.parametrize("dz", [0.2, 0.5, 1.0, 2.0, 5.0])
def test_two_depths_split_or_blend_as_the_waveform_predicts(dz, timing):
    fwhm_m = C_M_S * CFG.pulse_fwhm_ns * 1e-9 / 2
    cfg = CFG.model_copy(update={"timing": timing})
    ranges, powers = [200.0, 200.0 + dz], [3e-7, 2e-7]
    res, ech, ret = _returns([ranges], [powers], cfg)
    pred = _predicted_peaks(ranges, powers, cfg)
    got = ech.range_m[ret.echo]
    assert len(got) == len(pred)
    np.testing.assert_allclose(got, pred, atol=0.01 if len(pred) == 1 else 0.005)
    # the echo truth: the sub-ray on part 1 (the near plane) and the one on part 2
    part, frac = res.echo_part[0, :len(got)], res.echo_fraction[0, :len(got)]
    true_r, xyz = res.echo_true_range[0, :len(got)], res.echo_xyz[0, :len(got)]
    if dz > 1.5 * fwhm_m:
        assert len(got) == 2
        np.testing.assert_allclose(got, ranges, atol=0.005)
        assert list(part) == [1, 2]
        np.testing.assert_allclose(frac, 1.0, rtol=1e-12)
        np.testing.assert_allclose(true_r, ranges, rtol=0, atol=1e-9)
        np.testing.assert_allclose(xyz, [[0.0, 0.0, r] for r in ranges], rtol=0, atol=1e-9)
    if dz < 0.5 * fwhm_m:
        assert len(got) == 1 and ranges[0] < got[0] < ranges[1]
        assert part[0] == 1  # the larger power share
        assert frac[0] == pytest.approx(0.6, rel=1e-12)
        assert true_r[0] == pytest.approx(np.dot(powers, ranges) / sum(powers), abs=1e-9)


def test_modes_first_last_strongest():
    r, p = [[50.0, 60.0, 70.0]], [[1e-7, 5e-7, 2e-7]]
    for mode, want, num in (("first", 50.0, 1), ("last", 70.0, 3), ("strongest", 60.0, 2)):
        cfg = CFG.model_copy(update={"mode": mode})
        _, ech, ret = _returns(r, p, cfg)
        assert len(ret.row) == 1 and ech.range_m[ret.echo][0] == pytest.approx(want, abs=1e-6)
        assert ret.return_number[0] == num and ret.number_of_returns[0] == 3
    cfg = CFG.model_copy(update={"max_returns": 2})
    _, ech, ret = _returns(r, p, cfg)
    assert list(ret.return_number) == [1, 2] and list(ret.number_of_returns) == [2, 2]


def test_range_gate_and_threshold():
    _, _, ret = _returns([[600.0]], [[1e-3]])
    assert len(ret.row) == 0  # beyond max_range_m
    _, _, ret = _returns([[100.0]], [[0.9 * CFG.threshold_w]])
    assert len(ret.row) == 0  # below threshold
    _, _, ret = _returns([[100.0]], [[1.1 * CFG.threshold_w]])
    assert len(ret.row) == 1


def test_lidar_equation():
    rc = RadiometryConfig(atmosphere_extinction_per_km=0.2)
    p = received_power_w(np.array([0.5]), np.array([0.4]), np.array([0.8]), np.array([300.0]), rc)
    A = np.pi * rc.receiver_aperture_diameter_m ** 2 / 4
    want = rc.peak_power_w * 0.5 * 0.4 * 0.8 * A * rc.system_efficiency * np.exp(-2 * 0.2 * 0.3) / (np.pi * 300.0 ** 2)
    assert p[0] == pytest.approx(want, rel=1e-12)
    assert received_power_w(np.array([1.0]), np.array([0.4]), np.array([1.0]), np.array([np.inf]), rc)[0] == 0.0


# ------------------------------------------------------------------------------ timing discriminators
TIMINGS = ("cfd", "leading_edge", "peak")


@pytest.mark.parametrize("timing", TIMINGS)
def test_isolated_flat_echo_gives_the_exact_range_with_every_discriminator(timing):
    """Normal incidence, one sub-ray, no noise: the range calibration of each discriminator (CFD offset
    s sqrt(-2 ln f), leading-edge walk s sqrt(2 ln(A / threshold))) returns the exact range at any
    sub-bin position and amplitude."""
    rng = np.random.default_rng(5)
    R = rng.uniform(5, 495, 2000)
    P = 10 ** rng.uniform(np.log10(1.2 * CFG.threshold_w), -4, 2000)
    for f in ((0.2, 0.5, 0.8) if timing == "cfd" else (0.5,)):
        cfg = CFG.model_copy(update={"timing": timing, "cfd_fraction": f})
        res, ech, ret = _returns(R[:, None], P[:, None], cfg)
        assert len(ret.row) == 2000
        assert np.abs(ech.range_m[ret.echo] - R[ret.row]).max() < 1e-6  # (measured ~1e-12)
        np.testing.assert_allclose(ech.amplitude_w[ret.echo], P[ret.row], rtol=1e-9)
        assert res.bore_hit.all() and (res.bore_part == np.arange(1, 2001)).all()
        np.testing.assert_allclose(res.bore_range, R, rtol=1e-15, atol=0)


K_POW = 2000.0 * (np.pi * 0.05 ** 2 / 4) * 0.5 / np.pi  # P_t A_r eta / pi (RadiometryConfig defaults)


def _simulated(scene, t, cfg, n=19, div=2e-3, trunc=1.5):
    """The simulator's chain for one pulse from the origin along +z whose sub-rays (the beam layout's)
    hit shape 0 of `scene` at the distances t (as Mitsuba would report them: the chain re-solves each
    hit in float64, then the lidar equation (RadiometryConfig defaults), cell extents, waveform,
    detection)."""
    from hdtsim.lidarsim.beam import beam_layout
    from hdtsim.lidarsim.waveform import beam_params

    L = beam_layout(div, n, trunc)
    beam = beam_params(L, RadiometryConfig(), cfg)
    assert beam.k_pow == pytest.approx(K_POW, rel=1e-15)
    _, ech, ret = run_chain(scene, t[None], np.zeros((1, L.n), np.int64), beam, cfg)
    assert len(ret.row) == 1
    return ech.range_m[ret.echo][0]


def _subray_dirs(n=19, div=2e-3, trunc=1.5):
    from hdtsim.lidarsim.beam import beam_layout

    L = beam_layout(div, n, trunc)
    d = np.column_stack([L.transverse_offsets(), np.ones(L.n)])
    return d / np.linalg.norm(d, axis=1)[:, None]


def _continuous_beam_dirs(div=2e-3, trunc=1.5, nu=500, nphi=600):
    """A fine polar quadrature of the continuous truncated Gaussian beam I ~ exp(-2 u^2), u = angle /
    (div / 2) <= trunc: directions and weights (summing to 1). Independent of lidarsim.beam."""
    du = trunc / nu
    u = (np.arange(nu) + 0.5) * du
    ph = (np.arange(nphi) + 0.5) * 2 * np.pi / nphi
    U, PH = np.meshgrid(u, ph)
    wt = (np.exp(-2 * U ** 2) * U).ravel()
    th, phi = (U * div / 2).ravel(), PH.ravel()
    d = np.column_stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)])
    return d, wt / wt.sum()


def _analytic_discriminators(t, wt, cosi, cfg):
    """The closed-form echo of a continuous beam: W(r) = sum_i K w_i rho cos_i / t_i^2 exp(-(r - t_i)^2 / 2s^2)
    (the pulse convolved with the beam's range spread), on a 0.2 mm grid; returns its peak, its CFD
    range (crossing of f A on the rising edge + s sqrt(-2 ln f)) and its leading-edge range (crossing
    of the threshold + s sqrt(2 ln(A / threshold)))."""
    s, h = range_sigma_m(cfg), 2e-4
    x = np.arange(t.min() - 8 * s, t.max() + 8 * s, h)
    hist, _ = np.histogram(t, bins=np.append(x, x[-1] + h) - h / 2, weights=K_POW * wt * 0.5 * cosi / t ** 2)
    k = np.arange(-int(6 * s / h), int(6 * s / h) + 1) * h  # shorter than x: 'same' stays centred
    W = np.convolve(hist, np.exp(-0.5 * (k / s) ** 2), mode="same")
    kp = int(np.argmax(W))
    c = np.polyfit(x[kp - 3:kp + 4] - x[kp], W[kp - 3:kp + 4], 2)
    peak, A = x[kp] - c[1] / (2 * c[0]), c[2] - c[1] ** 2 / (4 * c[0])

    def crossing(level):
        j = np.flatnonzero(W[:kp] < level)[-1]
        return x[j] + (level - W[j]) / (W[j + 1] - W[j]) * h

    f = cfg.cfd_fraction
    cfd = crossing(f * A) + s * np.sqrt(-2 * np.log(f))
    le = crossing(cfg.threshold_w) + s * np.sqrt(2 * np.log(A / cfg.threshold_w))
    return peak, cfd, le


@pytest.mark.parametrize("R, alpha_deg", [(400.0, 60.0), (200.0, 75.0), (450.0, 45.0), (165.0, 30.0)])
def test_tilted_plane_cfd_is_nearer_than_the_peak_as_the_gaussian_beam_predicts(R, alpha_deg):
    """A plane tilted by alpha filling the beam: the echo is the pulse convolved with the beam's range
    spread (to first order a Gaussian of sigma_b = R tan(alpha) div / 4), so the peak stays at the
    boresight range R while the CFD edge comes early: R_cfd ~ R - (sqrt(s^2 + sigma_b^2) - s) sqrt(2 ln 2).
    The simulator (19 sub-rays with their cells' range boxes) against the continuous-beam waveform."""
    a = np.radians(alpha_deg)
    nrm = np.array([np.sin(a), 0.0, np.cos(a)])  # the plane n.x = R cos(a) through the boresight hit

    def plane(d):
        cosi = d @ nrm
        return R * np.cos(a) / cosi, cosi

    dc, wc = _continuous_beam_dirs()
    peak_a, cfd_a, le_a = _analytic_discriminators(*plane(dc)[:1], wc, plane(dc)[1], CFG)
    scene = hand_scene(planes=[(nrm, -R * np.cos(a))], reflectance=[0.0, 0.5])
    t, _ = plane(_subray_dirs())
    got = {tm: _simulated(scene, t, CFG.model_copy(update={"timing": tm})) for tm in TIMINGS}
    s, sb = range_sigma_m(CFG), R * np.tan(a) * 2e-3 / 4
    first_order = R - (np.hypot(s, sb) - s) * np.sqrt(2 * np.log(2))
    assert cfd_a == pytest.approx(first_order, abs=0.01 * (R - first_order) + 2e-3)
    assert got["peak"] == pytest.approx(peak_a, abs=2e-3)
    assert got["cfd"] == pytest.approx(cfd_a, abs=2e-3)
    # the leading edge reads the far tail (level threshold / A), where the 19 cells' discretisation of
    # the beam's rim shows most
    assert got["leading_edge"] == pytest.approx(le_a, abs=1e-2)
    assert got["leading_edge"] < got["cfd"] < got["peak"]


@pytest.mark.parametrize("Rs, inc_deg, R", [(0.5, 0.0, 165.0), (2.0, 0.0, 300.0), (2.0, 40.0, 300.0),
                                           (5.0, 60.0, 400.0)])
def test_sphere_filling_the_beam_cfd_is_nearer_than_the_peak(Rs, inc_deg, R):
    """A sphere of radius Rs whose surface the beam hits at incidence inc (boresight range R), the
    whole footprint on the sphere: the CFD range lies nearer the first surface than the peak, as the
    continuous-beam waveform predicts."""
    b = np.radians(inc_deg)
    hit = np.array([0.0, 0.0, R])
    c = hit + Rs * np.array([np.sin(b), 0.0, np.cos(b)])  # the outward normal at the hit is -(sin b, 0, cos b)

    def sphere(d):
        bb = -(d @ c)
        disc = bb * bb - (c @ c - Rs * Rs)
        assert np.all(disc > 0)
        t = -bb - np.sqrt(disc)
        cosi = np.abs(np.einsum("ij,ij->i", d, (t[:, None] * d - c) / Rs))
        return t, cosi

    dc, wc = _continuous_beam_dirs()
    tc, cc = sphere(dc)
    peak_a, cfd_a, le_a = _analytic_discriminators(tc, wc, cc, CFG)
    scene = hand_scene(spheres=[(c, Rs)], reflectance=[0.0, 0.5])
    t, _ = sphere(_subray_dirs())
    got = {tm: _simulated(scene, t, CFG.model_copy(update={"timing": tm})) for tm in TIMINGS}
    assert got["peak"] == pytest.approx(peak_a, abs=3e-3)
    assert got["cfd"] == pytest.approx(cfd_a, abs=2e-3)
    assert got["leading_edge"] == pytest.approx(le_a, abs=1e-2)
    assert got["cfd"] < got["peak"] and cfd_a < peak_a
    assert got["leading_edge"] <= got["cfd"] + 1e-4
