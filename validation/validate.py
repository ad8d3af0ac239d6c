"""Grade a run directory's products against exact truth: the paper's three tests.

validation/ is the only package that reads RUN/truth/. Inputs: truth/target_surveyed.json (the
as-surveyed model, the paper's ground-truth CAD model: the grading's truth), truth/target.json (the
as-built wall: the truth model's own error and the gradings against it, validation/truth_model.py), truth/trajectory.parquet (the exact bench trajectory, 1 kHz), truth/alignment.json (exact
bench alignment), truth/sled.json (events), sensors/lidar.parquet, products/*. Output: the metrics
dictionary (validation/metrics.json) and the arrays the report plots.

The third test (IMU + LIDAR, never run in the sled programme): lidar_aided / lidar_trn go through the
same three tests, and `lidar_nav` summarises their registration (observed directions per frame) and
their measurement-window RMS beside IMU-only and FLIGHT-TRUTH.

Same-trajectory: each products/traj_<name>.parquet against the exact trajectory at the estimate's
own sample times (inside the exact span): position error norm and attitude error angle; RMS and max
over the whole run and by phase (burn, measurement window, braking).
Same-shape: r(s) of the motion-corrected samples of each trajectory against the analytic target,
for every sample in front of the wall face (its projection on the target plane inside the wall,
|r| < `shape_gate_m`), over all samples and over those closer to a hemisphere than to the plane;
also with the exact trajectory (the floor set by the LIDAR alone).
Same-trajectory is also graded at the LIDAR pulse times inside both spans (`at_lidar_pulses`: what
motion correction sees, the estimate interpolated there), not only at the estimate's own samples.
Same-hazards: per true hazard, detected or missed (a bin inside its footprint exceeding a threshold
before the dilation), its range at the closest scan and its sample density; detection rate by radius
class; false-alarm area; three gradings (pre-dilation, the paper's safe map, lander footprint) with
the at-threshold class (|true height - threshold| <= `at_threshold_sigmas` x the trajectory's
near-hazard residual std); the selected site (or the pipeline's "no site" and its reason) checked on
the analytic model.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.lidar_schema import LIDAR_FILE, LIDAR_SCHEMA
from hdtsim.core.products import PRODUCT_POINTS, PRODUCT_REGISTRATION, read_trajectory
from hdtsim.core.rundir import RunDir
from hdtsim.core.schemas import read_table
from hdtsim.core.sensors import TRAJECTORY_SCHEMA, read_alignment
from hdtsim.core.trajectory import EstimatedTrajectory, place_samples
from hdtsim.targets.build import SURVEYED_JSON
from hdtsim.targets.io import read_target_json
from hdtsim.validation.hazard_metrics import (bin_hemisphere_distances_m, detect_hazards, footprint_on_wall,
                                              grade_hazards, site_truly_safe)
from hdtsim.validation.shape_metrics import shape_residuals
from hdtsim.validation.trajectory_metrics import phase_masks, trajectory_errors
from hdtsim.validation.truth_model import map_bin_centres_mrf_m, map_exceeds, read_maps, truth_model_section

TRAJECTORY_NAMES = ("exact", "truth_truth", "flight", "flight_truth", "lidar_aided", "lidar_trn")
LIDAR_NAV_NAMES = ("lidar_aided", "lidar_trn")  # their products/registration_<name>.parquet is summarised
# a trajectory whose position RMS exceeds this is "diverged": not used for motion correction
DIVERGED_POS_RMS_M = 5.0

PAPER = {  # Johnson & Skulsky, AAS 02-024, HDT1B
    "shape.truth_truth.all.std_m": 0.06, "shape.truth_truth.near_hazard.std_m": 0.063,
    "shape.flight_truth.near_hazard.std_m": 0.1, "hazards.truth_truth.n_detected": 20,
    "hazards.flight_truth.n_detected": 19, "hazards.n_true": 20, "shape_error_bound_m": 0.1,
}


@dataclass
class Validation:
    metrics: dict[str, Any]
    plots: dict[str, Any] = field(default_factory=dict)


def _exact_trajectory(run: RunDir):
    d = read_table(run.truth / "trajectory.parquet", TRAJECTORY_SCHEMA)
    return EstimatedTrajectory(d["t_s"], np.column_stack([d["x_m"], d["y_m"], d["z_m"]]),
                               Rotation.from_quat(np.column_stack([d["qx"], d["qy"], d["qz"], d["qw"]])),
                               name="exact", position_interp="cubic", attitude_interp="spline")


def _events(run: RunDir) -> dict[str, float]:
    p = run.truth / "sled.json"
    return json.loads(p.read_text()).get("events_s", {}) if p.exists() else {}


def _phases(events: dict[str, float]) -> dict[str, tuple[float, float]]:
    ph = {}
    if "release" in events and "burnout" in events:
        ph["burn"] = (events["release"], events["burnout"])
    if "window_start" in events and "window_end" in events:
        ph["window"] = (events["window_start"], events["window_end"])
    if "brake_start" in events and "rest" in events:
        ph["braking"] = (events["brake_start"], events["rest"] + 1e-9)
    return ph


def _euler_deg(R: Rotation) -> np.ndarray:
    # yaw about +y (up), pitch about +x (left), roll about +z (forward): intrinsic Y-X-Z
    return np.degrees(R.as_euler("YXZ"))


def at_threshold_band_m(shape_entry: dict | None, exact_entry: dict | None, sigmas: float) -> float:
    """The at-threshold band: `sigmas` times the near-hazard residual std of the trajectory's own
    samples (the measurement error there), else of the exact trajectory's, else 0."""
    for e in (shape_entry, exact_entry):
        sd = (e or {}).get("near_hazard", {}).get("std_m") if isinstance(e, dict) else None
        if sd is not None and np.isfinite(sd):
            return float(sigmas * sd)
    return 0.0


