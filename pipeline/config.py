"""Configuration of the detection chain (Johnson & Skulsky, "Post-test data processing").

Every stage names its implementation in `impl`: a registered name ("paper", the paper's algorithm,
is the default) or a user's 'package.module:callable'; `params` is passed to a user's callable as
keyword arguments (the defaults ignore it). Units are SI unless a field's name says otherwise.
"""
from __future__ import annotations

from typing import Annotated, Any, Literal, Optional

from pydantic import Field, field_validator, model_validator

from hdtsim.core.config import FieldError, Name, StrictModel, TestTime, check_free_form
from hdtsim.pipeline.plugins import PluginError, check_spec
from hdtsim.pipeline.registry import STAGE_KINDS

# Bounds (docs/limits.md): every count, size, rate and sigma has a lower and an upper bound.
Px = Annotated[float, Field(gt=0, le=1e5)]  # an image distance (px): beyond any sensor's diagonal
NonNegPx = Annotated[float, Field(ge=0, le=1e5)]
Area = Annotated[int, Field(ge=1, le=8192 * 8192)]  # a pixel count: at most the largest image
Range = Annotated[float, Field(ge=0, le=1e5)]  # ranges and rates up to 100 km / 100 kHz
SigmaMm = Annotated[float, Field(gt=0, le=1000)]
SigmaMrad = Annotated[float, Field(gt=0, le=100)]
Metres = Annotated[float, Field(ge=0, le=100)]  # map distances: the lander and its footprint are metres


class _Stage(StrictModel):
    impl: Annotated[str, Field(max_length=200)] = "paper"
    params: Annotated[dict[Name, Any], Field(max_length=1000)] = {}

    @field_validator("impl")
    @classmethod
    def _impl_form(cls, v: str) -> str:
        if not v or (":" in v and (v.startswith(":") or v.endswith(":"))):
            raise ValueError("must be a registered name or 'package.module:callable'")
        return v

    @field_validator("params")
    @classmethod
    def _params_finite(cls, v: dict[str, Any]) -> dict[str, Any]:
        # a plug-in's free-form keyword arguments: JSON-like, finite, bounded (core.config.check_free_form)
        check_free_form(v, "params")
        return v


class LdmPositionConfig(StrictModel):
    """Truth position: LDM range sphere intersected with the retro-reflector's piecewise-linear curve."""

    min_range_m: Range = 1.0
    max_range_m: Annotated[float, Field(gt=0, le=1e5)] = 700.0
    # documentation of the expected rate; the samples' own times are used
    rate_hz: Annotated[float, Field(gt=0, le=1e5)] = 100.0


class CalibrationConfig(StrictModel):
    """Camera calibration from sensors/digicam/calibration/*.png (OpenCV, Zhang's method)."""

    pattern: Literal["chessboard"] = "chessboard"
    # inner corners (columns, rows) and square size; None: read from the calibration metadata
    pattern_size: Optional[tuple[Annotated[int, Field(ge=2, le=100)], Annotated[int, Field(ge=2, le=100)]]] = None
    square_m: Optional[Annotated[float, Field(gt=0, le=10)]] = None
    fix_k3: bool = True  # a 12 deg lens: k1, k2, p1, p2 suffice; k3 is poorly determined
    fix_aspect_ratio: bool = False  # fx / fy held at 1 (square pixels) when True
    zero_tangent: bool = False  # p1 = p2 = 0 when True
    # hold the principal point at the image centre ((W-1)/2, (H-1)/2): a common choice for narrow lenses,
    # whose principal point the views determine poorly (docs/pipeline.md); off by default
    fix_principal_point: bool = False
    min_views: Annotated[int, Field(ge=1, le=100)] = 3  # boards that must be found (the digicam renders at most 100)
    # The camera's pose in the bench frame, solved with the intrinsics from the views' surveyed board
    # poses (calibration/views.json; the paper: "position and attitude of the camera in the optical
    # bench coordinate frame"). camera_pose: the rotation R_bench_cam the attitude stage uses:
    # "calibration" (this joint solve; the theodolites' where views.json is missing) or "alignment"
    # (sensors/alignment.json, the theodolites', with the intrinsics of the free calibration).
    camera_pose: Literal["calibration", "alignment"] = "calibration"
    # the surveyed board poses are parameters with priors from their survey sigmas (True) or held as given
    survey_priors: bool = True
    survey_position_sigma_mm: Optional[SigmaMm] = None  # None: views.json's survey_sigma
    survey_orientation_sigma_mrad: Optional[SigmaMrad] = None
    # None: OpenCV's per-axis RMS (rms / sqrt 2), at least 0.02 px
    corner_sigma_px: Optional[Annotated[float, Field(gt=0, le=100)]] = None
    # views whose own T_bench_board ∘ T_cam_board^-1 rotation is farther than this from the average are left
    # out of the joint solve (a mislabelled survey, a board found in the wrong order)
    max_view_disagreement_mrad: Annotated[float, Field(gt=0, le=3200)] = 5.0  # up to pi rad: everything agrees


