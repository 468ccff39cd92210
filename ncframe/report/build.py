"""Assemble the report: Table 1 beside the paper, the tests in words, complexity, figures, recordings.

Everything the report says is computed here from the dataset; the paper's numbers come from
:mod:`ncframe.report.paper`. Whichever way ours fall, they are printed beside the paper's.
"""

from __future__ import annotations

import json
import math
import shlex
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from .. import __version__
from ..pipeline.dataset import describe_code
from .complexity import ComplexitySummary, complexity_summary
from .load import RunData, shared_start_note
from .paper import PAPER_REPEATS, PAPER_STEP2_GAIN_PCT
from .reproduce import pipeline_command
from .render import Bullets, Code, Document, Heading, Para, Table
from .stats import (ALPHA, Comparison, Tests, TTest, paired_mean, run_tests, same_means, significance_sentence,
                    within_sentence)
from .stats import format_p as _p
from .tables import table1


@dataclass
class Report:
    """The document plus the same content as plain data (for ``--json``)."""

    doc: Document
    data: dict[str, Any]
    table1: pd.DataFrame
    tests: Tests
    complexity: ComplexitySummary
    files: dict[str, str] = field(default_factory=dict)


def build_report(run: RunData, *, figures: dict[str, Any] | None = None,
                 routes: dict[str, Any] | None = None) -> Report:
    """``figures`` / ``routes``: what :mod:`figures` and :mod:`routes` produced (None: not made)."""
    manifest = run.manifest or {}
    title = (f"Report: {manifest.get('pipeline', run.root.name)} ({manifest.get('preset', 'unknown preset')})"
             if len(run.sources) <= 1 else
             f"Report: {manifest.get('pipeline') or 'pipeline runs'}, {len(run.sources)} run folder"
             f"{'s' if len(run.sources) > 1 else ''} combined")
    doc = Document(title)
    t1 = table1(run)
    tests = run_tests(run)
    cx = complexity_summary(run)
    problems = _problems(run)
    _intro(doc, run)
    _table1_section(doc, run, t1, tests)
    _tests_section(doc, run, tests, paper=run.is_paper_task)
    _within_section(doc, tests)
    _power_section(doc, tests, paper=run.is_paper_task)
    _complexity_section(doc, cx, paper=run.is_paper_task)
    if figures is not None:
        _figures_section(doc, figures)
    if routes is not None:
        _routes_section(doc, routes)
    if problems:
        doc.add(Heading(1, "What this report could not use"), Bullets(problems))
    _protocol(doc, run)
    _reproduce(doc, run)
    data = {
        "ncframe": __version__,
        "run": str(run.root),
        "pipeline": manifest.get("pipeline"),
        "preset": manifest.get("preset"),
        "config_hash": manifest.get("config_hash"),
        "task": run.task,
        "repeats": run.repeats,
        "finished": run.finished,
        "sources": run.sources,
        "combination": run.combination,
        "table1": _records(t1),
        "tests": tests.to_dict(),
        "complexity": cx.to_dict(),
        "shape_checks": _shape_checks(run, t1, tests),
        "criterion_never_bound": _criterion_never_bound(run, tests.treatment, tests.baseline) is not None,
        "problems": problems,
        "corrupted": [{"path": p, "reason": r} for p, r in run.corrupted],
        "missing_arms": run.missing_arms,
        "missing_stages": [{"arm": a, "repeat": r, "step": s} for a, r, s in run.missing_stages],
        "figures": (figures or {}).get("data", {}),
        "routes": (routes or {}).get("data", {}),
    }
    return Report(doc, data, t1, tests, cx)


# ------------------------------------------------------------------ sections
def _made_by(manifest: dict) -> str | None:
    """Which code and machine made the run, from the manifest's sessions (older runs have none)."""
    sessions = manifest.get("sessions") or []
    if not sessions:
        return None
    codes = list(dict.fromkeys(describe_code(s.get("code")) for s in sessions))
    machines = list(dict.fromkeys(s.get("processor") or "an unrecorded CPU" for s in sessions))
    return (f"made by ncframe {', '.join(codes)}"
            + f" on {', '.join(machines)}, in {len(sessions)} session{'s' if len(sessions) > 1 else ''}")


def _source_line(source: dict[str, Any]) -> str:
    """One folder of a combined report: which arms it gives, and what made them."""
    arms = f"arm{'s' if len(source['arms']) > 1 else ''} {', '.join(source['arms'])}"
    again = source["taken_from_an_earlier_folder"]
    if again:
        arms += f" ({', '.join(again)} the same as in an earlier folder, used once)"
    made = [f"{source['pipeline']} ({source['preset']})", f"{source['repeats']} repeats",
            f"root seed {source['root_seed']}", f"config hash `{str(source['config_hash'])[:12]}`",
            ", ".join(source["code"]) or "unrecorded code",
            f"finished {source['finished']}" if source["finished"] else "not finished"]
    return f"`{source['given_as']}`: {arms}; " + ", ".join(made)


