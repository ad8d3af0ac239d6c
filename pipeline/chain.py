"""The detection chain as a pure composition of its stages (paper: "POST-TEST DATA PROCESSING",
Figure 6), on arrays and records: no file I/O here. pipeline/process.py reads RUN/sensors/ through
pipeline/io.py into these records, calls the steps below in order, and writes RUN/products/.

  track survey        track_survey          track markers, LDM range centre, the re-surveyed markers' check
  truth position      truth_position        LDM range sphere ∩ retro-reflector curve (100 Hz)
  calibration         calibrate_camera      chessboard views (+ surveyed board poses): intrinsics, R_bench_cam
                      camera_pose           the camera's bench pose the attitude stage uses
  truth attitude      frame_centroids       per frame: light centroids (plug-in) and the LED blob
                      digicam_attitude      LED frame and timing, camera positions, attitude (plug-in, 30 Hz)
  TRUTH-TRUTH         truth_truth           LDM position + digicam attitude
  flight              flight                IMU alone: strapdown + ESKF (plug-in) from the sled survey at rest
  FLIGHT-TRUTH        position_attitude_trajectory   LDM position + IMU attitude
  LIDAR-aided         lidar_navigation      IMU + LIDAR: scan-to-map (lidar_aided) or onto the surveyed model (lidar_trn)
  map frame           map_frame             the surveyed target plane and the map's extent
  motion correction   correct_points        every LIDAR return into the MRF (plug-in)
  hazards, site       hazards_and_site      elevation, slope, roughness, cost, safety; the safe site (plug-ins)

Each plug-in stage is called through the registry (pipeline/plugins.py) with its config section, so a
user's implementation replaces the default by name. Every trajectory describes the optical bench
frame B: (R_mrf_bench, t_mrf_bench); a sensor's pose is T_mrf_bench ∘ T_bench_sensor with the
measured alignment. The *_summary helpers build the entries of products/process.json's summary.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.core.sensors import AlignmentRecord, SledSurvey
from hdtsim.core.survey import Survey
from hdtsim.core.trajectory import EstimatedTrajectory
from hdtsim.pipeline.calibration import Calibration, calibrate
from hdtsim.pipeline.config import DigicamReadConfig, HazardConfig, PipelineConfig
from hdtsim.pipeline.digicam import (Blob, LedDetection, TimeOffsetEstimate, camera_positions, detect_led,
                                     drop_led_centroids, drop_merged_blobs, frame_times, interpolate_fixes, led_blob,
                                     offset_sensitivity, paper_timing, search_offset, select_offset_frames,
                                     velocity_from_fixes)
from hdtsim.pipeline.hazards import HazardMaps, MapFrame
from hdtsim.pipeline.ldm_position import LdmFix, intersect_range_curve, retro_curve, track_attitude_at_arc
from hdtsim.pipeline.lidar_nav import lidar_aided
from hdtsim.pipeline.plugins import call_stage
from hdtsim.pipeline.registration import model_target
from hdtsim.pipeline.site import SiteResult
from hdtsim.pipeline.survey_model import ground_model, survey_model
from hdtsim.pipeline.trajectory import combine


# ------------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class Recordings:
    """What the chain needs of RUN/sensors/ besides the digicam frames, the IMU and the LIDAR."""

    survey: Survey  # survey.csv
    sled_survey: SledSurvey  # sled_survey.json
    alignment: AlignmentRecord  # alignment.json (measured)
    timing: dict[str, Any]  # timing.json
    t_ldm: np.ndarray  # ldm.parquet
    range_ldm_m: np.ndarray


@dataclass(frozen=True)
class TruthPosition:
    fix: LdmFix  # retro-reflector positions at the LDM times (NaN where invalid)
    R_prior: Rotation  # bench attitude prior at the LDM times: the track frame times the rest offset
    curve_vertices_m: np.ndarray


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
    merged_dropped: np.ndarray | None = None  # (F,) blobs the merged-blob rule dropped (None: rule off)
    timing: TimeOffsetEstimate = dataclasses.field(default_factory=paper_timing)  # the frame times' offset

    def columns(self) -> dict[str, Any]:
        q = self.quat_mrf_bench
        c = self.cam_position_m
        return {"frame_index": self.frame_index, "t_s": self.t_s, "solved": self.solved,
                "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
                "cam_x_m": c[:, 0], "cam_y_m": c[:, 1], "cam_z_m": c[:, 2], "rms_px": self.rms_px,
                "n_centroids": self.n_centroids, "n_lights": self.n_lights, "loops": self.loops,
                "nfev": self.nfev, "led": self.led, "reason": list(self.reason)}

    def metadata(self) -> dict[str, Any]:
        return {"led_frame": -1 if self.led_frame is None else self.led_frame, "fps_hz": self.fps_hz,
                "frame": "R_mrf_bench", "frame_timing": self.timing.method,
                "frame_time_offset_s": float(self.timing.offset_s),
                "frame_time_offset_sigma_s": (float(self.timing.sigma_s) if np.isfinite(self.timing.sigma_s)
                                              else None),
                "frame_time_offset": "dt (s) in t_s = t_LED + dt + (k - k_LED) / fps: the estimated sub-frame "
                                     "offset of the free-running camera's frames (0: the paper's rule)"}


# ------------------------------------------------------------------------------------- truth position
@dataclass(frozen=True)
class TrackSurvey:
    markers_m: np.ndarray  # (M, 3) the surveyed track markers (rail centreline)
    ldm_centre_m: np.ndarray  # (3,) the LDM's range centre
    resurveyed: dict[str, Any]  # the markers surveyed again with the sled against survey.csv: n, max_m


def track_survey(survey: Survey, sled_survey: SledSurvey) -> TrackSurvey:
    """The track markers and the LDM range centre of survey.csv (exactly one), and the consistency of
    the markers re-surveyed with the sled (sled_survey.json) with them."""
    markers = survey.select("track_marker")
    centre = survey.select("ldm_range_centre").xyz_m
    if len(centre) != 1:
        raise ValueError(f"sensors/survey.csv: expected one ldm_range_centre, found {len(centre)}")
    resurveyed: dict[str, Any] = {}
    if len(sled_survey.marker_ids):
        ids = list(markers.id)
        idx = [ids.index(i) for i in sled_survey.marker_ids if i in ids]
        if idx:
            d = np.linalg.norm(sled_survey.markers_mrf_m[: len(idx)] - markers.xyz_m[idx], axis=1)
            resurveyed = {"n": len(idx), "max_m": float(d.max())}
    return TrackSurvey(markers.xyz_m, centre[0], resurveyed)


def truth_position(t_ldm: np.ndarray, range_m: np.ndarray, track_markers_m: np.ndarray, ldm_centre_m: np.ndarray,
                   sled_survey: SledSurvey, cfg: PipelineConfig) -> TruthPosition:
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


def ldm_summary(tp: TruthPosition, n_samples: int, resurveyed: dict[str, Any]) -> dict[str, Any]:
    v = tp.fix.valid
    return {"samples": int(n_samples), "valid": int(v.sum()),
            "t_span_s": [float(np.nanmin(tp.fix.t[v])), float(np.nanmax(tp.fix.t[v]))] if v.any() else None,
            "track_markers_resurveyed": resurveyed}


# ------------------------------------------------------------------------------------- calibration
def calibrate_camera(names: list[str], views: list[np.ndarray], board: dict[str, Any],
                     board_survey: tuple[dict[str, Pose], dict[str, Any]] | None, cfg: PipelineConfig) -> Calibration:
    """The camera calibration from the chessboard views; with the surveyed board poses (`board_survey`,
    used when `calibration.camera_pose` is "calibration") the camera's bench pose is solved with it."""
    cc = cfg.calibration
    pattern = cc.pattern_size or tuple(int(v) for v in board["inner_corners"])
    square = cc.square_m or float(board["square_m"])
    board_poses = [board_survey[0].get(n) for n in names] if board_survey is not None else None
    return calibrate(views, pattern, square, cc, names, board_poses,
                     board_survey[1] if board_survey is not None else None)


