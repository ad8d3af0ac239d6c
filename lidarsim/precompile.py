"""Compile every numba kernel of the package once, into the on-disk numba cache, so that no run pays
the compile (with an empty cache the first scan spends a minute or more compiling pulse_chain, the
first process stage ten seconds more in the pipeline's kernels).

    python -m hdtsim.lidarsim.precompile      # `make venv` runs it; a Dask worker runs it at start

The cache is the directory hdtsim/__init__.py and lidarsim._numba choose before any kernel is
decorated: $NUMBA_CACHE_DIR when set, else ~/.cache/hdtsim/numba (outside the source tree: it survives
a reinstall and is shared by every process of the user on the machine, campaign workers and test
sessions included). numba keys each entry by the source file's path and modification time, so an
edited kernel recompiles by itself.

Two kinds of entry, together covering every `cache=True` kernel of the package
(tests/test_precompile_coverage.py fails on a kernel that is in neither):
- entries (`_kernels()`, names in `entry_names()`): a kernel called from Python. The LIDAR's are called
  on a few synthetic rows built with exactly the argument types a scan passes (the same NamedTuple
  structures from the same builders: waveform.beam_params, waveform_params, detection_params; float64
  C-contiguous arrays, uint32 Mitsuba indices, int64 rows); the others are compiled for the explicit
  signature(s) their call sites pass (`dispatcher.compile(sig)`, nothing executed), the types taken
  from sample values with numba.typeof.
- INNER: a kernel only ever called from other kernels (inline="always", or a plain callee): it is
  compiled into its callers, which are entries or INNER kernels that lead to one.
`precompile()` reports per entry the seconds it took (about 0 when the cache already held it) and
`--check` fails when an entry was missing from the cache (tests/test_lidar_precompile.py runs a whole
`small` case after it and asserts that nothing compiles).

Adding a kernel: give it `cache=True`; if Python calls it, add a line to `_signature_entries()` below,
`_sig("pkg.module", "name", lambda: [(sample args...)])`, with values of exactly the types its call site
passes (dtype, number of dimensions, C or F order; Python float/int for scalars), one tuple per
specialisation; if only kernels call it, add it to INNER with its callers.
"""
from __future__ import annotations

import sys
import time

import numpy as np


def _scene_tables():
    from hdtsim.lidarsim._tables import SceneTables
    from hdtsim.lidarsim.cast import KIND_MESH, KIND_PLANE, KIND_SPHERE

    kind = np.array([KIND_PLANE, KIND_SPHERE, KIND_MESH], np.int8)
    cen = np.zeros((3, 3))
    cen[1] = (0.0, 0.0, 60.0)
    rad = np.array([0.0, 1.0, 0.0])
    pn = np.zeros((3, 3))
    pn[0] = (0.0, 0.0, -1.0)
    pd = np.array([80.0, 0.0, 0.0])
    v0 = np.ascontiguousarray([[0.0, 0.0, 50.0]])
    fn = np.ascontiguousarray([[0.0, 0.0, -1.0]])
    return SceneTables(kind=kind, sphere_center=cen, sphere_radius=rad, plane_normal=pn, plane_d=pd,
                       face_offset=np.zeros(3, np.int64), face_v0=v0, face_normal=fn,
                       shape_part=np.array([1, 2, 3], np.int32), reflectance=np.ascontiguousarray([0.0, 0.3, 0.5, 0.8]))


