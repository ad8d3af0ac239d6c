"""Issue 16, the process stage: the compiled / restructured paths of the centroids, the attitude solve
and the LTS hazard fit give bit-identical results to the array code they replaced (kept here as the
reference), and the physics they compute is checked against closed forms. Fast (a few seconds)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.pipeline import attitude as att
from hdtsim.pipeline.attitude import CameraModel, fit_attitude
from hdtsim.pipeline.centroids import component_moments, connected_components, extract_centroids
from hdtsim.pipeline.config import AttitudeConfig, CentroidConfig

CAM = CameraModel(np.array([[3400.0, 0.4, 362.0], [0.0, 3401.0, 238.0], [0.0, 0.0, 1.0]]),
                  np.array([-0.12, 0.3, 2e-4, -1e-4, 0.0]), 720, 480)


# ------------------------------------------------------------------------------------ centroids
def _frame(rng, shape=(120, 200)):
    """An 8-bit night frame: saturated discs and squares, dimmer halos, speckle."""
    img = np.zeros(shape, np.uint8)
    yy, xx = np.indices(shape)
    for _ in range(int(rng.integers(1, 15))):
        y, x, r = rng.uniform(0, shape[0]), rng.uniform(0, shape[1]), rng.uniform(0.6, 6)
        d = np.hypot(yy - y, xx - x)
        img = np.maximum(img, np.clip(255 * np.exp(-0.5 * (d / r) ** 2) * 1.3, 0, 255).astype(np.uint8))
    img[rng.uniform(size=shape) < 0.003] = 255
    return img


def _moments_over_the_box(labels, n, ids):
    """The reference: every pixel of the label box summed (background into label 0)."""
    lab = labels.ravel()
    rows, cols = np.indices(labels.shape)
    x, y = cols.ravel().astype(float), rows.ravel().astype(float)
    cnt = np.bincount(lab, minlength=n)[ids].astype(float)
    sx, sy = (np.bincount(lab, v, minlength=n)[ids] for v in (x, y))
    sxx, syy, sxy = (np.bincount(lab, v, minlength=n)[ids] for v in (x * x, y * y, x * y))
    mx, my = sx / cnt, sy / cnt
    return np.column_stack([sxx / cnt - mx * mx + 1.0 / 12, syy / cnt - my * my + 1.0 / 12, sxy / cnt - mx * my])


def _intensity_over_the_box(img, labels, n, ids, r0, c0):
    lab = labels.ravel()
    wts = img.ravel().astype(float) * (lab > 0)
    rows, cols = np.indices(img.shape)
    sw = np.bincount(lab, wts, minlength=n)
    sx = np.bincount(lab, wts * (cols.ravel() + c0), minlength=n)
    sy = np.bincount(lab, wts * (rows.ravel() + r0), minlength=n)
    return np.column_stack([sx[ids] / sw[ids], sy[ids] / sw[ids]])


def test_component_sums_over_the_component_pixels_equal_the_whole_box_sums():
    from hdtsim.pipeline.centroids import _intensity_centroids

    rng = np.random.default_rng(11)
    for _ in range(30):
        img = _frame(rng)
        binary = (img >= 254).astype(np.uint8)
        n, labels, _, _, (r0, c0) = connected_components(binary)
        if n <= 1:
            continue
        ids = np.arange(1, n)
        assert component_moments(labels, n, ids).tobytes() == _moments_over_the_box(labels, n, ids).tobytes()
        box = img[r0:r0 + labels.shape[0], c0:c0 + labels.shape[1]]
        assert _intensity_centroids(box, labels, n, ids, r0, c0).tobytes() == \
            _intensity_over_the_box(box, labels, n, ids, r0, c0).tobytes()


def test_moments_and_centroids_of_rectangles_are_the_closed_forms():
    """A filled w x h block of unit pixels: centroid at its centre, mu20 = w²/12, mu02 = h²/12, mu11 = 0."""
    img = np.zeros((60, 90), np.uint8)
    blocks = [(5, 7, 4, 4), (20, 40, 5, 6), (41, 70, 9, 8)]  # top, left, h, w
    for t, l, h, w in blocks:
        img[t:t + h, l:l + w] = 255
    c = extract_centroids(img, CentroidConfig(aspect_min=0.5, aspect_max=2.0))
    assert len(c) == 3
    for k, (t, l, h, w) in enumerate(blocks):
        assert c.xy_px[k] == pytest.approx([l + (w - 1) / 2, t + (h - 1) / 2], abs=1e-12)
        assert c.moments_px2[k] == pytest.approx([w * w / 12, h * h / 12, 0.0], abs=1e-9)
    ci = extract_centroids(img, CentroidConfig(aspect_min=0.5, aspect_max=2.0, weighting="intensity"))
    assert ci.xy_px == pytest.approx(c.xy_px, abs=1e-12)  # uniform blocks: weighting changes nothing


# ------------------------------------------------------------------------------------ attitude
def _python_residuals(D, c, camera, q):
    """The LM residuals as scipy computes them."""
    n = np.linalg.norm(q)
    r = (camera.project_cam(Rotation.from_quat(q / n).apply(D)) - c).ravel()
    return np.append(r, n * n - 1.0)


def _python_jacobian(D, c, camera, x0):
    """scipy.optimize._numdiff's dense '2-point' difference, one residual call per parameter."""
    f0 = _python_residuals(D, c, camera, x0)
    h = np.finfo(float).eps ** 0.5 * ((x0 >= 0).astype(float) * 2 - 1) * np.maximum(1.0, np.abs(x0))
    J_t = np.empty((x0.size, f0.size))
    for i in range(x0.size):
        x1 = np.copy(x0)
        x1[i] = x0[i] + h[i]
        J_t[i] = (_python_residuals(D, c, camera, x1) - f0) / ((x0[i] + h[i]) - x0[i])
    return J_t.T