def _repeats(run: RunData) -> str:
    if run.repeats is not None:
        return str(run.repeats)
    counts = sorted({s["repeats"] for s in run.sources if s["repeats"] is not None})
    return f"{counts[0]}-{counts[-1]} (per folder)" if counts else "?"


def _intro(doc: Document, run: RunData) -> None:
    m = run.manifest or {}
    config = m.get("config") or {}
    given = config.get("trainer_settings") or {}
    if not isinstance(given, dict):
        given = {}
    resolved = ((m.get("resolved_settings") or {}).get("trainer")) if isinstance(m.get("resolved_settings"), dict) else None
    settings = ", ".join(f"{k} {v}" for k, v in given.items()) or (
        "its defaults: " + ", ".join(f"{k} {v}" for k, v in resolved.items()) if isinstance(resolved, dict) and resolved
        else "its default settings")
    seed = m.get("root_seed") if m.get("root_seed") is not None else ("per folder" if run.sources else "?")
    when = f"started {m.get('started', '?')}, " + (f"finished {m['finished']}" if m.get("finished") else "not finished")
    if run.sources:  # a combined report: each folder's hash, commits and machine follow, one line each
        read = (f"{run.stages_read} finished stages read from {len(run.sources)} run folders, combined into one "
                "report:" if len(run.sources) > 1 else f"{run.stages_read} finished stages read from 1 run folder:")
    else:
        when = f"config hash `{str(m.get('config_hash', '?'))[:12]}`, {when}"
        read = f"{run.stages_read} finished stages read from `{run.root}`"
    facts = [
        f"task `{run.task or '?'}`, trainer `{config.get('trainer', '?')}` ({settings}), "
        f"{_repeats(run)} repeat{'' if run.repeats == 1 else 's'} per arm"
        + (f" (the paper: {PAPER_REPEATS}), " if run.is_paper_task else ", ") + f"root seed {seed}",
        when,
        read,
    ]
    made_by = _made_by(m)
    if made_by and not run.sources:
        facts.append(made_by)
    if run.is_paper_task:
        doc.add(Para("Our numbers come from our own simulator and are set beside the paper's (Jorgensen, Haynes & "
                     "Norlund, Table 1) whichever way they fall: the protocol must match, the decimals will not."))
    else:
        doc.add(Para(f"A run of task `{run.task}`: the paper's figures are for its racecar, so none are set beside "
                     "these."))
    doc.add(Bullets(facts))
    if run.sources:
        doc.add(Bullets([_source_line(source) for source in run.sources]))
        if run.combination:
            doc.add(Para("How they combine:" if len(run.sources) > 1 else "How its arms relate:"),
                    Bullets(run.combination))
    elif run.shared_starts:  # how the arms relate, not a problem: said where the run is described
        doc.add(Para(f"How the lineages start: {shared_start_note(run.shared_starts)}."))
    if not run.finished or run.missing_stages or run.missing_arms or run.corrupted:
        doc.add(Para("**This is a partial dataset**: see *What this report could not use* at the end."))
    if run.without_fitness:
        n = len(run.without_fitness)
        doc.add(Para(f"**{n} stage{'' if n == 1 else 's'} without a usable final fitness** (not a finite number: "
                     f"{', '.join(run.without_fitness)}): left out of Table 1 and the tests, whose rows then have "
                     "fewer repeats; see *What this report could not use* at the end."))


def _table1_section(doc: Document, run: RunData, t1: pd.DataFrame, tests: Tests) -> None:
    paper = run.is_paper_task
    doc.add(Heading(1, "Table 1: final fitness over repeats" + (", beside the paper" if paper else "")))
    rows = []
    for r in t1.itertuples():
        rows.append([r.label, str(r.n), _f(r.min), _f(r.mean), _f(r.max), _f(r.sd)]
                    + ([_f(r.paper_min), _f(r.paper_mean), _f(r.paper_max), _f(r.paper_sd)] if paper else []))
    doc.add(Table(["Method", "n", "min", "mean", "max", "sd"]
                  + (["paper min", "paper mean", "paper max", "paper sd"] if paper else []), rows))
    short = [f"{r.label} ({r.n})" for r in t1.itertuples() if run.repeats is not None and r.n < run.repeats]
    if short:
        doc.add(Para(f"Fewer than the run's {run.repeats} repeats (n): {', '.join(short)}: stages missing, or with a "
                     "final fitness that is not a finite number (*What this report could not use*)."))
    if run.is_paper_task:
        doc.add(Para("Fitness = (sections + 32 x laps) / time. sd is the sample standard deviation (n - 1). "
                     "Paper cells are empty where the paper has no row (NEAT; the trained starting network that "
                     "begins each growth lineage, step 0). Full precision in `table1.csv`."))
    else:
        doc.add(Para(f"Fitness is task `{run.task}`'s own. sd is the sample standard deviation (n - 1). The paper's "
                     "numbers are for its racecar, so no paper cells are filled in. Full precision in `table1.csv`."))
    checks = _shape_checks(run, t1, tests)
    if checks:
        fewest = int(t1["n"].min())
        caveat = (f" These compare means of as few as {fewest} repeat{'' if fewest == 1 else 's'} (the paper: "
                  f"{PAPER_REPEATS}), too few to tell most of these apart: read them as the direction of this run, "
                  "not as a finding." if fewest < 5 else "")
        doc.add(Para("The shape of the paper's result, checked on ours (means; \"far below\" means less than half; "
                     "where the paper's claim rests on a significance test, ours is quoted, and a claim that holds "
                     f"only in the direction of the means says so):{caveat}"),
                Bullets([f"**{c['verdict']}**: {c['claim']} ({c['ours']})" for c in checks]))


