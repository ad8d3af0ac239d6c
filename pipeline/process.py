"""The whole detection chain on one run directory (paper: "POST-TEST DATA PROCESSING", Figure 6):

  truth position (LDM range sphere ∩ retro-reflector curve, 100 Hz)
  -> camera calibration (chessboard views)
  -> truth attitude (digicam: LED frame and timing, centroids, correspondence + LM, 30 Hz)
  -> TRUTH-TRUTH  = LDM position + digicam attitude
  -> flight       = IMU alone (strapdown + ESKF), initialised from the sled survey at rest
  -> FLIGHT-TRUTH = LDM position + IMU attitude
  -> motion correction of sensors/lidar.parquet with each trajectory in `motion_correct`
  -> hazards (elevation, slope, roughness, cost, safety) and the safe site per trajectory

It reads only RUN/sensors/ (survey.csv, sled_survey.json, alignment.json, timing.json, imu/ldm/lidar
parquet, digicam/) through pipeline.io, never RUN/truth/. Each stage is called through the plug-in
registry with its config section. Every trajectory product describes the optical bench frame B:
(R_mrf_bench, t_mrf_bench), so it compares directly with truth/trajectory.parquet; a sensor's pose is
T_mrf_bench ∘ T_bench_sensor with the measured alignment.

A missing input skips what depends on it (recorded, with the reason, in the returned dict and in
products/process.json); nothing is invented.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.core.rundir import RunDir
from hdtsim.pipeline import io as pio
from hdtsim.pipeline.calibration import Calibration, calibrate
from hdtsim.pipeline.chain import hazards_and_site, map_extent
from hdtsim.pipeline.config import PipelineConfig
from hdtsim.pipeline.digicam import (Blob, camera_positions, detect_led, drop_led_centroids, frame_times,
                              interpolate_fixes, led_blob)
from hdtsim.pipeline.hazards import MapFrame
from hdtsim.pipeline.ldm_position import LdmFix, intersect_range_curve, retro_curve, track_attitude_at_arc
from hdtsim.pipeline.plugins import call_stage
from hdtsim.pipeline.trajectory import EstimatedTrajectory, combine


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


# ------------------------------------------------------------------------------------- pure pieces
@dataclass(frozen=True)
class TruthPosition:
    fix: LdmFix  # retro-reflector positions at the LDM times (NaN where invalid)
    R_prior: Rotation  # bench attitude prior at the LDM times: the track frame times the rest offset
    curve_vertices_m: np.ndarray


def truth_position(t_ldm: np.ndarray, range_m: np.ndarray, track_markers_m: np.ndarray, ldm_centre_m: np.ndarray,
                   sled_survey, cfg: PipelineConfig) -> TruthPosition:
    """The retro-reflector at every LDM sample and a prior bench attitude there (the track's local
    frame composed with the bench's surveyed attitude relative to it at rest)."""
    curve = retro_curve(track_markers_m, sled_survey.retro_mrf_m)
    fix = intersect_range_curve(curve, ldm_centre_m, range_m, t=t_ldm, min_range_m=cfg.ldm.min_range_m,
                                max_range_m=cfg.ldm.max_range_m)
    _, arc_rest, _ = curve.closest_point(np.asarray(sled_survey.retro_mrf_m, float))
    R_track_rest = track_attitude_at_arc(curve, np.array([arc_rest]))[0]
    R_track_bench = R_track_rest.inv() * sled_survey.T_mrf_bench.rotation
    R_prior = track_attitude_at_arc(curve, fix.arc_m) * R_track_bench
    return TruthPosition(fix, R_prior, curve.vertices_m)


def bench_from_retro(retro_mrf_m: np.ndarray, R_mrf_bench: Rotation, t_bench_retro_m: np.ndarray) -> np.ndarray:
    """t_mrf_bench = p_retro - R_mrf_bench t_bench_retro."""
    P = np.asarray(retro_mrf_m, float)
    return P - R_mrf_bench.apply(np.tile(np.asarray(t_bench_retro_m, float), (len(P), 1)))


def position_attitude_trajectory(tp: TruthPosition, att_t: np.ndarray, att_R_mrf_bench: Rotation,
                                 t_bench_retro_m: np.ndarray, name: str, cfg: PipelineConfig) -> EstimatedTrajectory:
    """LDM position (at the LDM times) + an attitude series: the bench origin from the retro-reflector
    with the interpolated attitude, sampled at the LDM times inside the attitude's span."""
    mc = cfg.motion_correction
    fix = tp.fix
    # attitude at the LDM times (slerp between attitude samples), restricted to their span
    att = combine(fix.t, fix.retro_mrf_m, att_t, att_R_mrf_bench, name=name,
                  position_interp=mc.position_interp, attitude_interp=mc.attitude_interp)
    pos = bench_from_retro(att.position_m, att.rotation, t_bench_retro_m)
    return EstimatedTrajectory(att.t, pos, att.rotation, name=name, position_interp=mc.position_interp,
                               attitude_interp=mc.attitude_interp)


@dataclass(frozen=True)
class DigicamAttitude:
    frame_index: np.ndarray  # (F,)
    t_s: np.ndarray  # (F,) NaN before the LED frame
    quat_mrf_bench: np.ndarray  # (F, 4) NaN where unsolved
    solved: np.ndarray
    cam_position_m: np.ndarray  # (F, 3)
    rms_px: np.ndarray
    n_centroids: np.ndarray
    n_lights: np.ndarray
    loops: np.ndarray
    nfev: np.ndarray
    led: np.ndarray
    reason: tuple[str, ...]
    led_frame: int | None
    fps_hz: float

    def columns(self) -> dict[str, Any]:
        q = self.quat_mrf_bench
        c = self.cam_position_m
        return {"frame_index": self.frame_index, "t_s": self.t_s, "solved": self.solved,
                "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
                "cam_x_m": c[:, 0], "cam_y_m": c[:, 1], "cam_z_m": c[:, 2], "rms_px": self.rms_px,
                "n_centroids": self.n_centroids, "n_lights": self.n_lights, "loops": self.loops,
                "nfev": self.nfev, "led": self.led, "reason": list(self.reason)}


def digicam_attitude(frame_index: np.ndarray, centroids_xy: list[np.ndarray], blobs: list[Blob], t_led_s: float,
                     fps_hz: float, tp: TruthPosition, lights_mrf: np.ndarray, camera, T_bench_cam: Pose,
                     T_bench_retro: Pose, R_mrf_bench_rest: Rotation, cfg: PipelineConfig) -> DigicamAttitude:
    """Frame times from the LED frame, camera positions from the LDM, attitude per frame through the
    attitude plug-in; `refine_position_passes` recomputes the camera positions with the solved attitude
    and solves again."""
    dc = cfg.digicam
    F = len(frame_index)
    led = detect_led(blobs, dc)
    t = frame_times(F, led.frame, t_led_s, fps_hz)
    n_cent = np.array([len(c) for c in centroids_xy], dtype=np.int32)
    cents = list(centroids_xy)
    if led.bbox is not None:
        for k in np.nonzero(led.lit)[0]:
            cents[k] = cents[k][drop_led_centroids(cents[k], led.bbox, dc.led_margin_px)]
    # retro position and prior attitude at the frame times
    fix = tp.fix
    retro = interpolate_fixes(fix.t, fix.retro_mrf_m, t, dc.max_position_gap_s)
    okf = fix.valid & np.isfinite(fix.t)
    prior_traj = None
    if okf.sum() >= 2:
        prior_traj = EstimatedTrajectory(fix.t[okf], fix.retro_mrf_m[okf], tp.R_prior[np.nonzero(okf)[0]])
    R_prior = prior_traj.rotation_at(np.nan_to_num(t, nan=fix.t[okf][0] if okf.any() else 0.0)) \
        if prior_traj is not None else Rotation.identity(F)
    R_bench_cam = T_bench_cam.rotation
    R_cam_mrf_rest = (R_mrf_bench_rest * R_bench_cam).inv()
    R_bench = R_prior
    timed = np.isfinite(t)
    sel = np.nonzero(timed)[0]
    series = None
    for _ in range(1 + cfg.attitude.refine_position_passes):
        cam = camera_positions(retro, R_bench, T_bench_cam.translation_m, T_bench_retro.translation_m)
        series = call_stage("attitude", cfg.attitude, [cents[k] for k in sel], cam[sel], lights_mrf, camera,
                            R_cam_mrf_rest)
        R_mrf_cam = series.rotations().inv()
        R_sol = R_mrf_cam * R_bench_cam.inv()  # R_mrf_bench = R_mrf_cam R_cam_bench
        q = R_bench.as_quat()
        q[sel[series.solved]] = R_sol.as_quat()[series.solved]
        R_bench = Rotation.from_quat(q)
    cam = camera_positions(retro, R_bench, T_bench_cam.translation_m, T_bench_retro.translation_m)
    quat = np.full((F, 4), np.nan)
    solved = np.zeros(F, bool)
    rms = np.full(F, np.nan)
    n_l = np.zeros(F, np.int32)
    loops = np.zeros(F, np.int32)
    nfev = np.zeros(F, np.int32)
    reason = ["before the LED frame: untimed" if led.frame is not None else "no LED frame found: untimed"] * F
    if series is not None and len(sel):
        solved[sel] = series.solved
        quat[sel[series.solved]] = R_bench.as_quat()[sel[series.solved]]
        rms[sel], n_l[sel], loops[sel], nfev[sel] = series.rms_px, series.n_lights, series.loops, series.nfev
        for j, k in enumerate(sel):
            reason[k] = series.reason[j]
    return DigicamAttitude(np.asarray(frame_index, np.int64), t, quat, solved, cam, rms, n_cent, n_l, loops, nfev,
                           led.lit, tuple(reason), led.frame, float(fps_hz))


def nav_to_bench(nav, T_bench_imu: Pose, name: str, cfg: PipelineConfig) -> EstimatedTrajectory:
    """T_mrf_bench = T_mrf_imu ∘ T_imu_bench."""
    T_imu_bench = T_bench_imu.inverse()
    R = nav.rotation * T_imu_bench.rotation
    p = nav.rotation.apply(np.tile(T_imu_bench.translation_m, (len(nav.t), 1))) + nav.position_m
    t = np.asarray(nav.t, float)
    keep = np.concatenate([[True], np.diff(t) > 0])
    mc = cfg.motion_correction
    return EstimatedTrajectory(t[keep], p[keep], R[np.nonzero(keep)[0]], name=name,
                               position_interp=mc.position_interp, attitude_interp=mc.attitude_interp)


# ------------------------------------------------------------------------------------- the chain
def _light_positions(survey: pio.SurveyPoints) -> np.ndarray:
    return survey.select("light").xyz_m


def process(run: RunDir | str, cfg: PipelineConfig = PipelineConfig(), progress=None) -> ProcessResult:
    """Run the chain on a run directory's recordings; write products/; return what ran, what was
    skipped and why, and the per-stage timings (seconds)."""
    run = run if isinstance(run, RunDir) else RunDir(run)
    res = ProcessResult()
    T = res.timings_s
    say = progress or (lambda msg: None)
    run.products.mkdir(parents=True, exist_ok=True)

    with _Timer(T, "read_inputs"):
        survey = pio.read_survey(run)
        sled_survey = pio.read_run_sled_survey(run)
        align = pio.read_measured_alignment(run)
        timing = pio.read_run_timing(run)
        t_ldm, r_ldm = pio.read_ldm(run)
    poses = align.poses
    T_bench_retro, T_bench_cam, T_bench_imu = poses["retro"], poses["digicam"], poses["imu"]
    markers = survey.select("track_marker").xyz_m
    centre = survey.select("ldm_range_centre").xyz_m
    if len(centre) != 1:
        raise ValueError(f"sensors/survey.csv: expected one ldm_range_centre, found {len(centre)}")
    re_surveyed = {}
    if len(sled_survey.marker_ids):
        ids = list(survey.select("track_marker").id)
        idx = [ids.index(i) for i in sled_survey.marker_ids if i in ids]
        if idx:
            d = np.linalg.norm(sled_survey.markers_mrf_m[: len(idx)] - markers[idx], axis=1)
            re_surveyed = {"n": len(idx), "max_m": float(d.max())}

    # ---------------------------------------------------------------- truth position (LDM)
    say("truth position (LDM)")
    with _Timer(T, "truth_position"):
        tp = truth_position(t_ldm, r_ldm, markers, centre[0], sled_survey, cfg)
    res.summary["ldm"] = {"samples": int(len(t_ldm)), "valid": int(tp.fix.valid.sum()),
                          "t_span_s": [float(np.nanmin(tp.fix.t[tp.fix.valid])), float(np.nanmax(tp.fix.t[tp.fix.valid]))]
                          if tp.fix.valid.any() else None,
                          "track_markers_resurveyed": re_surveyed}

    # ---------------------------------------------------------------- calibration + digicam attitude
    digi: DigicamAttitude | None = None
    want_tt = "truth_truth" in cfg.trajectories
    if not want_tt:
        res.skipped["truth_truth"] = "not in pipeline.trajectories"
    elif not pio.digicam_frames_available(run):
        res.skipped["calibration"] = "no sensors/digicam/ (the digicam stage has not run)"
        res.skipped["truth_attitude"] = res.skipped["calibration"]
        res.skipped["truth_truth"] = "no digicam attitude: " + res.skipped["calibration"]
    else:
        say("camera calibration")
        try:
            with _Timer(T, "calibration"):
                names, views, board = pio.read_calibration_views(run)
                pattern = cfg.calibration.pattern_size or tuple(int(v) for v in board["inner_corners"])
                square = cfg.calibration.square_m or float(board["square_m"])
                cal_survey = None
                if cfg.calibration.camera_pose == "calibration":
                    cal_survey = pio.read_calibration_board_poses(run)
                board_poses = [cal_survey[0].get(n) for n in names] if cal_survey is not None else None
                res.calibration = calibrate(views, pattern, square, cfg.calibration, names, board_poses,
                                            cal_survey[1] if cal_survey is not None else None)
            cal_doc = res.calibration.to_json()
            if res.calibration.bench is not None:
                R_cal = res.calibration.bench.T_bench_cam.rotation
                # the attitude stage: the calibration's camera rotation with the surveyed position
                T_bench_cam = Pose(R_cal, T_bench_cam.translation_m)
                d = (poses["digicam"].rotation.inv() * R_cal).as_rotvec() * 1e3
                cal_doc["camera_pose_used"] = "calibration (rotation; position from sensors/alignment.json)"
                cal_doc["calibration_minus_alignment_rotvec_cam_mrad"] = [float(v) for v in d]
            else:
                cal_doc["camera_pose_used"] = "alignment" + (
                    "" if cfg.calibration.camera_pose == "alignment" else
                    " (no calibration/views.json: the camera's bench pose is not in the calibration)")
            res.summary["calibration"] = {"camera_pose": cal_doc["camera_pose_used"],
                                          "cx_cy_px": [cal_doc["cx_px"], cal_doc["cy_px"]], "rms_px": cal_doc["rms_px"]}
            res.products.append(str(pio.write_product_json(run, "calibration.json", cal_doc)))
        except (FileNotFoundError, ValueError, KeyError) as exc:
            res.skipped["calibration"] = str(exc)
            res.skipped["truth_attitude"] = "no camera calibration: " + str(exc)
            res.skipped["truth_truth"] = "no digicam attitude: " + str(exc)
        if res.calibration is not None:
            say("truth attitude (digicam)")
            with _Timer(T, "centroids"):
                table, meta = pio.read_digicam_frames(run)
                fps = cfg.digicam.fps_hz or float(meta.get("nominal_fps_hz", "nan"))
                cents, blobs = [], []
                for img in pio.iter_digicam_images(run, table["file"]):
                    c = call_stage("centroids", cfg.centroids, img)
                    cents.append(np.asarray(c.xy_px, float).reshape(-1, 2))
                    blobs.append(led_blob(img, cfg.digicam))
            if not np.isfinite(fps) or fps <= 0:
                res.skipped["truth_attitude"] = "no frame rate (pipeline.digicam.fps_hz or frames.parquet nominal_fps_hz)"
                res.skipped["truth_truth"] = "no digicam attitude: " + res.skipped["truth_attitude"]
            else:
                camera = res.calibration.camera()
                with _Timer(T, "truth_attitude"):
                    digi = digicam_attitude(table["frame_index"], cents, blobs, float(timing["led_activation_t_s"]),
                                            fps, tp, _light_positions(survey), camera, T_bench_cam, T_bench_retro,
                                            sled_survey.T_mrf_bench.rotation, cfg)
                res.products.append(str(pio.write_attitude_frames(
                    run, digi.columns(), {"led_frame": -1 if digi.led_frame is None else digi.led_frame,
                                          "fps_hz": digi.fps_hz, "frame": "R_mrf_bench"})))
                res.summary["digicam"] = {
                    "frames": int(len(digi.t_s)), "led_frame": digi.led_frame, "fps_hz": digi.fps_hz,
                    "timed": int(np.isfinite(digi.t_s).sum()), "solved": int(digi.solved.sum()),
                    "rms_px_median": float(np.nanmedian(digi.rms_px[digi.solved])) if digi.solved.any() else None}
                if digi.led_frame is None:
                    res.skipped["truth_truth"] = "the LED was not found in any digicam frame: frames are untimed"
                elif digi.solved.sum() < 2:
                    res.skipped["truth_truth"] = f"only {int(digi.solved.sum())} digicam frames solved"

    # ---------------------------------------------------------------- trajectories
    say("trajectories")
    if digi is not None and "truth_truth" not in res.skipped:
        with _Timer(T, "truth_truth"):
            ok = digi.solved
            try:
                res.trajectories["truth_truth"] = position_attitude_trajectory(
                    tp, digi.t_s[ok], Rotation.from_quat(digi.quat_mrf_bench[ok]), T_bench_retro.translation_m,
                    "truth_truth", cfg)
            except ValueError as exc:
                res.skipped["truth_truth"] = str(exc)

    nav_traj = None
    if "flight" in cfg.trajectories or "flight_truth" in cfg.trajectories:
        say("flight (IMU navigation)")
        with _Timer(T, "flight"):
            t_imu, dth, dv = pio.read_imu(run)
            T_mrf_imu0 = sled_survey.T_mrf_bench @ T_bench_imu
            nav = call_stage("navigation", cfg.navigation, t_imu, dth, dv, T_mrf_imu0, np.zeros(3), align.T_ecef_mrf)
            nav_traj = nav_to_bench(nav, T_bench_imu, "flight", cfg)
        res.summary["navigation"] = {"imu_samples": int(len(t_imu)), "start_pose": "sensors/sled_survey.json bench pose",
                                     "gyro_bias_rad_s": [float(v) for v in nav.gyro_bias_rad_s],
                                     "accel_bias_m_s2": [float(v) for v in nav.accel_bias_m_s2]}
        if "flight" in cfg.trajectories:
            res.trajectories["flight"] = nav_traj
        if "flight_truth" in cfg.trajectories:
            with _Timer(T, "flight_truth"):
                try:
                    res.trajectories["flight_truth"] = position_attitude_trajectory(
                        tp, nav_traj.t, nav_traj.rotation, T_bench_retro.translation_m, "flight_truth", cfg)
                except ValueError as exc:
                    res.skipped["flight_truth"] = str(exc)
    with _Timer(T, "write_trajectories"):
        for name, traj in res.trajectories.items():
            res.products.append(str(pio.write_trajectory(run, traj, name)))

    # ---------------------------------------------------------------- motion correction, hazards, site
    lidar = None
    if cfg.motion_correct:
        if not (run.root / pio.LIDAR_FILE).exists():
            for name in cfg.motion_correct:
                res.skipped[f"points_{name}"] = "no sensors/lidar.parquet (the scan stage has not run)"
        else:
            with _Timer(T, "read_lidar"):
                lidar = pio.read_lidar(run)
    if lidar is not None:
        plane_pts = survey.select(*cfg.hazards.plane_kinds).xyz_m
        frame = MapFrame.from_points(plane_pts, toward_m=np.asarray(sled_survey.T_mrf_bench.translation_m, float))
        extent = map_extent(frame, plane_pts, cfg.hazards.margin_m)
        res.summary["map"] = {"origin_m": frame.origin_m.tolist(), "normal": frame.normal.tolist(),
                              "extent_uv_m": list(extent), "lidar_returns": int(len(lidar["t"]))}
        for name in cfg.motion_correct:
            if name == "exact":
                res.skipped["points_exact"] = "the exact trajectory is the simulator's truth: the pipeline does not read truth/"
                continue
            traj = res.trajectories.get(name)
            if traj is None:
                res.skipped[f"points_{name}"] = f"no {name} trajectory ({res.skipped.get(name, 'not computed')})"
                continue
            say(f"motion correction + hazards ({name})")
            with _Timer(T, f"motion_correction.{name}"):
                pts = call_stage("motion_correction", cfg.motion_correction, lidar["t"], lidar["points_l_m"], traj,
                                 poses["lidar"])
            with _Timer(T, f"write_points.{name}"):
                res.products.append(str(pio.write_points(run, name, lidar["pulse"], lidar["t"], lidar["frame"], pts)))
            ok = np.all(np.isfinite(pts), axis=1)
            with _Timer(T, f"hazards.{name}"):
                maps, site = hazards_and_site(pts[ok], frame, extent, cfg)
            res.products.append(str(pio.write_maps(run, name, maps)))
            res.products.append(str(pio.write_site(run, name, site)))
            res.summary[f"hazards.{name}"] = {
                "points_corrected": int(ok.sum()), "bins": int(maps.safety.size),
                "safe": int((maps.safety == 0).sum()), "unsafe": int((maps.safety == 1).sum()),
                "unknown": int((maps.safety == 2).sum()), "site_found": bool(site.found)}

    res.timings_s["total"] = float(sum(v for k, v in T.items() if k != "total"))
    res.products.append(str(run.products / "process.json"))
    pio.write_product_json(run, "process.json", res.to_json())
    return res
