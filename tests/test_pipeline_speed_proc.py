"""Issue 16, the process stage: the fused LTS step, the threads of pipeline/parallel.py and the
IMU-side steps computed ahead (pipeline/process.py) give exactly what the serial code gives."""
from __future__ import annotations

import shutil
import threading

import numpy as np
import pytest

from hdtsim.pipeline import hazards as hz
from hdtsim.pipeline import parallel as par


# ------------------------------------------------------------------------------------ hazards kernels
def _disc_A1():
    disc, r = hz.disc_offsets(1.5, 0.25)
    di, dj = np.mgrid[-r:r + 1, -r:r + 1]
    return np.stack([np.ones(disc.sum()), dj[disc] * 0.25, di[disc] * 0.25], axis=1)


def test_plane_mode_reproduces_einsum_bit_for_bit_or_is_off():
    """_plane_mode's order is numpy's einsum's on the disc's own layout (bins with du or dv = 0
    included); where it found none (0), neither compiled order agrees with einsum."""
    A1 = _disc_A1()
    rng = np.random.default_rng(3)
    coef = rng.normal(size=(5000, 3)) * [3.0, 0.4, 0.4]
    ref = np.einsum("...i,ki->...k", coef, A1)
    mode = hz._plane_mode()
    if mode:
        assert hz._disc_plane(coef, A1, mode).tobytes() == ref.tobytes()
        assert hz._disc_plane(coef[::7], A1, mode).tobytes() == np.einsum("...i,ki->...k", coef[::7], A1).tobytes()
    else:
        assert all(not np.array_equal(hz._disc_plane(coef, A1, m), ref) for m in (1, 2))


@pytest.mark.parametrize("mode", ["auto", 0])
def test_fused_lts_step_equals_the_unfused_step(mode):
    """One _lts_step_rows call on rows read in place = the plane by einsum, _lts_keep's kept set and
    _normal_equations_rows (M, y, changed, the updated weights) on every row it decides; it leaves to
    argsort exactly the rows with a tie at the keep_n-th residual or a NaN (singular previous fit)."""
    A1 = _disc_A1()
    rng = np.random.default_rng(11)
    N, m = 3000, len(A1)
    Hz = rng.normal(size=(N, m)) * 0.05 + (rng.uniform(size=(N, m)) < 0.2) * rng.uniform(0, 1, (N, m))
    Hz[:300] = np.round(Hz[:300], 1)  # ties at the trimming boundary
    valid = rng.uniform(size=(N, m)) < 0.8
    valid[300:320] = False  # empty discs
    Hz = np.ascontiguousarray(np.where(valid, Hz, 0.0))
    keep_n = np.ceil(0.5 * valid.sum(axis=1)).astype(np.int64)
    coef = rng.normal(size=(N, 3)) * [0.02, 0.1, 0.1]
    coef[320:330] = np.nan
    rows = np.sort(rng.choice(N, 1800, replace=False))
    rows = np.union1d(rows, np.arange(290, 335))
    md = hz._plane_mode() if mode == "auto" else 0
    plane = np.einsum("...i,ki->...k", coef[rows], A1)
    t_prev = np.where(rng.uniform(size=N) < 0.5, rng.uniform(0, 0.1, N), np.nan)  # any first pivot
    w = valid.copy()
    M, y, changed, und = hz._lts_step_rows(Hz, coef, A1, md, plane if md == 0 else np.zeros((0, m)), valid,
                                           keep_n, rows, t_prev, w)
    _, und_ref = hz._trimmed_selection_rows(Hz, plane, valid, keep_n, rows)
    assert np.array_equal(und, und_ref) and und.sum() > 5 and (~und).sum() > 1000
    sel = hz._lts_keep(Hz, plane, valid, keep_n, rows)
    w_ref = valid.copy()
    M0, y0, ch0 = hz._normal_equations_rows(Hz, sel, A1, rows, w_ref)
    d = ~und
    assert M[d].tobytes() == M0[d].tobytes() and y[d].tobytes() == y0[d].tobytes()
    assert np.array_equal(changed[d], ch0[d])
    assert np.array_equal(w[rows[d]], w_ref[rows[d]]) and np.array_equal(w[rows[und]], valid[rows[und]])


