"""Simulate the instrumented sled: the pure computation (`simulate_sled`) and the writer
(`write_sled_run`) that puts what a real test records in RUN/sensors/ and the exact truth in RUN/truth/.

Seed streams (core.seeds): sled.trajectory (track deviations, vibration), sled.alignment (survey
errors), sled.imu, sled.ldm, sled.qflex, sled.timing (time-tag jitter), sled.survey (the survey of
the sled at rest: sensors/sled_survey.json).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hdtsim.core.rundir import RunDir, write_json_atomic
from hdtsim.core.schemas import write_table
from hdtsim.core.seeds import stream
from hdtsim.core.sensors import IMU_SCHEMA, LDM_SCHEMA, TIMING_FORMAT, TRAJECTORY_SCHEMA, SledSurvey, accel_schema, write_sled_survey
from hdtsim.sled.alignment import BenchAlignment, exact_alignment, measured_alignment
from hdtsim.sled.earth import Site
from hdtsim.sled.imu import simulate_imu
from hdtsim.sled.io import write_bench_alignment
from hdtsim.sled.ldm import simulate_ldm
from hdtsim.sled.qflex import simulate_qflex
from hdtsim.sled.survey import survey_sled
from hdtsim.sled.trajectory import Trajectory, build_trajectory


@dataclass(frozen=True, eq=False)
class SledRun:
    trajectory: Trajectory
    exact: BenchAlignment
    measured: BenchAlignment
    site: Site
    imu: dict[str, Any]
    ldm: dict[str, Any]
    qflex: dict[str, Any]
    timing: dict[str, Any]
    facts: dict[str, Any]
    seconds: dict[str, float] = field(default_factory=dict)
    survey: SledSurvey | None = None


def _jitter(t: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    return t + rng.standard_normal(len(t)) * sigma if sigma > 0 else t


def profile_facts(traj: Trajectory, z_target_m: float, window_before_m: float) -> dict[str, float]:
    """The hdt1b profile facts (peak speed, speed 500 m out, final speed) measured on the trajectory."""
    t = np.arange(traj.t_start_s, traj.t_end_s, 1e-3)
    speed = traj.speed_m_s(t)
    z = traj.position_m(t)[:, 2]
    i_w = int(np.searchsorted(z, z_target_m - window_before_m))
    i_500 = int(np.searchsorted(z, z_target_m - 500.0))
    return {
        "peak_speed_m_s": float(speed.max()),
        "speed_at_window_start_m_s": float(speed[min(i_w, len(z) - 1)]),
        "speed_500m_before_target_m_s": float(speed[min(i_500, len(z) - 1)]) if z[-1] > z_target_m - 500 else float("nan"),
        "speed_at_target_m_s": float(speed[min(int(np.searchsorted(z, z_target_m)), len(z) - 1)]),
        "final_speed_m_s": float(traj.speed_m_s([traj.t_end_s])[0]),
        "rest_position_z_m": float(traj.position_m([traj.t_end_s])[0, 2]),
        "z_target_m": float(z_target_m),
    }


@dataclass(frozen=True, eq=False)
class ExactMotion:
    """The sled's exact motion: what the optical simulators need of a sled run."""

    trajectory: Trajectory
    alignment: "BenchAlignment"


def exact_motion(sled_cfg, target_truth, seed: int) -> ExactMotion:
    """The exact trajectory and bench alignment alone, from the same seed stream as `simulate_sled`
    (so the poses are identical to a full sled run's), for runs that scan or render without the
    non-imaging instruments."""
    return ExactMotion(build_trajectory(sled_cfg, target_truth, stream(seed, "sled.trajectory")),
                       exact_alignment(sled_cfg))


def led_activation_time_s(timing_cfg, traj: Trajectory) -> float:
    """The LED activation time: instruments.timing.led_time_s, or 1 s before the window opens."""
    return timing_cfg.led_time_s if timing_cfg.led_time_s is not None else traj.events["window_start"] - 1.0