def read_run_maps(run: RunDir) -> dict[str, dict[str, np.ndarray]]:
    """Every products/maps_<name>.npz of the run, by trajectory name (what validate_run grades)."""
    return {name: read_maps(run.products / f"maps_{name}.npz") for name in TRAJECTORY_NAMES[1:]
            if (run.products / f"maps_{name}.npz").exists()}


def validate_run(run: RunDir, roughness_threshold_m: float = 0.5, slope_threshold_deg: float = 15.0,
                 shape_gate_m: float = 1.5, at_threshold_sigmas: float = 2.0,
                 maps: dict[str, dict[str, np.ndarray]] | None = None) -> Validation:
    """Grade the run. `maps`: the run's maps as read_run_maps returns them, if the caller has read them
    already (the validate stage, which has their figures drawn while this grades); else read here."""
    truth, target_doc = read_target_json(run.truth / "target.json")
    built, built_doc = truth, target_doc  # the as-built wall (rendered); graded against the as-surveyed model
    if (run.truth / SURVEYED_JSON).exists():
        truth, _ = read_target_json(run.truth / SURVEYED_JSON)
    metrics: dict[str, Any] = {"trajectory": {}, "shape": {}, "hazards": {}, "site": {}, "lidar": {},
                               "notes": []}
    tess = (target_doc.get("build") or {}).get("tessellation") or {}
    if "max_deviation_m" in tess:  # the mesh against the analytic surfaces (targets.build), for its verdict
        metrics["target"] = {"tessellation_max_deviation_m": float(tess["max_deviation_m"]),
                             "tessellation_tolerance_m": float(tess.get("tolerance_m", float("nan")))}
    plots: dict[str, Any] = {"trajectories": {}, "errors": {}, "residuals": {}, "maps": {}, "points": {},
                             "truth": truth}  # the analytic target: the report's 3-D wireframe
    exact = _exact_trajectory(run)
    events = _events(run)
    phases = _phases(events)
    plots["trajectories"]["exact"] = {"t_s": exact.t[::10], "position_m": exact.position_m[::10],
                                      "euler_deg": _euler_deg(exact.rotation[::10])}

    # ------------------------------------------------------------------ same trajectory
    diverged: dict[str, float] = {}
    estimates = {}
    lidar_path = run.root / LIDAR_FILE
    lid = read_table(lidar_path, LIDAR_SCHEMA) if lidar_path.exists() else None  # read once, used below
    t_pulses = None if lid is None else np.unique(np.asarray(lid["t_s"], float)[np.isfinite(lid["t_s"])])
    if t_pulses is not None:  # the exact trajectory at the pulses, once for every estimate (pointwise splines)
        t_pulses = t_pulses[exact.inside(t_pulses)]
        p_exact_pulses, R_exact_pulses = exact.position_at(t_pulses), exact.rotation_at(t_pulses)
    for name in TRAJECTORY_NAMES[1:]:
        p = run.products / f"traj_{name}.parquet"
        if not p.exists():
            metrics["trajectory"][name] = {"skipped": f"no products/traj_{name}.parquet"}
            continue
        est = read_trajectory(p)
        estimates[name] = est
        t = est.t[exact.inside(est.t)]
        p_est, R_est = est.position_at(t), est.rotation_at(t)  # evaluated once: the errors and the plots
        err = trajectory_errors(t, p_est, R_est, exact.position_at(t), exact.rotation_at(t))
        m = err.summary()
        m["by_phase"] = {ph: err.summary(mask) for ph, mask in phase_masks(t, phases).items()}
        if t_pulses is not None:  # where motion correction uses the estimate: at the LIDAR pulses
            on = est.inside(t_pulses)
            tp = t_pulses[on]
            ep = trajectory_errors(tp, est.position_at(tp), est.rotation_at(tp), p_exact_pulses[on], R_exact_pulses[on])
            m["at_lidar_pulses"] = ep.summary()
        metrics["trajectory"][name] = m
        if m["pos_rms_m"] > DIVERGED_POS_RMS_M:
            diverged[name] = m["pos_rms_m"]
        plots["trajectories"][name] = {"t_s": t, "position_m": p_est, "euler_deg": _euler_deg(R_est)}
        plots["errors"][name] = {"t_s": t, "position_error_m": err.position_error_norm_m,
                                 "attitude_error_mrad": 1e3 * err.attitude_error_rad}
    metrics["trajectory"]["exact"] = {"pos_rms_m": 0.0, "pos_max_m": 0.0, "att_rms_mrad": 0.0, "att_max_mrad": 0.0,
                                      "note": "the reference itself"}

    # ------------------------------------------------------------------ same shape
    clouds: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if lid is not None:
        p_l = np.column_stack([lid["x_l_m"], lid["y_l_m"], lid["z_l_m"]])
        T_bench_lidar = read_alignment(run.truth / "alignment.json").poses["lidar"]
        clouds["exact"] = (lid["t_s"], place_samples(lid["t_s"], p_l, exact, T_bench_lidar))
        plots["points"]["lidar_frame"] = p_l
        for name in TRAJECTORY_NAMES[1:]:
            pp = run.products / f"points_{name}.parquet"
            if pp.exists():
                d = read_table(pp, PRODUCT_POINTS)
                clouds[name] = (d["t_s"], np.column_stack([d["x_mrf_m"], d["y_mrf_m"], d["z_mrf_m"]]))
        metrics["lidar"]["n_returns"] = int(len(lid["t_s"]))
        metrics["lidar"]["n_frames"] = int(len(np.unique(lid["frame"]))) if len(lid["frame"]) else 0
    else:
        metrics["notes"].append("no sensors/lidar.parquet: shape and hazard tests skipped")
    wall_sel = {}
    for name in TRAJECTORY_NAMES:
        if name in diverged:
            metrics["shape"][name] = {"skipped": f"{name} diverged (position RMS {diverged[name]:.1f} m > "
                                                 f"{DIVERGED_POS_RMS_M} m): not used for motion correction, as in the paper"}
            continue
        if name not in clouds:
            why = (f"no products/points_{name}.parquet: the pipeline did not motion-correct with {name} "
                   "(pipeline.motion_correct; the paper used only TRUTH-TRUTH and FLIGHT-TRUTH)")
            metrics["shape"][name] = {"skipped": why}
            continue
        pts = clouds[name][1]
        ok = np.all(np.isfinite(pts), axis=1)
        w = truth.to_wall(np.where(ok[:, None], pts, 0.0))
        # samples of the target: in front of the wall face, above the ground (v > 0.1 m), within the gate
        on_wall = (ok & (w[:, 0] >= 0) & (w[:, 0] <= truth.wall_length_m) & (w[:, 1] > 0.1)
                   & (w[:, 1] <= truth.wall_height_m) & (np.abs(w[:, 2]) <= shape_gate_m))
        res = shape_residuals(pts[on_wall], truth, max_abs_m=shape_gate_m)
        metrics["shape"][name] = res.summary()
        wall_sel[name] = on_wall
        plots["residuals"][name] = (res.residual_m, res.near_hazard)
        plots["points"][name] = w[on_wall]  # wall frame (u along, v up, w out of the face)

    # ------------------------------------------------------------------ same hazards
    hz_idx = truth.true_hazards(roughness_threshold_m)
    metrics["hazards"]["n_true"] = int(len(hz_idx))
    maps_of = read_run_maps(run) if maps is None else maps  # read once: here and truth_model_section
    per_hazard_info = _hazard_sampling(truth, hz_idx, clouds.get("exact"), lid)
    for name in TRAJECTORY_NAMES[1:]:
        if name in diverged:
            metrics["hazards"][name] = {"skipped": metrics["shape"][name]["skipped"]}
            metrics["site"][name] = {"skipped": metrics["shape"][name]["skipped"]}
            continue
        if name not in maps_of:
            metrics["hazards"][name] = {"skipped": f"no products/maps_{name}.npz (no hazard maps from {name})"}
            metrics["site"][name] = {"skipped": f"no products/site_{name}.json"}
            continue
        maps = maps_of[name]
        centres = map_bin_centres_mrf_m(maps)
        exceeds = map_exceeds(maps, roughness_threshold_m, slope_threshold_deg)
        dist = bin_hemisphere_distances_m(truth, centres)  # once: both detections and the three gradings
        det = detect_hazards(truth, centres, exceeds, float(maps["bin_m"]), roughness_threshold_m,
                             has_data=(maps["count"] > 0).ravel(), lander_diameter_m=float(maps["lander_diameter_m"]),
                             distances_m=dist)
        s = det.summary()
        # false alarms where the truth has neither a hemisphere nor a hole (a gap between vans, the wall's
        # edge) in the footprint: the pipeline flags holes (pipeline.hazards.holes_are_hazards)
        on_col = footprint_on_wall(truth, centres, float(maps["lander_diameter_m"]) / 2.0)
        det_nh = detect_hazards(truth, centres, exceeds & on_col, float(maps["bin_m"]),
                                roughness_threshold_m, lander_diameter_m=float(maps["lander_diameter_m"]),
                                distances_m=dist)
        s["false_alarm_area_off_holes_m2"] = det_nh.false_alarm_area_m2
        band = at_threshold_band_m(metrics["shape"].get(name), metrics["shape"].get("exact"), at_threshold_sigmas)
        grading = grade_hazards(truth, centres, exceeds, maps["safety"].ravel(),
                                roughness_threshold_m, float(maps["lander_diameter_m"]), band,
                                has_data=(maps["count"] > 0).ravel(), distances_m=dist)
        s["gradings"] = grading.summary()
        s["at_threshold_sigmas"] = float(at_threshold_sigmas)
        s["by_hazard"] = grading.by_hazard()
        s["per_hazard"] = [{"id": h, "radius_m": float(r), "detected": bool(d), **per_hazard_info.get(h, {})}
                           for h, r, d in zip(det.hazard_ids, det.radius_m, det.detected)]
        metrics["hazards"][name] = s
        plots["maps"][name] = {"maps": maps, "detected": det.detected, "hazard_ids": det.hazard_ids,
                               "hemispheres_mrf": {"centres": truth.hemi_center_mrf_m[hz_idx],
                                                   "radii": truth.hemi_radius_m[hz_idx]}}
        sp = run.products / f"site_{name}.json"
        if sp.exists():
            site = json.loads(sp.read_text())
            status = site.get("status") or ("found" if site.get("found") else "no_site")
            if site.get("found"):
                pos = np.asarray(site["position_mrf_m"], float)
                chk = site_truly_safe(truth, pos, float(maps["lander_diameter_m"]), roughness_threshold_m)
                metrics["site"][name] = {"status": status, "reason": site.get("reason", ""),
                                         "x_m": float(pos[0]), "y_m": float(pos[1]), "z_m": float(pos[2]),
                                         "u_m": site.get("u_m"), "v_m": site.get("v_m"), "cost": site.get("cost"),
                                         "max_cost": site.get("max_cost"), "clearance_m": site.get("clearance_m"),
                                         **chk}
            else:  # the pipeline said "no site": stated, never graded as a site
                metrics["site"][name] = {"status": status, "x_m": float("nan"), "y_m": float("nan"),
                                         "truly_safe": None, "reason": site.get("reason", "no site found"),
                                         "max_cost": site.get("max_cost")}
    metrics["lidar_nav"] = lidar_nav_metrics(run, metrics["trajectory"])
    metrics["truth_model"] = truth_model_section(run, truth, built, built_doc,
                                                 {n: clouds[n][1][sel] for n, sel in wall_sel.items()},
                                                 roughness_threshold_m, slope_threshold_deg, shape_gate_m,
                                                 maps=maps_of)
    metrics["paper"] = PAPER
    return Validation(metrics, plots)