class FrameTimingConfig(StrictModel):
    """The frame times (docs/pipeline.md, "Frame timing"). method "paper": t_k = t_LED + (k - k_LED) / fps,
    the paper's rule: the LED frame gets the LED's activation time, although a free-running camera
    exposes that frame anywhere within one frame period after it, so every frame time carries one
    constant offset dt in [0, 1/fps). method "estimate_offset" (the default) estimates that dt:
    t_k = t_LED + dt + (k - k_LED) / fps, with dt the scalar that minimises the attitude fits' total
    squared reprojection residual over the `frames` frames whose image is most sensitive to a time
    shift (the parallax a shift leaves after the attitude absorbs what it can), searched on
    `grid_points` evenly spaced values of [search_lo, search_hi] (in frame periods) and refined by a
    bounded Brent search to `xatol_s`. Too few usable frames (< `min_frames`) fall back to dt = 0 and
    say so in products/process.json."""

    method: Literal["paper", "estimate_offset"] = "estimate_offset"
    # the search interval in frame periods: [0, 1) widened on both sides for the exposure's half length
    # and an LED frame recorded one frame early or late by a partial exposure
    search_lo_periods: Annotated[float, Field(ge=-5, le=5)] = -0.1
    search_hi_periods: Annotated[float, Field(ge=-5, le=5)] = 1.1
    grid_points: Annotated[int, Field(ge=3, le=1000)] = 9
    frames: Annotated[int, Field(ge=1, le=100000)] = 30
    min_frames: Annotated[int, Field(ge=1, le=100000)] = 5
    xatol_s: Annotated[float, Field(gt=0, le=1)] = 5e-5
    # a frame unsolved at a candidate dt adds this many px^2 per centroid to the cost (dt must not win by
    # making frames fail)
    unsolved_penalty_px2: Annotated[float, Field(ge=0, le=1e10)] = 100.0

    @model_validator(mode="after")
    def _check(self) -> "FrameTimingConfig":
        if self.search_hi_periods <= self.search_lo_periods:
            raise FieldError("search_hi_periods", "must be greater than search_lo_periods")
        if self.min_frames > self.frames:
            raise FieldError("min_frames", f"{self.min_frames} > frames {self.frames}")
        return self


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

    fps_hz: Optional[Annotated[float, Field(gt=0, le=1000)]] = None  # None: frames.parquet's nominal_fps_hz
    led_threshold_dn: Annotated[int, Field(ge=0, le=255)] = 254
    led_min_area_px: Area = 1500
    led_region_px: Optional[tuple[Annotated[int, Field(ge=0, le=8192)], Annotated[int, Field(ge=0, le=8192)],
                                  Annotated[int, Field(ge=0, le=8192)], Annotated[int, Field(ge=0, le=8192)]]] = None
    led_margin_px: NonNegPx = 3.0
    # camera positions are interpolated between LDM fixes at most this far apart
    max_position_gap_s: Annotated[float, Field(gt=0, le=1000)] = 0.05
    frame_timing: FrameTimingConfig = FrameTimingConfig()

    @model_validator(mode="after")
    def _check(self) -> "DigicamReadConfig":
        r = self.led_region_px
        if r is not None and (r[2] <= r[0] or r[3] <= r[1]):
            raise FieldError("led_region_px", "must be (x0, y0, x1, y1) with x1 > x0 and y1 > y0")
        return self


