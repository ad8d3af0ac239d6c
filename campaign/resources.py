"""What a run will cost, estimated from the scenario before anything runs or is written.

A scenario can be valid field by field and still ask for more than the machine has (a tessellation
tolerance of a micrometre, a million sub-rays per pulse, map bins of a micrometre). `estimate(sc,
stages)` gives, per stage, the peak memory it is expected to need (bytes) and the field that drives
it; `check(sc, stages)` refuses a run whose largest item exceeds the limit, naming the estimate and
the field to change, so it fails in milliseconds instead of after minutes or with the machine
swapping. The figures are upper-bound models with stated per-element costs (measured on hdt1b,
docs/campaigns.md "Resource estimate"), not predictions to a percent.

The limit is HDTSIM_MEMORY_LIMIT_GB when set, else 80 % of the memory available now.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

from hdtsim.core.config import ConfigError

# per-element costs (bytes), upper bounds measured on hdt1b (2-core machine, 2026-12)
B_PER_SUBRAY_IN_FLIGHT = 96  # Dr.Jit ray and hit buffers + the float32/int32 hit arrays in numpy
B_PER_PULSE_RECORD = 400  # the scan's return, truth and pose tables held until written
B_PER_TRIANGLE = 1500  # OCC mesh, deviation samples, numpy/Mitsuba meshes (small at 2e-5 m: 1.3e6 tri, 2.1 GB)
B_PER_PIXEL_FRAME = 48  # digicam: radiance (float64), electrons, noise draws, 8-bit image, per frame of a batch
B_PER_MAP_BIN = 200  # hazard maps: elevation, counts, slope, roughness, cost, labels per trajectory
B_PER_TRAJECTORY_S = 400_000  # exact trajectory (knots, 1 kHz truth), IMU 400 Hz, LDM, Q-flex, per second
FIXED_B = 600 * 2**20  # interpreter, numpy, Mitsuba, CadQuery


@dataclass(frozen=True)
class Estimate:
    stage: str
    what: str
    bytes: float
    field: str  # the dotted field that drives it


def _record_s(sc) -> float:
    """An upper bound of the record length: static parts, the burn, the run at the slowest speed
    that covers the track (the coast decelerates at most to a third of the peak before braking),
    and the brake."""
    p, track = sc.sled.profile, sc.target.track
    burn = p.peak_speed_m_s / p.burn_accel_m_s2
    cruise = track.length_m / (p.peak_speed_m_s / 3.0)
    brake = p.peak_speed_m_s / p.brake_decel_m_s2
    return p.pre_release_s + p.post_rest_s + burn + cruise + brake + 10.0


def _hemisphere_triangles(sc) -> float:
    """Triangles of the tessellated spheres: edge e with chord sagitta e^2 / (8 r) = tolerance."""
    tol = sc.target.tessellation.tolerance_m
    gen = sc.target.generator
    radii = [h.radius_m for h in sc.target.hemispheres] + [lt.radius_m for lt in sc.target.lights] \
        + [gen.radius.r_max_m] * gen.count
    n = 0.0
    for r in radii:
        e = min(math.sqrt(8.0 * r * tol), r)
        n += 4.0 * math.pi * r * r / (e * e * math.sqrt(3.0) / 4.0)
    return n


def estimate(sc, stages: list[str] | None = None) -> list[Estimate]:
    stages = stages or ["target", "simulate", "scan", "digicam", "process", "validate"]
    out: list[Estimate] = []
    if "target" in stages or "scan" in stages or "digicam" in stages:
        n_tri = 2.0 * _hemisphere_triangles(sc) + 20_000  # x2: poles, monuments (measured on small)
        out.append(Estimate("target", f"{n_tri:.3g} triangles", n_tri * B_PER_TRIANGLE,
                            "target.tessellation.tolerance_m"))
    rec = _record_s(sc)
    out.append(Estimate("simulate", f"a record of up to {rec:.3g} s", rec * B_PER_TRAJECTORY_S * sc.sled.truth_rate_hz
                        / 1000.0, "sled.profile"))
    if "scan" in stages and sc.lidar.enabled:
        s = sc.lidar.scan
        per_frame = s.samples_per_line * s.lines_per_frame
        n_sub = sc.lidar.beam.n_subrays
        batch = sc.lidar.frames_per_batch * per_frame * n_sub * B_PER_SUBRAY_IN_FLIGHT
        out.append(Estimate("scan", f"{sc.lidar.frames_per_batch} frames x {per_frame} pulses x {n_sub} sub-rays "
                                    "in flight", batch, "lidar.beam.n_subrays"))
        window = rec if s.start_s is None or s.stop_s is None else max(s.stop_s - s.start_s, 0.0)
        window = min(window, rec)
        pulses = window * s.prf_hz
        out.append(Estimate("scan", f"{pulses:.3g} pulses recorded", pulses * B_PER_PULSE_RECORD, "lidar.scan.prf_hz"))
    if "digicam" in stages:
        c = sc.digicam.camera
        px = c.width_px * c.height_px
        out.append(Estimate("digicam", f"{sc.digicam.sampling.batch_frames} frames of {px} pixels",
                            sc.digicam.sampling.batch_frames * px * B_PER_PIXEL_FRAME, "digicam.sampling.batch_frames"))
    if "process" in stages:
        w = sc.target.wall
        length = w.count_along * (w.van.length_m + w.gap_along_m) + 20.0
        height = w.count_up * (w.van.height_m + w.gap_up_m) + 20.0
        b = sc.pipeline.hazards.bin_m
        bins = (length / b) * (height / b)
        out.append(Estimate("process", f"{bins:.3g} map bins of {b} m", bins * B_PER_MAP_BIN, "pipeline.hazards.bin_m"))
    return out


def memory_limit_bytes() -> tuple[float, str]:
    env = os.environ.get("HDTSIM_MEMORY_LIMIT_GB")
    if env:
        try:
            v = float(env)
            if math.isfinite(v) and v > 0:
                return v * 2**30, "HDTSIM_MEMORY_LIMIT_GB"
        except ValueError:
            pass
        raise ConfigError([("HDTSIM_MEMORY_LIMIT_GB", f"{env!r} is not a positive number of GiB")], source="environment")
    try:
        import psutil

        return 0.8 * psutil.virtual_memory().available, "80 % of the available memory"
    except Exception:  # noqa: BLE001 - psutil missing or unreadable /proc: fall back to a fixed bound
        return 16 * 2**30, "16 GiB (the available memory is unknown)"


def check(sc, stages: list[str] | None = None, limit_bytes: float | None = None) -> list[Estimate]:
    """The estimates; ConfigError naming the fields whose items exceed the limit."""
    est = estimate(sc, stages)
    limit, why = (limit_bytes, "the given limit") if limit_bytes is not None else memory_limit_bytes()
    bad = [e for e in est if e.bytes + FIXED_B > limit]
    if bad:
        raise ConfigError([(e.field, f"the {e.stage} stage would need about {(e.bytes + FIXED_B) / 2**30:.3g} GiB "
                                     f"({e.what}); the limit is {limit / 2**30:.3g} GiB ({why}): change this field "
                                     "or set HDTSIM_MEMORY_LIMIT_GB") for e in bad], source="resource estimate")
    return est