def _kernels():
    """(name, thunk) of every compiled entry point, called as lidarsim.scan / simulate / cast call it."""
    from hdtsim.lidarsim.beam import beam_layout
    from hdtsim.lidarsim.config import LidarConfig
    from hdtsim.lidarsim.waveform import beam_params, detection_params, waveform_params

    cfg = LidarConfig()
    layout = beam_layout(cfg.beam.divergence_mrad * 1e-3, cfg.beam.n_subrays, cfg.beam.truncation)
    N = layout.n
    P = 8
    scene = _scene_tables()
    beam = beam_params(layout, cfg.radiometry, cfg.waveform)
    wave = waveform_params(cfg.waveform, True, np.uint64(12345))
    det = detection_params(cfg.waveform, cfg.receiver)  # as scan.chain_constants (the same field types without)
    az = np.linspace(-0.01, 0.01, P)
    el = np.linspace(-0.005, 0.005, P)
    R = np.ascontiguousarray(np.broadcast_to(np.eye(3), (P, 3, 3)))
    org = np.zeros((P, 3))
    origin = np.zeros(3)
    rng = np.random.default_rng(0)
    t32 = (50.0 + rng.random(P * N) * 30.0).astype(np.float32)
    t32[::5] = np.inf
    shape = rng.integers(0, 3, P * N).astype(np.uint32)
    shape[::5] = np.uint32(0xFFFFFFFF)
    prim = np.zeros(P * N, np.uint32)
    out = {}

    def pose():
        from hdtsim.lidarsim._pose import spline_pose

        K = 4
        knots = np.linspace(0.0, 3.0, K)
        coeff = np.zeros((4, K - 1, 3))
        qk = np.ascontiguousarray(np.tile([0.0, 0.0, 0.0, 1.0], (K, 1)))
        t = np.linspace(0.1, 2.9, P)
        idx = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, K - 2)
        qs = np.asarray([0.0, 0.0, 0.0, 1.0], float).reshape(4)
        ts = np.asarray([0.1, 0.2, 0.3], float).reshape(3)
        spline_pose(t, idx, knots, coeff, qk, np.ascontiguousarray(np.zeros((P, 3))), qs, ts)

    def axes():
        from hdtsim.lidarsim._pose import beam_axes_mrf

        out["axes"] = beam_axes_mrf(az, el, R, np.ascontiguousarray(org, dtype=float), origin)

    def chain():
        from hdtsim.lidarsim._fused import pulse_chain
        from hdtsim.lidarsim._tables import PulseBatch

        B, A, E, _ = out["axes"]
        batch = PulseBatch(origin=org, boresight=B, e_az=A, e_el=E, t32=t32, shape=shape, prim=prim,
                           pulse_id=np.arange(P, dtype=np.int64))
        out["chain"] = pulse_chain(np.arange(P, dtype=np.int64), batch, scene, beam, wave, det, 4, 0)
        pulse_chain(np.flatnonzero(np.ones(P, bool)), batch, scene, beam, wave, det, int(8), 0)

    def parts():
        from hdtsim.lidarsim._truth import compact_parts

        res = out["chain"]
        compact_parts(res.slot_part, res.slot_weight, res.n_slots)

    def refine():
        from hdtsim.lidarsim._refine import refine_hits

        d = np.ascontiguousarray(np.tile([0.0, 0.0, 1.0], (P * N, 1)))
        refine_hits(np.zeros((P * N, 3)), d, t32, shape, prim, scene, 1)

    def normals():
        from hdtsim.lidarsim._fused import counter_normals

        counter_normals(np.uint64(7), np.arange(P, dtype=np.int64), np.arange(P, dtype=np.int64))

    def fwhm():  # lidar.write_waveforms: the echo widths measured on the recorded waveform
        from hdtsim.lidarsim.waveform_out import _fwhm_bins

        bins = np.arange(8, dtype=np.int64)
        _fwhm_bins(np.zeros(1, np.int64), np.array([3.5]), np.array([0, 8], np.int64), bins,
                   np.exp(-0.5 * (bins - 3.5) ** 2))

    lidar = [("lidarsim._pose.spline_pose", pose), ("lidarsim._pose.beam_axes_mrf", axes),
             ("lidarsim._fused.pulse_chain", chain), ("lidarsim._truth.compact_parts", parts),
             ("lidarsim._refine.refine_hits", refine), ("lidarsim._fused.counter_normals", normals),
             ("lidarsim.waveform_out._fwhm_bins", fwhm)]
    return lidar + [(f"{mod}.{name}", thunk) for mod, name, thunk in _signature_entries()]