#: "far below" checks whose ratio lies this close to 0.5 say that their verdict is narrow
NEAR_THRESHOLD = 0.025


def _shape_checks(run: RunData, t1: pd.DataFrame, tests: Tests | None) -> list[dict[str, Any]]:
    means = {(r.arm, int(r.step)): r.mean for r in t1.itertuples()}
    maxima = {(r.arm, int(r.step)): r.max for r in t1.itertuples()}
    checks: list[dict[str, Any]] = []
    if not run.is_paper_task:  # the paper's claims are about its racecar
        return checks

    def add(claim: str, keys: list[tuple[str, int]], test, *, significant_in_paper: bool | None = None,
            half: bool = False) -> None:
        """``significant_in_paper``: True / False where the paper says the difference is (not) significant;
        ``half``: the claim is "far below" (the first mean under half the second), so the ratio is quoted."""
        if all(k in means and math.isfinite(means[k]) for k in keys):
            values = [means[k] for k in keys]
            ours = ", ".join(f"{run.label(*k)} {v:.3g}" for k, v in zip(keys, values))
            holds = bool(test(*values))
            verdict = "holds" if holds else "does not hold"
            if half and values[1] > 0:
                ratio = values[0] / values[1]
                ours += f"; ratio {ratio:.3g}"
                if abs(ratio - 0.5) < NEAR_THRESHOLD:  # a verdict that a change in one repeat would flip
                    verdict = f"{verdict}, only just (ratio {ratio:.4f} against the threshold 0.5)"
            found, test, name = _step_test(tests, keys)
            p = test.p if test is not None else math.nan
            # the report's tests section corrects each family for multiple tests (Holm): so does the verdict
            p_holm = test.p_holm if test is not None else None
            before_holm_only = p < ALPHA and p_holm is not None and p_holm >= ALPHA
            if found is not None:
                ours += f"; {name} p {_p(p)}" + (f", Holm {_p(p_holm)}" if p_holm is not None else "")
            if holds and significant_in_paper:
                if found is None:
                    verdict = "holds in direction only (no test: too few repeats or no spread)"
                elif p >= ALPHA:
                    verdict = "holds in direction only, not significant"
                elif before_holm_only:
                    verdict = "holds in direction only, significant before the Holm correction but not after"
            elif holds and significant_in_paper is False and found is not None and p < ALPHA:
                verdict = "holds, but ours is significant" + (" before the Holm correction (not after)"
                                                              if before_holm_only else "")
            if holds and significant_in_paper and _criterion_never_bound(run, *(k[0] for k in keys)):
                ours += "; here the two arms ran one process (see the tests below)"
            checks.append({"claim": claim, "holds": holds, "verdict": verdict, "ours": ours})

    if ("start", 0) in maxima and math.isfinite(maxima[("start", 0)]):
        best = maxima[("start", 0)]
        checks.append({"claim": "the starting topology cannot learn the task: no repeat reaches fitness 1 "
                                "(paper: best of 15 runs 0.13)", "holds": best < 1.0,
                       "verdict": "holds" if best < 1.0 else "does not hold",
                       "ours": f"{run.label('start', 0)} best repeat {best:.3g}"})
    add("the starting topology is far worse than benchmark network 1 (paper 0.10 vs 10.45)",
        [("start", 0), ("benchmark1", 0)], lambda s, b: s < 0.5 * b, half=True)
    add("benchmark network 1 beats the larger benchmark network 2 (paper 10.45 vs 9.61)",
        [("benchmark1", 0), ("benchmark2", 0)], lambda a, b: a > b)
    for arm in ("random", "complexity"):
        add(f"{run.label(arm, 1).lower()} is still inadequate, far below step 2 (paper 0.18 vs "
            f"{'8.26' if arm == 'random' else '11.23'})", [(arm, 1), (arm, 2)], lambda a, b: a < 0.5 * b, half=True)
    add("complexification beats randomised evolution at step 2 (paper 11.23 vs 8.26, significant)",
        [("complexity", 2), ("random", 2)], lambda c, r: c > r, significant_in_paper=True)
    add("complexification at step 3 is slightly below step 2 (paper 10.73 vs 11.23, not significant)",
        [("complexity", 3), ("complexity", 2)], lambda a, b: a <= b, significant_in_paper=False)
    add("randomised evolution keeps improving from step 2 to step 3 (paper 8.26 -> 10.17)",
        [("random", 3), ("random", 2)], lambda a, b: a > b)
    return checks


