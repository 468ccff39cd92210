"""Atomic Parquet writing: a reader never sees a half-written file.

Every table goes to a temporary file in the destination folder and is then renamed over
the destination with :func:`os.replace` (atomic on one file system). The table builders
here turn trainer output into flat columns that pandas, polars and duckdb read as they are.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .api import Evaluation, GenerationRecord, json_compatible
from .atomic import atomic_path


def write_table(table: pa.Table, path: str | os.PathLike[str]) -> Path:
    """Write ``table`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, write_page_checksum=True)  # so that a damaged page is detected on resume
    return Path(path)


def write_rows(
    rows: Sequence[Mapping[str, Any]],
    path: str | os.PathLike[str],
    types: Mapping[str, pa.DataType] | None = None,
) -> Path:
    """Write flat records (same keys in each) as one Parquet file, atomically.

    Column types are inferred, except those named in ``types``: give them where a value may
    be missing (None), so every part file of a dataset has the same schema.
    """
    if not rows:
        raise ValueError(f"cannot infer a schema for {path} from zero rows")
    table = pa.Table.from_pylist([dict(r) for r in rows])
    for name, dtype in (types or {}).items():
        if name in table.column_names:
            index = table.column_names.index(name)
            table = table.set_column(index, pa.field(name, dtype), table.column(name).cast(dtype))
    return write_table(table, path)


def history_rows(history: Iterable[GenerationRecord], **constants: Any) -> list[dict[str, Any]]:
    """One row per generation, with ``constants`` (e.g. stage, seed) repeated in every row."""
    return [
        {
            **constants,
            "generation": int(r.generation),
            "best": float(r.best),
            "mean": float(r.mean),
            "sd": float(r.sd),
            "evaluations": int(r.evaluations),
        }
        for r in history
    ]


def evaluation_rows(evaluation: Evaluation, **constants: Any) -> list[dict[str, Any]]:
    """One row per episode: ``episode``, ``fitness`` and every detail column, plus ``constants``."""
    rows = []
    for i in range(len(evaluation.fitness)):
        row: dict[str, Any] = {**constants, "episode": i, "fitness": float(evaluation.fitness[i])}
        row.update({key: json_compatible(values[i]) for key, values in evaluation.details.items()})
        rows.append(row)
    return rows


def detail_means(evaluation: Evaluation) -> dict[str, float]:
    """Mean of every numeric (or boolean) detail column, keyed ``final_<name>``, for one-row summaries."""
    means: dict[str, float] = {}
    for key, values in evaluation.details.items():
        array = np.asarray(values)
        if array.ndim == 1 and (np.issubdtype(array.dtype, np.number) or array.dtype == bool):
            means[f"final_{key}"] = float(array.astype(float).mean())
    return means


def json_text(value: Any) -> str:
    """Compact JSON for a nested record stored in one string column (growth records, settings)."""
    # json_compatible: dict keys as strings (numpy or mixed keys would fail to sort or dump)
    return json.dumps(json_compatible(value), sort_keys=True, default=_json_default)


def _json_default(value: Any) -> Any:
    """Name what cannot be stored (numpy values were converted by json_compatible already)."""
    raise TypeError(f"a {type(value).__name__} cannot be stored as JSON; records and settings must hold numbers, "
                    "strings, booleans, None, lists and dicts (numpy values are converted)")
