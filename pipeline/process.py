"""The whole detection chain on one run directory (paper: "POST-TEST DATA PROCESSING", Figure 6):

  truth position (LDM range sphere ∩ retro-reflector curve, 100 Hz)
  -> camera calibration (chessboard views)
  -> truth attitude (digicam: LED frame and timing, centroids, correspondence + LM, 30 Hz)
  -> TRUTH-TRUTH  = LDM position + digicam attitude
  -> flight       = IMU alone (strapdown + ESKF), initialised from the sled survey at rest
  -> FLIGHT-TRUTH = LDM position + IMU attitude
  -> lidar_aided  = IMU + LIDAR (scan-to-map registration per frame), lidar_trn = IMU + LIDAR onto the
                    surveyed target model (pipeline/lidar_nav.py)
  -> motion correction of sensors/lidar.parquet with each trajectory in `motion_correct`
  -> hazards (elevation, slope, roughness, cost, safety) and the safe site per trajectory

This module only moves data: it reads RUN/sensors/ (survey.csv, sled_survey.json, alignment.json,
timing.json, imu/ldm/lidar parquet, digicam/) through pipeline.io, never RUN/truth/, hands the arrays
and records to the chain's steps (pipeline/chain.py, which computes everything and does no I/O),
writes each product to RUN/products/ as soon as it exists, times every step and records what was
skipped. Every trajectory product describes the optical bench frame B: (R_mrf_bench, t_mrf_bench),
so it compares directly with truth/trajectory.parquet.

Where CPUs are idle (pipeline/parallel.py), the IMU-side steps (flight, lidar_aided, lidar_trn and
their reads) run on a thread beside the digicam attitude, and the hazard maps of the trajectories on
threads; each step's result or error is taken where the serial order takes it, so the products, the
order they are written in and process.json are the same (docs/pipeline.md, "Speed (issue 16)").

A missing input skips what depends on it (recorded, with the reason, in the returned result and in
products/process.json); nothing is invented. An input that is there but cannot be read (truncated,
corrupt, of the wrong form) stops the chain with an InputError naming the file and the stage that
writes it: a damaged recording is not silently treated as an absent one.
"""
from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from hdtsim.core.frames import Pose
from hdtsim.core.rundir import RunDir, RunDirError, producer_of
from hdtsim.core.trajectory import EstimatedTrajectory
from hdtsim.pipeline import chain
from hdtsim.pipeline import io as pio
from hdtsim.pipeline.calibration import Calibration
from hdtsim.pipeline.chain import DigicamAttitude, Recordings, TruthPosition
from hdtsim.pipeline.config import PipelineConfig
from hdtsim.pipeline.parallel import Outcome, run_jobs, thread_workers, timed
from hdtsim.pipeline.plugins import is_builtin


# what process() reads (relative to the run): the inputs a manifest records for the stage
INPUTS: tuple[str, ...] = (
    "sensors/survey.csv", "sensors/sled_survey.json", "sensors/alignment.json", "sensors/timing.json",
    "sensors/ldm.parquet", "sensors/imu.parquet", "sensors/lidar.parquet", "sensors/digicam/frames.parquet",
    "sensors/digicam/*.png", "sensors/digicam/calibration/*.png", "sensors/digicam/calibration/board.json",
    "sensors/digicam/calibration/views.json",
)
# an input that cannot be read: the reader's error, reported with the file and its producer
_READ_ERRORS = (ValueError, KeyError, TypeError, IndexError, AttributeError, OSError, EOFError, RecursionError)


class InputError(RunDirError):
    """An input of the chain is present but cannot be read (the message names the file and the stage
    that writes it)."""


@dataclass
class ProcessResult:
    trajectories: dict[str, EstimatedTrajectory] = field(default_factory=dict)
    calibration: Calibration | None = None
    products: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"products": list(self.products), "skipped": dict(self.skipped),
                "timings_s": dict(self.timings_s), "summary": self.summary}


