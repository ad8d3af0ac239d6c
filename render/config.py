"""Configuration of the digicam: the lens and sensor, exposure and noise, the point-spread function,
the LED, the frame sequence, the renderer's sampling and the calibration imagery (docs/digicam.md).

Units are SI; a field in other units says so in its name.
"""
from __future__ import annotations

import math
from typing import Annotated, Optional

from pydantic import Field, model_validator

from hdtsim.core.config import FieldError, StrictModel
from hdtsim.core.lens import radial_slope

# Bounds (docs/limits.md): every count, size, rate and sigma has a lower and an upper bound.
Pixel = Annotated[float, Field(ge=0, le=8191)]  # a pixel coordinate inside the largest image
Radiance = Annotated[float, Field(gt=0, le=1e8)]  # W/m2/sr: the Sun's disc is about 2e7


class CameraConfig(StrictModel):
    """Intrinsics: a pinhole with OpenCV's distortion model (k1, k2, p1, p2, k3), focused at infinity.

    fx = (width/2) / tan(hfov/2); fy = fx * aspect_ratio; the principal point defaults to the image
    centre ((W-1)/2, (H-1)/2 in OpenCV's convention: pixel centres at integer coordinates)."""

    width_px: Annotated[int, Field(ge=16, le=8192)] = 720
    height_px: Annotated[int, Field(ge=16, le=8192)] = 480
    hfov_deg: Annotated[float, Field(gt=0.5, lt=120)] = 12.0
    aspect_ratio: Annotated[float, Field(gt=0.5, lt=2.0)] = 1.0  # fy / fx (non-square pixels)
    cx_px: Optional[Pixel] = None
    cy_px: Optional[Pixel] = None
    skew: Annotated[float, Field(ge=-1e4, le=1e4)] = 0.0  # fx * tan(pixel axis skew); OpenCV's projectPoints assumes 0
    # OpenCV's radial and tangential coefficients within a real lens's range (normalised image radius r
    # <= tan 60 deg here: beyond these the polynomial dominates the image long before its corner; the
    # fold-over check below is the finer test)
    k1: Annotated[float, Field(ge=-2, le=2)] = -0.35
    k2: Annotated[float, Field(ge=-20, le=20)] = 0.0
    p1: Annotated[float, Field(ge=-0.1, le=0.1)] = 2.0e-4
    p2: Annotated[float, Field(ge=-0.1, le=0.1)] = -1.0e-4
    k3: Annotated[float, Field(ge=-200, le=200)] = 0.0
    pixel_pitch_m: Annotated[float, Field(ge=5e-7, le=1e-4)] = 6.0e-6  # 0.5 um (phones) .. 100 um (bolometers)
    f_number: Annotated[float, Field(ge=0.7, le=64)] = 2.8

    @model_validator(mode="after")
    def _check(self) -> "CameraConfig":
        for name, val, size in (("cx_px", self.cx_px, self.width_px), ("cy_px", self.cy_px, self.height_px)):
            if val is not None and not (0.0 <= val <= size - 1):
                raise FieldError(name, f"principal point {val} outside the image (0 .. {size - 1})")
        # the distortion must stay monotonic out to the image corner, or rays cannot be inverted
        fx = (self.width_px / 2) / math.tan(math.radians(self.hfov_deg) / 2)
        r_corner = math.hypot(self.width_px / 2 / fx, self.height_px / 2 / (fx * self.aspect_ratio)) * 1.2
        for r in [r_corner * i / 20 for i in range(1, 21)]:
            d = radial_slope(r, self.k1, self.k2, self.k3)
            if d <= 0.2:
                raise FieldError("k1", f"the radial distortion folds over inside the field of view (at r={r:.3f})")
        return self

    @property
    def focal_length_m(self) -> float:
        return (self.width_px / 2) / math.tan(math.radians(self.hfov_deg) / 2) * self.pixel_pitch_m


class ExposureConfig(StrictModel):
    """Radiance to digital numbers: the camera equation, shot noise, read noise, gain, 8-bit ADC.

    electrons = QE * T * A_pix * pi / (4 N^2) * L * t_exp / (h c / lambda); dN = gain * e + black."""

    exposure_s: Annotated[float, Field(gt=0, le=1 / 30)] = 1.0e-3
    quantum_efficiency: Annotated[float, Field(gt=0, le=1)] = 0.5
    lens_transmission: Annotated[float, Field(gt=0, le=1)] = 0.9
    wavelength_m: Annotated[float, Field(gt=3e-7, lt=1.2e-6)] = 5.5e-7
    full_well_e: Annotated[float, Field(ge=100, le=1e7)] = 20000.0
    # the full well reads above 255: saturated pixels clip at 255 dN
    gain_dn_per_e: Annotated[float, Field(ge=1e-6, le=1e3)] = 0.0135
    read_noise_e: Annotated[float, Field(ge=0, le=1e4)] = 15.0
    dark_current_e_per_s: Annotated[float, Field(ge=0, le=1e7)] = 200.0
    black_level_dn: Annotated[float, Field(ge=0, le=64)] = 4.0


class PsfConfig(StrictModel):
    """The point-spread function: a Gaussian core (lens aberrations at infinity focus, diffraction, the
    optical low-pass filter and charge diffusion) plus a faint wide halo (lens scatter / veiling
    glare). Saturated lights spread over the pixels where the PSF times their flux exceeds the full
    well, so blobs are several pixels wide at every range while their centroid stays on the light."""

    core_sigma_px: Annotated[float, Field(gt=0.1, le=5)] = 0.9
    halo_fraction: Annotated[float, Field(ge=0, lt=0.5)] = 0.02
    halo_sigma_px: Annotated[float, Field(gt=0.1, le=30)] = 4.0

    @model_validator(mode="after")
    def _check(self) -> "PsfConfig":
        if self.halo_fraction > 0 and self.halo_sigma_px <= self.core_sigma_px:
            raise FieldError("halo_sigma_px", "the halo must be wider than the core")
        return self