def camera_pose(cal: Calibration, T_bench_cam_alignment: Pose, cfg: PipelineConfig) -> tuple[Pose, dict[str, Any]]:
    """The camera's bench pose for the attitude stage (the calibration's rotation with the surveyed
    position, else the alignment's) and the calibration.json document saying which was used."""
    doc = cal.to_json()
    if cal.bench is None:
        doc["camera_pose_used"] = "alignment" + (
            "" if cfg.calibration.camera_pose == "alignment" else
            " (no calibration/views.json: the camera's bench pose is not in the calibration)")
        return T_bench_cam_alignment, doc
    R_cal = cal.bench.T_bench_cam.rotation
    d = (T_bench_cam_alignment.rotation.inv() * R_cal).as_rotvec() * 1e3
    doc["camera_pose_used"] = "calibration (rotation; position from sensors/alignment.json)"
    doc["calibration_minus_alignment_rotvec_cam_mrad"] = [float(v) for v in d]
    return Pose(R_cal, T_bench_cam_alignment.translation_m), doc


def calibration_summary(doc: dict[str, Any]) -> dict[str, Any]:
    return {"camera_pose": doc["camera_pose_used"], "cx_cy_px": [doc["cx_px"], doc["cy_px"]], "rms_px": doc["rms_px"]}


