"""The report: Table 1, t-tests, Holm, power, bad input, figures, HTML, JSON, Rerun recordings.

Statistics are checked against direct pandas/scipy computations on hand-built datasets written
as real Parquet in the pipeline's schema; the end-to-end tests run real (tiny) pipelines.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from scipy import stats as sps

from ncframe import layered_network
from ncframe.cli import main
from ncframe.pipeline.dataset import part_name
from ncframe.pipeline.schema import TABLES
from ncframe.report import ReportError, load_run, make_report, write_report
from ncframe.report.paper import paper_table1
from ncframe.report.stats import compare, holm, repeats_for_power
from ncframe.report.tables import table1
from ncframe.storage import write_table

ARMS = [
    {"name": "start", "label": "Starting topology", "kind": "fixed", "steps": 0, "strategy": None},
    {"name": "benchmark1", "label": "Benchmark network 1", "kind": "fixed", "steps": 0, "strategy": None},
    {"name": "random", "label": "Randomised evolution", "kind": "growth", "steps": 3, "strategy": "random"},
    {"name": "complexity", "label": "Complexification", "kind": "growth", "steps": 3, "strategy": "complexity"},
]
MEANS = {("start", 0): 0.1, ("benchmark1", 0): 10.0, ("random", 0): 0.1, ("random", 1): 0.2, ("random", 2): 8.0,
         ("random", 3): 10.0, ("complexity", 0): 0.1, ("complexity", 1): 0.2, ("complexity", 2): 11.0,
         ("complexity", 3): 10.5}


def fake_run(root: Path, *, repeats: int = 6, seed: int = 0, arms=ARMS, skip=(), task: str = "racecar",
             means=MEANS, attempts: int = 2, cn_growth: float = 0.2, extra=None) -> Path:
    """A run folder in the pipeline's exact schema with known fitness values (no simulator needed)."""
    rng = np.random.default_rng(seed)
    base = layered_network(5, [2], 2)
    for arm in arms:
        for repeat in range(repeats):
            for step in range(arm["steps"] + 1):
                if (arm["name"], repeat, step) in skip:
                    continue
                key = {"arm": arm["name"], "step": step, "repeat": repeat}
                net = base.with_parameters(rng.normal(0, 1.5, len(base.parameters()))).to_json(indent=None)
                fit = float(means[(arm["name"], step)] + rng.normal(0, 1.0 if means[(arm["name"], step)] > 1 else 0.05))
                row = {**key, "label": arm["label"], "kind": arm["kind"], "strategy": arm["strategy"], "seed": "0:0",
                       "final_fitness": fit, "final_fitness_sd": 0.1, "training_best_fitness": fit + 0.1,
                       "sections": 10.0, "laps": 0.0, "time": 120.0, "reason": "timeout", "neurons": 7 + step,
                       "hidden": step, "connections": 10 + 2 * step, "complexity": 2.0 * (1 + cn_growth * step),
                       "evaluations": 100, "generations": 4, "wall_seconds": 0.1, "network_json": net,
                       "extra_json": json.dumps((extra or {}).get((arm["name"], repeat), {})), "config_hash": "x"}
                gens = [{**key, "generation": g, "lineage_generation": step * 4 + g, "best": fit * (g + 1) / 4,
                         "mean": fit * g / 8, "sd": 0.1, "evaluations": 25 * (g + 1)} for g in range(4)]
                name = part_name(arm["name"], repeat, step)
                write_table(pa.Table.from_pylist(gens, schema=TABLES["generations"]), root / "generations" / name)
                if step > 0:
                    grow = [{**key, "strategy": arm["strategy"], "accepted": True, "complexity_before": 2.0,
                             "complexity_after": 2.4, "increase_pct": 20.0, "attempts": attempts,
                             "operators": json.dumps([{"op": "split_connection"}]), "record_json": "{}"}]
                    write_table(pa.Table.from_pylist(grow, schema=TABLES["growth"]), root / "growth" / name)
                write_table(pa.Table.from_pylist([row], schema=TABLES["stages"]), root / "stages" / name)
    manifest = {"pipeline": "fake", "preset": "test", "config_hash": "x", "root_seed": seed, "started": "t0",
                "finished": "t1", "config": {"task": task, "trainer": "ga", "repeats": repeats,
                                             "trainer_settings": {"population": 4, "generations": 3},
                                             "arms": [dict(a, paper_label=None) for a in arms]}}
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


# ----------------------------------------------------------------- Table 1
def test_paper_rows_follow_each_arms_paper_label(tmp_path):
    fake_run(tmp_path, repeats=3)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    labels = {"start": "Nope", "benchmark1": "Benchmark Network 1", "random": "Randomised Evolution",
              "complexity": None}
    for arm in manifest["config"]["arms"]:
        arm["paper_label"] = labels[arm["name"]]
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    t1 = table1(load_run(tmp_path)).set_index(["arm", "step"])
    assert np.isnan(t1.loc[("start", 0), "paper_mean"])  # a label the paper's table does not have
    assert t1.loc[("benchmark1", 0), "paper_mean"] == 10.45
    assert t1.loc[("random", 2), "paper_mean"] == 8.26 and np.isnan(t1.loc[("random", 0), "paper_mean"])
    assert t1["paper_mean"][t1.index.get_level_values("arm") == "complexity"].isna().all()  # no label, no row


def test_table1_equals_a_direct_pandas_computation(tmp_path):
    run = load_run(fake_run(tmp_path))
    t1 = table1(run)
    raw = pd.read_parquet(tmp_path / "stages")
    expected = raw.groupby(["arm", "step"])["final_fitness"].agg(["count", "min", "mean", "max", "std"])
    assert len(t1) == len(expected) == 10
    for r in t1.itertuples():
        e = expected.loc[(r.arm, r.step)]
        assert r.n == e["count"]
        np.testing.assert_allclose([r.min, r.mean, r.max, r.sd], [e["min"], e["mean"], e["max"], e["std"]])
    # the paper's values sit beside ours where the paper has that row, and only there
    paper = paper_table1().set_index(["arm", "step"])
    row = t1[(t1.arm == "complexity") & (t1.step == 2)].iloc[0]
    assert (row.paper_min, row.paper_mean, row.paper_max, row.paper_sd) == tuple(paper.loc[("complexity", 2)][
        ["min", "mean", "max", "sd"]])
    assert t1[(t1.arm == "random") & (t1.step == 0)].paper_mean.isna().all()
    assert list(t1.arm.drop_duplicates()) == ["start", "benchmark1", "random", "complexity"]  # manifest order


def test_paper_table1_transcription():
    paper = paper_table1()
    assert len(paper) == 9 and set(paper.arm) == {"start", "benchmark1", "benchmark2", "random", "complexity"}
    row = paper.set_index(["arm", "step"]).loc[("complexity", 2)]
    assert (row["min"], row["mean"], row["max"], row["sd"]) == (9.02, 11.23, 12.79, 1.41)
    assert (paper["min"] <= paper["mean"]).all() and (paper["mean"] <= paper["max"]).all()


# --------------------------------------------------------------- statistics
@pytest.mark.parametrize("equal_var", [False, True])
def test_ttests_match_scipy(equal_var):
    rng = np.random.default_rng(1)
    a, b = rng.normal(11, 1.4, 15), rng.normal(8.3, 2.5, 12)
    c = compare(a, b, family="steps", a_key=("complexity", 2), b_key=("random", 2), a_label="C", b_label="R")
    test = c.student if equal_var else c.welch
    ref = sps.ttest_ind(a, b, equal_var=equal_var)
    assert test.t == pytest.approx(ref.statistic, rel=1e-10)
    assert test.p == pytest.approx(ref.pvalue, rel=1e-9)
    ci = ref.confidence_interval(0.95)
    assert (test.ci_low, test.ci_high) == (pytest.approx(ci.low, rel=1e-9), pytest.approx(ci.high, rel=1e-9))
    assert c.diff == pytest.approx(a.mean() - b.mean())
    assert c.pct_of_b == pytest.approx(100 * (a.mean() - b.mean()) / b.mean())
    pooled = math.sqrt(((14) * a.var(ddof=1) + 11 * b.var(ddof=1)) / 25)
    assert c.cohen_d == pytest.approx((a.mean() - b.mean()) / pooled)
    assert c.mann_whitney_p == pytest.approx(sps.mannwhitneyu(a, b, alternative="two-sided").pvalue, rel=1e-12)


