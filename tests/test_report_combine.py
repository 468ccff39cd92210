"""`ncframe report DIR DIR2 ... --out OUT`: one report from the arms of one experiment run in parts
(xor task, real pipeline runs through the command line, real Parquet)."""

from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from ncframe.cli import main
from ncframe.pipeline.dataset import part_name

from test_start_from import pipeline


def pipeline_run(path: Path, out: Path, *args: str) -> Path:
    result = CliRunner().invoke(main, ["pipeline", str(path), "--out", str(out), "--workers", "1", "--no-report",
                                       *args])
    assert result.exit_code == 0, result.output
    return out


def report(*args: str):
    return CliRunner().invoke(main, ["report", *args, "--no-figures", "--no-routes", "--json"])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The whole run, the same experiment in three parts (`start` in two of them), and runs that differ."""
    root = tmp_path_factory.mktemp("combine")
    path = pipeline(root)
    folders = {
        "path": path,
        "whole": pipeline_run(path, root / "whole"),
        "a": pipeline_run(path, root / "a", "--arms", "start,random"),
        "b": pipeline_run(path, root / "b", "--arms", "start,complexity"),
        "c": pipeline_run(path, root / "c", "--arms", "own"),
        "b_other_seed": pipeline_run(path, root / "b other seed", "--arms", "start,complexity", "--seed", "12"),
        "a_more_repeats": pipeline_run(path, root / "a3", "--arms", "start,random", "--repeats", "3"),
        "other_trainer": pipeline_run(path, root / "other-trainer", "--arms", "own", "--generations", "3"),
    }
    assert report(str(folders["whole"])).exit_code == 0  # the whole run's own Table 1, to compare with
    return folders


def table(folder: Path, name: str) -> pd.DataFrame:
    frame = pd.read_csv(folder / name)
    return frame.sort_values(list(frame.columns[:2])).reset_index(drop=True)


def reproduce_lines(markdown: str) -> list[str]:
    block = markdown.split("## Reproduce", 1)[1].split("```")[1]
    return [line for line in block.strip().splitlines() if line]


def test_the_parts_give_the_whole_runs_table1_and_tests(runs, tmp_path):
    out = tmp_path / "combined"
    combined = report(str(runs["a"]) + "/", str(runs["b"]), str(runs["c"]), "--out", str(out))
    assert combined.exit_code == 0, combined.output
    pd.testing.assert_frame_equal(table(out, "table1.csv"), table(runs["whole"], "table1.csv"))
    pd.testing.assert_frame_equal(table(out, "tests.csv"), table(runs["whole"], "tests.csv"))
    doc = json.loads(combined.stdout)
    assert [s["arms"] for s in doc["sources"]] == [["start", "random"], ["start", "complexity"], ["own"]]
    assert doc["sources"][1]["taken_from_an_earlier_folder"] == ["start"]
    assert any("arm `start` is in" in n and "same stages: used once" in n for n in doc["combination"])
    assert any("paired by repeat" in n for n in doc["combination"]) and not doc["problems"]
    assert not any("used here" in n for n in doc["combination"])  # every arm of each folder is used
    md = (out / "report.md").read_text()
    assert "3 run folders combined" in md and "How they combine:" in md
    assert not (runs["a"] / "report.md").exists()  # the runs' folders are only read


def test_the_reproduce_commands_run(runs, tmp_path):
    """Each printed command is accepted as it stands: the folders were made with --arms, --seed, --repeats."""
    out = tmp_path / "combined"
    result = CliRunner().invoke(main, ["report", str(runs["a_more_repeats"]), str(runs["c"]), "--out", str(out),
                                       "--no-figures", "--no-routes"])
    assert result.exit_code == 0, result.output
    lines = reproduce_lines((out / "report.md").read_text())
    assert lines[0].endswith(f"--arms start,random --repeats 3 --out {shlex.quote(str(runs['a_more_repeats']))}")
    single = CliRunner().invoke(main, ["report", str(runs["b_other_seed"]), "--no-figures", "--no-routes"])
    assert single.exit_code == 0, single.output
    lines += reproduce_lines((runs["b_other_seed"] / "report.md").read_text())[:1]
    assert "--seed 12" in lines[-1] and "'" in lines[-1]  # the folder's name holds a space: quoted
    for line in lines:
        if line.startswith("ncframe pipeline"):
            again = CliRunner().invoke(main, shlex.split(line)[1:] + ["--no-report", "--workers", "1"])
            assert again.exit_code == 0 and "nothing to run" in again.output, (line, again.output)


def test_some_arms_of_a_folder(runs, tmp_path):
    out = tmp_path / "combined"
    result = report(f"{runs['whole']}:start,random,complexity", str(runs["c"]), "--out", str(out))
    assert result.exit_code == 0, result.output
    pd.testing.assert_frame_equal(table(out, "table1.csv"), table(runs["whole"], "table1.csv"))
    doc = json.loads(result.stdout)
    assert doc["sources"][0]["arms"] == ["start", "random", "complexity"]
    md = (out / "report.md").read_text()
    assert f"{runs['whole']}:start,random,complexity {runs['c']} --out" in md
    assert f"ncframe pipeline {runs['path']} --out {runs['whole']}" in md  # the folder's own run, all its arms
    only_random = report(f"{runs['a']}:random", "--out", str(tmp_path / "random"))  # its step 0 is start's stage
    assert only_random.exit_code == 0, only_random.output
    assert any("only random is used here" in n for n in json.loads(only_random.stdout)["combination"])
    designs = report(f"{runs['a']}:random", f"{runs['whole']}:own", "--out", str(tmp_path / "designs"))
    assert designs.exit_code == 0, designs.output
    assert any("start differently (random continues from start's networks, own trains its own step 0): comparing "
               "them compares the two designs too" in n for n in json.loads(designs.stdout)["combination"])


def test_lineages_must_grow_the_same_start_networks(runs, tmp_path):
    """Another root seed trains other start networks: its lineage cannot sit beside (or be paired with) these."""
    out = tmp_path / "combined"
    result = report(str(runs["a"]), f"{runs['b_other_seed']}:complexity", "--out", str(out))
    assert result.exit_code != 0 and "are different start networks (r0, r1 differ (in final_fitness, training_best_fitness, network_json))" in result.output, result.output
    assert "take them from folders of the same root seed" in result.output and not out.exists()
    start_first = report(f"{runs['a']}:start", f"{runs['b_other_seed']}:complexity", "--out", str(out))
    assert start_first.exit_code != 0 and "are different start networks" in start_first.output, start_first.output
    same = report(f"{runs['a']}:start", f"{runs['b']}:complexity", "--out", str(out))
    assert same.exit_code == 0, same.output
    # A folder with more repeats (or a partial run) shares the repeats both have: those start networks agree.
    more = report(f"{runs['a_more_repeats']}:random", f"{runs['b']}:start,complexity", "--out", str(tmp_path / "more"))
    assert more.exit_code == 0, more.output


@pytest.mark.parametrize("case, message", [
    ("other_trainer", "ran another experiment than .*: its trainer_settings is"),
    ("a_more_repeats", r"arm start is in .* \(root seed 11, 2 repeats\) and in .* \(root seed 11, 3 repeats\) with "
                       r"different stages \(r2s0 only in the second\); give it once: take the other arms"),
])
def test_folders_of_another_experiment_or_other_results_are_refused(runs, tmp_path, case, message):
    out = tmp_path / "combined"
    first = runs["c"] if case == "other_trainer" else runs["a"]
    result = report(str(first), str(runs[case]), "--out", str(out))
    assert result.exit_code != 0 and re.search(message, result.output), result.output
    assert not out.exists()  # a refusal leaves nothing behind


def test_bad_combinations_are_refused_with_what_to_do(runs, tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    a, c = str(runs["a"]), str(runs["c"])
    for args, message in [
        ([a, c], "name a folder of its own for their combined report with --out OUT"),
        ([f"{a}:random"], "name a folder for it with --out OUT"),
        ([a, c, "--out", a], "is a run folder"),
        ([a, c, "--out", str(runs["a"] / "combined")], "is inside a run folder"),
        ([a, c, "--out", str(runs["b"])], "is a run folder"),
        ([a, c, "--out", str(tmp_path / "mine")], "holds files a report does not write (notes.txt)"),
        ([a, a, "--out", str(tmp_path / "x")], "given twice"),
        ([f"{a}:nope", "--out", str(tmp_path / "x")], "has no arm nope; its arms: start, random"),
        ([f"{a}:random,", "--out", str(tmp_path / "x")], "no empty names"),
        ([a, str(tmp_path / "missing"), "--out", str(tmp_path / "x")], "does not exist"),
        ([a, c, "--out", ""], "is empty"),
        ([a, str(runs["b"]), "--out", str(tmp_path / "x"), "--compare", "x:y"], "give two different growth arms"),
    ]:
        result = report(*args)
        assert result.exit_code != 0 and message in result.output, (args, result.output)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep" and not (tmp_path / "x").exists()
    assert not (runs["a"] / "combined").exists()


def test_a_folder_of_the_users_own_report_files_is_refused_and_left_as_it_was(runs, tmp_path):
    """Files named like a report's, or in its figures/ and routes/, that no ncframe report wrote stay untouched."""
    a, c = str(runs["a"]), str(runs["c"])
    mine = tmp_path / "paper"
    (mine / "figures").mkdir(parents=True)
    (mine / "figures" / "diagram.pdf").write_text("mine")
    (mine / "report.md").write_text("my draft")
    result = report(a, c, "--out", str(mine))
    assert result.exit_code != 0 and "holds files a report does not write (figures/diagram.pdf)" in result.output
    (mine / "figures" / "diagram.pdf").unlink()
    result = report(a, c, "--out", str(mine))  # only a report.md, but no report.json says a report wrote it
    assert result.exit_code != 0 and "holds report files that no `ncframe report` wrote there" in result.output
    assert (mine / "report.md").read_text() == "my draft" and sorted(p.name for p in mine.iterdir()) == [
        "figures", "report.md"]