# ------------------------------------------------------------------------------------- truth attitude
def light_positions(survey: Survey) -> np.ndarray:
    return survey.select("light").xyz_m


def frame_rate(cfg: DigicamReadConfig, frames_metadata: dict[str, str]) -> float:
    """The digicam's frame rate: the config's, else frames.parquet's nominal rate (NaN: none)."""
    return cfg.fps_hz or float(frames_metadata.get("nominal_fps_hz", "nan"))


def frame_centroids(images: Iterable[np.ndarray], cfg: PipelineConfig) -> tuple[list[np.ndarray], list[Blob]]:
    """Per frame (consumed one at a time): the light centroids (centroids plug-in) and the LED blob.
    Where the LED is searched with the lights' own threshold and 8-connectivity over the whole frame
    (the default), its blob is the largest component of the centroids' labelling (Centroids.largest_blob,
    the same component led_blob finds), so the frame is labelled once."""
    cc, dc = cfg.centroids, cfg.digicam
    same_labels = cc.threshold_dn == dc.led_threshold_dn and cc.connectivity == 8 and dc.led_region_px is None
    cents, blobs = [], []
    for img in images:
        c = call_stage("centroids", cfg.centroids, img)
        cents.append(np.asarray(c.xy_px, float).reshape(-1, 2))
        largest = getattr(c, "largest_blob", None) if same_labels and np.asarray(img).size else None
        b = led_blob(img, dc) if largest is None else Blob(largest[0], largest[1])
        if cfg.centroids.merged.enabled and getattr(c, "moments_px2", None) is not None:  # the merged-blob rule's input
            b = dataclasses.replace(b, light_area_px=np.asarray(c.area_px), light_moments_px2=np.asarray(c.moments_px2))
        blobs.append(b)
    return cents, blobs


def _lights_only(centroids_xy: list[np.ndarray], led: LedDetection, margin_px: float) -> list[np.ndarray]:
    """Centroids with those inside the LED's disk dropped in the frames where it is lit."""
    cents = list(centroids_xy)
    if led.bbox is not None:
        for k in np.nonzero(led.lit)[0]:
            cents[k] = cents[k][drop_led_centroids(cents[k], led.bbox, margin_px)]
    return cents