def _step_test(tests: Tests | None, keys: list[tuple[str, int]]) -> tuple[Comparison | None, TTest | None, str]:
    """The report's test of the two ``keys`` (either way round) and its name: the paired test for two steps of
    one lineage, Welch's for two arms."""
    for c in (tests.all() if tests is not None else []):
        if {c.a, c.b} == set(keys):
            if c.family == "within" and c.paired is not None:
                return c, c.paired, "paired"
            if c.family != "within" and c.tested:
                return c, c.welch, "Welch"
    return None, None, ""


def _criterion_never_bound(run: RunData, treatment: str | None, baseline: str | None) -> str | None:
    """Said when complexification's acceptance test never rejected a step: its arm then grew as random growth does.

    Under ncframe's C_N convention a random step that adds a neuron (every default step does) always raises C_N
    (docs/growth.md), so in `random` mode the criterion can be inert; comparing the arms then compares two samples
    of one process, and a reader must not take a difference for the criterion's effect. The two arms may be given
    either way round (``--compare random:complexity``).
    """
    t, b = run.arm(treatment or ""), run.arm(baseline or "")
    if t is not None and b is not None and t.strategy == "random" and b.strategy == "complexity":
        t, b = b, t
    if t is None or b is None or t.kind != "growth" or t.strategy != "complexity" or b.strategy != "random":
        return None
    growth = run.growth[run.growth["arm"] == t.name]
    if growth.empty or not (growth["attempts"] == 1).all() or not growth["accepted"].all():
        return None
    mine, theirs = _strategy_settings(run, t.name), _strategy_settings(run, b.name)
    if mine.get("mode") != "random":  # greedy chooses where to grow (C_N decides every addition); unknown: cannot tell
        return None
    differing = sorted(k for k in set(mine) & set(theirs) if mine[k] != theirs[k])
    alike = (f", with growth settings that differ only in {', '.join(differing)}" if differing else
             ", with the same growth settings" if len(theirs) > 1 else
             " (whether their growth settings agree, the run does not record)")
    return (f"**The complexity criterion never rejected a growth step in this run**: all {len(growth)} steps of "
            f"{t.label} were kept at their first draw (C_N rose every time). Its lineages therefore grew as "
            f"{b.label[:1].lower() + b.label[1:]}'s do{alike}, from other seeds: differences between the two arms "
            f"are chance{' (and those settings)' if differing else ''}, not the criterion, and this run does not "
            "test the paper's claim that complexification beats random growth. Under ncframe's C_N convention a "
            "random step that adds a neuron, as every default step does, raises C_N (docs/growth.md, \"What this "
            "means\"); "
            "`mode = \"greedy\"` (`pipelines/greedy.toml`) or a `min_increase` make the criterion decide.")


def _strategy_settings(run: RunData, arm: str) -> dict[str, Any]:
    """An arm's strategy settings as resolved (defaults filled in); else as its pipeline file gave them (older
    manifests), with the complexity strategy's default mode, "random", only where the file names no mode and the
    manifest records no resolved settings at all."""
    m = run.manifest or {}
    resolved = m.get("resolved_settings") if isinstance(m.get("resolved_settings"), dict) else {}
    strategies = resolved.get("strategies") if isinstance(resolved.get("strategies"), dict) else {}
    if isinstance(strategies.get(arm), dict):
        return strategies[arm]
    arms = (m.get("config") or {}).get("arms") if isinstance(m.get("config"), dict) else None
    for entry in arms or []:
        if isinstance(entry, dict) and entry.get("name") == arm:
            given = entry.get("strategy_settings") if isinstance(entry.get("strategy_settings"), dict) else {}
            if entry.get("strategy") == "complexity" and "mode" not in given and not resolved:
                return {**given, "mode": "random"}
            return dict(given)
    return {}


