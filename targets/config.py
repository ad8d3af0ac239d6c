"""Configuration of the test article: sea-van wall, boards, hemispheres, lights, track, LDM stand.

Coordinates on the wall are given in the wall frame W (right-handed):
  origin  the near-bottom corner of the van face (the corner closest to the track, at ground)
  u       horizontal along the face, away from the track
  v       up
  w       the face normal, toward the oncoming sled (w > 0 is in front of the face)
With yaw 0, W is rotated from the MRF so that u = -x, v = +y, w = -z: the wall stands on the
right of the track (x < 0) with its face turned toward the approaching sled.
Boards are placed by their lower-left corner (u, v) on the face; hemispheres by their centre
(a, b) on the board's front face, measured from the board's lower-left corner.
"""
from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, field_validator, model_validator

from hdtsim.core.config import FieldError, StrictModel
from hdtsim.targets.geometry import check_target_config, wall_rotation_matrix  # noqa: F401  (re-exported)

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]


class Material(StrictModel):
    """Optical properties: a Lambertian reflectance at the LIDAR wavelength and a visible albedo."""

    reflectance_1064: Annotated[float, Field(gt=0, le=1)]
    albedo_rgb: tuple[Annotated[float, Field(ge=0, le=1)], Annotated[float, Field(ge=0, le=1)],
                      Annotated[float, Field(ge=0, le=1)]]


def _default_materials() -> dict[str, Material]:
    # 1064 nm reflectances: weathered softwood plywood ~0.4-0.5 (USGS/ASTER spectral library
    # wood ~0.45 at 1 um); white-painted acrylic ~0.6 (painted so the LIDAR sees the surface, not
    # through it); painted corrugated steel (sea vans) ~0.3; dull galvanised posts ~0.25.
    return {
        "plywood": Material(reflectance_1064=0.45, albedo_rgb=(0.45, 0.36, 0.25)),
        "acrylic": Material(reflectance_1064=0.60, albedo_rgb=(0.80, 0.80, 0.80)),
        "painted_steel": Material(reflectance_1064=0.30, albedo_rgb=(0.35, 0.20, 0.15)),
        "galvanised_steel": Material(reflectance_1064=0.25, albedo_rgb=(0.40, 0.40, 0.42)),
        "rail_steel": Material(reflectance_1064=0.20, albedo_rgb=(0.30, 0.28, 0.26)),
        "lamp": Material(reflectance_1064=0.50, albedo_rgb=(0.90, 0.90, 0.85)),
    }


class VanConfig(StrictModel):
    """One ISO sea van (container). Default: 40 ft high cube (ISO 668: 12.192 x 2.438 x 2.896 m)."""

    length_m: Pos = 12.192
    depth_m: Pos = 2.438
    height_m: Pos = 2.896


class WallConfig(StrictModel):
    origin_mrf_m: tuple[float, float, float] = (-3.0, 0.0, 700.0)
    yaw_deg: Annotated[float, Field(ge=-90, le=90)] = 0.0
    van: VanConfig = VanConfig()
    count_along: Annotated[int, Field(ge=1, le=50)] = 5
    count_up: Annotated[int, Field(ge=1, le=10)] = 4
    gap_along_m: NonNeg = 1.0
    gap_up_m: NonNeg = 0.0
    material: str = "painted_steel"

    @property
    def length_m(self) -> float:
        return self.count_along * self.van.length_m + (self.count_along - 1) * self.gap_along_m

    @property
    def height_m(self) -> float:
        return self.count_up * self.van.height_m + (self.count_up - 1) * self.gap_up_m


class BoardConfig(StrictModel):
    id: str
    corner_m: tuple[float, float]  # lower-left corner (u, v) on the wall face
    width_m: Pos = 4.88
    height_m: Pos = 3.66
    thickness_m: Pos = 0.019
    standoff_m: NonNeg = 0.0  # gap between the van face and the board's back
    tilt_deg: tuple[Annotated[float, Field(ge=-10, le=10)], Annotated[float, Field(ge=-10, le=10)]] = (0.0, 0.0)
    material: str = "plywood"


class HemisphereConfig(StrictModel):
    board: str
    center_m: tuple[float, float]  # (a, b) on the board face from its lower-left corner
    radius_m: Annotated[float, Field(gt=0, le=5)]
    id: Optional[str] = None
    material: str = "acrylic"


