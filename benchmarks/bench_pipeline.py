"""Time the detection chain per stage.

With a run directory (an hdt1b run with the LIDAR and digicam stages: `hdtsim run hdt1b --out RUN`),
`process()` runs on its recordings and its own per-stage timings are printed (products/ is rewritten):

    .venv/bin/python benchmarks/bench_pipeline.py RUN

With --parts, the parts of the stage that issue 16 made faster are timed one by one on the run's
recordings, without writing anything (median of --repeat N, wall and CPU seconds, with the load
average): the imports of `hdtsim process` (in a fresh interpreter), reading the recordings and the
digicam frames, the light centroids and LED blobs, the calibration, the digicam attitude (both
passes of the LM), and the hazards + site of every products/points_<name>.parquet. Each part's
result is checked against the run's own products/ (attitude_frames.parquet, maps_<name>.npz,
site_<name>.json): "identical" means bit for bit.

    .venv/bin/python benchmarks/bench_pipeline.py RUN --parts [--repeat 5]

With --warm, process() on a copy of RUN once, then --repeat N (default 2) more times in the same
process: each warm call's wall and CPU seconds with the load average, and each step's median time (the
figures of docs/pipeline.md's third round; it times the checkout it sits in: to time another, copy
this file into that checkout's benchmarks/).

    .venv/bin/python benchmarks/bench_pipeline.py RUN --warm [--repeat 2]

With --threads, the whole process() on a copy of RUN, alternating the serial chain and the default one
(the IMU-side steps ahead of the digicam attitude and the hazard maps on threads where CPUs are idle:
pipeline/parallel.py): median wall and CPU seconds of each, with the load average.

    .venv/bin/python benchmarks/bench_pipeline.py RUN --threads [--repeat 3]

Without one, the chain's pure modules are timed on hdt1b-sized synthetic inputs: 30 s of 400 Hz IMU,
100 Hz LDM over a 760 m track, 300 digicam frames of 30 lights, 70 000 LIDAR samples, a 65 m x 12 m map.

    .venv/bin/python benchmarks/bench_pipeline.py
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hdtsim.core.frames import Pose  # noqa: E402
from hdtsim.pipeline.attitude import estimate_attitudes  # noqa: E402
from hdtsim.pipeline.config import AttitudeConfig, HazardConfig, NavigationConfig  # noqa: E402
from hdtsim.pipeline.hazards import MapFrame, detect_hazards  # noqa: E402
from hdtsim.pipeline.ldm_position import intersect_range_curve, retro_curve  # noqa: E402
from hdtsim.pipeline.motion_correction import motion_correct  # noqa: E402
from hdtsim.pipeline.navigation import navigate  # noqa: E402
from hdtsim.pipeline.site import select_site  # noqa: E402
from hdtsim.pipeline.trajectory import EstimatedTrajectory  # noqa: E402


def timed(label, fn, *a):
    t0 = time.perf_counter()
    out = fn(*a)
    print(f"{label:22s} {time.perf_counter() - t0:8.3f} s")
    return out


def main() -> None:
    import test_pipeline_navigation as tn
    import test_pipeline_truth as tt

    rng = np.random.default_rng(0)
    markers = tt._track(rng)
    curve = retro_curve(markers, markers[3] + [0.05, 1.2, 0.3])
    centre = np.array([1.5, 1.0, 740.0])
    s = rng.uniform(0, 700, 7000)
    p = np.column_stack([np.interp(s, curve.arc_m, curve.vertices_m[:, i]) for i in range(3)])
    timed("ldm position (7000)", intersect_range_curve, curve, centre, np.linalg.norm(p - centre, axis=1))

    lights, T, R_true, px, inside = tt._scene(rng)
    frames = [px[inside]] * 300
    timed("attitude (300 frames)", estimate_attitudes, frames, np.tile(T, (300, 1)), lights, tt.CAM, R_true,
          AttitudeConfig())

    t, dth, dv, T_em = tn.increments(30.0)
    p0, R0 = tn.motion(np.array([t[0] - 1 / 400]))
    navigate(t[:100], dth[:100], dv[:100], Pose(R0[0], p0[0]), np.zeros(3), T_em, NavigationConfig())  # compile
    timed("navigation (12000)", navigate, t, dth, dv, Pose(R0[0], p0[0]), np.zeros(3), T_em, NavigationConfig())

    tk = np.arange(0, 15, 0.01)
    traj = EstimatedTrajectory(tk, np.column_stack([0 * tk, 1.5 + 0 * tk, 60 * tk]),
                               Rotation.from_rotvec(np.outer(np.sin(tk), [0, 0.01, 0])))
    ts = np.sort(rng.uniform(0, 15, 70_000))
    timed("motion correction (70k)", motion_correct, ts, rng.normal(size=(70_000, 3)) * 100, traj, Pose.identity())

    frame = MapFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))
    pts = np.column_stack([rng.uniform(0, 65, 70_000), rng.uniform(0, 12, 70_000), rng.normal(0, 0.05, 70_000)])
    maps = timed("hazards (65 x 12 m)", detect_hazards, pts, frame, (0, 65, 0, 12), HazardConfig())
    timed("site", select_site, maps)


def main_run(root: str) -> None:
    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline.config import PipelineConfig
    from hdtsim.pipeline.process import process

    run = RunDir(root)
    cfg = PipelineConfig.model_validate(run.read_manifest().get("config", {}).get("pipeline") or {})
    t0 = time.perf_counter()
    res = process(run, cfg)
    wall = time.perf_counter() - t0
    for k, v in res.timings_s.items():
        if k != "total":
            print(f"{k:34s} {v:8.3f} s")
    print(f"{'total (stages)':34s} {res.timings_s['total']:8.3f} s   wall {wall:.3f} s")
    for k, why in res.skipped.items():
        print(f"skipped {k}: {why}")
    d = res.summary.get("digicam", {})
    if d:
        print(f"digicam: {d['frames']} frames, LED frame {d['led_frame']}, {d['solved']} solved, "
              f"median rms {d['rms_px_median']:.3f} px")
    for k, v in res.summary.items():
        if k.startswith("hazards."):
            print(f"{k}: {v}")


def _clock(fn, repeat: int):
    """(result, median wall s, median CPU s) of `repeat` calls of fn()."""
    walls, cpus = [], []
    out = None
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return out, float(np.median(walls)), float(np.median(cpus))


def _import_seconds() -> tuple[float, float]:
    """Wall and CPU seconds of `import hdtsim.pipeline.process` (+ its chain) in a fresh interpreter."""
    import json
    import os
    import subprocess

    code = ("import time; w=time.perf_counter(); c=time.process_time(); import hdtsim.pipeline.process; "
            "import json; print(json.dumps([time.perf_counter()-w, time.process_time()-c]))")
    import hdtsim

    env = dict(os.environ, PYTHONPATH=str(Path(hdtsim.__file__).resolve().parents[1]))  # the code being timed
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return tuple(json.loads(out.stdout.strip().splitlines()[-1]))


def main_parts(root: str, repeat: int) -> None:
    import json
    import os

    import pyarrow.parquet as pq

    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline import chain
    from hdtsim.pipeline import io as pio
    from hdtsim.pipeline import process as proc
    from hdtsim.pipeline.config import PipelineConfig

    run = RunDir(root)
    cfg = PipelineConfig.model_validate(run.read_manifest().get("config", {}).get("pipeline") or {})
    print(f"run {root}; {os.cpu_count()} cores; load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}; "
          f"median of {repeat}")
    rows = []

    def part(name, fn, check=None):
        out, wall, cpu = _clock(fn, repeat)
        rows.append((name, wall, cpu, "" if check is None else check(out)))
        print(f"  {name:34s} {wall:7.3f} s wall {cpu:7.3f} s CPU  {rows[-1][3]}", flush=True)
        return out

    iw, ic = _import_seconds()
    rows.append(("imports (fresh interpreter)", iw, ic, ""))
    print(f"  {'imports (fresh interpreter)':34s} {iw:7.3f} s wall {ic:7.3f} s CPU", flush=True)
    job = proc._Job(run, cfg, proc.ProcessResult(), lambda msg: None)
    rec = part("read recordings", lambda: proc._read_recordings(job))
    tp = proc._truth_position(job, rec)
    table, meta = pio.read_digicam_frames(run)
    files = [run.sensors / "digicam" / str(f) for f in table["file"]]
    images = part(f"read {len(files)} digicam frames", lambda: [pio.read_image(f) for f in files])
    cents, blobs = part("centroids + LED blobs", lambda: chain.frame_centroids(images, cfg))
    views = part("read calibration views", lambda: (pio.read_calibration_views(run), pio.read_calibration_board_poses(run)))
    (names, imgs, board), board_survey = views
    if cfg.calibration.camera_pose != "calibration":
        board_survey = None
    cal = part("calibration", lambda: chain.calibrate_camera(names, imgs, board, board_survey, cfg))
    T_bench_cam, _ = chain.camera_pose(cal, rec.alignment.poses["digicam"], cfg)
    ref_att = run.products / "attitude_frames.parquet"

    def same_attitude(digi):
        if not ref_att.exists():
            return ""
        t = pq.read_table(ref_att)
        cols = digi.columns()
        same = all(np.asarray(cols[k]).tobytes() == t.column(k).to_numpy().tobytes()
                   for k in ("t_s", "qx", "qy", "qz", "qw", "rms_px", "nfev", "loops"))
        return "identical to products/attitude_frames.parquet" if same else "DIFFERS from products/attitude_frames.parquet"

    part("digicam attitude (LM, 2 passes)", lambda: chain.digicam_attitude(
        table["frame_index"], cents, blobs, float(rec.timing["led_activation_t_s"]), chain.frame_rate(cfg.digicam, meta),
        tp, chain.light_positions(rec.survey), cal.camera(), T_bench_cam, rec.alignment.poses["retro"],
        rec.sled_survey.T_mrf_bench.rotation, cfg), same_attitude)
    frame, extent = chain.map_frame(rec.survey, rec.sled_survey, cfg.hazards)
    map_jobs = []
    for name in cfg.motion_correct:
        path = run.products / f"points_{name}.parquet"
        if not path.exists():
            continue
        t = pq.read_table(path)
        pts = np.column_stack([t.column(k).to_numpy() for k in ("x_mrf_m", "y_mrf_m", "z_mrf_m")])
        pts = pts[np.all(np.isfinite(pts), axis=1)]

        def same_maps(out, name=name):
            maps, site = out
            ref = run.products / f"maps_{name}.npz"
            if not ref.exists():
                return ""
            with np.load(ref) as z:
                same = all(np.asarray(v).tobytes() == z[k].tobytes() for k, v in maps.arrays().items())
            ref_site = run.products / f"site_{name}.json"
            if ref_site.exists():
                same &= json.loads(ref_site.read_text()) == json.loads(json.dumps({"trajectory": name, **site.to_json()}))
            return "identical to the run's maps and site" if same else "DIFFERS from the run's maps or site"

        part(f"hazards + site ({name})", lambda: chain.hazards_and_site(pts, frame, extent, cfg), same_maps)
        map_jobs.append(lambda pts=pts: chain.hazards_and_site(pts, frame, extent, cfg))
    if len(map_jobs) > 1:  # as process() runs them: on the threads pipeline/parallel.py allows now
        from hdtsim.pipeline.parallel import run_jobs, thread_workers

        n = thread_workers(len(map_jobs))
        part(f"hazards + site, {len(map_jobs)} maps, {n} thread(s)", lambda: [o.get() for o in run_jobs(map_jobs, n)])
    print(f"  {'sum of the parts':34s} {sum(r[1] for r in rows):7.3f} s wall {sum(r[2] for r in rows):7.3f} s CPU")


def main_warm(root: str, repeat: int) -> None:
    """process() 1 + `repeat` times on a copy of RUN in this process; the warm calls' wall and CPU
    seconds (all threads), the load average before each, and the median of each step's timing."""
    import json
    import os
    import shutil
    import tempfile

    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline.config import PipelineConfig
    from hdtsim.pipeline.process import process

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        run = RunDir(shutil.copytree(root, Path(tmp) / "run"))
        cfg = PipelineConfig.model_validate(run.read_manifest().get("config", {}).get("pipeline") or {})
        for i in range(1 + repeat):
            load = os.getloadavg()[0]
            w0, c0 = time.perf_counter(), time.process_time()
            res = process(run, cfg)
            if i:
                rows.append({"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0, "load": load,
                             "timings_s": res.timings_s})
    for r in rows:
        print(f"  warm call: wall {r['wall_s']:6.2f} s  CPU {r['cpu_s']:6.2f} s  load {r['load']:.1f}")
    steps: dict[str, list[float]] = {}
    for r in rows:
        for k, v in r["timings_s"].items():
            steps.setdefault(k.split(".")[0], [0.0] * len(rows))[rows.index(r)] += v
    print("  median per step (s):", json.dumps({k: round(float(np.median(v)), 3) for k, v in steps.items()}))


