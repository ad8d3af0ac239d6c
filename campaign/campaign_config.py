"""The campaign file: a base scenario, overrides, sweep axes, Monte Carlo repetitions, what to keep.

    name: radius_vs_sigma
    base: small                      # a built-in scenario name or a YAML path (relative to this file)
    overrides:                       # dotted path -> value, applied to the base before the sweep
      target.tessellation.tolerance_m: 0.01
    seed: 7                          # campaign seed; repetition k runs with derive_seed(seed, "rep{k}")
    repetitions: 2                   # Monte Carlo repetitions of every sweep point
    stages: [target]                 # optional: restrict the chain (default: every stage)
    keep: metrics                    # "all": whole run directory; "metrics": drop bulky files
    sweep:
      combine: grid                  # grid: Cartesian product of the axes; zip: axes paired element-wise
      axes:
        - path: target.survey.point_sigma_m
          values: [0.001, 0.01]      # explicit list
        - path: target.hemispheres.0.radius_m
          linspace: [0.5, 1.0, 3]    # start, stop, num (also logspace: [start, stop, num] in decades)
        - path: lidar.beam.divergence_mrad
          random: {dist: uniform, low: 1.0, high: 3.0, n: 4}   # draws from the campaign seed
        - path: target.lights
          values: [[...], [...]]     # whole sub-trees are values too
          labels: [wall_only, with_poles]   # recorded in the results table instead of the values

Every expanded case is validated as a Scenario when the campaign is loaded (`campaign.sweep.expand`),
so an unknown dotted path or a bad value fails before any case runs, naming the path and the case.
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import Field, ValidationError, field_validator, model_validator

from hdtsim.core.config import ConfigError, FieldError, Name, Seed, StrictModel, Text, format_validation_error

# Bounds (docs/limits.md). Swept values are validated as scenario fields when the cases are expanded;
# these bound the campaign itself: at most MAX_CASES cases (each is validated on loading, ~2 ms, and
# runs for seconds to minutes), finite distribution parameters, logspace exponents within float range.
MAX_CASES = 100_000
MAX_AXIS_VALUES = 100_000
Num = Annotated[float, Field(ge=-1e15, le=1e15)]
Exponent = Annotated[float, Field(ge=-300, le=300)]  # a logspace end (decades): 10**300 is still finite
Count = Annotated[int, Field(ge=1, le=MAX_AXIS_VALUES)]

DistName = Literal["uniform", "loguniform", "normal", "lognormal", "integers", "choice"]


class RandomAxis(StrictModel):
    """`n` draws from a distribution, from the campaign seed's stream `campaign.sweep.<path>`."""

    dist: DistName
    n: Count
    low: Optional[Num] = None      # uniform, loguniform, integers (inclusive)
    high: Optional[Num] = None     # uniform, loguniform, integers (inclusive)
    mean: Optional[Num] = None     # normal; lognormal: mean of the underlying normal
    std: Optional[Annotated[float, Field(ge=0, le=1e15)]] = None  # normal; lognormal: sigma of the underlying normal
    values: Optional[Annotated[list[Any], Field(max_length=MAX_AXIS_VALUES)]] = None  # choice
    # choice (normalised)
    weights: Optional[Annotated[list[Annotated[float, Field(ge=0, le=1e15)]], Field(max_length=MAX_AXIS_VALUES)]] = None
    round: Optional[Annotated[int, Field(ge=0, le=15)]] = None  # decimals to round floats to

    @model_validator(mode="after")
    def _check(self) -> "RandomAxis":
        need = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "integers": ("low", "high"),
                "normal": ("mean", "std"), "lognormal": ("mean", "std"), "choice": ("values",)}[self.dist]
        for k in need:
            if getattr(self, k) is None:
                raise FieldError(k, f"required by dist {self.dist!r}")
        if self.dist in ("uniform", "loguniform", "integers") and self.high < self.low:
            raise FieldError("high", "must not be smaller than low")
        if self.dist == "loguniform" and self.low <= 0:
            raise FieldError("low", "must be positive for loguniform")
        if self.dist == "lognormal" and self.mean + 10 * self.std > 700:
            raise FieldError("mean", "exp(mean + 10 std) overflows a float: mean + 10 std must stay below 700")
        if self.dist == "choice":
            if not self.values:
                raise FieldError("values", "must not be empty")
            if self.weights is not None:
                if len(self.weights) != len(self.values):
                    raise FieldError("weights", f"needs {len(self.values)} entries, one per value")
                if sum(self.weights) <= 0:
                    raise FieldError("weights", "must not all be zero")
        return self


