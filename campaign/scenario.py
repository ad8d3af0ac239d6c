"""The scenario: every section's configuration in one validated model, loaded from YAML.

A SCENARIO argument is a built-in name (`hdtsim scenarios`) or a path to a YAML file.
Overrides `a.b.c=value` are applied to the raw mapping before validation (values parsed as YAML),
so a bad override fails like a bad file: with its dotted path and the reason.
"""
from __future__ import annotations

import functools
import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Iterable

import yaml
from pydantic import BaseModel, Field, ValidationError, model_validator

from hdtsim.core.config import (MAX_NAME_LEN, ConfigError, FieldError, Seed, StrictModel, Text, content_hash,
                                 format_validation_error)
from hdtsim.campaign.design_config import DesignConfig
from hdtsim.core.yamlio import YamlError, load_yaml
from hdtsim.lidarsim.config import BeamConfig, LidarConfig, WaveformConfig
from hdtsim.pipeline.config import PipelineConfig
from hdtsim.render.config import DigicamConfig
from hdtsim.sled.config import InstrumentsConfig, SledConfig
from hdtsim.targets.config import TargetConfig
from hdtsim.validation.config import ValidationConfig


class Scenario(StrictModel):
    name: Annotated[str, Field(max_length=MAX_NAME_LEN)] = "custom"
    description: Text = ""
    seed: Seed = 0
    target: TargetConfig = TargetConfig()
    sled: SledConfig = SledConfig()
    instruments: InstrumentsConfig = InstrumentsConfig()
    lidar: LidarConfig = LidarConfig()
    digicam: DigicamConfig = DigicamConfig()
    pipeline: PipelineConfig = PipelineConfig()
    validation: ValidationConfig = ValidationConfig()
    design: DesignConfig = DesignConfig()  # the design check's requirements (hdtsim design)

    @model_validator(mode="before")
    @classmethod
    def _registration_knows_its_lidar(cls, data: Any) -> Any:
        """The registration's footprint model (pipeline.lidar_nav.registration, issue 18) describes the
        scenario's own LIDAR, as the flight software knows its instrument's datasheet: where the scenario
        does not set its beam_divergence_mrad, pulse_fwhm_ns, cfd_fraction or footprint, they are
        lidar.beam.divergence_mrad, lidar.waveform.pulse_fwhm_ns and cfd_fraction, and footprint "none"
        for a receiver not timed by a constant-fraction discriminator (lidar.waveform.timing; the model is
        the CFD's). Values the scenario sets are kept (a mismatched model is a legitimate experiment); a
        pipeline section given as a built PipelineConfig is kept whole. The defaults agree: hdt1b and
        small resolve to the same values as before."""
        if not isinstance(data, dict) or isinstance(data.get("pipeline"), BaseModel):
            return data

        def at(obj: Any, *path: str) -> Any:
            for k in path:
                obj = obj.get(k) if isinstance(obj, dict) else getattr(obj, k, None)
                if obj is None:
                    return None
            return obj

        lidar = data.get("lidar")
        wave = WaveformConfig.model_fields
        derived = {"beam_divergence_mrad": (at(lidar, "beam", "divergence_mrad"),
                                            BeamConfig.model_fields["divergence_mrad"].default),
                   "pulse_fwhm_ns": (at(lidar, "waveform", "pulse_fwhm_ns"), wave["pulse_fwhm_ns"].default),
                   "cfd_fraction": (at(lidar, "waveform", "cfd_fraction"), wave["cfd_fraction"].default)}
        pipe = data.get("pipeline")
        nav = at(pipe, "lidar_nav")
        reg = at(nav, "registration")
        if not all(isinstance(x, (dict, type(None))) for x in (pipe, nav, reg)):
            return data  # not mappings: the schema's own error names them
        reg = dict(reg or {})
        for key, (value, default) in derived.items():
            v = default if value is None else value
            if key not in reg and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                reg[key] = float(v)
        timing = at(lidar, "waveform", "timing") or wave["timing"].default
        if "footprint" not in reg and timing != "cfd":
            reg["footprint"] = "none"
        return {**data, "pipeline": {**(pipe or {}), "lidar_nav": {**(nav or {}), "registration": reg}}}

    @model_validator(mode="after")
    def _sled_fits_the_track(self) -> "Scenario":
        """The sled's profile against the target's track (the sections meet here): it must reach the brake,
        stop before the track's end and open its window after the start; the LED and the sled survey
        must fall inside the record. The same rules as the sled simulation's, checked at load time so a
        run is refused before anything is written."""
        pc = self.sled.profile
        events, why = profile_events(self)
        if why is not None:
            raise FieldError(*why)
        t0, t1 = -pc.pre_release_s, events["rest"] + pc.post_rest_s  # inside the knots' span
        led = self.instruments.timing.led_time_s
        if led is not None and not t0 <= led <= t1:
            raise FieldError("instruments.timing.led_time_s", f"{led} s is outside the record [{t0:.3f}, {t1:.3f}] s")
        st = self.sled.survey.time_s
        if st is not None and st < t0:
            raise FieldError("sled.survey.time_s", f"{st} s is before the record starts ({t0:.3f} s: "
                                                   "sled.profile.pre_release_s before release)")
        return self

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, width=120)

    def section_hash(self, section: str) -> str:
        return content_hash(getattr(self, section).model_dump(mode="json"))


def profile_events(sc: "Scenario") -> tuple[dict[str, float], tuple[str, str] | None]:
    """The named instants of the sled's run (release, burnout, window_start, target_pass, window_end,
    brake_start, rest: test time, s) and None; or ({}, (field, reason)) when the profile does not fit the
    target's track. sled.trajectory.build_profile's own rules, from the scenario alone."""
    return _profile_events(sc.sled.profile, float(sc.target.wall.origin_mrf_m[2]), float(sc.target.track.length_m))


