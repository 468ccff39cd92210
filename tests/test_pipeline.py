"""The pipeline machinery on a fast task (xor): config checks, determinism, resume, atomic parts."""

from __future__ import annotations

import io
import json
import re
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import ClassVar

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from ncframe import hookimpl, layered_network, plugins
from ncframe.api import GrowthResult, GrowthStrategy
from ncframe.cli import main
from ncframe.fingerprint import NCFRAME_SOURCE
from ncframe.errors import ConfigError
from ncframe.dask_executor import DaskExecutor
from ncframe.executors import LocalExecutor
from ncframe.pipeline import load_pipeline, run_pipeline
from ncframe.pipeline.schema import NONDETERMINISTIC_COLUMNS, TABLES

PIPELINE = """
[pipeline]
name = "xortest"
task = "xor"
trainer = "ga"
repeats = {repeats}
seed = 7

[trainer]
population = 8
generations = {generations}
final_episodes = 2

[[arms]]
name = "fixed"
topology = "xor.json"

[[arms]]
name = "wide"
topology = "wide.json"

[presets.tiny]
trainer = {{ generations = 1 }}
"""


def write_pipeline(folder: Path, *, repeats: int = 2, generations: int = 3, text: str | None = None) -> Path:
    layered_network(3, [2], 1).save(folder / "xor.json")
    layered_network(3, [4], 1).save(folder / "wide.json")
    path = folder / "xortest.toml"
    path.write_text(text or PIPELINE.format(repeats=repeats, generations=generations))
    return path


def read(out: Path, table: str) -> pd.DataFrame:
    frame = pd.read_parquet(out / table)
    frame = frame.drop(columns=NONDETERMINISTIC_COLUMNS.get(table, []))
    return frame.sort_values(["arm", "repeat", "step"] + (["generation"] if table == "generations" else []))\
        .reset_index(drop=True)


def run_with(executor, config, out: Path):
    """Run ``config`` into ``out`` on ``executor``, closing it afterwards."""
    try:
        return run_pipeline(config, out, executor)
    finally:
        executor.close()


def test_runs_write_every_stage_and_a_manifest(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    summary = run_pipeline(config, tmp_path / "out", LocalExecutor(workers=1))
    assert (summary.total_stages, summary.ran, summary.skipped) == (4, 4, 0)
    stages = read(tmp_path / "out", "stages")
    assert list(stages["arm"]) == ["fixed", "fixed", "wide", "wide"]
    assert stages["final_fitness"].notna().all() and (stages["hidden"] == [2, 2, 4, 4]).all()
    gens = read(tmp_path / "out", "generations")
    assert len(gens) == 4 * 4  # generation 0 plus 3 bred generations per stage
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["config_hash"] == config.config_hash and manifest["finished"]
    assert manifest["versions"]["ncframe"] and manifest["versions"]["numba"] and manifest["root_seed"] == 7
    machine = manifest["platform"]
    assert machine["processor"] and machine["cpus"] >= 1 and machine["blas"]  # what decides results' last bits
    assert machine["numpy_simd"] is None or all(isinstance(name, str) for name in machine["numpy_simd"])
    assert machine["cpu_flags"] is None or set(machine["cpu_flags"]) <= {"sse4_2", "avx", "avx2", "fma", "avx512f"}
    assert isinstance(machine["numerics_env"], dict) and "llvmlite" in manifest["versions"]
    session = manifest["sessions"][-1]
    assert session["cpu_flags"] == machine["cpu_flags"] and session["numerics_env"] == machine["numerics_env"]
    import hashlib  # each topology file's text, as read: the run can be made again if the file moves or changes

    for arm in manifest["config"]["arms"]:
        text = manifest["topology_files"][arm["name"]]
        assert text == (tmp_path / arm["topology"]).read_text()
        assert hashlib.sha256(text.encode()).hexdigest() == arm["topology_sha256"]
    for table in ("stages", "generations"):
        for part in (tmp_path / "out" / table).glob("*.parquet"):
            assert pq.read_schema(part).equals(TABLES[table], check_metadata=False)


def test_same_results_with_one_worker_two_workers_and_dask(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    run_pipeline(config, tmp_path / "one", LocalExecutor(workers=1))
    run_with(LocalExecutor(workers=2), config, tmp_path / "two")
    run_with(DaskExecutor(workers=2), config, tmp_path / "dask")
    for table in ("stages", "generations"):
        one = read(tmp_path / "one", table)
        pd.testing.assert_frame_equal(one, read(tmp_path / "two", table))
        pd.testing.assert_frame_equal(one, read(tmp_path / "dask", table))


def test_a_dask_worker_with_two_threads_gives_the_same_results(tmp_path):
    """`dask worker ADDR` starts one thread per core: two racecar stages of one arm then run at once in one
    process, and must not share a simulator (its MuJoCo batch). xor's simulator keeps no state: racecar here."""
    from distributed import LocalCluster

    config = load_pipeline("table1", preset="smoke", arms=["start", "benchmark1"])
    run_pipeline(config, tmp_path / "one", LocalExecutor(workers=1))
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                      dashboard_address=None, scheduler_kwargs={"dashboard_address": ":0"}) as cluster:
        run_with(DaskExecutor(scheduler=cluster.scheduler_address), config, tmp_path / "threads")
    for table in ("stages", "generations"):
        pd.testing.assert_frame_equal(read(tmp_path / "one", table), read(tmp_path / "threads", table))


def test_resume_skips_finished_stages_and_refuses_other_configs(tmp_path):
    path = write_pipeline(tmp_path)
    out = tmp_path / "out"
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1))
    before = {p: p.stat().st_mtime_ns for p in (out / "stages").glob("*.parquet")}
    again = run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1))
    assert (again.resumed, again.ran, again.skipped) == (True, 0, 4)
    assert before == {p: p.stat().st_mtime_ns for p in (out / "stages").glob("*.parquet")}
    other = load_pipeline(str(path), overrides={"pipeline.repeats": 3})
    with pytest.raises(ConfigError, match="holds a run of a different config .*differs in repeats: 2 there, 3 here"):
        run_pipeline(other, out, LocalExecutor(workers=1))
    assert before == {p: p.stat().st_mtime_ns for p in (out / "stages").glob("*.parquet")}
    longer = load_pipeline(str(path), overrides={"trainer.generations": 4})  # one key of a table: named, not the table
    with pytest.raises(ConfigError, match="differs in trainer_settings.generations: 3 there, 4 here"):
        run_pipeline(longer, out, LocalExecutor(workers=1))
    fresh = run_pipeline(other, out, LocalExecutor(workers=1), fresh=True)
    assert (fresh.ran, fresh.total_stages) == (6, 6)


def test_the_manifest_records_every_session_and_warns_when_code_or_machine_changed(tmp_path):
    path = write_pipeline(tmp_path)
    out = tmp_path / "out"
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=io.StringIO())
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["code"].keys() == {"commit", "dirty", "source"} and len(manifest["sessions"]) == 1
    assert manifest["code"]["source"] == NCFRAME_SOURCE  # names the code without git too
    from ncframe.pipeline.dataset import describe_code
    assert describe_code({"commit": "a" * 40, "dirty": True, "source": "0123456789abcdef"}) == (
        "commit `aaaaaaaaaaaa` with uncommitted changes (source `0123456789abcdef`)")  # edits told apart
    here = manifest["sessions"][0]
    assert here["processor"] == manifest["platform"]["processor"] and here["blas"] == manifest["platform"]["blas"]
    assert (here["executor"], here["workers"]) == ("local", 1)  # a resume may run on another executor
    done = io.StringIO()  # a finished run: nothing to run, no session added
    (out / "figures").mkdir()
    (out / "figures" / ".fig9_route_poor.png.x1y2z3.tmp").write_bytes(b"")  # a report killed while writing
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=done)
    assert "nothing to run" in done.getvalue()
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert not list((out / "figures").iterdir())  # removed, as a resume with stages to run removes them
    quiet = io.StringIO()
    _drop_one_stage(out)  # each resume below has a stage to run
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=quiet)
    assert "warning" not in quiet.getvalue()  # the same source files (edited or not), the same machine
    # As if the first session had run from other code on another CPU:
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["sessions"][-1].update(code={"commit": "0" * 40, "dirty": False}, processor="Some Other CPU")
    manifest["sessions"][-1]["versions"]["numpy"] = "0.0.1"  # as if another numpy (or plugin) had run
    (out / "manifest.json").write_text(json.dumps(manifest))
    loud = io.StringIO()
    _drop_one_stage(out)
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=loud)
    assert "processor Some Other CPU ->" in loud.getvalue() and "numpy 0.0.1 ->" in loud.getvalue()
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["sessions"][-1]["numerics_env"] = {"OPENBLAS_CORETYPE": "Haswell"}  # as if run with other kernels
    del manifest["sessions"][-1]["versions"]["llvmlite"]  # as sessions before llvmlite was recorded: no warning
    (out / "manifest.json").write_text(json.dumps(manifest))
    kernels = io.StringIO()
    _drop_one_stage(out)
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=kernels)
    assert "numerics_env {'OPENBLAS_CORETYPE': 'Haswell'} ->" in kernels.getvalue()
    assert "llvmlite" not in kernels.getvalue()
    resolved = json.loads((out / "manifest.json").read_text())["resolved_settings"]
    assert resolved["trainer"]["crossover"] == 0.8 and resolved["strategies"] == {}  # defaults filled in
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["resolved_settings"]["trainer"]["sigma"] = 99.0  # as if the trainer's defaults had been others
    manifest["sessions"][-1]["resolved_settings"]["trainer"]["sigma"] = 99.0
    (out / "manifest.json").write_text(json.dumps(manifest))
    changed = io.StringIO()
    _drop_one_stage(out)
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=changed)
    assert "defaults the components filled in changed since the last session (trainer" in changed.getvalue()
    sessions = json.loads((out / "manifest.json").read_text())["sessions"]  # each session's own defaults
    assert sessions[-2]["resolved_settings"]["trainer"]["sigma"] == 99.0 != sessions[-1]["resolved_settings"]["trainer"]["sigma"]
    if here["code"]["commit"]:  # a git checkout (CI's clone is one)
        assert "ncframe commit 000000000000 ->" in loud.getvalue()
    sessions = json.loads((out / "manifest.json").read_text())["sessions"]
    assert len(sessions) == 5 and sessions[1]["processor"] == "Some Other CPU"  # one more: the kernels
    # As if the last session had run from a wheel install of other code (no git commit, another source digest):
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["sessions"][-1]["code"] = {"commit": None, "dirty": None, "source": "feedfacefeedface"}
    (out / "manifest.json").write_text(json.dumps(manifest))
    other = io.StringIO()
    _drop_one_stage(out)
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=other)
    assert "ncframe source `feedfacefeedface` (installed, no git commit) -> " in other.getvalue()
    assert f"source files feedfacefeedface -> {here['code']['source']}" in other.getvalue()
    # A manifest from before sessions were recorded cannot tell: said so.
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["sessions"]
    (out / "manifest.json").write_text(json.dumps(manifest))
    unknown = io.StringIO()
    _drop_one_stage(out)
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=unknown)
    assert "does not say which code made it" in unknown.getvalue()


