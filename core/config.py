"""Shared configuration helpers: the strict pydantic base and readable error messages.

Cross-field validators raise `FieldError(relative_path, reason)`; `format_validation_error`
joins the model's location with that relative path, so every message names the full dotted
field path, e.g. ``target.hemispheres.4.center_m: ...``.
"""
from __future__ import annotations

import hashlib
import json
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError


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
