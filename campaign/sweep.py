"""Expansion of a campaign into cases, each a validated Scenario with a stable id.

A case is one sweep point x one Monte Carlo repetition. Repetition k of every sweep point runs with
the seed `derive_seed(campaign.seed, f"rep{k}")` (common random numbers: the points of a trade study
see the same noise draws, so differences between points are the swept parameters' doing).

The case id is the content hash of what determines the case's results: the resolved scenario
(which holds the seed) and the stages it runs; the same case in another campaign has the same id.
"""
from __future__ import annotations

import copy
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from hdtsim.campaign.campaign_config import Axis, CampaignConfig, RandomAxis
from hdtsim.campaign.scenario import Scenario, apply_overrides, builtin_names, load_raw
from hdtsim.core.config import ConfigError, content_hash, format_validation_error
from hdtsim.core.seeds import derive_seed, stream

CASE_ID_LEN = 16


@dataclass(frozen=True)
class Case:
    index: int                   # position in the expansion (sweep point major, repetition minor)
    case_id: str
    point: int                   # sweep point index
    rep: int                     # Monte Carlo repetition index
    seed: int
    params: dict[str, Any]       # swept dotted path -> value
    config: dict[str, Any]       # resolved scenario (JSON-able)
    stages: list[str] | None = None

    def label(self) -> str:
        ps = ", ".join(f"{k}={_short(v)}" for k, v in self.params.items())
        return f"case {self.index} [{self.case_id}] ({ps + ', ' if ps else ''}rep {self.rep}, seed {self.seed})"

    def scenario(self) -> Scenario:
        return Scenario.model_validate(self.config)


@dataclass
class Expansion:
    campaign: CampaignConfig
    cases: list[Case]
    param_names: list[str] = field(default_factory=list)

    def by_id(self) -> dict[str, Case]:
        return {c.case_id: c for c in self.cases}


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    s = json.dumps(v) if not isinstance(v, str) else v
    return s if len(s) <= 40 else s[:37] + "..."


