"""LIDAR throughput on the hdt1b scene (Optech LRI defaults, exact sled trajectory).

For N = 1, 7, 19, 37 sub-rays: pulses/s and sub-rays/s of the whole simulator (pose, sub-rays, cast,
float64 refinement, waveforms, detection, truth), and in the same run, interleaved with it, the raw
Mitsuba ray-cast rate for the very same rays: the sub-rays of each simulator batch (frames_per_batch
frames) prepared beforehand as float32 render-frame arrays, then timed: numpy -> Dr.Jit, one
ray_intersect_preliminary, one eval of (t, shape_index, prim_index), Dr.Jit -> numpy. The raw rate
is the faster of coherent=False/True (the simulator uses cfg.coherent); ratio = simulator / raw.
Each (mode, N) is repeated --repeat times (default 3); the table gives the median and [min, max].
Also: the whole hdt1b LIDAR record at N = 19 (budget: < 30 s), and analytic vs mesh hemispheres.

Whole process (--process, or as part of the full run): `hdtsim scan hdt1b` as a user runs it, in a
fresh process, at 80 000 and 800 000 pulses (a denser raster, 62 500 pulses/s, 50 000 pulses a
0.8 s frame, over a window set by lidar.scan.start_s/stop_s from the measurement window's start):
wall and CPU seconds of the process, pulses/s, start-up (process start to the first cast), the
scan stage's time and the peak RSS (the tables are written while the scan runs and a batch is at most
lidar.max_subrays_per_batch sub-rays, so it does not grow with the pulse count; frames_per_batch 1
and 4, and two other budgets).

    HDTSIM_CACHE=/tmp/hc .venv/bin/python benchmarks/bench_lidar.py [--quick] [--repeat K] [--process]
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np


DENSE = ["--set", "lidar.scan.prf_hz=62500", "--set", "lidar.scan.samples_per_line=500",
         "--set", "lidar.scan.line_period_s=0.008", "--set", "lidar.scan.lines_per_frame=100"]
PULSES_PER_S = 62500.0


def whole_process(n_pulses: int, frames_per_batch: int = 4, start_s: float = 5.46,
                  max_subrays_per_batch: int | None = None) -> dict:
    """`hdtsim scan hdt1b` of n_pulses (the DENSE raster) in a fresh process: wall, CPU, peak RSS
    (os.wait4), the scan stage's seconds (manifest) and the time to the first cast (HDTSIM_T0)."""
    import json
    import os
    import shutil
    import subprocess

    out = tempfile.mkdtemp(prefix="bench_lidar_proc_")
    stop = start_s + n_pulses / PULSES_PER_S
    probe = "\n".join([
        "import os, sys, time",
        "t0 = float(os.environ['BENCH_T0'])",
        "from hdtsim.lidarsim import cast",
        "f = cast.SceneGeometry.trace_beams",
        "seen = []",
        "def tb(*a, **k):",
        "    if not seen:",
        "        seen.append(1)",
        "        print('FIRST_CAST', time.time() - t0, file=sys.stderr, flush=True)",
        "    return f(*a, **k)",
        "cast.SceneGeometry.trace_beams = tb",
        "from hdtsim.campaign.cli import main",
        "sys.argv = ['hdtsim'] + sys.argv[1:]",
        "main()"])
    argv = [sys.executable, "-c", probe, "scan", "hdt1b", "--out", out, *DENSE,
            "--set", f"lidar.scan.start_s={start_s}", "--set", f"lidar.scan.stop_s={stop:.6f}",
            "--set", f"lidar.frames_per_batch={frames_per_batch}"]
    if max_subrays_per_batch is not None:
        argv += ["--set", f"lidar.max_subrays_per_batch={max_subrays_per_batch}"]
    t0 = time.time()
    proc = subprocess.Popen(argv, env=dict(os.environ, BENCH_T0=repr(t0)), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.time() - t0
    err = proc.stderr.read()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise RuntimeError(f"hdtsim scan failed ({proc.returncode}): {err[-2000:]}")
    first = [float(x.split()[1]) for x in err.splitlines() if x.startswith("FIRST_CAST")]
    m = json.loads((Path(out) / "manifest.json").read_text())
    info = m["extra"]["lidar"]
    shutil.rmtree(out, ignore_errors=True)
    return {"pulses": info["pulses"], "wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime,
            "peak_rss_mb": ru.ru_maxrss / 1024, "first_cast_s": first[0] if first else float("nan"),
            "scan_s": info["timings_s"].get("scan", float("nan")), "write_s": info["timings_s"].get("write"),
            "load": os.getloadavg()}


def process_table() -> None:
    """The whole-process rows: 80 000 and 800 000 pulses at 4 and 1 frames a batch (the default sub-ray
    budget, lidar.max_subrays_per_batch = 2^19: 27 584 pulses of 19 sub-rays, so a 50 000-pulse frame
    is cut in two), and 800 000 at a budget of 2^17 (6 896 pulses) and of 2^23 (whole frame groups,
    as before the budget)."""
    import os

    print(f"whole process, `hdtsim scan hdt1b` (N = 19 sub-rays, dense raster {PULSES_PER_S:.0f} pulses/s), "
          f"load {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs:")
    print(f"{'pulses':>8s} {'fpb':>3s} {'budget':>8s} {'wall s':>7s} {'CPU s':>7s} {'pulses/s':>9s} {'(CPU)':>8s} "
          f"{'1st cast s':>10s} {'scan s':>7s} {'peak RSS MB':>11s} load")
    for n, fpb, budget in ((80_000, 4, None), (800_000, 4, None), (80_000, 1, None), (800_000, 1, None),
                           (800_000, 4, 2 ** 17), (800_000, 4, 2 ** 23)):
        r = whole_process(n, fpb, max_subrays_per_batch=budget)
        label = "default" if budget is None else f"2^{budget.bit_length() - 1}"
        print(f"{r['pulses']:8d} {fpb:3d} {label:>8s} {r['wall_s']:7.2f} {r['cpu_s']:7.2f} "
              f"{r['pulses'] / r['wall_s']:9.0f} {r['pulses'] / r['cpu_s']:8.0f} {r['first_cast_s']:10.2f} "
              f"{r['scan_s']:7.2f} {r['peak_rss_mb']:11.0f} {r['load'][0]:.2f}", flush=True)


def main() -> None:
    if "--process" in sys.argv:
        process_table()
        return
    quick = "--quick" in sys.argv
    repeat = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 3
    from hdtsim.campaign.scenario import load_scenario
    from hdtsim.core.rundir import RunDir
    from hdtsim.core.seeds import stream
    from hdtsim.lidarsim.beam import beam_layout, subray_directions_l
    from hdtsim.lidarsim.pattern import frame_period_s, scan_pulses
    from hdtsim.lidarsim.scan import simulate_scan
    from hdtsim.lidarsim.simulate import lidar_pose_fn, scan_into_run, scan_window, scene_geometry
    from hdtsim.sled.alignment import exact_alignment
    from hdtsim.sled.trajectory import build_trajectory
    from hdtsim.targets.build import build_target_into_run

    sc = load_scenario("hdt1b")
    run = RunDir(tempfile.mkdtemp(prefix="bench_lidar_"))
    t0 = time.perf_counter()
    tres = build_target_into_run(sc.target, run, sc.seed)
    print(f"target ({'cached' if tres.cached else 'built'}) {time.perf_counter() - t0:.2f} s")
    traj = build_trajectory(sc.sled, tres.truth, stream(sc.seed, "sled.trajectory"))
    align = exact_alignment(sc.sled)
    fn = lidar_pose_fn(traj, align)
    w0, w1 = scan_window(sc.lidar, traj)
    geoms = {m: scene_geometry(tres.scene, m) for m in ("analytic", "mesh")}
    n_frames = 2 if quick else 4
    fp = frame_period_s(sc.lidar.scan)
    # the frames from the middle of the window (target and ground both in view)
    mid = w0 + fp * max(int((w1 - w0) / fp / 2) - n_frames // 2, 0)
    pulses = scan_pulses(sc.lidar.scan, mid, mid + n_frames * fp - 1e-6)
    print(f"window {w0:.2f}..{w1:.2f} s, frame {fp:.3f} s; benchmark on {n_frames} frames from {mid:.2f} s = "
          f"{len(pulses)} pulses (frames_per_batch = {sc.lidar.frames_per_batch}), {repeat} repeats")

    def raw_cast(g, cfg, tt, n):
        """Seconds of the bare Mitsuba cast of the simulator's rays, per coherent flag (rays prepared
        with numpy outside the timer; only lidarsim.beam and the scene bundle are used, so this also
        runs against older lidarsim versions)."""
        import drjit as dr

        from hdtsim.render.variant import mitsuba

        mi = mitsuba()
        layout = beam_layout(cfg.beam.divergence_mrad * 1e-3, n, cfg.beam.truncation)
        per = cfg.frames_per_batch * cfg.scan.samples_per_line * cfg.scan.lines_per_frame
        batches = []
        for lo in range(0, len(tt["t_s"]), per):
            sl = slice(lo, lo + per)
            pose = fn(tt["t_s"][sl])
            d = np.einsum("pij,pnj->pni", pose.rotation.as_matrix(),
                          subray_directions_l(tt["az_rad"][sl], tt["el_rad"][sl], layout)).reshape(-1, 3)
            o = np.repeat(pose.translation_m - g.bundle.origin_mrf_m, n, 0)
            batches.append([np.ascontiguousarray(a[:, i], dtype=np.float32) for a in (o, d) for i in range(3)])

        def trace(rays, coh):
            ray = mi.Ray3f(mi.Point3f(*[mi.Float(a) for a in rays[:3]]), mi.Vector3f(*[mi.Float(a) for a in rays[3:]]))
            pi = g.bundle.scene.ray_intersect_preliminary(ray, coherent=coh)
            dr.eval(pi.t, pi.shape_index, pi.prim_index)
            return pi.t.numpy(), pi.shape_index.numpy(), pi.prim_index.numpy()

        out = {}
        for coh in (False, True):
            trace(batches[0], coh)  # warm (kernel cache)
            s = 0.0
            for rays in batches:
                t1 = time.perf_counter()
                trace(rays, coh)
                s += time.perf_counter() - t1
            out[coh] = s
        return out

    # warm the JITs (numba kernels, Dr.Jit kernels of both modes)
    for g in geoms.values():
        simulate_scan(sc.lidar, g, pulses.take(np.arange(500)), fn, sc.seed)
    try:
        import numba

        print(f"numba: {numba.get_num_threads()} threads, threading layer {numba.threading_layer()}")
    except (ImportError, ValueError):  # older lidarsim: no parallel kernel has run
        pass
    print(f"{'mode':8s} {'N':>3s} {'pulses/s':>10s} {'subrays/s':>11s} {'raw cast/s':>11s} {'ratio':>6s} "
          f"{'[min, max]':>14s}  raw coherent F/T (s)  breakdown of the median run (s)")
    for mode in ("analytic", "mesh"):
        g = geoms[mode]
        for n in (1, 7, 19, 37):
            cfg = sc.lidar.model_copy(update={"beam": sc.lidar.beam.model_copy(update={"n_subrays": n}),
                                              "hemisphere_mode": mode})
            runs = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                rec = simulate_scan(cfg, g, pulses, fn, sc.seed)
                dt = time.perf_counter() - t0
                raw = raw_cast(g, cfg, rec.truth, n)
                runs.append((dt / min(raw.values()), dt, raw, rec.stats))
            runs.sort(key=lambda r: r[0])
            inv, dt, raw, st = runs[len(runs) // 2]
            ns = st["n_subrays"]
            lo_r, hi_r = 1 / runs[-1][0], 1 / runs[0][0]
            print(f"{mode:8s} {n:3d} {len(pulses) / dt:10.0f} {ns / dt:11.0f} {ns / min(raw.values()):11.0f} "
                  f"{1 / inv:6.3f} [{lo_r:5.3f}, {hi_r:5.3f}]  {raw[False]:.3f}/{raw[True]:.3f}"
                  f"  pose {st['pose_s']:.3f} cast {st['cast_s']:.3f} (trace {st['trace_s']:.3f}) "
                  f"waveform {st['waveform_s']:.3f} truth {st['other_s']:.3f}")
    if not quick:
        for _ in range(2):
            t0 = time.perf_counter()
            lr, info = scan_into_run(sc.lidar, run, tres.scene, traj, align, sc.seed)
            dt = time.perf_counter() - t0
            print(f"whole hdt1b LIDAR record, N = {info['subrays_per_pulse']}: {dt:.2f} s (budget 30 s) — "
                  f"{info['pulses']} pulses, {info['subrays']} sub-rays, {info['returns']} returns, "
                  f"{info['frames']} frames, {info['scans_of_target']} scans of the target; timings {info['timings_s']}")
        process_table()


if __name__ == "__main__":
    main()