def test_an_interrupted_combined_report_can_be_written_again(runs, tmp_path):
    """A report killed after its first figures (before report.json) left its mark: the same command goes on; a
    temporary the kill left is no obstacle either."""
    a, c = str(runs["a"]), str(runs["c"])
    out = tmp_path / "again"
    assert report(a, c, "--out", str(out)).exit_code == 0
    for name in ("report.json", "report.md", "table1.csv", "table1.tex", "tests.csv"):
        (out / name).unlink()  # as if killed while drawing the figures
    (out / "figures").mkdir()
    (out / "figures" / ".fig7_learning_curves.png.999.tmp").write_bytes(b"half a figure")
    result = report(a, c, "--out", str(out))
    assert result.exit_code == 0, result.output
    assert (out / "report.json").is_file()


def test_a_rewritten_combined_report_leaves_nothing_of_the_last_one(runs, tmp_path):
    out = tmp_path / "again"
    first = CliRunner().invoke(main, ["report", str(runs["a"]), str(runs["c"]), "--out", str(out), "--format", "html",
                                      "--no-routes"])
    assert first.exit_code == 0, first.output
    assert (out / "report.html").exists() and any((out / "figures").iterdir())
    second = report(str(runs["a"]), str(runs["c"]), "--out", str(out))  # md only, no figures
    assert second.exit_code == 0, second.output
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["report.json", "report.md", "table1.csv", "table1.tex",
                                                     "tests.csv"]


