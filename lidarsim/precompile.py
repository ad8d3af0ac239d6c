"""Compile every numba kernel of the LIDAR once, into the on-disk numba cache, so that no scan pays
the compile (with an empty cache the first scan spends a minute or more compiling pulse_chain).

    python -m hdtsim.lidarsim.precompile      # `make venv` runs it; a Dask worker can run it at start

The cache is the directory lidarsim._numba chooses at import: $NUMBA_CACHE_DIR when set, else
~/.cache/hdtsim/numba (outside the source tree: it survives a reinstall and is shared by every
process of the user on the machine, campaign workers and test sessions included). numba keys each entry
by the source file's path and modification time, so an edited kernel recompiles by itself.

Each kernel is called on a few synthetic rows built with exactly the argument types a scan passes
(the same NamedTuple structures from the same builders: waveform.beam_params, waveform_params,
detection_params; float64 C-contiguous arrays, uint32 Mitsuba indices, int64 rows), so the cached
specialisation is the one the scan looks up; `precompile()` then reports per kernel the seconds it
took (about 0 when the cache already held it) and `check` mode fails when a scan-time signature
was missing from the cache (tests/test_lidar_kernels.py).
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

    def pipeline():  # the detection chain's attitude and hazard kernels (issue 16), as a run calls them
        from hdtsim.pipeline.attitude import warm_kernels as attitude
        from hdtsim.pipeline.hazards import warm_kernels as hazards

        attitude()
        hazards()

    return [("_pose.spline_pose", pose), ("_pose.beam_axes_mrf", axes), ("_fused.pulse_chain", chain),
            ("_truth.compact_parts", parts), ("_refine.refine_hits", refine), ("_fused.counter_normals", normals),
            ("waveform_out._fwhm_bins", fwhm), ("pipeline.attitude+hazards", pipeline)]


def precompile(verbose: bool = False) -> dict[str, dict[str, float]]:
    """Compile (or load from the cache) every LIDAR kernel; returns per kernel the wall and CPU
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
                print(f"  {name:26s} {r['wall_s']:7.2f} s wall {r['cpu_s']:7.2f} s CPU, "
                      f"{r['compiles']} compile(s) {r['compile_s']:.2f} s", flush=True)
    if verbose:
        print(f"numba cache: {cache_dir()}")
    return report


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    quiet = "-q" in argv
    if not quiet:
        print("precompiling the LIDAR's numba kernels (once per machine and source version) ...", flush=True)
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