class _Timer:
    def __init__(self, out: dict[str, float], name: str):
        self.out, self.name = out, name

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.out[self.name] = self.out.get(self.name, 0.0) + time.perf_counter() - self.t0
        return False


@dataclass
class _Job:
    """One call of process(): the run, the config, the result being filled and the progress callback."""

    run: RunDir
    cfg: PipelineConfig
    res: ProcessResult
    say: Callable[[str], None]
    lidar: dict[str, Any] | None = None  # sensors/lidar.parquet once read (LIDAR navigation, motion correction)
    ahead: Future | None = None  # the IMU-side filters computing on a thread meanwhile (_start_nav_ahead)
    pre: dict[str, Outcome] = field(default_factory=dict)  # what they computed, by step (_ahead)
    threads: int | None = None  # thread_workers' answer, measured once per call (_thread_count)

    def timer(self, name: str) -> _Timer:
        return _Timer(self.res.timings_s, name)

    def wrote(self, path) -> None:
        self.res.products.append(str(self.run.public(path)))

    def missing(self, rel: str) -> str:
        """Why an input is absent, for `skipped`."""
        return f"no {rel} (the {producer_of(rel)} stage has not run, or the file was removed)"

    def read(self, rel: str, reader: Callable[[], Any]) -> Any:
        """`reader()` of the input `rel`; None when the file is absent; InputError when it is damaged."""
        path = self.run.root / rel
        if not path.exists():
            return None
        try:
            return reader()
        except _READ_ERRORS as exc:
            raise _damaged(self.run, rel, exc) from None


def _thread_count(job: _Job, n_jobs: int) -> int:
    """Threads for `n_jobs` independent steps: pipeline.parallel.thread_workers, asked once per
    process() call (its idle-CPU measurement sleeps 50 ms) for the most any step here uses (4)."""
    if job.threads is None:
        job.threads = thread_workers(4)
    n = min(job.threads, n_jobs)
    return n if n >= 2 else 1


def _ahead(job: _Job, key: str, fn: Callable[[], Any], timer: str | None = None) -> Any:
    """fn(), or the value the thread of _start_nav_ahead computed for step `key` (its exception raised
    here, where fn would have raised it); `timer`: the timing the step's own seconds go to."""
    if job.ahead is not None:  # the first step that needs the filters waits for them
        job.pre, job.ahead = job.ahead.result().get(), None
    out = job.pre.pop(key, None)
    if out is None:
        if timer is None:
            return fn()
        with job.timer(timer):
            return fn()
    if timer is not None:
        job.res.timings_s[timer] = job.res.timings_s.get(timer, 0.0) + out.seconds
    return out.get()


def _damaged(run: RunDir, rel: str, exc: BaseException) -> InputError:
    shown = str(run.public(run.root / rel))
    why = str(exc).replace(str(run.root), str(run.public(run.root))) or type(exc).__name__
    why = why.removeprefix(shown).lstrip(": ") or type(exc).__name__
    return InputError(f"{shown}: cannot be read ({why.splitlines()[0][:300]}); it is written by stage "
                      f"{producer_of(rel)}: rerun that stage into the run")


def _step_counter(progress: Callable[[str], None] | None, ticks: Callable[[int, int], None] | None,
                  total: int) -> Callable[[str], None]:
    """`say` for a _Job: the message to `progress`, and one step of `total` to `ticks` (done, total)."""
    done = [0]

    def say(msg: str) -> None:
        if progress is not None:
            progress(msg)
        if ticks is not None:
            ticks(min(done[0], total), total)  # the step named by msg starts: the ones before are done
            done[0] += 1
    return say


