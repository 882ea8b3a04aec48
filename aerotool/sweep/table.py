"""DIR/results.parquet: one row per run, written whole and atomically (a temporary file renamed
over the old one), so that the file on disk is always a valid table, whatever stops the sweep.

Columns and metadata: README "Sweeps" and docs/DEVNOTES.md "Sweeps".
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from aerotool.sweep.metrics import METRIC_NAMES

RESULTS = "results.parquet"
FIXED_HEAD = ("run_id", "point")
FIXED_TAIL = ("seed", "outcome", "reason", *METRIC_NAMES, "wall_s", "cpu_s", "feasibility")
META_SWEEP = b"aerotool.sweep"
META_VERSION = b"aerotool.version"


def _pa():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:   # a dependency: only a broken install lacks it
        from aerotool.errors import UsageError
        raise UsageError("pyarrow is missing: pip install -e . (it is a dependency)") from None
    return pa, pq


def _axis_type(pa, values):
    vals = [v for v in values if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        return pa.bool_()
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return pa.int64()
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return pa.float64()
    return pa.string()


def schema(keys, axis_values: dict, definition: dict, version: str):
    pa, _ = _pa()
    fields = [pa.field("run_id", pa.string()), pa.field("point", pa.int64())]
    for k in keys:
        fields.append(pa.field(k, _axis_type(pa, axis_values.get(k, ()))))
    fields += [pa.field("seed", pa.int64()), pa.field("outcome", pa.string()),
               pa.field("reason", pa.string())]
    fields += [pa.field(m, pa.float64()) for m in METRIC_NAMES]
    fields += [pa.field("wall_s", pa.float64()), pa.field("cpu_s", pa.float64()),
               pa.field("feasibility", pa.string())]
    meta = {META_SWEEP: json.dumps(definition).encode(), META_VERSION: version.encode()}
    return pa.schema(fields, metadata=meta)


def _cell(typ, v):
    import pyarrow as pa

    if v is None:
        return None
    if typ == pa.string() and not isinstance(v, str):
        return json.dumps(v)
    if typ == pa.float64():
        return float(v)
    return v


def write(path: Path, rows: list[dict], sch) -> None:
    """All rows to path, atomically (module doc)."""
    pa, pq = _pa()
    cols = {}
    for f in sch:
        cols[f.name] = pa.array([_cell(f.type, r.get(f.name)) for r in rows], type=f.type)
    table = pa.Table.from_pydict(cols, schema=sch)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def read(path: Path):
    """(rows as dicts, the sweep definition or None, the version or None) of a results file."""
    _, pq = _pa()
    t = pq.read_table(path)
    meta = t.schema.metadata or {}
    definition = json.loads(meta[META_SWEEP]) if META_SWEEP in meta else None
    version = meta.get(META_VERSION, b"").decode() or None
    return t.to_pylist(), definition, version, t.column_names
