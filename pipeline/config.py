"""Configuration of the detection chain (Johnson & Skulsky, "Post-test data processing").

Every stage names its implementation in `impl`: a registered name ("paper", the paper's algorithm,
is the default) or a user's 'package.module:callable'; `params` is passed to a user's callable as
keyword arguments (the defaults ignore it). Units are SI unless a field's name says otherwise.
"""
from __future__ import annotations

from typing import Annotated, Any, Literal, Optional

from pydantic import Field, field_validator, model_validator

from hdtsim.core.config import FieldError, StrictModel
from hdtsim.pipeline.plugins import PluginError, check_spec
from hdtsim.pipeline.registry import STAGE_KINDS

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]


class _Stage(StrictModel):
    impl: str = "paper"
    params: dict[str, Any] = {}

    @field_validator("impl")
    @classmethod
    def _impl_form(cls, v: str) -> str:
        if not v or (":" in v and (v.startswith(":") or v.endswith(":"))):
            raise ValueError("must be a registered name or 'package.module:callable'")
        return v


class LdmPositionConfig(StrictModel):
    """Truth position: LDM range sphere intersected with the retro-reflector's piecewise-linear curve."""

    min_range_m: NonNeg = 1.0
    max_range_m: Pos = 700.0
    rate_hz: Pos = 100.0  # documentation of the expected rate; the samples' own times are used


class CalibrationConfig(StrictModel):
    """Camera calibration from sensors/digicam/calibration/*.png (OpenCV, Zhang's method)."""

    pattern: Literal["chessboard"] = "chessboard"
    # inner corners (columns, rows) and square size; None: read from the calibration metadata
    pattern_size: Optional[tuple[int, int]] = None
    square_m: Optional[Pos] = None
    fix_k3: bool = True  # a 12 deg lens: k1, k2, p1, p2 suffice; k3 is poorly determined
    fix_aspect_ratio: bool = False  # fx / fy held at 1 (square pixels) when True
    zero_tangent: bool = False  # p1 = p2 = 0 when True
    # hold the principal point at the image centre ((W-1)/2, (H-1)/2): a common choice for narrow lenses,
    # whose principal point the views determine poorly (docs/pipeline.md); off by default
    fix_principal_point: bool = False
    min_views: Annotated[int, Field(ge=1)] = 3  # boards that must be found
    # The camera's pose in the bench frame, solved with the intrinsics from the views' surveyed board
    # poses (calibration/views.json; the paper: "position and attitude of the camera in the optical
    # bench coordinate frame"). camera_pose: the rotation R_bench_cam the attitude stage uses:
    # "calibration" (this joint solve; the theodolites' where views.json is missing) or "alignment"
    # (sensors/alignment.json, the theodolites', with the intrinsics of the free calibration).
    camera_pose: Literal["calibration", "alignment"] = "calibration"
    # the surveyed board poses are parameters with priors from their survey sigmas (True) or held as given
    survey_priors: bool = True
    survey_position_sigma_mm: Optional[Pos] = None  # None: views.json's survey_sigma
    survey_orientation_sigma_mrad: Optional[Pos] = None
    corner_sigma_px: Optional[Pos] = None  # None: OpenCV's per-axis RMS (rms / sqrt 2), at least 0.02 px
    # views whose own T_bench_board ∘ T_cam_board^-1 rotation is farther than this from the average are left
    # out of the joint solve (a mislabelled survey, a board found in the wrong order)
    max_view_disagreement_mrad: Pos = 5.0