def process(run: RunDir | str, cfg: PipelineConfig = PipelineConfig(), progress=None,
            ticks: Callable[[int, int], None] | None = None) -> ProcessResult:
    """Run the chain on a run directory's recordings; write products/; return what ran, what was
    skipped and why, and the per-stage timings (seconds). `progress(message)` names each step as it
    starts; `ticks(steps_done, steps_total)` counts them (a progress bar's hook)."""
    run = run if isinstance(run, RunDir) else RunDir(run)
    n_steps = 5 + sum(1 for n in cfg.motion_correct if n != "exact")  # the job.say() calls below
    job = _Job(run, cfg, ProcessResult(), _step_counter(progress, ticks, n_steps))
    run.products.mkdir(parents=True, exist_ok=True)
    with job.timer("read_inputs"):
        rec = _read_recordings(job)
    tp = _truth_position(job, rec)
    pool: list[ThreadPoolExecutor] = []
    try:
        digi = _truth_attitude(job, rec, tp, pool)
        job.say("trajectories")
        _trajectories(job, rec, tp, digi)
    finally:
        for p in pool:  # on an error before the filters were needed: let them finish, discard them
            p.shutdown(wait=True)
        job.ahead = None
    _points_maps_sites(job, rec)
    res = job.res
    res.timings_s["total"] = float(sum(v for k, v in res.timings_s.items() if k != "total"))
    res.products.append(str(run.public(run.products / "process.json")))
    pio.write_product_json(run, "process.json", res.to_json())
    if ticks is not None:
        ticks(n_steps, n_steps)
    return res


_SURVEY, _SLED, _ALIGN, _TIMING, _LDM, _IMU = (
    "sensors/survey.csv", "sensors/sled_survey.json", "sensors/alignment.json", "sensors/timing.json",
    "sensors/ldm.parquet", "sensors/imu.parquet")


def _read_recordings(job: _Job) -> Recordings:
    """Every recording the chain needs up front; an absent one is None (what needs it is skipped)."""
    run = job.run
    ldm = job.read(_LDM, lambda: pio.read_ldm(run))
    return Recordings(job.read(_SURVEY, lambda: pio.read_survey(run)),
                      job.read(_SLED, lambda: pio.read_run_sled_survey(run)),
                      job.read(_ALIGN, lambda: pio.read_measured_alignment(run)),
                      job.read(_TIMING, lambda: pio.read_run_timing(run)),
                      None if ldm is None else ldm[0], None if ldm is None else ldm[1])


def _lacking(job: _Job, rec: Recordings, *names: str) -> str | None:
    """The reason a step cannot run when one of the recordings it needs is absent (else None)."""
    have = {_SURVEY: rec.survey, _SLED: rec.sled_survey, _ALIGN: rec.alignment, _TIMING: rec.timing,
            _LDM: rec.t_ldm}
    for rel in names:
        if have.get(rel) is None:
            return job.missing(rel)
    return None


def _truth_position(job: _Job, rec: Recordings) -> TruthPosition | None:
    why = _lacking(job, rec, _SURVEY, _SLED, _LDM)
    if why is not None:
        job.res.skipped["truth_position"] = why
        for name in ("truth_truth", "flight_truth"):
            job.res.skipped[name] = "no truth position: " + why
        return None
    track = chain.track_survey(rec.survey, rec.sled_survey)
    job.say("truth position (LDM)")
    with job.timer("truth_position"):
        tp = chain.truth_position(rec.t_ldm, rec.range_ldm_m, track.markers_m, track.ldm_centre_m, rec.sled_survey,
                                  job.cfg)
    job.res.summary["ldm"] = chain.ldm_summary(tp, len(rec.t_ldm), track.resurveyed)
    return tp


# ------------------------------------------------------------------------------------- calibration, attitude
def _skip_truth_attitude(job: _Job, truth_attitude: str, cause: str, calibration: str | None = None) -> None:
    """Record why there is no digicam attitude (and so no TRUTH-TRUTH), and no calibration where given."""
    if calibration is not None:
        job.res.skipped["calibration"] = calibration
    job.res.skipped["truth_attitude"] = truth_attitude
    job.res.skipped["truth_truth"] = "no digicam attitude: " + cause


