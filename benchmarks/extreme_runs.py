"""Extreme-but-valid scenarios run end to end (issue 17): crashes, refusals, partial directories.

    .venv/bin/python benchmarks/extreme_runs.py [--only ID[,ID...]] [--list] [--timeout 600] [--keep DIR]

Each case is the built-in `small` (or `hdt1b`) with fields at their schema bounds (one at a time or a
few at once: fastest and slowest sled, 1 and many sub-rays, 1-pulse and 1-frame scans, tiny and huge
maps within the resource limit, no lights, no boards, rates at their ends, ...). Every case is first
checked to be valid (`load_scenario`); then it runs through the real CLI in a subprocess:
  full   `hdtsim run`  (every stage: target, simulate, scan, digicam, process, validate)
  scan   `hdtsim simulate` and `hdtsim scan` into two directories (target + simulate, target + scan)
  target `hdtsim target`
Each command is classified: ok (exit 0 and manifest.json written), refused (exit 2, one `error:` line:
the resource estimate or a run-time check such as a profile that does not fit the track), crash (a
traceback, exit 70, a signal), partial (exit 0 but no manifest.json), left_dir (exit 2 but a run
directory was left behind), hang (over --timeout). The peak resident memory of each command is
sampled (PSS of the process tree) and set beside the resource estimate's peak (campaign.resources.peak_bytes),
which must bound it.
HDTSIM_MEMORY_LIMIT_GB defaults to 16 here.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

RASTER_SMALL = ["lidar.scan.samples_per_line=50", "lidar.scan.lines_per_frame=25", "lidar.scan.line_period_s=0.04"]


@dataclass
class Case:
    id: str
    sets: list[str]
    mode: str = "full"  # full | scan | target
    base: str = "small"
    note: str = ""


CASES = [
    # ------------------------------------------------------------------ the sled
    Case("sled_fastest", ["sled.profile.peak_speed_m_s=120", "sled.profile.burn_accel_m_s2=300",
                          "sled.profile.brake_decel_m_s2=300", "sled.profile.edge_s=0.01"], "scan",
         note="peak 120 m/s at 30 g; 300 m/s does not fit a 420 m track"),
    Case("sled_slowest", ["sled.profile.peak_speed_m_s=1", "sled.profile.burn_accel_m_s2=0.5",
                          "sled.profile.brake_decel_m_s2=0.5", "sled.profile.coast_decel_m_s2=0",
                          "sled.profile.edge_s=0.01", "sled.profile.window_before_target_m=20",
                          "sled.profile.brake_start_after_target_m=2"] + RASTER_SMALL, "scan"),
    Case("sled_long_edges", ["sled.profile.burn_accel_m_s2=5", "sled.profile.edge_s=5",
                             "sled.profile.brake_decel_m_s2=30", "target.track.length_m=600"], "scan"),
    Case("sled_long_static_record", ["sled.profile.pre_release_s=600", "sled.profile.post_rest_s=600"], "scan"),
    Case("rates_max", ["sled.knot_rate_hz=10000", "sled.truth_rate_hz=10000", "instruments.imu.rate_hz=10000",
                       "instruments.qflex.rate_hz=20000", "instruments.ldm.rate_hz=10000",
                       "instruments.imu.quadrature_nodes=16"], "scan"),
    Case("rates_min", ["sled.knot_rate_hz=100", "sled.truth_rate_hz=1", "instruments.imu.rate_hz=1",
                       "instruments.qflex.rate_hz=1", "instruments.ldm.rate_hz=1",
                       "instruments.imu.quadrature_nodes=2"], "full"),
    Case("no_vibration", ["sled.attitude.rotation_modes=[]", "sled.attitude.translation_modes=[]",
                          "sled.track_deviation.lateral_rms_mm=0", "sled.track_deviation.vertical_rms_mm=0"], "full"),
    Case("vibration_max",
         ["sled.attitude.rotation_modes=[{frequency_hz: 150, axis: 0, rms: 100, damping_ratio: 0.001}]",
                           "sled.attitude.translation_modes=[{frequency_hz: 0.1, axis: 1, rms: 100}]",
                           "sled.attitude.vibration_cutoff_hz=200", "sled.attitude.pitch_per_accel_mrad_per_m_s2=5",
                           "sled.attitude.yaw_per_accel_mrad_per_m_s2=-5"], "scan"),
    Case("track_deviation_max", ["sled.track_deviation.lateral_rms_mm=1000",
                                 "sled.track_deviation.vertical_rms_mm=1000",
                                 "sled.track_deviation.min_wavelength_m=1",
                                 "sled.track_deviation.max_wavelength_m=10000"], "scan"),
    Case("instrument_errors_max", ["instruments.imu.gyro.turn_on_bias_deg_per_h=10000",
                                   "instruments.imu.gyro.bias_instability_deg_per_h=10000",
                                   "instruments.imu.gyro.angle_random_walk_deg_per_sqrt_h=100",
                                   "instruments.imu.accel.turn_on_bias_ug=100000",
                                   "instruments.imu.accel.velocity_random_walk_ug_per_sqrt_hz=100000",
                                   "instruments.imu.flicker_band_s=[0.01, 1000000]",
                                   "instruments.ldm.noise_sigma_m=10", "instruments.qflex.bias_ug=1000000",
                                   "sled.alignment_errors.orientation_sigma_mrad=100",
                                   "sled.survey.bench_orientation_sigma_mrad=100"] + RASTER_SMALL, "full"),
    Case("time_tag_jitter_max", ["instruments.timing.time_tag_sigma_s=1e-4"] + RASTER_SMALL, "full",
         note="1 s of jitter (accepted before) crashed the pipeline: pipeline/chain.py:211"),
    Case("gps_ends", ["instruments.timing.gps_week=10000", "instruments.timing.release_gps_s=604799.9",
                      "sled.site.latitude_deg=90", "sled.site.longitude_deg=-180", "sled.site.height_m=9000",
                      "sled.site.track_azimuth_deg=-360", "sled.site.release_utc=9999-12-31T23:59:59Z"], "full"),
    # ------------------------------------------------------------------ the LIDAR
    Case("one_subray_no_divergence", ["lidar.beam.n_subrays=1", "lidar.beam.divergence_mrad=0"], "full"),
    Case("many_subrays", ["lidar.beam.n_subrays=9919", "lidar.beam.divergence_mrad=100", "lidar.frames_per_batch=1",
                          "lidar.scan.samples_per_line=10", "lidar.scan.lines_per_frame=10",
                          "lidar.scan.prf_hz=1000", "lidar.scan.line_period_s=0.01"], "scan"),
    Case("prf_max", ["lidar.scan.prf_hz=1000000", "lidar.scan.samples_per_line=1000", "lidar.scan.lines_per_frame=500",
                     "lidar.scan.line_period_s=0.001", "lidar.beam.n_subrays=1", "lidar.scan.start_s=5",
                     "lidar.scan.stop_s=8"], "scan"),
    Case("one_pulse_per_second", ["lidar.scan.prf_hz=1", "lidar.scan.samples_per_line=1",
                                  "lidar.scan.lines_per_frame=1",
                                  "lidar.scan.line_period_s=1"], "full"),
    Case("one_frame_scan", ["lidar.scan.start_s=8.0", "lidar.scan.stop_s=8.6"], "full"),
    Case("raster_max", ["lidar.scan.fov_az_deg=10", "lidar.scan.fov_el_deg=10", "lidar.scan.samples_per_line=1000",
                        "lidar.scan.lines_per_frame=500", "lidar.scan.line_period_s=0.125"], "scan",
         note="one 62.5 s frame: longer than the measurement window"),
    Case("raster_tiny", ["lidar.scan.fov_az_deg=1e-6", "lidar.scan.fov_el_deg=1e-6", "lidar.scan.center_az_deg=45",
                         "lidar.scan.center_el_deg=-45", "lidar.scan.mirror_jitter_urad=10000",
                         "lidar.scan.encoder_noise_urad=10000"], "scan"),
    Case("waveform_finest", ["lidar.waveform.bin_ns=0.1", "lidar.waveform.pulse_fwhm_ns=0.2",
                             "lidar.waveform.max_returns=15", "lidar.waveform.timing=leading_edge",
                             "lidar.waveform.mode=last"] + RASTER_SMALL, "scan"),
    Case("waveform_coarsest", ["lidar.waveform.bin_ns=500", "lidar.waveform.pulse_fwhm_ns=1000",
                               "lidar.waveform.timing=peak", "lidar.waveform.range_noise_m=100"], "scan"),
    Case("all_noise_triggers", ["lidar.waveform.threshold_w=1e-300", "lidar.waveform.noise_power_w=1000",
                                "lidar.waveform.max_returns=15"] + RASTER_SMALL, "scan"),
    Case("fog_no_returns", ["lidar.radiometry.atmosphere_extinction_per_km=1000"] + RASTER_SMALL, "full"),
    Case("power_ends", ["lidar.radiometry.peak_power_w=1e9", "lidar.radiometry.receiver_aperture_diameter_m=10",
                        "lidar.waveform.max_range_m=100000", "lidar.waveform.min_range_m=0",
                        "lidar.wavelength_nm=20000"] + RASTER_SMALL, "scan"),
    Case("lidar_off", ["lidar.enabled=false"], "full"),
    Case("mesh_hemispheres_coarse", ["lidar.hemisphere_mode=mesh", "target.tessellation.tolerance_m=0.1",
                                     "target.tessellation.angular_tolerance_rad=1.5"], "scan"),
    # ------------------------------------------------------------------ the target
    Case("no_lights", ["target.lights=[]"], "full"),
    Case("no_boards", ["target.boards=[]", "target.hemispheres=[]"], "full"),
    Case("rock_field_many", ["target.generator.count=500", "target.generator.radius.r_min_m=0.02",
                             "target.generator.radius.r_max_m=0.05", "target.generator.min_spacing_m=0",
                             "target.generator.edge_margin_m=0", "target.generator.max_attempts=590000"], "scan"),
    Case("largest_hemisphere", ["target.wall.count_up=4",
                                "target.boards=[{id: A, corner_m: [0.5, 0.5], width_m: 10.6, height_m: 10.6}]",
                                "target.hemispheres=[{board: A, center_m: [5.3, 5.3], radius_m: 5}]",
                                "target.lights=[{id: W, position_m: [0.5, 11.0, 0.5]}]"], "scan"),
    Case("tessellation_fine", ["target.tessellation.tolerance_m=0.001",
                               "target.tessellation.angular_tolerance_rad=0.05"],
         "target"),
    Case("track_longest", ["target.track.length_m=20000", "target.track.monument_spacing_m=1.0",
                           "target.track.marker_spacing_m=1.0"], "scan"),
    Case("wall_largest", ["target.wall.count_along=50", "target.wall.count_up=10", "target.wall.gap_along_m=100",
                          "target.boards=[]", "target.hemispheres=[]", "target.lights=[]",
                          "target.track.length_m=20000"], "target"),
    Case("light_far_in_front", ["target.lights.6.position_m=[1.0, 1.0, 5000]"], "full"),
    Case("light_sizes", ["target.lights.0.radius_m=1", "target.lights.0.position_m=[1.1, 1.1, 1.1]",
                         "target.lights.1.radius_m=0.0011", "target.lights.1.radiance_w_per_m2_sr=1e8"], "full"),
    # ------------------------------------------------------------------ the digicam
    Case("camera_smallest", ["digicam.camera.width_px=16", "digicam.camera.height_px=16",
                             "digicam.calibration.n_views=3"], "full"),
    Case("camera_largest_one_frame", ["digicam.camera.width_px=8192", "digicam.camera.height_px=8192",
                                      "digicam.sampling.batch_frames=1", "digicam.sequence.max_frames=1",
                                      "digicam.calibration.n_views=0", "lidar.enabled=false"], "full"),
    Case("digicam_sampling_max", ["digicam.sampling.samples_axis_small=64", "digicam.sampling.samples_axis_max=64",
                                  "digicam.sampling.samples_axis_large=32", "digicam.sampling.max_subframes=256",
                                  "digicam.sampling.batch_frames=256", "digicam.exposure.exposure_s=0.0333",
                                  "digicam.sequence.max_frames=60", "lidar.enabled=false"], "full"),
    Case("digicam_fast_and_many", ["digicam.sequence.fps_hz=1000", "digicam.exposure.exposure_s=0.0005",
                                   "digicam.sequence.max_frames=3000", "digicam.sequence.frames_before_led=1000",
                                   "lidar.enabled=false"], "full"),
    # ------------------------------------------------------------------ the pipeline
    Case("map_fine", ["pipeline.hazards.bin_m=0.1", "pipeline.hazards.lander_diameter_m=3"] + RASTER_SMALL, "full"),
    Case("map_coarse", ["pipeline.hazards.bin_m=100", "pipeline.hazards.lander_diameter_m=100",
                        "pipeline.hazards.margin_m=100"] + RASTER_SMALL, "full"),
    Case("pipeline_ints_max", ["pipeline.attitude.max_loops=1000", "pipeline.attitude.min_lights=1000",
                               "pipeline.hazards.lts_steps=50", "pipeline.hazards.min_samples_per_bin=1000000",
                               "pipeline.calibration.min_views=100"] + RASTER_SMALL, "full"),
    Case("pipeline_lsq_strict", ["pipeline.hazards.robust=lsq", "pipeline.hazards.min_disc_coverage=1.0",
                                 "pipeline.hazards.max_data_gap_m=0",
                                 "pipeline.hazards.height_window_m=[-10000, 10000]",
                                 "pipeline.navigation.filter_rate_hz=0.1", "pipeline.navigation.output_rate_hz=10000"]
         + RASTER_SMALL, "full"),
]


def check_cases(cases: list[Case]) -> dict[str, str]:
    """Why each case is not valid (empty when it is): every case must pass validation."""
    from hdtsim.campaign.resources import check
    from hdtsim.campaign.scenario import load_scenario
    from hdtsim.core.config import ConfigError

    bad = {}
    for c in cases:
        try:
            sc = load_scenario(c.base, c.sets)
            stages = {"full": None, "scan": ["simulate", "scan"], "target": ["target"]}[c.mode]
            check(sc, stages)
        except ConfigError as exc:
            bad[c.id] = str(exc)
    return bad


class PeakRss:
    """Peak memory of a process and its children, sampled every 0.1 s: the sum of their proportional set
    sizes (PSS: shared pages split among the processes that map them, so the fork pool of the report's
    figures is not counted twice), or of their resident sizes where PSS cannot be read."""

    def __init__(self, pid: int):
        import psutil

        self.proc = psutil.Process(pid)
        self.peak = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        import psutil

        def mem(p):
            try:
                return p.memory_full_info().pss
            except (psutil.AccessDenied, AttributeError):
                return p.memory_info().rss

        while not self._stop.is_set():
            try:
                total = mem(self.proc) + sum(mem(c) for c in self.proc.children(recursive=True))
                self.peak = max(self.peak, total)
            except psutil.Error:
                pass
            time.sleep(0.1)

    def stop(self) -> int:
        self._stop.set()
        self._t.join()
        return self.peak


def run_command(args: list[str], out: Path, timeout_s: int, env: dict) -> dict:
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "hdtsim", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, errors="replace", env=env)
    rss = PeakRss(proc.pid)
    try:
        so, se = proc.communicate(timeout=timeout_s)
        hang = False
    except subprocess.TimeoutExpired:
        proc.kill()
        so, se = proc.communicate()
        hang = True
    peak = rss.stop()
    dt = time.perf_counter() - t0
    rc = proc.returncode
    has_manifest = (out / "manifest.json").exists()
    if hang:
        kind = "hang"
    elif "Traceback" in se or "Traceback" in so or rc == 70 or rc < 0 or rc >= 128:
        kind = "crash"
    elif rc == 0:
        kind = "ok" if has_manifest else "partial"
    elif rc == 2:
        lines = se.splitlines()
        clean = bool(lines) and lines[0].startswith("error: ") and sum(x.startswith("error:") for x in lines) == 1
        kind = ("left_dir" if out.exists() else "refused") if clean else "unclean_error"
    else:
        kind = "other"
    return {"command": args[0], "rc": rc, "kind": kind, "s": round(dt, 1), "peak_rss_mib": round(peak / 2**20),
            "stderr": se[-1500:], "stdout_tail": so[-300:]}


def run_case(c: Case, root: Path, timeout_s: int, env: dict) -> dict:
    from hdtsim.campaign.resources import estimate, peak_bytes
    from hdtsim.campaign.scenario import load_scenario

    sc = load_scenario(c.base, c.sets)
    sets = [x for s in c.sets for x in ("--set", s)]
    cmds = {"full": [["run"]], "scan": [["simulate"], ["scan"]], "target": [["target"]]}[c.mode]
    results = []
    for cmd in cmds:
        out = root / c.id / cmd[0]
        args = [*cmd, c.base, "--out", str(out), *sets] + (["--quiet"] if cmd[0] == "run" else [])
        stages = {"run": None, "simulate": ["target", "simulate"], "scan": ["target", "scan"],
                  "target": ["target"]}[cmd[0]]
        est = max(b for b, _ in peak_bytes(estimate(sc, stages)))
        r = run_command(args, out, timeout_s, env)
        r["estimate_mib"] = round(est / 2**20)
        results.append(r)
    return {"id": c.id, "mode": c.mode, "note": c.note, "results": results}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="", help="comma-separated case ids")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--timeout", type=int, default=600, help="seconds per command")
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    a = ap.parse_args(argv)
    cases = [c for c in CASES if not a.only or c.id in a.only.split(",")]
    if a.list:
        for c in cases:
            print(f"{c.id:28s} {c.mode:6s} {' '.join(c.sets)}")
        return 0
    os.environ.setdefault("HDTSIM_MEMORY_LIMIT_GB", "16")
    bad = check_cases(cases)
    if bad:
        for k, v in bad.items():
            print(f"INVALID CASE {k}: {v}")
        return 2
    root = Path(tempfile.mkdtemp(prefix="hdtsim_extreme_")) if a.keep is None else a.keep
    root.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "HDTSIM_CACHE": str(root / "cache")}
    all_results = []
    t0 = time.perf_counter()
    for c in cases:
        r = run_case(c, root, a.timeout, env)
        all_results.append(r)
        for x in r["results"]:
            over = " ESTIMATE EXCEEDED" if x["peak_rss_mib"] > x["estimate_mib"] else ""
            print(f"{c.id:28s} {x['command']:8s} {x['kind']:9s} rc={x['rc']:<4} {x['s']:7.1f} s "
                  f"peak {x['peak_rss_mib']:6d} MiB (estimate {x['estimate_mib']} MiB){over}", flush=True)
            if x["kind"] not in ("ok",):
                print("    " + x["stderr"].strip().replace("\n", "\n    ")[-1500:], flush=True)
    from collections import Counter

    counts = Counter(x["kind"] for r in all_results for x in r["results"])
    over = sum(x["peak_rss_mib"] > x["estimate_mib"] for r in all_results for x in r["results"])
    print(f"\n{len(cases)} extreme scenarios, {sum(len(r['results']) for r in all_results)} commands, "
          f"{time.perf_counter() - t0:.0f} s: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
          + f"; peak memory above the estimate: {over}")
    if a.json:
        a.json.write_text(json.dumps(all_results, indent=1))
    if a.keep is None:
        shutil.rmtree(root, ignore_errors=True)
    return 0 if set(counts) <= {"ok", "refused"} and not over else 1


if __name__ == "__main__":
    sys.exit(main())