class Axis(StrictModel):
    """One sweep axis over a config field named by its dotted path (list items by index)."""

    path: Annotated[str, Field(max_length=500)]
    values: Optional[Annotated[list[Any], Field(max_length=MAX_AXIS_VALUES)]] = None
    linspace: Optional[tuple[Num, Num, Count]] = None
    logspace: Optional[tuple[Exponent, Exponent, Count]] = None
    random: Optional[RandomAxis] = None
    # names for `values` (e.g. light layouts): the results table records the name, not the value
    labels: Optional[Annotated[list[Name], Field(max_length=MAX_AXIS_VALUES)]] = None

    def size(self) -> int:
        if self.values is not None:
            return len(self.values)
        if self.random is not None:
            return self.random.n
        return int((self.linspace or self.logspace)[2])

    @field_validator("path")
    @classmethod
    def _path(cls, v: str) -> str:
        parts = v.split(".")
        if not v or any(not p for p in parts):
            raise ValueError(f"{v!r} is not a dotted path like target.survey.point_sigma_m")
        if parts[0] in ("seed", "name", "description"):
            raise ValueError(f"{v!r} cannot be swept (use repetitions for seeds)")
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> "Axis":
        given = [k for k in ("values", "linspace", "logspace", "random") if getattr(self, k) is not None]
        if len(given) != 1:
            raise FieldError("values", f"give exactly one of values, linspace, logspace, random (got {given or 'none'})")
        if self.values is not None and not self.values:
            raise FieldError("values", "must not be empty")
        if self.labels is not None:
            if self.values is None or len(self.labels) != len(self.values):
                raise FieldError("labels", "needs one label per entry of values")
            if len(set(self.labels)) != len(self.labels):
                raise FieldError("labels", "must be distinct")
        return self


class Sweep(StrictModel):
    combine: Literal["grid", "zip"] = "grid"
    axes: list[Axis] = Field(default_factory=list, max_length=100)

    @model_validator(mode="after")
    def _check(self) -> "Sweep":
        seen: dict[str, int] = {}
        for i, ax in enumerate(self.axes):
            if ax.path in seen:
                raise FieldError(f"axes.{i}.path", f"{ax.path!r} is swept twice (also axes.{seen[ax.path]})")
            seen[ax.path] = i
        return self


class CampaignConfig(StrictModel):
    name: Name = "campaign"
    description: Text = ""
    base: Annotated[str, Field(max_length=4096)] = "small"
    overrides: Union[Annotated[dict[Annotated[str, Field(max_length=500)], Any], Field(max_length=10_000)],
                     Annotated[list[Annotated[str, Field(max_length=100_000)]], Field(max_length=10_000)]] = \
        Field(default_factory=dict)
    seed: Seed = 0
    repetitions: Annotated[int, Field(ge=1, le=MAX_CASES)] = 1
    stages: Optional[Annotated[list[Name], Field(max_length=20)]] = None
    keep: Literal["all", "metrics"] = "all"
    sweep: Sweep = Sweep()

    @model_validator(mode="after")
    def _n_cases(self) -> "CampaignConfig":
        import math

        sizes = [ax.size() for ax in self.sweep.axes]
        points = (math.prod(sizes) if self.sweep.combine == "grid" else min(sizes)) if sizes else 1
        n = points * self.repetitions
        if n > MAX_CASES:
            raise FieldError("sweep" if sizes else "repetitions",
                             f"{n} cases ({points} sweep points x {self.repetitions} repetitions); at most {MAX_CASES}")
        return self

    @field_validator("stages")
    @classmethod
    def _stages(cls, v: Optional[list[str]]) -> Optional[list[str]]:
        if v is None:
            return v
        from hdtsim.campaign.runner import STAGES

        known = [s.name for s in STAGES]
        for i, name in enumerate(v):
            if name not in known:
                raise FieldError(str(i), f"unknown stage {name!r} (the runner has: {', '.join(known) or 'none'})")
        return v

    @field_validator("overrides")
    @classmethod
    def _overrides(cls, v: Union[dict[str, Any], list[str]]) -> Union[dict[str, Any], list[str]]:
        if isinstance(v, list):
            for i, item in enumerate(v):
                if "=" not in item:
                    raise FieldError(str(i), "an override must look like a.b.c=value")
        return v


def load_campaign(path: str | Path) -> tuple[CampaignConfig, Path]:
    """Read and validate a campaign file (its cases are expanded and validated by `sweep.expand`).

    Returns the config and the folder relative paths in it are resolved against."""
    path = Path(path)
    if not path.exists():
        raise ConfigError([("<campaign>", f"{str(path)!r}: no such campaign file")])
    from hdtsim.campaign.scenario import read_yaml_file

    raw = read_yaml_file(path, "campaign")
    if not isinstance(raw, dict):
        raise ConfigError([("<root>", "a campaign file must hold a mapping")], source=str(path))
    try:
        return CampaignConfig.model_validate(raw), path.resolve().parent
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc), source=str(path)) from None