def test_equal_means_are_worded_as_equal():
    from ncframe.report.stats import significance_sentence
    c = compare(np.array([1.0, 2.0, 3.0]), np.array([3.0, 1.0, 2.0]), family="steps", a_key=("a", 1),
                b_key=("b", 1), a_label="A", b_label="B")
    text = significance_sentence(c)
    assert text.startswith("A has the same mean final fitness as B (95 % CI of the difference")
    assert "equal than" not in text and "not significant" in text


def test_a_negative_fitness_gets_no_percentage_that_reads_backwards():
    from ncframe.report.stats import significance_sentence
    c = compare(np.array([-1.0, -1.1, -0.9]), np.array([-1.5, -1.4, -1.6]), family="steps", a_key=("a", 1),
                b_key=("b", 1), a_label="A", b_label="B")
    assert math.isnan(c.pct_of_b) and math.isnan(c.pct_of_a)
    text = significance_sentence(c)
    assert text.startswith("A has a mean final fitness 0.5 higher than B (95 % CI") and "%  of" not in text


def test_holm_is_the_step_down_adjustment():
    rng = np.random.default_rng(2)
    comps = [compare(rng.normal(m, 1, 8), rng.normal(0, 1, 8), family="steps", a_key=("a", i), b_key=("b", i),
                     a_label="a", b_label="b") for i, m in enumerate((0.2, 1.5, 0.8))]
    holm(comps)
    p = np.array([c.welch.p for c in comps])
    order = np.argsort(p)
    expected = np.empty(3)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (3 - rank) * p[i]))
        expected[i] = running
    np.testing.assert_allclose([c.welch.p_holm for c in comps], expected)


def test_power_analysis_gives_the_smallest_sufficient_repeats():
    def power(d, n):  # two-sided two-sample t-test, noncentral t, computed directly
        df = 2 * n - 2
        crit = sps.t.ppf(0.975, df)
        nc = d * math.sqrt(n / 2)
        return sps.nct.sf(crit, df, nc) + np.nan_to_num(sps.nct.cdf(-crit, df, nc))  # scipy: NaN for some nc

    for d in (0.5, 1.0, 1.47):
        n = repeats_for_power(d)
        assert power(d, n) >= 0.8 > power(d, n - 1)
    assert repeats_for_power(0.0) is None
    # large effects: statsmodels' solver returns NaN here; the answer is the minimum design
    assert repeats_for_power(8.4) == 2 and repeats_for_power(3.0) == 4  # statsmodels: 3.07 -> 4
    from ncframe.report.stats import power_of

    assert power_of(8.4, 2, 2) == pytest.approx(power(8.4, 2)) and power_of(8.4, 2, 2) > 0.9
    assert power_of(0.5, 15, 15) == pytest.approx(power(0.5, 15))


# ---------------------------------------------------------------- bad input
def test_fewer_than_two_repeats_says_so_in_words(tmp_path):
    fake_run(tmp_path, repeats=1)
    path = write_report(tmp_path, figures=False, routes=False)
    text = path.read_text()
    assert "no t-test" in text and "at least two per group" in text
    data = json.loads((tmp_path / "report.json").read_text())
    assert all(c["welch"] is None and c["skipped"] for c in data["tests"]["steps"])
    assert "fewer than two repeats" in text


def test_corrupted_part_is_named_skipped_and_reported(tmp_path):
    fake_run(tmp_path, repeats=4)
    bad = tmp_path / "stages" / part_name("random", 2, 3)
    bad.write_bytes(b"PAR1 this is not parquet")
    run = load_run(tmp_path)
    assert [p for p, _ in run.corrupted] == ["stages/random-r002-s3.parquet"]
    assert ("random", 2, 3) in run.missing_stages
    text = write_report(tmp_path, figures=False, routes=False).read_text()
    assert "corrupted part file `stages/random-r002-s3.parquet` was skipped" in text
    t1 = pd.read_csv(tmp_path / "table1.csv")
    assert int(t1[(t1.arm == "random") & (t1.step == 3)].n.iloc[0]) == 3