class LedConfig(StrictModel):
    """The timing LED in front of the lens (camera frame C, OpenCV axes). Focused at infinity, the
    camera sees it as a defocus disk of diameter D f / z (D = f / N, the aperture)."""

    # an LED on the camera's hood: within a metre across and 10 m in front
    position_cam_m: tuple[Annotated[float, Field(ge=-1, le=1)], Annotated[float, Field(ge=-1, le=1)],
                          Annotated[float, Field(ge=-10, le=10)]] = (-0.024, 0.015, 0.3)
    radius_m: Annotated[float, Field(ge=1e-4, le=0.1)] = 0.0025
    radiance_w_per_m2_sr: Radiance = 1.0e4
    duration_s: Annotated[float, Field(ge=1e-4, le=1e3)] = 0.1  # how long it stays lit after activation

    @model_validator(mode="after")
    def _check(self) -> "LedConfig":
        if self.position_cam_m[2] <= 0.02:
            raise FieldError("position_cam_m", "the LED must be in front of the lens (z > 0.02 m)")
        return self


class SequenceConfig(StrictModel):
    """Which frames are recorded: a free-running 30 Hz camera from a few frames before the LED until
    the camera passes the wall (or the trajectory ends)."""

    fps_hz: Annotated[float, Field(gt=0, le=1000)] = 30.0
    frames_before_led: Annotated[int, Field(ge=0, le=1000)] = 5
    max_frames: Annotated[int, Field(ge=1, le=100000)] = 2000
    # stop when the camera is this far past the wall face (+z)
    stop_after_wall_m: Annotated[float, Field(ge=-1e4, le=1e4)] = 0.0


class SamplingConfig(StrictModel):
    """The renderer: per light, rays on a sub-pixel lattice (n x n a pixel) in a window around its
    projected disk, n adapted to the disk's size (about `samples_across_disk` lattice points across its
    diameter, within the bounds below); per light, as many motion-blur sub-frames as its own image
    motion needs."""

    samples_axis_small: Annotated[int, Field(ge=1, le=64)] = 8  # least n for small (splatted) lights
    samples_axis_max: Annotated[int, Field(ge=1, le=64)] = 32  # most n for small lights (sub-pixel disks)
    samples_axis_large: Annotated[int, Field(ge=1, le=32)] = 4  # most n for resolved (binned) lights
    samples_axis_min_large: Annotated[int, Field(ge=1, le=32)] = 2  # least n for resolved lights
    # n = ceil(samples_across_disk / disk diameter in px), then bounded
    samples_across_disk: Annotated[float, Field(ge=1, le=1000)] = 48.0
    # lights whose disk is wider than this are binned per pixel
    large_radius_px: Annotated[float, Field(ge=0.5, le=1000)] = 3.0
    window_margin_px: Annotated[float, Field(ge=0.25, le=50)] = 2.0  # beyond a resolved light's radius bound
    # beyond a small light's radius bound (an upper bound already)
    window_margin_small_px: Annotated[float, Field(ge=0.1, le=50)] = 0.25
    # sub-frames so that no light moves more than this between them
    max_blur_step_px: Annotated[float, Field(ge=0.01, le=100)] = 0.5
    max_subframes: Annotated[int, Field(ge=1, le=256)] = 16
    batch_frames: Annotated[int, Field(ge=1, le=256)] = 8  # exposures cast together in one wavefront


class CalibrationConfig(StrictModel):
    """The calibration imagery: a self-luminous (back-lit) checkerboard at several poses."""

    n_views: Annotated[int, Field(ge=0, le=100)] = 16
    squares_x: Annotated[int, Field(ge=3, le=40)] = 12
    squares_y: Annotated[int, Field(ge=3, le=40)] = 9
    square_m: Annotated[float, Field(ge=0.001, le=10)] = 0.1
    # 0: the distance at which the board fills about 80 % of the width
    distance_m: Annotated[float, Field(ge=0, le=1000)] = 0.0
    max_tilt_deg: Annotated[float, Field(ge=0, le=60)] = 40.0
    samples_axis: Annotated[int, Field(ge=1, le=16)] = 2  # n x n rays per pixel
    white_radiance_w_per_m2_sr: Radiance = 3.5
    black_radiance_w_per_m2_sr: Annotated[float, Field(ge=0, le=1e8)] = 0.2
    # the fixture's pose in the bench frame, surveyed per view (the paper's multiple-theodolite
    # system): one-sigma per axis of the position and of the orientation (a small rotation in the
    # board frame) written to sensors/digicam/calibration/views.json
    survey_position_sigma_mm: Annotated[float, Field(ge=0, le=1000)] = 0.5
    survey_orientation_sigma_mrad: Annotated[float, Field(ge=0, le=100)] = 0.05


class DigicamConfig(StrictModel):
    """The digital video camera that images the target lights."""

    enabled: bool = True
    camera: CameraConfig = CameraConfig()
    exposure: ExposureConfig = ExposureConfig()
    psf: PsfConfig = PsfConfig()
    led: LedConfig = LedConfig()
    sequence: SequenceConfig = SequenceConfig()
    sampling: SamplingConfig = SamplingConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    write_exr: bool = False  # also write the float irradiance image (electrons) as OpenEXR

    @model_validator(mode="after")
    def _check(self) -> "DigicamConfig":
        if self.exposure.exposure_s > 1.0 / self.sequence.fps_hz:
            raise FieldError("exposure.exposure_s", f"longer than the frame period 1/{self.sequence.fps_hz} s")
        return self