def lidar_nav_metrics(run: RunDir, traj_metrics: dict[str, Any]) -> dict[str, Any]:
    """The third test's summary per LIDAR-aided trajectory: its registration's observability
    (products/registration_<name>.parquet) and its measurement-window position/attitude RMS beside
    IMU-only (flight) and FLIGHT-TRUTH."""
    out: dict[str, Any] = {}
    win = {n: (traj_metrics.get(n) or {}).get("by_phase", {}).get("window", {}) for n in ("flight", "flight_truth")}
    for name in LIDAR_NAV_NAMES:
        p = run.products / f"registration_{name}.parquet"
        if not p.exists():
            continue
        d = read_table(p, PRODUCT_REGISTRATION)
        reg = d["n_pairs"] > 0
        s: dict[str, Any] = {"frames": int(len(d["frame"])), "registered": int(reg.sum()), "fed": int(d["fed"].sum())}
        if reg.any():
            s["n_observed_median"] = float(np.median(d["n_observed"][reg]))
            s["axis_observed_fraction"] = {a: float(np.mean(d[f"obs_{a}"][reg] > 0.9))
                                           for a in ("tx", "ty", "tz", "rx", "ry", "rz")}
            s["chi2_per_dof_median"] = float(np.nanmedian(d["chi2_per_dof"][d["fed"]])) if d["fed"].any() else None
        w = (traj_metrics.get(name) or {}).get("by_phase", {}).get("window", {})
        if w.get("n"):
            s["window_pos_rms_m"], s["window_att_rms_mrad"] = w["pos_rms_m"], w["att_rms_mrad"]
            for ref, wr in win.items():
                if wr.get("n"):
                    s[f"window_pos_rms_m.{ref}"] = wr["pos_rms_m"]
                    s[f"window_att_rms_mrad.{ref}"] = wr["att_rms_mrad"]
            if win["flight"].get("n") and w["pos_rms_m"] > 0:
                s["window_pos_rms_improvement_over_flight"] = win["flight"]["pos_rms_m"] / w["pos_rms_m"]
        out[name] = s
    return out


def _hazard_sampling(truth, hz_idx, exact_cloud, lid: dict[str, np.ndarray] | None) -> dict[str, dict]:
    """Per true hazard: range at the closest scan (min LIDAR range among samples on it) and the
    sample density over its footprint (samples per m^2), from the exactly corrected samples (`lid`:
    sensors/lidar.parquet's columns)."""
    if exact_cloud is None or lid is None or not len(hz_idx):
        return {}
    pts = exact_cloud[1]
    ok = np.all(np.isfinite(pts), axis=1)
    out = {}
    for i in hz_idx:
        c, R = truth.hemi_center_mrf_m[i], truth.hemi_radius_m[i]
        on = ok & (np.linalg.norm(np.where(ok[:, None], pts, 0.0) - c, axis=1) <= R * 1.05)
        n = int(on.sum())
        out[truth.hemi_ids[i]] = {
            "n_samples": n, "samples_per_m2": n / (np.pi * R * R),
            "range_at_closest_scan_m": float(lid["range_m"][on].min()) if n else float("nan"),
            "n_frames": int(len(np.unique(lid["frame"][on]))) if n else 0,
        }
    return out