def test_doubled_rows_are_skipped_and_missing_generation_rows_said(tmp_path):
    """A part that reads but is not one stage's rows (doubled by a copy) is skipped like a damaged one, and a
    stage whose generation rows are gone is named: the figures would otherwise fail or be silently short."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fake_run(tmp_path, repeats=4)
    doubled = tmp_path / "stages" / part_name("random", 2, 3)
    table = pq.read_table(doubled)
    pq.write_table(pa.concat_tables([table, table]), doubled)
    (tmp_path / "generations" / part_name("random", 1, 2)).unlink()
    run = load_run(tmp_path)
    assert run.corrupted == [("stages/random-r002-s3.parquet", "2 rows where a stage has one")]
    text = write_report(tmp_path, routes=False).read_text()  # the figures too: they needed unique rows
    assert "corrupted part file `stages/random-r002-s3.parquet` was skipped" in text
    assert "1 stage(s) lack generation rows (random r1 s2)" in text


def test_a_stage_of_another_config_is_refused_not_mixed_in(tmp_path):
    fake_run(tmp_path, repeats=3)
    part = tmp_path / "stages" / part_name("random", 1, 2)
    table = pq.read_table(part)
    pq.write_table(table.set_column(table.schema.get_field_index("config_hash"), "config_hash",
                                    pa.array(["another"] * len(table))), part)
    with pytest.raises(ReportError, match=r"stage\(s\) random r1 s2 were made by another config .* mix two experiments"):
        load_run(tmp_path)
    assert not (tmp_path / "report.md").exists()


def test_table1_is_also_written_as_latex_with_labels_escaped(tmp_path):
    from ncframe.report.tables import latex_escape, to_latex

    fake_run(tmp_path, repeats=3)
    write_report(tmp_path, figures=False, routes=False)
    t1 = pd.read_csv(tmp_path / "table1.csv")
    tex = (tmp_path / "table1.tex").read_text()
    rows = [line for line in tex.splitlines() if line.endswith(r"\\") and " & " in line][2:]  # after the header
    assert len(rows) == len(t1) and tex.count(r"\begin{tabular}") == tex.count(r"\end{tabular}") == 1
    first = t1.iloc[0]
    assert rows[0].split(" & ")[:4] == [latex_escape(first.label), str(first.n), f"{first['min']:.2f}",
                                        f"{first['mean']:.2f}"]
    small = t1.iloc[:1].assign(sd=0.0029, min=0.0, paper_mean=float("nan"))
    assert to_latex(small).splitlines()[-3].split(" & ")[2:6] == ["0.00", f"{first['mean']:.2f}",
                                                                  f"{first['max']:.2f}", "0.0029 \\\\"]
    assert latex_escape("50% & a_b #1 {x} $y$ ~^\\") == (r"50\% \& a\_b \#1 \{x\} \$y\$ \textasciitilde{}"
                                                      r"\textasciicircum{}\textbackslash{}")


def test_partial_run_reports_what_is_there_and_what_is_missing(tmp_path):
    arms = ARMS + [{"name": "neat", "label": "NEAT", "kind": "evolver", "steps": 0, "strategy": "neat"}]
    fake_run(tmp_path, repeats=3, arms=ARMS, skip={("complexity", 1, 3), ("complexity", 2, 3)})
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["config"]["arms"] = [dict(a, paper_label=None) for a in arms]
    manifest["finished"] = None
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    text = write_report(tmp_path, figures=False, routes=False).read_text()
    assert "arm `neat` (NEAT) has no finished stage" in text
    assert "arm `complexity`: 2 stage(s) not finished (r1s3, r2s3)" in text
    assert "has not finished" in text and "partial dataset" in text
    assert "Complexification step 3 has 1 repeat" in text  # one lineage reached step 3: no test, said in words


def test_an_evolvers_budget_what_it_spent_and_why_it_stopped_are_stated(tmp_path):
    """An evolver that stops when solved (NEAT on a task with a `solved` detail) may spend a fraction of an
    "equal" budget: the protocol says how much, and why each repeat stopped."""
    neat = {"name": "neat", "label": "NEAT", "kind": "evolver", "steps": 0, "strategy": "neat", "evaluations": 120}
    stops = {("neat", 0): {"stop_reason": "solved"}, ("neat", 1): {"stop_reason": "max_evaluations"},
             ("neat", 2): {"stop_reason": "max_evaluations"}}
    fake_run(tmp_path, repeats=3, arms=ARMS + [neat], means={**MEANS, ("neat", 0): 5.0}, extra=stops)
    text = write_report(tmp_path, figures=False, routes=False).read_text()
    assert ("arm `neat` (NEAT): a budget of 120 episodes per repeat; spent 100 on average (100-100, final episodes "
            "included); stopped: 2 of 3 repeats by max evaluations, 1 of 3 repeats by solved") in text


def test_empty_folder_is_a_clear_error(tmp_path):
    with pytest.raises(ReportError, match="no results"):
        load_run(tmp_path)
    result = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert result.exit_code != 0 and "no results" in result.output and "ncframe pipeline" in result.output
    assert not (tmp_path / "report.md").exists()


# ------------------------------------------------------------------ outputs
def test_report_words_and_json(tmp_path):
    fake_run(tmp_path, repeats=8, seed=3)
    result = CliRunner().invoke(main, ["report", str(tmp_path), "--json", "--no-figures", "--no-routes"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    steps = {c["a"][1]: c for c in data["tests"]["steps"]}
    assert set(steps) == {1, 2, 3}
    raw = pd.read_parquet(tmp_path / "stages")
    a = raw[(raw.arm == "complexity") & (raw.step == 2)].final_fitness
    b = raw[(raw.arm == "random") & (raw.step == 2)].final_fitness
    assert steps[2]["welch"]["p"] == pytest.approx(sps.ttest_ind(a, b, equal_var=False).pvalue)
    assert steps[2]["paper"]["student_p"] < 0.05 < steps[3]["paper"]["student_p"]
    # Our design's power for the paper's own step-2 difference (11.23 - 8.26), in our pooled sd:
    from ncframe.report.stats import power_of
    pooled = math.sqrt((a.var(ddof=1) * (a.size - 1) + b.var(ddof=1) * (b.size - 1)) / (a.size + b.size - 2))
    assert steps[2]["power_for_paper_difference"] == pytest.approx(power_of((11.23 - 8.26) / pooled, a.size, b.size))
    # Each growth step against the lineage's step before, paired by repeat (scipy as the reference):
    within = {(c["a"][0], c["a"][1]): c for c in data["tests"]["within"]}
    assert set(within) == {(arm, k) for arm in ("random", "complexity") for k in (1, 2, 3)}
    for (arm, k), c in within.items():
        now = raw[(raw.arm == arm) & (raw.step == k)].set_index("repeat").final_fitness.sort_index()
        before = raw[(raw.arm == arm) & (raw.step == k - 1)].set_index("repeat").final_fitness.sort_index()
        assert c["paired"]["p"] == pytest.approx(sps.ttest_rel(now, before).pvalue)
        assert c["wilcoxon_p"] == pytest.approx(sps.wilcoxon(now, before).pvalue)
        assert c["n_pairs"] == 8 and c["b"] == [arm, k - 1]
        assert c["welch"] is None and c["mann_whitney_p"] is None  # one lineage's stages: paired statistics only
    holm_adjusted = sorted(c["paired"]["p_holm"] for c in within.values())
    assert holm_adjusted[0] == pytest.approx(min(1.0, 6 * min(c["paired"]["p"] for c in within.values())))
    assert data["table1"][0]["arm"] == "start" and data["files"]["md"].endswith("report.md")
    text = (tmp_path / "report.md").read_text()
    assert text.startswith("# Report: fake (test)")
    assert text.index("Table 1") < text.index("t-tests")
    for c in data["tests"]["steps"]:
        word = "is significant at 5 %" if c["welch"]["p"] < 0.05 and c["student"]["p"] < 0.05 else "not significant"
        assert f"{c['a_label']} has a mean final fitness" in text
        assert word in text


def test_a_shape_check_significant_only_before_the_holm_correction_says_so(tmp_path):
    """The tests section corrects each family for multiple tests; a shape check backed by a test must not say
    plainly "holds" (or "ours is significant") on a p the correction takes above 5 %."""
    def check(name: str, means: dict, claim: str) -> dict:
        fake_run(tmp_path / name, means={**MEANS, **means})
        result = CliRunner().invoke(main, ["report", str(tmp_path / name), "--no-figures", "--no-routes", "--json"])
        assert result.exit_code == 0, result.output
        return next(c for c in json.loads(result.output)["shape_checks"] if claim in c["claim"])

    step2 = check("step2", {("complexity", 2): 8.6, ("complexity", 3): 9.3}, "beats randomised evolution at step 2")
    assert "Welch p 0.0314, Holm 0.0943" in step2["ours"]  # significant before the correction, not after
    assert step2["verdict"] == "holds in direction only, significant before the Holm correction but not after"
    step3 = check("step3", {("complexity", 3): 9.2}, "step 3 is slightly below step 2")
    assert "paired p 0.0328, Holm 0.0656" in step3["ours"]
    assert step3["verdict"] == "holds, but ours is significant before the Holm correction (not after)"
    step3 = check("step3-holm", {("complexity", 3): 9.0}, "step 3 is slightly below step 2")
    assert "paired p 0.0209, Holm 0.0423" in step3["ours"] and step3["verdict"] == "holds, but ours is significant"


def test_an_inert_complexity_criterion_and_a_direction_only_result_are_said(tmp_path):
    """Every complexification step kept at its first draw: the two growth arms ran one process, and a step-2 mean
    above random's that is not significant holds 'in direction only', never plainly."""
    close = {**MEANS, ("complexity", 2): 8.3}  # above random's 8.0, well within the noise of 6 repeats
    fake_run(tmp_path / "inert", means=close, attempts=1, cn_growth=1.0)  # C_N +100/200/300 %: the paper's x4-6
    fake_run(tmp_path / "bound", attempts=2)
    texts = {}
    for name in ("inert", "bound"):
        result = CliRunner().invoke(main, ["report", str(tmp_path / name), "--no-figures", "--no-routes", "--json"])
        assert result.exit_code == 0, result.output
        texts[name] = ((tmp_path / name / "report.md").read_text(), json.loads(result.output))
    md, data = texts["inert"]
    assert "**The complexity criterion never rejected a growth step in this run**: all 18 steps" in md
    assert data["criterion_never_bound"] is True
    assert "Our increases are at least 4.2 times the paper's at 3 of the steps it reports" in md
    step2 = next(c for c in data["shape_checks"] if "beats randomised evolution at step 2" in c["claim"])
    assert step2["holds"] and step2["verdict"] == "holds in direction only, not significant"
    assert "Welch p" in step2["ours"] and "ran one process" in step2["ours"]
    md, data = texts["bound"]
    assert "never rejected" not in md and data["criterion_never_bound"] is False
    assert "times the paper's" not in md  # +20/40/60 % against the paper's 15/38/71 %
    step2 = next(c for c in data["shape_checks"] if "beats randomised evolution at step 2" in c["claim"])
    assert step2["verdict"] == "holds"  # 11 against 8 with sd 1: significant
    start = next(c for c in data["shape_checks"] if "cannot learn" in c["claim"])
    assert start["holds"]  # the fake start stays near 0.1
    far = next(c for c in data["shape_checks"] if "far worse than benchmark network 1" in c["claim"])
    assert far["verdict"] == "holds" and "; ratio 0.0" in far["ours"]  # about 0.1 / 10
    assert "## Protocol and versions" in md and "Episodes spent per repeat, mean:" in md
    assert "## Each growth step against the step before (paired by lineage, two-sided)" in md
    assert "From step 1 to step 2 of randomised evolution, final fitness rises by" in md
    tests_csv = pd.read_csv(tmp_path / "bound" / "tests.csv")
    assert (tests_csv["family"] == "within").sum() == 6 and tests_csv["wilcoxon_p"].notna().sum() == 6


