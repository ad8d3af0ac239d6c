"""The returns' beam-footprint bias in scan-to-map registration (issue 18's lateral bias).

A 2 mrad beam on a surface tilted by α to it returns an echo spread in range; the constant-fraction
discriminator times it early, so the return lies off the surface toward the sensor by an amount that
grows with the range. Seen from beside the track, the surfaces that carry the lateral information
(hdt1b: the van gaps' side faces, the hemisphere flanks) all face the track, so two frames at different
ranges disagree laterally although the data are noise-free and the poses exact.

The returns here are made independently of the pipeline's closed-form model: per pulse, a Gaussian beam
(full 1/e² divergence 2 mrad, truncated at 1.5 half-widths) is cast as a grid of sub-rays onto an
analytic sawtooth wall beside the track, the received waveform is the sum of the transmitted 5 ns
Gaussian pulse delayed to each sub-ray's range (Lambertian power ∝ weight·cos α / R²), and its range is
the constant-fraction (f = 0.5) crossing on the rising edge, found by bisection on that sum, plus the
pulse's own CFD offset — the discriminator of docs/lidar.md. Both frames are static and placed exactly,
so the exact relative pose is the identity.
"""
from __future__ import annotations

import numpy as np
import pytest

from hdtsim.pipeline.config import RegistrationConfig
from hdtsim.pipeline.registration import footprint_bias_m, make_target, register

Z0 = 800.0  # the wall's frontal face (normal -z, toward the oncoming sensor)
BETA = np.radians(75.0)  # the facets facing the track (+x), like the van gaps' side faces
FRONT_M, TILT_M = 3.0, 1.0  # per period: a frontal face, then a facet TILT_M wide in x
STARTS = np.arange(-40.0, -5.0 - FRONT_M - TILT_M + 1e-9, FRONT_M + TILT_M)  # the wall: x in [-40, -5]
THETA = 2e-3
S_PULSE = 299792458.0 * 5e-9 / (4 * np.sqrt(2 * np.log(2)))  # the 5 ns pulse's range sigma (m)