def _prior_attitude(tp: TruthPosition, t: np.ndarray) -> Rotation:
    """The prior bench attitude at the frame times (identity without two valid LDM fixes)."""
    fix = tp.fix
    okf = fix.valid & np.isfinite(fix.t)
    if okf.sum() < 2:
        return Rotation.identity(len(t))
    prior = EstimatedTrajectory(fix.t[okf], fix.retro_mrf_m[okf], tp.R_prior[np.nonzero(okf)[0]])
    return prior.rotation_at(np.nan_to_num(t, nan=fix.t[okf][0] if okf.any() else 0.0))


def _solve_attitudes(cents: list[np.ndarray], sel: np.ndarray, retro: np.ndarray, R_bench: Rotation,
                     lights_mrf: np.ndarray, camera, T_bench_cam: Pose, T_bench_retro: Pose,
                     R_mrf_bench_rest: Rotation, cfg: PipelineConfig):
    """The attitude plug-in on the timed frames `sel`; `refine_position_passes` recomputes the camera
    positions with the solved attitude and solves again. Returns the last series and R_mrf_bench."""
    R_bench_cam = T_bench_cam.rotation
    R_cam_mrf_rest = (R_mrf_bench_rest * R_bench_cam).inv()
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
    return series, R_bench


def frame_time_offset(cents: list[np.ndarray], t_paper: np.ndarray, tp: TruthPosition, lights_mrf: np.ndarray,
                      camera, T_bench_cam: Pose, T_bench_retro: Pose, R_mrf_bench_rest: Rotation, fps_hz: float,
                      cfg: PipelineConfig) -> TimeOffsetEstimate:
    """The frame times' constant offset dt (docs/pipeline.md, "Frame timing"): the frames most sensitive
    to a time shift (digicam.offset_sensitivity at the paper's times, prior attitude), then the dt in
    the configured interval that minimises J(dt) = sum_k n_k rms_k(dt)^2, the attitude plug-in re-run
    on those frames with the camera positions at t + dt (no RMS rejection; the lever arm taken with the
    prior attitude on the grid, then with the attitudes solved at the best grid point for the Brent
    refinement and the curvature); a frame unsolved at dt adds unsolved_penalty_px2 per centroid.
    sigma from the curvature: var = 2 s^2 / J'', s^2 = J / (N - p), N centroid coordinates, p = 3 |S| + 1."""
    tc, dc = cfg.digicam.frame_timing, cfg.digicam
    period = 1.0 / fps_hz
    lo, hi = tc.search_lo_periods * period, tc.search_hi_periods * period
    fix = tp.fix
    n_cent = np.array([len(c) for c in cents])
    retro0 = interpolate_fixes(fix.t, fix.retro_mrf_m, t_paper, dc.max_position_gap_s)
    vel = velocity_from_fixes(fix.t, fix.retro_mrf_m, t_paper, dc.max_position_gap_s)
    R_prior = _prior_attitude(tp, t_paper)
    cam0 = camera_positions(retro0, R_prior, T_bench_cam.translation_m, T_bench_retro.translation_m)
    sens, _ = offset_sensitivity(cam0, vel, (R_prior * T_bench_cam.rotation).inv(), lights_mrf, camera,
                                 cfg.attitude.image_margin_px)
    usable = np.isfinite(t_paper) & (n_cent >= max(cfg.attitude.min_lights, 2))
    sel = select_offset_frames(sens, usable, tc.frames)
    empty = np.zeros(0)
    if len(sel) < tc.min_frames:
        return TimeOffsetEstimate("estimate_offset", 0.0, np.nan, np.nan, sel, empty, empty, np.nan, 0, 0,
                                  f"{len(sel)} frames sensitive to a time shift < frame_timing.min_frames "
                                  f"{tc.min_frames}: the paper's times kept")
    acfg = cfg.model_copy(update={"attitude": cfg.attitude.model_copy(
        update={"max_rms_px": None, "refine_position_passes": 0})})
    last: dict[float, int] = {}  # dt -> residual count
    solved_R: dict[float, Rotation] = {}  # grid dt -> the attitudes solved there
    lever: dict[str, Rotation] = {}  # the attitude the lever arm is taken with (after the grid)

    def cost(dt: float) -> float:
        t = t_paper + dt
        retro = interpolate_fixes(fix.t, fix.retro_mrf_m, t, dc.max_position_gap_s)
        R_lever = lever["R"] if "R" in lever else _prior_attitude(tp, t)
        series, R_sol = _solve_attitudes(cents, sel, retro, R_lever, lights_mrf, camera, T_bench_cam,
                                         T_bench_retro, R_mrf_bench_rest, acfg)
        if "R" not in lever:
            solved_R[dt] = R_sol
        ok = series.solved
        n = np.where(ok, series.n_lights, 0)
        J = float(np.sum(n * np.where(ok, series.rms_px, 0.0) ** 2)
                  + tc.unsolved_penalty_px2 * np.sum(n_cent[sel][~ok]))
        last[dt] = int(2 * n.sum())
        return J

    def after_grid(dt_best: float) -> None:  # the lever arm with the attitudes solved at the best grid point
        lever["R"] = solved_R[dt_best]

    dt, _, grid, gc, evals = search_offset(cost, lo, hi, tc.grid_points, tc.xatol_s, after_grid)
    h = max(10 * tc.xatol_s, 2e-4)
    J, Jp, Jm = cost(dt), cost(dt + h), cost(dt - h)  # all three with the refined lever arm
    evals += 3
    d2 = (Jp - 2 * J + Jm) / (h * h)
    N = last[dt]
    dof = max(N - (3 * len(sel) + 1), 1)
    s2 = J / dof
    sigma = float(np.sqrt(2 * s2 / d2)) if d2 > 0 else np.nan
    pred = float(np.sqrt(s2 / np.sum(sens[sel]))) if np.sum(sens[sel]) > 0 else np.nan
    return TimeOffsetEstimate("estimate_offset", dt, sigma, pred, sel, grid, gc, J, N, evals)