class MergedBlobConfig(StrictModel):
    """Optional rejection of merged blobs (off: the paper's rule, the aspect-ratio test alone). A blob is
    dropped (not split) when its area or its larger second moment exceeds what one light can produce at
    the distance of the light it lies nearest to (projected with the prior attitude and the LDM camera
    position): one light's blob radius r(D) = fx light_radius_m / D + point_blob_radius_px (its image
    disc plus the saturated spread of the PSF: a point light's blob); the limits are area_factor
    pi (r + 0.5)^2 and moment_factor (r + 0.5)^2 / 4 (a uniform disc's variance along any axis)."""

    enabled: bool = False
    light_radius_m: Annotated[float, Field(gt=0, le=1)] = 0.03  # the surveyed fixtures' radius
    # the saturated radius of a light too far to be resolved (measured on the lamps before the test)
    point_blob_radius_px: Annotated[float, Field(ge=0, le=100)] = 3.5
    area_factor: Annotated[float, Field(ge=1, le=100)] = 1.6
    moment_factor: Annotated[float, Field(ge=1, le=100)] = 1.6


class CentroidConfig(_Stage):
    """Light extraction: threshold, connected components, aspect-ratio test, raster-order centroids;
    optionally the merged-blob rejection (`merged`)."""

    threshold_dn: Annotated[int, Field(ge=0, le=255)] = 254
    aspect_min: Annotated[float, Field(gt=0, le=100)] = 0.75
    aspect_max: Annotated[float, Field(gt=0, le=100)] = 1.25
    min_area_px: Area = 1
    max_area_px: Optional[Area] = None
    connectivity: Literal[4, 8] = 8
    weighting: Literal["binary", "intensity"] = "binary"  # the paper: centroid of the component
    merged: MergedBlobConfig = MergedBlobConfig()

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

    max_loops: Annotated[int, Field(ge=1, le=1000)] = 20  # the paper's loop stops in a few iterations
    min_lights: Annotated[int, Field(ge=2, le=1000)] = 3  # a scenario holds at most 1000 lights
    # "nearest": the paper's m(i) = nearest projected light; "unique": one-to-one (Hungarian) assignment
    matching: Literal["nearest", "unique"] = "nearest"
    max_match_px: Optional[Px] = None  # gate on the centroid-to-projection distance (None: the paper's rule)
    max_rms_px: Optional[Px] = 5.0  # a frame whose final residual RMS exceeds this is marked unsolved
    initial: Literal["resting", "previous"] = "previous"  # start of each frame: resting attitude or last solution
    image_margin_px: NonNegPx = 20.0  # lights projected farther than this outside the image are not candidates
    # recompute the camera position with the solved attitude
    refine_position_passes: Annotated[int, Field(ge=0, le=5)] = 1


class NavigationConfig(_Stage):
    """Flight trajectory: strapdown (coning, sculling, Earth rate, WGS-84 gravity) inside an ESKF."""

    # covariance propagation / update rate (the paper's IMU attitude is 10 Hz): at most the IMU's 10 kHz
    filter_rate_hz: Annotated[float, Field(ge=0.1, le=10000)] = 10.0
    output_rate_hz: Annotated[float, Field(ge=0.1, le=10000)] = 100.0
    stationary_until_s: Optional[TestTime] = 0.0  # zero-velocity updates while the sled is at rest (t < this)
    zupt_sigma_m_s: Annotated[float, Field(gt=0, le=100)] = 0.01
    # LN-200 error model of the filter (one-sigma); defaults: datasheet values (docs/pipeline.md); bounds
    # as the simulated IMU's (sled/config.py)
    gyro_bias_deg_per_h: Annotated[float, Field(ge=0, le=1e4)] = 1.0
    gyro_arw_deg_per_sqrt_h: Annotated[float, Field(ge=0, le=100)] = 0.07
    gyro_bias_instability_deg_per_h: Annotated[float, Field(ge=0, le=1e4)] = 0.35
    accel_bias_ug: Annotated[float, Field(ge=0, le=1e5)] = 300.0
    accel_vrw_ug_per_sqrt_hz: Annotated[float, Field(ge=0, le=1e5)] = 50.0
    accel_bias_instability_ug: Annotated[float, Field(ge=0, le=1e5)] = 50.0
    bias_correlation_time_s: Annotated[float, Field(ge=0.01, le=1e7)] = 300.0
    initial_position_sigma_m: Annotated[float, Field(ge=0, le=1000)] = 0.01
    initial_velocity_sigma_m_s: Annotated[float, Field(ge=0, le=100)] = 0.001
    initial_attitude_sigma_mrad: Annotated[float, Field(ge=0, le=3200)] = 0.2
    # the accelerometers' scale factor and axis misalignment (LN-200 datasheet; as the simulated IMU's,
    # sled/config.py): the prior one-sigma of the 9 error-matrix states that the LIDAR-aided filters add
    # (lidar_nav.accel_matrix_states; the IMU-alone filter cannot observe them after release and has none)
    accel_scale_factor_ppm: Annotated[float, Field(ge=0, le=1e5)] = 300.0
    accel_misalignment_mrad: Annotated[float, Field(ge=0, le=100)] = 0.1


