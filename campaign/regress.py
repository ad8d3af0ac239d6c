"""Regression of a campaign against a stored baseline results table, case by case.

Cases are paired by their swept parameter values and seed (`match="params"`, the default: a
plugged-in algorithm changes the resolved config, hence the case id, but not the case), or by case id.

Tolerances (YAML; every key optional):

    default: {direction: auto, abs: 1.0e-9, rel: 1.0e-9}
    metrics:                          # fnmatch patterns, first match wins
      "timing_s.*": {direction: ignore}
      "hazards.*.n_detected": {direction: higher, abs: 0}
      "shape.*.std_m": {direction: lower, rel: 0.05, abs: 0.002}

A metric moved by d = current - baseline is a degradation when, with allowed = abs + rel * |baseline|:
lower (smaller is better): d > allowed; higher: -d > allowed; both: |d| > allowed. `auto` picks by
name: timings are ignored; n_detected / truly_safe / scans_of_target / detection / found: higher;
rms / std / error / err / missed / false_alarm / max: lower; anything else: both. Booleans count as
0/1; strings must be equal. A case that was ok and now failed (or is missing), or a metric that
was a number and is now missing or NaN, is a degradation.
"""
from __future__ import annotations

import fnmatch
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Optional

from pydantic import Field, ValidationError

from hdtsim.campaign.results import RESULTS, read_results
from hdtsim.core.config import ConfigError, StrictModel, format_validation_error

Direction = Literal["auto", "lower", "higher", "both", "ignore"]


class Tolerance(StrictModel):
    direction: Direction = "auto"
    abs: float = Field(default=1e-9, ge=0)
    rel: float = Field(default=1e-9, ge=0)


class Tolerances(StrictModel):
    default: Tolerance = Tolerance()
    metrics: dict[str, Tolerance] = Field(default_factory=dict)

    def for_metric(self, name: str) -> tuple[Tolerance, str]:
        for pat, tol in self.metrics.items():
            if fnmatch.fnmatchcase(name, pat):
                return tol, _resolve_direction(tol.direction, name)
        return self.default, _resolve_direction(self.default.direction, name)


_HIGHER = ("n_detected", "truly_safe", "scans_of_target", "detection", "found", "n_ok")
_LOWER = ("rms", "std", "error", "err", "missed", "false_alarm", "max")


def _resolve_direction(direction: str, name: str) -> str:
    if direction != "auto":
        return direction
    if name.startswith("timing_s.") or name.endswith("elapsed_s") or ".timing_s." in name:
        return "ignore"
    leaf = name.rsplit(".", 1)[-1].lower()
    if any(k in leaf for k in _HIGHER):
        return "higher"
    if any(k in leaf for k in _LOWER):
        return "lower"
    return "both"


def load_tolerances(path: Optional[Path | str]) -> Tolerances:
    if path is None:
        return Tolerances()
    path = Path(path)
    if not path.exists():
        raise ConfigError([("<tolerances>", f"{str(path)!r}: no such file")])
    from hdtsim.campaign.scenario import read_yaml_file

    raw = read_yaml_file(path, "tolerances") or {}
    if not isinstance(raw, dict):
        raise ConfigError([("<root>", "a tolerances file must hold a mapping")], source=str(path))
    try:
        return Tolerances.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc), source=str(path)) from None


def results_path(p: Path | str) -> Path:
    p = Path(p)
    path = p / RESULTS if p.is_dir() else p
    if not path.exists():
        raise FileNotFoundError(f"{path}: no results table")
    return path


def save_baseline_file(current: Path, baseline: Path | str) -> Path:
    baseline = Path(baseline)
    baseline.parent.mkdir(parents=True, exist_ok=True)
    from hdtsim.core.rundir import copy_atomic

    return copy_atomic(current, baseline)


@dataclass
class Move:
    case: str            # a readable label of the case
    metric: str
    baseline: Any
    current: Any
    delta: Optional[float]
    allowed: Optional[float]
    direction: str
    verdict: str         # degraded | improved | within | changed | equal


@dataclass
class RegressReport:
    moves: list[Move] = field(default_factory=list)
    n_cases: int = 0
    n_metrics: int = 0
    missing_cases: list[str] = field(default_factory=list)
    new_cases: list[str] = field(default_factory=list)

    @property
    def degraded(self) -> list[Move]:
        return [m for m in self.moves if m.verdict == "degraded"]

    @property
    def passed(self) -> bool:
        return not self.degraded


def _num(v: Any) -> Optional[float]:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v)
    return None


def _key(row: dict[str, Any], params: list[str], match: str) -> str:
    if match == "id":
        return row["case_id"]
    return json.dumps({"params": {p: row.get(p) for p in params}, "seed": row.get("seed")}, sort_keys=True)


def _label(row: dict[str, Any], params: list[str]) -> str:
    ps = ", ".join(f"{p.rsplit('.', 1)[-1] if len(p) > 24 else p}={_fmt(row.get(p))}" for p in params)
    return f"#{row.get('index')} {ps}{', ' if ps else ''}seed {row.get('seed')}"