def _truth_attitude(job: _Job, rec: Recordings, tp: TruthPosition | None,
                    pool: list[ThreadPoolExecutor]) -> DigicamAttitude | None:
    """Calibration and the digicam attitude, or None with the reasons recorded (the IMU-side filters
    computing meanwhile on a thread of `pool` where a CPU is idle, _start_nav_ahead)."""
    if "truth_truth" not in job.cfg.trajectories:
        job.res.skipped["truth_truth"] = "not in pipeline.trajectories"
        return None
    if not pio.digicam_frames_available(job.run):
        why = "no sensors/digicam/ (the digicam stage has not run)"
        _skip_truth_attitude(job, why, why, calibration=why)
        return None
    why = _lacking(job, rec, _ALIGN, _TIMING)
    if why is None and tp is None:
        why = "no truth position: " + job.res.skipped.get("truth_position", "not computed")
    if why is not None:
        _skip_truth_attitude(job, why, why)
        return None
    if not isinstance(rec.timing.get("led_activation_t_s"), (int, float)):
        raise _damaged(job.run, _TIMING, ValueError("no led_activation_t_s"))
    T_bench_cam = _calibration(job, rec)
    if job.res.calibration is None:
        return None
    _start_nav_ahead(job, rec, pool)
    return _digicam(job, rec, tp, T_bench_cam)


def _calibration(job: _Job, rec: Recordings) -> Pose:
    """Calibrate the camera (sets job.res.calibration, writes calibration.json); returns the camera's
    bench pose for the attitude stage."""
    run, cfg = job.run, job.cfg
    T_bench_cam = rec.alignment.poses["digicam"]
    job.say("camera calibration")
    try:
        with job.timer("calibration"):
            names, views, board = pio.read_calibration_views(run)
            board_survey = pio.read_calibration_board_poses(run) if cfg.calibration.camera_pose == "calibration" else None
            job.res.calibration = chain.calibrate_camera(names, views, board, board_survey, cfg)
        T_bench_cam, doc = chain.camera_pose(job.res.calibration, rec.alignment.poses["digicam"], cfg)
        job.res.summary["calibration"] = chain.calibration_summary(doc)
        for path in pio.write_calibration(run, doc):
            job.wrote(path)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        _skip_truth_attitude(job, "no camera calibration: " + str(exc), str(exc), calibration=str(exc))
    return T_bench_cam


def _digicam(job: _Job, rec: Recordings, tp: TruthPosition, T_bench_cam: Pose) -> DigicamAttitude | None:
    """Centroids of every frame, then the attitude per frame; writes attitude_frames.parquet."""
    run, cfg, res = job.run, job.cfg, job.res
    job.say("truth attitude (digicam)")
    with job.timer("centroids"):
        table, meta = job.read("sensors/digicam/frames.parquet", lambda: pio.read_digicam_frames(run))
        fps = chain.frame_rate(cfg.digicam, meta)
        absent = _absent_frames(run, table["file"])
        if absent:
            why = job.missing(absent)
            _skip_truth_attitude(job, why, why)
            return None
        cents, blobs = chain.frame_centroids(_frames(job, table["file"]), cfg)
    if not np.isfinite(fps) or fps <= 0:
        why = "no frame rate (pipeline.digicam.fps_hz or frames.parquet nominal_fps_hz)"
        _skip_truth_attitude(job, why, why)
        return None
    camera = res.calibration.camera()
    with job.timer("truth_attitude"):
        digi = chain.digicam_attitude(table["frame_index"], cents, blobs, float(rec.timing["led_activation_t_s"]), fps,
                                      tp, chain.light_positions(rec.survey), camera, T_bench_cam,
                                      rec.alignment.poses["retro"], rec.sled_survey.T_mrf_bench.rotation, cfg)
    job.wrote(pio.write_attitude_frames(run, digi.columns(), digi.metadata()))
    res.summary["digicam"] = chain.digicam_summary(digi)
    blocker = chain.truth_truth_blocker(digi)
    if blocker is not None:
        res.skipped["truth_truth"] = blocker
    return digi


