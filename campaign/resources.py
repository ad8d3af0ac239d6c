"""What a run will cost, estimated from the scenario before anything runs or is written.

A scenario can be valid field by field and still ask for more than the machine has (a tessellation
tolerance of a micrometre, a million sub-rays per pulse, map bins of a micrometre). `estimate(sc,
stages)` gives, per stage, the peak memory it is expected to need (bytes) and the field that drives
it; `check(sc, stages)` refuses a run whose peak exceeds the limit, naming the estimate and the
field to change, so it fails in milliseconds instead of after minutes or with the machine swapping.
A stage's peak is its own item plus what the runner holds while it runs (`peak_bytes`): the fixed
part, the target (held from the first stage on) and the sled's record (the motion every optical stage
uses). The figures are upper-bound models with stated per-element costs, measured with
benchmarks/extreme_runs.py (docs/limits.md), not predictions to a percent.

The limit is HDTSIM_MEMORY_LIMIT_GB when set, else 80 % of the memory available now.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

from hdtsim.core.config import ConfigError
from hdtsim.lidarsim.config import pulses_per_batch

# per-element costs (bytes), upper bounds measured on small and hdt1b (2-core machine, 2026-12)
B_PER_SUBRAY_IN_FLIGHT = 96  # Dr.Jit ray and hit buffers + the float32/int32 hit arrays in numpy
# the scan's per-pulse poses, return, truth and pose tables held until written (1 MHz over 3.5 s: 0.9 kB)
B_PER_PULSE_RECORD = 1000
B_PER_TRIANGLE = 1500  # OCC mesh, deviation samples, numpy/Mitsuba meshes (small at 2e-5 m: 1.3e6 tri, 2.1 GB)
# digicam: per pixel of the image (the ray grid and its Jacobian, radiance, the PSF's FFT, electrons, noise
# draws, the 8-bit frame: one 8192 x 8192 frame peaked at 11.9 GiB, 180 B a pixel), and per pixel of every
# further frame of a batch (a 60-frame batch of 720 x 480 stayed under 0.9 GiB in all)
B_PER_PIXEL = 200
B_PER_PIXEL_FRAME = 16
B_PER_MAP_BIN = 200  # hazard maps: elevation, counts, slope, roughness, cost, labels per trajectory
# the plane fit over the lander disc holds (bins x disc bins) arrays: heights, weights, residuals,
# ranks (argsort twice), the plane, the highest/lowest samples and their offsets (about 12 x 8 B)
B_PER_DISC_ELEMENT = 100
# The sled's record, per second, split by rate (peak resident memory of simulate_sled over a 314 s record,
# each rate raised in turn; 1.9 MB/s at the defaults, which these sum to 3.0 MB/s): the quintic and rotation
# splines through the knots with their vibration and track-deviation draws (2.1 kB a knot), the IMU's
# Gauss-Legendre quadrature (sensor kinematics at every node: 560 B a node), the accelerometers (200 B a
# sample of all six), the truth table and the LDM
B_PER_KNOT = 2200
B_PER_IMU_NODE = 560
B_PER_QFLEX_SAMPLE = 200  # of the six default accelerometers together (scaled by their number)
B_PER_TRUTH_SAMPLE = 100
B_PER_LDM_SAMPLE = 100
B_PER_CAL_RADIANCE_PX = 8  # digicam calibration: a view's float32 radiance and its cache copy, per pixel
B_PER_CAL_RAY = 80  # digicam calibration: one wavefront of W x H x n^2 rays (Dr.Jit + the float64 radiance)
MAX_WAVEFRONT = 2**31  # Dr.Jit indexes a wavefront with 32-bit integers
TRIANGLES_PER_MONUMENT = 64  # a 2 mm disc: two caps and a band
# the report's figures are drawn in forked workers, one per CPU (validation/html.py): each one's private
# pages (matplotlib, the figure's arrays) come on top of the parent (full small runs: +0.2-0.5 GiB with 2)
B_PER_FIGURE_WORKER = 300 * 2**20
FIXED_B = 700 * 2**20  # interpreter, numpy, scipy, Mitsuba, CadQuery (`hdtsim simulate` on small: 0.73 GiB)


@dataclass(frozen=True)
class Estimate:
    stage: str
    what: str
    bytes: float
    field: str  # the dotted field that drives it


def _events(sc) -> dict[str, float]:
    from hdtsim.campaign.scenario import profile_events

    return profile_events(sc)[0]


def _record_s(sc) -> float:
    """The record's length: the static parts and the profile's run to rest (a validated scenario's
    profile fits its track), plus a second of knot rounding. Without a profile (a bare model): an
    upper bound from the burn, the run at a third of the peak speed over the track, and the brake."""
    p, track = sc.sled.profile, sc.target.track
    ev = _events(sc)
    if "rest" in ev:
        return p.pre_release_s + ev["rest"] + p.post_rest_s + 1.0
    burn = p.peak_speed_m_s / p.burn_accel_m_s2
    cruise = track.length_m / (p.peak_speed_m_s / 3.0)
    brake = p.peak_speed_m_s / p.brake_decel_m_s2
    return p.pre_release_s + p.post_rest_s + burn + cruise + brake + 10.0


def _scan_window_s(sc, rec: float) -> float:
    """The scan's window (lidarsim.simulate.scan_window): start_s/stop_s, else the measurement window,
    clipped to the record; plus one frame (the raster runs to the end of a frame)."""
    s, p, ev = sc.lidar.scan, sc.sled.profile, _events(sc)
    r0, r1 = -p.pre_release_s, rec - p.pre_release_s
    t0 = s.start_s if s.start_s is not None else ev.get("window_start", r0)
    t1 = s.stop_s if s.stop_s is not None else ev.get("window_end", r1)
    frame = s.lines_per_frame * s.line_period_s + s.frame_retrace_s
    return max(min(t1, r1) - max(t0, r0), 0.0) + frame


def _sphere_triangles(r: float, tol: float, ang: float) -> float:
    """Triangles of a tessellated sphere of radius r: edge e with chord sagitta e^2 / (8 r) = tolerance,
    and at most the angular tolerance (e <= r ang) and the radius."""
    e2 = min(8.0 * r * tol, r * r, (r * ang) ** 2)
    return 4.0 * math.pi * r * r / (max(e2, 1e-300) * math.sqrt(3.0) / 4.0)


def _hemisphere_triangles(sc) -> float:
    """Triangles of the tessellated spheres (hemispheres, generated rocks at the largest radius, lights)."""
    tess = sc.target.tessellation
    tol, ang = tess.tolerance_m, tess.angular_tolerance_rad
    gen = sc.target.generator
    n = sum(_sphere_triangles(h.radius_m, tol, ang) for h in sc.target.hemispheres)
    n += sum(_sphere_triangles(lt.radius_m, tol, ang) for lt in sc.target.lights)
    n += gen.count * _sphere_triangles(gen.radius.r_max_m, tol, ang)
    return n


def _other_triangles(sc) -> float:
    """Monuments, boards, vans, rails, poles (measured on small: about 20 000 besides the monuments)."""
    tr = sc.target.track
    return 20_000 + TRIANGLES_PER_MONUMENT * (tr.length_m / tr.monument_spacing_m + 1) + 12 * len(sc.target.boards)


def estimate(sc, stages: list[str] | None = None) -> list[Estimate]:
    stages = stages or ["target", "simulate", "scan", "digicam", "process", "validate"]
    out: list[Estimate] = []
    if "target" in stages or "scan" in stages or "digicam" in stages:
        n_tri = 2.0 * _hemisphere_triangles(sc) + _other_triangles(sc)  # x2: measured on small
        out.append(Estimate("target", f"{n_tri:.3g} triangles", n_tri * B_PER_TRIANGLE,
                            "target.tessellation.tolerance_m"))
    rec = _record_s(sc)
    if any(s in stages for s in ("simulate", "scan", "digicam")):  # the optical stages build the motion too
        ins = sc.instruments
        rates = {"sled.knot_rate_hz": B_PER_KNOT * sc.sled.knot_rate_hz,
                 "instruments.imu.rate_hz": B_PER_IMU_NODE * ins.imu.quadrature_nodes * ins.imu.rate_hz,
                 "instruments.qflex.rate_hz": B_PER_QFLEX_SAMPLE * ins.qflex.rate_hz
                 * len(sc.sled.bench.accelerometers) / 6.0,
                 "sled.truth_rate_hz": B_PER_TRUTH_SAMPLE * sc.sled.truth_rate_hz,
                 "instruments.ldm.rate_hz": B_PER_LDM_SAMPLE * ins.ldm.rate_hz}
        per_s = sum(rates.values())
        top = max(rates, key=rates.get)
        # at the default rates the record's length (the profile's) is the field to change
        field = "sled.profile" if per_s < 4e6 else top
        out.append(Estimate("simulate", f"a record of {rec:.3g} s at {per_s / 1e6:.3g} MB/s", rec * per_s, field))
    if "scan" in stages and sc.lidar.enabled:
        s = sc.lidar.scan
        per_frame = s.samples_per_line * s.lines_per_frame
        n_sub = sc.lidar.beam.n_subrays
        # a batch: frames_per_batch whole frames, cut to at most max_subrays_per_batch sub-rays (whole
        # pulses: lidarsim.config.pulses_per_batch, the scan's own rule)
        frames_pulses = sc.lidar.frames_per_batch * per_frame
        budget_pulses = pulses_per_batch(sc.lidar, n_sub)
        in_flight = min(frames_pulses, budget_pulses)
        batch = in_flight * n_sub * B_PER_SUBRAY_IN_FLIGHT
        out.append(Estimate("scan", f"{in_flight} pulses x {n_sub} sub-rays in flight (a batch)", batch,
                            "lidar.max_subrays_per_batch" if budget_pulses < frames_pulses else "lidar.beam.n_subrays"))
        pulses = _scan_window_s(sc, rec) * s.prf_hz
        out.append(Estimate("scan", f"{pulses:.3g} pulses recorded", pulses * B_PER_PULSE_RECORD, "lidar.scan.prf_hz"))
    if "digicam" in stages and sc.digicam.enabled:
        c = sc.digicam.camera
        px = c.width_px * c.height_px
        batch = min(sc.digicam.sampling.batch_frames, sc.digicam.sequence.max_frames)
        image, more = px * B_PER_PIXEL, (batch - 1) * px * B_PER_PIXEL_FRAME
        out.append(Estimate("digicam", f"batches of {batch} frames of {c.width_px} x {c.height_px} pixels", image + more,
                            "digicam.camera.width_px" if image >= more else "digicam.sampling.batch_frames"))
        cal = sc.digicam.calibration
        if cal.n_views:
            rays = px * cal.samples_axis ** 2
            # a wavefront beyond the 32-bit index cannot be cast at all: make it refuse at any limit
            b = rays * B_PER_CAL_RAY if rays < MAX_WAVEFRONT else math.inf
            out.append(Estimate("digicam", f"calibration views of {rays:.3g} rays"
                                + ("" if rays < MAX_WAVEFRONT else f" (more than the {MAX_WAVEFRONT:.3g} of one "
                                   "Dr.Jit wavefront)"), b, "digicam.calibration.samples_axis"))
            # every view's noise-free radiance is held at once (float32) and copied once more when it is
            # stored in the calibration cache (render/calibration.py, render/digicam_cache.py)
            out.append(Estimate("digicam", f"{cal.n_views} calibration radiance images held",
                                cal.n_views * px * B_PER_CAL_RADIANCE_PX, "digicam.calibration.n_views"))
    if "process" in stages:
        w, hz = sc.target.wall, sc.pipeline.hazards
        # the map covers the surveyed target plane (boards and hemispheres on the face) plus the margin
        length = w.count_along * (w.van.length_m + w.gap_along_m) + 2.0 * hz.margin_m
        height = w.count_up * (w.van.height_m + w.gap_up_m) + 2.0 * hz.margin_m
        b = hz.bin_m
        bins = (length / b) * (height / b)
        disc = math.pi * (hz.lander_diameter_m / 2.0 / b + 1.0) ** 2  # bins of the lander footprint
        out.append(Estimate("process", f"{bins:.3g} map bins of {b} m x {disc:.3g} footprint bins",
                            bins * (B_PER_MAP_BIN + disc * B_PER_DISC_ELEMENT), "pipeline.hazards.bin_m"))
    if "validate" in stages:
        workers = min(_cpus(), 16)  # one per figure at most (the report has about a dozen)
        out.append(Estimate("validate", f"report figures in {workers} worker processes", workers * B_PER_FIGURE_WORKER,
                            "validation"))
    return out


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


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


def peak_bytes(est: list[Estimate]) -> list[tuple[float, Estimate]]:
    """(the process's expected peak while the item is live, the item) for every item: the fixed part,
    the target (the runner holds it from the first stage on), the sled's record (held by every later
    stage), and the item itself."""
    target = max((e.bytes for e in est if e.stage == "target"), default=0.0)
    record = max((e.bytes for e in est if e.stage == "simulate"), default=0.0)
    out = []
    for e in est:
        held = 0.0 if e.stage == "target" else target
        held += record if e.stage not in ("target", "simulate") else 0.0
        out.append((FIXED_B + held + e.bytes, e))
    return out


def check(sc, stages: list[str] | None = None, limit_bytes: float | None = None) -> list[Estimate]:
    """The estimates; ConfigError naming the fields whose items would take the process beyond the limit."""
    est = estimate(sc, stages)
    limit, why = (limit_bytes, "the given limit") if limit_bytes is not None else memory_limit_bytes()
    bad = [(b, e) for b, e in peak_bytes(est) if b > limit]
    if bad:
        raise ConfigError([(e.field, f"the {e.stage} stage would need about {b / 2**30:.3g} GiB ({e.what}); the "
                                     f"limit is {limit / 2**30:.3g} GiB ({why}): change this field or set "
                                     "HDTSIM_MEMORY_LIMIT_GB") for b, e in bad], source="resource estimate")
    return est