def _scene(rng, n):
    D = np.column_stack([rng.uniform(-8, 8, n), rng.uniform(-4, 4, n), rng.uniform(60, 500, n)])
    return D, rng.uniform(0, 720, (n, 2))


def test_residual_and_jacobian_kernels_equal_the_python_reference():
    rng = np.random.default_rng(5)
    for k in range(200):
        D, c = _scene(rng, int(rng.integers(3, 70)))
        q = Rotation.from_rotvec(rng.normal(size=3) * 0.05).as_quat() * rng.uniform(0.8, 1.2)
        if k % 7 == 0:
            q[rng.integers(0, 4)] = 0.0  # a zero component: the step's sign branch
        r = att._AttitudeResiduals(D, c, CAM)
        assert r(q).tobytes() == _python_residuals(D, c, CAM, q).tobytes()
        assert np.ascontiguousarray(r.jac(q)).tobytes() == np.ascontiguousarray(_python_jacobian(D, c, CAM, q)).tobytes()


def _array_match(c_xy, p_xy, cand, gate_px):
    """The nearest-projection rule as arrays (the code the kernel replaced)."""
    m = np.full(len(c_xy), -1, dtype=int)
    idx = np.nonzero(cand)[0]
    if len(idx) == 0 or len(c_xy) == 0:
        return m
    d2 = ((c_xy[:, None, :] - p_xy[None, idx, :]) ** 2).sum(axis=2)
    best = np.argmin(d2, axis=1)
    m = idx[best]
    dm = d2[np.arange(len(c_xy)), best]
    return m if gate_px is None else np.where(dm <= gate_px ** 2, m, -1)


def test_projection_and_nearest_matching_kernels_equal_the_array_code():
    rng = np.random.default_rng(9)
    for k in range(200):
        D, _ = _scene(rng, int(rng.integers(1, 80)))
        D[rng.uniform(size=len(D)) < 0.1, 2] *= -1  # lights behind the camera: never candidates
        R = Rotation.from_rotvec(rng.normal(size=3) * 0.03)
        p0, z0 = CAM.project(D, R, np.zeros(3))
        cand0 = (z0 > 0) & (p0[:, 0] > -20.0) & (p0[:, 0] < CAM.width + 20.0) & (p0[:, 1] > -20.0) \
            & (p0[:, 1] < CAM.height + 20.0)
        p1, cand1 = att._project_candidates(np.ascontiguousarray(D), np.ascontiguousarray(R.as_matrix()), CAM.K,
                                            CAM.dist, 20.0, float(CAM.width), float(CAM.height))
        assert p1.tobytes() == p0.tobytes() and np.array_equal(cand1, cand0)
        c = p0[rng.integers(0, len(D), int(rng.integers(0, 40)))] + rng.normal(size=(1, 2)) * 3
        if k % 5 == 0 and len(c):
            c = np.round(c)  # equidistant lights: the first one wins, as np.argmin picks it
        for gate in (None, 2.5):
            assert np.array_equal(att._match(c, p0, cand0, gate), _array_match(c, p0, cand0, gate))


def _reference_solve_frame(c_xy, lights, T, camera, R_init, cfg):
    """solve_frame's loop with the array projection and matching (the rotations and diagnostics)."""
    R, prev, nfev, rms, m = R_init, None, 0, np.nan, None
    for loops in range(1, cfg.max_loops + 1):
        p, z = camera.project(lights, R, T)
        cand = (z > 0) & (p[:, 0] > -cfg.image_margin_px) & (p[:, 0] < camera.width + cfg.image_margin_px) \
            & (p[:, 1] > -cfg.image_margin_px) & (p[:, 1] < camera.height + cfg.image_margin_px)
        m = _array_match(c_xy, p, cand, cfg.max_match_px)
        if prev is not None and np.array_equal(m, prev):
            break
        used = m >= 0
        if used.sum() < cfg.min_lights:
            return None, m, loops, nfev
        R, rms, nf, ok = fit_attitude(c_xy[used], lights[m[used]], T, camera, R)
        nfev += nf
        if not ok:
            return None, m, loops, nfev
        prev = m
    return R, m, loops, nfev


