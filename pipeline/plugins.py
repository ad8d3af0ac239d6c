"""Pluggable stages: every stage of the chain is a callable chosen by name in the configuration.

A stage spec is either a registered name (``"paper"``, the paper's algorithm, is the default of
every stage) or an import path ``"package.module:callable"`` naming a user's own implementation,
which must take the same arguments and return the same type as the default (see docs/pipeline.md).

The built-in names are a plain table of import paths (pipeline/registry.py): checking a name imports
nothing, and a stage's module is imported only when the chain resolves it. No stage module imports
this one. A name can also be added at run time:

    register("centroids", "mine")(my_centroids)
    fn = resolve("centroids", cfg.centroids.impl)
"""
from __future__ import annotations

import importlib
from typing import Any, Callable

from hdtsim.pipeline.registry import BUILTIN, STAGE_KINDS

# names added with register() (a user's, at run time); they take precedence over the built-in table
_REGISTERED: dict[str, dict[str, Callable[..., Any]]] = {k: {} for k in STAGE_KINDS}


class PluginError(ValueError):
    pass


def register(kind: str, name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: register `fn` as implementation `name` of stage `kind`."""
    if kind not in _REGISTERED:
        raise PluginError(f"unknown stage kind {kind!r} (one of {', '.join(STAGE_KINDS)})")

    def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
        _REGISTERED[kind][name] = fn
        return fn

    return deco


def is_import_path(spec: str) -> bool:
    return ":" in spec


def registered(kind: str) -> list[str]:
    return sorted(set(BUILTIN[kind]) | set(_REGISTERED[kind]))


def check_spec(kind: str, spec: str) -> str:
    """Validate a spec's form without importing user code or any stage (used by the config)."""
    if not isinstance(spec, str) or not spec:
        raise PluginError("must be a registered name or 'package.module:callable'")
    if is_import_path(spec):
        mod, _, attr = spec.partition(":")
        if not mod or not attr or not all(p.isidentifier() for p in mod.split(".")) \
                or not all(p.isidentifier() for p in attr.split(".")):
            raise PluginError(f"{spec!r} is not of the form 'package.module:callable'")
        return spec
    if spec not in BUILTIN[kind] and spec not in _REGISTERED[kind]:
        raise PluginError(f"no {kind} implementation named {spec!r} (registered: "
                          f"{', '.join(registered(kind))}; or give 'package.module:callable')")
    return spec


def _import(kind: str, spec: str) -> Callable[..., Any]:
    mod_name, _, attr = spec.partition(":")
    try:
        obj: Any = importlib.import_module(mod_name)
    except ImportError as exc:
        raise PluginError(f"{kind}: cannot import {mod_name!r}: {exc}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PluginError(f"{kind}: {mod_name!r} has no attribute {attr!r}") from None
    if not callable(obj):
        raise PluginError(f"{kind}: {spec!r} is not callable")
    return obj


def is_builtin(kind: str, spec: str) -> bool:
    """Whether `spec` names this package's own implementation (not a user's: those may not be safe to
    call from several threads at once, pipeline/parallel.py)."""
    return not is_import_path(spec) and spec in BUILTIN.get(kind, {}) and spec not in _REGISTERED.get(kind, {})


def resolve(kind: str, spec: str) -> Callable[..., Any]:
    """The callable for a stage spec: a registered name or 'package.module:callable'."""
    if kind not in BUILTIN:
        raise PluginError(f"unknown stage kind {kind!r}")
    if is_import_path(spec):
        check_spec(kind, spec)
        return _import(kind, spec)
    if spec in _REGISTERED[kind]:
        return _REGISTERED[kind][spec]
    if spec in BUILTIN[kind]:
        return _import(kind, BUILTIN[kind][spec])
    raise PluginError(f"no {kind} implementation named {spec!r} (registered: {', '.join(registered(kind))})")


def call_stage(kind: str, section: Any, *args: Any) -> Any:
    """Call the implementation named by `section.impl` with the stage's arguments and its config
    section; a user's callable also receives `section.params` as keyword arguments."""
    fn = resolve(kind, section.impl)
    if is_import_path(section.impl):
        return fn(*args, section, **dict(section.params))
    return fn(*args, section)


def plugin_specs(cfg: Any) -> list[tuple[str, str]]:
    """(stage kind, 'package.module:callable') of every stage of a PipelineConfig that names a plug-in."""
    out = []
    for kind in STAGE_KINDS:
        section = getattr(cfg, kind, None)
        spec = getattr(section, "impl", None)
        if isinstance(spec, str) and is_import_path(spec):
            out.append((kind, spec))
    return out


def check_trusted(cfg: Any, user_keys: list[str], source: str) -> None:
    """Refuse (PluginError) a plug-in that a run directory's manifest (`source`) names but the user did
    not: a stage's impl counts as the user's when an override (`--set` key in `user_keys`) sets it
    (`pipeline`, `pipeline.<kind>` or `pipeline.<kind>.impl`). The command line's --trust-plugins skips
    this check; nothing is imported here."""
    for kind, spec in plugin_specs(cfg):
        mine = {"pipeline", f"pipeline.{kind}", f"pipeline.{kind}.impl"}
        if any(k in mine for k in user_keys):
            continue
        module = spec.partition(":")[0]
        raise PluginError(f"{source} names the plug-in pipeline.{kind}.impl = {spec!r} (module {module!r}); hdtsim "
                          f"does not import code named by a run directory: pass --trust-plugins to run it, or name "
                          f"it yourself (--set pipeline.{kind}.impl={spec} or --scenario)")
