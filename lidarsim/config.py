"""Configuration of the scanning LIDAR (Optech LRI defaults, DESIGN.md / Johnson & Skulsky).

Angles in the LIDAR frame L (boresight +z, +y up, +x left): azimuth `az` is the rotation of the
beam toward +x, elevation `el` toward +y; a beam direction is
d = (sin az cos el, sin el, cos az cos el). The raster's fast axis is azimuth (samples along a
line), its slow axis elevation (lines, top line first).
"""
from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, model_validator

from hdtsim.core.config import FieldError, StrictModel, TestTime

# Bounds (docs/limits.md): every count, size, rate and sigma has a lower and an upper bound.
Urad = Annotated[float, Field(ge=0, le=1e4)]  # a mirror/encoder error (1 sigma): 10 mrad is no scanner
Range = Annotated[float, Field(ge=0, le=1e5)]  # ranges: LIDARs reach metres to tens of km


class ScanConfig(StrictModel):
    """The two-mirror raster: field of view, sample grid and timing."""

    fov_az_deg: Annotated[float, Field(gt=0, le=10.0)] = 10.0  # LRI max 10 deg x 10 deg
    fov_el_deg: Annotated[float, Field(gt=0, le=10.0)] = 5.0
    samples_per_line: Annotated[int, Field(ge=1, le=1000)] = 100
    lines_per_frame: Annotated[int, Field(ge=1, le=500)] = 50
    prf_hz: Annotated[float, Field(gt=0.5, le=1e6)] = 8000.0  # pulsed LIDARs: Hz to MHz
    # the laser fires continuously at the PRF; a line lasts line_period_s (samples + mirror retrace),
    # a frame lines_per_frame line periods plus frame_retrace_s. Default 16 ms = 12.5 ms of samples +
    # 3.5 ms turnaround: 50 x 16 ms = 0.8 s a frame ("about one second"), 11 scans of the target in
    # hdt1b (the paper: "10 to 15"); docs/lidar.md
    line_period_s: Annotated[float, Field(gt=0, le=60)] = 0.016  # a mirror sweep: ms .. seconds
    frame_retrace_s: Annotated[float, Field(ge=0, le=60)] = 0.0
    direction: Literal["unidirectional", "bidirectional"] = "unidirectional"
    # raster centre in L (the mounting on the bench is the alignment's); within ±45 deg of the boresight
    center_az_deg: Annotated[float, Field(ge=-45, le=45)] = 0.0
    center_el_deg: Annotated[float, Field(ge=-45, le=45)] = 0.0
    mirror_jitter_urad: Urad = 20.0  # actual mirror angle minus commanded (1 sigma, per axis)
    encoder_noise_urad: Urad = 30.0  # encoder reading minus actual angle (1 sigma, per axis)
    start_s: Optional[TestTime] = None  # scan start (test time); None: the sled's measurement window
    stop_s: Optional[TestTime] = None

    @model_validator(mode="after")
    def _check(self) -> "ScanConfig":
        active = self.samples_per_line / self.prf_hz
        if self.line_period_s + 1e-12 < active:
            raise FieldError("line_period_s", f"{self.line_period_s} s is shorter than one line of "
                             f"{self.samples_per_line} samples at {self.prf_hz} Hz ({active:g} s)")
        slots = self.line_period_s * self.prf_hz
        if abs(slots - round(slots)) > 1e-6:
            raise FieldError("line_period_s", f"must be a whole number of pulse periods (1/prf_hz); "
                             f"{self.line_period_s} s is {slots:g} periods")
        if self.start_s is not None and self.stop_s is not None and self.stop_s <= self.start_s:
            raise FieldError("stop_s", f"must be after start_s ({self.start_s} s)")
        return self


