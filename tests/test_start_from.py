"""`start_from`: growth lineages that continue from a fixed arm's trained networks instead of training
their own step 0 (xor task, real pipeline runs, real Parquet)."""

from __future__ import annotations

import io
from pathlib import Path

import pandas as pd
import pytest
from scipy import stats as sps

from ncframe import layered_network
from ncframe.complexity import network_complexity
from ncframe.errors import ConfigError
from ncframe.executors import LocalExecutor
from ncframe.network import Network
from ncframe.pipeline import load_pipeline, run_pipeline
from ncframe.pipeline.dataset import part_name
from ncframe.report import load_run, make_report
from ncframe.report.drive import final_stages
from ncframe.report.render import to_markdown

from test_pipeline import read, run_with

PIPELINE = """
[pipeline]
name = "shared"
task = "xor"
repeats = 2
seed = 11
[trainer]
population = 6
generations = 2
final_episodes = 2
[[arms]]
name = "start"
topology = "start.json"
[[arms]]
name = "random"
topology = "start.json"
strategy = "random"
steps = 2
start_from = "start"
[[arms]]
name = "complexity"
topology = "start.json"
strategy = "complexity"
steps = 2
start_from = "start"
[[arms]]
name = "own"
topology = "start.json"
strategy = "random"
steps = 1
"""


def pipeline(folder: Path, text: str = PIPELINE) -> Path:
    layered_network(3, [], 1).save(folder / "start.json")
    layered_network(3, [2], 1).save(folder / "other.json")
    path = folder / "shared.toml"
    path.write_text(text)
    return path


def test_lineages_continue_from_the_fixed_arms_trained_networks(tmp_path):
    config = load_pipeline(str(pipeline(tmp_path)))
    assert [a.stages for a in config.arms] == [1, 2, 2, 2]
    summary = run_pipeline(config, tmp_path / "out", LocalExecutor(workers=1))
    assert (summary.total_stages, summary.ran) == (2 * 7, 2 * 7)
    stages = read(tmp_path / "out", "stages")
    steps = stages.groupby("arm")["step"].apply(lambda s: sorted(set(s))).to_dict()
    assert steps == {"start": [0], "random": [1, 2], "complexity": [1, 2], "own": [0, 1]}
    growth = pd.read_parquet(tmp_path / "out" / "growth").set_index(["arm", "repeat", "step"])
    for repeat in range(2):
        start = Network.from_json(stages[(stages.arm == "start") & (stages.repeat == repeat)].network_json.iloc[0])
        for arm in ("random", "complexity"):  # step 1 grew the start arm's trained network of the same repeat
            assert growth.loc[(arm, repeat, 1), "complexity_before"] == pytest.approx(float(getattr(network_complexity(start), "value", network_complexity(start))))
    assert not (tmp_path / "out" / "stages" / part_name("random", 0, 0)).exists()


def test_same_results_with_one_and_two_workers_and_after_a_resume(tmp_path):
    config = load_pipeline(str(pipeline(tmp_path)))
    run_pipeline(config, tmp_path / "one", LocalExecutor(workers=1))
    run_with(LocalExecutor(workers=2), config, tmp_path / "two")
    # an interrupted run: the start arm done, one shared lineage half done, the other not begun
    for part in (tmp_path / "two").glob("*/*.parquet"):
        if part.name.startswith("complexity-") or part.name in {part_name("random", 1, 2), part_name("own", 0, 0), part_name("own", 0, 1)}:
            part.unlink()
    again = run_pipeline(config, tmp_path / "two", LocalExecutor(workers=1))
    assert again.resumed and again.ran == 4 + 1 + 2
    for table in ("stages", "generations", "growth"):
        pd.testing.assert_frame_equal(read(tmp_path / "one", table), read(tmp_path / "two", table))


def test_a_rerun_start_stage_does_not_submit_stages_its_lineages_already_passed(tmp_path):
    config = load_pipeline(str(pipeline(tmp_path)))
    reference, out = tmp_path / "reference", tmp_path / "out"
    run_pipeline(config, reference, LocalExecutor(workers=1))
    run_pipeline(config, out, LocalExecutor(workers=1))
    (out / "generations" / part_name("start", 0, 0)).write_bytes(b"PAR1 not parquet")  # start r0 runs again
    (out / "stages" / part_name("random", 0, 2)).unlink()  # random r0 has step 1 and needs step 2
    again = run_pipeline(config, out, LocalExecutor(workers=1), stream=io.StringIO())
    assert again.ran == 2  # start r0 and random r0 step 2, each once
    for table in ("stages", "generations", "growth"):
        pd.testing.assert_frame_equal(read(reference, table), read(out, table))