def test_a_resume_on_edited_plugin_files_is_warned_about(tmp_path):
    """A plugin's version number stays when its files are edited: each session records their digest, and a resume
    on other files of a plugin the run uses says so."""
    text = PIPELINE.format(repeats=1, generations=2).replace(
        'name = "wide"', 'name = "wide"\nstrategy = "random"\nsteps = 1')
    path = write_pipeline(tmp_path, text=text)
    out = tmp_path / "out"
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=io.StringIO())
    manifest = json.loads((out / "manifest.json").read_text())
    sources = manifest["sessions"][-1]["plugin_sources"]
    assert len(sources["ncframe-growth-random"]) == 16  # the growth plugin the run uses, digested
    sources["ncframe-growth-random"] = "0123456789abcdef"
    (out / "manifest.json").write_text(json.dumps(manifest))
    loud = io.StringIO()
    _drop_one_stage(out)
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1), stream=loud)
    assert "ncframe-growth-random's source files 0123456789abcdef ->" in loud.getvalue()


def _drop_one_stage(out):
    sorted((out / "stages").glob("*.parquet"))[0].unlink()


def test_eta_prices_each_unfinished_stage_by_its_arms_measured_cost(tmp_path):
    from ncframe.pipeline.runner import _remaining_seconds

    config = load_pipeline(str(write_pipeline(tmp_path, repeats=4)))  # arms fixed, wide: one stage each
    assert _remaining_seconds(config, {}, {}, workers=2) is None  # nothing measured yet
    finished = {("fixed", 0, 0): "{}", ("wide", 0, 0): "{}"}
    costs = {("fixed", 0): [10.0], ("wide", 0): [100.0]}
    assert _remaining_seconds(config, finished, costs, workers=2) == (3 * 10.0 + 3 * 100.0) / 2
    # an arm not measured yet is priced at the median of everything measured
    assert _remaining_seconds(config, {("fixed", 0, 0): "{}"}, {("fixed", 0): [10.0]}, workers=1) == 3 * 10 + 4 * 10
    # one lineage left: the other worker cannot help, so the ETA is that stage's cost, not half of it
    all_but_one = {(arm, r, 0): "{}" for arm in ("fixed", "wide") for r in range(4) if (arm, r) != ("wide", 3)}
    assert _remaining_seconds(config, all_but_one, costs, workers=2) == 100.0
    lines = io.StringIO()
    run_pipeline(config, tmp_path / "out", LocalExecutor(workers=1), stream=lines)
    assert "ETA 0:00:00" in lines.getvalue().splitlines()[-1]


def test_chained_runs_go_on_with_a_lineage_at_once_and_the_default_runs_in_waves():
    from ncframe.api import Executor

    def follow(result):  # "a1" brings "a2", which brings "a3"
        return [result[0] + str(int(result[1]) + 1)] if result[0] == "a" and result[1] != "3" else []

    class Waves(Executor):
        name = "waves"

        def run(self, fn, items):
            return (fn(item) for item in items)

    assert list(LocalExecutor(workers=1).run_chained(str, ["a1", "b1", "c1"], follow)) == ["a1", "a2", "a3", "b1", "c1"]
    assert list(Waves().run_chained(str, ["a1", "b1", "c1"], follow)) == ["a1", "b1", "c1", "a2", "a3"]
    two = LocalExecutor(workers=2)
    try:
        assert sorted(two.run_chained(str, ["a1", "b1", "c1"], follow)) == ["a1", "a2", "a3", "b1", "c1"]
    finally:
        two.close()


def test_the_built_in_executors_pass_the_conformance_checker():
    from ncframe.testing import check_executor

    check_executor(LocalExecutor, workers=1)
    check_executor(LocalExecutor, workers=2)
    check_executor(DaskExecutor, workers=2)  # a real LocalCluster on 127.0.0.1


def test_interrupted_part_files_are_never_read(tmp_path):
    path = write_pipeline(tmp_path)
    out = tmp_path / "out"
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1))
    (out / "stages" / "fixed-r000-s0.parquet").unlink()  # as if killed before its commit mark
    half = out / "stages" / ".fixed-r000-s0.parquet.abc.tmp"
    half.write_bytes(b"PAR1 half a file")
    assert len(pd.read_parquet(out / "stages")) == 3  # readers skip hidden temporaries
    summary = run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1))
    assert (summary.ran, summary.skipped) == (1, 3) and not half.exists()