def main_threads(root: str, repeat: int) -> None:
    """The whole process() on a copy of RUN, alternating serial (pipeline/parallel.py's thread count
    forced to 1) and as it runs by default (threads where CPUs are idle); the median wall and CPU
    seconds (all threads) of each after one warm-up call, with the load average."""
    import os
    import shutil
    import tempfile

    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline import process as proc
    from hdtsim.pipeline.config import PipelineConfig

    auto = proc.thread_workers
    chosen: list[int] = []

    def counted(n):  # the default, recording the thread count it gave (per process() call)
        chosen.append(auto(n))
        return chosen[-1]

    with tempfile.TemporaryDirectory() as tmp:
        run = RunDir(shutil.copytree(root, Path(tmp) / "run"))
        cfg = PipelineConfig.model_validate(run.read_manifest().get("config", {}).get("pipeline") or {})
        proc.process(run, cfg)  # warm-up
        out: dict[str, list[tuple[float, float, float]]] = {"serial": [], "threads": []}
        for _ in range(repeat):
            for mode in out:
                proc.thread_workers = (lambda n: 1) if mode == "serial" else counted
                load = os.getloadavg()[0]
                w0, c0 = time.perf_counter(), time.process_time()
                proc.process(run, cfg)
                out[mode].append((time.perf_counter() - w0, time.process_time() - c0, load))
        proc.thread_workers = auto
    print(f"process() on {root}; {os.cpu_count()} cores; {repeat} alternating pairs; threads chosen by the "
          f"default: {chosen}")
    for mode, rows in out.items():
        w, c, ld = (np.array(v) for v in zip(*rows))
        print(f"  {mode:8s} wall {np.median(w):6.2f} s (min {w.min():.2f})  CPU {np.median(c):6.2f} s (min {c.min():.2f})"
              f"  load {ld.min():.1f}-{ld.max():.1f}")


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[2] == "--warm":
        main_warm(sys.argv[1], int(sys.argv[4]) if len(sys.argv) > 4 and sys.argv[3] == "--repeat" else 2)
    elif len(sys.argv) > 2 and sys.argv[2] == "--threads":
        main_threads(sys.argv[1], int(sys.argv[4]) if len(sys.argv) > 4 and sys.argv[3] == "--repeat" else 3)
    elif len(sys.argv) > 2 and sys.argv[2] == "--parts":
        main_parts(sys.argv[1], int(sys.argv[4]) if len(sys.argv) > 4 and sys.argv[3] == "--repeat" else 3)
    elif len(sys.argv) > 1:
        main_run(sys.argv[1])
    else:
        main()
