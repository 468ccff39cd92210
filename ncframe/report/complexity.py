"""Neural complexity along the growth lineages, beside the paper's 6.89 and +15.32 / 38.12 / 71.16 %.

The paper's percentages are increases over the *starting* network after steps 1, 2 and 3
(cumulative), so each lineage's C_N at step k is compared with its own step 0, then averaged.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from .jsonsafe import json_safe
from .load import RunData
from .paper import PAPER_COMPLEXITY_INCREASE, PAPER_START_COMPLEXITY


@dataclass
class ComplexityRow:
    arm: str
    label: str
    step: int
    n: int
    mean_cn: float
    mean_increase_pct: float  # mean over lineages of 100 (C_N(step) - C_N(0)) / C_N(0)
    sd_increase_pct: float
    mean_hidden: float
    mean_connections: float
    mean_attempts: float | None  # growth attempts per step (complexification retries until C_N rises)
    accepted_share: float | None
    paper_increase_pct: float | None


@dataclass
class ComplexitySummary:
    start_cn: float | None
    paper_start_cn: float = PAPER_START_COMPLEXITY
    rows: list[ComplexityRow] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return json_safe({"start_cn": self.start_cn, "paper_start_cn": self.paper_start_cn,
                          "rows": [r.__dict__ for r in self.rows], "notes": self.notes})


def complexity_summary(run: RunData) -> ComplexitySummary:
    stages = run.stages
    growth_arms = [a for a in run.arms if a.kind == "growth"]
    start_rows = stages[(stages["step"] == 0) & stages["arm"].isin([a.name for a in growth_arms] + ["start"])]
    start_cn = float(start_rows["complexity"].mean()) if start_rows["complexity"].notna().any() else None
    out = ComplexitySummary(start_cn=start_cn)
    if not growth_arms:
        out.notes.append("no growth arm in this run: no complexity increases to report")
    growth = run.growth
    for arm in growth_arms:
        mine = stages[stages["arm"] == arm.name]
        base = mine[mine["step"] == 0].set_index("repeat")["complexity"]
        for step in range(1, arm.steps + 1):
            at = mine[mine["step"] == step].set_index("repeat")
            if at.empty:
                continue
            pairs = at["complexity"].to_frame("cn").join(base.rename("cn0"), how="inner")
            pct = (100.0 * (pairs["cn"] - pairs["cn0"]) / pairs["cn0"]).dropna()
            if len(pairs) < len(at):
                out.notes.append(f"{run.label(arm.name, step)}: {len(at) - len(pairs)} lineage(s) lack a step-0 row; "
                                 "their increase is not counted")
            g = growth[(growth["arm"] == arm.name) & (growth["step"] == step)]
            out.rows.append(ComplexityRow(
                arm=arm.name,
                label=run.label(arm.name, step),
                step=step,
                n=int(len(at)),
                mean_cn=float(at["complexity"].mean()),
                mean_increase_pct=float(pct.mean()) if len(pct) else math.nan,
                sd_increase_pct=float(pct.std(ddof=1)) if len(pct) > 1 else math.nan,
                mean_hidden=float(at["hidden"].mean()),
                mean_connections=float(at["connections"].mean()),
                mean_attempts=float(g["attempts"].mean()) if len(g) and g["attempts"].notna().any() else None,
                accepted_share=float(g["accepted"].mean()) if len(g) else None,
                paper_increase_pct=(PAPER_COMPLEXITY_INCREASE.get(step)
                                    if arm.strategy == "complexity" and run.is_paper_task else None),
            ))
    far = [r for r in out.rows if r.paper_increase_pct and math.isfinite(r.mean_increase_pct)
           and r.mean_increase_pct > 2 * r.paper_increase_pct]
    if far:
        ratio = min(r.mean_increase_pct / r.paper_increase_pct for r in far)
        out.notes.append(f"Our increases are at least {ratio:.1f} times the paper's at {len(far)} of the steps it "
                         "reports: under ncframe's convention even a single split raises C_N by about a third "
                         "(docs/growth.md, \"What this means\"); the paper's convention and step sizes are not stated, "
                         "so which of the two differs cannot be told from its text.")
    return out


def operator_counts(run: RunData, arm: str) -> dict[str, int]:
    """How often each growth operator was applied in ``arm`` (from the growth records)."""
    counts: dict[str, int] = {}
    for text in run.growth.loc[run.growth["arm"] == arm, "operators"].dropna():
        try:
            ops = json.loads(text)
        except json.JSONDecodeError:
            continue
        for op in ops if isinstance(ops, list) else []:
            name = op.get("op", "?") if isinstance(op, dict) else str(op)
            counts[name] = counts.get(name, 0) + 1
    return counts