def _f(*shape):
    """A float64 C-contiguous sample array of `shape` (only its type matters)."""
    return np.zeros(shape)


def _i(*shape):
    return np.zeros(shape, np.int64)


def _b(*shape):
    return np.zeros(shape, bool)


def _sig(mod: str, name: str, samples):
    """(module, kernel, thunk): the thunk compiles (or loads) hdtsim.<mod>.<name> for the types of each
    sample argument tuple that `samples()` returns, without running it."""
    def thunk():
        import importlib

        import numba

        disp = getattr(importlib.import_module(f"hdtsim.{mod}"), name)
        for args in samples():
            disp.compile(tuple(numba.typeof(a) for a in args))
    return mod, name, thunk


def _ndtr():
    from hdtsim.render.digicam_hits import scipy_ndtr

    return scipy_ndtr()


def _signature_entries():
    """The kernels outside the LIDAR, each with the argument types of its call site(s) (file:function)."""
    f, i, b, F = _f, _i, _b, float
    return [
        # sled/earth.py ecef_to_geodetic, normal_gravity_m_s2: 1-D float64 arrays
        _sig("core.geodesy", "ecef_to_geodetic_xyz", lambda: [(f(2), f(2), f(2))]),
        _sig("core.geodesy", "normal_gravity", lambda: [(f(2), f(2))]),
        # sled/rotations.py compose: (N, 4) quaternion stacks
        _sig("sled.rotations", "_compose_quat", lambda: [(f(2, 4), f(1, 4))]),
        # sled/imu.py flicker_noise: c, phi, white noise (n, axes), start (axes,)
        _sig("sled.imu", "gauss_markov_filter", lambda: [(F(0.5), F(0.9), f(4, 3), f(3))]),
        # pipeline/navigation.py navigate: C0 v0 p0, dtheta dvel (n,3), dt (n,), bg ba w_ie, R_em t_em, prev dth dv
        _sig("pipeline.strapdown", "integrate",
             lambda: [(f(3, 3), f(3), f(3), f(4, 3), f(4, 3), f(4), f(3), f(3), f(3), f(3, 3), f(3), f(3), f(3))]),
        # pipeline/attitude.py _AttitudeResiduals.__call__
        _sig("pipeline.attitude", "_quat_matrix", lambda: [(f(4),)]),
        _sig("pipeline.attitude", "_pixel_residuals", lambda: [(f(5, 3), f(5, 2), f(3, 3), f(5), F(0.0))]),
        # pipeline/hazards.py _plane_fit (C-ordered rows, and the Fortran-ordered views of the LTS fit)
        _sig("pipeline.hazards", "_normal_equations",
             lambda: [(f(4, 6), b(4, 6), f(6, 3)), (np.asfortranarray(f(4, 6)), np.asfortranarray(b(4, 6)), f(6, 3))]),
        # pipeline/hazards.py _lts_keep / _lts_plane_fit: the LTS C-steps on the active rows in place
        # (Hz and valid Fortran-ordered views, the rows int64, the kept-set weights C-ordered bool)
        _sig("pipeline.hazards", "_trimmed_selection_rows",
             lambda: [(np.asfortranarray(f(4, 6)), f(4, 6), np.asfortranarray(b(4, 6)), i(4), i(4)),
                      (f(4, 6), f(4, 6), b(4, 6), i(4), i(4))]),  # the C-ordered rows of _lts_plane_fit's ties
        _sig("pipeline.hazards", "_normal_equations_rows",
             lambda: [(np.asfortranarray(f(4, 6)), b(4, 6), f(6, 3), i(2), b(4, 6)), (f(4, 6), b(4, 6), f(6, 3), i(2), b(4, 6))]),
        # pipeline/hazards.py _lts_plane_fit (C-ordered Hz and valid; _normal_equations' C-ordered entry above
        # serves its plain fit): one fused C-step over the active rows, and _plane_mode's probe of einsum's order
        _sig("pipeline.hazards", "_lts_step_rows",
             lambda: [(f(4, 6), f(4, 3), f(6, 3), 1, f(0, 6), b(4, 6), i(4), i(4), f(4), b(4, 6))]),
        _sig("pipeline.hazards", "_disc_plane", lambda: [(f(4, 3), f(6, 3), 1)]),
        _sig("pipeline.hazards", "_disc_roughness", lambda: [(f(4, 6), b(4, 6), f(4, 3), f(6, 3), 1)]),
        # pipeline/attitude.py solve_frame: projection + candidate mask, nearest matching, the LM residuals
        # and their forward-difference Jacobian (D = lights - T (n, 3), c (n, 2), K (3, 3), dist (5,), q (4,))
        _sig("pipeline.attitude", "_project_candidates", lambda: [(f(5, 3), f(3, 3), f(3, 3), f(5), F(0.0), F(640.0), F(480.0))]),
        _sig("pipeline.attitude", "_nearest", lambda: [(f(3, 2), f(5, 2), i(5))]),
        _sig("pipeline.attitude", "_residuals", lambda: [(f(5, 3), f(5, 2), f(3, 3), f(5), f(4))]),
        _sig("pipeline.attitude", "_forward_jacobian_t", lambda: [(f(5, 3), f(5, 2), f(3, 3), f(5), f(4), f(10))]),
        # render/calibration.py render_calibration_view: float32 samples, S per pixel
        _sig("render.calibration", "_pixel_means", lambda: [(np.zeros(8, np.float32), 4)]),
        # render/digicam_hits.py HitAccumulator.add / small_samples
        _sig("render.digicam_hits", "touch_small_pixels",
             lambda: [(i(3), i(3), i(3), i(3), i(3), i(3), i(3), i(3), b(3), 4, 4, i(3), i(3), 0)]),
        _sig("render.digicam_hits", "accumulate_hits",
             lambda: [(i(3), i(3), i(3), i(3), i(3), i(3), i(3), i(3), f(3), b(3), 4, 4, f(3), i(3),
                       f(3), f(3), f(3), i(3))]),
        _sig("render.digicam_hits", "merged_cells", lambda: [(i(3), 0, f(3), f(3), f(3), i(3), 4, 4)]),
        # render/digicam.py DigicamRenderer._splat (scipy's ndtr as a C function pointer) and _clip_to_view
        _sig("render.digicam_hits", "splat_psf", lambda: [(_ndtr(), i(3), f(3), f(3), f(3), F(1.0), 4, 4, 4, f(3))]),
        _sig("render.digicam_hits", "view_extent", lambda: [(b(3, 2), f(3), f(3), F(1e9))]),
    ]


