"""The results table: one row per case, written to DIR/results.parquet.

Columns, in order:
  case_id, index, point, rep, seed, status ("ok" | "failed" | "pending"), error, traceback, elapsed_s,
  the swept parameters under their dotted config paths (e.g. `target.survey.point_sigma_m`),
  then every scalar metric under its dotted name: every scalar of RUN/validation/metrics.json
  (`hazards.truth_truth.n_detected`, ...) and the manifest's stage timings (`timing_s.<stage>`).
A metric whose name equals a swept parameter's is prefixed `metric.`. Lists and other non-scalars of
metrics.json are left out (they stay in the case's run directory). Rows are sorted by case id; the
Parquet schema metadata names the parameter and metric columns (`hdtsim.params`, `hdtsim.metrics`).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping

import pyarrow as pa
import pyarrow.parquet as pq

from hdtsim.core.rundir import atomic_path

FIXED = ("case_id", "index", "point", "rep", "seed", "status", "error", "traceback", "elapsed_s")
RESULTS = "results.parquet"


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Every scalar (number, bool, string, None) of a nested dict under its dotted name."""
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            name = f"{prefix}.{k}" if prefix else str(k)
            out.update(flatten(v, name))
    elif obj is None or isinstance(obj, (bool, int, float, str)):
        if prefix:
            out[prefix] = obj
    return out


def case_metrics(run_root: Path) -> dict[str, Any]:
    """Scalar metrics of a run directory: validation/metrics.json (when present) + manifest timings."""
    run_root = Path(run_root)
    out: dict[str, Any] = {}
    man = run_root / "manifest.json"
    if man.exists():
        for k, v in (json.loads(man.read_text()).get("timings_s") or {}).items():
            out[f"timing_s.{k}"] = float(v)
    met = run_root / "validation" / "metrics.json"
    if met.exists():
        out.update(flatten(json.loads(met.read_text())))
    return out


def _column(values: list[Any]) -> pa.Array:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    return pa.array([None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in values],
                    type=pa.string())


def build_table(rows: Iterable[Mapping[str, Any]], param_names: list[str]) -> pa.Table:
    """rows: dicts with the FIXED keys, 'params' and 'metrics'."""
    rows = sorted(rows, key=lambda r: r["case_id"])
    metric_names = sorted({k for r in rows for k in (r.get("metrics") or {})})
    cols: dict[str, list[Any]] = {k: [r.get(k) for r in rows] for k in FIXED}
    for p in param_names:
        cols[p] = [(r.get("params") or {}).get(p) for r in rows]
    metric_cols = []
    for m in metric_names:
        name = m if m not in cols else f"metric.{m}"
        metric_cols.append(name)
        cols[name] = [(r.get("metrics") or {}).get(m) for r in rows]
    arrays = [_column(v) for v in cols.values()]
    meta = {"hdtsim.table": "campaign_results", "hdtsim.params": json.dumps(param_names),
            "hdtsim.metrics": json.dumps(metric_cols)}
    return pa.table(arrays, names=list(cols)).replace_schema_metadata(meta)


def write_results(path: Path | str, rows: Iterable[Mapping[str, Any]], param_names: list[str]) -> Path:
    table = build_table(rows, param_names)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return Path(path)


def read_results(path: Path | str) -> tuple[list[dict[str, Any]], list[str], list[str]]:
    """Rows as dicts (column -> value), the parameter columns and the metric columns."""
    table = pq.read_table(path)
    meta = table.schema.metadata or {}
    params = json.loads(meta.get(b"hdtsim.params", b"[]"))
    metrics = json.loads(meta.get(b"hdtsim.metrics", b"[]"))
    return table.to_pylist(), params, metrics


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not (isinstance(v, float) and math.isnan(v))