def test_kill_minus_nine_then_resume_equals_an_uninterrupted_run(tmp_path):
    path = write_pipeline(tmp_path, repeats=4, generations=150)
    reference = tmp_path / "reference"
    run_pipeline(load_pipeline(str(path)), reference, LocalExecutor(workers=1))
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "ncframe", "pipeline", str(path), "--out", str(out), "--workers", "1", "--no-report"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not list((out / "stages").glob("*.parquet")) and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list((out / "stages").glob("*.parquet")))
    assert 1 <= done < 8, "the kill should land mid-run; make the stages slower if this fails"
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for table in ("stages", "generations"):
        pd.testing.assert_frame_equal(read(reference, table), read(out, table))
    assert len(read(out, "stages")) == 8


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("[pipeline]", "[pipeline]\ncolour = 'red'"), r"pipeline: unknown key\(s\) \['colour'\]"),
        (('task = "xor"', 'task = "nosuchtask"'), r"unknown simulator 'nosuchtask'; known simulators: .*xor"),
        (("repeats = 2", "repeats = -1"), r"pipeline.repeats must be >= 1"),
        (('name = "fixed"', 'name = "fixed"\npaper_label = "Benchmark Netwrok 1"'),
         r"arms\[0\] \(fixed\).paper_label 'Benchmark Netwrok 1' names no row of the paper's Table 1; its rows: "
         r"Starting Topology, Benchmark Network 1"),
        (("repeats = 2", "repeats = 2\ndescription = 5"), r"pipeline.description must be a string"),
        (("repeats = 2", "repeats = 3000000000"), r"pipeline.repeats must be <= 100,000 \(every repeat's stages"),
        (("seed = 7", "seed = 100000000000000000000"), r"pipeline.seed must be <= 9,223,372,036"),
        (("generations = 3", "generations = -5"), r"trainer 'ga'.*generations"),
        (('topology = "xor.json"', 'topology = "xor.json"\nstrategy = "nosuch"'), r"arms\[0\] \(fixed\).strategy: unknown growth strategy 'nosuch'"),
        (('topology = "wide.json"', 'topology = "missing.json"'), r"arms\[1\] \(wide\).topology: cannot read network file"),
        (('name = "fixed"', 'name = "../escape"'), r"arms\[0\].name '../escape': an arm name becomes part of file names"),
        (('name = "fixed"', 'name = ".hidden"'), r"arms\[0\].name '.hidden'"),
        (('name = "fixed"', f'name = "{"a" * 65}"'), r"arms\[0\].name 'a{65}'.*at most 64"),  # a file name too long
        (('name = "xortest"', 'name = "../../elsewhere"'), r"pipeline.name '../../elsewhere': the name becomes"),
        (("[presets.tiny]", "[presets.broken]\ntrainer = { popsize = 2 }\n\n[presets.tiny]"),
         r"preset 'broken' \(checked with the rest of the file, although not used now\):.*popsize"),
        (('topology = "xor.json"', 'topology = "start"'),
         r"arms\[0\] \(fixed\).topology \(start\): simulator 'xor' needs a network with 3 inputs"),
        (('topology = "xor.json"', 'topology = "xor.json"\nstrategy_settings = { splits = 1 }'),
         r"arms\[0\] \(fixed\).strategy_settings: only arms with a 'strategy'"),
        (('name = "wide"', 'name = "wide"\nstrategy = "neat"\nevaluations = 200'),
         r"arms\[1\] \(wide\).topology: strategy 'neat' evolves the topology itself"),
        (('name = "wide"\ntopology = "wide.json"', 'name = "wide"\nstrategy = "neat"\nevaluations = "match_lineages"'),
         r"'match_lineages' is neither a positive integer nor 'match_lineage'"),
        (("seed = 7", "seed = 7\ndefault_preset = ['tiny']"), r"pipeline.default_preset must be a preset name"),
        (('name = "wide"', 'name = "wide"\nstrategy = "random"\nsteps = 1\nevaluations = 100'),
         r"arms\[1\] \(wide\).evaluations: strategy 'random' grows a network that the trainer trains"),
    ],
)
def test_bad_pipeline_files_are_refused_before_anything_runs(tmp_path, change, message):
    text = PIPELINE.format(repeats=2, generations=3).replace(*change, 1)
    path = write_pipeline(tmp_path, text=text)
    result = CliRunner().invoke(main, ["pipeline", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code != 0
    assert str(path) in result.output
    import re

    assert re.search(message, result.output), result.output
    assert not (tmp_path / "out").exists()


TINY_XOR = """{top}
[pipeline]
name = "shapes"
task = "xor"
repeats = 1
seed = 1
{trainer}
{arms}
[presets.tiny]
trainer = {{ generations = 1 }}
{preset}
"""


@pytest.mark.parametrize(("parts", "message"), [
    ({"top": "arms = 5", "arms": ""}, r"'arms' must be a non-empty list of \[\[arms\]\] tables, got int"),
    ({"top": "trainer = 5"}, r"trainer must be a table"),
    ({"name": '["fixed"]'}, r"arms\[0\].name must be a non-empty string, got \['fixed'\]"),
    ({"arm": 'strategy = "random"\nsteps = 9223372036854775807'},
     r"arms\[0\] \(fixed\).steps must be <= 1,000 \(every step is a stage planned before the first runs\)"),
    ({"preset": "description = 5"}, r"presets.tiny.description must be a string, got 5"),
    ({"trainer": "[trainer]\nfinal_episodes = 9223372036854775807"}, r"final_episodes"),
    ({"trainer": "[trainer]\ntournament = 100000000000"}, r"tournament"),
], ids=["arms-not-a-list", "trainer-not-a-table", "arm-name-a-list", "steps-huge", "preset-description",
        "final-episodes-huge", "tournament-huge"])
def test_malformed_shapes_and_huge_counts_are_refused_before_anything_runs(tmp_path, parts, message):
    """Shapes that a preset or --arms merged into crashed with a Python traceback; counts without a maximum
    ran out of memory planning stages, or failed in the first stage after the manifest was written."""
    layered_network(3, [2], 1).save(tmp_path / "xor.json")
    fields = {"top": "", "trainer": "", "name": '"fixed"', "arm": "", "preset": "", **parts}
    fields.setdefault("arms", f'[[arms]]\nname = {fields["name"]}\ntopology = "xor.json"\n{fields["arm"]}')
    path = tmp_path / "shapes.toml"
    path.write_text(TINY_XOR.format(**fields))
    result = CliRunner().invoke(main, ["pipeline", str(path), "--preset", "tiny", "--arms", "fixed", "--out",
                                       str(tmp_path / "out")])
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert re.search(message, result.output), result.output
    assert not (tmp_path / "out").exists()


def test_a_moved_project_folder_is_not_a_config_difference_but_the_real_one_is_named(tmp_path):
    """Topology paths are not part of the hash: a folder copied elsewhere differs in every arm's path, which the
    refusal listed first, hiding the real difference ("and 1 more")."""
    from ncframe.pipeline.dataset import config_difference

    old = load_pipeline(str(write_pipeline(tmp_path))).to_dict()
    moved = json.loads(json.dumps(old))
    for arm in moved["arms"]:
        arm["topology"] = "/elsewhere/" + Path(arm["topology"]).name
    moved["seed"] = 8
    assert config_difference(old, moved) == "differs in seed: 7 there, 8 here"


def test_a_recurrent_topology_is_refused_before_anything_runs(tmp_path):
    """The GA compiles feed-forward networks only: the trainer's check refuses the arm's file at load time,
    not its stage after the other arms' stages have run."""
    path = write_pipeline(tmp_path, text=PIPELINE.format(repeats=2, generations=3).replace("wide.json", "loop.json"))
    loop = json.loads(layered_network(3, [], 1).to_json())
    loop["feed_forward"] = False
    loop["connections"].append({"source": 3, "target": 3, "weight": 0.5, "enabled": True, "innovation": 9})
    (tmp_path / "loop.json").write_text(json.dumps(loop))
    result = CliRunner().invoke(main, ["pipeline", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code != 0
    assert f"arms[1] (wide).topology ({tmp_path / 'loop.json'}): this network is recurrent" in result.output, \
        result.output
    assert not (tmp_path / "out").exists()


def test_presets_overrides_and_listing(tmp_path):
    path = write_pipeline(tmp_path)
    assert load_pipeline(str(path), preset="tiny").trainer_settings["generations"] == 1
    assert load_pipeline(str(path), overrides={"trainer.generations": 9}).trainer_settings["generations"] == 9
    with pytest.raises(ConfigError, match="unknown preset 'huge'; presets in this file: tiny"):
        load_pipeline(str(path), preset="huge")
    listing = CliRunner().invoke(main, ["pipeline", "--list"])
    assert listing.exit_code == 0 and "table1" in listing.output and "smoke" in listing.output


def test_table1_smoke_preset_end_to_end_with_every_arm(tmp_path):
    """The real thing at a tiny budget: MuJoCo racecar, GA, growth plugins, NEAT, Parquet."""
    out = tmp_path / "smoke"
    result = CliRunner().invoke(
        main, ["pipeline", "table1", "--preset", "smoke", "--out", str(out), "--workers", "2", "--no-report", "--json"]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    config = load_pipeline("table1", preset="smoke")
    assert summary["stages_run"] == summary["stages_total"] == sum(a.stages for a in config.arms) * config.repeats
    stages = pd.read_parquet(out / "stages")
    assert set(stages["arm"]) == {"start", "benchmark1", "benchmark2", "random", "complexity", "neat"}
    for network_json in stages.groupby("arm")["network_json"].first():  # every arm's networks name the same inputs
        inputs = [n for n in json.loads(network_json)["neurons"] if n["kind"] == "input"]
        assert [n["label"] for n in inputs] == ["front", "left", "right", "speed", "steering"]
    growth = pd.read_parquet(out / "growth")
    assert set(growth["arm"]) == {"random", "complexity"} and set(growth["step"]) == {1, 2, 3}
    assert (stages["time"] > 0).all() and stages["reason"].notna().all()
    accepted = growth[(growth["arm"] == "complexity") & growth["accepted"]]
    assert (accepted["complexity_after"] > accepted["complexity_before"]).all()


def test_evolver_budget_is_checked_before_anything_runs(tmp_path):
    text = (Path(__file__).resolve().parents[1] / "pipelines" / "table1.toml").read_text()
    text = text.replace("arms.neat.strategy_settings = { population = 6, final_episodes = 1 }\n", "")
    path = tmp_path / "table1.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"arms\[5\] \(neat\).evaluations = 'match_lineage:4' = 4 lineage stage\(s\) "
                                          r"x trainer.generations 2 x trainer.population 4 = 32 episodes, too few for "
                                          r"strategy 'neat': .*NEAT generation of 150.*raise trainer.generations "
                                          r"\(--generations\) to at least 10 or leave this arm out \(--arms\)"):
        load_pipeline(str(path), preset="smoke")
    path.write_text(text.replace('evaluations = "match_lineage:4"', "evaluations = 100"))
    with pytest.raises(ConfigError, match=r"arms\[5\] \(neat\).evaluations \(100\): .*NEAT generation of 150"):
        load_pipeline(str(path), preset="smoke")


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "pipelines").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_every_shipped_pipeline_and_preset_validates(path):
    import tomllib

    presets = tomllib.loads(path.read_text())["presets"]
    for preset in presets:
        config = load_pipeline(str(path), preset=preset)
        assert config.arms and config.repeats >= 1
    paper = load_pipeline(str(path), preset="paper")
    assert paper.repeats == 15 and paper.trainer_settings["population"] == 25
    assert paper.trainer_settings["generations"] == 500


def test_a_subset_of_arms_gives_the_same_results_as_the_full_run(tmp_path):
    """Seeds come from arm names, not positions: `--arms wide` reproduces the full run's wide arm."""
    path = write_pipeline(tmp_path)
    run_pipeline(load_pipeline(str(path)), tmp_path / "full", LocalExecutor(workers=1))
    subset = load_pipeline(str(path), arms=["wide"])
    assert [a.name for a in subset.arms] == ["wide"]
    assert subset.config_hash != load_pipeline(str(path)).config_hash
    run_pipeline(subset, tmp_path / "wide", LocalExecutor(workers=1))
    for table in ("stages", "generations"):
        full = read(tmp_path / "full", table)
        full = full[full["arm"] == "wide"].reset_index(drop=True)
        pd.testing.assert_frame_equal(full.drop(columns=["config_hash"], errors="ignore"),
                                      read(tmp_path / "wide", table).drop(columns=["config_hash"], errors="ignore"))
    with pytest.raises(ConfigError, match="no arm named 'narrow'; arms in this pipeline: fixed, wide"):
        load_pipeline(str(path), arms=["narrow"])


def test_a_preset_cannot_merge_settings_into_a_non_table_and_non_utf8_files_are_refused(tmp_path):
    text = PIPELINE.format(repeats=2, generations=3).replace('name = "wide"', 'name = "wide"\nstrategy = "random"\n'
                                                              'steps = 1\nstrategy_settings = 5')
    text += "arms.wide.strategy_settings = { max_new_neurons = 2 }\n"
    path = write_pipeline(tmp_path, text=text)
    with pytest.raises(ConfigError, match=r"arms \(wide\).strategy_settings must be a table, got int"):
        load_pipeline(str(path), preset="tiny")
    path.write_bytes(b"[pipeline]\nname = \"caf\xe9\"\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_pipeline(str(path))


def test_editing_a_topology_file_makes_another_config(tmp_path):
    path = write_pipeline(tmp_path)
    before = load_pipeline(str(path)).config_hash
    layered_network(3, [3], 1).save(tmp_path / "wide.json")
    assert load_pipeline(str(path)).config_hash != before
    assert load_pipeline("table1", preset="smoke").arms[0].topology_sha256 is None  # shipped names: by name
    moved = tmp_path / "moved"
    moved.mkdir()
    for name in ("xortest.toml", "xor.json", "wide.json"):
        (moved / name).write_bytes((tmp_path / name).read_bytes())
    assert load_pipeline(str(moved / "xortest.toml")).config_hash == load_pipeline(str(path)).config_hash


def test_a_simulator_speed_setting_is_not_part_of_the_config_hash(tmp_path):
    """A thread count changes no result (api.Simulator.speed_settings), so a run may resume with another."""
    from dataclasses import replace

    config = load_pipeline("table1", preset="smoke")
    assert config.speed_settings == ("threads",)
    more_threads = replace(config, simulator_settings={**config.simulator_settings, "threads": 2})
    assert more_threads.config_hash == config.config_hash
    assert replace(config, simulator_settings={**config.simulator_settings, "noise": 0.1}).config_hash != \
        config.config_hash
    # a run hashed by ncframe up to session 11 (threads in the hash) is recognised, and the refusal says why
    from ncframe.pipeline.dataset import RunFolder

    assert more_threads.hash_with_speed_settings != more_threads.config_hash
    folder = RunFolder(tmp_path / "old")
    folder.root.mkdir()
    folder.manifest_path.write_text(json.dumps({"config_hash": more_threads.hash_with_speed_settings,
                                                "config": more_threads.to_dict()}))
    with pytest.raises(ConfigError, match=r"holds a run of this very config, hashed by an older ncframe that counted "
                                          r"the simulator's speed setting \(threads\)"):
        folder.check(more_threads, fresh=False, resume=None)


def test_an_executor_that_cannot_start_changes_nothing_on_disk(tmp_path):
    from ncframe.errors import ExecutorError

    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "out"
    run_pipeline(config, out, LocalExecutor(workers=1), stream=io.StringIO())

    def snapshot():
        return {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}

    before = snapshot()
    unreachable = DaskExecutor(scheduler="notanaddress")
    with pytest.raises(ExecutorError, match="cannot connect to the scheduler at 'notanaddress'"):
        run_pipeline(config, out, unreachable, fresh=True)  # --fresh: would discard the results
    assert snapshot() == before
    # a finished run needs no executor at all, and stays finished
    assert run_pipeline(config, out, unreachable, stream=io.StringIO()).ran == 0
    assert snapshot() == before
    _drop_one_stage(out)
    before = snapshot()
    with pytest.raises(ExecutorError):
        run_pipeline(config, out, unreachable)
    assert snapshot() == before


def test_fresh_removes_the_report_of_the_discarded_results(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "out"
    run_pipeline(config, out, LocalExecutor(workers=1))
    from ncframe.report import write_report

    write_report(out)
    assert (out / "report.md").exists() and (out / "table1.csv").exists()
    run_pipeline(config, out, LocalExecutor(workers=1), fresh=True)
    assert not (out / "report.md").exists() and not (out / "table1.csv").exists() and not (out / "figures").exists()


def _flip_pages(data: bytearray) -> str:
    data[60:300] = bytes(b ^ 0x55 for b in data[60:300])  # inside the first column's pages; footer untouched
    return "unreadable"


def _flip_a_column_name(data: bytearray) -> str:
    # one flipped bit makes a name in the footer's schema no longer UTF-8: pyarrow reads the file, then fails
    # to decode the name (found by flipping single bits at random)
    data[data.find(b"lineage_generation")] ^= 0x80
    return "unreadable (a column name in its footer is damaged)"


@pytest.mark.parametrize("damage", [_flip_pages, _flip_a_column_name], ids=["page", "column-name"])
def test_a_damaged_part_whose_file_still_opens_is_found(tmp_path, damage):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    reference, out = tmp_path / "reference", tmp_path / "out"
    run_pipeline(config, reference, LocalExecutor(workers=1))
    run_pipeline(config, out, LocalExecutor(workers=1))
    part = out / "generations" / "wide-r001-s0.parquet"
    data = bytearray(part.read_bytes())
    said = damage(data)
    part.write_bytes(bytes(data))
    if damage is _flip_pages:
        pq.read_metadata(part)  # the footer still reads
    loud = io.StringIO()
    assert run_pipeline(config, out, LocalExecutor(workers=1), stream=loud).ran == 1
    assert f"generations/wide-r001-s0.parquet ({said})" in loud.getvalue()
    pd.testing.assert_frame_equal(read(reference, "generations"), read(out, "generations"))


def test_a_manifest_whose_hash_was_edited_is_named_as_such_not_as_another_config(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path, repeats=1, generations=1)))
    out = tmp_path / "out"
    run_pipeline(config, out, LocalExecutor(workers=1))
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["config_hash"] = "X" + manifest["config_hash"][1:]
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ConfigError, match="holds this very config .*the manifest looks edited.*move it away"):
        run_pipeline(config, out, LocalExecutor(workers=1))
    (out / "manifest.json").rename(tmp_path / "edited.json")  # as the message says: the stages resume
    assert run_pipeline(config, out, LocalExecutor(workers=1), stream=io.StringIO()).ran == 0


def test_the_report_is_written_while_the_run_still_holds_its_folder(tmp_path):
    """Between the last stage and the end of the report no other run may start on the folder (a --fresh one
    deleted the files the report was reading)."""
    from ncframe.folderlock import lock_holder

    config = load_pipeline(str(write_pipeline(tmp_path, repeats=1, generations=1)))
    out = tmp_path / "out"
    held = []
    run_pipeline(config, out, LocalExecutor(workers=1), then=lambda summary: held.append(lock_holder(out)))
    run_pipeline(config, out, LocalExecutor(workers=1), stream=io.StringIO(),  # finished: nothing to run
                 then=lambda summary: held.append(lock_holder(out)))
    assert len(held) == 2 and all(h is not None and str(os.getpid()) in h for h in held), held
    assert lock_holder(out) is None


@pytest.mark.parametrize("table", ["stages", "generations"])
def test_an_unreadable_part_is_moved_aside_and_its_stage_runs_again(tmp_path, table):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    reference, out = tmp_path / "reference", tmp_path / "out"
    run_pipeline(config, reference, LocalExecutor(workers=1))
    run_pipeline(config, out, LocalExecutor(workers=1))
    part = sorted((out / table).glob("*.parquet"))[1]
    truncated = part.read_bytes()[:100]
    part.write_bytes(truncated)
    loud = io.StringIO()
    again = run_pipeline(config, out, LocalExecutor(workers=1), stream=loud)
    assert again.ran == 1 and f"{table}/{part.name} (unreadable) moved to" in loud.getvalue()
    if table != "stages":
        assert f"stages/{part.name} (its stage had an unreadable part) moved to" in loud.getvalue()
    assert (out / "corrupt" / table / part.name).read_bytes() == truncated  # kept, not deleted
    assert (out / "corrupt" / "stages" / part.name).exists()  # the commit mark went with it
    for name in ("stages", "generations"):
        pd.testing.assert_frame_equal(read(reference, name), read(out, name))


@pytest.mark.parametrize("intruder", ["other-config", "other-table", "other-stage"])
def test_a_readable_file_that_is_no_part_of_this_run_is_moved_aside_too(tmp_path, intruder):
    """A part file copied in by hand: another config's stage, another table's file, another stage's rows."""
    config = load_pipeline(str(write_pipeline(tmp_path)))
    reference, out = tmp_path / "reference", tmp_path / "out"
    run_pipeline(config, reference, LocalExecutor(workers=1))
    run_pipeline(config, out, LocalExecutor(workers=1))
    target = sorted((out / "stages").glob("*.parquet"))[1]
    if intruder == "other-config":
        other = load_pipeline(str(write_pipeline(tmp_path)), overrides={"pipeline.seed": 8})
        run_pipeline(other, tmp_path / "other", LocalExecutor(workers=1))
        source, why = tmp_path / "other" / "stages" / target.name, "made by another config"
    elif intruder == "other-table":
        source, why = out / "generations" / target.name, "not a stages part"
    else:
        source, why = sorted((out / "stages").glob("*.parquet"))[0], "rows of another stage"
    intruding = source.read_bytes()
    target.write_bytes(intruding)
    loud = io.StringIO()
    again = run_pipeline(config, out, LocalExecutor(workers=1), stream=loud)
    assert again.ran == 1 and f"stages/{target.name} ({why}" in loud.getvalue(), loud.getvalue()
    assert (out / "corrupt" / "stages" / target.name).read_bytes() == intruding  # kept, not deleted
    for name in ("stages", "generations"):
        pd.testing.assert_frame_equal(read(reference, name), read(out, name))


@pytest.mark.parametrize("damage, why", [
    ("duplicated-stage-row", "stages/wide-r000-s1.parquet (2 rows where a stage has one)"),
    ("duplicated-generation", "generations/wide-r000-s1.parquet (a generation recorded twice)"),
    ("missing-generations", "stages/wide-r000-s1.parquet (its generations part holds none of its 4 generation rows)"),
    ("missing-growth", "stages/wide-r000-s1.parquet (its growth part is missing)"),
    ("wrong-type", "stages/wide-r000-s1.parquet (not a stages part (columns of other types"),
])
def test_a_readable_part_with_rows_missing_doubled_or_mistyped_is_moved_aside(tmp_path, damage, why):
    """What reads fine but is not one stage's rows: a resume would take the stage as finished, and the report
    would fail on it or silently use it."""
    text = PIPELINE.format(repeats=1, generations=3).replace('name = "wide"', 'name = "wide"\nstrategy = "random"\n'
                                                              'steps = 1')
    config = load_pipeline(str(write_pipeline(tmp_path, text=text)))
    reference, out = tmp_path / "reference", tmp_path / "out"
    run_pipeline(config, reference, LocalExecutor(workers=1))
    run_pipeline(config, out, LocalExecutor(workers=1))
    name = "wide-r000-s1.parquet"
    table = {"duplicated-generation": "generations", "missing-generations": "generations",
             "missing-growth": "growth"}.get(damage, "stages")
    part = out / table / name
    data = pq.read_table(part)
    if damage.startswith("duplicated"):
        pq.write_table(pa.concat_tables([data, data.slice(0, 1)]), part)
    elif damage.startswith("missing"):
        part.unlink()
    else:
        column = data.schema.get_field_index("final_fitness")
        pq.write_table(data.set_column(column, "final_fitness", pa.array(["high"])), part)
    loud = io.StringIO()
    again = run_pipeline(config, out, LocalExecutor(workers=1), stream=loud)
    assert again.ran == 1 and why in loud.getvalue(), loud.getvalue()
    for table in ("stages", "generations", "growth"):
        pd.testing.assert_frame_equal(read(reference, table), read(out, table))


def test_an_edited_description_says_to_undo_the_edit_not_to_discard_the_run(tmp_path):
    path = write_pipeline(tmp_path)
    out = tmp_path / "out"
    run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1))
    text = PIPELINE.format(repeats=2, generations=3)
    path.write_text(text.replace('name = "wide"', 'name = "wide"\nlabel = "A wider network"'))
    with pytest.raises(ConfigError, match=r"this config but for its descriptions .*arm 'wide': label.*undo that edit"):
        run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1))
    path.write_text(text.replace("generations = 3", "generations = 4"))  # a real change: the usual message
    with pytest.raises(ConfigError, match=r"holds a run of a different config .* pass --fresh"):
        run_pipeline(load_pipeline(str(path)), out, LocalExecutor(workers=1))