@functools.lru_cache(maxsize=512)
def _profile_events(pc, z_target_m: float, track_length_m: float) -> tuple[dict[str, float], tuple[str, str] | None]:
    # a few ms of root finding: cached by value (the profile section is immutable)
    from hdtsim.sled.trajectory import build_profile

    try:
        return dict(build_profile(pc, z_target_m, track_length_m).events), None
    except ConfigError as exc:
        return {}, exc.errors[0]


def builtin_names() -> list[str]:
    folder = resources.files("hdtsim.campaign") / "scenarios"
    return sorted(p.name.removesuffix(".yaml") for p in folder.iterdir() if p.name.endswith(".yaml"))


def builtin_description(name: str) -> str:
    return str(_read_builtin(name).get("description", ""))


def _read_builtin(name: str) -> dict[str, Any]:
    text = (resources.files("hdtsim.campaign") / "scenarios" / f"{name}.yaml").read_text()
    return load_yaml(text, f"built-in scenario {name!r}") or {}


def read_yaml_file(path: Path, what: str = "scenario") -> Any:
    """A YAML file's document within core.yamlio's limits; ConfigError naming the file otherwise."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError([("<file>", f"cannot read: {exc.strerror or exc}")], source=str(path)) from None
    try:
        return load_yaml(data, "")
    except YamlError as exc:
        raise ConfigError([("<file>", exc.reason)], source=str(path)) from None


def load_raw(scenario: str | Path) -> tuple[dict[str, Any], str]:
    """The raw mapping of a built-in name or a YAML path, and a label for messages."""
    s = str(scenario)
    if s in builtin_names():
        return _read_builtin(s), f"built-in scenario {s!r}"
    path = Path(s)
    if not path.is_file():
        raise ConfigError([("<scenario>", f"{s!r} is neither a built-in scenario ({', '.join(builtin_names())}) "
                                          "nor an existing YAML file")])
    raw = read_yaml_file(path)
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError([("<root>", "a scenario file must hold a mapping of sections")], source=str(path))
    return raw, str(path)


def _unwrap(tp: Any) -> list[Any]:
    """The candidate types of an annotation (Optional/Union/Annotated unwrapped)."""
    import typing

    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _unwrap(typing.get_args(tp)[0])
    if origin is typing.Union or (origin is not None and getattr(origin, "__name__", "") == "UnionType"):
        out: list[Any] = []
        for a in typing.get_args(tp):
            if a is not type(None):
                out.extend(_unwrap(a))
        return out
    import types

    if isinstance(tp, types.UnionType):
        return [x for a in tp.__args__ if a is not type(None) for x in _unwrap(a)]
    return [tp]


def override_path_error(parts: list[str], model: Any = None) -> str | None:
    """Why a dotted override path is not a field of the scenario schema (None when it is): every
    part must be a field of its section, an index into a list, or a key of a mapping."""
    import typing

    from pydantic import BaseModel

    types_ = [model or Scenario]
    for i, part in enumerate(parts):
        here = ".".join(parts[:i]) or "<root>"
        nxt: list[Any] = []
        for tp in types_:
            origin = typing.get_origin(tp)
            if tp is Any or tp is object:
                return None  # free-form (e.g. a plug-in's params): anything below is the user's
            if isinstance(tp, type) and issubclass(tp, BaseModel):
                if part in tp.model_fields:
                    nxt.extend(_unwrap(tp.model_fields[part].annotation))
            elif origin in (list, tuple) or tp in (list, tuple):
                if part.isdigit():
                    args = [a for a in typing.get_args(tp) if a is not Ellipsis]
                    nxt.extend(x for a in (args or [Any]) for x in _unwrap(a))
            elif origin is dict or tp is dict:
                args = typing.get_args(tp)
                nxt.extend(_unwrap(args[1]) if len(args) == 2 else [Any])
        if not nxt:
            models = [t for t in types_ if isinstance(t, type) and issubclass(t, BaseModel)]
            if models:
                fields = sorted({f for m in models for f in m.model_fields})
                return f"unknown key: {here} has no field {part!r} (fields: {', '.join(fields)})"
            if any(typing.get_origin(t) in (list, tuple) for t in types_):
                return f"{here} is a list: {part!r} is not an index"
            return f"{here} is a value, not a section: it has no field {part!r}"
        types_ = nxt
    return None


def apply_overrides(raw: dict[str, Any], overrides: Iterable[str], check_schema: bool = True) -> dict[str, Any]:
    """Apply `a.b.c=value` overrides (list items by index: `target.boards.0.width_m=3`). Each path
    is checked against the scenario schema first (`check_schema`), so a typo or a path through a
    value is refused naming it, before anything is changed."""
    import copy

    out = copy.deepcopy(raw)
    errors: list[tuple[str, str]] = []
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            errors.append((str(item), "an override must look like a.b.c=value"))
            continue
        key, value_text = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not key or any(not p for p in parts):
            errors.append((key or item, "an override path is dotted field names, e.g. lidar.scan.prf_hz"))
            continue
        why = override_path_error(parts) if check_schema else None
        if why:
            errors.append((key, why))
            continue
        try:
            value = load_yaml(value_text, "")
        except YamlError as exc:
            if "not valid YAML" not in exc.reason:
                errors.append((key, exc.reason))
                continue
            value = value_text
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
            elif isinstance(node, dict):
                if part not in node or node[part] is None:
                    node[part] = [] if nxt.isdigit() else {}
                node = node[part]
            else:
                errors.append((key, f"{'.'.join(parts[:i]) or '<root>'} is a value, not a section"))
                ok = False
                break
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
