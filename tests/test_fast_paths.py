"""The compiled / restructured hot paths give bit-identical results to the plain numpy/scipy code
they replaced (issue 16: outputs byte-identical before and after each optimisation). Each test
keeps the reference implementation and compares on random inputs."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline


# ------------------------------------------------------------------------------ pipeline.attitude
def _reference_fit(c_xy, P_mrf, T_mrf, camera, R_init):
    D = np.asarray(P_mrf, float) - np.asarray(T_mrf, float)
    c = np.asarray(c_xy, float)

    def resid(q):
        n = np.linalg.norm(q)
        r = (camera.project_cam(Rotation.from_quat(q / n).apply(D)) - c).ravel()
        return np.append(r, n * n - 1.0)

    res = least_squares(resid, R_init.as_quat(), method="lm", x_scale=1.0, xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        max_nfev=2000)
    q = res.x / np.linalg.norm(res.x)
    return Rotation.from_quat(q), float(np.sqrt(np.mean(res.fun[:-1] ** 2))), int(res.nfev), \
        bool(res.success or res.status > 0)


def test_attitude_lm_matches_least_squares_reference():
    from hdtsim.pipeline.attitude import CameraModel, fit_attitude

    cam = CameraModel(np.array([[3000.0, 0.3, 640], [0, 3001, 480], [0, 0, 1]]),
                      np.array([-0.1, 0.05, 1e-4, -2e-4, 0.01]), 1280, 960)
    rng = np.random.default_rng(3)
    for _ in range(25):
        n = int(rng.integers(4, 30))
        T = rng.normal(size=3) * 5
        R_true = Rotation.from_rotvec(rng.normal(size=3) * 0.05)
        P = T + np.column_stack([rng.normal(size=n) * 20, rng.normal(size=n) * 10, 100 + rng.uniform(0, 400, n)])
        c = cam.project_cam(R_true.apply(P - T)) + rng.normal(size=(n, 2)) * 0.3
        R0 = R_true * Rotation.from_rotvec(rng.normal(size=3) * 0.01)
        a, b = _reference_fit(c, P, T, cam, R0), fit_attitude(c, P, T, cam, R0)
        assert np.array_equal(a[0].as_quat(), b[0].as_quat()) and a[1:] == b[1:]


# ------------------------------------------------------------------------------ pipeline.hazards
def _reference_lts(Hz, valid, A1, coverage, steps):
    from hdtsim.pipeline.hazards import _solve3

    def fit(w):
        return _solve3(np.einsum("...k,ki,kj->...ij", w, A1, A1), np.einsum("...k,ki->...i", w * Hz, A1))

    nval = valid.sum(axis=-1)
    w = valid.astype(float)
    coef = fit(w)
    keep_n = np.ceil(coverage * nval).astype(int)
    for _ in range(steps):
        res = np.where(valid, np.abs(Hz - np.einsum("...i,ki->...k", coef, A1)), np.inf)
        rank = np.argsort(np.argsort(res, axis=-1), axis=-1)
        w_new = (rank < keep_n[..., None]) & valid
        new = fit(w_new.astype(float))
        if np.array_equal(w_new, w):
            return new
        w, coef = w_new.astype(float), new
    return coef


def test_lts_plane_fit_matches_argsort_reference():
    from hdtsim.pipeline.hazards import _lts_plane_fit, disc_offsets

    disc, r = disc_offsets(1.5, 0.25)
    di, dj = np.mgrid[-r:r + 1, -r:r + 1]
    A1 = np.stack([np.ones(disc.sum()), dj[disc] * 0.25, di[disc] * 0.25], axis=1)
    rng = np.random.default_rng(5)
    N, m = 3000, len(A1)
    Hz = rng.normal(size=(N, m)) * 0.05 + (rng.uniform(size=(N, m)) < 0.2) * rng.uniform(0, 1, (N, m))
    Hz[:200] = np.round(Hz[:200], 1)  # ties at the trimming boundary: decided by argsort as before
    valid = rng.uniform(size=(N, m)) < 0.8
    valid[:50, 3:] = False  # nearly empty discs: singular fits (NaN residuals)
    Hz = np.where(valid, Hz, 0.0)
    for coverage, steps in ((0.5, 8), (0.75, 3), (1.0, 2)):
        assert np.array_equal(_reference_lts(Hz, valid, A1, coverage, steps),
                              _lts_plane_fit(Hz, valid, A1, coverage, steps), equal_nan=True)


# ------------------------------------------------------------------------------ pipeline.centroids
def test_connected_components_on_the_bright_box_match_the_whole_image():
    from hdtsim.pipeline.centroids import connected_components

    rng = np.random.default_rng(7)
    for trial in range(40):
        img = np.zeros((97, 131), np.uint8)
        for _ in range(int(rng.integers(0, 12))):
            y, x, s = int(rng.integers(0, 97)), int(rng.integers(0, 131)), int(rng.integers(1, 6))
            img[max(0, y - s):y + s, max(0, x - s):x + s] = 255
        img[rng.uniform(size=img.shape) < 0.01] = 255  # speckle: many small components
        for conn in (4, 8):
            n0, _, s0, c0 = cv2.connectedComponentsWithStats(img // 255, connectivity=conn)
            n1, _, s1, c1, _ = connected_components(img // 255, conn)
            assert n0 == n1 and np.array_equal(s0[1:], s1[1:]) and np.array_equal(c0[1:], c1[1:])


# ------------------------------------------------------------------------------ sled
def test_rotation_compose_and_spline_match_scipy():
    from hdtsim.sled.rotations import RotationSpline, compose

    rng = np.random.default_rng(11)
    for n, m in ((1, 1), (5, 5), (400, 1), (1, 300), (1000, 1000)):
        p, q = Rotation.from_quat(rng.normal(size=(n, 4))), Rotation.from_quat(rng.normal(size=(m, 4)))
        assert np.array_equal((p * q).as_quat(), compose(p, q).as_quat())
    s = Rotation.from_quat(rng.normal(size=4))
    assert np.array_equal((s * s).as_quat(), compose(s, s).as_quat()) and compose(s, s).single
    t = np.sort(rng.uniform(0, 50, 300))
    R = Rotation.from_rotvec(rng.normal(size=(300, 3)) * 0.1)
    a, b = ScipyRotationSpline(t, R), RotationSpline(t, R)
    tt = rng.uniform(-1, 51, 20000)
    assert np.array_equal(a(tt).as_quat(), b(tt).as_quat())
    assert np.array_equal(a(3.3).as_quat(), b(3.3).as_quat())


def test_gauss_markov_filter_matches_lfilter():
    from scipy.signal import lfilter

    from hdtsim.sled.imu import gauss_markov_filter

    rng = np.random.default_rng(13)
    for _ in range(30):
        n = int(rng.integers(1, 3000))
        phi = float(np.exp(-rng.uniform(1e-5, 1)))
        c = 10 ** rng.uniform(-9, 0) * math.sqrt(1 - phi * phi)
        w, z0 = rng.standard_normal((n, 3)), rng.standard_normal(3) * 1e-3
        y, _ = lfilter([c], [1.0, -phi], w, axis=0, zi=z0[None, :])
        assert np.array_equal(y, gauss_markov_filter(c, phi, w, z0))


# ------------------------------------------------------------------------------ render
def test_poisson_pmf_matches_scipy_stats():
    from scipy.stats import poisson

    from hdtsim.render.exposure import _poisson_pmf

    for lam in (0.0, 0.2, 3.7, 55.0):
        n = np.arange(int(lam + 12 * math.sqrt(lam) + 40))
        assert np.array_equal(poisson.pmf(n, lam), _poisson_pmf(n, lam))


def test_pixel_means_match_numpy_mean():
    from hdtsim.render.calibration import _pixel_means

    a = np.random.default_rng(17).uniform(0, 4, 7 * 1000).astype(np.float32)
    for S in range(1, 8):
        assert np.array_equal(_pixel_means(a[: 1000 * S], S),
                              np.asarray(a[: 1000 * S], np.float64).reshape(-1, S).mean(axis=1))


def _reference_hits(p, idx, sel, counts, W, H):
    c = counts[sel]
    st = np.cumsum(c) - c
    g = np.searchsorted(st, idx, side="right") - 1
    loc = idx - st[g]
    w = sel[g]
    lu, lv = p["lu0"][w] + loc % p["nu"][w], p["lv0"][w] + loc // p["nu"][w]
    n = p["n"][w].astype(np.float64)
    u, v = (lu + 0.5) / n - 0.5, (lv + 0.5) / n - 0.5
    pj = np.clip(np.floor(u + 0.5).astype(np.int64), 0, W - 1)
    pi = np.clip(np.floor(v + 0.5).astype(np.int64), 0, H - 1)
    HW = W * H
    flat, wt, sm = p["frame"][w] * HW + pi * W + pj, p["weight"][w], p["small"][w]
    binned = np.zeros(p["B"] * HW)
    binned += np.bincount(flat[~sm], weights=wt[~sm], minlength=p["B"] * HW)
    ou, ov = u[sm] - pj[sm], v[sm] - pi[sm]
    cell = np.floor((ou + 0.5) * 4).astype(np.int64) * 4 + np.floor((ov + 0.5) * 4).astype(np.int64)
    keys, inv = np.unique(flat[sm] * 16 + np.clip(cell, 0, 15), return_inverse=True)
    sw = np.bincount(inv, weights=wt[sm])
    su, sv = np.bincount(inv, weights=wt[sm] * ou) / sw, np.bincount(inv, weights=wt[sm] * ov) / sw
    fk = keys // 16
    return binned, (fk // HW, (fk % HW) % W + su, (fk % HW) // W + sv, sw)


def test_hit_accumulation_matches_numpy_reference():
    from hdtsim.render.digicam_hits import HitAccumulator

    rng = np.random.default_rng(19)
    W, H, B, nw = 64, 48, 3, 40
    n = rng.choice([8, 16, 32, 2, 4], nw)
    nu, nv = rng.integers(1, 40, nw), rng.integers(1, 40, nw)
    p = {"B": B, "frame": rng.integers(0, B, nw), "lu0": rng.integers(0, W * 4, nw) * n // 4,
         "lv0": rng.integers(0, H * 4, nw) * n // 4, "nu": nu, "nv": nv, "n": n,
         "weight": rng.uniform(0.1, 2, nw), "small": rng.uniform(size=nw) < 0.7}
    counts = (nu * nv).astype(np.int64)
    sel = np.arange(nw)
    idx = np.sort(rng.choice(int(counts.sum()), int(counts.sum()) // 2, replace=False))
    ref_binned, ref_small = _reference_hits(p, idx, sel, counts, W, H)
    acc = HitAccumulator(p, W, H)
    acc.add(idx, sel, counts)
    assert np.array_equal(acc.binned, ref_binned)
    assert all(np.array_equal(a, b) for a, b in zip(acc.small_samples(), ref_small))


def test_splat_matches_bincount_reference():
    from scipy.special import ndtr

    from hdtsim.render.digicam_hits import scipy_ndtr, splat_psf

    rng = np.random.default_rng(23)
    W, H, B, S, s = 50, 40, 2, 3000, 0.9
    f, u, v, w = rng.integers(0, B, S), rng.uniform(-3, W + 2, S), rng.uniform(-3, H + 2, S), rng.uniform(0, 1, S)
    k = int(math.ceil(4.0 * s))
    offs = np.arange(-k, k + 1)
    j0, i0 = np.floor(u + 0.5).astype(np.int64), np.floor(v + 0.5).astype(np.int64)
    du, dv = (j0[:, None] + offs[None, :]) - u[:, None], (i0[:, None] + offs[None, :]) - v[:, None]
    jj, ii = j0[:, None] + offs[None, :], i0[:, None] + offs[None, :]
    wx = np.where((jj >= 0) & (jj < W), ndtr((du + 0.5) / s) - ndtr((du - 0.5) / s), 0.0)
    wy = np.where((ii >= 0) & (ii < H), ndtr((dv + 0.5) / s) - ndtr((dv - 0.5) / s), 0.0)
    ref = np.zeros(B * W * H)
    idx = f[:, None, None] * (W * H) + np.clip(ii, 0, H - 1)[:, :, None] * W + np.clip(jj, 0, W - 1)[:, None, :]
    ref += np.bincount(idx.ravel(), weights=(w[:, None, None] * wy[:, :, None] * wx[:, None, :]).ravel(),
                       minlength=ref.size)
    out = np.zeros(B * W * H)
    splat_psf(scipy_ndtr(), f, u, v, w, s, k, W, H, out)
    assert np.array_equal(out, ref)


# ------------------------------------------------------------------------------ validation
def test_parallel_figures_give_the_serial_bytes():
    pytest.importorskip("matplotlib")
    from hdtsim.validation.figures import trajectory_errors_figure
    from hdtsim.validation.html import FigureJob, render_pngs

    t = np.linspace(0, 10, 200)
    jobs = [FigureJob(trajectory_errors_figure, ({"x": {"t_s": t, "position_error_m": np.abs(np.sin(t * k)) + 0.01,
                                                        "attitude_error_mrad": t + k}},), name=f"f{k}")
            for k in range(3)]
    assert render_pngs(jobs, workers=2) == render_pngs(jobs, workers=1)


def test_figure_pool_draws_each_job_once_with_the_serial_bytes():
    """FigurePool (issue 16): jobs submitted before they are asked for come back with the bytes drawn
    here; a job queued again with the very same inputs is not drawn again, one with equal but other
    arrays is (the pool cannot know they are the same figure); a series job returns its list."""
    pytest.importorskip("matplotlib")
    from hdtsim.validation.figures import trajectory_errors_figure
    from hdtsim.validation.html import FigureJob, FigurePool
    from hdtsim.validation.report import maps_series_job

    t = np.linspace(0, 10, 200)
    data = [{"x": {"t_s": t, "position_error_m": np.abs(np.sin(t * k)) + 0.01, "attitude_error_mrad": t + k}}
            for k in range(3)]
    jobs = [FigureJob(trajectory_errors_figure, (d,), name=f"f{k}") for k, d in enumerate(data)]
    u = np.arange(40) * 0.25
    v = np.arange(12) * 0.25
    z = {"u_centres_m": u, "v_centres_m": v, "bin_m": 0.25, "height_m": np.outer(np.sin(v), np.cos(u)),
         "slope_deg": np.full((12, 40), 3.0), "roughness_m": np.full((12, 40), 0.1), "safety": np.zeros((12, 40))}
    series = maps_series_job({"a": z, "b": {**z, "height_m": 2 * z["height_m"]}})
    serial = [j.render() for j in jobs] + [series.render()]
    with FigurePool(2) as pool:
        assert pool.workers == 2
        for j in jobs + [series]:
            pool.submit(j)
        pool.submit(FigureJob(trajectory_errors_figure, (data[0],), name="f0"))  # the same job again
        assert len(pool._submitted) == 4
        copy = FigureJob(trajectory_errors_figure, ({"x": dict(data[1]["x"], t_s=t.copy())},), name="f1")
        pool.submit(copy)  # equal values, other arrays: drawn anew
        assert pool._submitted["f1"][0] is copy
        got = [pool.png(j) for j in jobs[:1] + [copy, jobs[2], series]]
    assert got == serial
    with FigurePool(1) as pool:  # no workers: drawn here when asked for
        pool.submit(jobs[0])
        assert pool._submitted == {} and pool.png(jobs[0]) == serial[0]


def _dies_in_a_worker(t):
    """A figure that kills the process drawing it when that is a forked worker (an OOM kill, a crash)."""
    import multiprocessing
    import os

    from hdtsim.validation.figures import trajectory_errors_figure

    if multiprocessing.parent_process() is not None:
        os._exit(3)
    return trajectory_errors_figure({"x": {"t_s": t, "position_error_m": t + 0.01, "attitude_error_mrad": t}})


def test_figure_pool_draws_here_when_a_worker_is_lost_or_a_job_cannot_be_sent(monkeypatch):
    """A killed worker's job never answers from a multiprocessing.Pool: png waits POOL_ANSWER_S, stops
    the pool and draws the figure here (before: the validate stage hung); a job that cannot be pickled
    (a lambda) is drawn here, with the serial bytes, instead of failing only where CPUs were idle."""
    pytest.importorskip("matplotlib")
    from hdtsim.validation import html as H
    from hdtsim.validation.figures import trajectory_errors_figure

    monkeypatch.setattr(H, "POOL_ANSWER_S", 5.0)
    t = np.linspace(0, 10, 50)
    lost = H.FigureJob(_dies_in_a_worker, (t,), name="lost")
    d = {"x": {"t_s": t, "position_error_m": t + 0.02, "attitude_error_mrad": t}}
    unpicklable = H.FigureJob(lambda: trajectory_errors_figure(d), name="lambda")
    with H.FigurePool(2) as pool:
        pool.submit(unpicklable)
        assert pool.png(unpicklable) == unpicklable.render()
        pool.submit(lost)
        assert pool.png(lost) == lost.render()  # here: drawn in this process, which is not a worker
        assert pool._pool is None  # stopped: later figures are drawn here