def set_path(raw: dict[str, Any], path: str, value: Any) -> None:
    """Set `value` at a dotted path in a raw scenario mapping (list items by index), creating missing
    sections like `apply_overrides` does; an unknown field is caught when the scenario is validated."""
    parts = path.split(".")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        here = ".".join(parts[: i + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError([(path, f"{here}: no list item {part} (the list has {len(node)})")])
            node = node[int(part)]
        elif isinstance(node, dict):
            if part not in node or node[part] is None:
                node[part] = [] if parts[i + 1].isdigit() else {}
            node = node[part]
        else:
            raise ConfigError([(path, f"{'.'.join(parts[:i])} is a value, not a section")])
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) > len(node):
            raise ConfigError([(path, f"no list item {last} (the list has {len(node)})")])
        if int(last) == len(node):
            node.append(copy.deepcopy(value))
        else:
            node[int(last)] = copy.deepcopy(value)
    elif isinstance(node, dict):
        node[last] = copy.deepcopy(value)
    else:
        raise ConfigError([(path, f"{'.'.join(parts[:-1])} is a value, not a section")])


def _to_builtin(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    return v


def axis_values(ax: Axis, campaign_seed: int) -> list[Any]:
    if ax.values is not None:
        return list(ax.values)
    if ax.linspace is not None:
        a, b, n = ax.linspace
        return [float(x) for x in np.linspace(a, b, int(n))]
    if ax.logspace is not None:
        a, b, n = ax.logspace
        return [float(x) for x in np.logspace(a, b, int(n))]
    return _draw(ax.random, stream(campaign_seed, f"campaign.sweep.{ax.path}"))


def _draw(r: RandomAxis, rng: np.random.Generator) -> list[Any]:
    if r.dist == "uniform":
        x = rng.uniform(r.low, r.high, r.n)
    elif r.dist == "loguniform":
        x = np.exp(rng.uniform(np.log(r.low), np.log(r.high), r.n))
    elif r.dist == "normal":
        x = rng.normal(r.mean, r.std, r.n)
    elif r.dist == "lognormal":
        x = rng.lognormal(r.mean, r.std, r.n)
    elif r.dist == "integers":
        return [int(v) for v in rng.integers(int(r.low), int(r.high), r.n, endpoint=True)]
    else:  # choice
        p = None if r.weights is None else np.asarray(r.weights, float) / sum(r.weights)
        idx = rng.choice(len(r.values), size=r.n, p=p)
        return [copy.deepcopy(r.values[int(i)]) for i in idx]
    vals = [float(v) for v in x]
    if r.round is not None:
        vals = [round(v, r.round) for v in vals]
    return vals


def sweep_points(campaign: CampaignConfig) -> list[dict[str, Any]]:
    axes = campaign.sweep.axes
    if not axes:
        return [{}]
    lists = [[_to_builtin(v) for v in axis_values(ax, campaign.seed)] for ax in axes]
    if campaign.sweep.combine == "zip":
        lens = {ax.path: len(v) for ax, v in zip(axes, lists)}
        if len(set(lens.values())) > 1:
            raise ConfigError([("sweep.axes", f"combine: zip needs axes of equal length, got {lens}")])
        combos = list(zip(*lists))
    else:
        combos = list(itertools.product(*lists))
    return [{ax.path: v for ax, v in zip(axes, combo)} for combo in combos]


def _labelled(campaign: CampaignConfig, params: dict[str, Any]) -> dict[str, Any]:
    """The parameters as recorded: an axis with labels records the label of its value."""
    out = dict(params)
    for ax in campaign.sweep.axes:
        if ax.labels is not None:
            out[ax.path] = ax.labels[[_to_builtin(v) for v in ax.values].index(params[ax.path])]
    return out


def case_id_of(config: dict[str, Any], stages: list[str] | None) -> str:
    return content_hash({"config": config, "stages": stages})[:CASE_ID_LEN]


def base_raw(campaign: CampaignConfig, root: Path | None) -> tuple[dict[str, Any], str]:
    base = campaign.base
    if base not in builtin_names() and root is not None and not Path(base).is_absolute():
        candidate = root / base
        if candidate.exists():
            base = str(candidate)
    raw, label = load_raw(base)
    if isinstance(campaign.overrides, dict):
        raw = copy.deepcopy(raw)
        for k, v in campaign.overrides.items():
            set_path(raw, k, v)
    else:
        raw = apply_overrides(raw, campaign.overrides)
    return raw, label


def expand(campaign: CampaignConfig, root: Path | None = None, source: str = "") -> Expansion:
    """Every case of the campaign, each validated; raises ConfigError naming the path and the case."""
    try:
        raw, label = base_raw(campaign, root)
    except ConfigError as exc:
        raise ConfigError([(f"base/overrides: {p}", r) for p, r in exc.errors], source=source) from None
    try:
        points = sweep_points(campaign)
    except ConfigError as exc:
        raise ConfigError(exc.errors, source=source) from None
    cases: list[Case] = []
    errors: list[tuple[str, str]] = []
    seen: dict[str, int] = {}
    seeds = [derive_seed(campaign.seed, f"rep{k}") for k in range(campaign.repetitions)]
    for ip, params in enumerate(points):
        point_raw = copy.deepcopy(raw)
        try:
            for path, value in params.items():
                set_path(point_raw, path, value)
        except ConfigError as exc:
            errors.extend((p, f"{r} (sweep point {ip})") for p, r in exc.errors)
            continue
        for k, seed in enumerate(seeds):
            case_raw = dict(point_raw)
            case_raw["seed"] = seed
            try:
                sc = Scenario.model_validate(case_raw)
            except ValidationError as exc:
                where = ", ".join(f"{p}={_short(v)}" for p, v in params.items()) or "no sweep"
                errors.extend((p, f"{r} (sweep point {ip}: {where})") for p, r in format_validation_error(exc))
                break  # the other repetitions of this point fail the same way
            config = sc.to_dict()
            cid = case_id_of(config, campaign.stages)
            if cid in seen:
                errors.append(("sweep", f"sweep point {ip} rep {k} resolves to the same case as case {seen[cid]} "
                                        "(duplicate values on an axis?)"))
                continue
            seen[cid] = len(cases)
            cases.append(Case(index=len(cases), case_id=cid, point=ip, rep=k, seed=seed,
                              params=_labelled(campaign, params),
                              config=config, stages=campaign.stages))
    if errors:
        # one line per distinct message is enough: a bad axis value repeats over the other axes
        uniq = list(dict.fromkeys(errors))
        raise ConfigError(uniq[:20] + ([("...", f"{len(uniq) - 20} more")] if len(uniq) > 20 else []),
                          source=source or label)
    return Expansion(campaign, cases, [ax.path for ax in campaign.sweep.axes])


def load_and_expand(path: str | Path) -> Expansion:
    from hdtsim.campaign.campaign_config import load_campaign

    cfg, root = load_campaign(path)
    return expand(cfg, root, source=str(path))