def test_a_far_below_check_at_its_threshold_says_it_holds_only_just(tmp_path):
    """"Far below" is "under half": a ratio a hair under 0.5 holds, but the verdict says how narrowly."""
    from ncframe.report import load_run
    from ncframe.report.build import _shape_checks
    from ncframe.report.tables import table1

    run = load_run(fake_run(tmp_path))
    t1 = table1(run)
    bench = float(t1.loc[(t1["arm"] == "benchmark1") & (t1["step"] == 0), "mean"].iloc[0])
    for ratio, verdict in ((0.4998, "holds, only just (ratio 0.4998 against the threshold 0.5)"),
                           (0.5100, "does not hold, only just (ratio 0.5100 against the threshold 0.5)"),
                           (0.3, "holds")):
        t1.loc[(t1["arm"] == "start") & (t1["step"] == 0), "mean"] = ratio * bench
        far = next(c for c in _shape_checks(run, t1, None) if "far worse" in c["claim"])
        assert far["verdict"] == verdict and f"ratio {ratio:.3g}" in far["ours"]


def test_the_criterion_note_reads_the_arms_settings_and_either_order(tmp_path):
    from ncframe.report.build import _criterion_never_bound

    fake_run(tmp_path, attempts=1)
    run = load_run(tmp_path)
    assert _criterion_never_bound(run, "complexity", "random") and _criterion_never_bound(run, "random", "complexity")
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    for arm in manifest["config"]["arms"]:  # greedy mode records one attempt per step too: C_N chose every addition
        if arm["name"] == "complexity":
            arm["strategy_settings"] = {"mode": "greedy"}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert _criterion_never_bound(load_run(tmp_path), "complexity", "random") is None
    manifest["resolved_settings"] = {"strategies": {"random": {"weight_sd": 0.1}}}  # complexity's mode unknown
    (tmp_path / "manifest.json").write_text(json.dumps(manifest | {"config": {**manifest["config"], "arms": [
        {k: v for k, v in a.items() if k != "strategy_settings"} for a in manifest["config"]["arms"]]}}))
    assert _criterion_never_bound(load_run(tmp_path), "complexity", "random") is None  # cannot tell: not said


def test_changes_equal_up_to_rounding_get_no_paired_test():
    from ncframe.report.stats import add_paired, compare

    a = pd.Series([16.6 / 120, 16.2 / 120, 15.0 / 120])  # fitness is quantised: sections / 120 s
    b = pd.Series([14.6 / 120, 14.2 / 120, 13.0 / 120])  # every lineage lost exactly 2 sections
    assert float(np.std(a - b)) > 0  # the last bits differ, which a t statistic would blow up
    c = compare(a.to_numpy(), b.to_numpy(), family="within", a_key=("x", 1), b_key=("x", 0), a_label="X step 1",
                b_label="X step 0")
    add_paired(c, a, b, "x")
    assert c.paired is None and c.n_pairs == 3
    # the paired test is a within row's only test: why it was not made is in tests.csv's columns too
    assert (c.skip_reason, c.paired_skip_reason) == ("no_spread", "no_spread")
    assert c.skipped == "no paired test: every pair differs by the same amount, so there is no spread to test"


def test_two_arms_equal_repeat_by_repeat_say_why_they_have_no_paired_test():
    from ncframe.report.stats import add_paired, compare, frame, significance_sentence

    a, b = pd.Series([0.5, 0.7, 0.9]), pd.Series([0.5, 0.7, 0.9])  # both lineages of each repeat ended alike
    c = compare(a.to_numpy(), b.to_numpy(), family="steps", a_key=("complexity", 2), b_key=("random", 2),
                a_label="Complexification step 2", b_label="Randomised evolution step 2")
    add_paired(c, a, b, "start")
    assert c.paired is None and c.skip_reason is None and c.paired_skip_reason == "no_spread"
    assert ("no paired test by repeat (both lineages of a repeat grow start's trained network): every pair "
            "differs by the same amount") in significance_sentence(c)
    assert frame([c])["paired_skip_reason"].tolist() == ["no_spread"]


def test_rounding_noise_is_no_change_and_rank_tests_say_when_they_cannot_reach_5_percent():
    from ncframe.report.stats import TTest, add_paired, compare, paired_mean, significance_sentence, within_sentence

    assert paired_mean(TTest(0.1, 1.0, 0.9, -0.05 - 6.9e-18, 0.05 - 6.9e-18)) == 0.0
    assert paired_mean(TTest(2.0, 1.0, 0.1, 0.1, 0.3)) == pytest.approx(0.2)
    a, b = pd.Series([1.0, 1.2]), pd.Series([1.1, 1.1])
    c = compare(a.to_numpy(), b.to_numpy(), family="within", a_key=("x", 1), b_key=("x", 0), a_label="X step 1",
                b_label="X step 0", two_sample=False)
    add_paired(c, a, b, "x")
    c.wilcoxon_p = 1.0
    text = within_sentence(c)
    assert "final fitness is unchanged on average over 2 lineages" in text, text
    assert "Wilcoxon signed-rank p = 1 (with these repeats it cannot go below 0.5)" in text
    two = compare(np.array([5.0, 5.1]), np.array([1.0, 1.2]), family="steps", a_key=("c", 2), b_key=("r", 2),
                  a_label="C step 2", b_label="R step 2")
    assert "by ranks (Mann-Whitney), p = 0.333 (with these repeats it cannot go below 0.333)" in \
        significance_sentence(two)
    many = compare(np.arange(6.0), np.arange(6.0) + 10, family="steps", a_key=("c", 2), b_key=("r", 2),
                   a_label="C step 2", b_label="R step 2")
    assert "cannot go below" not in significance_sentence(many)  # 2 / C(12, 6) = 0.0022: 5 % is reachable


def test_one_repeat_says_no_test_for_a_claim_the_paper_tested(tmp_path):
    fake_run(tmp_path, repeats=1, attempts=1)
    result = CliRunner().invoke(main, ["report", str(tmp_path), "--no-figures", "--no-routes", "--json"])
    assert result.exit_code == 0, result.output
    step2 = next(c for c in json.loads(result.output)["shape_checks"] if "at step 2" in c["claim"])
    assert step2["verdict"] == "holds in direction only (no test: too few repeats or no spread)"


def test_the_drop_after_a_growth_step_averages_a_window_of_generations():
    from types import SimpleNamespace

    from ncframe.report.figures import _drops

    rows = [{"step": step, "generation": g, "repeat": r, "best": 10.0 * step + (g == 0) * 5.0 + r}
            for step in (0, 1) for g in range(40) for r in range(2)]  # generation 0 of each step: a lucky spike
    (drop,) = _drops(SimpleNamespace(name="a", label="A", steps=1), pd.DataFrame(rows))
    assert drop["window"] == 4  # a tenth of 40 generations
    assert drop["before"] == pytest.approx(0.5)  # the last 4 generations of step 0: 0 + mean repeat 0.5
    assert drop["after"] == pytest.approx(10.5 + 5.0 / 4)  # the first 4 of step 1, one of them the spike