# kernels only called from other kernels: compiled into the callers named (entries, or inner kernels
# whose own callers are); core.geodesy's two kernels are entries (arrays) and also compiled, for scalars,
# into pipeline.strapdown.gravity_mrf
_PC = "lidarsim._fused.pulse_chain"
INNER: dict[str, tuple[str, ...]] = {
    "lidarsim._peaks.rising_crossing": ("lidarsim._peaks.segment_peaks",),
    "lidarsim._peaks.segment_peaks": (_PC,),
    "lidarsim._truth.assign_segment": (_PC,),
    "lidarsim._truth.pulse_parts": (_PC,),
    "lidarsim._refine.refine_one": ("lidarsim._refine.refine_hits", _PC),
    "lidarsim._pose.beam_axes_l": ("lidarsim._pose.beam_axes_mrf",),
    "lidarsim._echo.power_extent_one": (_PC,),
    "lidarsim._echo.plan_pulse": (_PC,),
    "lidarsim._echo.edge_add": ("lidarsim._echo.sample_subray",),
    "lidarsim._echo.sample_subray": (_PC,),
    "lidarsim._echo.close_segment": (_PC,),
    "lidarsim._fused.mix64": ("lidarsim._fused.pulse_key", "lidarsim._fused.counter_normal", "lidarsim._fused._zig_slow"),
    "lidarsim._fused.pulse_key": ("lidarsim._fused.counter_normals", _PC),
    "lidarsim._fused._u01": ("lidarsim._fused._zig_slow",),
    "lidarsim._fused.counter_normal": ("lidarsim._fused.counter_normals", _PC),
    "lidarsim._fused._zig_slow": ("lidarsim._fused.counter_normal",),
    "lidarsim._fused._segment_scratch": (_PC,),
    "lidarsim._fused._chain_outputs": (_PC,),
    "pipeline.strapdown._cross": ("pipeline.strapdown.integrate",),
    "pipeline.strapdown._expm": ("pipeline.strapdown.integrate",),
    "pipeline.strapdown.gravity_mrf": ("pipeline.strapdown.integrate",),
    "pipeline.hazards._kth_smallest": ("pipeline.hazards._trimmed_selection_rows",),
    "pipeline.hazards._kth_smallest_in": ("pipeline.hazards._lts_step_rows",),
    "pipeline.hazards._row_normal_equations": ("pipeline.hazards._normal_equations",
                                               "pipeline.hazards._normal_equations_rows",
                                               "pipeline.hazards._lts_step_rows"),
    "pipeline.attitude._pixel": ("pipeline.attitude._project_candidates", "pipeline.attitude._pixel_residuals"),
    "render.digicam_hits._pixel_of": ("render.digicam_hits.touch_small_pixels", "render.digicam_hits.accumulate_hits"),
    "render.digicam_hits._pixel_weights": ("render.digicam_hits.splat_psf",),
}