def _frame_rel(name: Any) -> str:
    return f"sensors/digicam/{name}"


def _absent_frames(run: RunDir, files) -> str | None:
    """The first frame listed in frames.parquet that is not on disk (relative path), else None."""
    for f in files:
        if not (run.root / _frame_rel(f)).is_file():
            return _frame_rel(f)
    return None


def _frames(job: _Job, files):
    """The digicam images in order; a frame that cannot be decoded is an InputError naming it."""
    for f in files:
        rel = _frame_rel(f)
        yield job.read(rel, lambda rel=rel: pio.read_image(job.run.root / rel))


# ------------------------------------------------------------------------------------- trajectories
def _trajectories(job: _Job, rec: Recordings, tp: TruthPosition | None, digi: DigicamAttitude | None) -> None:
    """TRUTH-TRUTH, flight and FLIGHT-TRUTH; writes traj_<name>.parquet for each one computed."""
    cfg, res = job.cfg, job.res
    why = _lacking(job, rec, _ALIGN, _SLED)
    if why is not None:
        for name in cfg.trajectories:
            res.skipped.setdefault(name, why)
        return
    T_bench_retro = rec.alignment.poses["retro"]
    if digi is not None and "truth_truth" not in res.skipped:
        with job.timer("truth_truth"):
            try:
                res.trajectories["truth_truth"] = chain.truth_truth(tp, digi, T_bench_retro, cfg)
            except ValueError as exc:
                res.skipped["truth_truth"] = str(exc)
    # sensors/imu.parquet is read once, for the IMU-alone and the LIDAR-aided filters
    wanted = [n for n in ("flight", "flight_truth", *_LIDAR_NAV) if n in cfg.trajectories]
    imu = _ahead(job, "imu", lambda: job.read(_IMU, lambda: pio.read_imu(job.run))) if wanted else None
    if "flight" in cfg.trajectories or "flight_truth" in cfg.trajectories:
        _flight(job, rec, tp, imu)
    for name in _LIDAR_NAV:
        if name in cfg.trajectories:
            _lidar_nav(job, rec, name, imu)
    with job.timer("write_trajectories"):
        for name, traj in res.trajectories.items():
            job.wrote(pio.write_trajectory(job.run, traj, name))
            job.wrote(pio.write_trajectory_tum(job.run, traj, name))


def _flight(job: _Job, rec: Recordings, tp: TruthPosition | None, imu) -> None:
    """flight (IMU alone) and FLIGHT-TRUTH (its attitude with the LDM position); `imu`: sensors/imu.parquet
    as read (None: absent)."""
    cfg, res = job.cfg, job.res
    T_bench_retro = rec.alignment.poses["retro"]
    if imu is None:
        for name in ("flight", "flight_truth"):
            if name in cfg.trajectories:
                res.skipped[name] = job.missing(_IMU)
        return
    job.say("flight (IMU navigation)")
    t_imu, dth, dv = imu
    nav, nav_traj = _ahead(job, "flight", lambda: chain.flight(t_imu, dth, dv, rec.sled_survey, rec.alignment, cfg),
                           "flight")
    res.summary["navigation"] = chain.navigation_summary(nav, len(t_imu))
    if "flight" in cfg.trajectories:
        res.trajectories["flight"] = nav_traj
    if "flight_truth" in cfg.trajectories and tp is not None:
        with job.timer("flight_truth"):
            try:
                res.trajectories["flight_truth"] = chain.position_attitude_trajectory(
                    tp, nav_traj.t, nav_traj.rotation, T_bench_retro.translation_m, "flight_truth", cfg)
            except ValueError as exc:
                res.skipped["flight_truth"] = str(exc)


_LIDAR_NAV = ("lidar_aided", "lidar_trn")