def test_xor_pipeline_report_with_figures_and_html(tmp_path):
    from ncframe.executors import LocalExecutor
    from ncframe.pipeline import load_pipeline, run_pipeline

    layered_network(3, [], 1).save(tmp_path / "start.json")
    layered_network(3, [3], 1).save(tmp_path / "b1.json")
    (tmp_path / "p.toml").write_text("""
[pipeline]
name = "xorreport"
task = "xor"
repeats = 3
seed = 5
[trainer]
population = 6
generations = 3
final_episodes = 2
[[arms]]
name = "benchmark1"
topology = "b1.json"
[[arms]]
name = "random"
topology = "start.json"
strategy = "random"
steps = 2
[[arms]]
name = "complexity"
topology = "start.json"
strategy = "complexity"
steps = 2
""")
    out = tmp_path / "run"
    run_pipeline(load_pipeline(str(tmp_path / "p.toml")), out, LocalExecutor(workers=1))
    html_path = write_report(out, format="html")
    assert html_path.name == "report.html" and (out / "report.md").is_file()
    pngs = sorted((out / "figures").glob("*.png"))
    assert {"fig7_learning_curves.png", "fig6_networks.png"} <= {p.name for p in pngs}
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    html = html_path.read_text()
    assert html.count('src="data:image/png;base64,') == len(pngs)
    assert 'src="figures/' not in html and "<table>" in html
    md = (out / "report.md").read_text()
    assert "](figures/fig7_learning_curves.png)" in md
    assert "routes need the racecar simulator" in md  # xor has no track: said, not crashed
    assert "no paper cells are filled in" in md and "sections + 32 x laps" not in md  # the paper is the racecar's
    assert "the paper's **6.89**" not in md and "The shape of the paper's result" not in md
    t1 = pd.read_csv(out / "table1.csv")
    assert t1["paper_mean"].isna().all() and "paper" not in (out / "table1.tex").read_text().split("\\midrule")[0]
    assert "paper Student p" not in md and "The paper used 15 repeats" not in md and "(the paper: 15)" not in md
    assert "made by ncframe commit" in md and "in 1 session" in md  # which code and machine made it
    assert "steps 1-2" in md and "steps 1-3" not in md and "Route recordings:" not in md  # 2 steps, no track
    assert "- trainer `ga`: bound 10.0, crossover 0.8," in md and "- software: Python " in md  # protocol, resolved
    assert "- final fitness (Table 1 and every test): each trained network re-evaluated on fresh episodes" in md
    # Every file the report wrote is one the run folder counts as a report file (--fresh and rewrites remove them).
    from ncframe.pipeline.dataset import REPORT_FILES, REPORT_FOLDERS, TABLES
    written = {p.name for p in out.iterdir() if p.is_file() and p.name != "manifest.json" and not p.name.startswith(".")}
    assert written == set(REPORT_FILES), written ^ set(REPORT_FILES)
    for folder in (p for p in out.iterdir() if p.is_dir() and p.name not in TABLES):
        assert folder.name in REPORT_FOLDERS, folder
        assert all(any(f.match(p) for p in REPORT_FOLDERS[folder.name]) for f in folder.iterdir()), folder


def test_report_compare_names_the_growth_arms_tested_step_by_step(tmp_path):
    """Arms not named complexity / random are compared when the pipeline (or ncframe report) says which."""
    from ncframe.errors import ConfigError
    from ncframe.executors import LocalExecutor
    from ncframe.pipeline import load_pipeline, run_pipeline

    layered_network(3, [], 1).save(tmp_path / "start.json")
    text = """
[pipeline]
name = "mine"
task = "xor"
repeats = 2
seed = 5
[trainer]
population = 4
generations = 2
final_episodes = 1
[report]
compare = {compare}
[[arms]]
name = "fixed"
topology = "start.json"
[[arms]]
name = "mine"
topology = "start.json"
strategy = "complexity"
steps = 1
[[arms]]
name = "base"
topology = "start.json"
strategy = "random"
steps = 1
"""
    path = tmp_path / "p.toml"
    for bad, message in (('["mine", "fixed"]', "'fixed' is not a growth arm of this pipeline; growth arms: mine, base"),
                         ('["mine"]', "report.compare must be two different arm names")):
        path.write_text(text.format(compare=bad))
        with pytest.raises(ConfigError, match=re.escape(message)):
            load_pipeline(str(path))
    path.write_text(text.format(compare='["mine", "base"]'))
    config = load_pipeline(str(path))
    assert config.compare == ("mine", "base")
    assert load_pipeline(str(path), arms=["fixed", "mine"]).compare is None  # --arms left the baseline out
    path.write_text(text.replace("[report]\ncompare = {compare}\n", ""))
    assert load_pipeline(str(path)).config_hash == config.config_hash  # what the report compares is not a result
    out = tmp_path / "run"
    run_pipeline(config, out, LocalExecutor(workers=1))
    md = write_report(out, routes=False, figures=False).read_text()  # as ncframe pipeline does when a run ends
    assert "## mine against base (two-sided two-sample t-tests" in md and "| mine step 1 vs base step 1 |" in md
    assert "## The other arms against the best growth step" in md  # no NEAT or benchmark networks here
    assert "trainer `ga` (final_episodes 1, generations 2, population 4)" in md  # whatever the trainer's keys
    result = CliRunner().invoke(main, ["report", str(out), "--compare", "base:mine", "--no-routes", "--no-figures"])
    assert result.exit_code == 0, result.output
    assert "| base step 1 vs mine step 1 |" in (out / "report.md").read_text()
    wrong = CliRunner().invoke(main, ["report", str(out), "--compare", "base:fixed"])
    assert wrong.exit_code == 1 and "its growth arms: mine, base" in wrong.output


# ---------------------------------------------------------- racecar routes
def test_overshoot_of_a_known_route():
    from ncframe.racecar import TRACK
    from ncframe.report.overshoot import overshoot

    s = np.arange(1.0, TRACK.length + 5.0, 0.1)
    centre = np.array([TRACK.point_at(v)[0] for v in s])
    section = np.floor(s / TRACK.section_length).astype(int) % TRACK.n_sections

    def route(after_turn: int, lo: float, hi: float, shift: float) -> dict:
        """The centreline, shifted ``shift`` units to the left of travel (+ = infield) between lo and hi units
        past corner ``after_turn`` (1: the straight after it runs up, along +y: left of travel is -x)."""
        pts = centre.copy()
        cs = TRACK.corner_s[after_turn - 1]
        pts[(s > cs + lo) & (s < cs + hi), 0] -= shift
        return {"x": pts[:, 0], "y": pts[:, 1], "section": section}

    def by_turn(traj: dict) -> dict:
        return {(t["lap"], t["turn"]): t for t in overshoot(traj, TRACK)["turns"]}

    # swinging 0.8 units wide (outside) early on the straight after turn 1, then back on the centreline
    wide = by_turn(route(1, 2.0, 5.0, -0.8))
    assert wide[(1, 1)]["overshoot"] == pytest.approx(0.8) and wide[(1, 1)]["peak_lateral"] == pytest.approx(-0.8)
    assert wide[(1, 1)]["settled"] == pytest.approx(0.0) and not wide[(1, 1)]["off_track"]
    assert all(wide[(1, k)]["overshoot"] < 1e-9 for k in (2, 3, 4))
    # cutting the corner on the infield side is not overshoot
    assert by_turn(route(1, 2.0, 5.0, +0.8))[(1, 1)]["overshoot"] < 1e-9
    # a steady line 0.5 outside the centreline over the whole straight is the settled line, not overshoot
    steady = by_turn(route(1, 0.0, 11.0, -0.5))[(1, 1)]
    assert steady["settled"] == pytest.approx(-0.5) and steady["overshoot"] < 1e-9
    # swinging off the track: clipped at the edge (2 units from the centreline) and flagged
    off = by_turn(route(1, 2.0, 5.0, -6.0))[(1, 1)]
    assert off["overshoot"] == pytest.approx(TRACK.width / 2) and off["off_track"]
    assert off["excursion"] == pytest.approx(6.0 - TRACK.width / 2)  # how far beyond the edge: not clipped
    assert wide[(1, 1)]["excursion"] == 0.0
    # a loop outside the corner itself (running on 6 units along the straight before it, +x, and back) is no
    # overshoot on the straight after it, but it is an excursion 4 units beyond the outer edge at that turn
    cs = TRACK.corner_s[0]
    at = int(np.searchsorted(s, cs))
    corner = TRACK.point_at(cs)[0]
    out_and_back = np.concatenate([np.arange(0.1, 6.0, 0.1), np.arange(6.0, 0.0, -0.1)])
    loop = corner + np.column_stack([out_and_back, np.zeros_like(out_and_back)])
    pts = np.concatenate([centre[:at], loop, centre[at:]])
    looped = {"x": pts[:, 0], "y": pts[:, 1],
              "section": np.concatenate([section[:at], np.full(len(loop), section[at - 1]), section[at:]])}
    turn = overshoot(looped, TRACK)
    assert turn["turns"][0]["overshoot"] < 1e-9 and turn["turns"][0]["excursion"] == pytest.approx(4.0)
    assert turn["off_track"] == 1 and turn["max_excursion"] == pytest.approx(4.0)
    # a drive that runs straight on past turn 2 (the straight before it runs up, +y) and ends off the track there:
    # it never reached the straight after, so no overshoot, but it left the track at that turn
    cs2 = TRACK.corner_s[1]
    upto = s < cs2
    corner2 = TRACK.point_at(cs2)[0]
    on = corner2 + np.column_stack([np.zeros(60), np.arange(0.1, 6.05, 0.1)])
    pts = np.concatenate([centre[upto], on])
    ended = {"x": pts[:, 0], "y": pts[:, 1], "section": np.concatenate([section[upto], np.full(60, section[upto][-1])])}
    result = overshoot(ended, TRACK)
    second = [t for t in result["turns"] if t["turn"] == 2]
    assert len(second) == 1 and second[0]["overshoot"] is None and second[0]["excursion"] == pytest.approx(4.0, abs=0.1)
    assert (result["n"], result["turns_reached"], result["off_track"]) == (1, 2, 1)
    # a car that never reached turn 2 is not measured after it
    traj = route(1, 2.0, 5.0, -0.8)
    stuck = {k: v[s < TRACK.corner_s[1] - 2] for k, v in traj.items()}
    assert {t["turn"] for t in overshoot(stuck, TRACK)["turns"]} == {1}
    # a fast car, recorded only every 1.7 units (two samples in a straight's second half): its settled line is
    # still where it drove, not the centreline, so a steady line is no overshoot, and a swing is measured from it
    fast = np.arange(0, len(s), 17)
    coarse = {k: v[fast] for k, v in route(1, 0.0, 11.0, -0.5).items()}
    steady_fast = by_turn(coarse)[(1, 1)]
    assert steady_fast["settled"] == pytest.approx(-0.5) and steady_fast["overshoot"] < 1e-9
    assert len(by_turn(coarse)) == len(by_turn(route(1, 0.0, 11.0, -0.5)))  # no turn left unmeasured