class RadiusDistribution(StrictModel):
    """How the generator draws radii.

    uniform: R ~ U(r_min, r_max).
    choices: R drawn from `values` (with optional `weights`).
    golombek_rapp: diameters D drawn from the Golombek-Rapp (1997) cumulative fractional-area
      model F_k(D) = k exp(-q(k) D), q(k) = 1.79 + 0.152/k, truncated to [2 r_min, 2 r_max].
      The number density of rocks of diameter D follows -dF/dD / (pi D^2 / 4).
    """

    kind: Literal["uniform", "choices", "golombek_rapp"] = "uniform"
    r_min_m: Pos = 0.1
    r_max_m: Pos = 1.0
    values: Optional[list[Pos]] = None
    weights: Optional[list[NonNeg]] = None
    rock_abundance_k: Annotated[float, Field(gt=0, le=0.5)] = 0.08

    @model_validator(mode="after")
    def _check(self) -> "RadiusDistribution":
        if self.r_min_m > self.r_max_m:
            raise FieldError("r_min_m", f"must not exceed r_max_m ({self.r_max_m} m)")
        if self.kind == "choices":
            if not self.values:
                raise FieldError("values", "kind 'choices' needs a non-empty list of radii")
            if self.weights is not None and len(self.weights) != len(self.values):
                raise FieldError("weights", f"needs {len(self.values)} entries, one per value")
            if self.weights is not None and sum(self.weights) <= 0:
                raise FieldError("weights", "must not all be zero")
        return self


class HemisphereGenerator(StrictModel):
    """Seeded placement of extra hemispheres on the boards (the wall is a fixed article, so the
    layout has its own seed, independent of the run seed)."""

    seed: Annotated[int, Field(ge=0)] = 0
    count: Annotated[int, Field(ge=0, le=10000)] = 0
    min_spacing_m: NonNeg = 0.2  # clear gap between hemisphere rims
    edge_margin_m: NonNeg = 0.05  # clear gap between a rim and its board's edge
    radius: RadiusDistribution = RadiusDistribution()
    boards: Optional[list[str]] = None  # default: every board
    max_attempts: Annotated[int, Field(ge=1)] = 200000


class LightConfig(StrictModel):
    """A surveyed light fixture: a glowing sphere of physical size at (u, v, w) in the wall frame."""

    id: str
    position_m: tuple[float, float, float]
    radius_m: Pos = 0.06
    mount: Literal["wall", "pole"] = "wall"
    radiance_w_per_m2_sr: Pos = 2.0e3  # visible-band radiance of the glowing surface


class TrackConfig(StrictModel):
    """Rails along +z from z = 0, with permanent monuments beside them and track markers on them."""

    length_m: Pos = 1000.0
    gauge_m: Pos = 1.435
    rail_width_m: Pos = 0.07
    rail_height_m: Pos = 0.15
    clearance_m: Pos = 2.0  # half-width of the envelope the sled sweeps: nothing of the target in it
    monument_spacing_m: Pos = 1.0
    monument_offset_x_m: float = 1.2  # monuments sit in the ground beside the rails
    monument_radius_m: Pos = 0.01213  # a US quarter
    marker_spacing_m: Pos = 25.0  # track markers on the rail centreline (the piecewise-linear track)


class LdmStandConfig(StrictModel):
    """The laser distance meter's stand, behind the target, beside the track, looking down it."""

    range_centre_mrf_m: tuple[float, float, float] = (2.5, 1.2, 730.0)
    post_width_m: Pos = 0.3


class TessellationConfig(StrictModel):
    tolerance_m: Annotated[float, Field(gt=0, le=0.1)] = 0.005
    angular_tolerance_rad: Annotated[float, Field(gt=0, le=1.5)] = 0.5


class SurveyConfig(StrictModel):
    """Total-station survey errors (1-sigma, per axis)."""

    point_sigma_m: NonNeg = 0.003
    radius_sigma_m: NonNeg = 0.001  # hemisphere radii, measured on the parts before mounting


class TargetConfig(StrictModel):
    wall: WallConfig = WallConfig()
    boards: list[BoardConfig] = Field(default_factory=list)
    hemispheres: list[HemisphereConfig] = Field(default_factory=list)
    generator: HemisphereGenerator = HemisphereGenerator()
    lights: list[LightConfig] = Field(default_factory=list)
    track: TrackConfig = TrackConfig()
    ldm: LdmStandConfig = LdmStandConfig()
    materials: dict[str, Material] = Field(default_factory=_default_materials)
    tessellation: TessellationConfig = TessellationConfig()
    survey: SurveyConfig = SurveyConfig()

    @field_validator("boards")
    @classmethod
    def _unique_boards(cls, boards: list[BoardConfig]) -> list[BoardConfig]:
        seen: dict[str, int] = {}
        for i, b in enumerate(boards):
            if b.id in seen:
                raise FieldError(f"{i}.id", f"duplicate board id {b.id!r} (also boards.{seen[b.id]})")
            seen[b.id] = i
        return boards

    @model_validator(mode="after")
    def _check_geometry(self) -> "TargetConfig":
        check_target_config(self)  # geometry does the arithmetic (it imports nothing of this module)
        return self