def _read_lidar(job: _Job) -> dict[str, Any] | None:
    if job.lidar is None and pio.lidar_available(job.run):
        job.lidar = job.read("sensors/lidar.parquet", lambda: pio.read_lidar(job.run))
    return job.lidar


def _start_nav_ahead(job: _Job, rec: Recordings, pool: list[ThreadPoolExecutor]) -> None:
    """Where a CPU is idle (pipeline/parallel.py) and the navigation is the built-in one: compute the
    IMU-side steps of _trajectories (read sensors/imu.parquet, flight, read sensors/lidar.parquet,
    lidar_aided, lidar_trn: none of them needs the digicam) on a thread while this one solves the
    digicam attitude. Each step's value or exception is kept (parallel.Outcome) and handed over where
    _trajectories takes it (_ahead), in the same order, with the same skips, errors and products; the
    steps are pure (reads and arrays), so their results are the ones computed here."""
    cfg = job.cfg
    wanted = [n for n in ("flight", "flight_truth", *_LIDAR_NAV) if n in cfg.trajectories]
    if (not wanted or _lacking(job, rec, _ALIGN, _SLED) is not None or not is_builtin("navigation", cfg.navigation.impl)
            or _thread_count(job, 2) < 2):
        return
    pool.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix="hdtsim-nav"))
    job.ahead = pool[0].submit(timed, lambda: _nav_steps(job, rec, wanted))


def _nav_steps(job: _Job, rec: Recordings, wanted: list[str]) -> dict[str, Outcome]:
    """The IMU-side steps of _trajectories in its order, each an Outcome; stops at the first that
    _trajectories could not get past (an unreadable input, an error that is not a skip)."""
    cfg, run = job.cfg, job.run
    out: dict[str, Outcome] = {}
    imu = out["imu"] = timed(lambda: job.read(_IMU, lambda: pio.read_imu(run)))
    if imu.error is not None or imu.value is None:
        return out
    if "flight" in cfg.trajectories or "flight_truth" in cfg.trajectories:
        t_imu, dth, dv = imu.value
        fl = out["flight"] = timed(lambda: chain.flight(t_imu, dth, dv, rec.sled_survey, rec.alignment, cfg))
        if fl.error is not None:
            return out
    names = [n for n in _LIDAR_NAV if n in wanted]
    if not names:
        return out
    lid = out["read_lidar"] = timed(lambda: job.read("sensors/lidar.parquet", lambda: pio.read_lidar(run))
                                    if pio.lidar_available(run) else None)
    if lid.error is not None or lid.value is None:
        return out
    for name in names:
        if name == "lidar_trn" and _lacking(job, rec, _SURVEY) is not None:
            continue
        nav = out[name] = timed(lambda name=name: chain.lidar_navigation(
            name, *imu.value, lid.value, rec.survey, rec.sled_survey, rec.alignment, cfg))
        if nav.error is not None and not isinstance(nav.error, ValueError):
            return out
    return out


def _lidar_nav(job: _Job, rec: Recordings, name: str, imu) -> None:
    """lidar_aided / lidar_trn: the IMU filter updated by the LIDAR frames; writes registration_<name>.parquet
    (`imu`: sensors/imu.parquet as read, None: absent)."""
    cfg, res = job.cfg, job.res
    why = job.missing(_IMU) if imu is None else None
    lidar = _ahead(job, "read_lidar", lambda: _read_lidar(job), "read_lidar") if why is None else None
    if job.lidar is None:
        job.lidar = lidar
    if why is None and lidar is None:
        why = "no sensors/lidar.parquet (the scan stage has not run)"
    if why is None and name == "lidar_trn":
        why = _lacking(job, rec, _SURVEY)
    if why is not None:
        res.skipped[name] = why
        return
    job.say(f"{name} (IMU + LIDAR navigation)")
    try:
        out, traj = _ahead(job, name, lambda: chain.lidar_navigation(name, *imu, lidar, rec.survey, rec.sled_survey,
                                                                     rec.alignment, cfg), name)
    except ValueError as exc:
        res.skipped[name] = str(exc)
        return
    res.trajectories[name] = traj
    res.summary[name] = out.summary()
    job.wrote(pio.write_registration(job.run, name, out.table()))


