"""``ncframe pipeline``: staged arms (arm x repeat lineages) to a resumable Parquet dataset."""

from __future__ import annotations

from .config import Arm, PipelineConfig, list_pipelines, load_pipeline
from .dataset import RunFolder
from .runner import RunSummary, run_pipeline
from .stage import StageTask, lineage_seed, run_stage

__all__ = [
    "Arm",
    "PipelineConfig",
    "RunFolder",
    "RunSummary",
    "StageTask",
    "lineage_seed",
    "list_pipelines",
    "load_pipeline",
    "run_pipeline",
    "run_stage",
]