def test_lts_plane_fit_of_c_and_fortran_rows_are_the_same():
    """slope_roughness hands _lts_plane_fit Fortran-ordered views; the fit copies them C-ordered:
    the same coefficients to the bit."""
    A1 = _disc_A1()
    rng = np.random.default_rng(2)
    N, m = 1500, len(A1)
    valid = rng.uniform(size=(N, m)) < 0.85
    Hz = np.where(valid, rng.normal(size=(N, m)) * 0.05, 0.0)
    a = hz._lts_plane_fit(np.asfortranarray(Hz), np.asfortranarray(valid), A1, 0.5, 8)
    b = hz._lts_plane_fit(Hz, valid, A1, 0.5, 8)
    assert a.tobytes() == b.tobytes()


# ------------------------------------------------------------------------------------ parallel.py
def test_thread_workers_respects_the_cap_the_cpus_and_the_idle_cpus(monkeypatch):
    monkeypatch.setattr(par, "cpu_share", lambda: ([0, 1, 2, 3], 4))  # 4 usable CPUs, all this process's share
    monkeypatch.setattr(par, "thread_cap", lambda: 4)
    monkeypatch.setattr(par, "idle_cpus", lambda cpu_ids=None: 3.7)
    assert par.thread_workers(4) == 4 and par.thread_workers(3) == 3 and par.thread_workers(1) == 1
    monkeypatch.setattr(par, "idle_cpus", lambda cpu_ids=None: 2.4)
    assert par.thread_workers(4) == 2
    monkeypatch.setattr(par, "idle_cpus", lambda cpu_ids=None: 1.3)  # one CPU idle: a second thread would only compete
    assert par.thread_workers(4) == 1
    monkeypatch.setattr(par, "idle_cpus", lambda cpu_ids=None: None)  # not measurable: the CPUs and the cap decide
    assert par.thread_workers(4) == 4
    monkeypatch.setattr(par, "cpu_share", lambda: ([0, 1, 2, 3], 1))  # a worker's share (HDTSIM_WORKER_THREADS=1)
    assert par.thread_workers(4) == 1  # even where numba's count on this thread was not capped
    monkeypatch.setattr(par, "cpu_share", lambda: ([0, 1, 2, 3], 4))
    monkeypatch.setattr(par, "thread_cap", lambda: 1)  # a campaign worker's --threads-per-worker 1
    assert par.thread_workers(4) == 1


def test_thread_cap_follows_numba_threads():
    import numba

    n = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert par.thread_cap() == 1 and par.thread_workers(4) == 1
    finally:
        numba.set_num_threads(n)


def test_run_jobs_keeps_order_values_and_errors():
    started = []

    def job(i):
        def fn():
            started.append(threading.current_thread().name)
            if i == 2:
                raise ValueError("job 2")
            return i * i
        return fn

    for workers in (1, 3):
        started.clear()
        out = par.run_jobs([job(i) for i in range(5)], workers)
        assert [o.value for o in out] == [0, 1, None, 9, 16] and all(o.seconds >= 0 for o in out)
        with pytest.raises(ValueError, match="job 2"):
            out[2].get()
        assert len(started) == 5
        assert any(n.startswith("hdtsim-pipeline") for n in started) == (workers > 1)


def test_is_builtin():
    from hdtsim.pipeline.plugins import _REGISTERED, is_builtin

    assert is_builtin("hazards", "paper") and not is_builtin("hazards", "pkg.mod:fn")
    _REGISTERED["hazards"]["paper"] = lambda *a: None  # a user's registration shadows the built-in
    try:
        assert not is_builtin("hazards", "paper")
    finally:
        del _REGISTERED["hazards"]["paper"]


# ------------------------------------------------------------------------------------ process.py
@pytest.fixture(scope="module")
def scan_run(tmp_path_factory, small_scenario):
    """A `small` run with the recordings of simulate and scan (IMU, LDM, LIDAR; no digicam)."""
    from hdtsim.campaign.runner import run_scenario

    res = run_scenario(small_scenario, tmp_path_factory.mktemp("speed_scan"), stages=["simulate", "scan"])
    return res.run


def _job(root):
    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline import process as P
    from hdtsim.pipeline.config import PipelineConfig

    run = RunDir(root)
    cfg = PipelineConfig.model_validate(run.read_manifest().get("config", {}).get("pipeline") or {})
    job = P._Job(run, cfg, P.ProcessResult(), lambda msg: None)
    run.products.mkdir(parents=True, exist_ok=True)
    rec = P._read_recordings(job)
    return job, rec, P._truth_position(job, rec)