class BeamConfig(StrictModel):
    """Gaussian beam: divergence is the FULL angle at 1/e^2 of the peak intensity."""

    divergence_mrad: Annotated[float, Field(ge=0, le=100)] = 2.0  # LIDAR beams: < 10 mrad; 0.1 rad is a floodlight
    n_subrays: Annotated[int, Field(ge=1, le=10000)] = 19  # 1, 7, 19, 37, 61, ... = 1 + 3 K (K + 1)
    # the sub-ray cells tile the beam out to truncation x the 1/e^2 half-angle; the profile's energy
    # beyond is not cast (1 - exp(-2 t^2): 86.5 % inside at t = 1, 98.9 % at 1.5)
    truncation: Annotated[float, Field(gt=0, le=3.0)] = 1.5

    @model_validator(mode="after")
    def _check(self) -> "BeamConfig":
        from hdtsim.lidarsim.beam import ring_count

        if ring_count(self.n_subrays) is None:
            raise FieldError("n_subrays", f"{self.n_subrays} is not a hexagonal ring count 1 + 3K(K+1) "
                             "(1, 7, 19, 37, 61, 91, ...)")
        return self


class RadiometryConfig(StrictModel):
    """Lidar equation: P_r = P_t w rho cos(a) A_r eta T^2 / (pi R^2)."""

    peak_power_w: Annotated[float, Field(gt=0, le=1e9)] = 2000.0  # kW (LRI) .. MW (Q-switched)
    receiver_aperture_diameter_m: Annotated[float, Field(gt=0, le=10)] = 0.05
    system_efficiency: Annotated[float, Field(gt=0, le=1)] = 0.5
    # one-way; 0 switches the atmosphere off; dense fog (50 m visibility) is about 80 /km
    atmosphere_extinction_per_km: Annotated[float, Field(ge=0, le=1000)] = 0.0


class WaveformConfig(StrictModel):
    """Gaussian transmitted pulse sampled on a range-bin grid, threshold and peak finding."""

    pulse_fwhm_ns: Annotated[float, Field(ge=0.2, le=1000)] = 5.0  # Q-switched: ns; fibre lasers: up to a us
    # a 1 GS/s digitiser; 10 GS/s at most (each echo is sampled over its support: bins grow as 1/bin_ns)
    bin_ns: Annotated[float, Field(ge=0.1, le=500)] = 1.0
    noise_power_w: Annotated[float, Field(ge=0, le=1e3)] = 5.0e-9  # receiver noise, 1 sigma per bin
    threshold_w: Annotated[float, Field(gt=0, le=1e6)] = 5.0e-8
    mode: Literal["all", "first", "strongest", "last"] = "all"
    # the timing discriminator that gives each detected echo its time (docs/lidar.md, "Echo timing"):
    # cfd = the rising edge's crossing of cfd_fraction x the echo's own peak (constant-fraction; the
    # Optech LRI is a pulsed time-of-flight rangefinder with leading-edge timing), leading_edge = the
    # rising edge's crossing of threshold_w (walk s sqrt(2 ln(A / threshold)) corrected from the
    # echo's amplitude A), peak = the waveform maximum (log-parabola). Each is range-calibrated for
    # the transmitted pulse: an isolated echo of a flat surface at normal incidence gives the exact range.
    timing: Literal["cfd", "leading_edge", "peak"] = "cfd"
    cfd_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.5
    max_returns: Annotated[int, Field(ge=1, le=15)] = 4
    range_noise_m: Annotated[float, Field(ge=0, le=100)] = 0.02  # timing jitter of the range counter (1 sigma)
    min_range_m: Range = 1.0
    max_range_m: Annotated[float, Field(gt=0, le=1e5)] = 500.0

    @model_validator(mode="after")
    def _check(self) -> "WaveformConfig":
        if self.bin_ns > self.pulse_fwhm_ns / 2:
            raise FieldError("bin_ns", f"{self.bin_ns} ns bins cannot resolve a {self.pulse_fwhm_ns} ns pulse "
                             "(need bin_ns <= pulse_fwhm_ns / 2)")
        if self.min_range_m >= self.max_range_m:
            raise FieldError("min_range_m", f"must be below max_range_m ({self.max_range_m} m)")
        return self