def digicam_attitude(frame_index: np.ndarray, centroids_xy: list[np.ndarray], blobs: list[Blob], t_led_s: float,
                     fps_hz: float, tp: TruthPosition, lights_mrf: np.ndarray, camera, T_bench_cam: Pose,
                     T_bench_retro: Pose, R_mrf_bench_rest: Rotation, cfg: PipelineConfig) -> DigicamAttitude:
    """Frame times from the LED frame (plus the estimated sub-frame offset, digicam.frame_timing), camera
    positions from the LDM, attitude per frame through the attitude plug-in."""
    dc = cfg.digicam
    F = len(frame_index)
    led = detect_led(blobs, dc)
    t = frame_times(F, led.frame, t_led_s, fps_hz)
    n_cent = np.array([len(c) for c in centroids_xy], dtype=np.int32)
    retro = interpolate_fixes(tp.fix.t, tp.fix.retro_mrf_m, t, dc.max_position_gap_s)
    merged = None
    if cfg.centroids.merged.enabled:  # before the LED's disk is cut out: the blobs' shapes are per centroid
        R_prior = _prior_attitude(tp, t)
        cam0 = camera_positions(retro, R_prior, T_bench_cam.translation_m, T_bench_retro.translation_m)
        centroids_xy, merged = drop_merged_blobs(centroids_xy, blobs, cam0, (R_prior * T_bench_cam.rotation).inv(),
                                                 lights_mrf, camera, cfg.centroids.merged)
    cents = _lights_only(centroids_xy, led, dc.led_margin_px)
    timing = paper_timing()
    if dc.frame_timing.method == "estimate_offset" and led.frame is not None:
        timing = frame_time_offset(cents, t, tp, lights_mrf, camera, T_bench_cam, T_bench_retro, R_mrf_bench_rest,
                                   fps_hz, cfg)
        if timing.offset_s != 0.0:
            t = t + timing.offset_s
            retro = interpolate_fixes(tp.fix.t, tp.fix.retro_mrf_m, t, dc.max_position_gap_s)
    sel = np.nonzero(np.isfinite(t))[0]
    series, R_bench = _solve_attitudes(cents, sel, retro, _prior_attitude(tp, t), lights_mrf, camera, T_bench_cam,
                                       T_bench_retro, R_mrf_bench_rest, cfg)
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
                           led.lit, tuple(reason), led.frame, float(fps_hz), merged, timing)


