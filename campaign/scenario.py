"""The scenario: every section's configuration in one validated model, loaded from YAML.

A SCENARIO argument is a built-in name (`hdtsim scenarios`) or a path to a YAML file.
Overrides `a.b.c=value` are applied to the raw mapping before validation (values parsed as YAML),
so a bad override fails like a bad file: with its dotted path and the reason.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Iterable

import yaml
from pydantic import Field, ValidationError

from hdtsim.core.config import ConfigError, StrictModel, content_hash, format_validation_error
from hdtsim.lidarsim.config import LidarConfig
from hdtsim.pipeline.config import PipelineConfig
from hdtsim.render.config import DigicamConfig
from hdtsim.sled.config import InstrumentsConfig, SledConfig
from hdtsim.targets.config import TargetConfig
from hdtsim.validation.config import ValidationConfig


class Scenario(StrictModel):
    name: str = "custom"
    description: str = ""
    seed: Annotated[int, Field(ge=0)] = 0
    target: TargetConfig = TargetConfig()
    sled: SledConfig = SledConfig()
    instruments: InstrumentsConfig = InstrumentsConfig()
    lidar: LidarConfig = LidarConfig()
    digicam: DigicamConfig = DigicamConfig()
    pipeline: PipelineConfig = PipelineConfig()
    validation: ValidationConfig = ValidationConfig()

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, width=120)

    def section_hash(self, section: str) -> str:
        return content_hash(getattr(self, section).model_dump(mode="json"))


def builtin_names() -> list[str]:
    folder = resources.files("hdtsim.campaign") / "scenarios"
    return sorted(p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml"))


def builtin_description(name: str) -> str:
    return str(_read_builtin(name).get("description", ""))


def _read_builtin(name: str) -> dict[str, Any]:
    text = (resources.files("hdtsim.campaign") / "scenarios" / f"{name}.yaml").read_text()
    return yaml.safe_load(text) or {}


def load_raw(scenario: str | Path) -> tuple[dict[str, Any], str]:
    """The raw mapping of a built-in name or a YAML path, and a label for messages."""
    s = str(scenario)
    if s in builtin_names():
        return _read_builtin(s), f"built-in scenario {s!r}"
    path = Path(s)
    if not path.exists():
        raise ConfigError([("<scenario>", f"{s!r} is neither a built-in scenario ({', '.join(builtin_names())}) "
                                          "nor an existing YAML file")])
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError([("<file>", f"not valid YAML: {exc}")], source=str(path)) from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError([("<root>", "a scenario file must hold a mapping of sections")], source=str(path))
    return raw, str(path)


def apply_overrides(raw: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply `a.b.c=value` overrides (list items by index: `target.boards.0.width_m=3`)."""
    import copy

    out = copy.deepcopy(raw)
    errors: list[tuple[str, str]] = []
    for item in overrides:
        if "=" not in item:
            errors.append((item, "an override must look like a.b.c=value"))
            continue
        key, value_text = item.split("=", 1)
        key = key.strip()
        try:
            value = yaml.safe_load(value_text)
        except yaml.YAMLError:
            value = value_text
        parts = key.split(".")
        node: Any = out
        ok = True
        for i, part in enumerate(parts[:-1]):
            nxt = parts[i + 1]
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    errors.append((key, f"{'.'.join(parts[:i + 1])}: no list item {part}"))
                    ok = False
                    break
                node = node[int(part)]
            else:
                if part not in node or node[part] is None:
                    node[part] = [] if nxt.isdigit() else {}
                node = node[part]
        if not ok:
            continue
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) > len(node):
                errors.append((key, f"no list item {last}"))
                continue
            if int(last) == len(node):
                node.append(value)
            else:
                node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            errors.append((key, f"{'.'.join(parts[:-1])} is not a section"))
    if errors:
        raise ConfigError(errors, source="--set")
    return out


def load_scenario(scenario: str | Path = "hdt1b", overrides: Iterable[str] = (), seed: int | None = None) -> Scenario:
    """Load, override and validate; raises ConfigError with dotted paths and reasons."""
    raw, label = load_raw(scenario)
    raw = apply_overrides(raw, overrides)
    if seed is not None:
        raw["seed"] = seed
    try:
        return Scenario.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc), source=label) from None