def test_the_fig8_fig9_sentence_says_how_far_each_car_left_the_track():
    """The clipped overshoot cannot show a poor car looping outside every corner: the report says it apart."""
    from ncframe.report.figures import _left_track, _off_track

    good = {"overshoot": {"n": 12, "off_track": 0, "max_excursion": 0.0}}
    poor = {"overshoot": {"n": 12, "off_track": 12, "max_excursion": 7.8}}
    text = _off_track(good, poor)
    assert "the good controller left the track at none of its 12 turns" in text
    assert "the poor one at 12 of its 12 turns, at most 7.80 units beyond the edge" in text
    assert _off_track(good, good) == ""
    assert _left_track(poor["overshoot"]) == "12 (7.80)" and _left_track(good["overshoot"]) == "0"


def test_fig8_and_fig9_are_a_pair_whose_drives_both_finish(tmp_path):
    """The paper's good and poor controllers both drive the track, a factor 2 apart in fitness: the pair is
    chosen from the re-driven episodes, not from the stored fitness alone."""
    from ncframe.report.drive import choose, final_stages

    run = load_run(fake_run(tmp_path))
    finals = final_stages(run).sort_values("final_fitness", ascending=False)
    keys = [(str(r.arm), int(r.repeat), int(r.step)) for r in finals.itertuples()]
    drives = {k: {"fitness": 0.05, "reason": "too_slow"} for k in keys}
    drives[keys[1]] = {"fitness": 10.0, "reason": "finished"}  # the best stored fitness, keys[0], did not finish
    below_mean = [k for k, r in zip(keys, finals.itertuples()) if r.final_fitness < finals["final_fitness"].mean()]
    above_mean = [k for k in keys[2:] if k not in below_mean]
    drives[below_mean[0]] = {"fitness": 4.0, "reason": "finished"}
    drives[below_mean[1]] = {"fitness": 9.0, "reason": "finished"}
    drives[above_mean[0]] = {"fitness": 5.1, "reason": "finished"}  # nearer half of 10, but above the mean
    roles = {c.role: (c.arm, c.repeat, c.step) for c in choose(run, drives) if c.role in ("good", "poor")}
    assert roles == {"good": keys[1], "poor": below_mean[0]}
    # no finishing drive (or no drives at all): the stored final fitness decides, as before
    fallback = {c.role: (c.arm, c.repeat, c.step) for c in choose(run) if c.role in ("good", "poor")}
    assert fallback["good"] == keys[0] and fallback["poor"] in below_mean


def _positions(path, entity: str) -> np.ndarray:
    """The time-stamped points of ``entity`` in an .rrd file, in time order."""
    from rerun.chunk import RrdReader

    rows = []
    for c in RrdReader(path).stream().to_chunks():
        if str(c.entity_path) == entity and not c.is_static:
            batch = c.to_record_batch()
            rows += zip(batch.column("time").cast("int64").to_pylist(), batch.column("Points3D:positions").to_pylist())
    return np.array([p[0] for _, p in sorted(rows)])


def test_racecar_routes_are_recorded_and_read_back(tmp_path, monkeypatch):
    from rerun.chunk import RrdReader

    from ncframe.plugins import get_simulator

    try:
        get_simulator("racecar")
    except Exception as exc:  # pragma: no cover - the racecar simulator ships with ncframe
        pytest.fail(f"racecar simulator missing: {exc}")
    arms = [ARMS[1], dict(ARMS[3], steps=1)]
    fake_run(tmp_path, repeats=2, arms=arms, task="racecar")
    (tmp_path / "routes").mkdir()
    (tmp_path / "routes" / "fig8-good.rrd").write_bytes(b"an older report's one-car Fig. 8 recording")
    write_report(tmp_path)
    routes = tmp_path / "routes"
    assert {p.name for p in routes.glob("*.rrd")} == {"learning_curves.rrd", "benchmark1-best.rrd",
                                                      "benchmark1-worst.rrd", "complexity-best.rrd",
                                                      "complexity-worst.rrd", "fig8-fig9.rrd"}
    assert {"fig8_route_good.png", "fig9_route_poor.png"} <= {p.name for p in (tmp_path / "figures").glob("*.png")}
    reader = RrdReader(routes / "complexity-best.rrd")
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    chunks = list(reader.stream().to_chunks())
    entities = {str(c.entity_path) for c in chunks}
    assert {"/track/sections", "/car/route", "/car/position", "/car/speed", "/car/steering"} <= entities
    timed = {str(c.entity_path): c.timeline_names for c in chunks if not c.is_static}
    assert "time" in timed["/car/speed"] and "time" in timed["/car/route"]
    assert all(names == ["time"] for names in timed.values())  # no wall-clock log_time beside the drive's time
    names = [n for c in chunks if "RecordingInfo:name" in c.to_record_batch().schema.names
             for n in c.to_record_batch().column("RecordingInfo:name").to_pylist()]
    # told apart from the other files when several are open in one viewer; here it is also Fig. 9's controller
    assert names == [[f"complexity-best = Fig. 9 ({tmp_path.name})"]]
    times = [t for c in chunks if str(c.entity_path) == "/car/speed" and not c.is_static
             for t in c.to_record_batch().column("time").cast("int64").to_pylist()]
    assert all(t % 40_000_000 == 0 for t in times)  # the 25 Hz control steps, exact to the nanosecond
    speed_rows = sum(c.num_rows for c in chunks if str(c.entity_path) == "/car/speed")
    assert speed_rows > 10
    curves = list(RrdReader(routes / "learning_curves.rrd").stream().to_chunks())
    names = {str(c.entity_path) for c in curves}
    assert {"/curves/benchmark1", "/curves/complexity", "/population/complexity"} <= names
    rows = {str(c.entity_path): c.num_rows for c in curves if not c.is_static}
    assert rows["/curves/complexity"] == 8  # 2 stages x 4 generations, continued across the growth step
    assert all({"generation", "episodes"} <= set(c.timeline_names) for c in curves if not c.is_static)
    colours = {str(c.entity_path): c.to_record_batch().column("SeriesLines:colors").to_pylist()[0]
               for c in curves if c.is_static and "SeriesLines:colors" in c.to_record_batch().schema.names}
    assert colours["/curves/complexity"] == colours["/curves/complexity_plus_sd"] == colours["/population/complexity"]
    assert colours["/curves/complexity"] != colours["/curves/benchmark1"]
    reader = RrdReader(routes / "learning_curves.rrd")
    queries = [q for c in reader.stream(store=reader.blueprints()[0]).to_chunks()
               if "ViewContents:query" in c.to_record_batch().schema.names
               for q in c.to_record_batch().column("ViewContents:query").to_pylist()]
    assert sum("- /curves/complexity_plus_sd" in q for q in queries) == 1  # the top plot: one line per arm
    md = (tmp_path / "report.md").read_text()
    assert "Fig. 8" in md and "overshoot" in md.lower() and "routes/complexity-best.rrd" in md
    assert "these drives ran on" in md  # the fake run's manifest records no code: the drives may differ
    # Fig. 8's and 9's controllers (here each is also some arm's best or worst) drive together in one recording
    assert md.count("also Fig. 8's controller (routes/fig8-fig9.rrd)") == 1
    assert md.count("also Fig. 9's controller (routes/fig8-fig9.rrd)") == 1
    fig8 = next(line for line in md.splitlines() if "also Fig. 8's controller" in line).split("`")[1]
    for prefix, alone in (("/good", fig8), ("/poor", "routes/complexity-best.rrd")):  # the very drives, together
        together = _positions(routes / "fig8-fig9.rrd", f"{prefix}/position")
        assert len(together) > 10
        np.testing.assert_array_equal(together, _positions(tmp_path / alone, "/car/position"))
    assert (routes / "fig8-good.json").is_file() and (routes / "fig9-poor.json").is_file()
    # each recorded controller's network is written beside it, and the command the recording names drives it again
    texts = [t for c in chunks if str(c.entity_path) == "/episode"
             for t in c.to_record_batch().column("TextDocument:text").to_pylist()]
    summary = dict(line.split(": ", 1) for line in str(texts[0][0]).splitlines())
    assert summary["episode seed"] == "20100718" and summary["noise"] == "0.05"
    command = summary["drive it again"].split()
    assert command[:3] == ["ncframe", "simulate", "routes/complexity-best.json"] and (routes / "complexity-best.json").is_file()
    monkeypatch.chdir(tmp_path)
    again = CliRunner().invoke(main, [*command[1:], "--json"])
    assert again.exit_code == 0, again.output
    assert f"{json.loads(again.output)['fitness']:.4g}" == summary["fitness (this drive)"]


