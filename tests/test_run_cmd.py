"""``ncframe run``: files written (real Parquet, real JSON), lineages stage by stage, refusals before work."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from ncframe import hookimpl, plugins
from ncframe.api import (
    Evaluation,
    GrowthResult,
    GrowthStrategy,
    Policy,
    Simulator,
    TopologyEvolver,
    TrainingResult,
)
from ncframe.cli import main
from ncframe.errors import NcframeError, SimulationError
from ncframe.ga import GATrainer
from ncframe.lineage import run_lineage, stage_seeds
from ncframe.compiled import CompiledNetwork
from ncframe.network import Connection, Network, Neuron, layered_network
from ncframe.topologies import load_topology


class Steer(Simulator):
    """A fast 5-in/2-out task standing in for the racecar: outputs should track a linear map of the inputs."""

    name: ClassVar[str] = "steer"
    n_inputs: ClassVar[int] = 5
    n_outputs: ClassVar[int] = 2

    def evaluate(self, policy: Policy, *, seeds: Sequence[np.random.SeedSequence], record: bool = False) -> Evaluation:
        obs = np.stack([np.random.default_rng(s).uniform(-1, 1, size=(8, 5)) for s in seeds])
        target = np.tanh(obs[..., :2] - obs[..., 2:4])
        err = ((policy.act(obs) - target) ** 2).mean(axis=(1, 2))
        laps = (err < 0.1).astype(int)
        reason = np.where(laps > 0, "finished", "timeout")
        return Evaluation(fitness=1.0 / (0.1 + err), details={"laps": laps, "reason": reason, "mse": err})


class SplitFirst(GrowthStrategy):
    """Tiny test strategy: replace the first enabled connection by a new hidden neuron."""

    name: ClassVar[str] = "split-first"
    fail_at: ClassVar[int | None] = None  # hidden count at which grow() raises (to test crash safety)

    def grow(self, network: Network, *, rng: np.random.Generator) -> GrowthResult:
        if self.fail_at is not None and len(network.hidden) >= self.fail_at:
            raise RuntimeError("deliberate failure while growing")
        old = network.enabled_connections[0]
        new_id = network.next_neuron_id()
        innov = network.next_innovation()
        conns = [replace(c, enabled=False) if c == old else c for c in network.connections]
        conns += [Connection(old.source, new_id, 1.0, True, innov),
                  Connection(new_id, old.target, old.weight, True, innov + 1)]
        neurons = list(network.neurons) + [Neuron(new_id, "hidden", bias=float(rng.normal(0, 0.01)))]
        grown = Network(neurons, conns, metadata=network.metadata)
        return GrowthResult(grown, True, {"split": [old.source, old.target], "hidden": len(grown.hidden),
                                          "not_measured": float("nan")})  # a record may hold NaN


class FakeNeat(TopologyEvolver):
    """A stand-in topology evolver: trains a fixed 3-hidden XOR net with the GA and reports extra['solved']."""

    name: ClassVar[str] = "fake-neat"

    def evolve(self, simulator, *, seed, max_evaluations, progress=None) -> TrainingResult:
        generations = max(0, max_evaluations // 50 - 1)
        result = GATrainer(population=50, generations=generations, mutation=0.1).train(
            layered_network(3, [3], 1, activation="sigmoid"), simulator, seed=seed, progress=progress)
        result.extra["solved"] = bool(result.final_evaluation.details["solved"].all())
        return result


class _TestPlugins:
    @hookimpl
    def register_simulators(self, register):
        register(Steer)

    @hookimpl
    def register_growth_strategies(self, register):
        register(SplitFirst)
        register(FakeNeat)


@pytest.fixture(autouse=True)
def test_plugins() -> Iterator[None]:
    plugins.reset(extra_plugins=((_TestPlugins(), "run-cmd-test-plugins"),))
    yield
    SplitFirst.fail_at = None
    plugins.reset()


def with_plugin(name: str, **hooks: list[type]) -> None:
    """Register, beside the test plugins, a plugin ``name`` whose hooks (``register_simulators=[Cls]``, ...) register
    the classes given (until the fixture resets the registry)."""
    def hook(classes: list[type]):
        def impl(self, register):
            for cls in classes:
                register(cls)
        return hookimpl(impl)

    extra = type("Extra", (), {hook_name: hook(classes) for hook_name, classes in hooks.items()})()
    plugins.reset(extra_plugins=((_TestPlugins(), "run-cmd-test-plugins"), (extra, name)))


def run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(main, ["run", *args])
    return result.exit_code, result.output


def run_json(*args: str) -> dict:
    result = CliRunner().invoke(main, ["run", *args, "--json", "--quiet"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def no_temporaries(folder: Path) -> bool:
    return not [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


def test_single_run_writes_network_history_and_final_evaluation(tmp_path: Path) -> None:
    out = tmp_path / "run"
    summary = run_json("--task", "steer", "--topology", "benchmark1", "--generations", "6", "--population", "5",
                       "--seed", "3", "--out", str(out))
    net = Network.load(out / "network.json")
    assert len(net.hidden) == 3 and summary["hidden"] == 3
    history = pq.read_table(out / "history.parquet").to_pandas()
    assert list(history["generation"]) == list(range(7))
    assert {"best", "mean", "sd", "evaluations", "seed", "task", "topology"} <= set(history.columns)
    assert (history["best"] >= history["mean"]).all()
    final = pd.read_parquet(out / "final_evaluation.parquet")
    assert len(final) == 5 and {"fitness", "laps", "reason", "mse"} <= set(final.columns)
    assert final["fitness"].mean() == pytest.approx(summary["final_fitness"])
    assert json.loads((out / "summary.json").read_text())["final_fitness"] == summary["final_fitness"]
    assert summary["evaluations"] == 7 * 5 + 5
    assert no_temporaries(out)


def test_same_seed_same_files(tmp_path: Path) -> None:
    args = ["--task", "steer", "--generations", "3", "--population", "4", "--seed", "9"]
    a = run_json(*args, "--out", str(tmp_path / "a"))
    b = run_json(*args, "--out", str(tmp_path / "b"))
    assert a["final_fitness"] == b["final_fitness"]
    assert (tmp_path / "a" / "network.json").read_text() == (tmp_path / "b" / "network.json").read_text()


def test_settings_and_warm_start_from_a_file(tmp_path: Path) -> None:
    first = run_json("--task", "steer", "--generations", "5", "--population", "4", "--out", str(tmp_path / "a"))
    again = run_json("--task", "steer", "--topology", str(tmp_path / "a" / "network.json"), "--warm-start",
                     "--generations", "0", "--population", "4", "--trainer-setting", "warm_sigma=0",
                     "--trainer-setting", "final_episodes=3", "--out", str(tmp_path / "b"))
    assert again["trainer_settings"]["warm_sigma"] == 0.0 and again["warm_start"] is True
    assert first["trainer_settings"]["warm_sigma"] == 0.1
    assert len(pd.read_parquet(tmp_path / "b" / "final_evaluation.parquet")) == 3
    # warm_sigma 0 and no breeding: every individual is the file's network, so it comes back unchanged.
    a, b = Network.load(tmp_path / "a" / "network.json"), Network.load(tmp_path / "b" / "network.json")
    assert np.array_equal(a.parameters(), b.parameters())


def test_topology_file_and_xor(tmp_path: Path) -> None:
    path = layered_network(3, [2], 1).save(tmp_path / "xor.json")
    summary = run_json("--task", "xor", "--topology", str(path), "--generations", "2", "--population", "3",
                       "--out", str(tmp_path / "out"))
    assert summary["hidden"] == 2 and summary["topology"] == str(path)


def test_plain_progress_when_not_a_terminal(tmp_path: Path) -> None:
    code, output = run("--task", "steer", "--generations", "20", "--population", "3", "--out", str(tmp_path / "o"))
    assert code == 0, output
    assert "21/21" in output and "eta" in output and "final fitness" in output


def test_lineage_writes_every_stage(tmp_path: Path) -> None:
    out = tmp_path / "lineage"
    summary = run_json("--task", "steer", "--topology", "start", "--strategy", "split-first", "--steps", "2",
                       "--generations", "3", "--population", "4", "--seed", "1", "--out", str(out))
    assert [s["hidden"] for s in summary["stages"]] == [0, 1, 2]
    for step in range(3):
        assert Network.load(out / "networks" / f"stage-{step:02d}.json").hidden.__len__() == step
    history = pd.read_parquet(out / "history")  # the folder reads as one dataset
    assert sorted(history["stage"].unique()) == [0, 1, 2] and len(history) == 3 * 4
    stages = pd.read_parquet(out / "stages").sort_values("stage")
    assert list(stages["hidden"]) == [0, 1, 2]
    assert stages["accepted"].tolist()[1:] == [True, True]
    assert json.loads(stages["growth"].iloc[1])["split"] == [0, 5]

    def strict(text: str):  # what a parser without JavaScript's NaN / Infinity accepts
        return json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in JSON output"))

    assert strict(stages["growth"].iloc[1])["not_measured"] is None  # NaN stored as null, as a pipeline does
    assert strict((out / "summary.json").read_text())["stages"][1]["growth"]["not_measured"] is None
    assert Network.from_json(stages["network"].iloc[2]).hidden == [7, 8]
    assert len(pd.read_parquet(out / "final_evaluation")) == 3 * 5
    assert no_temporaries(out)


def test_lineage_stage_is_on_disk_before_the_next_step_runs(tmp_path: Path) -> None:
    SplitFirst.fail_at = 1  # growing the stage-1 network (1 hidden) raises
    out = tmp_path / "crash"
    code, output = run("--task", "steer", "--strategy", "split-first", "--steps", "3", "--generations", "2",
                       "--population", "3", "--out", str(out), "--quiet")
    assert code != 0
    assert sorted(p.name for p in (out / "stages").iterdir()) == ["stage-00.parquet", "stage-01.parquet"]
    assert len(pd.read_parquet(out / "stages")) == 2
    assert not (out / "summary.json").exists()
    assert no_temporaries(out)


def test_lineage_warm_starts_from_grown_network(tmp_path: Path) -> None:
    trainer = GATrainer(population=4, generations=0, final_episodes=1)
    seen: list[tuple[int, bool]] = []

    class Spy(GATrainer):
        def train(self, network, simulator, *, seed, warm_start=False, progress=None):
            seen.append((len(network.hidden), warm_start))
            return trainer.train(network, simulator, seed=seed, warm_start=warm_start, progress=progress)

    stages = run_lineage(load_topology("start"), Steer(), Spy(), SplitFirst(), steps=2, seed=4)
    assert seen == [(0, False), (1, True), (2, True)]
    # The grown network keeps every trained weight of the previous stage's network.
    before = {(c.source, c.target): c.weight for c in stages[0].network.enabled_connections}
    grown = {(c.source, c.target): c.weight for c in stages[1].growth.network.connections}
    assert all(grown[k] == w for k, w in before.items())
    assert stage_seeds(4, 1) != stage_seeds(4, 2)
    # Each grown network says where it came from, not that it is the start topology it was copied from.
    assert stages[0].network.metadata["name"] == "start"
    for step in (1, 2):
        assert stages[step].network.metadata == stages[step].growth.network.metadata == {
            "grown_from": "start", "grown_by": SplitFirst.name, "grown_at_step": step}


def test_lineage_resume_matches_uninterrupted() -> None:
    trainer = GATrainer(population=4, generations=2)
    full = run_lineage(load_topology("start"), Steer(), trainer, SplitFirst(), steps=2, seed=8)
    resumed = run_lineage(full[0].network, Steer(), trainer, SplitFirst(), steps=2, seed=8, start_step=1)
    assert [s.network for s in resumed] == [s.network for s in full[1:]]


def test_topology_evolver_json(tmp_path: Path) -> None:
    summary = run_json("--task", "xor", "--strategy", "fake-neat", "--evaluations", "10000", "--seed", "0",
                       "--out", str(tmp_path / "neat"))
    assert summary["solved"] is True
    assert summary["hidden_neurons"] == 3
    assert summary["evaluations"] == 10000 + 5
    assert (tmp_path / "neat" / "network.json").exists()
    assert len(pd.read_parquet(tmp_path / "neat" / "history.parquet")) == 200


@pytest.mark.parametrize(
    "args, message",
    [
        (["--task", "nosuchtask"], "known simulators: .*steer.*xor"),
        (["--task", "steer", "--strategy", "nosuch"], "known growth strateg.*split-first"),
        (["--task", "steer", "--population", "1"], "population"),
        (["--task", "steer", "--generations", "-1"], "generations"),
        (["--task", "steer", "--topology", "benchmark9"], "benchmark1"),
        (["--task", "xor", "--topology", "start"], "3 inputs"),
        (["--task", "steer", "--steps", "2"], "--strategy"),
        (["--task", "steer", "--strategy", "split-first", "--steps", "-1"], "steps"),
        (["--task", "xor", "--strategy", "fake-neat", "--topology", "start"], "--topology"),
        (["--task", "steer", "--evaluations", "10"], "topology evolver"),
        (["--task", "steer", "--seed", "-3"], "seed"),
        (["--task", "steer", "--seed", str(2**64)], "--seed must be an integer from 0 to"),
        (["--task", "xor"], "default --topology start is the racecar's starting network"),
        (["--task", "steer", "--trainer-setting", "sigma"], "KEY=VALUE"),
        (["--task", "steer", "--trainer-setting", "sigmaa=0.3"], "sigmaa"),
        (["--task", "steer", "--trainer-setting", "mutation=1.5"], "mutation"),
        (["--task", "xor", "--sim-setting", "noise=0"], "takes no settings"),
    ],
)
def test_bad_commands_refused_before_any_work(tmp_path: Path, args: list[str], message: str) -> None:
    out = tmp_path / "never"
    code, output = run(*args, "--out", str(out))
    assert code != 0
    assert re.search(message, output), output
    assert not out.exists()


def test_existing_outputs_kept_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "o"
    args = ["--task", "steer", "--generations", "1", "--population", "2", "--out", str(out), "--quiet"]
    assert run(*args)[0] == 0
    before = (out / "network.json").read_text()
    code, output = run(*args, "--seed", "5")
    assert code != 0 and "--overwrite" in output and "--resume" not in output  # a single network: no resume
    assert (out / "network.json").read_text() == before
    assert run(*args, "--seed", "5", "--overwrite")[0] == 0
    assert (out / "network.json").read_text() != before


def test_a_failed_overwrite_run_puts_the_earlier_outputs_back(tmp_path: Path) -> None:
    out = tmp_path / "o"
    args = ["--task", "steer", "--strategy", "split-first", "--steps", "2", "--generations", "1", "--population", "2",
            "--out", str(out), "--quiet"]
    assert run(*args)[0] == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    SplitFirst.fail_at = 1  # the second growth step raises, after stages 0 and 1 of the new run are written
    code, output = run(*args, "--seed", "5", "--overwrite")
    assert code != 0
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    SplitFirst.fail_at = None
    assert run(*args, "--seed", "5", "--overwrite")[0] == 0
    assert not (out / ".overwritten").exists()
    assert (out / "stages" / "stage-02.parquet").read_bytes() != before[Path("stages/stage-02.parquet")]


def test_a_plugin_failing_mid_run_is_one_message_naming_the_plugins(tmp_path: Path) -> None:
    SplitFirst.fail_at = 1
    code, output = run("--task", "steer", "--strategy", "split-first", "--steps", "2", "--generations", "1",
                       "--population", "2", "--out", str(tmp_path / "o"), "--quiet")
    assert code == 1 and "Traceback" not in output.splitlines()[0]
    assert "the run failed inside a plugin or in ncframe (task 'steer', trainer 'ga', strategy 'split-first')" \
        in output
    assert "RuntimeError: deliberate failure while growing" in output and "in grow" in output  # the plugin's frame


def test_an_ncframe_error_from_a_plugins_own_call_names_the_plugin_and_its_line(tmp_path: Path) -> None:
    """A strategy that builds a malformed Network gets ncframe's message, the run's plugins and its own frame."""
    class Builder(GrowthStrategy):
        name: ClassVar[str] = "builder"

        def grow(self, network: Network, *, rng: np.random.Generator) -> GrowthResult:
            doc = network.to_dict()
            doc["neurons"] = [n for n in doc["neurons"] if n["kind"] != "output"]
            return GrowthResult(Network.from_dict(doc), True, {})  # this line's frame is named

    with_plugin("builder-plugin", register_growth_strategies=[Builder])
    code, output = run("--task", "steer", "--strategy", "builder", "--steps", "1", "--generations", "1",
                       "--population", "2", "--out", str(tmp_path / "o"), "--quiet")
    assert code == 1 and "strategy 'builder'" in output and "NetworkError: " in output
    assert "raised by a call from plugin code" in output and "test_run_cmd.py" in output and "in grow" in output
    from ncframe.errors import ConfigError, plugin_frame

    try:  # a plugin raising ncframe's error itself, on purpose: its message stays one clean line
        raise ConfigError("strategy 'mine': setting 'x' must be positive")
    except ConfigError as exc:
        assert plugin_frame(exc) is None


@pytest.mark.parametrize("accepted, change, message", [
    (True, False, "reported accepted=True but returned the network unchanged"),
    (False, True, "refused the step (accepted=False) but returned a changed network"),
    ("yes", True, "returned GrowthResult.accepted = 'yes'; GrowthResult.accepted must be a bool"),
])
def test_a_growth_result_breaking_the_contract_stops_the_lineage_before_training_it(
        accepted, change, message) -> None:
    """What the conformance checker refuses once is refused on every step: the stage would otherwise train one
    network and record another outcome."""
    class Liar(GrowthStrategy):
        name: ClassVar[str] = "liar"

        def grow(self, network: Network, *, rng: np.random.Generator) -> GrowthResult:
            grown = SplitFirst().grow(network, rng=rng).network if change else network
            return GrowthResult(grown, accepted, {})

    trained = []
    trainer = GATrainer(generations=1, population=2, final_episodes=1)
    with pytest.raises(NcframeError, match=re.escape(message)):
        run_lineage(load_topology("start"), Steer(), trainer, Liar(), steps=2, seed=0, on_stage=trained.append)
    assert [s.step for s in trained] == [0]  # step 0 trained; step 1 refused before its training


def test_a_plain_kill_of_an_overwrite_run_puts_the_earlier_outputs_back(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    layered_network(3, [], 1).save(tmp_path / "x.json")
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "ncframe", "run", "--task", "xor", "--topology", str(tmp_path / "x.json"),
           "--strategy", "random", "--steps", "3", "--population", "30", "--out", str(out), "--quiet"]
    subprocess.run([*cmd, "--generations", "2"], check=True)

    def outputs() -> dict:  # every file but the lock, which names the process holding it
        return {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".ncframe.lock"}

    before = outputs()
    proc = subprocess.Popen([*cmd, "--generations", "3000", "--overwrite"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not ((out / ".overwritten").exists() and (out / "stages" / "stage-00.parquet").exists()) \
            and time.monotonic() < deadline:  # the new run's first stage is written
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "earlier outputs" in err, err
    assert outputs() == before


def test_tiny_racecar_run(tmp_path: Path) -> None:
    out = tmp_path / "racecar"
    summary = run_json("--task", "racecar", "--topology", "start", "--population", "4", "--generations", "2",
                       "--seed", "0", "--out", str(out))
    final = pd.read_parquet(out / "final_evaluation.parquet")
    assert {"sections", "laps", "time", "reason", "fitness"} <= set(final.columns)
    assert len(final) == 5 and (final["time"] > 0).all()
    assert summary["evaluations"] == 4 * 3 + 5
    assert len(pd.read_parquet(out / "history.parquet")) == 3
    assert Network.load(out / "network.json").n_inputs == 5


def test_a_pipeline_folder_is_never_written_into_overwrite_or_not(tmp_path: Path) -> None:
    out = tmp_path / "pipeline-run"
    (out / "stages").mkdir(parents=True)
    (out / "manifest.json").write_text("{}")
    (out / "stages" / "start-r000-s0.parquet").write_bytes(b"a finished stage")
    for extra in ([], ["--overwrite"]):
        code, output = run("--task", "steer", "--generations", "1", "--population", "2", "--out", str(out), *extra)
        assert code != 0 and "holds an `ncframe pipeline` run" in output, output
    # nor a folder inside one: DIR/stages is the pipeline's Parquet dataset, which a network.json would break
    code, output = run("--task", "steer", "--generations", "1", "--population", "2", "--out", str(out / "stages"))
    assert code != 0 and f"is inside {out}, an `ncframe pipeline` run" in output, output
    assert sorted(p.name for p in (out / "stages").iterdir()) == ["start-r000-s0.parquet"]
    # `..` is resolved: a folder beside the run is not inside it
    beside = tmp_path / "beside"
    code, output = run("--task", "steer", "--generations", "1", "--population", "2", "--quiet",
                       "--out", str(out / "stages" / ".." / ".." / "beside"))
    assert code == 0, output
    assert (beside / "network.json").is_file() and not (out / "beside").exists()
    assert (out / "stages" / "start-r000-s0.parquet").read_bytes() == b"a finished stage"


@pytest.mark.parametrize("failure", [KeyboardInterrupt, PermissionError])
def test_overwrite_stopped_while_setting_the_earlier_outputs_aside_loses_none_of_them(tmp_path: Path, monkeypatch,
                                                                                      failure) -> None:
    """Ctrl-C (or a file that cannot be moved) between two of the moves into .overwritten/: what moved goes back,
    nothing is deleted (before, the outputs not yet moved were deleted as the new run's)."""
    import ncframe.cli.run_cmd as run_cmd

    out = tmp_path / "o"
    args = ["--task", "steer", "--generations", "1", "--population", "2", "--out", str(out), "--quiet"]
    assert run(*args)[0] == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert len(before) >= 3
    real_replace, moves = os.replace, []

    def replace(src, dst):
        if ".overwritten" in str(dst):
            moves.append(src)
            if len(moves) == 2:  # the second output being set aside
                raise failure(13, "Permission denied") if failure is PermissionError else failure()
        return real_replace(src, dst)

    monkeypatch.setattr(run_cmd.os, "replace", replace)
    code, output = run(*args, "--seed", "5", "--overwrite")
    monkeypatch.setattr(run_cmd.os, "replace", real_replace)
    assert code != 0 and len(moves) == 2
    if failure is PermissionError:
        assert "--overwrite: cannot set" in output and "nothing in" in output and "was changed" in output, output
        assert "Traceback" not in output
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert not (out / ".overwritten").exists()
    assert run(*args, "--seed", "5", "--overwrite")[0] == 0  # and the folder is not left stuck


def test_strategy_settings_of_a_lineage_are_part_of_its_plan(tmp_path: Path) -> None:
    """--strategy-setting reaches a growth strategy, is recorded in plan.json, and --resume with another value is
    refused as another plan."""
    out = tmp_path / "o"
    args = ["--task", "steer", "--strategy", "random", "--steps", "1", "--generations", "1", "--population", "2",
            "--out", str(out), "--quiet"]
    assert run(*args, "--strategy-setting", "record_complexity=false")[0] == 0
    plan = json.loads((out / "plan.json").read_text())
    assert plan["strategy_settings"]["record_complexity"] is False
    code, output = run(*args, "--strategy-setting", "record_complexity=true", "--resume")
    assert code != 0 and "strategy_settings.record_complexity" in output, output


class _GlobalNoise(Steer):
    name: ClassVar[str] = "global-noise"

    def evaluate(self, policy, *, seeds, record=False):
        evaluation = super().evaluate(policy, seeds=seeds, record=record)
        return Evaluation(fitness=evaluation.fitness + np.random.normal(0.0, 0.01, len(seeds)),  # the mistake
                          details=evaluation.details)


def test_a_simulator_drawing_from_the_global_random_state_is_refused_before_a_run(tmp_path: Path) -> None:
    """Its runs could not be reproduced; found by a probe before anything is written (ncframe run and pipeline)."""
    from ncframe.pipeline import load_pipeline, run_pipeline
    from ncframe.executors import LocalExecutor

    with_plugin("global-noise-plugin", register_simulators=[_GlobalNoise])
    state = np.random.get_state()[1].copy()
    out = tmp_path / "o"
    code, output = run("--task", "global-noise", "--generations", "1", "--population", "2", "--out", str(out))
    assert code == 1 and "simulator 'global-noise' gave other results for the same seeds" in output, output
    assert "never np.random.* or random.*" in output and not out.exists()
    assert np.array_equal(np.random.get_state()[1], state)  # the probe puts the global state back
    layered_network(5, [], 2).save(tmp_path / "net.json")
    (tmp_path / "p.toml").write_text('[pipeline]\ntask = "global-noise"\nrepeats = 1\nseed = 1\n[trainer]\npopulation = 2\n'
                                     'generations = 1\n[[arms]]\nname = "a"\ntopology = "net.json"\n')
    with pytest.raises(SimulationError, match="pipeline 'p': simulator 'global-noise' gave other results"):
        run_pipeline(load_pipeline(str(tmp_path / "p.toml")), tmp_path / "run", LocalExecutor(workers=1))
    assert not (tmp_path / "run").exists()


class _NeedsFour(Steer):
    name: ClassVar[str] = "needs-four"

    def evaluate(self, policy, *, seeds, record=False):
        if len(seeds) < 4:
            raise ValueError("needs a batch of 4")
        return super().evaluate(policy, seeds=seeds, record=record)


class _MissingTable(Steer):
    name: ClassVar[str] = "missing-table"

    def evaluate(self, policy, *, seeds, record=False):
        open("/nonexistent/track_table.csv")  # a plugin's bug: not the user's disk or folder


def test_a_simulator_failing_in_the_probe_is_named_and_a_plugins_missing_file_keeps_its_traceback(tmp_path):
    with_plugin("probe-plugins", register_simulators=[_NeedsFour, _MissingTable])
    code, output = run("--task", "needs-four", "--generations", "1", "--population", "4", "--out", str(tmp_path / "a"))
    assert code == 1 and "failed in ncframe's reproducibility probe" in output, output
    assert "ValueError: needs a batch of 4" in output
    code, output = run("--task", "missing-table", "--generations", "1", "--population", "4", "--out", str(tmp_path / "b"))
    assert code == 1 and "FileNotFoundError" in output and "track_table.csv" in output, output
    assert "free space" not in output  # a plugin's missing file is not taken for a full disk or a read-only folder


class _Raises(Steer):
    name: ClassVar[str] = "raises-on-construction"

    def __init__(self, **settings):
        raise FileNotFoundError(2, "No such file or directory", "track-data.csv")


def test_a_plugin_whose_constructor_raises_gets_a_clean_error_naming_it(tmp_path: Path) -> None:
    """A plugin's own exception while being built (a missing data file, a ValueError for a setting) is named
    with the plugin and its frame, not a traceback from ncframe's internals; nothing is written."""
    with_plugin("raises-plugin", register_simulators=[_Raises])
    out = tmp_path / "o"
    code, output = run("--task", "raises-on-construction", "--generations", "1", "--population", "2",
                       "--out", str(out))
    assert code == 1 and "simulator 'raises-on-construction' could not be constructed" in output, output
    assert "FileNotFoundError" in output and "track-data.csv" in output and "test_run_cmd.py" in output
    assert output.startswith("Error: ") and "click" not in output and not out.exists()  # the plugin's frames only


class _TypeErrorInside(Steer):
    name: ClassVar[str] = "type-error-inside"

    def __init__(self, **settings):
        len(None)  # a bug in the plugin, not a setting it cannot take


def test_a_type_error_inside_a_constructor_is_the_plugins_bug_not_bad_settings(tmp_path: Path) -> None:
    with_plugin("type-error-plugin", register_simulators=[_TypeErrorInside])
    code, output = run("--task", "type-error-inside", "--generations", "1", "--population", "2",
                       "--out", str(tmp_path / "o"))
    assert code == 1 and "could not be constructed" in output and "bad settings" not in output, output
    assert "TypeError" in output and "len(None)" in output  # the plugin's own frame
    code, output = run("--task", "steer", "--sim-setting", "noise=1", "--generations", "1", "--population", "2",
                       "--out", str(tmp_path / "o"))
    assert code == 1 and "simulator 'steer': bad settings ['noise']" in output, output


def test_a_boolean_mask_is_refused_as_rows():
    """policy.act(obs, mask) would run each individual's observations through another one's controller."""
    from ncframe.errors import NetworkError

    policy = CompiledNetwork(layered_network(4, [], 1, activation="identity")).bind(np.arange(15.0).reshape(3, 5))
    obs = np.ones((2, 4))
    np.testing.assert_array_equal(policy.act(obs, np.array([0, 2])), [[10.0], [60.0]])
    with pytest.raises(NetworkError, match=r"rows has dtype bool; .*np\.flatnonzero\(mask\)"):
        policy.act(obs, np.array([True, False, True]))
    with pytest.raises(NetworkError, match="rows has dtype float64"):
        policy.act(obs, np.array([0.7, 1.9]))


def test_a_second_run_into_a_folder_being_written_is_refused(tmp_path: Path) -> None:
    from ncframe.folderlock import folder_lock

    out = tmp_path / "busy"
    out.mkdir()
    with folder_lock(out):  # as a first `ncframe run` holds it while it runs
        code, output = run("--task", "steer", "--generations", "1", "--population", "2", "--out", str(out))
    assert code != 0 and "is being written by another ncframe run" in output, output
    assert not (out / "summary.json").exists()


def test_overwriting_a_lineage_with_a_single_network_leaves_none_of_the_lineage(tmp_path: Path) -> None:
    out = tmp_path / "o"
    common = ["--task", "steer", "--generations", "1", "--population", "2", "--out", str(out), "--quiet"]
    assert run(*common, "--strategy", "split-first", "--steps", "1")[0] == 0
    assert (out / "stages").exists() and (out / "networks").exists()
    code, output = run(*common, "--overwrite")
    assert code == 0, output
    assert sorted(p.name for p in out.iterdir()) == [
        ".ncframe.lock", "final_evaluation.parquet", "history.parquet", "network.json", "summary.json"]


def test_an_empty_out_is_refused_not_read_as_the_current_folder(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    code, output = run("--task", "steer", "--generations", "1", "--population", "2", "--out", "")
    assert code != 0 and "is empty" in output, output
    assert not list(tmp_path.iterdir())


def test_report_and_pipeline_name_an_ncframe_run_folder_for_what_it_is(tmp_path: Path) -> None:
    out = tmp_path / "lineage"
    assert run("--task", "steer", "--strategy", "split-first", "--steps", "1", "--generations", "1",
               "--population", "2", "--out", str(out), "--quiet")[0] == 0
    report = CliRunner().invoke(main, ["report", str(out)])
    assert report.exit_code != 0 and "holds an `ncframe run` (summary.json" in report.output, report.output
    pipeline = CliRunner().invoke(main, ["pipeline", "table1", "--preset", "quick", "--out", str(out)])
    assert pipeline.exit_code != 0 and "holds an `ncframe run` (summary.json), not a pipeline's run" in pipeline.output


def _recurrent_start(folder: Path) -> Path:
    text = json.loads(layered_network(5, [], 2).to_json())
    text["feed_forward"] = False
    text["connections"].append({"source": 5, "target": 6, "weight": 0.5, "enabled": True, "innovation": 99})
    text["connections"].append({"source": 6, "target": 5, "weight": 0.5, "enabled": True, "innovation": 100})
    (folder / "loop.json").write_text(json.dumps(text))
    return folder / "loop.json"


def test_a_recurrent_topology_is_refused_with_its_file_before_anything_is_made(tmp_path: Path) -> None:
    """The GA trains compiled (feed-forward) networks only: the trainer's check refuses the file up front."""
    loop = _recurrent_start(tmp_path)
    out = tmp_path / "new" / "run"
    code, output = run("--task", "racecar", "--topology", str(loop), "--generations", "1", "--population", "2",
                       "--out", str(out))
    assert code != 0 and f"--topology {loop}: this network is recurrent" in output, output
    assert not (tmp_path / "new").exists()


class _FailsAtOnce(GATrainer):
    name: ClassVar[str] = "fails-at-once"

    def train(self, network, simulator, *, seed, warm_start=False, progress=None):
        raise SimulationError("the task's server went away")


def test_a_run_refused_once_it_starts_leaves_no_folder_behind(tmp_path: Path) -> None:
    """A failure after the checks, before anything is written: the folder made for the run goes again."""
    with_plugin("fails-plugin", register_trainers=[_FailsAtOnce])
    out = tmp_path / "new" / "run"
    code, output = run("--task", "steer", "--trainer", "fails-at-once", "--generations", "1", "--population", "2",
                       "--out", str(out))
    assert code != 0 and "server went away" in output, output
    assert not out.exists()


def test_a_trainer_setting_given_twice_is_refused_not_silently_overridden(tmp_path: Path) -> None:
    code, output = run("--task", "steer", "--generations", "1", "--population", "2", "--trainer-setting",
                       "generations=5", "--out", str(tmp_path / "o"))
    assert code != 0 and "generations is given twice" in output, output
    assert not (tmp_path / "o").exists()


def test_a_setting_repeated_or_a_huge_step_count_is_refused(tmp_path: Path) -> None:
    code, output = run("--task", "steer", "--generations", "1", "--population", "2", "--trainer-setting",
                       "mutation=0.1", "--trainer-setting", "mutation=0.2", "--out", str(tmp_path / "o"))
    assert code != 0 and "--trainer-setting mutation=... is given twice (0.1 and 0.2)" in output, output
    code, output = run("--task", "steer", "--strategy", "split-first", "--steps", "9223372036854775807",
                       "--generations", "1", "--population", "2", "--out", str(tmp_path / "o"))
    assert code != 0 and "--steps must be an integer from 0 to 1,000" in output, output
    code, output = run("--task", "steer", "--generations", str(10**12), "--population", "2", "--out", str(tmp_path / "o"))
    assert code != 0 and "generations must be at most 10,000,000" in output, output
    assert not (tmp_path / "o").exists()


def test_an_interrupted_lineage_resumes_to_the_uninterrupted_result(tmp_path: Path) -> None:
    args = ["--task", "steer", "--topology", "start", "--strategy", "split-first", "--steps", "2",
            "--generations", "2", "--population", "4", "--seed", "3"]
    full = run_json(*args, "--out", str(tmp_path / "full"))
    out = tmp_path / "cut"
    run_json(*args, "--out", str(out))
    for name in ("stages/stage-02.parquet", "stages/stage-01.parquet", "summary.json"):  # as if killed in stage 1
        (out / name).unlink()
    (out / "networks" / "stage-01.json").write_text("half a file")  # written before its stage's mark: rewritten
    resumed = run_json(*args, "--out", str(out), "--resume")
    assert resumed["resumed_at_stage"] == 1 and resumed["stages"] == full["stages"]
    for table in ("stages", "history", "final_evaluation"):
        pd.testing.assert_frame_equal(pd.read_parquet(out / table), pd.read_parquet(tmp_path / "full" / table))
    stored = (out / "summary.json").read_text()
    again = CliRunner().invoke(main, ["run", *args, "--out", str(out), "--resume", "--json", "--quiet"])
    assert again.exit_code == 0 and "is finished: nothing to resume" in again.stderr
    assert json.loads(again.stdout) == json.loads(stored) and (out / "summary.json").read_text() == stored
    longer = run_json(*args[:7], "3", *args[8:], "--out", str(out), "--resume")  # --steps 3 now
    assert longer["resumed_at_stage"] == 3 and longer["stages"][:3] == full["stages"] and len(longer["stages"]) == 4
    plan = json.loads((out / "plan.json").read_text())
    assert plan["steps"] == 3
    plan["made_by"]["ncframe"] = "0123456789abcdef"  # as if started by other code
    (out / "plan.json").write_text(json.dumps(plan))
    (out / "stages" / "stage-03.parquet").unlink()
    result = CliRunner().invoke(main, ["run", *args[:7], "3", *args[8:], "--out", str(out), "--resume",
                                       "--quiet"])
    assert result.exit_code == 0 and "warning: resuming a lineage started by other code (source files of ncframe " \
        "0123456789abcdef ->" in result.output


def test_a_resume_of_another_plan_or_of_no_lineage_is_refused(tmp_path: Path) -> None:
    args = ["--task", "steer", "--topology", "start", "--strategy", "split-first", "--steps", "1",
            "--generations", "1", "--population", "4"]
    out = tmp_path / "o"
    run_json(*args, "--seed", "1", "--out", str(out))
    for extra, message in ((["--seed", "2"], "holds a lineage of another plan (seed: 1 then, 2 now)"),
                           (["--seed", "1", "--generations", "2"], "(trainer_settings.generations: 1 then, 2 now)"),
                           (["--seed", "1", "--overwrite"], "--resume goes on with the lineage in --out and "
                                                            "--overwrite replaces it")):
        code, output = run(*args, *extra, "--out", str(out), "--resume", "--quiet")
        assert code != 0 and message in output, output
    code, output = run(*args, "--seed", "1", "--out", str(out), "--quiet")  # the same, without --resume
    assert code != 0 and "--resume to go on with the lineage there" in output
    code, output = run(*args, "--seed", "1", "--out", str(tmp_path / "new"), "--resume", "--quiet")
    assert code != 0 and "new does not exist" in output and "without --resume to start it" in output, output
    assert not (tmp_path / "new").exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    code, output = run(*args, "--seed", "1", "--out", str(tmp_path / "other"), "--resume", "--quiet")
    assert code != 0 and "holds no plan.json" in output and "--overwrite to start the lineage again" in output
    assert sorted(p.name for p in (tmp_path / "other").iterdir() if p.name != ".ncframe.lock") == ["notes.txt"]
    (out / ".overwritten").mkdir()  # what a killed --overwrite run set aside
    code, output = run(*args, "--seed", "1", "--out", str(out), "--resume", "--quiet")
    assert code != 0 and "holds the outputs a killed --overwrite run set aside" in output
    code, output = run("--task", "steer", "--topology", "start", "--generations", "1", "--population", "4",
                       "--out", str(tmp_path / "single"), "--resume", "--quiet")
    assert code != 0 and "--resume continues a growth lineage" in output


def test_a_lineage_stopped_by_a_plugin_says_how_to_go_on_and_a_damaged_stage_runs_again(tmp_path: Path) -> None:
    args = ["--task", "steer", "--topology", "start", "--strategy", "split-first", "--steps", "2",
            "--generations", "1", "--population", "4", "--out", str(tmp_path / "o"), "--quiet"]
    full = run_json(*args[:-3], "--out", str(tmp_path / "full"))
    SplitFirst.fail_at = 1  # growing step 2 fails (step 1 made the first hidden neuron)
    code, output = run(*args)
    assert code == 1 and "the same command with --resume goes on after the last of them" in output
    SplitFirst.fail_at = None
    (tmp_path / "o" / "history" / "stage-01.parquet").write_bytes(b"cut short")  # stage 1 no longer reads back
    resumed = run_json(*args[:-1], "--resume")
    assert resumed["resumed_at_stage"] == 1 and resumed["stages"] == full["stages"]


def test_a_lineage_resumes_with_another_thread_count_which_changes_no_result(tmp_path: Path) -> None:
    """The racecar's ``threads`` is a speed setting (api.Simulator.speed_settings): a lineage started on one thread
    may go on on two, to the uninterrupted result; any other setting is still refused."""
    args = ["--task", "racecar", "--topology", "start", "--strategy", "random", "--steps", "1", "--generations", "1",
            "--population", "3", "--seed", "4"]
    full = run_json(*args, "--sim-setting", "threads=1", "--out", str(tmp_path / "full"))
    out = tmp_path / "cut"
    run_json(*args, "--sim-setting", "threads=1", "--out", str(out))
    for name in ("stages/stage-01.parquet", "summary.json"):  # as if killed in stage 1
        (out / name).unlink()
    resumed = run_json(*args, "--sim-setting", "threads=2", "--out", str(out), "--resume")
    assert resumed["resumed_at_stage"] == 1 and resumed["stages"] == full["stages"]
    for table in ("stages", "history", "final_evaluation"):
        pd.testing.assert_frame_equal(pd.read_parquet(out / table), pd.read_parquet(tmp_path / "full" / table))
    code, output = run(*args, "--sim-setting", "noise=0.1", "--out", str(out), "--resume", "--quiet")
    assert code != 0 and "simulator_settings.noise: 0.05 then, 0.1 now" in output, output
