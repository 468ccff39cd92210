"""Arrow schemas of the pipeline's Parquet dataset (documented in docs/output-schema.md).

Fixed schemas, not inferred ones, so that every part file of a table has the same types
and pandas, polars and duckdb read a folder of parts as one table.
"""

from __future__ import annotations

import pyarrow as pa

STAGE_KEY = [
    pa.field("arm", pa.string(), nullable=False),
    pa.field("step", pa.int32(), nullable=False),
    pa.field("repeat", pa.int32(), nullable=False),
]

STAGES = pa.schema(
    STAGE_KEY
    + [
        pa.field("label", pa.string()),
        pa.field("kind", pa.string()),
        pa.field("strategy", pa.string()),
        pa.field("seed", pa.string()),
        pa.field("final_fitness", pa.float64()),
        pa.field("final_fitness_sd", pa.float64()),
        pa.field("training_best_fitness", pa.float64()),
        pa.field("sections", pa.float64()),
        pa.field("laps", pa.float64()),
        pa.field("time", pa.float64()),
        pa.field("reason", pa.string()),
        pa.field("neurons", pa.int32()),
        pa.field("hidden", pa.int32()),
        pa.field("connections", pa.int32()),
        pa.field("complexity", pa.float64()),
        pa.field("evaluations", pa.int64()),
        pa.field("generations", pa.int32()),
        pa.field("wall_seconds", pa.float64()),
        pa.field("network_json", pa.string()),
        pa.field("extra_json", pa.string()),
        pa.field("config_hash", pa.string()),
    ]
)

GENERATIONS = pa.schema(
    STAGE_KEY
    + [
        pa.field("generation", pa.int32()),
        pa.field("lineage_generation", pa.int32()),
        pa.field("best", pa.float64()),
        pa.field("mean", pa.float64()),
        pa.field("sd", pa.float64()),
        pa.field("evaluations", pa.int64()),
    ]
)

GROWTH = pa.schema(
    STAGE_KEY
    + [
        pa.field("strategy", pa.string()),
        pa.field("accepted", pa.bool_()),
        pa.field("complexity_before", pa.float64()),
        pa.field("complexity_after", pa.float64()),
        pa.field("increase_pct", pa.float64()),
        pa.field("attempts", pa.int32()),
        pa.field("operators", pa.string()),
        pa.field("record_json", pa.string()),
    ]
)

TABLES: dict[str, pa.Schema] = {"stages": STAGES, "generations": GENERATIONS, "growth": GROWTH}

# Columns that measure the machine, not the experiment: excluded when comparing runs.
NONDETERMINISTIC_COLUMNS = {"stages": ["wall_seconds"]}