def test_a_recording_or_figure_that_fails_to_write_leaves_the_earlier_file(tmp_path, monkeypatch):
    """Rerun's file sink reports a failed write (a full disk) only in its log, and a PNG written in place is half a
    picture when the write stops: each is written beside its file, checked, then moved over it."""
    import matplotlib.figure
    import rerun.chunk

    from ncframe.errors import NcframeError
    from ncframe.racecar.recording import write_route_recording

    trajectory = {"time": np.arange(5) * 0.04, "x": np.arange(5.0), "y": np.zeros(5), "heading": np.zeros(5),
                  "speed": np.ones(5), "steering": np.zeros(5)}
    path = write_route_recording(tmp_path / "r.rrd", trajectory)
    good = path.read_bytes()

    class CutShort:
        def __init__(self, *args, **kwargs):
            raise ValueError("Failed to decode frame: Message payload exceeds file size")

    monkeypatch.setattr(rerun.chunk, "RrdReader", CutShort)
    with pytest.raises(NcframeError, match=r"could not write the recording .*r.rrd: it came out damaged .*disk full"):
        write_route_recording(path, {**trajectory, "x": trajectory["x"] + 1})
    monkeypatch.undo()
    assert path.read_bytes() == good and [p.name for p in tmp_path.iterdir()] == ["r.rrd"]

    fake_run(tmp_path / "run", repeats=3)
    write_report(tmp_path / "run", routes=False)
    figure = tmp_path / "run" / "figures" / "fig7_learning_curves.png"
    before = figure.read_bytes()

    def disk_full(self, fname, *args, **kwargs):
        Path(fname).write_bytes(b"\x89PNG half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", disk_full)
    result = CliRunner().invoke(main, ["report", str(tmp_path / "run"), "--no-routes"])
    assert result.exit_code == 1 and "No space left on device" in result.output, result.output
    assert "Traceback" not in result.output and figure.read_bytes() == before
    assert not list((tmp_path / "run" / "figures").glob(".*.tmp"))


def test_view_without_a_display_says_how_to_open_elsewhere(tmp_path, monkeypatch):
    path = tmp_path / "x.rrd"
    import rerun as rr

    rec = rr.RecordingStream("t", send_properties=False)
    rec.save(str(path))
    rec.log("p", rr.Points2D([[0, 0]]))
    rec.flush()
    rec.disconnect()
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = CliRunner().invoke(main, ["view", str(path)])
    assert result.exit_code == 2
    assert "no display" in result.output and "rerun x.rrd" in result.output and "rerun-sdk==0.41" in result.output
    missing = CliRunner().invoke(main, ["view", str(tmp_path / "nope.rrd")])
    assert missing.exit_code != 0 and "does not exist" in missing.output
    (tmp_path / "fake.rrd").write_text("not a recording")
    fake = CliRunner().invoke(main, ["view", str(tmp_path / "fake.rrd")])
    assert fake.exit_code != 0 and "is named .rrd but is not a Rerun recording" in fake.output
    # a file cut short keeps Rerun's header; the viewer would open on nothing, its error only in its own log
    (tmp_path / "cut.rrd").write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    cut = CliRunner().invoke(main, ["view", str(tmp_path / "cut.rrd")])
    assert cut.exit_code == 1 and "is a damaged Rerun recording" in cut.output and "cut short" in cut.output
    assert "no display" not in cut.output  # refused before anything else is said


def test_view_with_an_unreachable_display_fails_instead_of_saying_opened(tmp_path, monkeypatch):
    path = tmp_path / "x.rrd"
    import rerun as rr

    rec = rr.RecordingStream("t", send_properties=False)
    rec.save(str(path))
    rec.flush()
    rec.disconnect()
    monkeypatch.setenv("DISPLAY", ":97")  # set, but no X server answers there (tests run headless)
    monkeypatch.setattr("ncframe.cli.view_cmd.STARTUP_CHECK_S", 60.0)  # the viewer exits at once; a loaded machine
    # may take more than the usual 3 s to start it, and that must not make the test say "opened"
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = CliRunner().invoke(main, ["view", str(path)])
    assert result.exit_code == 1, result.output
    assert "exited at once with status" in result.output and "opened" not in result.output
    assert "rerun --serve-web" in result.output


def test_route_drives_say_when_other_code_made_the_run():
    from types import SimpleNamespace

    from ncframe.pipeline.dataset import code_info
    from ncframe.report.figures import _drive_caveat

    same = SimpleNamespace(manifest={"sessions": [{"code": code_info()}]})
    other = SimpleNamespace(manifest={"sessions": [{"code": {"commit": "f" * 40, "dirty": False}}]})
    installed = SimpleNamespace(manifest={"sessions": [{"code": {"commit": None, "dirty": None,
                                                                 "source": "feedfacefeedface"}}]})
    assert "the run on commit `ffffffffffff`" in _drive_caveat(other)
    assert "the run on source `feedfacefeedface` (installed, no git commit)" in _drive_caveat(installed)
    assert "unrecorded code" in _drive_caveat(SimpleNamespace(manifest={}))
    assert _drive_caveat(same) == ""  # the same source files, edited or not


def test_non_finite_final_fitness_is_left_out_everywhere_and_said(tmp_path):
    fake_run(tmp_path, repeats=4)
    part = tmp_path / "stages" / part_name("complexity", 0, 1)
    table = pq.read_table(part)
    frame = table.to_pandas()
    frame["final_fitness"] = np.inf
    pq.write_table(pa.Table.from_pandas(frame, schema=table.schema, preserve_index=False), part)
    run = load_run(tmp_path)
    assert any("not a finite number (complexity r0 s1)" in note for note in run.notes)
    t1 = table1(run)
    row = t1[(t1.arm == "complexity") & (t1.step == 1)].iloc[0]
    assert row.n == 3 and np.isfinite(row["mean"])
    report = make_report(tmp_path, figures=False, routes=False)
    step1 = next(c for c in report.tests.steps if c.a == ("complexity", 1))
    assert step1.n_a == 3 and report.tests.best is not None
    md = write_report(tmp_path, figures=False, routes=False).read_text()  # said at the top, not only at the end
    head = md[:md.index("## Table 1")]
    assert "**1 stage without a usable final fitness** (not a finite number: complexity r0 s1)" in head
    assert "Fewer than the run's 4 repeats (n): Complexification step 1 (3)" in md


