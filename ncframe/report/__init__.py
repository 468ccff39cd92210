"""Turn a pipeline's run folder into what goes in a paper: Table 1, t-tests, figures, recordings.

``write_report(DIR)`` is what ``ncframe pipeline`` calls when a run ends and what
``ncframe report DIR`` runs (``ncframe report DIR DIR2 ... --out OUT`` combines folders into OUT);
it writes into DIR::

    report.md  (and report.html with format="html")   the report
    report.json                                       the same content as data
    table1.csv, tests.csv                             full-precision tables
    table1.tex                                        Table 1 as a LaTeX tabular (booktabs)
    figures/*.png                                     Fig. 6-9 (matplotlib, no display needed)
    routes/*.rrd                                      Rerun recordings (racecar runs)
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_text
from .build import Report, build_report
from .combine import combine_runs, mark_report_folder
from .rewrite import WRITTEN, Rewrite
from .jsonsafe import json_safe
from .load import ReportError, RunData, load_run
from .render import to_html, to_markdown
from .stats import frame as tests_frame
from .tables import write_csv, write_latex

__all__ = ["Report", "ReportError", "RunData", "load_run", "make_report", "report_json", "write_files", "write_report"]

FORMATS = ("md", "html")


def make_report(out_dir: str | Path, *, figures: bool = True, routes: bool = True,
                compare: tuple[str, str] | None = None, combine: Sequence[str | Path] = ()) -> Report:
    """Load DIR, make the figures and recordings (unless switched off), build the report.

    ``compare`` (treatment, baseline): the two growth arms tested step by step, instead of the pipeline's
    ``[report] compare`` (or the arms named complexity and random). ``combine``: run folders of one
    experiment to report on together (:mod:`.combine`); the report then goes into ``out_dir``."""
    run = combine_runs(combine, out_dir) if combine else load_run(out_dir)
    if compare is not None:
        growth = [a.name for a in run.arms if a.kind == "growth"]
        wrong = [name for name in compare if name not in growth]
        if wrong or len(compare) != 2 or compare[0] == compare[1]:
            raise ReportError(f"compare {':'.join(compare)}: give two different growth arms of this run as "
                              f"TREATMENT:BASELINE; its growth arms: {', '.join(growth) or '(none)'}")
        run.compare = (compare[0], compare[1])
    if combine:  # every check passed: from here on files are written
        mark_report_folder(Path(out_dir))
    fig = rec = drives = None
    if routes:
        from .drive import drive_choices

        drives = drive_choices(run)
    if figures:
        from .figures import make_figures

        fig = make_figures(run, drives)
    if routes:
        from .routes import make_routes

        rec = make_routes(run, drives)
    return build_report(run, figures=fig, routes=rec)


def write_report(out_dir: str | Path, *, format: str = "md", figures: bool = True, routes: bool = True) -> Path:
    """Write the report into ``out_dir``; returns the path of report.md (report.html for format="html").

    report.md, report.json, table1.csv, table1.tex and tests.csv are always written; figures and recordings
    unless switched off. Raises ReportError when DIR holds no results.
    """
    if format not in FORMATS:
        raise ReportError(f"unknown report format {format!r}; choose one of {', '.join(FORMATS)}")
    out = Path(out_dir)
    rewrite = Rewrite(out)
    report = make_report(out, figures=figures, routes=routes)
    written = report.data[WRITTEN] = rewrite.written(html=format == "html")
    write_files(report, out)
    path = out / "report.md"
    if format == "html":
        path = atomic_write_text(out / "report.html", to_html(report.doc))
    rewrite.remove_stale(written)  # what an earlier report wrote and this one did not: it describes other data
    return path


def write_files(report: Report, out: Path) -> dict[str, str]:
    files = {
        "table1": write_csv(report.table1, out / "table1.csv"),
        "table1_latex": write_latex(report.table1, out / "table1.tex"),
        "tests": write_csv(tests_frame(report.tests.all()), out / "tests.csv"),
        "json": atomic_write_text(out / "report.json", json.dumps(report_json(report), indent=2) + "\n"),
        "md": atomic_write_text(out / "report.md", to_markdown(report.doc, out)),
    }
    report.files.update({k: str(v) for k, v in files.items()})
    return report.files


def report_json(report: Report) -> dict[str, Any]:
    return json_safe(report.data)