class RegistrationConfig(StrictModel):
    """Point-to-plane ICP of one LIDAR frame onto the local map (pipeline/registration.py)."""

    normal_neighbours: Annotated[int, Field(ge=3, le=200)] = 12  # PCA neighbourhood of a map normal
    # map points whose neighbourhood is not a surface (1 - λ_min/λ_mid below this: edges, van gaps,
    # isolated returns) give no correspondence
    planarity_min: Annotated[float, Field(ge=0, le=1)] = 0.5
    # a pair: the nearest map point within max_correspondence_m (at least the map's sample spacing, ~0.9 m
    # at 500 m) and a point-to-plane residual within a gate that starts there and shrinks to gate_sigmas σ,
    # not below min_correspondence_m
    max_correspondence_m: Annotated[float, Field(gt=0, le=100)] = 1.0
    min_correspondence_m: Annotated[float, Field(gt=0, le=100)] = 0.1
    gate_sigmas: Annotated[float, Field(gt=0, le=100)] = 5.0
    huber_m: Annotated[float, Field(gt=0, le=100)] = 0.05  # Huber weight knee on the point-to-plane residual
    range_sigma_m: Annotated[float, Field(gt=0, le=10)] = 0.02  # floor of the residual σ (the LRI's range noise)
    max_iterations: Annotated[int, Field(ge=1, le=1000)] = 30
    # a step (translation, L·rotation) below this, or the same pairs twice, ends it
    convergence_m: Annotated[float, Field(gt=0, le=1)] = 1e-4
    min_pairs: Annotated[int, Field(ge=6, le=10**7)] = 100
    # a direction is observed when λ ≥ min_eigen_ratio λ_max and its σ = 1/√λ ≤ max_sigma_m (docs/pipeline.md)
    min_eigen_ratio: Annotated[float, Field(gt=0, le=1)] = 0.01
    max_sigma_m: Annotated[float, Field(gt=0, le=100)] = 0.05
    # the beam-footprint range bias of the returns (docs/pipeline.md "The registration's own error"): a
    # divergent beam on a surface tilted by α to it returns an echo spread over R tan α θ/4 in range, which
    # a constant-fraction discriminator times early by (√(s² + σ_b²) − s)·√(−2 ln f); "correct": each pair's
    # point-to-plane residual is corrected by the predicted bias of both its points and the prediction² is
    # added to the pair's variance (the model is first order: on domes and truncated faces it is off by up
    # to 3x); "variance": the variance only; "none": neither (the registration before issue 18's fix)
    footprint: Literal["correct", "variance", "none"] = "correct"
    beam_divergence_mrad: Annotated[float, Field(ge=0, le=100)] = 2.0  # full 1/e² angle (LRI: 2 mrad); 0: a pencil beam, no bias
    pulse_fwhm_ns: Annotated[float, Field(gt=0, le=1000)] = 5.0  # the transmitted pulse (Gaussian), FWHM
    cfd_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.5  # the receiver's constant-fraction discriminator
    # the footprint model's own uncertainty in each pair's variance (docs/pipeline.md, "The footprint
    # model's own uncertainty"): k = footprint_model_error, the closed form's relative error;
    # "independent": k² (b_p² + b_q²), each point's prediction error its own; "common": k² (b_p − b_q)²,
    # one relative error for both points of a pair (the same surface at the same incidence from two
    # ranges). Default k = 1, independent (the prediction's own size, as the first fix): measured against
    # the simulator's exact boresight points on hdt1b, the corrected residual's error has a median of
    # 0.75 √(b_p² + b_q²) but 1.8 |b_p − b_q| (the common form with the domes' stated k = 0.67 would
    # under-state it 2.7x; benchmarks/lidar_nav_budget.py --footprint-pair-error)
    footprint_model_error: Annotated[float, Field(ge=0, le=10)] = 1.0
    footprint_error_form: Literal["independent", "common"] = "independent"

    @model_validator(mode="after")
    def _check(self) -> "RegistrationConfig":
        if self.min_correspondence_m > self.max_correspondence_m:
            raise FieldError("min_correspondence_m", "must not exceed max_correspondence_m")
        return self