def test_rewriting_a_report_removes_what_the_earlier_one_wrote_and_this_one_did_not(tmp_path):
    """Figures of other data beside a new report would be read as this report's: a rewrite with --no-figures (or
    as Markdown after HTML) removes the earlier report's, which its report.json lists; files of the user's own
    stay, PNGs in figures/ included."""
    fake_run(tmp_path, repeats=3)
    write_report(tmp_path, format="html", figures=True, routes=False)
    first = json.loads((tmp_path / "report.json").read_text())["written"]
    assert "figures/fig7_learning_curves.png" in first and "report.html" in first and "report.md" in first
    for name in ("figures/my_own_plot.png", "routes/my-network.json", "figures/notes.txt"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text("the user's own")
    result = CliRunner().invoke(main, ["report", str(tmp_path), "--no-figures", "--no-routes"])
    assert result.exit_code == 0, result.output
    assert not (tmp_path / "figures/fig7_learning_curves.png").exists() and not (tmp_path / "report.html").exists()
    assert all((tmp_path / name).exists() for name in ("figures/my_own_plot.png", "routes/my-network.json",
                                                       "figures/notes.txt"))
    assert "figures/fig7_learning_curves.png" not in json.loads((tmp_path / "report.json").read_text())["written"]
    # a report.json from before the list: nothing in figures/ is taken for the report's, the old report.html is
    doc = json.loads((tmp_path / "report.json").read_text())
    del doc["written"]
    (tmp_path / "report.json").write_text(json.dumps(doc))
    (tmp_path / "figures/fig6_networks.png").write_text("an earlier report's, or the user's: not told apart")
    (tmp_path / "report.html").write_text("an earlier report's")
    write_report(tmp_path, figures=False, routes=False)
    assert (tmp_path / "figures/fig6_networks.png").exists() and not (tmp_path / "report.html").exists()


def test_an_odd_manifest_config_does_not_stop_the_report(tmp_path):
    fake_run(tmp_path, repeats=3)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    arms = manifest["config"]["arms"]
    arms[0]["steps"] = "two"
    dropped = arms.pop()  # an arm the data has and the config does not list
    manifest["config"]["repeats"] = 10**9
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    run = load_run(tmp_path)
    assert run.repeats is None and dropped["name"] in [a.name for a in run.arms]
    assert any(f"arm(s) {dropped['name']} are in the data but not in the manifest's config" in n for n in run.notes)
    write_report(tmp_path, figures=False, routes=False)


def test_an_untested_comparison_says_why_in_the_table():
    """Zero spread is told apart from too few repeats by the reason's code, not by words in the message (whose
    zero-spread text mentions repeats too)."""
    from ncframe.report.build import _sig
    from ncframe.report.stats import compare

    def sig(a, b):
        return _sig(compare(np.array(a), np.array(b), family="steps", a_key=("x", 1), b_key=("y", 1),
                            a_label="x", b_label="y"))

    assert sig([2.0, 2.0], [3.0, 3.0]) == "no test (no spread)"
    assert sig([2.0], [3.0, 4.0]) == "no test (fewer than two repeats)"


def test_the_overshoot_relation_uses_finishing_drives_only():
    """Spearman's rank correlation of drive fitness and mean overshoot over the drives that finish."""
    from ncframe.report.figures import overshoot_relation

    finished = [{"fitness": f, "overshoot": o, "reason": "finished"}
                for f, o in ((10, 0.1), (8, 0.3), (6, 0.2), (4, 0.5), (2, 0.6))]
    stopped = [{"fitness": 1.0, "overshoot": 0.0, "reason": "too_slow"}]  # would weaken the relation if counted
    relation = overshoot_relation(finished + stopped)
    assert relation["n"] == 5 and relation["spearman_rho"] == pytest.approx(-0.9)
    assert overshoot_relation(finished[:4]) is None  # too few drives to say anything


def test_a_report_on_a_folder_being_written_says_so(tmp_path):
    from ncframe.folderlock import folder_lock, lock_holder

    fake_run(tmp_path, repeats=2)
    assert lock_holder(tmp_path) is None
    with folder_lock(tmp_path):  # as a running pipeline holds it
        assert lock_holder(tmp_path).startswith("pid ")
        result = CliRunner().invoke(main, ["report", str(tmp_path), "--no-figures", "--no-routes"])
    assert result.exit_code == 0 and "is being written by a running ncframe command (pid" in result.output
    assert lock_holder(tmp_path) is None


def test_a_run_starting_while_a_report_looks_at_its_lock_is_not_refused(tmp_path):
    """``lock_holder`` takes the lock for an instant; a run starting then waits that instant out rather than
    being refused as running twice (a real holder still refuses it, test_run_cmd)."""
    import fcntl
    import threading

    from ncframe.folderlock import LOCK, folder_lock

    looker = open(tmp_path / LOCK, "a+", encoding="utf-8")
    fcntl.flock(looker, fcntl.LOCK_SH | fcntl.LOCK_NB)  # as lock_holder does, for longer than it ever would
    threading.Timer(0.05, lambda: fcntl.flock(looker, fcntl.LOCK_UN)).start()  # well inside the 0.5 s patience
    with folder_lock(tmp_path):
        assert (tmp_path / LOCK).read_text().startswith("pid ")
    looker.close()


def test_p_values_near_the_threshold_keep_the_digits_that_decide_them_and_tests_csv_has_every_figure(tmp_path):
    from ncframe.report.stats import format_p

    assert (format_p(0.04996), format_p(0.05004), format_p(0.0499999)) == ("0.04996", "0.0500", "0.0499999")
    assert float(format_p(math.nextafter(0.05, 0))) < 0.05  # one float step below: still printed below
    assert format_p(0.0496) == "0.0496" and format_p(0.0504) == "0.0504" and format_p(0.0312) == "0.0312"
    assert format_p(0.1234) == "0.123" and format_p(3e-6) == "3.0e-06" and format_p(None) == format_p(math.nan) == "-"
    fake_run(tmp_path, repeats=3)
    assert CliRunner().invoke(main, ["report", str(tmp_path), "--no-figures", "--no-routes"]).exit_code == 0
    tests = pd.read_csv(tmp_path / "tests.csv")
    step2 = tests[(tests["family"] == "steps") & (tests["a"] == "complexity:2")].iloc[0]
    assert step2["paper_mean_a"] == 11.23 and step2["paper_mean_b"] == 8.26 and step2["paper_student_p"] < 0.001
    assert step2["sd_a"] > 0 and step2["pct_of_a"] == pytest.approx(100 * step2["diff"] / step2["mean_a"])


def test_the_protocol_names_a_plugin_trainer_rather_than_describing_the_ga(tmp_path):
    fake_run(tmp_path, repeats=2)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["config"]["trainer"] = "es"
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert CliRunner().invoke(main, ["report", str(tmp_path), "--no-routes"]).exit_code == 0
    md = (tmp_path / "report.md").read_text()
    assert "trainer `es`'s trained network is the one it returned" in md and "the GA's trained network" not in md
    assert "for a network trained by `es` usually above" in md and "GA-trained" not in md


def test_the_reproduce_command_names_the_file_a_run_read_even_a_copy_of_a_shipped_one(tmp_path):
    """A copy of table1.toml that keeps `name = "table1"` but changes a setting: `ncframe pipeline table1` would be
    another experiment, so the command names the copy; the shipped file itself is named by its name."""
    from ncframe.pipeline.config import PIPELINE_DIR
    from ncframe.report.reproduce import pipeline_name

    shipped = PIPELINE_DIR / "table1.toml"
    copy = tmp_path / "mytable1.toml"
    copy.write_text(shipped.read_text().replace("[simulator]\n", "[simulator]\nnoise = 0.1\n", 1))
    assert pipeline_name("table1", str(copy)) == str(copy)
    assert pipeline_name("table1", str(shipped)) == "table1"
    unchanged = tmp_path / "same.toml"
    unchanged.write_bytes(shipped.read_bytes())
    assert pipeline_name("table1", str(unchanged)) == "table1"  # the same bytes: the same experiment
    assert pipeline_name("mine", str(copy)) == str(copy)