def _tests_section(doc: Document, run: RunData, tests: Tests, *, paper: bool = True) -> None:
    treatment, baseline = (run.arm(name) for name in (tests.treatment, tests.baseline))
    names = [a.label if a else name for a, name in ((treatment, tests.treatment), (baseline, tests.baseline))]
    baseline_label = names[1] if run.arm(tests.baseline) is None or names[1][1:2].isupper() else \
        names[1][:1].lower() + names[1][1:]  # "randomised evolution", but "NEAT" as it is
    doc.add(Heading(1, f"{names[0]} against {baseline_label} (two-sided two-sample t-tests, 5 % level)"))
    inert = _criterion_never_bound(run, tests.treatment, tests.baseline)
    if inert:
        doc.add(Para(inert))
    if tests.steps:
        doc.add(_comparison_table(tests.steps, paper=paper))
        doc.add(Para("\"Significant at 5 % (Welch)\" reads Welch's p before any correction, in this table and the "
                     "next: the paper's 5 % comparison names neither a variant nor a correction, and Welch's test "
                     "does not assume the equal spreads our arms lack. The Holm columns say whether it survives the "
                     "correction; where both lineages of a repeat grow one network, the paired test is beside it."))
        doc.add(Bullets([significance_sentence(c) for c in tests.steps]))
        paper_rows = [c for c in tests.steps if c.paper]
        if paper_rows:
            doc.add(Para("The paper reports a significant difference at step 2 only (complexification "
                         f"{PAPER_STEP2_GAIN_PCT:.0f} % better) and none at steps 1 and 3. Its own Table 1 "
                         "numbers (n = 15 each) give: " + "; ".join(
                             f"step {c.a[1]}: Welch p = {_p(c.paper['welch_p'])}, Student p = "
                             f"{_p(c.paper['student_p'])}" for c in paper_rows)
                         + ". Note on the percentage: (11.23 - 8.26) / 8.26 = +36 % of the randomised mean, while "
                         "(11.23 - 8.26) / 11.23 = 26 %, so the paper's \"26 % better\" is the difference as a "
                         "share of the complexified mean; the table gives ours both ways."))
    for note in tests.notes:
        doc.add(Para(note))
    doc.add(Heading(1, "NEAT and the benchmark networks against the best growth step" if paper else
                    "The other arms against the best growth step"))
    if tests.best is not None and tests.versus_best:
        best = tests.versus_best[0].b_label
        doc.add(Para(f"The best growth step of this run (highest mean final fitness of any growth step after the "
                     f"first training, step 0) is **{best}**. It is chosen after the fact, as the highest of "
                     f"{_growth_steps(run)} growth-step means, which favours it: a test against it leans towards "
                     "finding the other arm worse, so a p near 5 % is weak evidence. Tests are two-sided. " + _budgets(run, tests)),
                _comparison_table(tests.versus_best, paper=paper, pct_of_a=False),
                Bullets([significance_sentence(c) for c in tests.versus_best]))
    elif tests.best is None:
        doc.add(Para("No comparison: no growth step (step 1 or later) has finished."))
    else:
        doc.add(Para(f"No comparison: the run has no NEAT, benchmark or other arm to set beside its best growth step "
                     f"({run.label(*tests.best)})."))


def _within_section(doc: Document, tests: Tests) -> None:
    """Does each growth step help? Every lineage against its own previous step, paired."""
    if not tests.within:
        return
    doc.add(Heading(1, "Each growth step against the step before (paired by lineage, two-sided)"))
    rows = []
    for c in tests.within:
        d = c.paired
        rows.append([f"{c.a_label} vs step {c.b[1]}", str(c.n_pairs or 0), f"{_f(c.mean_a)} / {_f(c.mean_b)}",
                     f"{_f(paired_mean(d))} ({_f(d.ci_low)} to {_f(d.ci_high)})" if d else "-",
                     f"{d.t:.2f} ({d.df:.0f})" if d else "-", _p(d.p) if d else "-",
                     _p(d.p_holm) if d and d.p_holm is not None else "-",
                     _p(c.wilcoxon_p) if c.wilcoxon_p is not None else "-",
                     ("yes" + ("" if d.p_holm is None or d.p_holm < ALPHA else " (not after Holm)")) if d and d.p < ALPHA
                     else "no" if d else "no test"])
    doc.add(Para("Step k retrains step k - 1's grown network of the same lineage, so the two are paired by repeat: "
                 "paired t-test of the per-lineage change (statsmodels), Wilcoxon signed-rank test beside it (ranks, "
                 "no normality), Holm across this table. This is what the paper's \"step 1 still inadequate\" and "
                 "\"keeps improving\" are about."),
            Table(["comparison", "pairs", "mean step k / k - 1", "mean change (95 % CI)", "paired t (df)", "paired p",
                   "Holm", "Wilcoxon p", "significant at 5 % (paired)"], rows),
            Bullets([within_sentence(c) for c in tests.within]))


