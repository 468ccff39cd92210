"""The ``ncframe pipeline`` command that continues (or, finished, confirms) a run folder, from its manifest.

A run made with ``--arms``, ``--seed``, ``--repeats`` or ``--generations`` has another config than its
pipeline file's, and resuming its folder without the same options is refused; so the command carries
every option where the folder's config differs from the file's (all of them when the file cannot be read).
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

from ..errors import NcframeError
from ..pipeline.config import PIPELINE_DIR, load_pipeline


def pipeline_name(name: str | None, source: str | None) -> str:
    """The pipeline as ``ncframe pipeline`` takes it: its name when it was the shipped file, else the file it was
    read from (also a copy of a shipped file that kept its ``[pipeline] name``: the name would run the original)."""
    name = name or "NAME"
    shipped = PIPELINE_DIR / f"{name}.toml"
    if source and not (shipped.is_file() and _same_file(source, shipped)):
        return source
    return name


def _same_file(a: str | Path, b: Path) -> bool:
    try:
        return Path(a).resolve() == b.resolve() or Path(a).read_bytes() == b.read_bytes()
    except OSError:
        return False


def pipeline_command(manifest: dict[str, Any], folder: str | Path) -> str:
    """The shell command (quoted) that runs ``folder``'s config again into ``folder``."""
    config = manifest.get("config") or {}
    name = pipeline_name(manifest.get("pipeline"), manifest.get("source"))
    preset = manifest.get("preset")
    args = ["ncframe", "pipeline", name] + (["--preset", str(preset)] if preset and preset != "default" else [])
    file = _file_config(name, preset)
    arms = [a.get("name") for a in config.get("arms") or [] if isinstance(a, dict)]
    if arms and (file is None or [a["name"] for a in file["arms"]] != arms):
        args += ["--arms", ",".join(str(a) for a in arms)]
    for flag, key in (("--seed", "seed"), ("--repeats", "repeats")):
        if config.get(key) is not None and (file is None or file.get(key) != config[key]):
            args += [flag, str(config[key])]
    generations = (config.get("trainer_settings") or {}).get("generations")
    if generations is not None and (file is None or file["trainer_settings"].get("generations") != generations):
        args += ["--generations", str(generations)]
    return shlex.join(args + ["--out", str(folder)])


def _file_config(name: str, preset: str | None) -> dict[str, Any] | None:
    """The pipeline file's own config (None when it is gone or no longer loads)."""
    try:
        return load_pipeline(name, preset=preset if preset and preset != "default" else None).to_dict()
    except (NcframeError, OSError):
        return None