def test_what_other_arms_lack_is_not_said_of_the_arms_taken(runs, tmp_path):
    broken = tmp_path / "b"
    shutil.copytree(runs["b"], broken)
    (broken / "stages" / part_name("complexity", 0, 1)).write_bytes(b"PAR1 not parquet")
    taken = report(f"{broken}:start", str(runs["c"]), "--out", str(tmp_path / "start"))
    assert taken.exit_code == 0, taken.output
    doc = json.loads(taken.stdout)
    assert not doc["corrupted"] and not doc["missing_stages"] and doc["finished"]
    whole = report(str(broken), str(runs["c"]), "--out", str(tmp_path / "whole"))
    assert whole.exit_code == 0, whole.output
    assert [c["path"] for c in json.loads(whole.stdout)["corrupted"]] == [
        str(broken / "stages" / part_name("complexity", 0, 1))]


def test_an_arms_strategy_settings_are_compared_only_where_the_arm_is_taken(runs, tmp_path):
    other = tmp_path / "b"
    shutil.copytree(runs["b"], other)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["resolved_settings"]["strategies"]["complexity"]["max_attempts"] = 7  # as if its default had changed
    (other / "manifest.json").write_text(json.dumps(manifest))
    start_only = report(f"{other}:start", str(runs["a"]), "--out", str(tmp_path / "start-only"))
    assert start_only.exit_code == 0, start_only.output
    assert not any("resolved settings differ" in n for n in json.loads(start_only.stdout)["combination"]), \
        json.loads(start_only.stdout)["combination"]
    both = report(str(other), f"{runs['whole']}:start,complexity", "--out", str(tmp_path / "both"))
    assert both.exit_code == 0, both.output
    assert any(n.startswith("arm complexity's strategy's resolved settings differ") and "max_attempts 7" in n
               for n in json.loads(both.stdout)["combination"])