def _growth_steps(run: RunData) -> int:
    return int(run.stages.loc[run.stages["step"] >= 1, ["arm", "step"]].drop_duplicates().shape[0])


def _budgets(run: RunData, tests: Tests) -> str:
    """Episodes behind each compared network: a lineage's step k has spent its steps 0..k, a fixed arm one stage."""
    st = run.stages

    def spent(arm: str, step: int) -> float:
        mine = st[(st["arm"] == arm) & (st["step"] <= step)]
        return float(mine.groupby("repeat")["evaluations"].sum().mean()) if not mine.empty else math.nan

    best = tests.versus_best[0].b
    parts = [f"{run.label(*best)} {spent(*best):,.0f} (its lineage's steps 0-{best[1]})"]
    parts += [f"{c.a_label} {spent(*c.a):,.0f}" for c in tests.versus_best]
    return "Episodes spent per repeat, mean: " + ", ".join(parts) + "."


def _comparison_table(comparisons: list[Comparison], *, paper: bool = True, pct_of_a: bool = True) -> Table:
    """``pct_of_a``: the difference as a share of a's mean too, the paper's "26 %" convention (its step tests only;
    against the best growth step it would measure a small mean by itself: NEAT's -161 %)."""
    rows = []
    paired = any(c.paired is not None for c in comparisons)  # lineages sharing their start: paired by repeat
    for c in comparisons:
        w, s, d = c.welch, c.student, c.paired
        rows.append([
            f"{c.a_label} vs {c.b_label}", f"{c.n_a} / {c.n_b}", f"{_f(c.mean_a)} / {_f(c.mean_b)}", "0" if same_means(c) else _f(c.diff),
            _pct(c.pct_of_b)] + ([_pct(c.pct_of_a)] if pct_of_a else []) + [
            f"{_f(w.ci_low)} to {_f(w.ci_high)}" if w else "-",
            f"{w.t:.2f} ({w.df:.1f})" if w else "-", _p(w.p) if w else "-",
            _p(w.p_holm) if w and w.p_holm is not None else "-",
            _p(s.p) if s else "-", _p(s.p_holm) if s and s.p_holm is not None else "-",
            _p(c.mann_whitney_p) if c.mann_whitney_p is not None else "-",
        ] + ([f"{_p(d.p)} ({_p(d.p_holm)})" if d else "-"] if paired else []) + [
            _f(c.cohen_d), _sig(c),
        ] + ([_p(c.paper["student_p"]) if c.paper else "-"] if paper else []))
    return Table(["comparison (a vs b)", "n", "mean a / b", "a - b", "% of b"] + (["% of a"] if pct_of_a else []) + [
                  "95 % CI (Welch)",
                  "Welch t (df)", "Welch p", "Holm", "Student p", "Holm", "Mann-Whitney p"]
                 + (["paired p (Holm)"] if paired else []) + ["Cohen's d",
                  "significant at 5 % (Welch)"] + (["paper Student p"] if paper else []), rows)


def _sig(c: Comparison) -> str:
    if not c.tested:
        return "no test (" + ("fewer than two repeats" if c.skip_reason == "few_repeats" else "no spread") + ")"
    w = c.welch
    if w.p < ALPHA:
        return "yes" + ("" if w.p_holm is None or w.p_holm < ALPHA else " (not after Holm)")
    return "no"


def _power_section(doc: Document, tests: Tests, *, paper: bool = True) -> None:
    doc.add(Heading(1, "Power: how many repeats would detect the observed effect"))
    rows = []
    for c in tests.between_arms():  # two-sample power; the paired within-lineage family is not sized here
        theirs = c.paper or {}
        extra = [(f"d {_f(theirs.get('cohen_d'))}, n {theirs.get('n_for_power') or '-'}") if theirs else "-",
                 _f(c.power_for_paper_difference)]
        if not c.tested:
            rows.append([f"{c.a_label} vs {c.b_label}", "-", "-", "-", "-"] + (["-", "-"] if paper else []))
            continue
        rows.append([f"{c.a_label} vs {c.b_label}", _f(c.cohen_d), str(c.n_a if c.n_a == c.n_b else f"{c.n_a}/{c.n_b}"),
                     _f(c.achieved_power), str(c.n_for_power) if c.n_for_power else "no effect"]
                    + (extra if paper else []))
    if rows:
        doc.add(Para("Two-sided two-sample t-test at alpha 5 %, 80 % power (from the noncentral t distribution), for "
                     "the standardised difference (Cohen's d) we observed. Power for an observed effect follows from "
                     "its p-value and adds little; what says whether a non-significant result could have shown the "
                     "paper's effect is the last column: our design's power for the paper's own difference of means, "
                     "measured in our (pooled) spread."
                     + (f" The paper used {PAPER_REPEATS} repeats per arm." if paper else "")),
                Table(["comparison", "observed d", "our repeats", "power of our design", "repeats for 80 % power"]
                      + (["paper's d and repeats needed", "our power for the paper's difference"] if paper else []),
                      rows))
    else:
        doc.add(Para("No comparison could be tested, so there is no effect to size."))


