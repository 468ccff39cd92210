"""`ncframe report DIR DIR2 ... --out OUT`: one report from the arms of one experiment run in parts
(xor task, real pipeline runs through the command line, real Parquet)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from ncframe.cli import main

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
    """The whole run, and the same experiment in three parts (`start` in two of them)."""
    root = tmp_path_factory.mktemp("combine")
    path = pipeline(root)
    return {
        "path": path,
        "whole": pipeline_run(path, root / "whole"),
        "a": pipeline_run(path, root / "a", "--arms", "start,random"),
        "b": pipeline_run(path, root / "b", "--arms", "start,complexity"),
        "c": pipeline_run(path, root / "c", "--arms", "own"),
        "other_seed": pipeline_run(path, root / "other-seed", "--arms", "own", "--seed", "12"),
        "other_trainer": pipeline_run(path, root / "other-trainer", "--arms", "own", "--generations", "3"),
    }


def table(folder: Path, name: str) -> pd.DataFrame:
    frame = pd.read_csv(folder / name)
    return frame.sort_values(list(frame.columns[:2])).reset_index(drop=True)


def test_the_parts_give_the_whole_runs_table1_and_tests(runs, tmp_path):
    whole = report(str(runs["whole"]))
    assert whole.exit_code == 0, whole.output
    out = tmp_path / "combined"
    combined = report(str(runs["a"]), str(runs["b"]), str(runs["c"]), "--out", str(out))
    assert combined.exit_code == 0, combined.output
    pd.testing.assert_frame_equal(table(out, "table1.csv"), table(runs["whole"], "table1.csv"))
    pd.testing.assert_frame_equal(table(out, "tests.csv"), table(runs["whole"], "tests.csv"))
    doc = json.loads(combined.stdout)
    assert [s["arms"] for s in doc["sources"]] == [["start", "random"], ["start", "complexity"], ["own"]]
    assert doc["sources"][1]["taken_from_an_earlier_folder"] == ["start"]
    assert any("arm `start` is in" in p and "same stages: used once" in p for p in doc["problems"])
    md = (out / "report.md").read_text()
    assert "3 run folders combined" in md and f"--arms start,complexity --out {runs['b']}" in md
    assert f"ncframe report {runs['a']} {runs['b']} {runs['c']} --out {out}" in md
    assert not (runs["a"] / "report.md").exists()  # the runs' folders are only read


def test_some_arms_of_a_folder(runs, tmp_path):
    out = tmp_path / "combined"
    result = report(f"{runs['whole']}:start,random,complexity", str(runs["c"]), "--out", str(out))
    assert result.exit_code == 0, result.output
    pd.testing.assert_frame_equal(table(out, "table1.csv"), table(runs["whole"], "table1.csv"))
    doc = json.loads(result.stdout)
    assert doc["sources"][0]["arms"] == ["start", "random", "complexity"]
    assert f"{runs['whole']}:start,random,complexity {runs['c']} --out" in (out / "report.md").read_text()
    only_random = report(f"{runs['a']}:random", "--out", str(tmp_path / "random"))  # its step 0 is start's stage
    assert only_random.exit_code == 0, only_random.output
    reproduce = (tmp_path / "random" / "report.md").read_text()
    assert f"--arms random,start --out {runs['a']}" in reproduce  # the pipeline refuses random without start


@pytest.mark.parametrize("case, message", [
    ("other_trainer", "ran another experiment than .*: its trainer_settings is"),
    ("other_seed", "arm own is in .* and in .* with different results; give each arm once"),
])
def test_folders_of_another_experiment_or_other_results_are_refused(runs, tmp_path, case, message):
    out = tmp_path / "combined"
    result = report(str(runs["c"]), str(runs[case]), "--out", str(out))
    assert result.exit_code != 0 and re.search(message, result.output), result.output
    assert not out.exists()  # a refusal leaves nothing behind


def test_bad_combinations_are_refused_with_what_to_do(runs, tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    a, c = str(runs["a"]), str(runs["c"])
    for args, message in [
        ([a, c], "name a folder of its own for their combined report with --out OUT"),
        ([a, c, "--out", a], "is one of the run folders"),
        ([a, c, "--out", str(runs["b"])], "holds a run"),
        ([a, c, "--out", str(tmp_path / "mine")], "holds files a report does not write (notes.txt)"),
        ([a, a, "--out", str(tmp_path / "x")], "given twice"),
        ([f"{a}:nope", "--out", str(tmp_path / "x")], "has no arm nope; its arms: start, random"),
        ([f"{a}:random,", "--out", str(tmp_path / "x")], "no empty names"),
        ([a, str(tmp_path / "missing"), "--out", str(tmp_path / "x")], "does not exist"),
        ([a, c, "--out", ""], "is empty"),
    ]:
        result = report(*args)
        assert result.exit_code != 0 and message in result.output, (args, result.output)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep" and not (tmp_path / "x").exists()
    again = tmp_path / "again"
    for _ in range(2):  # a folder an earlier combined report wrote takes the next one
        result = report(a, c, "--out", str(again))
        assert result.exit_code == 0, result.output