def simulate_sled(sled_cfg, instruments_cfg, target_truth, seed: int) -> SledRun:
    """Everything the sled run produces, in memory (no file I/O)."""
    secs: dict[str, float] = {}
    t0 = time.perf_counter()
    traj = build_trajectory(sled_cfg, target_truth, stream(seed, "sled.trajectory"))
    secs["trajectory"] = time.perf_counter() - t0
    exact = exact_alignment(sled_cfg)
    measured = measured_alignment(exact, sled_cfg, stream(seed, "sled.alignment"))
    site = Site.from_config(sled_cfg.site)
    ic = instruments_cfg

    t0 = time.perf_counter()
    imu = simulate_imu(traj, exact.T_bench_imu, site, ic.imu, stream(seed, "sled.imu"))
    secs["imu"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ldm = simulate_ldm(traj, exact, target_truth.ldm_range_centre_mrf_m, ic.ldm, stream(seed, "sled.ldm"))
    secs["ldm"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    qf = simulate_qflex(traj, exact, site, ic.qflex, stream(seed, "sled.qflex"))
    secs["qflex"] = time.perf_counter() - t0

    # each instrument's time-tag jitter from its own stream, so changing one instrument's rate does
    # not change another's draws
    sig = ic.timing.time_tag_sigma_s
    imu["t_tag_s"] = _jitter(imu["t_s"], sig, stream(seed, "sled.timing.imu"))
    ldm["t_tag_s"] = _jitter(ldm["t_s"], sig, stream(seed, "sled.timing.ldm"))
    qf["t_tag_s"] = _jitter(qf["t_s"], sig, stream(seed, "sled.timing.qflex"))

    led = led_activation_time_s(ic.timing, traj)
    if not traj.t_start_s <= led <= traj.t_end_s:
        from hdtsim.core.config import ConfigError

        raise ConfigError([("instruments.timing.led_time_s",
                            f"{led:.3f} s is outside the run [{traj.t_start_s:.3f}, {traj.t_end_s:.3f}] s")])
    timing = {
        "format": TIMING_FORMAT,
        "time_scale": "test time t (s), t = 0 at sled release; GPS time = release_gps_s + t",
        "gps_week": ic.timing.gps_week,
        "release_gps_s": ic.timing.release_gps_s,
        "led_activation_t_s": float(led),
        "led_activation_gps_s": float(ic.timing.release_gps_s + led),
        "time_tag_sigma_s": sig,
        "rates_hz": {"imu": ic.imu.rate_hz, "ldm": ic.ldm.rate_hz, "accel": ic.qflex.rate_hz},
        "record_s": {"start": float(traj.t_start_s), "end": float(traj.t_end_s)},
        "imu_tag": "end of each sample interval",
    }
    facts = profile_facts(traj, float(target_truth.t_mrf_wall_m[2]), sled_cfg.profile.window_before_target_m)
    survey = survey_sled(traj, exact, target_truth.track_marker_mrf_m, sled_cfg, stream(seed, "sled.survey"))
    return SledRun(traj, exact, measured, site, imu, ldm, qf, timing, facts, secs, survey)


def trajectory_table(traj: Trajectory, rate_hz: float) -> dict[str, np.ndarray]:
    t = traj.sample_times(rate_hz)
    p = traj.position_m(t)
    q = traj.rotation(t).as_quat()
    v = traj.velocity_m_s(t)
    w = traj.angular_velocity_rad_s(t)
    cols = {"t_s": t}
    for i, a in enumerate("xyz"):
        cols[f"{a}_m"] = p[:, i]
    for i, a in enumerate(("qx", "qy", "qz", "qw")):
        cols[a] = q[:, i]
    for i, a in enumerate("xyz"):
        cols[f"v{a}_m_s"] = v[:, i]
    for i, a in enumerate("xyz"):
        cols[f"w{a}_rad_s"] = w[:, i]
    return cols


def write_sled_run(run: RunDir, res: SledRun, sled_cfg) -> list[str]:
    """Write sensors/{imu,ldm,accel}.parquet, sensors/{timing,alignment,sled_survey}.json, truth/trajectory.parquet,
    truth/alignment.json, truth/sled.json (events, facts, drawn errors, exact instrument values)."""
    run.create()
    out = []
    imu = res.imu
    cols = {"t_s": imu["t_tag_s"]}
    for i, a in enumerate("xyz"):
        cols[f"dtheta_{a}_rad"] = imu["dtheta"][:, i]
    for i, a in enumerate("xyz"):
        cols[f"dv_{a}_m_s"] = imu["dv"][:, i]
    out.append(write_table(run.sensors / "imu.parquet", IMU_SCHEMA, cols, {"rate_hz": res.timing["rates_hz"]["imu"]}))
    out.append(write_table(run.sensors / "ldm.parquet", LDM_SCHEMA, {"t_s": res.ldm["t_tag_s"], "range_m": res.ldm["range_m"]}))
    ids = res.exact.accel_ids
    acols = {"t_s": res.qflex["t_tag_s"]}
    for j, i in enumerate(ids):
        acols[f"{i}_m_s2"] = res.qflex["specific_force_m_s2"][:, j]
    out.append(write_table(run.sensors / "accel.parquet", accel_schema(ids), acols))
    out.append(write_json_atomic(run.sensors / "timing.json", res.timing))
    out.append(write_bench_alignment(run.sensors / "alignment.json", res.measured, res.site, "measured"))
    out.append(write_bench_alignment(run.truth / "alignment.json", res.exact, res.site, "exact"))
    if res.survey is not None:
        out.append(write_sled_survey(run.sensors / "sled_survey.json", res.survey))
    out.append(write_table(run.truth / "trajectory.parquet", TRAJECTORY_SCHEMA,
                           trajectory_table(res.trajectory, sled_cfg.truth_rate_hz)))
    err = res.imu["errors"]
    truth_doc = {
        "events_s": dict(res.trajectory.events),
        "facts": res.facts,
        "imu_errors": None if err is None else {
            "gyro_bias_rad_s": err.gyro_bias_rad_s, "accel_bias_m_s2": err.accel_bias_m_s2,
            "gyro_matrix": err.gyro_matrix, "accel_matrix": err.accel_matrix},
        "qflex_errors": {"bias_m_s2": res.qflex["bias_m_s2"], "scale_factor": res.qflex["scale_factor"]},
        "ldm_samples": int(len(res.ldm["t_s"])),
    }
    out.append(write_json_atomic(run.truth / "sled.json", truth_doc))
    return [str(p) for p in out]