def test_a_folder_of_other_files_is_refused_fresh_or_not(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "notes"
    (out / "figures").mkdir(parents=True)
    (out / "report.md").write_text("my own notes")
    (out / "figures" / "holiday.png").write_bytes(b"png")
    for fresh in (False, True):
        with pytest.raises(ConfigError, match=r"holds no ncframe run but other files \(figures, report.md\)"):
            run_pipeline(config, out, LocalExecutor(workers=1), fresh=fresh)
    assert (out / "report.md").read_text() == "my own notes" and (out / "figures" / "holiday.png").exists()
    empty = tmp_path / "empty"
    (empty / "stages").mkdir(parents=True)  # ncframe's own empty folders are no obstacle
    assert run_pipeline(config, empty, LocalExecutor(workers=1)).ran == 4


def test_a_missing_manifest_resumes_when_the_stages_are_this_configs(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "out"
    run_pipeline(config, out, LocalExecutor(workers=1))
    (out / "manifest.json").unlink()
    _drop_one_stage(out)
    loud = io.StringIO()
    again = run_pipeline(config, out, LocalExecutor(workers=1), stream=loud)
    assert (again.resumed, again.ran) == (True, 1) and "had no manifest.json" in loud.getvalue()
    assert json.loads((out / "manifest.json").read_text())["finished"]
    other = load_pipeline(str(write_pipeline(tmp_path)), overrides={"pipeline.seed": 8})
    (out / "manifest.json").unlink()
    with pytest.raises(ConfigError, match="has no manifest.json and holds stages of a different config"):
        run_pipeline(other, out, LocalExecutor(workers=1))
    (out / "manifest.json").write_text("{not json")
    with pytest.raises(ConfigError, match="is unreadable .*Nothing was changed. Move it away"):
        run_pipeline(config, out, LocalExecutor(workers=1))
    (out / "manifest.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ConfigError, match=r"is unreadable \(nested too deeply\)"):
        run_pipeline(config, out, LocalExecutor(workers=1))
    for doc, problem in (({"sessions": [5]}, "'sessions' must be a list of objects"),
                         ({"config": {"arms": 5}}, "'config.arms' must be a list of objects"),
                         ({"sessions": [{"code": 3}]}, "a session's 'code' and 'versions' must be objects")):
        (out / "manifest.json").write_text(json.dumps(doc))  # valid JSON, but not what a manifest holds
        with pytest.raises(ConfigError, match=f"is not a run manifest \\(.*{re.escape(problem)}\\)"):
            run_pipeline(config, out, LocalExecutor(workers=1))
        result = CliRunner().invoke(main, ["report", str(out), "--no-figures", "--no-routes"])
        assert result.exit_code == 0 and "is not a run manifest" in (out / "report.md").read_text()
    assert len(list((out / "stages").glob("*.parquet"))) == 4


def test_pipeline_option_conflicts_are_refused(tmp_path):
    path = write_pipeline(tmp_path)
    for args, message in ((["--arms", ","], "names no arm"), (["--resume", "--fresh"], "pass one of them"),
                          (["--generations", "-1"], "--generations must be a non-negative integer")):
        result = CliRunner().invoke(main, ["pipeline", str(path), "--out", str(tmp_path / "out"), *args])
        assert result.exit_code != 0 and message in result.output, result.output
        assert not (tmp_path / "out").exists()
    (tmp_path / "afile").write_text("not a folder")
    result = CliRunner().invoke(main, ["pipeline", str(path), "--out", str(tmp_path / "afile" / "sub")])
    assert result.exit_code != 0 and "cannot write to --out" in result.output, result.output
    result = CliRunner().invoke(main, ["pipeline", str(tmp_path)])
    assert result.exit_code != 0 and "is a folder; give a .toml file" in result.output, result.output


GROWTH_PIPELINE = PIPELINE.replace('name = "wide"\ntopology = "wide.json"',
                                   'name = "wide"\ntopology = "wide.json"\nstrategy = "random"\nsteps = 3')


def test_a_stage_rerun_mid_lineage_leaves_the_later_finished_stages_alone(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path, text=GROWTH_PIPELINE.format(repeats=1, generations=2))))
    out = tmp_path / "out"
    run_pipeline(config, out, LocalExecutor(workers=1))
    later = {p.name: p.stat().st_mtime_ns for p in (out / "stages").glob("wide-*-s[23].parquet")}
    part = out / "generations" / "wide-r000-s1.parquet"
    part.write_bytes(b"PAR1 not parquet")
    (out / "corrupt" / "generations").mkdir(parents=True)
    (out / "corrupt" / "generations" / part.name).write_bytes(b"an earlier casualty")
    again = run_pipeline(config, out, LocalExecutor(workers=1), stream=io.StringIO())
    assert (again.ran, again.skipped, again.total_stages) == (1, 4, 5)
    assert later == {p.name: p.stat().st_mtime_ns for p in (out / "stages").glob("wide-*-s[23].parquet")}
    kept = sorted(p.name for p in (out / "corrupt" / "generations").iterdir())
    assert kept == [part.name, part.name + ".1"]  # the earlier file is not replaced
    assert (out / "corrupt" / "generations" / part.name).read_bytes() == b"an earlier casualty"


def test_fresh_keeps_files_that_are_not_the_reports(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "out"
    run_pipeline(config, out, LocalExecutor(workers=1))
    (out / "figures").mkdir()
    (out / "figures" / "fig7_learning_curves.png").write_bytes(b"png")
    (out / "figures" / "my_notes.txt").write_text("mine")
    (out / "notes.md").write_text("mine too")
    (out / "routes").mkdir()
    (out / "routes" / "random-best.rrd").write_bytes(b"RRF2")  # a recording and its network: the report's
    (out / "routes" / "random-best.json").write_text("{}")
    (out / "routes" / "my-network.json").write_text("{}")  # a network of the user's own, no recording beside it
    run_pipeline(config, out, LocalExecutor(workers=1), fresh=True)
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["my_notes.txt"]
    assert sorted(p.name for p in (out / "routes").iterdir()) == ["my-network.json"]
    assert (out / "notes.md").read_text() == "mine too"


def test_a_folder_without_manifest_is_not_adopted_on_too_little_evidence(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "out"
    run_pipeline(config, out, LocalExecutor(workers=1))
    (out / "manifest.json").unlink()
    for part in (out / "stages").glob("*.parquet"):
        part.unlink()
    with pytest.raises(ConfigError, match="no manifest.json and holds no finished stage"):
        run_pipeline(config, out, LocalExecutor(workers=1))
    other = load_pipeline(str(write_pipeline(tmp_path)), overrides={"pipeline.repeats": 1})
    run_pipeline(other, tmp_path / "one", LocalExecutor(workers=1))
    (tmp_path / "one" / "manifest.json").unlink()
    (out / "generations" / "fixed-r000-s0.parquet").rename(tmp_path / "one" / "generations" / "fixed-r009-s0.parquet")
    with pytest.raises(ConfigError, match=r"part files that are no stage of this config \(fixed-r009-s0.parquet"):
        run_pipeline(other, tmp_path / "one", LocalExecutor(workers=1))


def test_every_stage_starts_from_the_topology_as_the_config_read_it(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    layered_network(3, [6], 1).save(tmp_path / "wide.json")  # edited after the config was read
    run_pipeline(config, tmp_path / "out", LocalExecutor(workers=1))
    stages = read(tmp_path / "out", "stages")
    assert list(stages[stages["arm"] == "wide"]["hidden"]) == [4, 4]


def test_a_second_run_into_the_same_folder_is_refused(tmp_path):
    from ncframe.pipeline.dataset import RunFolder

    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "out"
    out.mkdir()
    with RunFolder(out).lock():  # as if another `ncframe pipeline` were writing here
        with pytest.raises(ConfigError, match="is being written by another ncframe run \\(pid "):
            run_pipeline(config, out, LocalExecutor(workers=1))
    assert not (out / "manifest.json").exists()
    assert run_pipeline(config, out, LocalExecutor(workers=1)).ran == 4


def _slow_or_failing(item: tuple[float, str]) -> float:
    """A negative value fails (after leaving a mark); a slow value waits for that mark, then ``x`` seconds more,
    so that its result comes after the failure however the workers are scheduled."""
    x, mark = item
    if x < 0:
        Path(mark).write_text("failed")
        raise ValueError(f"deliberate failure for {x}")
    if x >= 1.0:
        deadline = time.monotonic() + 60
        while not Path(mark).exists() and time.monotonic() < deadline:
            time.sleep(0.01)
    time.sleep(x)
    return x


@pytest.mark.parametrize("make", [lambda: LocalExecutor(workers=2), lambda: DaskExecutor(workers=2)],
                         ids=["local", "dask"])
def test_after_a_failure_the_running_items_finish_and_nothing_more_starts(tmp_path, make):
    mark = str(tmp_path / "failed")
    executor = make()
    got = []
    try:
        with pytest.raises(ValueError, match="deliberate failure for -1"):
            for result in executor.run_chained(_slow_or_failing, [(1.0, mark), (-1.0, mark), (0.1, mark)],
                                               lambda r: [(0.2, mark)] if r == 1.0 else []):
                got.append(result)
    finally:
        executor.close()
    # the running item is delivered, the waiting one (0.1) never starts (one item in flight per worker), and
    # the follow-up (0.2) of a result taken after the failure is not submitted
    assert got == [1.0]


def _die(item: float) -> float:
    if item < 0:
        os.kill(os.getpid(), signal.SIGKILL)  # a worker killed (out of memory, say)
    time.sleep(item)
    return item


def test_a_worker_that_dies_is_an_executor_error_and_the_executor_can_go_on():
    from ncframe.errors import ExecutorError

    executor = LocalExecutor(workers=2)
    try:
        with pytest.raises(ExecutorError, match="a worker process died.*run the same command again to resume"):
            list(executor.run_chained(_die, [0.5, -1.0], lambda r: []))
        assert sorted(executor.run_chained(_die, [0.1, 0.2], lambda r: [])) == [0.1, 0.2]
    finally:
        executor.close()


def test_a_pool_broken_between_two_submissions_is_an_executor_error_too():
    """A worker that dies while no item is being waited for breaks the pool before the next submit: that submit
    raises, and it must become the same ExecutorError (it was a raw BrokenProcessPool traceback)."""
    from ncframe.errors import ExecutorError

    executor = LocalExecutor(workers=2)
    try:
        assert sorted(executor.run_chained(_die, [0.01, 0.02], lambda r: [])) == [0.01, 0.02]  # the pool is up
        pool = executor._pool
        os.kill(next(iter(pool._processes)), signal.SIGKILL)
        deadline = time.monotonic() + 30
        while not pool._broken and time.monotonic() < deadline:  # the pool notices on its own thread
            time.sleep(0.05)
        with pytest.raises(ExecutorError, match="a worker process died.*run the same command again to resume"):
            list(executor.run_chained(_die, [0.1], lambda r: []))
        assert list(executor.run_chained(_die, [0.1], lambda r: [])) == [0.1]  # a new pool
    finally:
        executor.close()


class _Splitter(GrowthStrategy):
    """Splits the first enabled connection; raises while ``broken`` (a plugin with a bug, then fixed)."""

    name: ClassVar[str] = "splitter"
    broken: ClassVar[bool] = False

    def grow(self, network, *, rng):
        if _Splitter.broken:
            raise RuntimeError("a bug in the plugin")
        from ncframe.growth import split_connection

        grown, _ = split_connection(network, network.enabled_connections[0])
        return GrowthResult(grown, True, None)  # no record: allowed


class _SplitterPlugin:
    @hookimpl
    def register_growth_strategies(self, register):
        register(_Splitter)


class _MissingData:
    @hookimpl
    def register_simulators(self, register):
        from ncframe.xor import XorSimulator

        class NeedsData(XorSimulator):
            name = "needs-data"

            def __init__(self, **settings):
                raise FileNotFoundError(2, "No such file or directory", "table.csv")

        register(NeedsData)


def test_a_plugin_whose_constructor_raises_is_named_when_the_pipeline_loads(tmp_path):
    """Its own exception (not an ncframe error) is a ConfigError naming the file, the plugin and its frame."""
    plugins.reset(extra_plugins=((_MissingData(), "missing-data-test"),))
    try:
        path = write_pipeline(tmp_path, text=PIPELINE.format(repeats=1, generations=1).replace(
            'task = "xor"', 'task = "needs-data"'))
        with pytest.raises(ConfigError, match=r"(?s)xortest.toml: .*'needs-data' could not be constructed with settings \{\}:.*"
                                              r"FileNotFoundError.*table.csv"):
            load_pipeline(str(path))
    finally:
        plugins.reset()


def test_a_failing_stage_is_named_and_the_stages_before_it_are_kept(tmp_path):
    from ncframe.errors import StageError

    plugins.reset(extra_plugins=((_SplitterPlugin(), "splitter-test"),))
    try:
        text = PIPELINE.format(repeats=2, generations=2).replace(
            'name = "wide"\ntopology = "wide.json"', 'name = "wide"\ntopology = "wide.json"\nstrategy = "splitter"\nsteps = 2')
        config = load_pipeline(str(write_pipeline(tmp_path, text=text)))
        reference = run_pipeline(config, tmp_path / "reference", LocalExecutor(workers=1))
        out = tmp_path / "out"
        _Splitter.broken = True
        with pytest.raises(StageError, match=r"(?s)stage wide repeat 0 step 1 \(strategy 'splitter'.*failed.*"
                                             r"RuntimeError: a bug in the plugin"):
            run_pipeline(config, out, LocalExecutor(workers=1))
        assert (out / "stages" / "wide-r000-s0.parquet").exists()  # finished before the failure: kept
        _Splitter.broken = False
        again = run_pipeline(config, out, LocalExecutor(workers=1))
        assert again.resumed and again.ran + again.skipped == reference.ran
        for table in ("stages", "generations", "growth"):
            pd.testing.assert_frame_equal(read(tmp_path / "reference", table), read(out, table))
    finally:
        _Splitter.broken = False
        plugins.reset()


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads child processes from /proc (Linux)")
@pytest.mark.parametrize("sig,group", [(signal.SIGTERM, False), (signal.SIGKILL, False), (signal.SIGINT, True)],
                         ids=["kill", "kill-9", "ctrl-c"])
def test_workers_do_not_outlive_a_killed_pipeline(tmp_path, sig, group):
    """Ctrl-C reaches the whole process group (workers too); kill only the pipeline. Either way no worker
    lives on, and a pipeline that could clean up says nothing but its own message (no warning about
    "leaked semaphore objects" from multiprocessing's resource tracker)."""
    path = write_pipeline(tmp_path, repeats=4, generations=3000)
    cmd = [sys.executable, "-m", "ncframe", "pipeline", str(path), "--out", str(tmp_path / "out"), "--workers", "2",
           "--no-report"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=group,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    def children() -> set[int]:
        found = set()
        for task in Path(f"/proc/{proc.pid}/task").glob("*"):
            text = (task / "children").read_text() if (task / "children").exists() else ""
            found.update(int(p) for p in text.split())
        return found

    deadline = time.monotonic() + 60
    workers: set[int] = set()
    while len(workers) < 3 and time.monotonic() < deadline:  # two workers plus the resource tracker
        workers = children()
        time.sleep(0.05)
    # the workers are busy with their first stages now, or on a loaded machine still importing ncframe: either
    # way they never see the Ctrl-C (SIGINT is blocked in them, executors._submit), the pipeline stops them
    time.sleep(1.0)
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    try:
        _, stderr = proc.communicate(timeout=90)
    finally:
        proc.kill()  # never leak the pipeline itself
    assert proc.returncode in (-sig, 128 + sig), f"the pipeline was not interrupted (exit code {proc.returncode})"
    if sig != signal.SIGKILL:
        assert "interrupted: the finished stages are kept" in stderr.decode()
        assert "leaked" not in stderr.decode() and "Traceback" not in stderr.decode(), stderr.decode()[-2000:]
    assert len(workers) >= 3, "the workers never started; make the stages slower if this fails"
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{pid}").exists() and "zombie" not in _state(pid) for pid in workers) \
            and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = [pid for pid in workers if Path(f"/proc/{pid}").exists() and "zombie" not in _state(pid)]
    described = [f"{pid} {_state(pid)} {_cmdline(pid)}" for pid in alive]
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, f"worker processes outlived the pipeline: {described}"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads child processes from /proc (Linux)")
def test_ctrl_c_with_the_local_dask_cluster_prints_only_the_pipelines_message(tmp_path):
    """The terminal's Ctrl-C reaches the cluster's worker processes too: they ignore it (dask_executor.dask_setup)
    instead of each printing a KeyboardInterrupt traceback and a warning per cancelled stage."""
    cmd = [sys.executable, "-m", "ncframe", "pipeline", "table1", "--preset", "smoke", "--arms", "start",
           "--generations", "100000", "--out", str(tmp_path / "out"), "--executor", "dask", "--workers", "1",
           "--no-report"]  # racecar stages of minutes: the Ctrl-C lands mid-stage (xor's showed no traceback)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 90
        while not list((tmp_path / "out").glob("manifest.json")) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(4.0)  # the worker has started and runs a stage (or, on a loaded machine, still imports)
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=90)
    finally:
        proc.kill()
    text = stderr.decode()
    assert proc.returncode == 130 and "interrupted: the finished stages are kept" in text, text[-2000:]
    assert "Traceback" not in text and "KeyboardInterrupt" not in text and "CancelledError" not in text, text[-2000:]
    assert "already in use" not in text  # the local scheduler's HTTP endpoints take a free port


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:200]
    except OSError:
        return "?"


def _state(pid: int) -> str:
    try:
        return next(line for line in Path(f"/proc/{pid}/status").read_text().splitlines() if line.startswith("State"))
    except (OSError, StopIteration):
        return "zombie"


def test_dask_workers_of_another_environment_are_refused_before_any_stage():
    """A worker with other ncframe code, plugins or numerical libraries would give other results silently."""
    from ncframe.errors import ExecutorError
    from ncframe.fingerprint import differences, environment_fingerprint

    here = environment_fingerprint()
    assert here["ncframe_source"] and here["packages"]["mujoco"]
    assert here["plugins"]["ncframe-growth-neat"]["source"]  # a plugin counts by version and by its source files
    executor = DaskExecutor(workers=1)
    try:
        executor.start()  # a LocalCluster from this very environment: accepted
        assert len(executor._good) == 1
        executor._good.clear()
        executor._expected = {**here, "packages": {**here["packages"], "mujoco": "0.0.1"}}
        with pytest.raises(ExecutorError, match=r"runs another environment than this process \(mujoco "
                                                rf"{re.escape(here['packages']['mujoco'])} there, 0.0.1 here\)"):
            executor._check_new_workers()
        # the same code on another kind of machine (here: as if this process ran with other OpenBLAS kernels) is
        # used, and said: its stages may differ in the last bits
        executor._good.clear()
        executor._expected = {**here, "machine": {**here["machine"], "numerics_env": {"OPENBLAS_CORETYPE": "Haswell"}}}
        executor.notices = io.StringIO()
        executor._check_new_workers()
        assert len(executor._good) == 1
        assert re.search(r"worker tcp://127.0.0.1:\d+ runs on another kind of machine than this process \("
                         r"numerics_env \{.*\} there, \{'OPENBLAS_CORETYPE': 'Haswell'\} here\): its stages may "
                         r"differ", executor.notices.getvalue()), executor.notices.getvalue()
    finally:
        executor.close()
    assert differences(here, {**here, "ncframe_source": "x"}) == [f"ncframe's source files x there, "
                                                                  f"{here['ncframe_source']} here"]
    edited = {**here, "plugins": {**here["plugins"], "ncframe-growth-neat": {
        **here["plugins"]["ncframe-growth-neat"], "source": "y"}}}
    assert differences(here, edited) == [f"plugin ncframe-growth-neat's source files y there, "
                                         f"{here['plugins']['ncframe-growth-neat']['source']} here"]


def _slow_once_two_workers(item: float) -> float:
    """Waits until a second worker has joined the cluster, then ``item`` seconds (longer than a recount)."""
    from distributed import get_client

    client, deadline = get_client(), time.monotonic() + 60
    while len(client.nthreads()) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(item)
    return item


def test_a_dask_worker_of_another_environment_joining_mid_run_stops_the_run_after_the_running_stages():
    from ncframe.errors import ExecutorError
    from ncframe.fingerprint import environment_fingerprint

    executor = DaskExecutor(workers=1)
    got = []
    try:
        executor.start()
        here = environment_fingerprint()
        executor._expected = {**here, "python": "2.7"}  # what the next worker to join will not match
        executor._cluster.scale(2)
        with pytest.raises(ExecutorError, match=r"worker tcp://127.0.0.1:\d+ runs another environment.*Python "
                                                r".* there, 2.7 here.*run the same command again to resume"):
            for result in executor.run_chained(_slow_once_two_workers, [6.0, 0.1, 0.1], lambda r: []):
                got.append(result)
    finally:
        executor.close()
    assert got == [6.0]  # the stage running when the worker joined finished and was delivered; nothing more ran


def _die_always(item: float) -> float:
    os.kill(os.getpid(), signal.SIGKILL)  # a stage that takes its worker down (out of memory, say)
    return item


def test_a_stage_that_keeps_killing_dask_workers_is_an_executor_error_naming_it():
    import dask

    from ncframe.errors import ExecutorError

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        executor = DaskExecutor(workers=1)
        try:
            with pytest.raises(ExecutorError, match=r"executor 'dask': 1.5 ended the worker process that ran it.*"
                                                    r"run the same command again to resume"):
                list(executor.run_chained(_die_always, [1.5], lambda r: []))
        finally:
            executor.close()


def test_a_dask_stage_refuses_to_run_on_a_worker_of_another_environment():
    """The check inside every stage: a worker the executor never checked (restarted, or given a stage moved
    from a dead worker) still cannot deliver a result of other code."""
    import functools

    from ncframe.dask_executor import _run_checked
    from ncframe.errors import ExecutorError
    from ncframe.fingerprint import environment_fingerprint

    executor = DaskExecutor(workers=1)
    try:
        executor.start()
        other = {**environment_fingerprint(), "ncframe_source": "0123456789abcdef"}
        future = executor._client.submit(functools.partial(_run_checked, abs, other), -2.0, pure=False)
        with pytest.raises(ExecutorError, match=r"worker tcp://127.0.0.1:\d+ runs another environment than the "
                                                r"pipeline's process \(ncframe's source files .* there, "
                                                r"0123456789abcdef here\), so it did not run -2.0"):
            future.result()
        same = executor._client.submit(functools.partial(_run_checked, abs, environment_fingerprint()), -2.0)
        assert same.result() == 2.0
    finally:
        executor.close()


def test_a_fault_of_the_file_is_named_as_such_not_blamed_on_a_preset_not_in_use(tmp_path):
    path = write_pipeline(tmp_path, text=PIPELINE.format(repeats="'2'", generations=3))
    with pytest.raises(ConfigError, match="pipeline.repeats must be an integer, got '2'") as refused:
        load_pipeline(str(path))
    assert "not used now" not in str(refused.value)


def test_arms_missing_or_written_as_a_table_are_named_even_where_a_preset_changes_one(tmp_path):
    arms_start = PIPELINE.index("[[arms]]")
    no_arms = PIPELINE[:arms_start] + "[presets.tiny]\narms.fixed = {{ steps = 1 }}\n"
    as_table = PIPELINE[:arms_start] + "[arms]\nname = 'fixed'\n\n[presets.tiny]\narms.fixed = {{ steps = 1 }}\n"
    for text in (no_arms, as_table):
        path = write_pipeline(tmp_path, text=text.format(repeats=2, generations=3))
        with pytest.raises(ConfigError, match=r"'arms' must be a non-empty list of \[\[arms\]\] tables"):
            load_pipeline(str(path), preset="tiny")
    path = write_pipeline(tmp_path)
    with pytest.raises(ConfigError, match="arm 'fixed' selected twice; name each arm once"):
        load_pipeline(str(path), arms=["fixed", "wide", "fixed"])


def test_an_arm_is_named_by_its_index_in_the_file_also_when_some_arms_are_chosen(tmp_path):
    text = PIPELINE.format(repeats=2, generations=3).replace('name = "wide"', 'name = "wide"\nstrategy = "nosuch"')
    path = write_pipeline(tmp_path, text=text)
    with pytest.raises(ConfigError, match=r"arms\[1\] \(wide\).strategy: unknown growth strategy 'nosuch'"):
        load_pipeline(str(path), arms=["wide"])


def test_a_duplicate_arm_is_named_where_it_repeats(tmp_path):
    text = PIPELINE.format(repeats=2, generations=3).replace('name = "wide"', 'name = "fixed"')
    with pytest.raises(ConfigError, match=r"arms\[1\] \(fixed\): duplicate arm name 'fixed'"):
        load_pipeline(str(write_pipeline(tmp_path, text=text)))


def test_a_stray_part_of_no_planned_stage_is_not_said_to_run_again(tmp_path):
    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "out"
    run_pipeline(config, out, LocalExecutor(workers=1))
    stray = out / "stages" / "fixed-r009-s0.parquet"  # repeat 9 of a 2-repeat run
    stray.write_bytes((out / "stages" / "fixed-r000-s0.parquet").read_bytes())
    loud = io.StringIO()
    assert run_pipeline(config, out, LocalExecutor(workers=1), stream=loud).ran == 0
    assert "stages/fixed-r009-s0.parquet (rows of another stage" in loud.getvalue()
    assert "no stage of this run has that name" in loud.getvalue() and "runs again" not in loud.getvalue()


class _Faulty:
    """Executors that break the contract (each item run and yielded once, fn(item) unchanged) the ways a plugin's
    can: each must stop the run with an error naming the executor, the run left unfinished and resumable."""

    @staticmethod
    def make(fault: str):
        from ncframe.api import Executor

        class Faulty(Executor):
            name = "faulty"

            def start(self):
                if fault == "start":
                    raise RuntimeError("no workers here")

            def run(self, fn, items):
                results = [fn(item) for item in items]
                if fault == "drop":
                    results = results[:-1]
                elif fault == "twice":
                    results = results + results[:1]
                elif fault == "wrap":
                    results = [(r,) for r in results]
                elif fault == "raise":
                    raise RuntimeError("lost the pool")
                yield from results

        return Faulty()


@pytest.mark.parametrize("fault, message", [
    ("drop", "executor 'faulty' ended without the results of 1 stage(s) (wide-r001-s0.parquet): run(fn, items) "
             "must yield one result per item"),
    ("twice", "executor 'faulty' yielded stage fixed-r000-s0.parquet twice: each item must be run and yielded exactly "
              "once"),
    ("wrap", "executor 'faulty' yielded a tuple, not what run_stage returned"),
    ("raise", "executor 'faulty' failed: RuntimeError: lost the pool; the stages written so far are kept"),
    ("start", "executor 'faulty' could not start: RuntimeError: no workers here; nothing in"),
])
def test_an_executor_that_breaks_its_contract_stops_the_run_unfinished(tmp_path, fault, message):
    from ncframe.errors import ExecutorError

    config = load_pipeline(str(write_pipeline(tmp_path)))
    out = tmp_path / "out"
    with pytest.raises(ExecutorError, match=re.escape(message)):
        run_pipeline(config, out, _Faulty.make(fault), stream=io.StringIO())
    manifest = out / "manifest.json"
    assert not manifest.exists() if fault == "start" else not json.loads(manifest.read_text())["finished"]
    summary = run_pipeline(config, out, LocalExecutor(workers=1), stream=io.StringIO())  # resumes, and finishes
    assert summary.ran + summary.skipped == 4 and json.loads(manifest.read_text())["finished"]


class _SerialPlugin:
    """Two plugin executors: one that takes --workers (as ``workers``), one that chooses its own."""

    @hookimpl
    def register_executors(self, register):
        from ncframe.api import Executor

        class Serial(Executor):
            name = "serial-test"

            def __init__(self, workers: int | None = None):
                self.workers = workers

            def run(self, fn, items):
                return (fn(item) for item in items)

            def settings(self):
                return {"workers": self.workers}

        class Fixed(Serial):
            name = "fixed-test"

            def __init__(self):
                super().__init__(workers=1)

        register(Serial)
        register(Fixed)


def test_workers_reach_a_plugin_executor_and_one_that_takes_none_is_named(tmp_path):
    path = write_pipeline(tmp_path)
    plugins.reset(extra_plugins=((_SerialPlugin(), "serial-test"),))
    try:
        out = tmp_path / "out"
        result = CliRunner().invoke(main, ["pipeline", str(path), "--executor", "serial-test", "--workers", "3",
                                           "--no-report", "--out", str(out)])
        assert result.exit_code == 0, result.output
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["executor_settings"] == {"workers": 3} and manifest["finished"]
        result = CliRunner().invoke(main, ["pipeline", str(path), "--executor", "fixed-test", "--workers", "3",
                                           "--no-report", "--out", str(tmp_path / "other")])
        assert result.exit_code != 0 and "executor 'fixed-test' could not be made with workers=3: TypeError" in \
            result.output and "leave out --workers if it chooses its own" in result.output, result.output
        assert not (tmp_path / "other").exists()
    finally:
        plugins.reset()


def _listener(answer: bytes | None):
    """A TCP port where something else than a Dask scheduler listens: it says ``answer`` and hangs up, or (None)
    accepts and never says anything."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    held = []

    def serve():
        while True:
            try:
                connection, _ = server.accept()
            except OSError:
                return
            if answer is None:
                held.append(connection)  # keep it open, silent
            else:
                connection.sendall(answer)
                connection.close()

    threading.Thread(target=serve, daemon=True).start()
    return server, f"tcp://127.0.0.1:{server.getsockname()[1]}"


def test_a_scheduler_address_where_another_service_listens_is_refused_in_bounded_time(monkeypatch, tmp_path):
    """Client(timeout=) bounds the TCP connect, not the handshake: a silent service hung the pipeline for good, and
    one that answered in another protocol gave a raw traceback. Both are an ExecutorError now; so is an empty
    address, which had started a local cluster."""
    import ncframe.dask_executor as dask_executor
    from ncframe.errors import ExecutorError

    monkeypatch.setattr(dask_executor, "CONNECT_TIMEOUT_S", 1.0)
    server, address = _listener(None)
    try:
        with pytest.raises(ExecutorError, match=f"cannot connect to the scheduler at '{re.escape(address)}' \\("
                                                "something accepted the connection but said nothing for 1 s"):
            DaskExecutor(scheduler=address).start()
    finally:
        server.close()
    # another protocol: in a process of its own, as a user meets it (a failed dask Client leaves this one's
    # event loop unusable for the tests after it)
    server, address = _listener(b"SSH-2.0-OpenSSH_9.2p1 Debian-2\r\n" * 4)
    try:
        done = subprocess.run([sys.executable, "-m", "ncframe", "pipeline", "table1", "--preset", "smoke", "--no-report",
                               "--executor", "dask", "--scheduler", address, "--out", str(tmp_path / "o")],
                              capture_output=True, text=True, timeout=120)
    finally:
        server.close()
    assert done.returncode == 1 and f"cannot connect to the scheduler at '{address}'" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "o").exists()
    with pytest.raises(ConfigError, match="--scheduler is empty; give the scheduler's address"):
        DaskExecutor(scheduler=" ")
    # --workers with --scheduler did nothing, and the manifest recorded it as if it had
    both = CliRunner().invoke(main, ["pipeline", "table1", "--preset", "smoke", "--executor", "dask", "--scheduler",
                                     "tcp://127.0.0.1:1", "--workers", "4", "--out", str(tmp_path / "w")])
    assert both.exit_code == 1 and "with --scheduler the cluster's own workers run the stages" in both.output
    assert not (tmp_path / "w").exists()


def _sleep_then(item: float) -> float:
    time.sleep(item)
    return item


def test_dask_results_are_released_once_taken_and_the_cluster_counts_its_workers():
    """A finished stage's result, once written, is dropped from the cluster (held, a worker's death made dask
    compute it again); the progress line counts an existing scheduler's workers (it said 1 whatever they were)."""
    local = DaskExecutor(workers=2)
    try:
        local.start()
        executor = DaskExecutor(scheduler=local._cluster.scheduler_address)
        executor.start()
        assert executor.settings()["workers"] is None and executor.capacity() == 2

        def held_results(dask_scheduler):
            return sum(1 for task in dask_scheduler.tasks.values() if task.state == "memory")

        seen = []

        def follow(result):
            deadline = time.monotonic() + 20
            while executor._client.run_on_scheduler(held_results) and time.monotonic() < deadline:
                time.sleep(0.05)
            seen.append(executor._client.run_on_scheduler(held_results))
            return [result / 2] if result > 0.1 else []

        assert sorted(executor.run_chained(_sleep_then, [0.2], follow)) == [0.1, 0.2]
        assert seen == [0, 0]
        executor.close()
    finally:
        local.close()


def test_another_thread_count_is_the_same_experiment_on_resume_and_in_a_combined_report(tmp_path):
    """threads changes no result: resuming with another says nothing about changed defaults, and two runs that
    differ only in it combine into one report."""
    from dataclasses import replace

    config = load_pipeline("table1", preset="smoke", arms=["start"])
    one, two = (replace(config, simulator_settings={**config.simulator_settings, "threads": n}) for n in (1, 2))
    run_pipeline(one, tmp_path / "a", LocalExecutor(workers=1), stream=io.StringIO())
    run_pipeline(two, tmp_path / "b", LocalExecutor(workers=1), stream=io.StringIO())
    for table in ("stages", "generations"):
        pd.testing.assert_frame_equal(read(tmp_path / "a", table), read(tmp_path / "b", table))
    _drop_one_stage(tmp_path / "a")
    said = io.StringIO()
    assert run_pipeline(two, tmp_path / "a", LocalExecutor(workers=1), stream=said).ran == 1
    assert "warning" not in said.getvalue(), said.getvalue()
    result = CliRunner().invoke(main, ["report", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "c"),
                                       "--no-figures", "--no-routes"])
    assert result.exit_code == 0, result.output
    report = (tmp_path / "c" / "report.md").read_text()
    assert "resolved settings differ" not in report


def test_an_executor_that_follows_a_result_before_yielding_it_is_named(tmp_path):
    """The next stage of a lineage starts from this one's network, which is written when the result is yielded:
    following first failed inside the next stage, blaming it and its plugins."""
    from ncframe.api import Executor
    from ncframe.errors import ExecutorError

    class Eager(Executor):
        name = "eager"
        description = "follows too early"

        def __init__(self, **settings):
            if settings:
                raise ConfigError(f"executor 'eager': unknown setting(s) {sorted(settings)}")

        def run(self, fn, items):
            return (fn(item) for item in items)

        def run_chained(self, fn, items, follow):
            queue = list(items)
            while queue:
                result = fn(queue.pop(0))
                queue.extend(follow(result))  # before the caller has taken it
                yield result

    text = PIPELINE.format(repeats=1, generations=2).replace(
        'name = "wide"\ntopology = "wide.json"', 'name = "wide"\ntopology = "wide.json"\nstrategy = "random"\nsteps = 1')
    config = load_pipeline(str(write_pipeline(tmp_path, text=text)))
    with pytest.raises(ExecutorError, match="executor 'eager' called follow\\(result\\) before yielding the result of "
                                            "stage wide-r000-s0.parquet"):
        run_pipeline(config, tmp_path / "out", Eager(), stream=io.StringIO())
    from ncframe.testing import check_executor

    with pytest.raises(AssertionError, match=r"called follow\(3\) before yielding that result"):
        check_executor(Eager)  # the conformance checker finds it too, in a plugin author's own tests
    assert run_pipeline(config, tmp_path / "out", LocalExecutor(workers=1), stream=io.StringIO()).ran >= 1
