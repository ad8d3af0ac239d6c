"""Schemas of the run directory's tables: named, unit-bearing columns, with one reader and
one writer for every table (Parquet via pyarrow). The units travel in the Parquet schema
metadata (`hdtsim.units`, checked by the reader) and, with each column's description, in that
column's Arrow field metadata (`unit`, `description`); times are `t_s` or `t_<what>_s`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hdtsim.core.rundir import atomic_path


@dataclass(frozen=True)
class Column:
    name: str
    dtype: str  # numpy dtype string: float64, int64, int32, bool, str; or list<float64>, list<int64> (ragged)
    unit: str = ""  # SI unit, "1" for dimensionless, "" for labels
    description: str = ""


@dataclass(frozen=True)
class TableSchema:
    name: str
    columns: tuple[Column, ...]
    description: str = ""
    metadata: Mapping[str, str] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.columns]

    def column(self, name: str) -> Column:
        for c in self.columns:
            if c.name == name:
                return c
        raise KeyError(f"table {self.name!r} has no column {name!r}")

    def units(self) -> dict[str, str]:
        return {c.name: c.unit for c in self.columns}


class SchemaError(ValueError):
    pass


def _np_array(values) -> pa.Array:
    """pa.array(values) for a 1-D numeric or bool numpy array (or a list of str), built from its
    buffers: the same Arrow array (no nulls; NaN stays a value, as pa.array leaves it), without
    pa.array's probe for pandas objects, which imports pandas (0.3-0.7 s of a process's start-up on
    the 2-core machine). Anything else goes to pa.array."""
    if isinstance(values, (list, tuple)) and all(isinstance(v, str) for v in values):
        enc = [v.encode("utf-8") for v in values]
        offsets = np.zeros(len(enc) + 1, np.int64)
        np.cumsum([len(b) for b in enc], out=offsets[1:])
        if offsets[-1] < 2**31:
            return pa.Array.from_buffers(pa.string(), len(enc), [None, pa.py_buffer(offsets.astype(np.int32)),
                                                                  pa.py_buffer(b"".join(enc))])
        return pa.array(values, type=pa.string())
    v = np.asarray(values)
    if v.ndim != 1 or not v.dtype.isnative:
        return pa.array(v)
    v = np.ascontiguousarray(v)
    if v.dtype == np.bool_:
        return pa.Array.from_buffers(pa.bool_(), len(v), [None, pa.py_buffer(np.packbits(v, bitorder="little"))])
    if v.dtype.kind in "iuf":
        return pa.Array.from_buffers(pa.from_numpy_dtype(v.dtype), len(v), [None, pa.py_buffer(v)])
    return pa.array(v)


def _to_arrow(schema: TableSchema, data: Mapping[str, np.ndarray]) -> pa.Table:
    missing = [n for n in schema.names if n not in data]
    extra = [n for n in data if n not in schema.names]
    if missing or extra:
        raise SchemaError(f"table {schema.name!r}: missing columns {missing}, unknown columns {extra}")
    arrays, lengths = [], set()
    for col in schema.columns:
        values = data[col.name]
        if col.dtype.startswith("list<"):  # ragged: (offsets (n + 1), flat values)
            offsets, flat = values
            inner = col.dtype[5:-1]
            arr = pa.ListArray.from_arrays(_np_array(np.asarray(offsets, np.int32)),
                                           _np_array(np.asarray(flat).astype(inner, copy=False)))
        elif col.dtype == "str":
            arr = _np_array([str(v) for v in values])
        else:
            np_values = np.asarray(values)
            if col.dtype.startswith("float") and not np.issubdtype(np_values.dtype, np.number) and np_values.size:
                raise SchemaError(f"table {schema.name!r}: column {col.name!r} must be numeric")
            arr = _np_array(np_values.astype(col.dtype, copy=False))
        lengths.add(len(arr))
        arrays.append(arr)
    if len(lengths) > 1:
        raise SchemaError(f"table {schema.name!r}: columns have different lengths {sorted(lengths)}")
    meta = {
        "hdtsim.table": schema.name,
        "hdtsim.units": json.dumps(schema.units()),
        **({"hdtsim.description": schema.description} if schema.description else {}),
        **{f"hdtsim.{k}": v for k, v in schema.metadata.items()},
    }
    fields = [pa.field(col.name, arr.type, metadata=field_metadata(col)) for col, arr in zip(schema.columns, arrays)]
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def field_metadata(col: Column) -> dict[str, str]:
    """What each Parquet column carries in its Arrow field metadata: its unit ("1": dimensionless,
    "": a label or flag) and its description (DuckDB, pyarrow and polars show them with the schema)."""
    return {"unit": col.unit, "description": col.description}


def write_table(path: Path | str, schema: TableSchema, data: Mapping[str, np.ndarray],
                extra_metadata: Mapping[str, str] | None = None) -> Path:
    """Write a table atomically; deterministic bytes for identical data."""
    table = _to_arrow(schema, data)
    if extra_metadata:
        meta = dict(table.schema.metadata or {})
        meta.update({f"hdtsim.{k}".encode(): str(v).encode() for k, v in extra_metadata.items()})
        table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", write_statistics=False)
    return Path(path)


def read_table(path: Path | str, schema: TableSchema) -> dict[str, np.ndarray]:
    """Read a table and check its columns and units against the schema."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such table ({schema.name})")
    try:
        table = pq.read_table(path)
    except (OSError, ValueError, pa.ArrowException) as exc:  # truncated, corrupt, not Parquet
        raise SchemaError(f"{path}: cannot read the {schema.name!r} table ({type(exc).__name__}: {exc}); "
                          "the file is damaged or not Parquet") from None
    missing = [n for n in schema.names if n not in table.column_names]
    if missing:
        raise SchemaError(f"{path}: table {schema.name!r} lacks columns {missing}")
    meta = table.schema.metadata or {}
    units_raw = meta.get(b"hdtsim.units")
    if units_raw is not None:
        try:
            units = json.loads(units_raw)
        except ValueError:
            raise SchemaError(f"{path}: damaged unit metadata (hdtsim.units)") from None
        bad = {n: (units.get(n), schema.column(n).unit) for n in schema.names
               if n in units and units[n] != schema.column(n).unit}
        if bad:
            raise SchemaError(f"{path}: unit mismatch (file, expected): {bad}")
    out: dict[str, np.ndarray] = {}
    for col in schema.columns:
        arr = table.column(col.name)
        if col.dtype.startswith("list<"):  # -> (offsets (n + 1), flat values)
            chunks = arr.chunks
            lengths = np.concatenate([np.asarray(c.value_lengths().fill_null(0)) for c in chunks]) if chunks else np.zeros(0)
            flat = [np.asarray(c.flatten()) for c in chunks]
            out[col.name] = (np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                             np.concatenate(flat).astype(col.dtype[5:-1]) if flat else np.zeros(0, col.dtype[5:-1]))
        elif col.dtype == "str":
            out[col.name] = np.asarray(arr.to_pylist(), dtype=object)
        else:
            try:
                out[col.name] = arr.to_numpy().astype(col.dtype, copy=False)
            except (TypeError, ValueError, pa.ArrowException) as exc:
                raise SchemaError(f"{path}: column {col.name!r} is not {col.dtype} ({exc})") from None
    return out


def read_table_metadata(path: Path | str) -> dict[str, str]:
    meta = pq.read_schema(path).metadata or {}
    return {k.decode().removeprefix("hdtsim."): v.decode() for k, v in meta.items()}
