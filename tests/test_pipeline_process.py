"""The chain on a run directory (pipeline.process): digicam reading pieces on constructed frames, a
simulate-only run (what is skipped and why, FLIGHT-TRUTH against the LDM), the CLI, and (slow) a
whole small run with the LIDAR and the digicam: TRUTH-TRUTH against the LDM and against the exact
trajectory (read here only to grade)."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.core.rundir import RunDir
from hdtsim.core.schemas import read_table
from hdtsim.core.sensors import TRAJECTORY_SCHEMA, read_sled_survey
from hdtsim.pipeline.config import DigicamReadConfig
from hdtsim.pipeline.digicam import detect_led, drop_led_centroids, frame_times, interpolate_fixes, led_blob
from hdtsim.pipeline.io import PRODUCT_ATTITUDE_FRAMES, read_ldm, read_measured_alignment, read_survey, read_trajectory


# ------------------------------------------------------------------------------------ pieces
def _frame(lights, led: bool):
    img = np.full((120, 160), 4, np.uint8)
    for x, y in lights:
        cv2.circle(img, (x, y), 2, 255, -1)
    if led:
        cv2.circle(img, (30, 90), 22, 255, -1)
    return img


def test_led_frame_timing_and_led_centroids_dropped():
    lights = [(100, 20), (140, 60), (35, 88)]  # the last one lies under the LED's disk
    lit = [False, False, False, True, True, False, False]
    frames = [_frame(lights, on) for on in lit]
    cfg = DigicamReadConfig(led_min_area_px=500)
    blobs = [led_blob(f, cfg) for f in frames]
    led = detect_led(blobs, cfg)
    assert led.frame == 3 and led.lit.tolist() == lit
    l, t, w, h = led.bbox
    assert abs(l + w / 2 - 30) < 1.5 and abs(t + h / 2 - 90) < 1.5
    xy = np.array([[100.0, 20.0], [30.0, 90.0], [140.0, 60.0]])
    assert drop_led_centroids(xy, led.bbox, 3.0).tolist() == [True, False, True]
    t = frame_times(7, led.frame, 12.5, 30.0)
    assert np.isnan(t[:3]).all()
    np.testing.assert_allclose(t[3:], 12.5 + np.arange(4) / 30.0)
    assert np.isnan(frame_times(4, None, 1.0, 30.0)).all()
    # a region that excludes the LED finds none
    none = detect_led([led_blob(f, cfg.model_copy(update={"led_region_px": (80, 0, 160, 60)})) for f in frames], cfg)
    assert none.frame is None and not none.lit.any()


def test_interpolate_fixes_respects_gaps_and_invalid_fixes():
    tf = np.array([0.0, 0.01, 0.02, 0.2, 0.21])
    pf = np.column_stack([tf * 10, tf * 0, tf * 0 + 1])
    pf[4] = np.nan
    out = interpolate_fixes(tf, pf, np.array([-0.1, 0.005, 0.02, 0.1, 0.205, np.nan]), 0.05)
    np.testing.assert_allclose(out[1], [0.05, 0, 1])
    np.testing.assert_allclose(out[2], [0.2, 0, 1])
    assert np.isnan(out[[0, 3, 4, 5]]).all()


# ------------------------------------------------------------------------------------ run helpers
def _range_check(run: RunDir, name: str) -> float:
    """Largest |range(retro(t)) - LDM range| at the product's samples: the product's bench position
    with its attitude and the measured retro lever arm reproduces the LDM ranges."""
    traj = read_trajectory(run.products / f"traj_{name}.parquet")
    t_ldm, r_ldm = read_ldm(run)
    retro = read_measured_alignment(run).poses["retro"].translation_m
    c = read_survey(run).select("ldm_range_centre").xyz_m[0]
    p = traj.position_m + traj.rotation.apply(np.tile(retro, (len(traj.t), 1)))
    idx = np.searchsorted(t_ldm, traj.t)
    assert np.allclose(t_ldm[idx], traj.t)
    return float(np.abs(np.linalg.norm(p - c, axis=1) - r_ldm[idx]).max())


def _exact_errors(run: RunDir, name: str) -> tuple[float, float]:
    """Position RMS (m) and attitude RMS (rad) of a product against truth/trajectory.parquet (grading)."""
    d = read_table(run.truth / "trajectory.parquet", TRAJECTORY_SCHEMA)
    est = read_trajectory(run.products / f"traj_{name}.parquet")
    t = est.t
    px = np.column_stack([np.interp(t, d["t_s"], d[f"{a}_m"]) for a in "xyz"])
    from scipy.spatial.transform import Slerp

    Rt = Slerp(d["t_s"], Rotation.from_quat(np.column_stack([d[q] for q in ("qx", "qy", "qz", "qw")])))(t)
    pos = np.sqrt(np.mean(np.sum((est.position_m - px) ** 2, axis=1)))
    att = np.sqrt(np.mean((est.rotation * Rt.inv()).magnitude() ** 2))
    return float(pos), float(att)


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory, small_scenario):
    from hdtsim.campaign.runner import run_scenario

    res = run_scenario(small_scenario, tmp_path_factory.mktemp("proc_sim"), stages=["simulate", "process"])
    return res


def test_simulate_only_run_skips_what_it_lacks_and_flight_truth_follows_the_ldm(sim_run):
    run = sim_run.run
    out = sim_run.extra["process"]
    assert "digicam" in out["skipped"]["truth_truth"] and "truth_truth" not in sim_run.context["process"].trajectories
    assert "lidar" in out["skipped"]["points_flight_truth"]
    for f in ("traj_flight.parquet", "traj_flight_truth.parquet", "process.json"):
        assert (run.products / f).exists(), f
    assert not (run.products / "points_flight_truth.parquet").exists()
    assert not (run.products / "traj_truth_truth.parquet").exists()
    # FLIGHT-TRUTH's position is the LDM's: the ranges are reproduced (the intersection is exact)
    assert _range_check(run, "flight_truth") < 1e-6
    # the flight trajectory starts at the surveyed rest pose
    fl = read_trajectory(run.products / "traj_flight.parquet")
    s = read_sled_survey(run.sensors / "sled_survey.json")
    np.testing.assert_allclose(fl.position_m[0], s.T_mrf_bench.translation_m, atol=1e-9)
    assert (fl.rotation[0] * s.T_mrf_bench.rotation.inv()).magnitude() < 1e-9
    # grading (truth read by the test only): LDM position to a few cm, IMU attitude sub-mrad
    pos, att = _exact_errors(run, "flight_truth")
    assert pos < 0.06 and att < 1e-3
    doc = json.loads((run.products / "process.json").read_text())
    assert doc["skipped"] == out["skipped"] and "truth_position" in doc["timings_s"]
    m = run.read_manifest()
    assert "process" in m["extra"]["stages_run"] and m["extra"]["process"]["timings_s"]["flight"] > 0


def test_cli_process_reads_the_manifest_config(sim_run):
    from typer.testing import CliRunner

    from hdtsim.campaign.cli import app

    run = sim_run.run
    r = CliRunner().invoke(app, ["process", str(run.root), "--quiet", "--set", "pipeline.trajectories=[flight]",
                                 "--set", "pipeline.motion_correct=[]"])
    assert r.exit_code == 0, r.output
    m = run.read_manifest()
    assert "process" in m["stages"] and m["config"]["pipeline"]["trajectories"] == ["flight"]
    assert m["timings_s"]["process.flight"] > 0
    bad = CliRunner().invoke(app, ["process", str(run.root), "--set", "pipeline.hazards.bin_m=-1"])
    assert bad.exit_code == 2 and "pipeline.hazards.bin_m" in bad.output
    bad = CliRunner().invoke(app, ["process", str(run.root), "--set", "sled.x=1"])
    assert bad.exit_code == 2


# ------------------------------------------------------------------------------------ whole small run
@pytest.mark.slow
def test_whole_small_run_truth_truth(tmp_path):
    from hdtsim.campaign.runner import run_scenario, stage_names
    from hdtsim.campaign.scenario import load_scenario

    sc = load_scenario("small", ["digicam.sequence.max_frames=60", "digicam.calibration.n_views=6"])
    stages = [s for s in ("simulate", "scan", "digicam", "process") if s in stage_names()]
    res = run_scenario(sc, tmp_path / "run", stages=stages)
    run = res.run
    out = res.extra["process"]
    assert out["skipped"] == {}, out["skipped"]
    for f in ("calibration.json", "attitude_frames.parquet", "traj_truth_truth.parquet", "traj_flight.parquet",
              "traj_flight_truth.parquet", "points_truth_truth.parquet", "maps_truth_truth.npz",
              "site_truth_truth.json", "points_flight_truth.parquet", "maps_flight_truth.npz", "process.json"):
        assert (run.products / f).exists(), f
    cal = json.loads((run.products / "calibration.json").read_text())
    assert cal["n_used"] >= 5 and cal["rms_px"] < 0.3 and abs(cal["hfov_deg"] - 12.0) < 0.1
    af = read_table(run.products / "attitude_frames.parquet", PRODUCT_ATTITUDE_FRAMES)
    led_truth = res.context["digicam"].led_frame
    assert out["summary"]["digicam"]["led_frame"] == led_truth
    assert np.isnan(af["t_s"][:led_truth]).all() and not af["solved"][:led_truth].any()
    timed = np.isfinite(af["t_s"])
    assert af["solved"][timed].mean() > 0.9 and np.nanmedian(af["rms_px"]) < 0.5
    np.testing.assert_allclose(np.diff(af["t_s"][timed]), 1 / 30.0, atol=1e-12)
    # the frame-time offset (digicam.frame_timing, default estimate_offset) against the simulated camera's:
    # the LED frame's mid-exposure minus the LED time; the estimate absorbs the LDM noise and the survey's
    # along-track errors (1 cm is 0.17 ms at 60 m/s): measured 0.64 ms off here, the bound 1.5 ms
    schema_meta = pq.read_schema(run.products / "attitude_frames.parquet").metadata
    meta = {k.decode(): v.decode() for k, v in schema_meta.items()}
    tr = pq.read_table(run.truth / "digicam_truth.parquet", columns=["frame_index", "t_s"]).to_pydict()
    t_led = float(json.loads((run.sensors / "timing.json").read_text())["led_activation_t_s"])
    true_dt = tr["t_s"][tr["frame_index"].index(led_truth)] - t_led
    est = out["summary"]["digicam"]["frame_timing"]
    assert meta["hdtsim.frame_timing"] == est["method"] == "estimate_offset"
    assert float(meta["hdtsim.frame_time_offset_s"]) == est["frame_time_offset_s"]
    assert abs(est["frame_time_offset_s"] - true_dt) < 1.5e-3, (est, true_dt)
    np.testing.assert_allclose(af["t_s"][led_truth], t_led + float(meta["hdtsim.frame_time_offset_s"]), atol=1e-9)
    # TRUTH-TRUTH position is the LDM's, with the digicam attitude in the lever arm
    assert _range_check(run, "truth_truth") < 1e-6
    pos, att = _exact_errors(run, "truth_truth")
    assert pos < 0.05 and att < 3e-3