def _complexity_section(doc: Document, cx: ComplexitySummary, *, paper: bool = True) -> None:
    doc.add(Heading(1, "Neural complexity C_N along the growth lineages"))
    start = "n/a" if cx.start_cn is None else f"{cx.start_cn:.2f}"
    theirs = f", the paper's **{cx.paper_start_cn:.2f}** (its racecar network)" if paper else ""
    doc.add(Para(f"C_N of the starting network: ours **{start}** nats{theirs}. "
                 "Ours follows the linear Gaussian model of `ncframe.complexity` (every weight set to one constant, DESIGN.md); the "
                 "paper does not say how its covariance was obtained, so the absolute values need not agree. The "
                 "increases are each lineage's C_N at step k over its own step 0, averaged over lineages."))
    if cx.rows:
        doc.add(Table(["arm, step", "n", "mean C_N", "mean increase", "sd of increase (points)", "paper increase",
                       "hidden", "connections",
                       "attempts per step", "accepted"],
                      [[r.label, str(r.n), _f(r.mean_cn), _pct(r.mean_increase_pct), _f(r.sd_increase_pct),
                        _pct(r.paper_increase_pct) if r.paper_increase_pct is not None else "-",
                        _f(r.mean_hidden), _f(r.mean_connections),
                        _f(r.mean_attempts) if r.mean_attempts is not None else "-",
                        f"{100 * r.accepted_share:.0f} %" if r.accepted_share is not None else "-"] for r in cx.rows]))
    for note in cx.notes:
        doc.add(Para(note))


def _figures_section(doc: Document, figures: dict[str, Any]) -> None:
    doc.add(Heading(1, "Figures"))
    for item in figures.get("blocks", []):
        doc.add(item)


def _routes_section(doc: Document, routes: dict[str, Any]) -> None:
    for item in routes.get("blocks", []):
        doc.add(item)


def _problems(run: RunData) -> list[str]:
    out = list(run.notes)
    if run.manifest is not None and not run.finished:
        out.insert(0, "the run has not finished (manifest has no end time): this report covers the stages done so far")
    for path, reason in run.corrupted:
        out.append(f"corrupted part file `{path}` was skipped ({reason}); run the same `ncframe pipeline` command "
                   "again: it moves unreadable parts to `corrupt/` and reruns their stages")
    for arm in run.missing_arms:
        info = run.arm(arm)
        out.append(f"arm `{arm}` ({info.label if info else arm}) has no finished stage: it is missing from every "
                   "table (its plugin may be missing, or the run stopped before it)")
    if run.missing_stages:
        by_arm: dict[str, list[str]] = {}
        for arm, repeat, step in run.missing_stages:
            by_arm.setdefault(arm, []).append(f"r{repeat}s{step}")
        for arm, items in by_arm.items():
            if arm in run.missing_arms:
                continue
            shown = ", ".join(items[:8]) + (f", ... ({len(items)} in all)" if len(items) > 8 else "")
            out.append(f"arm `{arm}`: {len(items)} stage(s) not finished ({shown})")
    counts = run.stages.groupby(["arm", "step"]).size()
    few = [run.label(a, int(s)) for (a, s), n in counts.items() if n < 2]
    if few:
        out.append("fewer than two repeats (no t-test possible, sd undefined): " + ", ".join(few))
    return out


def _evolver_budgets(run: RunData, config: dict[str, Any]) -> list[str]:
    """Each topology evolver's budget beside what its repeats spent, and why they stopped: an evolver that stops
    when a task's `solved` detail says so (NEAT) may spend a fraction of an "equal" budget."""
    budgets = {a.get("name"): a.get("evaluations") for a in config.get("arms") or [] if isinstance(a, dict)}
    out = []
    for arm in run.arms:
        rows = run.stages[run.stages["arm"] == arm.name]
        if arm.kind != "evolver" or rows.empty:
            continue
        spent = rows["evaluations"].astype(float)
        reasons: dict[str, int] = {}
        for text in rows["extra_json"]:
            try:
                reason = json.loads(text).get("stop_reason") if isinstance(text, str) else None
            except (ValueError, AttributeError):
                reason = None
            if isinstance(reason, str):
                reasons[reason] = reasons.get(reason, 0) + 1
        budget = budgets.get(arm.name)
        said = f"arm `{arm.name}` ({arm.label}): " + (f"a budget of {budget:,} episodes per repeat; "
                                                       if isinstance(budget, int) else "")
        said += (f"spent {spent.mean():,.0f} on average ({spent.min():,.0f}-{spent.max():,.0f}, final episodes "
                 "included)")
        if reasons:
            said += "; stopped: " + ", ".join(f"{n} of {len(rows)} repeats by {r.replace('_', ' ')}"
                                              for r, n in sorted(reasons.items()))
        out.append(said)
    return out


