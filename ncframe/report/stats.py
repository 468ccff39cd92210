"""The paper's comparisons as two-sample t-tests (statsmodels), with effect sizes and power.

Welch's test (unequal variances) is the default because the arms' spreads differ a lot
(the paper's sd ranges from 1.11 to 2.49 among the good arms); Student's pooled test is
reported beside it because that is most likely what the paper used. Holm's step-down
adjustment runs across each family of comparisons (steps 1-3; the others vs the best step).
A Mann-Whitney U test (ranks) goes beside them: final fitness is bimodal here (a run learns the
turns or stays at the first corner), far from the normal distributions a t-test assumes. When the
two growth arms compared step by step start each repeat from the same trained network (both
``start_from`` the same fixed arm), their results are paired by repeat, and a paired t-test on the
per-repeat differences goes beside the two-sample ones (which ignore the pairing).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.weightstats import CompareMeans, DescrStatsW, ttest_ind

from .jsonsafe import json_safe
from .load import RunData
from .paper import PAPER_REPEATS, paper_table1

ALPHA = 0.05
POWER = 0.80


@dataclass
class TTest:
    """One two-sample t-test of mean(a) - mean(b)."""

    t: float
    df: float
    p: float
    ci_low: float  # 95 % confidence interval of mean(a) - mean(b)
    ci_high: float
    p_holm: float | None = None


@dataclass
class Comparison:
    """Group a against baseline b: descriptive numbers, both t-tests, effect size and power."""

    family: str
    a: tuple[str, int]
    b: tuple[str, int]
    a_label: str
    b_label: str
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    sd_a: float
    sd_b: float
    diff: float
    pct_of_b: float  # 100 (mean_a - mean_b) / mean_b: "a is X % better than b"
    pct_of_a: float  # 100 (mean_a - mean_b) / mean_a: the convention that gives the paper's "26 %"
    welch: TTest | None = None
    student: TTest | None = None
    cohen_d: float | None = None
    mann_whitney_p: float | None = None  # two-sided Mann-Whitney U test (scipy): ranks, no normality assumed
    n_for_power: int | None = None  # repeats per group to detect |d| at 80 % power, alpha 5 %
    achieved_power: float | None = None  # power of this design (n_a, n_b) for the observed |d|
    skipped: str | None = None  # why no test ran (fewer than two repeats, no variance), in words
    skip_reason: str | None = None  # the same as a code: "few_repeats" or "no_spread"
    paired: TTest | None = None  # paired t-test over the repeats both have, when both lineages share their start
    n_pairs: int | None = None
    paired_by: str | None = None  # the fixed arm whose trained network both lineages of a repeat grow
    paper: dict[str, Any] | None = None  # the same test on the paper's Table 1 summary numbers
    #: power of this design (n_a, n_b, our pooled sd) to detect the paper's own difference of means: whether a
    #: non-significant result here could have shown the paper's effect at all (power for the observed effect cannot)
    power_for_paper_difference: float | None = None
    wilcoxon_p: float | None = None  # Wilcoxon signed-rank test of the pairs (the "within" family: ranks, no normality)
    paired_skip_reason: str | None = None  # why no paired test although pairs exist: "few_repeats" or "no_spread"

    @property
    def tested(self) -> bool:
        return self.welch is not None

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["a"], out["b"] = list(self.a), list(self.b)
        return json_safe(out)


def compare(a: np.ndarray, b: np.ndarray, *, family: str, a_key: tuple[str, int], b_key: tuple[str, int],
            a_label: str, b_label: str, two_sample: bool = True) -> Comparison:
    """Welch and Student t-tests of a vs b, difference of means in %, 95 % CI, Cohen's d, power.

    ``two_sample=False``: the descriptive numbers only, for groups that are not independent (two steps of one
    lineage), whose test :func:`add_paired` adds.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    mean_a = float(a.mean()) if a.size else math.nan
    mean_b = float(b.mean()) if b.size else math.nan
    sd_a = float(a.std(ddof=1)) if a.size > 1 else math.nan
    sd_b = float(b.std(ddof=1)) if b.size > 1 else math.nan
    diff = mean_a - mean_b
    result = Comparison(
        family=family, a=a_key, b=b_key, a_label=a_label, b_label=b_label, n_a=int(a.size), n_b=int(b.size),
        mean_a=mean_a, mean_b=mean_b, sd_a=sd_a, sd_b=sd_b, diff=diff,
        pct_of_b=_pct(diff, mean_b), pct_of_a=_pct(diff, mean_a),
    )
    if a.size < 2 or b.size < 2:
        few = [f"{lab} has {n} repeat{'s' if n != 1 else ''}" for lab, n in ((a_label, a.size), (b_label, b.size))
               if n < 2]
        result.skipped = "no t-test: " + " and ".join(few) + " (a two-sample t-test needs at least two per group)"
        result.skip_reason = "few_repeats"
        return result
    if no_spread(a) and no_spread(b):
        result.skipped = ("no t-test: both groups have zero spread (every repeat gave the same fitness), "
                          "so the t statistic is undefined")
        result.skip_reason = "no_spread"
        return result
    if not two_sample:
        return result
    result.welch = _ttest(a, b, "unequal")
    result.student = _ttest(a, b, "pooled")
    result.mann_whitney_p = float(sps.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    pooled = pooled_sd(result)
    result.cohen_d = diff / pooled if pooled > 0 else None
    if result.cohen_d is not None:
        result.n_for_power = repeats_for_power(abs(result.cohen_d))
        result.achieved_power = power_of(result.cohen_d, a.size, b.size)
    return result


def pooled_sd(c: Comparison) -> float:
    """The pooled standard deviation of a comparison's two groups (Cohen's d's denominator)."""
    return math.sqrt(((c.n_a - 1) * c.sd_a**2 + (c.n_b - 1) * c.sd_b**2) / (c.n_a + c.n_b - 2))


def paired_mean(test: TTest) -> float:
    """The mean paired difference of a paired test: its t interval is symmetric about it. A midpoint that is
    rounding noise beside the interval's width (the same values summed in another order) is 0."""
    mid = (test.ci_low + test.ci_high) / 2
    return 0.0 if abs(mid) <= 1e-12 * max(1.0, abs(test.ci_high - test.ci_low)) else mid


def same_means(c: Comparison) -> bool:
    """The two means differ by rounding only (the same values summed in another order): a - b is printed as 0."""
    return abs(c.diff) <= 1e-12 * max(1.0, abs(c.mean_a), abs(c.mean_b))


def mann_whitney_floor(n_a: int, n_b: int) -> float:
    """The smallest two-sided p the exact Mann-Whitney test can give with groups of n_a and n_b (no ties)."""
    return min(1.0, 2.0 / math.comb(n_a + n_b, n_a))


def wilcoxon_floor(n: int) -> float:
    """The smallest two-sided p the exact Wilcoxon signed-rank test can give with n pairs (no ties, no zeros)."""
    return min(1.0, 2.0 / 2.0**n)


def rank_floor_note(floor: float) -> str:
    """' (with these repeats it cannot go below 0.333)' where a rank test could not reach 5 % whatever the data."""
    return f" (with these repeats it cannot go below {format_p(floor)})" if floor >= ALPHA else ""


def no_spread(x: np.ndarray) -> bool:
    """All values equal up to rounding: fitness is quantised (sections / 120 s), so two lineages can change by
    exactly the same amount and differ only in the last bit, which a t statistic turns into p = 1e-16."""
    return x.size == 0 or float(np.ptp(x)) <= 1e-9 * max(1.0, float(np.abs(x).max()))


def add_paired(c: Comparison, a: pd.Series, b: pd.Series, source: str) -> np.ndarray:
    """The paired t-test of ``c`` on the repeats both series hold (index: repeat), mean of a - b; returns the
    differences a - b it tested."""
    both = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner").dropna()
    d = (both["a"] - both["b"]).to_numpy(float)
    c.n_pairs, c.paired_by = int(d.size), source
    if d.size < 2 or no_spread(d):
        c.paired_skip_reason = "few_repeats" if d.size < 2 else "no_spread"
        if c.family == "within" and c.skip_reason is None:  # the paired test is this row's only test
            c.skip_reason = c.paired_skip_reason
            c.skipped = "no paired test: " + _paired_skip_words(c)
        return d
    stats = DescrStatsW(d)
    t, p, df = stats.ttest_mean(0.0, alternative="two-sided")
    low, high = stats.tconfint_mean(alpha=ALPHA)
    c.paired = TTest(float(t), float(df), float(p), float(low), float(high))
    return d


def _ttest(a: np.ndarray, b: np.ndarray, usevar: str) -> TTest:
    t, p, df = ttest_ind(a, b, alternative="two-sided", usevar=usevar)
    low, high = CompareMeans(DescrStatsW(a), DescrStatsW(b)).tconfint_diff(alpha=ALPHA, usevar=usevar)
    return TTest(float(t), float(df), float(p), float(low), float(high))


def power_of(effect: float, n_a: int, n_b: int, *, alpha: float = ALPHA) -> float:
    """Power of the two-sided two-sample t-test (pooled) for a standardised difference ``effect``.

    The noncentral t directly: statsmodels' solver gives up (NaN) on large effects with few repeats.
    """
    df = n_a + n_b - 2
    if n_a < 1 or n_b < 1 or df < 1:
        return math.nan  # no t-test with fewer than three values in all
    crit = float(sps.t.ppf(1 - alpha / 2, df))
    nc = abs(effect) * math.sqrt(n_a * n_b / (n_a + n_b))
    upper = float(sps.nct.sf(crit, df, nc))
    if not math.isfinite(upper):
        upper = 1.0 - float(sps.nct.cdf(crit, df, nc))
    lower = float(sps.nct.cdf(-crit, df, nc))  # the wrong-sign tail: negligible, and NaN in scipy for some nc
    power = upper + (lower if math.isfinite(lower) else 0.0)
    return min(1.0, power) if math.isfinite(power) else math.nan


def repeats_for_power(effect: float, *, alpha: float = ALPHA, power: float = POWER) -> int | None:
    """The smallest repeats per group (at least 2) that detect ``effect`` (two-sided); None if no effect."""
    if not math.isfinite(effect) or effect <= 0:
        return None
    low, high = 2, 2
    while power_of(effect, high, high, alpha=alpha) < power:  # doubling, then bisection over integers
        low, high = high, high * 2
        if high > 10**7:
            return None  # an effect too small to matter
    if power_of(effect, low, low, alpha=alpha) >= power:
        return low
    while high - low > 1:
        mid = (low + high) // 2
        low, high = (low, mid) if power_of(effect, mid, mid, alpha=alpha) >= power else (mid, high)
    return high


def holm(comparisons: list[Comparison]) -> None:
    """Fill ``p_holm`` of both tests across the tested comparisons of one family."""
    tested = [c for c in comparisons if c.tested or c.paired is not None]
    if not tested:
        return
    for attr in ("welch", "student", "paired"):
        with_test = [c for c in tested if getattr(c, attr) is not None]
        if not with_test:
            continue
        _, adjusted, _, _ = multipletests([getattr(c, attr).p for c in with_test], alpha=ALPHA, method="holm")
        for c, p in zip(with_test, adjusted):
            getattr(c, attr).p_holm = float(p)


def paper_test(a_key: tuple[str, int], b_key: tuple[str, int]) -> dict[str, Any] | None:
    """The test the paper's Table 1 summary numbers imply (n = 15 each), for the report's 'paper' column."""
    paper = paper_table1()
    rows = {(r.arm, int(r.step)): r for r in paper.itertuples()}
    if a_key not in rows or b_key not in rows:
        return None
    ra, rb = rows[a_key], rows[b_key]
    out: dict[str, Any] = {"mean_a": ra.mean, "mean_b": rb.mean, "sd_a": ra.sd, "sd_b": rb.sd, "n": PAPER_REPEATS,
                           "pct_of_b": _pct(ra.mean - rb.mean, rb.mean), "pct_of_a": _pct(ra.mean - rb.mean, ra.mean)}
    for name, equal in (("welch", False), ("student", True)):
        t, p = sps.ttest_ind_from_stats(ra.mean, ra.sd, PAPER_REPEATS, rb.mean, rb.sd, PAPER_REPEATS, equal_var=equal)
        out[f"{name}_t"], out[f"{name}_p"] = float(t), float(p)
    pooled = math.sqrt((ra.sd**2 + rb.sd**2) / 2)
    out["cohen_d"] = (ra.mean - rb.mean) / pooled if pooled > 0 else None
    out["n_for_power"] = repeats_for_power(abs(out["cohen_d"])) if out["cohen_d"] is not None else None
    return out


DEFAULT_COMPARE = ("complexity", "random")  # the paper's: complexification against randomised evolution


@dataclass
class Tests:
    """Every comparison of the report, by family."""

    steps: list[Comparison] = field(default_factory=list)  # complexification vs randomised, per step
    versus_best: list[Comparison] = field(default_factory=list)  # NEAT, benchmarks vs the best growth step
    within: list[Comparison] = field(default_factory=list)  # each growth step against the lineage's step before
    best: tuple[str, int] | None = None
    notes: list[str] = field(default_factory=list)
    treatment: str = DEFAULT_COMPARE[0]  # the arms compared step by step
    baseline: str = DEFAULT_COMPARE[1]

    def all(self) -> list[Comparison]:
        return self.steps + self.versus_best + self.within

    def between_arms(self) -> list[Comparison]:
        """The two-sample comparisons (independent groups); ``within`` pairs a lineage with itself."""
        return self.steps + self.versus_best

    def to_dict(self) -> dict[str, Any]:
        return {"steps": [c.to_dict() for c in self.steps], "versus_best": [c.to_dict() for c in self.versus_best],
                "within": [c.to_dict() for c in self.within],
                "best_growth_step": list(self.best) if self.best else None, "notes": self.notes}


def run_tests(run: RunData) -> Tests:
    """The paper's comparisons on this run's final fitness: ``run.compare`` (treatment, baseline) step by step
    (the pipeline's ``[report] compare``, else arms named complexity and random), and every fixed arm and
    evolver against the best growth step."""
    out = Tests()
    fitness = {k: g["final_fitness"].to_numpy(float) for k, g in run.stages.groupby(["arm", "step"])}
    fitness = {(str(a), int(s)): v[np.isfinite(v)] for (a, s), v in fitness.items()}  # non-finite: noted by load
    treatment, baseline = run.compare or DEFAULT_COMPARE
    out.treatment, out.baseline = treatment, baseline
    by_repeat = run.stages.set_index(["arm", "step", "repeat"])["final_fitness"].astype(float).sort_index()
    t_arm, b_arm = run.arm(treatment), run.arm(baseline)
    if t_arm is None or b_arm is None:
        missing = [n for n, a in ((treatment, t_arm), (baseline, b_arm)) if a is None]
        note = f"no step-by-step comparison: the run has no arm {' or '.join(map(repr, missing))}"
        if run.compare is None:
            note += ("; to compare two growth arms of other names, set `[report] compare = [\"TREATMENT\", "
                     "\"BASELINE\"]` in the pipeline file or run `ncframe report DIR --compare TREATMENT:BASELINE`")
        out.notes.append(note)
    else:
        shared = t_arm.start_from if t_arm.start_from and t_arm.start_from == b_arm.start_from else None
        for step in range(1, max(t_arm.steps, b_arm.steps) + 1):
            a, b = fitness.get((treatment, step)), fitness.get((baseline, step))
            if a is None or b is None:
                lacking = [run.label(n, step) for n, v in ((treatment, a), (baseline, b)) if v is None]
                out.notes.append(f"step {step}: no comparison, no finished stages of {' and '.join(lacking)}")
                continue
            c = compare(a, b, family="steps", a_key=(treatment, step), b_key=(baseline, step),
                        a_label=run.label(treatment, step), b_label=run.label(baseline, step))
            c.paper = paper_test((treatment, step), (baseline, step)) if run.is_paper_task else None
            _power_for_paper_difference(c)
            if shared and c.tested:
                add_paired(c, by_repeat.loc[(treatment, step)], by_repeat.loc[(baseline, step)], shared)
            out.steps.append(c)
        holm(out.steps)
    growth_keys = [k for k in fitness if (info := run.arm(k[0])) is not None and info.kind == "growth" and k[1] >= 1
                   and len(fitness[k]) >= 1]
    if growth_keys:
        best = max(growth_keys, key=lambda k: (float(np.mean(fitness[k])), -k[1]))
        out.best = best
        for arm in run.arms:
            if arm.kind == "growth" or (arm.name, 0) not in fitness or arm.name == "start":
                continue
            c = compare(fitness[(arm.name, 0)], fitness[best], family="versus_best", a_key=(arm.name, 0), b_key=best,
                        a_label=run.label(arm.name, 0), b_label=run.label(*best))
            c.paper = paper_test((arm.name, 0), best) if run.is_paper_task else None
            _power_for_paper_difference(c)
            out.versus_best.append(c)
        holm(out.versus_best)
    else:
        out.notes.append("no growth step finished: no comparison against the best growth step")
    out.within = _within_lineages(run, fitness, by_repeat)
    return out


def _within_lineages(run: RunData, fitness: dict[tuple[str, int], np.ndarray], by_repeat: pd.Series) -> list[Comparison]:
    """Each growth arm's step k against its step k - 1, paired by repeat: step k retrains step k - 1's network.

    The paper's narrative is about these (step 1 "still inadequate", random growth "keeps improving" to step 3);
    a two-sample test would treat one lineage's two stages as independent, so the paired test and the
    Wilcoxon signed-rank test are the ones read, Holm-adjusted across the family.
    """
    out = []
    for arm in run.arms:
        if arm.kind != "growth":
            continue
        for step in range(1, arm.steps + 1):
            if (arm.name, step) not in fitness or (arm.name, step - 1) not in fitness:
                continue
            # one lineage's two stages are not independent groups: no two-sample statistics for this family
            c = compare(fitness[(arm.name, step)], fitness[(arm.name, step - 1)], family="within",
                        a_key=(arm.name, step), b_key=(arm.name, step - 1), a_label=run.label(arm.name, step),
                        b_label=run.label(arm.name, step - 1), two_sample=False)
            changes = add_paired(c, by_repeat.loc[(arm.name, step)], by_repeat.loc[(arm.name, step - 1)], arm.name)
            if c.paired is not None:
                c.wilcoxon_p = float(sps.wilcoxon(changes).pvalue)
            out.append(c)
    holm(out)
    return out


def _paired_skip_words(c: Comparison) -> str:
    """Why a comparison with pairs has no paired test, in words."""
    pairs = c.n_pairs or 0
    if pairs < 2:
        return f"{pairs} pair{'' if pairs == 1 else 's'} of repeats, at least 2 needed"
    return "every pair differs by the same amount, so there is no spread to test"


def within_sentence(c: Comparison) -> str:
    """One within-lineage comparison in words: the paired change from the step before."""
    d = c.paired
    if d is None:
        pairs = c.n_pairs or 0
        why = (f"{pairs} lineage{'' if pairs == 1 else 's'} with both steps, at least 2 needed" if pairs < 2 else
               "every lineage changed by the same amount, so there is no spread to test")
        return f"{c.a_label} vs {c.b_label}: no paired test ({why})."
    change = paired_mean(d)
    direction = (f"rises by {abs(change):.3g}" if change > 0 else f"falls by {abs(change):.3g}" if change < 0
                 else "is unchanged")
    holm_text = (f", Holm-adjusted {_p(d.p_holm)} ({'significant' if d.p_holm < ALPHA else 'not significant'})"
                 if d.p_holm is not None else "")
    floor = rank_floor_note(wilcoxon_floor(c.n_pairs or 0))
    return (f"From step {c.b[1]} to step {c.a[1]} of {run_arm_label(c)}, final fitness {direction} on average "
            f"over {c.n_pairs} lineages (95 % CI of the change {d.ci_low:.3g} to "
            f"{d.ci_high:.3g}): {'significant' if d.p < ALPHA else 'not significant'} at 5 % by the paired t-test "
            f"(p = {_p(d.p)}{holm_text}); Wilcoxon signed-rank p = {_p(c.wilcoxon_p)}{floor}.")


def run_arm_label(c: Comparison) -> str:
    """'Randomised evolution' from 'Randomised evolution step 2': the arm's label, lower-cased as in a sentence."""
    label = c.a_label.rsplit(" step ", 1)[0]
    return label if label[1:2].isupper() else label[:1].lower() + label[1:]


def _power_for_paper_difference(c: Comparison) -> None:
    """The paper's difference of means in units of our pooled sd, and our design's power to detect it."""
    if not c.paper or not c.tested:
        return
    pooled = pooled_sd(c)
    if pooled > 0:
        c.power_for_paper_difference = power_of((c.paper["mean_a"] - c.paper["mean_b"]) / pooled, c.n_a, c.n_b)


def significance_sentence(c: Comparison) -> str:
    """One sentence in words: which way, how much, and whether it is significant at 5 %."""
    if not c.tested:
        return f"{c.a_label} vs {c.b_label}: {c.skipped}."
    w, s = c.welch, c.student
    sig_w = w.p < ALPHA
    sig_s = s.p < ALPHA
    if same_means(c):
        lead = f"{c.a_label} has the same mean final fitness as {c.b_label} ("
    else:
        direction = "higher" if c.diff > 0 else "lower"
        share = f"{_pct_text(c.pct_of_b)} of {c.b_label}'s mean; " if math.isfinite(c.pct_of_b) else ""
        lead = f"{c.a_label} has a mean final fitness {abs(c.diff):.3g} {direction} than {c.b_label} ({share}"
    text = (f"{lead}95 % CI of the difference {w.ci_low:.3g} to {w.ci_high:.3g}, "
            f"Cohen's d {_num(c.cohen_d)}). ")
    if sig_w and sig_s:
        text += f"The difference is significant at 5 % by Welch's test (p = {_p(w.p)}) and by Student's (p = {_p(s.p)})"
    elif not sig_w and not sig_s:
        text += (f"The difference is not significant at 5 % (Welch p = {_p(w.p)}, Student p = {_p(s.p)})")
    else:
        which, other = ("Welch's", "Student's") if sig_w else ("Student's", "Welch's")
        text += (f"The tests disagree: significant at 5 % by {which} test, not by {other} "
                 f"(Welch p = {_p(w.p)}, Student p = {_p(s.p)})")
    if c.mann_whitney_p is not None:
        text += (f"; by ranks (Mann-Whitney), p = {_p(c.mann_whitney_p)}"
                 f"{rank_floor_note(mann_whitney_floor(c.n_a, c.n_b))}")
    if c.paired is not None:
        holm_text = f", Holm-adjusted {_p(c.paired.p_holm)}" if c.paired.p_holm is not None else ""
        text += (f"; paired by repeat (both lineages of a repeat grow {c.paired_by}'s trained network; "
                 f"{c.n_pairs} pairs), p = {_p(c.paired.p)}{holm_text}")
    elif c.paired_skip_reason is not None:
        text += (f"; no paired test by repeat (both lineages of a repeat grow {c.paired_by}'s trained network): "
                 f"{_paired_skip_words(c)}")
    if w.p_holm is not None and c.family == "steps":
        text += f"; Holm-adjusted across the steps, Welch p = {_p(w.p_holm)} ({'significant' if w.p_holm < ALPHA else 'not significant'})"
    elif w.p_holm is not None:
        text += f"; Holm-adjusted across this family, Welch p = {_p(w.p_holm)} ({'significant' if w.p_holm < ALPHA else 'not significant'})"
    text += "."
    return text


def _pct(diff: float, base: float) -> float:
    """``diff`` as a percentage of ``base``; only for a positive base (a share of a negative or zero mean
    reads backwards: "0.05 higher (-32 %)")."""
    return 100.0 * diff / base if math.isfinite(base) and base > 0 else math.nan


def _pct_text(pct: float) -> str:
    return "n/a" if not math.isfinite(pct) else f"{pct:+.1f} %"


def _num(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.2f}"


def format_p(p: float | None) -> str:
    """A p-value as the report prints it: 3 significant digits, and near the 5 % threshold as many as keep the
    printed value on p's side of it (0.04996 and 0.05004 would both print "0.05" beside opposite verdicts);
    "-" for none."""
    if p is None or not math.isfinite(p):
        return "-"
    if abs(p - ALPHA) < 0.005:
        for decimals in range(4, 20):
            text = f"{p:.{decimals}f}"
            if (float(text) < ALPHA) == (p < ALPHA):
                return text
    return f"{p:.3g}" if p >= 1e-4 else f"{p:.1e}"


_p = format_p


PAPER_COLUMNS = ("mean_a", "mean_b", "sd_a", "sd_b", "pct_of_b", "pct_of_a", "welch_t", "welch_p", "student_t",
                 "student_p", "cohen_d", "n_for_power")


def frame(comparisons: list[Comparison]) -> pd.DataFrame:
    """A flat table of comparisons (for CSV and tests)."""
    rows = []
    for c in comparisons:
        row = {"family": c.family, "a": f"{c.a[0]}:{c.a[1]}", "b": f"{c.b[0]}:{c.b[1]}", "n_a": c.n_a, "n_b": c.n_b,
               "mean_a": c.mean_a, "mean_b": c.mean_b, "diff": c.diff, "pct_of_b": c.pct_of_b,
               "cohen_d": c.cohen_d, "mann_whitney_p": c.mann_whitney_p, "n_for_power": c.n_for_power,
               "achieved_power": c.achieved_power, "power_for_paper_difference": c.power_for_paper_difference,
               "wilcoxon_p": c.wilcoxon_p,
               "skipped": c.skipped}
        row["n_pairs"] = c.n_pairs
        for name in ("welch", "student", "paired"):
            test = getattr(c, name)
            for key in ("t", "df", "p", "ci_low", "ci_high", "p_holm"):
                row[f"{name}_{key}"] = getattr(test, key) if test else math.nan
        # appended after the columns above, so that scripts reading them by position keep working
        row.update({"sd_a": c.sd_a, "sd_b": c.sd_b, "pct_of_a": c.pct_of_a, "paired_by": c.paired_by,
                    "skip_reason": c.skip_reason})
        for key in PAPER_COLUMNS:  # the same test on the paper's Table 1 numbers (n = 15 each), where it has them
            row[f"paper_{key}"] = (c.paper or {}).get(key, math.nan)
        row["paired_skip_reason"] = c.paired_skip_reason  # last, for the same reason
        rows.append(row)
    out = pd.DataFrame(rows)
    for counted in ("n_pairs", "n_for_power", "paper_n_for_power"):  # counts stay integers in the CSV ("15", not "15.0"), empty if none
        if counted in out:
            out[counted] = out[counted].astype("Int64")
    return out