# ------------------------------------------------------------------------------------- points, maps, site
def _points_maps_sites(job: _Job, rec: Recordings) -> None:
    """For each trajectory in `motion_correct`: the corrected LIDAR returns, the hazard maps, the site."""
    cfg, res = job.cfg, job.res
    if not cfg.motion_correct:
        return
    if not pio.lidar_available(job.run):
        for name in cfg.motion_correct:
            res.skipped[f"points_{name}"] = "no sensors/lidar.parquet (the scan stage has not run)"
        return
    why = _lacking(job, rec, _SURVEY, _SLED, _ALIGN)
    if why is not None:
        for name in cfg.motion_correct:
            res.skipped[f"points_{name}"] = why
        return
    with job.timer("read_lidar"):
        lidar = _read_lidar(job)
    try:
        frame, extent = chain.map_frame(rec.survey, rec.sled_survey, cfg.hazards)
    except ValueError as exc:  # e.g. a target without boards: no surveyed plane to map on
        for name in cfg.motion_correct:
            res.skipped[f"points_{name}"] = f"no map frame: {exc} (sensors/survey.csv, pipeline.hazards.plane_kinds)"
        return
    res.summary["map"] = chain.map_summary(frame, extent, len(lidar["t_s"]))
    # the corrected returns of every trajectory, then their hazard maps and sites (independent of one
    # another: on threads where CPUs are idle, pipeline/parallel.py), then the products in the order the
    # one-by-one loop wrote them (the same files, products list, skipped and summary entries)
    corrected: list[tuple[str, np.ndarray, float]] = []
    for name in cfg.motion_correct:
        if name == "exact":
            res.skipped["points_exact"] = "the exact trajectory is the simulator's truth: the pipeline does not read truth/"
            continue
        traj = res.trajectories.get(name)
        if traj is None:
            res.skipped[f"points_{name}"] = f"no {name} trajectory ({res.skipped.get(name, 'not computed')})"
            continue
        job.say(f"motion correction + hazards ({name})")
        t0 = time.perf_counter()
        pts = chain.correct_points(lidar["t_s"], lidar["points_l_m"], traj, rec.alignment.poses["lidar"], cfg)
        corrected.append((name, pts, time.perf_counter() - t0))
    oks = [np.all(np.isfinite(pts), axis=1) for _, pts, _ in corrected]
    jobs = [lambda pts=pts, ok=ok: chain.hazards_and_site(pts[ok], frame, extent, cfg)
            for (_, pts, _), ok in zip(corrected, oks)]
    threads = (_thread_count(job, len(jobs)) if is_builtin("hazards", cfg.hazards.impl)
               and is_builtin("site", cfg.site.impl) else 1)  # a user's plug-in runs here, one at a time
    outcomes = run_jobs(jobs, threads)
    for (name, pts, t_mc), ok, out in zip(corrected, oks, outcomes):
        res.timings_s[f"motion_correction.{name}"] = res.timings_s.get(f"motion_correction.{name}", 0.0) + t_mc
        with job.timer(f"write_points.{name}"):
            job.wrote(pio.write_points(job.run, name, lidar["pulse"], lidar["t_s"], lidar["frame"], pts))
        res.timings_s[f"hazards.{name}"] = res.timings_s.get(f"hazards.{name}", 0.0) + out.seconds
        maps, site = out.get()
        job.wrote(pio.write_maps(job.run, name, maps))
        job.wrote(pio.write_site(job.run, name, site))
        res.summary[f"hazards.{name}"] = chain.hazard_summary(int(ok.sum()), maps, site)