class ReceiverConfig(StrictModel):
    """Receiver timing errors beyond what the sampled waveform and its noise produce by themselves
    (docs/lidar.md "Receiver errors"). They act only with lidar.noise true (noise false is the exact
    instrument); each is switched off here on its own. The SNR-dependent jitter is not configured: the
    noisy sampled waveform produces it (measured against sigma_R = sigma_n / |dW/dr|)."""

    # True: the discriminator's amplitude walk stays in the range, the instrument range-calibrated once
    # on an echo of walk_reference_w: leading_edge uncorrected, s (sqrt(2 ln(A_ref/T)) - sqrt(2 ln(A/T)))
    # (closed form, from the sampled waveform itself); cfd and peak the zero-crossing comparator's
    # delay, comparator_walk_m (sqrt(T/A) - sqrt(T/A_ref)). False: walk corrected per echo (ideal).
    walk: bool = True
    # the calibration echo: a 50 % Lambertian board at 100 m, normal incidence, default radiometry
    walk_reference_w: Annotated[float, Field(gt=0, le=1e6)] = 3.0e-5
    # the cfd/peak comparator's walk between an echo at the threshold and one of infinite amplitude
    # (charge-sensitivity delay ~ 1/sqrt(input slope), slope ~ A); 3 mm from Kilpela et al. 1998
    # (+-1 mm over a 1:10 dynamic range)
    comparator_walk_m: Annotated[float, Field(ge=0, le=10)] = 0.003
    # the recorded range's least count (a time-interval counter of clock f: c / (2 f)); 0: none
    range_resolution_m: Annotated[float, Field(ge=0, le=10)] = 0.01


class LidarConfig(StrictModel):
    """The Optech LRI scanning LIDAR."""

    enabled: bool = True
    wavelength_nm: Annotated[float, Field(ge=200, le=20000)] = 1064.0  # UV (266 nm) .. CO2 (10.6 um)
    scan: ScanConfig = ScanConfig()
    beam: BeamConfig = BeamConfig()
    radiometry: RadiometryConfig = RadiometryConfig()
    waveform: WaveformConfig = WaveformConfig()
    receiver: ReceiverConfig = ReceiverConfig()
    hemisphere_mode: Literal["analytic", "mesh"] = "analytic"
    noise: bool = True  # False: no mirror, encoder, range or waveform noise, no receiver walk or quantisation (exact instrument)
    frames_per_batch: Annotated[int, Field(ge=1, le=64)] = 4  # frames per ray_intersect call
    # ... and at most this many sub-rays (pulses x beam.n_subrays) per call: a larger group of frames is
    # cut into consecutive batches (a frame may be split; its noise draws are the same), so a scan's
    # memory is bounded by this, not by the raster (~100 B a sub-ray in flight, docs/lidar.md). The
    # default (2^19, ~50 MB) holds the default raster's 4 frames x 5000 pulses x 19 sub-rays whole.
    # From 2^14 (above beam.n_subrays' 10 000: a batch always holds a whole pulse) to 2^30 (Dr.Jit
    # indexes a wavefront with 32-bit integers).
    max_subrays_per_batch: Annotated[int, Field(ge=2 ** 14, le=2 ** 30)] = 2 ** 19
    coherent: bool = True  # ray_intersect_preliminary(coherent=...): same hits, about 2x faster here
    target_min_returns: Annotated[int, Field(ge=1, le=10**7)] = 50  # a frame "sees the target" with this many
    # opt-in full-waveform output: sensors/lidar_waveforms.parquet (each pulse's sampled receive waveform,
    # segment by segment) and sensors/lidar_waveform_tx.parquet (the transmitted pulse); docs/formats.md.
    # Large: about 16 bytes per sample, tens of samples per echo.
    write_waveforms: bool = False

    @model_validator(mode="after")
    def _check_receiver(self) -> "LidarConfig":
        if self.receiver.walk_reference_w < self.waveform.threshold_w:
            raise FieldError("receiver.walk_reference_w", f"{self.receiver.walk_reference_w} W is below the "
                             f"detection threshold waveform.threshold_w ({self.waveform.threshold_w} W): the "
                             "calibration echo must be detectable")
        return self


def pulses_per_batch(cfg: "LidarConfig", n_subrays: int) -> int:
    """At most cfg.max_subrays_per_batch sub-rays a batch, in whole pulses: a multiple of 16 pulses
    when that is at least 16 (so a split batch starts on a 16-ray packet boundary of the coherent
    traversal, as the unsplit batch's rays are packed), at least one pulse."""
    p = max(1, cfg.max_subrays_per_batch // max(1, n_subrays))
    return p - p % 16 if p >= 16 else p
