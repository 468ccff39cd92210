"""``ncframe pipeline NAME``: run a pipeline file into a resumable Parquet dataset."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import click

from ..errors import ConfigError, NcframeError, ReportError
from . import Terminated, out_folder, terminate_unwinds
from ..pipeline import list_pipelines, load_pipeline, run_pipeline
from ..plugins import get_executor

DEFAULT_RUNS = Path("data") / "runs"



@click.command("pipeline", short_help="Run a pipeline (the paper's Table 1: table1), resumable.")
@click.argument("name", required=False)
@click.option("--list", "list_only", is_flag=True, help="List the pipeline files in pipelines/ and their presets.")
@click.option("--preset", help="Preset of the pipeline file (default: the file's default_preset).")
@click.option("--repeats", type=int, help="Override pipeline.repeats.")
@click.option("--generations", type=int, help="Override trainer.generations.")
@click.option("--seed", type=int, help="Override pipeline.seed (the root seed).")
@click.option("--arms", "arm_names", help="Run only these arms (comma-separated names); they give the same "
              "results as in the full run.")
@click.option("--out", type=str, callback=out_folder, help="Run folder (default data/runs/NAME-PRESET).")
@click.option("--executor", "executor_name", default="local", show_default=True, help="Executor plugin.")
@click.option("--workers", type=int, help="Worker processes (the local executor, or dask's local cluster without --scheduler; default one per core).")
@click.option("--scheduler", help="Dask scheduler address (dask executor; default: a local cluster).")
@click.option("--resume/--no-resume", default=None, help="Resume a run of the same config (the default when DIR holds one).")
@click.option("--fresh", is_flag=True, help="Discard the run DIR holds (its manifest, part files and report files) and start over.")
@click.option("--report/--no-report", default=True, show_default=True, help="Write the report when the run ends.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary.")
def command(name, list_only, preset, repeats, generations, seed, arm_names, out, executor_name, workers, scheduler,
            resume, fresh, report, as_json) -> None:
    """Run pipeline NAME (a file in pipelines/ or a .toml path) and write DIR/manifest.json plus Parquet."""
    if list_only:
        for stem, path, presets, description in list_pipelines():
            click.echo(f"{stem}  presets: {', '.join(presets) or '-'}  ({path})")
            if description:
                click.echo(f"    {description}")
        return
    if not name:
        raise click.UsageError("give a pipeline NAME (see `ncframe pipeline --list`)")
    for flag, value in (("--repeats", repeats), ("--workers", workers)):
        if value is not None and value < 1:
            raise ConfigError(f"{flag} must be a positive integer, got {value}")
    if generations is not None and generations < 0:  # 0: the initial population only, as in a pipeline file
        raise ConfigError(f"--generations must be a non-negative integer, got {generations}")
    if seed is not None and seed < 0:
        raise ConfigError(f"--seed must be a non-negative integer, got {seed}")
    if fresh and resume:
        raise ConfigError("--fresh discards what the run folder holds and --resume keeps it; pass one of them")
    arms = [a.strip() for a in arm_names.split(",") if a.strip()] if arm_names is not None else None
    if arms == []:
        raise ConfigError(f"--arms {arm_names!r} names no arm; give comma-separated arm names, or leave it out "
                          "for every arm")
    config = load_pipeline(
        name,
        preset=preset,
        overrides={"pipeline.repeats": repeats, "trainer.generations": generations, "pipeline.seed": seed},
        arms=arms,
    )
    subset = "-" + "+".join(a.name for a in config.arms) if arms else ""
    out = out or DEFAULT_RUNS / f"{config.name}-{config.preset}{subset}"
    settings = {}
    if executor_name != "dask" and workers is not None:  # any executor that takes workers (a plugin's too)
        settings["workers"] = workers
    if executor_name == "dask":
        if scheduler is not None and workers is not None:
            raise ConfigError("--workers sets the number of worker processes of a local cluster; with --scheduler the "
                              "cluster's own workers run the stages (all of them are used): leave out --workers")
        settings = {"scheduler": scheduler, "workers": workers}
    elif scheduler is not None:
        raise ConfigError("--scheduler applies to --executor dask only")
    try:
        executor = get_executor(executor_name)(**settings)
    except NcframeError:
        raise
    except Exception as exc:  # a plugin's executor that does not take --workers, say
        given = ", ".join(f"{k}={v!r}" for k, v in settings.items()) or "no settings"
        raise ConfigError(f"executor {executor_name!r} could not be made with {given}: {type(exc).__name__}: {exc}"
                          + ("; leave out --workers if it chooses its own" if "workers" in settings else "")) from exc
    written: dict[str, str | None] = {}

    def write_it(summary) -> None:  # the report, while the run still holds the folder's lock
        try:
            from ..report import write_report
        except ImportError:
            written["report"] = None
        else:
            executor.close()  # the workers are not needed for the report
            try:
                written["report"] = str(write_report(summary.out))
            except (NcframeError, OSError) as exc:
                raise ReportError(f"the stages are finished and kept in {summary.out}, but its report failed: {exc}; "
                                  f"`ncframe report {summary.out}` writes it again") from None

    try:
        with terminate_unwinds():
            summary = run_pipeline(config, out, executor, fresh=fresh, resume=resume, stream=sys.stderr,
                                   then=write_it if report else None)
    except (KeyboardInterrupt, Terminated) as exc:
        # Stopped by the user. Workers may be mid-stage: their results are not needed, so close() stops them
        # rather than waiting, and nothing waits for other executors' threads at interpreter exit either.
        executor.close()
        click.echo(f"\ninterrupted: the finished stages are kept in {out}; run the same command to resume", err=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(exc.exit_code if isinstance(exc, Terminated) else 130)
    finally:
        executor.close()
    result = {
        "out": str(summary.out),
        "config_hash": config.config_hash,
        "resumed": summary.resumed,
        "stages_total": summary.total_stages,
        "stages_skipped": summary.skipped,
        "stages_run": summary.ran,
        "wall_seconds": round(summary.wall_seconds, 3),
    }
    if report:
        result["report"] = written.get("report")
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        verb = "resumed" if summary.resumed else "ran"
        click.echo(
            f"{verb} {config.name} ({config.preset}): {summary.ran} stages run, {summary.skipped} already done, "
            f"{summary.wall_seconds:.1f} s -> {summary.out}"
        )