class LidarNavConfig(StrictModel):
    """LIDAR-aided flight navigation (`lidar_aided`): the navigation filter updated by scan-to-map
    registration of each LIDAR frame, deskewed per pulse with the filter's own prediction."""

    registration: RegistrationConfig = RegistrationConfig()
    map_frames: Annotated[int, Field(ge=1, le=100)] = 3  # the local map: the last registered frames
    min_returns: Annotated[int, Field(ge=10, le=10**7)] = 200  # a frame with fewer returns is not used
    # the Hessian covariance of ICP is optimistic (neighbouring residuals are correlated, the normals
    # noisy: Censi, ICRA 2007): it is multiplied by this before it is fed
    # 100: the normalised innovation is then about 1 per direction on hdt1b (docs/pipeline.md)
    covariance_inflation: Annotated[float, Field(ge=1, le=1e6)] = 100.0
    # a frame whose normalised innovation (χ² per observed direction) exceeds this is not fed
    innovation_gate: Annotated[float, Field(gt=0, le=1e6)] = 25.0
    # how a scan-to-map registration is fed (lidar_aided; docs/pipeline.md): "clone" -- as a measurement of
    # the difference between the current pose error and those of the map frames' epochs, cloned into the
    # filter state (stochastic cloning); "absolute" -- the earlier model, as a measurement of the current
    # error alone (with anchor_covariance), kept to measure against
    relative_model: Literal["clone", "absolute"] = "clone"
    # estimate the accelerometers' 3x3 error matrix (scale factor, misalignment; 9 states, prior from
    # navigation.accel_scale_factor_ppm / accel_misalignment_mrad) in the LIDAR-aided filters. On hdt1b it is
    # the largest IMU error in the window (300 ppm of the burn's acceleration), but the scan-to-map
    # differences do not separate it and the window error is not lower (docs/pipeline.md): off by default
    accel_matrix_states: bool = False
    # relative_model "absolute" only: add the pose covariance of the frame that started the map to every
    # measurement (the map inherits that frame's pose error, which the LIDAR alone cannot observe)
    anchor_covariance: bool = True
    # "pose": the registration's observed directions of [δt, δθ] are fed; "translation": only δt, its
    # rotation marginalised (docs/pipeline.md: a frame's rotation carries the LIDAR-IMU misalignment and
    # the shear of a velocity error during the frame, and the LN-200's attitude is better)
    feed: Literal["pose", "translation"] = "pose"
    # lidar_trn: spacing of the samples of the surveyed model (boards, hemispheres)
    model_spacing_m: Annotated[float, Field(ge=0.01, le=10)] = 0.1
    # lidar_trn: add the ground through the surveyed track monuments to the model (pipeline/survey_model.py;
    # off: on hdt1b it observes the vertical but its glancing returns worsen the attitude, docs/pipeline.md)
    ground_model: bool = False
    ground_spacing_m: Annotated[float, Field(ge=0.05, le=10)] = 0.5
    ground_margin_m: Annotated[float, Field(ge=0, le=1000)] = 30.0  # beyond the target's x-z extent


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

    # at least 1 mm (finer than any LIDAR's range noise); the map's memory (bins x footprint bins) is the
    # resource estimate's (campaign/resources.py)
    bin_m: Annotated[float, Field(ge=0.001, le=100)] = 0.25
    lander_diameter_m: Annotated[float, Field(ge=0.1, le=100)] = 3.0  # a lander: 1-10 m between footpads
    roughness_threshold_m: Annotated[float, Field(gt=0, le=100)] = 0.5
    slope_threshold_deg: Annotated[float, Field(gt=0, lt=90)] = 15.0
    # every bin within this distance of an exceeding bin gets cost 2.0 (the paper: "all bins in the cost map
    # within the size of the lander of this bin"). None: the lander *radius* -- roughness and slope are
    # already properties of the lander disc around a bin, so a radius reaches every bin whose own
    # footprint overlaps the exceeding bin's centre (docs/pipeline.md, "Cost map")
    dilation_radius_m: Optional[Metres] = None
    robust: Literal["lts", "lsq"] = "lts"  # least trimmed squares (Rousseeuw) or plain least squares
    lts_coverage: Annotated[float, Field(gt=0.3, le=1.0)] = 0.5
    lts_steps: Annotated[int, Field(ge=1, le=50)] = 8
    # a footprint is evaluated (known) when no point of it is farther than max_data_gap_m from a bin with
    # data: a hazard of that radius (the smallest that matters: 0.5 m) cannot hide between the samples.
    max_data_gap_m: Optional[Metres] = 0.5
    # optional older criterion: the bin itself holds data and this fraction of the disc's bins does
    min_disc_coverage: Optional[Annotated[float, Field(gt=0, le=1)]] = None
    min_samples_per_bin: Annotated[int, Field(ge=1, le=10**6)] = 1
    # roughness estimator: "paper" -- the residuals of the bin means from the footprint's plane (the paper:
    # "averaging of samples in each terrain map bin"); "max_sample" -- the highest / lowest *sample* of each
    # bin against the plane where it lies (reaches a hemisphere's apex; docs/pipeline.md, "Roughness")
    roughness_from: Literal["paper", "max_sample"] = "paper"
    # terrain samples: height h relative to the surveyed target plane within [lo, hi]; others (ground
    # in front of the wall at glancing incidence, poles and lights in front of it, returns from deep
    # behind the face through the gaps between vans) are dropped before binning. None: keep all.
    height_window_m: Optional[tuple[Annotated[float, Field(ge=-1e4, le=1e4)],
                                    Annotated[float, Field(ge=-1e4, le=1e4)]]] = (-1.0, 2.0)
    # samples deeper than the window's lower bound are returns from behind the face -- a hole (the 1 m
    # gaps between vans, beyond the wall's edge), not noise: a known footprint holding one is at least
    # as rough as that sample is deep (> |lo| = 1 m > the threshold). False: they are only dropped.
    holes_are_hazards: bool = True
    # survey points that define the target plane
    plane_kinds: Annotated[tuple[Name, ...], Field(max_length=20)] = ("board_corner", "hemisphere")
    margin_m: Metres = 1.0  # map extent: the surveyed target's extent plus this

    @field_validator("roughness_from", mode="before")
    @classmethod
    def _legacy_roughness_names(cls, v: Any) -> Any:
        # the names before issue 13, so older run directories' manifests still load and reprocess
        return {"samples": "max_sample", "bin_mean": "paper"}.get(v, v) if isinstance(v, str) else v

    @model_validator(mode="after")
    def _check(self) -> "HazardConfig":
        w = self.height_window_m
        if w is not None and not w[0] < w[1]:
            raise FieldError("height_window_m", f"must be (lo, hi) with lo < hi, got {w}")
        return self


