"""Table 1 (min, mean, max, sd of final fitness over repeats per arm and step) beside the paper's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..atomic import atomic_write_text
from .load import RunData
from .paper import paper_table1, row_names
from .stats import no_spread

COLUMNS = ["arm", "step", "label", "n", "min", "mean", "max", "sd",
           "paper_min", "paper_mean", "paper_max", "paper_sd", "mean_minus_paper"]


def _beside_paper(stats: pd.DataFrame, paper: pd.DataFrame, labels: dict[str, str | None]) -> pd.DataFrame:
    """The paper's row of each (arm, step): the one its arm's ``paper_label`` names ("Complexification" is
    the row "Complexification Step 2" at step 2), none for an arm without one. A run whose arms carry no
    label at all (no manifest) is matched by arm name, as the shipped pipeline names its arms."""
    if not any(labels.values()):
        return stats.merge(paper.drop(columns=["paper_label"]), on=["arm", "step"], how="left")
    paper = paper.assign(_label=row_names(paper["paper_label"]))
    stats = stats.assign(_label=stats["arm"].map(labels))
    merged = stats.merge(paper.drop(columns=["paper_label", "arm"]), on=["_label", "step"], how="left")
    return merged.drop(columns="_label")


def _sd(values: pd.Series) -> float:
    """Sample sd; exactly 0 for values equal up to rounding (as the tests judge them, :func:`stats.no_spread`), so
    Table 1 does not print 1.4e-17 beside a test skipped for having no spread."""
    x = values.to_numpy(dtype=float)
    return 0.0 if len(x) > 1 and no_spread(x) else float(values.std(ddof=1))


def table1(run: RunData) -> pd.DataFrame:
    """One row per (arm, step) with results, in the manifest's arm order.

    ``sd`` is the sample standard deviation (ddof=1, NaN for a single repeat): with 15 runs
    the paper's figures are most plausibly that. Paper columns are NaN where it has no row
    (NEAT, our growth arms' trained start at step 0).
    """
    stages = run.stages
    grouped = stages.groupby(["arm", "step"], sort=False)["final_fitness"]
    stats = grouped.agg(n="count", min="min", mean="mean", max="max", sd=_sd).reset_index()
    order = {a.name: i for i, a in enumerate(run.arms)}
    stats["_order"] = stats["arm"].map(lambda a: order.get(a, len(order)))
    stats = stats.sort_values(["_order", "step"]).drop(columns="_order").reset_index(drop=True)
    stats["label"] = [run.label(a, int(s)) for a, s in zip(stats["arm"], stats["step"])]
    paper = paper_table1() if run.is_paper_task else None  # another task: no paper rows beside it
    if paper is not None:
        paper = paper.rename(columns={c: f"paper_{c}" for c in ("min", "mean", "max", "sd")})
        stats = _beside_paper(stats, paper, {a.name: a.paper_label for a in run.arms})
    else:
        for c in ("paper_min", "paper_mean", "paper_max", "paper_sd"):
            stats[c] = np.nan
    stats["mean_minus_paper"] = stats["mean"] - stats["paper_mean"]
    stats["n"] = stats["n"].astype(int)
    stats["step"] = stats["step"].astype(int)
    return stats[COLUMNS]


def write_csv(table: pd.DataFrame, path: Path) -> Path:
    """Write atomically, full precision (the Markdown shows rounded values)."""
    atomic_write_text(path, table.to_csv(index=False))
    return path


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(text))


def to_latex(table: pd.DataFrame) -> str:
    """Table 1 as a LaTeX ``tabular`` (booktabs rules), ours beside the paper's, for a paper of one's own.

    Two decimals as the paper prints them, two significant digits below 0.01 (an sd of 0.0029 is not the 0.00 of
    equal repeats), as the Markdown table does; "--" where a value is undefined (sd of one repeat, no paper row).
    Ours with min and max, the paper's mean and sd only (its min and max are in table1.csv).
    """

    def num(value: float) -> str:
        if value is None or not np.isfinite(value):
            return "--"
        return f"{value:.2f}" if abs(value) >= 0.01 or value == 0 else f"{value:.2g}"

    paper = bool(table["paper_mean"].notna().any())  # no paper columns for another task
    lines = [
        r"% Table 1 written by ncframe (full precision: table1.csv); needs \usepackage{booktabs}",
        r"\begin{tabular}{lrrrrrrr}" if paper else r"\begin{tabular}{lrrrrr}",
        r"\toprule",
        r" & & \multicolumn{4}{c}{final fitness, ours} & \multicolumn{2}{c}{paper} \\" if paper
        else r" & & \multicolumn{4}{c}{final fitness} \\",
        r"\cmidrule(lr){3-6} \cmidrule(lr){7-8}" if paper else r"\cmidrule(lr){3-6}",
        r"arm & $n$ & min & mean & max & sd & mean & sd \\" if paper else r"arm & $n$ & min & mean & max & sd \\",
        r"\midrule",
    ]
    for row in table.itertuples(index=False):
        cells = [latex_escape(row.label), str(int(row.n)), num(row.min), num(row.mean), num(row.max), num(row.sd)]
        cells += [num(row.paper_mean), num(row.paper_sd)] if paper else []
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", ""]
    return "\n".join(lines)


def write_latex(table: pd.DataFrame, path: Path) -> Path:
    atomic_write_text(path, to_latex(table))
    return path
