"""``ncframe report DIR``: Table 1 beside the paper, the t-tests in words, figures and recordings."""

from __future__ import annotations

import json
from pathlib import Path

import click

from . import out_folder


@click.command("report", short_help="Table 1, t-tests, figures and recordings of run folders.")
@click.argument("run_dirs", metavar="DIR [DIR ...]", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", type=str, default=None, callback=out_folder,
              help="Write the report here instead of into DIR; needed to combine several run folders of one "
                   "experiment (arms run one by one with --arms) into one report.")
@click.option("--format", "fmt", type=click.Choice(["md", "html"]), default="md", show_default=True,
              help="report.md, or also a self-contained report.html (figures embedded).")
@click.option("--json", "as_json", is_flag=True, help="Print the report's content as JSON on stdout.")
@click.option("--figures/--no-figures", default=True, show_default=True, help="Draw the PNG figures (--no-figures: an earlier report's are removed).")
@click.option("--routes/--no-routes", default=True, show_default=True,
              help="Re-simulate the best and worst controllers (racecar): route figures and Rerun recordings "
                   "(--no-routes: an earlier report's are removed).")
@click.option("--compare", metavar="TREATMENT:BASELINE", default=None,
              help="The two growth arms tested step by step (default: the pipeline's [report] compare, else the "
                   "arms named complexity and random).")
def command(run_dirs: tuple[Path, ...], out: Path | None, fmt: str, as_json: bool, figures: bool, routes: bool,
            compare: str | None) -> None:
    """Write DIR/report.md (and report.json, table1.csv, tests.csv, figures/, routes/) from a pipeline's DIR.

    With several DIRs (the arms of one experiment run in parts) and --out OUT: one report of them all in OUT."""
    from ..atomic import atomic_write_text
    from ..folderlock import lock_holder
    from ..report import make_report, report_json
    from ..report.render import to_html
    from ..report import write_files
    from ..report.combine import folder_and_arms
    from ..report.rewrite import WRITTEN, Rewrite

    pair = None
    if compare is not None:
        pair = tuple(compare.split(":"))
        if len(pair) != 2:
            raise click.BadParameter(f"{compare!r}: give two arm names as TREATMENT:BASELINE", param_hint="--compare")
    if len(run_dirs) > 1 and out is None:
        raise click.UsageError(f"{len(run_dirs)} run folders given: name a folder of its own for their combined "
                               "report with --out OUT")
    if out is None and folder_and_arms(run_dirs[0])[1] is not None:
        raise click.UsageError(f"{run_dirs[0]}: some arms of a folder (DIR:ARM,ARM) make a report of their own; "
                               "name a folder for it with --out OUT")
    if out is not None and len(run_dirs) == 1 and out.resolve() == run_dirs[0].resolve():
        out = None  # `--out DIR` for DIR itself: the run's own report
    target = out if out is not None else run_dirs[0]
    rewrite = Rewrite(target, report_only=out is not None)  # what an earlier report wrote: removed below unless rewritten
    report = make_report(target, figures=figures, routes=routes, compare=pair,
                         combine=run_dirs if out is not None else ())
    written = report.data[WRITTEN] = rewrite.written(html=fmt == "html")
    files = write_files(report, target)
    if fmt == "html":
        files["html"] = str(atomic_write_text(target / "report.html", to_html(report.doc)))
    rewrite.remove_stale(written)  # an old report.html, figures under --no-figures: not this report's
    if as_json:
        doc = report_json(report)
        doc["files"] = files
        click.echo(json.dumps(doc, indent=2))
        return
    for problem in report.data["problems"]:
        click.echo(f"note: {problem}", err=True)
    for folder in {folder_and_arms(d)[0] for d in run_dirs}:
        holder = lock_holder(folder)
        if holder is not None:
            click.echo(f"note: {folder} is being written by a running ncframe command ({holder}): this report shows "
                       "the stages finished so far; a pipeline writes its own report when it ends", err=True)
    click.echo(f"wrote {files.get('html', files['md'])}")