def test_solve_frame_equals_the_array_reference_and_recovers_the_true_attitude():
    rng = np.random.default_rng(21)
    gx, gy = np.meshgrid(np.linspace(-30, 30, 9), np.linspace(-5, 5, 5))
    lights = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 300.0)])
    cfg = AttitudeConfig()
    for k in range(20):
        T = rng.normal(size=3) * [1, 0.3, 20]
        R_true = Rotation.from_rotvec(rng.normal(size=3) * 0.01)
        p, z = CAM.project(lights, R_true, T)
        inside = (p[:, 0] > 0) & (p[:, 0] < CAM.width) & (p[:, 1] > 0) & (p[:, 1] < CAM.height) & (z > 0)
        noise = 0.0 if k < 3 else 0.1
        c = p[inside] + rng.normal(size=(inside.sum(), 2)) * noise
        if k % 4 == 3:
            c = np.vstack([c, rng.uniform(0, 700, (2, 2))])  # stray light: matched to some light
        R0 = R_true * Rotation.from_rotvec(rng.normal(size=3) * 0.002)
        sol = att.solve_frame(c, lights, T, CAM, R0, cfg)
        R_ref, m_ref, loops_ref, nfev_ref = _reference_solve_frame(c, lights, T, CAM, R0, cfg)
        assert np.array_equal(sol.match, m_ref) and (sol.loops, sol.nfev) == (loops_ref, nfev_ref)
        if R_ref is not None and sol.R_cam_mrf is not None:
            assert sol.R_cam_mrf.as_quat().tobytes() == R_ref.as_quat().tobytes()
        if noise == 0.0:  # exact centroids: the true attitude to round-off
            assert sol.solved and (sol.R_cam_mrf * R_true.inv()).magnitude() < 1e-9


# ------------------------------------------------------------------------------------ hazards
def test_lts_in_place_rows_equal_the_copied_rows():
    """_lts_keep on a subset of rows read in place equals the call on the rows copied out; the row-indexed
    normal equations equal _normal_equations on the copy and report exactly the rows whose set changed."""
    from hdtsim.pipeline.hazards import _lts_keep, _normal_equations, _normal_equations_rows, disc_offsets

    disc, r = disc_offsets(1.5, 0.25)
    di, dj = np.mgrid[-r:r + 1, -r:r + 1]
    A1 = np.stack([np.ones(disc.sum()), dj[disc] * 0.25, di[disc] * 0.25], axis=1)
    rng = np.random.default_rng(8)
    N, m = 2000, len(A1)
    Hz = rng.normal(size=(N, m)) * 0.05 + (rng.uniform(size=(N, m)) < 0.2) * rng.uniform(0, 1, (N, m))
    Hz[:150] = np.round(Hz[:150], 1)  # ties at the trimming boundary
    valid = rng.uniform(size=(N, m)) < 0.8
    Hz = np.where(valid, Hz, 0.0)
    keep_n = np.ceil(0.5 * valid.sum(axis=1)).astype(np.int64)
    rows = np.sort(rng.choice(N, 700, replace=False))
    coef = rng.normal(size=(len(rows), 3)) * [0.02, 0.1, 0.1]
    plane = np.einsum("...i,ki->...k", coef, A1)
    plane[:5] = np.nan  # a singular previous fit: the argsort path
    sel = _lts_keep(Hz, plane, valid, keep_n, rows)
    assert np.array_equal(sel, _lts_keep(Hz[rows], plane, valid[rows], keep_n[rows]))
    assert np.array_equal(sel.sum(axis=1)[5:], np.minimum(keep_n[rows], valid[rows].sum(axis=1))[5:])
    w = valid.copy()
    w_before = w[rows].copy()
    M, y, changed = _normal_equations_rows(Hz, sel, A1, rows, w)
    M0, y0 = _normal_equations(Hz[rows], sel, A1)
    assert M.tobytes() == M0.tobytes() and y.tobytes() == y0.tobytes()
    assert np.array_equal(changed, np.any(sel != w_before, axis=1)) and np.array_equal(w[rows], sel)


def test_led_blob_from_the_lights_labelling_equals_led_blob():
    """chain.frame_centroids takes the LED blob from the centroids' labelling where the thresholds agree;
    it is led_blob's, and with another LED threshold or a search region led_blob itself is called."""
    from hdtsim.pipeline.chain import frame_centroids
    from hdtsim.pipeline.config import PipelineConfig
    from hdtsim.pipeline.digicam import led_blob

    rng = np.random.default_rng(4)
    frames = [_frame(rng) for _ in range(25)] + [np.zeros((40, 60), np.uint8)]
    for digicam in ({}, {"led_threshold_dn": 200}, {"led_region_px": (10, 10, 150, 100)}):
        cfg = PipelineConfig.model_validate({"digicam": digicam})
        _, blobs = frame_centroids(iter(frames), cfg)
        for img, b in zip(frames, blobs):
            ref = led_blob(img, cfg.digicam)
            assert (b.area_px, tuple(b.bbox)) == (ref.area_px, tuple(ref.bbox))
    assert any(b.area_px > 0 for b in blobs)