def test_the_report_shows_the_shared_start_as_each_lineages_step_0(tmp_path):
    out = tmp_path / "out"
    run_pipeline(load_pipeline(str(pipeline(tmp_path))), out, LocalExecutor(workers=1))
    run = load_run(out)
    assert run.stages_read == 14 and not run.missing_stages
    start = run.stages[run.stages.arm == "start"].set_index("repeat")["final_fitness"]
    for arm in ("random", "complexity"):
        mine = run.stages[(run.stages.arm == arm) & (run.stages.step == 0)].set_index("repeat")["final_fitness"]
        pd.testing.assert_series_equal(mine, start)
        assert len(run.generations[(run.generations.arm == arm) & (run.generations.step == 0)]) == 2 * 3
    report = make_report(out, figures=False, routes=False)
    text = to_markdown(report.doc, out)
    assert "random continues from start's trained networks (start_from)" in text
    assert "14 finished stages read" in text
    for c in report.tests.steps:  # complexity vs random at steps 1 and 2: paired by repeat, as scipy computes it
        assert c.paired_by == "start" and c.n_pairs == 2
        st = run.stages.set_index(["arm", "step", "repeat"])["final_fitness"]
        a, b = st.loc[("complexity", c.a[1])].sort_index(), st.loc[("random", c.b[1])].sort_index()
        if c.paired is not None:
            assert c.paired.p == pytest.approx(sps.ttest_rel(a, b).pvalue, rel=1e-9)
            assert "paired by repeat (both lineages of a repeat grow start's trained network; 2 pairs)" in text
    assert any(c.paired is not None for c in report.tests.steps)
    assert "paired p (Holm)" in text


def test_a_partial_shared_run_lists_each_missing_stage_once_and_drives_each_controller_once(tmp_path):
    out = tmp_path / "out"
    run_pipeline(load_pipeline(str(pipeline(tmp_path))), out, LocalExecutor(workers=1))
    for arm, step in (("start", 0), ("random", 1), ("random", 2), ("complexity", 2)):
        (out / "stages" / part_name(arm, 1, step)).unlink()  # repeat 1: complexity has step 1 only
    run = load_run(out)
    assert sorted(run.missing_stages) == [("complexity", 1, 2), ("random", 1, 1), ("random", 1, 2), ("start", 1, 0)]
    finals = final_stages(run)
    assert len(finals) == len(set(finals["network_json"]))  # no controller twice under two arms
    assert sorted(zip(finals["arm"], finals["repeat"], finals["step"])) == [
        ("complexity", 0, 2), ("complexity", 1, 1), ("own", 0, 1), ("own", 1, 1), ("random", 0, 2), ("start", 0, 0)]
    (out / "manifest.json").unlink()
    run = load_run(out)
    assert any("growth arm(s) complexity, random have no step-0 stage" in note for note in run.notes)


@pytest.mark.parametrize("change, message", [
    (('start_from = "start"\n[[arms]]\nname = "own"', 'start_from = "nope"\n[[arms]]\nname = "own"'),
     r"arms\[2\] \(complexity\)\.start_from: no arm named 'nope'"),
    (('start_from = "start"\n[[arms]]\nname = "own"', 'start_from = "random"\n[[arms]]\nname = "own"'),
     r"arm 'random' is a growth arm; start_from needs an arm that only trains a topology"),
    (('name = "start"\ntopology = "start.json"', 'name = "start"\ntopology = "other.json"'),
     r"arm 'start' trains topology .*other.json"),
    (('name = "start"\ntopology = "start.json"', 'name = "start"\ntopology = "start.json"\nstart_from = "own"'),
     r"arms\[0\] \(start\)\.start_from: only arms with a 'strategy' take 'start_from'"),
    (('steps = 2\nstart_from = "start"\n[[arms]]\nname = "own"', 'steps = 0\nstart_from = "start"\n[[arms]]\nname = "own"'),
     r"complexity\)\.steps must be >= 1 with start_from \(step 0 is the other arm's stage"),
    (('start_from = "start"\n[[arms]]\nname = "own"', 'start_from = "complexity"\n[[arms]]\nname = "own"'),
     r"complexity\)\.start_from: names this arm itself"),
])
def test_bad_start_from_is_refused_with_the_key_named(tmp_path, change, message):
    old, new = change
    assert PIPELINE.count(old) == 1
    with pytest.raises(ConfigError, match=message):
        load_pipeline(str(pipeline(tmp_path, PIPELINE.replace(old, new))))


def test_a_subset_of_arms_must_include_the_arm_a_lineage_starts_from(tmp_path):
    path = str(pipeline(tmp_path))
    with pytest.raises(ConfigError, match=r"arm 'random' continues from arm 'start'.* --arms start,random"):
        load_pipeline(path, arms=["random"])
    subset = load_pipeline(path, arms=["start", "random"])
    assert [a.name for a in subset.arms] == ["start", "random"]


def test_a_preset_can_switch_start_from_off(tmp_path):
    text = PIPELINE + '[presets.own]\narms.random = { start_from = false }\narms.complexity = { start_from = false }\n'
    own = load_pipeline(str(pipeline(tmp_path, text)), preset="own")
    assert [a.start_from for a in own.arms] == [None] * 4 and [a.stages for a in own.arms] == [1, 3, 3, 2]
    table1 = {p: load_pipeline("table1", preset=p) for p in ("paper", "own-start")}
    assert [a.name for a in table1["paper"].arms if a.start_from == "start"] == ["random", "complexity"]
    assert sum(a.stages for a in table1["paper"].arms) == 10 and sum(a.stages for a in table1["own-start"].arms) == 12


def test_start_from_is_part_of_the_config_hash_and_absent_from_configs_without_it(tmp_path):
    shared = load_pipeline(str(pipeline(tmp_path)))
    plain = load_pipeline(str(pipeline(tmp_path, PIPELINE.replace('start_from = "start"\n', ""))))
    assert shared.config_hash != plain.config_hash
    assert all("start_from" not in arm for arm in plain.to_dict()["arms"])