def cast(o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Range and unit normal of rays o + t d on the sawtooth wall: the plane z = Z0 with, every period,
    a facet tilted by BETA facing +x cut into it (the step back faces -x and is never seen from x > -5)."""
    nf = np.array([0.0, 0.0, -1.0])
    nt = np.array([np.sin(BETA), 0.0, -np.cos(BETA)])
    t = (Z0 - o[:, 2]) / d[:, 2]
    x = o[:, 0] + t * d[:, 0]
    carved = np.zeros(len(d), bool)
    for xa in STARTS:
        carved |= (x > xa + FRONT_M) & (x < xa + FRONT_M + TILT_M)
    best = np.where(~carved & (t > 0), t, np.inf)
    n = np.tile(nf, (len(d), 1))
    den = d @ nt
    for xa in STARTS:
        p0 = np.array([xa + FRONT_M, 0.0, Z0])
        tt = ((p0 - o) @ nt) / np.where(den < -1e-12, den, -1e-12)
        xx = o[:, 0] + tt * d[:, 0]
        hit = (den < -1e-12) & (tt > 0) & (xx >= xa + FRONT_M) & (xx <= xa + FRONT_M + TILT_M) & (tt < best)
        best = np.where(hit, tt, best)
        n[hit] = nt
    return best, n


def cfd_frame(origin, n_az: int, n_el: int, fov_rad) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(returns, exact boresight points, origins) of a raster from a static `origin` aimed at the wall's
    middle: every pulse timed by CFD on the waveform of its sub-rays (module docstring)."""
    o = np.asarray(origin, float)
    b0 = np.array([-22.5, 0.0, Z0]) - o
    b0 /= np.linalg.norm(b0)
    ex = np.cross([0.0, 1.0, 0.0], b0)
    ex /= np.linalg.norm(ex)
    ey = np.cross(b0, ex)
    az, el = np.meshgrid(np.linspace(-fov_rad[0] / 2, fov_rad[0] / 2, n_az), np.linspace(-fov_rad[1] / 2, fov_rad[1] / 2, n_el))
    B = b0 + np.tan(az.ravel())[:, None] * ex + np.tan(el.ravel())[:, None] * ey
    B /= np.linalg.norm(B, axis=1, keepdims=True)
    E1 = np.cross(B, ey)
    E1 /= np.linalg.norm(E1, axis=1, keepdims=True)
    E2 = np.cross(E1, B)
    g = np.linspace(-1.5, 1.5, 9)  # sub-ray offsets in half-widths θ/2 (intensity exp(-2 u²))
    U, V = (a.ravel() for a in np.meshgrid(g, g))
    keep = U ** 2 + V ** 2 <= 1.5 ** 2 + 1e-9
    U, V = U[keep], V[keep]
    w = np.exp(-2 * (U ** 2 + V ** 2))
    w /= w.sum()
    D = B[:, None] + 0.5 * THETA * (U[None, :, None] * E1[:, None] + V[None, :, None] * E2[:, None])
    D /= np.linalg.norm(D, axis=2, keepdims=True)
    P, K = D.shape[:2]
    t, n = cast(np.broadcast_to(o, (P * K, 3)), D.reshape(-1, 3))
    t = t.reshape(P, K)
    pw = w * np.abs(np.einsum("pkj,pkj->pk", n.reshape(P, K, 3), D)) / t ** 2

    def wave(r):  # (P, m) ranges -> received waveform
        return np.einsum("pk,pmk->pm", pw, np.exp(-0.5 * ((r[:, :, None] - t[:, None, :]) / S_PULSE) ** 2))

    h = 0.04
    lo = t.min(axis=1) - 4 * S_PULSE
    r = lo[:, None] + h * np.arange(int(np.ceil((t.max(axis=1) - t.min(axis=1)).max() / h + 8 * S_PULSE / h)) + 2)
    W = wave(r)
    ip = np.clip(W.argmax(axis=1), 1, r.shape[1] - 2)
    rows = np.arange(P)
    y0, y1, y2 = (np.log(W[rows, ip + k]) for k in (-1, 0, 1))
    A = np.exp(y1 - 0.125 * (y2 - y0) ** 2 / (y2 - 2 * y1 + y0))  # the peak (log-parabola)
    level = 0.5 * A
    below = (W < level[:, None]) & (np.arange(r.shape[1]) < ip[:, None])
    i0 = r.shape[1] - 1 - np.argmax(below[:, ::-1], axis=1)  # the last bin below the level before the peak
    a, b = r[rows, i0], r[rows, i0 + 1]
    for _ in range(40):
        m = 0.5 * (a + b)
        up = wave(m[:, None])[:, 0] >= level
        a, b = np.where(up, a, m), np.where(up, m, b)
    rng = 0.5 * (a + b) + S_PULSE * np.sqrt(-2 * np.log(0.5))
    t0, _ = cast(np.broadcast_to(o, (P, 3)), B)
    return o + B * rng[:, None], o + B * t0[:, None], np.broadcast_to(o, (P, 3)).copy()


@pytest.fixture(scope="module")
def frames():
    """A map frame at 250 m and a denser frame at 100 m from beside the wall (x = 0), both exact."""
    far = cfd_frame([0.0, 1.3, Z0 - 250.0], 90, 40, (np.radians(7.0), np.radians(3.0)))
    near = cfd_frame([0.0, 1.3, Z0 - 100.0], 150, 60, (np.radians(17.0), np.radians(6.0)))
    return far, near


def test_cfd_returns_of_a_tilted_facet_read_near_as_the_footprint_model_predicts(frames):
    """The simulated CFD returns on the 75° facets (incidence 65-75°) read near by several cm at 250 m
    and several mm at 100 m, and the registration's closed form (a tilted plane) predicts the median
    within 10 % (pulses whose footprint straddles a facet edge excluded); the frontal faces (incidence
    ≤ 10°) read within 1 mm."""
    cfg = RegistrationConfig()
    medians = []
    for ret, exact, org in frames:
        u = exact - org
        r0 = np.linalg.norm(u, axis=1)
        u /= r0[:, None]
        _, n = cast(org, u)
        err = np.linalg.norm(ret - org, axis=1) - r0  # < 0: reads near
        tilted = n[:, 0] > 0.5
        e_t = err[tilted]
        mad = np.median(np.abs(e_t - np.median(e_t)))
        mid = np.abs(e_t - np.median(e_t)) < 3 * mad  # away from the facet's edges
        pred = footprint_bias_m(r0[tilted], np.einsum("ij,ij->i", n[tilted], u[tilted]), cfg)
        np.testing.assert_allclose(np.median(-e_t[mid]), np.median(pred[mid]), rtol=0.1)
        medians.append(float(np.median(e_t[mid])))
        flat = (n[:, 2] < -0.99) & (np.abs(err) < 0.01)
        assert flat.sum() > 0.5 * (n[:, 2] < -0.99).sum() and abs(np.median(err[flat])) < 1e-3
    assert medians[0] < -0.03 and -0.02 < medians[1] < -0.003, medians  # far, near frame


def test_registration_of_frames_at_two_ranges_is_unbiased_with_the_footprint_model(frames):
    """The near frame onto the far one (exact relative pose: the identity). Without the footprint model
    the CFD returns give a lateral (x) correction of several cm — issue 18's defect (hdt1b: +6…+13 mm per
    frame pair, noise-free): the far frame's facets read nearer, i.e. toward +x. With it the correction is
    below 1 cm: the exact boresight points themselves register to within ±6 mm here (the far map's 0.34 m
    spacing and PCA normals on 1 m facets; 1 mm at this field of view, 6 mm at 9°), and the model's own
    error is ~4 % of the 5 cm bias. y, which the vertical facets do not constrain, is not moved."""
    (M, M_exact, M_org), (F, F_exact, F_org) = frames
    none = RegistrationConfig(footprint="none")
    exact = register(F_exact, make_target(M_exact, none), none)
    assert exact.converged and abs(exact.delta[0]) < 0.006, exact.delta  # the sampling limit of this target
    before = register(F, make_target(M, none, origins_m=M_org), none, F_org)
    assert before.converged and before.delta[0] > 0.03, before.delta  # the bias (fails the fix's tolerance)
    cfg = RegistrationConfig()
    after = register(F, make_target(M, cfg, origins_m=M_org), cfg, F_org)
    assert after.converged
    assert abs(after.delta[0]) < 0.01, after.delta
    assert abs(after.delta[2]) < 0.003, after.delta
    assert abs(after.delta[1]) < 1e-6, after.delta
    # the model acts only where it is told each point's sensor origin: without them, the old registration
    same = register(F, make_target(M, cfg), cfg)
    np.testing.assert_array_equal(same.delta, register(F, make_target(M, none), none).delta)


def test_footprint_variance_of_a_pair_is_the_model_error_of_its_net_offset():
    """The footprint model's uncertainty enters a pair's variance as k² (b_p − b_q)² (`common`: one relative
    error k of the closed form for both points of the pair) or k² (b_p² + b_q²) (`independent`); the
    prediction's own size (k = 1, independent) is the default (the first fix's weight). Analytic values."""
    from hdtsim.pipeline.registration import footprint_variance_m2
    bp, bq = np.array([0.06, 0.02, 0.05]), np.array([0.022, 0.02, 0.0])
    common = RegistrationConfig(footprint_model_error=0.67, footprint_error_form="common")
    np.testing.assert_allclose(footprint_variance_m2(bp - bq, bp ** 2 + bq ** 2, common), 0.67 ** 2 * (bp - bq) ** 2, rtol=1e-12)
    assert footprint_variance_m2(bp - bq, bp ** 2 + bq ** 2, common)[1] == 0.0  # equal offsets: no model error
    indep = RegistrationConfig(footprint_model_error=1.0, footprint_error_form="independent")
    np.testing.assert_allclose(footprint_variance_m2(bp - bq, bp ** 2 + bq ** 2, indep), bp ** 2 + bq ** 2, rtol=1e-12)
    zero = RegistrationConfig(footprint_model_error=0.0, footprint_error_form="independent")
    assert not footprint_variance_m2(bp - bq, bp ** 2 + bq ** 2, zero).any()


def test_frames_at_the_same_range_keep_their_grazing_information(frames):
    """Two CFD frames of the sawtooth wall from the same range (250 m; the second raster from 5 cm higher,
    so its pulses hit other points): every return on a facet is biased alike, so each pair's residual is
    unbiased whatever the closed form's error, and the facets' lateral information is that of the range
    noise alone. The `common` form keeps it (the information on x within 10 % of the registration without
    the model) and the lateral correction within the ±6 mm sampling floor; the `independent` form with
    k = 1 (the first fix) takes each facet pair as uncertain by its whole bias and loses most of it —
    issue 18's follow-up: the grazing pairs that observed the far frames' lateral and vertical position.
    (On hdt1b's domes and edges the model's error is not common to a pair's points — docs/pipeline.md —
    so `independent` stays the default; this is the limit where `common` is exact.)"""
    (M, _, M_org), _ = frames
    F, _, F_org = cfd_frame([0.0, 1.35, Z0 - 250.0], 90, 40, (np.radians(7.0), np.radians(3.0)))
    none = RegistrationConfig(footprint="none")
    ref = register(F, make_target(M, none, origins_m=M_org), none, F_org)
    common = RegistrationConfig(footprint_model_error=0.67, footprint_error_form="common")
    reg = register(F, make_target(M, common, origins_m=M_org), common, F_org)
    indep = RegistrationConfig()  # the default: independent, k = 1
    assert indep.footprint_error_form == "independent" and indep.footprint_model_error == 1.0
    old = register(F, make_target(M, indep, origins_m=M_org), indep, F_org)
    assert ref.converged and reg.converged and old.converged
    assert reg.information[0, 0] > 0.9 * ref.information[0, 0], (reg.information[0, 0], ref.information[0, 0])
    assert old.information[0, 0] < 0.5 * ref.information[0, 0], (old.information[0, 0], ref.information[0, 0])
    assert abs(reg.delta[0]) < 0.006, reg.delta