def compare_values(name: str, b: Any, c: Any, tol: Tolerance, direction: str) -> tuple[str, Optional[float], Optional[float]]:
    bn, cn = _num(b), _num(c)
    if bn is None and cn is None:
        if b == c or (b is None and c is None):
            return "equal", None, None
        informational = name.rsplit(".", 1)[-1] in ("reason", "note", "skipped", "missed_ids")
        return ("degraded" if b is not None and not informational else "changed"), None, None
    if bn is None or math.isnan(bn):
        if cn is None or math.isnan(cn):
            return "equal", None, None
        return "changed", None, None
    if cn is None or math.isnan(cn):
        return "degraded", None, None  # a number is lost
    d = cn - bn
    allowed = tol.abs + tol.rel * abs(bn)
    if d == 0:
        return "equal", 0.0, allowed
    if direction == "lower":
        verdict = "degraded" if d > allowed else ("improved" if d < -allowed else "within")
    elif direction == "higher":
        verdict = "degraded" if -d > allowed else ("improved" if d > allowed else "within")
    else:
        verdict = "degraded" if abs(d) > allowed else "within"
    return verdict, d, allowed


def compare(current: Path | str, baseline: Path | str, tol: Tolerances | None = None,
            match: str = "params") -> RegressReport:
    if match not in ("params", "id"):
        raise ValueError(f"--match must be 'params' or 'id', not {match!r}")
    tol = tol or Tolerances()
    cur_rows, cur_params, cur_metrics = read_results(results_path(current))
    base_rows, base_params, base_metrics = read_results(results_path(baseline))
    if match == "params" and sorted(cur_params) != sorted(base_params):
        raise ValueError(f"the campaigns sweep different parameters (current {cur_params}, baseline {base_params}); "
                         "use --match id or compare like with like")
    cur = {_key(r, cur_params, match): r for r in cur_rows}
    base = {_key(r, base_params, match): r for r in base_rows}
    rep = RegressReport(n_cases=len(base))
    metrics = sorted(set(base_metrics) | set(cur_metrics))
    rep.n_metrics = len(metrics)
    for k, b in sorted(base.items(), key=lambda kv: (kv[1].get("index") or 0, kv[0])):
        label = _label(b, base_params)
        c = cur.get(k)
        if c is None:
            rep.missing_cases.append(label)
            if b["status"] == "ok":
                rep.moves.append(Move(label, "status", b["status"], "missing", None, None, "status", "degraded"))
            continue
        if b["status"] != c["status"]:
            verdict = "degraded" if b["status"] == "ok" else ("improved" if c["status"] == "ok" else "changed")
            rep.moves.append(Move(label, "status", b["status"], c["status"], None, None, "status", verdict))
            if c["status"] != "ok":
                continue
        for m in metrics:
            t, direction = tol.for_metric(m)
            if direction == "ignore":
                continue
            bv, cv = b.get(m), c.get(m)
            verdict, d, allowed = compare_values(m, bv, cv, t, direction)
            if b["status"] != "ok" and verdict == "degraded":
                verdict = "changed"  # nothing to degrade from
            rep.moves.append(Move(label, m, bv, cv, d, allowed, direction, verdict))
    for k, c in cur.items():
        if k not in base:
            rep.new_cases.append(_label(c, cur_params))
    return rep


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def format_table(rep: RegressReport, show: str = "moved") -> str:
    if show == "all":
        moves = rep.moves
    elif show == "degraded":
        moves = rep.degraded
    else:
        moves = [m for m in rep.moves if m.verdict not in ("equal",)]
    header = ("case", "metric", "baseline", "current", "delta", "allowed", "better", "verdict")
    rows = [(m.case, m.metric, _fmt(m.baseline), _fmt(m.current), _fmt(m.delta), _fmt(m.allowed), m.direction,
             m.verdict.upper() if m.verdict == "degraded" else m.verdict) for m in moves]
    lines = []
    if rows:
        widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
        widths = [min(w, 60) for w in widths]
        fmt_row = lambda r: "  ".join(str(x)[:w].ljust(w) for x, w in zip(r, widths))  # noqa: E731
        lines += [fmt_row(header), fmt_row(tuple("-" * w for w in widths))] + [fmt_row(r) for r in rows]
    else:
        lines.append("nothing moved")
    nd = len(rep.degraded)
    lines.append("")
    lines.append(f"{rep.n_cases} baseline cases, {rep.n_metrics} metrics; "
                 f"{sum(m.verdict not in ('equal',) for m in rep.moves)} moved, {nd} degraded beyond tolerance"
                 + (f"; {len(rep.missing_cases)} cases missing" if rep.missing_cases else "")
                 + (f"; {len(rep.new_cases)} new cases not in the baseline" if rep.new_cases else ""))
    lines.append("REGRESSION: FAIL" if nd else "REGRESSION: PASS")
    return "\n".join(lines)
