"""Shared configuration helpers: the strict pydantic base and readable error messages.

Cross-field validators raise `FieldError(relative_path, reason)`; `format_validation_error`
joins the model's location with that relative path, so every message names the full dotted
field path, e.g. ``target.hemispheres.4.center_m: ...``.
"""
from __future__ import annotations

import hashlib
import json
import math
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

# ------------------------------------------------------------------------------------------ bounds
# Physical bounds shared by every section (docs/limits.md). Every int and float field of a scenario
# has a lower and an upper bound stated in its schema (tests/test_hostile_config.py walks the schema
# and fails on a field without both); these are the common ones.
MRF_EXTENT_M = 1.0e5  # positions within ±100 km of the MRF origin (monument M0): the longest sled
#                       track (Holloman HHSTT) is 15.5 km; beyond 1e5 m a float32 ray loses millimetres
TEST_TIME_S = 1.0e6  # test times within ±1e6 s (11.6 days) of release: a sled record lasts minutes
SEED_MAX = 2**63 - 1  # numpy's SeedSequence takes any int; 63 bits keeps seeds exact in JSON and Parquet
BENCH_EXTENT_M = 10.0  # mounts on the sled's optical bench: the sled is a few metres long
WALL_EXTENT_M = 1.0e4  # wall-frame (u, v) coordinates: the largest wall is 50 vans (under 10 km)
MAX_NAME_LEN = 200  # ids and names (they become table cells, file names, report captions)
MAX_TEXT_LEN = 10_000  # free text (descriptions)

MrfCoord = Annotated[float, Field(ge=-MRF_EXTENT_M, le=MRF_EXTENT_M)]
MrfPoint = tuple[MrfCoord, MrfCoord, MrfCoord]
BenchCoord = Annotated[float, Field(ge=-BENCH_EXTENT_M, le=BENCH_EXTENT_M)]
BenchPoint = tuple[BenchCoord, BenchCoord, BenchCoord]
WallCoord = Annotated[float, Field(ge=-WALL_EXTENT_M, le=WALL_EXTENT_M)]
TestTime = Annotated[float, Field(ge=-TEST_TIME_S, le=TEST_TIME_S)]
Seed = Annotated[int, Field(ge=0, le=SEED_MAX)]
Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME_LEN)]
Text = Annotated[str, Field(max_length=MAX_TEXT_LEN)]
# free-form plug-in parameters (a stage's `params`): JSON-like values, bounded in size and depth
PARAMS_MAX_DEPTH = 16
PARAMS_MAX_ITEMS = 10_000


def check_free_form(value: Any, what: str = "value", depth: int = 0, budget: list[int] | None = None) -> None:
    """Refuse what a plug-in's free-form `params` must not hold: NaN or ±inf floats, ints beyond
    64 bits, nesting deeper than PARAMS_MAX_DEPTH, more than PARAMS_MAX_ITEMS values, non-string keys,
    strings longer than MAX_TEXT_LEN. Raises FieldError naming the relative path."""
    budget = budget if budget is not None else [PARAMS_MAX_ITEMS]
    budget[0] -= 1
    if budget[0] < 0:
        raise FieldError("", f"more than {PARAMS_MAX_ITEMS} values")
    if depth > PARAMS_MAX_DEPTH:
        raise FieldError("", f"nested deeper than {PARAMS_MAX_DEPTH} levels")
    if isinstance(value, bool) or value is None:
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise FieldError("", f"{what} is {value}: a parameter must be a finite number")
        return
    if isinstance(value, int):
        if abs(value) > SEED_MAX:
            raise FieldError("", f"{what}: an integer beyond 64 bits")
        return
    if isinstance(value, str):
        if len(value) > MAX_TEXT_LEN:
            raise FieldError("", f"{what}: a string of {len(value)} characters (at most {MAX_TEXT_LEN})")
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise FieldError("", f"{what}: the key {k!r} is not a string")
            try:
                check_free_form(v, f"{what}.{k}", depth + 1, budget)
            except FieldError as exc:
                raise FieldError(f"{k}.{exc.path}".rstrip("."), exc.reason) from None
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            try:
                check_free_form(v, f"{what}.{i}", depth + 1, budget)
            except FieldError as exc:
                raise FieldError(f"{i}.{exc.path}".rstrip("."), exc.reason) from None
        return
    raise FieldError("", f"{what}: a {type(value).__name__} is not a parameter value "
                         "(numbers, strings, booleans, lists and mappings only)")


class StrictModel(BaseModel):
    """Unknown keys are errors (a typo must not pass silently); NaN and ±inf are refused in every float
    field (every comparison with NaN is false, so no cross-field check could catch one); models are
    immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


_MARK = "\x1f"  # separates a relative field path from the reason inside a ValueError message


class FieldError(ValueError):
    """A cross-field error about the field at `path` (dotted, relative to the validating model)."""

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{_MARK}{path}{_MARK}{reason}")


class ConfigError(ValueError):
    """A configuration that failed validation; `errors` holds (dotted_path, reason) pairs."""

    def __init__(self, errors: list[tuple[str, str]], source: str = ""):
        self.errors = errors
        self.source = source
        where = f" in {source}" if source else ""
        lines = [f"invalid configuration{where}:"] + [f"  {p}: {r}" for p, r in errors]
        super().__init__("\n".join(lines))


def format_validation_error(exc: ValidationError, prefix: str = "") -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for err in exc.errors():
        loc = [str(p) for p in err.get("loc", ())]
        msg = str(err.get("msg", ""))
        if _MARK in msg:
            _, rel, reason = msg.split(_MARK, 2)
            if rel:
                loc.extend(rel.split("."))
            msg = reason
        else:
            msg = msg.removeprefix("Value error, ")
        if err.get("type") == "extra_forbidden":
            msg = "unknown key (not a field of this section; check the spelling)"
        path = ".".join(([prefix] if prefix else []) + loc)
        out.append((path or "<root>", msg))
    return out


def content_hash(obj: Any) -> str:
    """A stable hash of a JSON-able object (keys sorted)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