def digicam_summary(digi: DigicamAttitude) -> dict[str, Any]:
    return {"frames": int(len(digi.t_s)), "led_frame": digi.led_frame, "fps_hz": digi.fps_hz,
            "timed": int(np.isfinite(digi.t_s).sum()), "solved": int(digi.solved.sum()),
            "rms_px_median": float(np.nanmedian(digi.rms_px[digi.solved])) if digi.solved.any() else None,
            "frame_timing": digi.timing.to_json(),
            **({} if digi.merged_dropped is None else {  # how often the merged-blob rule fired
                "merged_blobs_dropped": int(digi.merged_dropped.sum()),
                "frames_with_merged_blobs": int((digi.merged_dropped > 0).sum())})}


def truth_truth_blocker(digi: DigicamAttitude) -> str | None:
    """Why the digicam attitude cannot give TRUTH-TRUTH (None: it can)."""
    if digi.led_frame is None:
        return "the LED was not found in any digicam frame: frames are untimed"
    if digi.solved.sum() < 2:
        return f"only {int(digi.solved.sum())} digicam frames solved"
    return None


# ------------------------------------------------------------------------------------- trajectories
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


def truth_truth(tp: TruthPosition, digi: DigicamAttitude, T_bench_retro: Pose, cfg: PipelineConfig) -> EstimatedTrajectory:
    """TRUTH-TRUTH: the LDM position with the solved digicam frames' attitude."""
    ok = digi.solved
    return position_attitude_trajectory(tp, digi.t_s[ok], Rotation.from_quat(digi.quat_mrf_bench[ok]),
                                        T_bench_retro.translation_m, "truth_truth", cfg)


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


def flight(t_imu: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, sled_survey: SledSurvey,
           alignment: AlignmentRecord, cfg: PipelineConfig):
    """The IMU alone (navigation plug-in), started at the surveyed rest pose with zero velocity; returns
    the navigation result and the bench trajectory `flight`."""
    T_bench_imu = alignment.poses["imu"]
    T_mrf_imu0 = sled_survey.T_mrf_bench @ T_bench_imu
    nav = call_stage("navigation", cfg.navigation, t_imu, dtheta, dvel, T_mrf_imu0, np.zeros(3), alignment.T_ecef_mrf)
    return nav, nav_to_bench(nav, T_bench_imu, "flight", cfg)


def navigation_summary(nav, n_imu: int) -> dict[str, Any]:
    return {"imu_samples": int(n_imu), "start_pose": "sensors/sled_survey.json bench pose",
            "gyro_bias_rad_s": [float(v) for v in nav.gyro_bias_rad_s],
            "accel_bias_m_s2": [float(v) for v in nav.accel_bias_m_s2]}


LIDAR_T = "t_s"  # the returns' fire-time key of pipeline.io.read_lidar