def entry_names() -> list[str]:
    """The kernels the warm-up calls or compiles (module path under hdtsim, then the kernel's name)."""
    return [name for name, _ in _kernels()]


def precompile(verbose: bool = False) -> dict[str, dict[str, float]]:
    """Compile (or load from the cache) every kernel; returns per kernel the wall and CPU
    seconds of its first call and the seconds numba spent compiling in it (0: a cache hit)."""
    from numba.core import event

    from hdtsim.lidarsim._numba import cache_dir

    compiled: list[float] = []
    depth = [0]

    class _Listener(event.Listener):
        def on_start(self, ev):
            depth[0] += 1
            if depth[0] == 1:
                self.t0 = time.perf_counter()

        def on_end(self, ev):
            depth[0] -= 1
            if depth[0] == 0:
                compiled.append(time.perf_counter() - self.t0)

    listener = _Listener()
    report = {}
    with event.install_listener("numba:compile", listener):
        for name, thunk in _kernels():
            n0 = len(compiled)
            w0, c0 = time.perf_counter(), time.process_time()
            thunk()
            report[name] = {"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0,
                            "compile_s": float(sum(compiled[n0:])), "compiles": len(compiled) - n0}
            if verbose:
                r = report[name]
                print(f"  {name:44s} {r['wall_s']:7.2f} s wall {r['cpu_s']:7.2f} s CPU, "
                      f"{r['compiles']} compile(s) {r['compile_s']:.2f} s", flush=True)
    if verbose:
        print(f"numba cache: {cache_dir()}")
    return report


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    quiet = "-q" in argv
    if not quiet:
        print("precompiling the numba kernels (once per machine and source version) ...", flush=True)
    t0 = time.perf_counter()
    rep = precompile(verbose=not quiet)
    if not quiet:
        print(f"done in {time.perf_counter() - t0:.1f} s ({sum(r['compiles'] for r in rep.values())} compiled)")
    if "--check" in argv and any(r["compiles"] for r in rep.values()):
        print("--check: some kernels were not in the cache", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