class DigicamReadConfig(StrictModel):
    """Reading the digicam record: the LED frame and the frame times (paper: "The image that records the
    first light from the LEDs (the LED image) is given the time recorded for LED activation ... The
    times of subsequent images are then computed based on the image index after the LED image and the
    30 frames-per-second rate").

    The LED sits in front of the lens, so the camera (focused at infinity) records it as a large
    saturated defocus disk at a fixed place in the image: a connected component of at least
    `led_min_area_px` pixels at or above `led_threshold_dn` (a light's blob is tens to a few hundred
    pixels). `led_region_px` (x0, y0, x1, y1) restricts the search; while the LED is lit, centroids
    inside its disk (grown by `led_margin_px`) are not lights."""

    fps_hz: Optional[Pos] = None  # None: frames.parquet's nominal_fps_hz
    led_threshold_dn: Annotated[int, Field(ge=0, le=255)] = 254
    led_min_area_px: Annotated[int, Field(ge=1)] = 1500
    led_region_px: Optional[tuple[int, int, int, int]] = None
    led_margin_px: NonNeg = 3.0
    max_position_gap_s: Pos = 0.05  # camera positions are interpolated between LDM fixes at most this far apart

    @model_validator(mode="after")
    def _check(self) -> "DigicamReadConfig":
        r = self.led_region_px
        if r is not None and (r[2] <= r[0] or r[3] <= r[1]):
            raise FieldError("led_region_px", "must be (x0, y0, x1, y1) with x1 > x0 and y1 > y0")
        return self


class CentroidConfig(_Stage):
    """Light extraction: threshold, connected components, aspect-ratio test, raster-order centroids."""

    threshold_dn: Annotated[int, Field(ge=0, le=255)] = 254
    aspect_min: Pos = 0.75
    aspect_max: Pos = 1.25
    min_area_px: Annotated[int, Field(ge=1)] = 1
    max_area_px: Optional[Annotated[int, Field(ge=1)]] = None
    connectivity: Literal[4, 8] = 8
    weighting: Literal["binary", "intensity"] = "binary"  # the paper: centroid of the component

    @model_validator(mode="after")
    def _check(self) -> "CentroidConfig":
        if self.aspect_min >= self.aspect_max:
            raise FieldError("aspect_min", "must be smaller than aspect_max")
        if self.max_area_px is not None and self.max_area_px < self.min_area_px:
            raise FieldError("max_area_px", "must not be smaller than min_area_px")
        return self


class AttitudeConfig(_Stage):
    """Truth attitude: nearest-projection correspondence + Levenberg-Marquardt on the quaternion,
    looped until the correspondences stop changing."""

    max_loops: Annotated[int, Field(ge=1)] = 20
    min_lights: Annotated[int, Field(ge=2)] = 3
    # "nearest": the paper's m(i) = nearest projected light; "unique": one-to-one (Hungarian) assignment
    matching: Literal["nearest", "unique"] = "nearest"
    max_match_px: Optional[Pos] = None  # gate on the centroid-to-projection distance (None: the paper's rule)
    max_rms_px: Optional[Pos] = 5.0  # a frame whose final residual RMS exceeds this is marked unsolved
    initial: Literal["resting", "previous"] = "previous"  # start of each frame: resting attitude or last solution
    image_margin_px: NonNeg = 20.0  # lights projected farther than this outside the image are not candidates
    refine_position_passes: Annotated[int, Field(ge=0, le=5)] = 1  # recompute the camera position with the solved attitude


class NavigationConfig(_Stage):
    """Flight trajectory: strapdown (coning, sculling, Earth rate, WGS-84 gravity) inside an ESKF."""

    filter_rate_hz: Pos = 10.0  # covariance propagation / update rate (the paper's IMU attitude is 10 Hz)
    output_rate_hz: Pos = 100.0
    stationary_until_s: Optional[float] = 0.0  # zero-velocity updates while the sled is at rest (t < this)
    zupt_sigma_m_s: Pos = 0.01
    # LN-200 error model of the filter (one-sigma); defaults: datasheet values (docs/pipeline.md)
    gyro_bias_deg_per_h: NonNeg = 1.0
    gyro_arw_deg_per_sqrt_h: NonNeg = 0.07
    gyro_bias_instability_deg_per_h: NonNeg = 0.35
    accel_bias_ug: NonNeg = 300.0
    accel_vrw_ug_per_sqrt_hz: NonNeg = 50.0
    accel_bias_instability_ug: NonNeg = 50.0
    bias_correlation_time_s: Pos = 300.0
    initial_position_sigma_m: NonNeg = 0.01
    initial_velocity_sigma_m_s: NonNeg = 0.001
    initial_attitude_sigma_mrad: NonNeg = 0.2


class MotionCorrectionConfig(_Stage):
    position_interp: Literal["cubic", "linear"] = "cubic"
    attitude_interp: Literal["slerp", "spline"] = "slerp"