class SiteConfig(_Stage):
    divert_range_m: Annotated[float, Field(gt=0, le=1e4)] = 20.0
    # the nominal aim point in target-plane map coordinates (u, v); None: the map centre
    aim_point_m: Optional[tuple[Annotated[float, Field(ge=-1e4, le=1e4)],
                                Annotated[float, Field(ge=-1e4, le=1e4)]]] = None
    # costs within this of the lowest are ties, broken by clearance
    cost_tie: Annotated[float, Field(ge=0, le=100)] = 0.05
    # the cost margin: a site's own cost (roughness / threshold + slope / threshold over its footprint)
    # must be at most this; 0.5 keeps half the tolerance in reserve (cost 1.0 is a footprint at one
    # threshold). Cost 2.0 marks dilated bins, so the margin is below 2.
    max_cost: Annotated[float, Field(ge=0, lt=2.0)] = 0.5
    # "far from hazards": the distance from the site to the nearest unsafe or unknown bin (or the map's
    # edge) must be at least this. None: the lander radius, so every bin of its footprint is known and safe.
    min_clearance_m: Optional[Metres] = None


class PipelineConfig(StrictModel):
    """Stages of the detection chain and their parameters."""

    trajectories: Annotated[tuple[Literal["truth_truth", "flight", "flight_truth", "lidar_aided", "lidar_trn"], ...],
                            Field(max_length=10)] = ("truth_truth", "flight_truth", "flight", "lidar_aided", "lidar_trn")
    # trajectories used for products
    motion_correct: Annotated[tuple[Name, ...], Field(max_length=20)] = ("truth_truth", "flight_truth", "lidar_aided",
                                                                         "lidar_trn")
    ldm: LdmPositionConfig = LdmPositionConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    digicam: DigicamReadConfig = DigicamReadConfig()
    centroids: CentroidConfig = CentroidConfig()
    attitude: AttitudeConfig = AttitudeConfig()
    navigation: NavigationConfig = NavigationConfig()
    lidar_nav: LidarNavConfig = LidarNavConfig()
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