def _protocol(doc: Document, run: RunData) -> None:
    """What a reader citing the run needs and would otherwise dig out of manifest.json."""
    m = run.manifest or {}
    resolved = m.get("resolved_settings") if isinstance(m.get("resolved_settings"), dict) else {}
    config = m.get("config") if isinstance(m.get("config"), dict) else {}

    def settings(values: Any) -> str:
        if not isinstance(values, dict) or not values:
            return "not recorded"
        return ", ".join(f"{k} {v if v != '' else chr(34) * 2}" for k, v in sorted(values.items()))

    trainer = resolved.get("trainer") if isinstance(resolved.get("trainer"), dict) else {}
    if run.trainer == "ga":
        candidates = trainer.get("final_candidates") or 1
        picked = ("the best individual of its last generation" if candidates == 1 else
                  f"the best of its last generation's {candidates} fittest on separate selection episodes")
        which = f"the GA's trained network is {picked}"
    else:  # a plugin's trainer: what it returns is its own rule
        which = f"trainer `{run.trainer}`'s trained network is the one it returned"
    items = ["final fitness (Table 1 and every test): each trained network re-evaluated on fresh episodes never "
             f"used in training (the trainer's or evolver's `final_episodes`), averaged; {which}, NEAT's its "
             "champion (docs/ga.md, docs/neat.md). Fig. 7 plots training fitness instead: the best single noisy "
             "episode of each generation's population"]
    items.append(f"simulator `{run.task or '?'}`: {settings(resolved.get('simulator'))}")
    items.append(f"trainer `{config.get('trainer', '?')}`: {settings(resolved.get('trainer'))}")
    strategies = resolved.get("strategies") if isinstance(resolved.get("strategies"), dict) else {}
    for arm in run.arms:
        if arm.name in strategies:
            items.append(f"arm `{arm.name}` ({arm.label}), strategy `{arm.strategy}`: {settings(strategies[arm.name])}")
    items += _evolver_budgets(run, config)
    versions = m.get("versions") if isinstance(m.get("versions"), dict) else {}
    platform = m.get("platform") if isinstance(m.get("platform"), dict) else {}
    if versions:
        items.append(f"software: Python {platform.get('python', '?')}, "
                     + ", ".join(f"{k} {v}" for k, v in sorted(versions.items()) if v))
    if platform:
        items.append("machine: " + ", ".join(f"{k} {platform[k]}" for k in ("processor", "cpus", "system", "libc",
                                                                           "blas") if platform.get(k)))
    differing = [*(m.get("versions_differing") or []), *(m.get("platform_differing") or [])]
    if differing:
        items.append(f"differing between the folders (each folder's `manifest.json` holds its own): "
                     f"{', '.join(differing)}")
    doc.add(Heading(1, "Protocol and versions"),
            Para("As resolved when the run started (defaults filled in; `manifest.json` holds the same):"
                 if len(run.sources) <= 1 else
                 "As resolved when the runs started (simulator and trainer: the first folder's; differences are "
                 "listed under *How they combine*):"),
            Bullets(items))


def _reproduce(doc: Document, run: RunData) -> None:
    doc.add(Heading(1, "Reproduce"))
    if run.sources:
        lines = [s["command"] for s in run.sources]
        lines.append(shlex.join(["ncframe", "report", *(s["given_as"] for s in run.sources), "--out", str(run.root),
                                 "--format", "html"]))
    else:
        lines = [pipeline_command(run.manifest or {}, run.root),
                 shlex.join(["ncframe", "report", str(run.root), "--format", "html"])]
    codes = [s.get("code") or {} for s in (run.manifest or {}).get("sessions") or []]
    commits = {code.get("commit") for code in codes}
    if len(commits) == 1 and None not in commits and len(run.sources) <= 1:
        edited = any(code.get("dirty") for code in codes)
        doc.add(Para(f"The code that made this run: `git checkout {commits.pop()}` in an ncframe checkout"
                     + (" (the run had uncommitted changes on top of it, so this is not exactly its code)"
                        if edited else "") + ", with the versions under *Protocol and versions*; then:"))
    doc.add(Code("\n".join(lines)))


# ------------------------------------------------------------------- helpers
def _f(x: Any) -> str:
    if x is None:
        return "-"
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(x):
        return "-"
    return f"{x:.2f}" if abs(x) >= 0.01 or x == 0 else f"{x:.2g}"


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:+.1f} %"


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    out = []
    for row in frame.to_dict(orient="records"):
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()})
    return out