class HazardConfig(_Stage):
    """Elevation map, slope and roughness over the lander footprint, cost map, safe/unsafe/unknown.

    bin_m 0.25: the LIDAR's 2 mrad beam is 0.2 m wide at 100 m and 1 m at 500 m, and its 0.1 deg
    sample pitch 0.17-0.87 m; 0.25 m resolves the smallest hazard that matters (0.5 m radius, 1 m
    across: 4 bins) while the 10-15 overlapping scans still put several samples in most bins of the
    near part. lander_diameter_m 3.0: a Mars Polar Lander / MER-class lander footprint (about 3 m
    between footpads)."""

    bin_m: Pos = 0.25
    lander_diameter_m: Pos = 3.0
    roughness_threshold_m: Pos = 0.5
    slope_threshold_deg: Annotated[float, Field(gt=0, lt=90)] = 15.0
    dilation_radius_m: Optional[NonNeg] = None  # None: the lander diameter ("within the lander size")
    robust: Literal["lts", "lsq"] = "lts"  # least trimmed squares (Rousseeuw) or plain least squares
    lts_coverage: Annotated[float, Field(gt=0.3, le=1.0)] = 0.5
    lts_steps: Annotated[int, Field(ge=1, le=50)] = 8
    # a footprint is evaluated (known) when no point of it is farther than max_data_gap_m from a bin with
    # data: a hazard of that radius (the smallest that matters: 0.5 m) cannot hide between the samples.
    max_data_gap_m: Optional[NonNeg] = 0.5
    # optional older criterion: the bin itself holds data and this fraction of the disc's bins does
    min_disc_coverage: Optional[Annotated[float, Field(gt=0, le=1)]] = None
    min_samples_per_bin: Annotated[int, Field(ge=1)] = 1
    # roughness from the highest/lowest sample of each bin ("samples") or from the bin means ("bin_mean")
    roughness_from: Literal["samples", "bin_mean"] = "samples"
    # terrain samples: height h relative to the surveyed target plane within [lo, hi]; others (ground
    # in front of the wall at glancing incidence, poles and lights in front of it, returns from deep
    # behind the face through the gaps between vans) are dropped before binning. None: keep all.
    height_window_m: Optional[tuple[float, float]] = (-1.0, 2.0)
    plane_kinds: tuple[str, ...] = ("board_corner", "hemisphere")  # survey points that define the target plane
    margin_m: NonNeg = 1.0  # map extent: the surveyed target's extent plus this


class SiteConfig(_Stage):
    divert_range_m: Pos = 20.0
    # the nominal aim point in target-plane map coordinates (u, v); None: the map centre
    aim_point_m: Optional[tuple[float, float]] = None
    cost_tie: NonNeg = 0.05  # costs within this of the lowest are ties, broken by clearance


class PipelineConfig(StrictModel):
    """Stages of the detection chain and their parameters."""

    trajectories: tuple[Literal["truth_truth", "flight", "flight_truth"], ...] = (
        "truth_truth", "flight_truth", "flight")
    motion_correct: tuple[str, ...] = ("truth_truth", "flight_truth")  # trajectories used for products
    ldm: LdmPositionConfig = LdmPositionConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    digicam: DigicamReadConfig = DigicamReadConfig()
    centroids: CentroidConfig = CentroidConfig()
    attitude: AttitudeConfig = AttitudeConfig()
    navigation: NavigationConfig = NavigationConfig()
    motion_correction: MotionCorrectionConfig = MotionCorrectionConfig()
    hazards: HazardConfig = HazardConfig()
    site: SiteConfig = SiteConfig()

    @model_validator(mode="after")
    def _check(self) -> "PipelineConfig":
        for kind in STAGE_KINDS:  # checked against the name table: no stage module is imported
            try:
                check_spec(kind, getattr(self, kind).impl)
            except PluginError as exc:
                raise FieldError(f"{kind}.impl", str(exc)) from None
        for i, name in enumerate(self.motion_correct):
            if name not in self.trajectories and name != "exact":
                raise FieldError(f"motion_correct.{i}", f"{name!r} is not among the computed trajectories "
                                                        f"{list(self.trajectories)}")
        return self