def lidar_navigation(name: str, t_imu: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, lidar: dict[str, np.ndarray],
                     survey: Survey | None, sled_survey: SledSurvey, alignment: AlignmentRecord, cfg: PipelineConfig):
    """`lidar_aided` (IMU + LIDAR scan-to-map) or `lidar_trn` (IMU + LIDAR onto the surveyed target model),
    started like `flight`; returns the LidarAidedResult and the bench trajectory."""
    reference = None
    if name == "lidar_trn":
        bc, hm = survey.select("board_corner"), survey.select("hemisphere")
        P, N = survey_model(bc.id, bc.xyz_m, hm.xyz_m, hm.radius_m, sled_survey.T_mrf_bench.translation_m,
                            cfg.lidar_nav.model_spacing_m)
        if not len(P):
            raise ValueError("sensors/survey.csv has no boards or hemispheres: no target model to navigate on")
        lc = cfg.lidar_nav
        if lc.ground_model:
            mon = survey.select("monument").xyz_m
            lo = P.min(axis=0) - lc.ground_margin_m
            hi = P.max(axis=0) + lc.ground_margin_m
            lo[2] = min(lo[2], float(mon[:, 2].min())) if len(mon) else lo[2]
            G, NG = ground_model(mon, lo, hi, lc.ground_spacing_m)
            P, N = np.vstack([P, G]), np.vstack([N, NG])
        reference = model_target(P, N)
    T_bench_imu = alignment.poses["imu"]
    T_mrf_imu0 = sled_survey.T_mrf_bench @ T_bench_imu
    res = lidar_aided(t_imu, dtheta, dvel, T_mrf_imu0, np.zeros(3), alignment.T_ecef_mrf, T_bench_imu,
                      alignment.poses["lidar"], lidar[LIDAR_T], lidar["frame"], lidar["points_l_m"], cfg.navigation,
                      cfg.lidar_nav, reference)
    return res, nav_to_bench(res.nav, T_bench_imu, name, cfg)


# ------------------------------------------------------------------------------------- points, maps, site
def map_extent(frame: MapFrame, survey_points_m: np.ndarray, margin_m: float) -> tuple[float, float, float, float]:
    uvh = frame.to_map(survey_points_m)
    return (float(uvh[:, 0].min() - margin_m), float(uvh[:, 0].max() + margin_m),
            float(uvh[:, 1].min() - margin_m), float(uvh[:, 1].max() + margin_m))


def map_frame(survey: Survey, sled_survey: SledSurvey,
              cfg: HazardConfig) -> tuple[MapFrame, tuple[float, float, float, float]]:
    """The map frame on the surveyed target plane (normal toward the sled at rest) and the map's extent."""
    plane_pts = survey.select(*cfg.plane_kinds).xyz_m
    frame = MapFrame.from_points(plane_pts, toward_m=np.asarray(sled_survey.T_mrf_bench.translation_m, float))
    return frame, map_extent(frame, plane_pts, cfg.margin_m)


def map_summary(frame: MapFrame, extent, n_returns: int) -> dict[str, Any]:
    return {"origin_m": frame.origin_m.tolist(), "normal": frame.normal.tolist(), "extent_uv_m": list(extent),
            "lidar_returns": int(n_returns)}


def correct_points(t: np.ndarray, points_lidar_m: np.ndarray, traj: EstimatedTrajectory, T_bench_lidar: Pose,
                   cfg: PipelineConfig) -> np.ndarray:
    """Every LIDAR return into the MRF with the trajectory (motion-correction plug-in)."""
    return call_stage("motion_correction", cfg.motion_correction, t, points_lidar_m, traj, T_bench_lidar)


def hazards_and_site(points_mrf: np.ndarray, frame: MapFrame, extent, cfg: PipelineConfig) -> tuple[HazardMaps, SiteResult]:
    maps = call_stage("hazards", cfg.hazards, points_mrf, frame, extent)
    site = call_stage("site", cfg.site, maps)
    return maps, site


def hazard_summary(n_corrected: int, maps: HazardMaps, site: SiteResult) -> dict[str, Any]:
    return {"points_corrected": int(n_corrected), "bins": int(maps.safety.size),
            "safe": int((maps.safety == 0).sum()), "unsafe": int((maps.safety == 1).sum()),
            "unknown": int((maps.safety == 2).sum()), "site_found": bool(site.found),
            "site_status": site.to_json().get("status", "found" if site.found else "no_site"),
            "site_reason": site.reason}