def _products(job):
    return {p.name: p.read_bytes() for p in sorted(job.run.products.iterdir())}


@pytest.mark.slow  # a small simulate + scan run (~9 s) and the chain twice (~6 s)
def test_steps_ahead_and_hazard_threads_give_the_serial_products(scan_run, tmp_path, monkeypatch):
    """The IMU-side steps computed on a thread (_start_nav_ahead) and the hazard maps on two threads:
    the same trajectories (bit for bit), skips, summary, products list and product files as serially."""
    from hdtsim.pipeline import process as P

    out = {}
    for mode in ("serial", "thread"):
        root = tmp_path / mode
        shutil.copytree(scan_run.root, root)
        monkeypatch.setattr(P, "thread_workers", lambda n, _m=mode: 1 if _m == "serial" else 2)
        job, rec, tp = _job(root)
        pool = []
        P._start_nav_ahead(job, rec, pool)
        assert (job.ahead is not None) == (mode == "thread")
        P._trajectories(job, rec, tp, None)
        for p in pool:
            p.shutdown()
        P._points_maps_sites(job, rec)
        out[mode] = job
    a, b = out["serial"], out["thread"]
    assert set(a.res.trajectories) >= {"flight", "flight_truth", "lidar_aided", "lidar_trn"}
    assert list(a.res.trajectories) == list(b.res.trajectories)
    for name, ta in a.res.trajectories.items():
        tb = b.res.trajectories[name]
        assert ta.t.tobytes() == tb.t.tobytes() and ta.position_m.tobytes() == tb.position_m.tobytes()
        assert ta.rotation.as_quat().tobytes() == tb.rotation.as_quat().tobytes()
    assert a.res.skipped == b.res.skipped and list(a.res.summary) == list(b.res.summary)
    assert [p.rsplit("/", 1)[-1] for p in a.res.products] == [p.rsplit("/", 1)[-1] for p in b.res.products]
    assert list(a.res.timings_s) == list(b.res.timings_s)
    pa, pb = _products(a), _products(b)
    assert pa.keys() == pb.keys() and any(k.startswith("maps_") for k in pa)
    assert [k for k in pa if pa[k] != pb[k]] == []


@pytest.mark.slow  # the small simulate + scan run
def test_a_damaged_imu_read_ahead_fails_where_the_serial_read_fails(scan_run, tmp_path, monkeypatch):
    from hdtsim.pipeline import process as P

    msgs = {}
    for mode in ("serial", "thread"):
        root = tmp_path / mode
        shutil.copytree(scan_run.root, root)
        (root / "sensors" / "imu.parquet").write_bytes(b"PAR1 not a parquet file")
        monkeypatch.setattr(P, "thread_workers", lambda n, _m=mode: 1 if _m == "serial" else 2)
        job, rec, tp = _job(root)
        pool = []
        P._start_nav_ahead(job, rec, pool)
        with pytest.raises(P.InputError) as exc:
            P._trajectories(job, rec, tp, None)
        for p in pool:
            p.shutdown()
        msgs[mode] = str(exc.value).replace(str(root), "RUN")
    assert msgs["serial"] == msgs["thread"] and "sensors/imu.parquet" in msgs["serial"]


def test_disc_roughness_equals_the_array_expression():
    """_disc_roughness = np.abs(np.where(valid, Hz - einsum plane, 0)).max(-1) to the bit: empty discs
    (0), NaN planes (NaN), every row; only where _plane_mode found einsum's order (else it is unused)."""
    mode = hz._plane_mode()
    if not mode:
        pytest.skip("numpy's einsum order here is neither compiled order: slope_roughness uses einsum")
    A1 = _disc_A1()
    rng = np.random.default_rng(9)
    N, m = 2500, len(A1)
    valid = rng.uniform(size=(N, m)) < 0.7
    valid[:20] = False
    Hz = np.where(valid, rng.normal(size=(N, m)) * 0.2, 0.0)
    coef = rng.normal(size=(N, 3)) * [0.1, 0.2, 0.2]
    coef[20:30] = np.nan
    ref = np.abs(np.where(valid, Hz - np.einsum("...i,ki->...k", coef, A1), 0.0)).max(axis=-1)
    got = hz._disc_roughness(Hz, valid, coef, A1, mode)
    assert got.tobytes() == ref.tobytes() and np.isnan(got[20:30]).all() and (got[:20] == 0).all()
