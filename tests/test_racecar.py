"""The racecar simulator with real MuJoCo: rules, determinism, batching, bad input, recordings."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest
from click.testing import CliRunner

from ncframe.errors import ConfigError, SimulationError
from ncframe.network import layered_network
from ncframe.racecar import TRACK, RacecarSimulator, ReferenceController
from ncframe.racecar.rules import score
from ncframe.racecar.simulator import START


def seeds(*values: int) -> list[np.random.SeedSequence]:
    return [np.random.SeedSequence(v) for v in values]


@dataclass
class Constant:
    """Every row outputs the same (speed, steering) command; NaN rows if asked."""

    size: int = 1
    command: tuple[float, float] = (0.0, 0.0)
    n_inputs: int = 5
    n_outputs: int = 2

    def act(self, observations, rows=None):
        return np.tile(np.asarray(self.command, dtype=float), (len(observations), 1))


@dataclass
class Snap:
    """Full throttle straight ahead, then a sudden ``lock`` of steering above ``threshold`` speed."""

    size: int = 1
    threshold: float = 0.4
    lock: float = 0.5
    n_inputs: int = 5
    n_outputs: int = 2

    def act(self, observations, rows=None):
        return np.column_stack([np.ones(len(observations)), self.lock * (observations[:, 3] > self.threshold)])


@dataclass
class Mixed:
    """Row i is driven by policies[i] (each a size-1 policy): a batch of different controllers."""

    policies: list
    n_inputs: int = 5
    n_outputs: int = 2
    size: int = field(init=False)

    def __post_init__(self):
        self.size = len(self.policies)

    def act(self, observations, rows=None):
        rows = np.arange(self.size) if rows is None else rows
        return np.vstack([self.policies[r].act(observations[j : j + 1], np.array([0]))
                          for j, r in enumerate(rows)])


@pytest.fixture(scope="module")
def sim() -> RacecarSimulator:
    return RacecarSimulator()


# ------------------------------------------------------------------------- settings
def test_settings_resolved_and_validated():
    s = RacecarSimulator().settings()
    assert s["time_limit"] == 120.0 and s["laps"] == 3 and s["noise"] > 0
    with pytest.raises(ConfigError, match="noise"):
        RacecarSimulator(noise=-0.1)
    with pytest.raises(ConfigError, match="wheels"):
        RacecarSimulator(wheels=4)
    with pytest.raises(ConfigError, match="control_rate"):
        RacecarSimulator(control_rate=33.0)
    with pytest.raises(ConfigError, match="laps"):
        RacecarSimulator(laps=2.5)


# ------------------------------------------------------------------------- geometry
def test_track_geometry_is_the_papers_lap():
    assert TRACK.length == pytest.approx(67.0)
    assert TRACK.n_sections == 32
    polys = TRACK.section_polygons()
    assert len(polys) == 32
    area = 0.0
    for k, ps in enumerate(polys):
        for p in ps:  # each polygon's centroid maps back to its section
            assert TRACK.section_of(p.mean(axis=0)[None, :])[0] == k
            x, y = p[:, 0], p[:, 1]
            area += 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    (olo, ohi), (ilo, ihi) = TRACK.outer, TRACK.inner
    assert area == pytest.approx(np.prod(ohi - olo) - np.prod(ihi - ilo))  # they tile the track
    assert TRACK.section_of(np.array([[10.0, 5.0]]))[0] == -1  # the infield is off the track


def test_lookup_grid_agrees_with_exact_sections():
    from ncframe.racecar.track import TrackGrid

    grid = TrackGrid(TRACK, resolution=0.1)
    s = np.linspace(0, TRACK.length, 400, endpoint=False)
    pts = np.array([TRACK.point_at(v)[0] for v in s]) + np.array([0.013, 0.017])  # off the cell edges
    ix, iy = grid.cells(pts[:, 0], pts[:, 1])
    exact = TRACK.section_of(pts)
    assert np.mean(grid.section[ix, iy] == exact) > 0.97
    assert (grid.margin[ix, iy] > TRACK.width / 2 - 0.2).all()  # the centreline is half a width from both edges


def test_range_sensors_read_the_distance_to_the_first_edge_crossing():
    """The compiled slab-method rays against marching along each ray until on/off track flips."""
    from ncframe.racecar.sensors import RaySensors

    sensors = RaySensors(TRACK)
    rng = np.random.default_rng(4)
    s = rng.uniform(0, TRACK.length, 60)
    xy = np.array([TRACK.point_at(v)[0] for v in s]) + rng.uniform(-2.8, 2.8, (60, 2))  # some off the track
    angle = rng.uniform(-np.pi, np.pi, 60)
    angle[:4] = [0.0, np.pi / 2, np.pi, -np.pi / 2]  # along the axes: infinite inverse directions
    heading = np.column_stack([np.cos(angle), np.sin(angle)])
    got = sensors.ranges(xy, heading)
    step = np.arange(1, 32001) * 0.001  # 0.001 .. 32 units
    for ray, turn in enumerate((0.0, np.pi / 2, -np.pi / 2)):
        d = np.column_stack([np.cos(angle + turn), np.sin(angle + turn)])
        pts = xy[:, None, :] + step[None, :, None] * d[:, None, :]
        on = TRACK.on_track(pts)
        flips = on != TRACK.on_track(xy)[:, None]
        first = np.where(flips.any(axis=1), step[flips.argmax(axis=1)], np.inf)
        expected = np.minimum(first, sensors.max_range[ray])
        np.testing.assert_allclose(got[:, ray], expected, atol=0.0015)
    with pytest.raises(SimulationError, match="shape \\(k, 2\\)"):
        sensors.ranges(xy, heading[:1])


# ------------------------------------------------------------------------- determinism
def test_same_seed_same_episode_different_seed_differs(sim):
    a = sim.evaluate(ReferenceController(size=1), seeds=seeds(7), record=True)
    b = sim.evaluate(ReferenceController(size=1), seeds=seeds(7), record=True)
    c = sim.evaluate(ReferenceController(size=1), seeds=seeds(8), record=True)
    assert a.fitness[0] == b.fitness[0]
    for key in ("time", "x", "y", "heading", "speed", "steering", "section"):
        np.testing.assert_array_equal(a.trajectories[0][key], b.trajectories[0][key])
    n = min(len(a.trajectories[0]["x"]), len(c.trajectories[0]["x"]))
    assert not np.array_equal(a.trajectories[0]["x"][:n], c.trajectories[0]["x"][:n])


def test_reference_controller_finishes_three_laps(sim):
    ev = sim.evaluate(ReferenceController(size=4), seeds=seeds(0, 1, 2, 3))
    assert list(ev.details["reason"]) == ["finished"] * 4
    assert (ev.details["laps"] == 3).all() and (ev.details["sections"] == 0).all()
    np.testing.assert_allclose(ev.fitness, 96 / ev.details["time"])
    assert (ev.details["time"] < 120).all()


def test_mixed_batch_gives_each_its_solo_result(sim):
    policies = [ReferenceController(size=1), Constant(command=(0.0, 0.0)), Snap(),
                ReferenceController(size=1, cruise=0.5), Constant(command=(np.nan, 0.0))]
    mixed = sim.evaluate(Mixed(policies), seeds=seeds(10, 11, 12, 13, 14), record=True)
    for i, p in enumerate(policies):
        solo = sim.evaluate(p, seeds=seeds(10 + i), record=True)
        assert solo.row(0) == mixed.row(i)
        np.testing.assert_array_equal(solo.trajectories[0]["x"], mixed.trajectories[i]["x"])


# ------------------------------------------------------------------------- rules
def test_fitness_formula_on_known_episodes():
    r = score(np.array([0, 40, 95, 96]), np.array([False, False, False, True]), np.array([120, 120, 120, 8.0]),
              n_sections=32, laps=3, time_limit=120.0)
    np.testing.assert_allclose(r["fitness"], [1 / 120, 41 / 120, 96 / 120, 96 / 8])
    assert list(r["laps"]) == [0, 1, 2, 3] and list(r["sections"]) == [1, 9, 32, 0]


def test_stalled_car_is_stopped_as_too_slow_and_scores_one_over_120(sim):
    ev = sim.evaluate(Constant(command=(0.0, 0.0)), seeds=seeds(1), record=True)
    assert ev.row(0)["reason"] == "too_slow"
    assert ev.fitness[0] == pytest.approx(1 / 120)
    assert ev.trajectories[0]["time"][-1] == pytest.approx(sim.settings()["too_slow"], abs=0.1)


def test_time_cap_is_120_seconds():
    sim = RacecarSimulator(too_slow=1000.0, noise=0.0)
    ev = sim.evaluate(Constant(command=(0.0, 0.0)), seeds=seeds(1))
    assert ev.row(0)["reason"] == "timeout" and ev.row(0)["time"] == 120.0
    assert ev.fitness[0] == pytest.approx(1 / 120)


def test_time_limit_setting_caps_a_moving_car():
    ev = RacecarSimulator(time_limit=4.0).evaluate(ReferenceController(size=1), seeds=seeds(2))
    row = ev.row(0)
    assert row["reason"] == "timeout" and row["time"] == 4.0
    assert 1 < row["sections"] < 32
    assert ev.fitness[0] == pytest.approx(row["sections"] / 4.0)


def test_sections_count_only_in_order(sim):
    # Start in section 0 facing the infield and drive straight across it onto the far straight:
    # the car crosses the top straight's sections but never entered section 1, so they do not count.
    start = np.array([[1.0, 0.0, np.pi / 2]])
    ev = sim.run(Constant(command=(0.35, 0.0)), seeds=seeds(3), record=True, start=start)
    tr = ev.trajectories[0]
    visited = set(TRACK.section_of(np.column_stack([tr["x"], tr["y"]])).tolist())
    assert max(visited) > 20  # it did drive over the top straight's sections
    assert ev.row(0)["sections"] == 1 and ev.row(0)["laps"] == 0
    assert ev.row(0)["reason"] == "too_slow"


def test_rollover_detection(sim):
    tipped = np.array([[*START, 1.3]])  # started lying at 75 degrees: out at once
    ev = sim.run(ReferenceController(size=1), seeds=seeds(4), start=tipped)
    assert ev.row(0)["reason"] == "rolled_over"
    assert ev.fitness[0] == pytest.approx(1 / 120)
    # Driven abruptly (full throttle, then half lock once past 1.6 m/s) it often rolls over.
    abrupt = sim.evaluate(Snap(size=8), seeds=seeds(*range(8)))
    assert (abrupt.details["reason"] == "rolled_over").sum() >= 2


# ------------------------------------------------------------------------- bad input
def test_invalid_output_ends_only_that_episode(sim):
    ev = sim.evaluate(Mixed([ReferenceController(size=1), Constant(command=(np.inf, 0.0))]), seeds=seeds(6, 7))
    assert ev.row(1)["reason"] == "invalid_output" and ev.fitness[1] == pytest.approx(1 / 120)
    assert ev.row(0)["reason"] == "finished"


def test_instability_is_reported_per_individual(sim):
    start = np.array([[*START], [np.nan, 0.0, 0.0]])
    ev = sim.run(ReferenceController(size=2), seeds=seeds(8, 9), start=start)
    assert ev.row(1)["reason"] == "unstable"
    assert ev.row(0)["reason"] == "finished"


@dataclass
class Corrupting:
    """The reference controller; at its ``at``-th call it writes NaN into car ``victim``'s velocity."""

    batch: object
    size: int = 3
    at: int = 40
    victim: int = 1
    n_inputs: int = 5
    n_outputs: int = 2
    calls: int = 0

    def act(self, observations, rows=None):
        self.calls += 1
        if self.calls == self.at:
            self.batch.bind("qvel")[self.victim, :] = np.nan
        return ReferenceController(size=self.size).act(observations, rows)


def test_a_simulation_that_blows_up_mid_episode_ends_alone(sim):
    clean = sim.evaluate(ReferenceController(size=3), seeds=seeds(1, 2, 3))
    hit = sim.evaluate(Corrupting(sim._batch(3)), seeds=seeds(1, 2, 3))
    assert hit.row(1)["reason"] == "unstable" and hit.row(1)["time"] == 120.0
    covered = hit.row(1)["sections"] + 32 * hit.row(1)["laps"]
    assert clean.row(1)["reason"] == "finished" and 0 < covered < 96  # it keeps what it covered
    assert hit.row(1)["fitness"] == pytest.approx(covered / 120.0)
    for i in (0, 2):
        assert hit.row(i) == clean.row(i)


def test_wrong_network_shape_is_refused(sim):
    with pytest.raises(SimulationError, match="5 inputs and 2 outputs"):
        sim.check_network(layered_network(4, [3], 2))
    with pytest.raises(SimulationError, match="5 inputs and 2 outputs"):
        sim.evaluate(Constant(n_inputs=4), seeds=seeds(1))
    with pytest.raises(ConfigError, match="seeds"):
        sim.evaluate(Constant(size=2), seeds=seeds(1))


def test_swapped_input_or_output_labels_are_refused(sim, tmp_path):
    """Inputs are wired by position: a network whose labels say otherwise must not run silently."""
    from ncframe.cli import main
    from ncframe.topologies import INPUT_LABELS, OUTPUT_LABELS, load_topology, topology_names

    for name in topology_names():  # the shipped networks carry the task's own labels
        sim.check_network(load_topology(name))
    sim.check_network(layered_network(5, [2], 2))  # unlabelled: accepted
    sim.check_network(layered_network(5, [], 2, input_labels=["front_distance", "left_distance", "right_distance",
                                                              "speed", "steering"],
                                      output_labels=["speed_command", "steering_command"]))  # other names: accepted
    swapped = list(INPUT_LABELS)
    swapped[0], swapped[3] = swapped[3], swapped[0]
    with pytest.raises(SimulationError, match=r"input 0 \(in document order\) is labelled 'speed'.*'front'"):
        sim.check_network(layered_network(5, [], 2, input_labels=swapped, output_labels=OUTPUT_LABELS))
    with pytest.raises(SimulationError, match="output 0 .* labelled 'steering'.*order the output neurons as speed"):
        sim.check_network(layered_network(5, [], 2, input_labels=INPUT_LABELS, output_labels=OUTPUT_LABELS[::-1]))
    path = tmp_path / "swapped.json"
    layered_network(5, [], 2, input_labels=swapped).save(path)

    class FewLabels(RacecarSimulator):  # a third-party task naming fewer inputs than it has
        input_labels = ("front", "left")

    with pytest.raises(SimulationError, match="input 4 .* labelled 'front', .* to a value it gives no label"):
        FewLabels().check_network(layered_network(5, [], 2, input_labels=["x", "y", "z", "w", "front"]))
    out = CliRunner().invoke(main, ["simulate", str(path)])
    assert out.exit_code != 0 and "wired by position" in out.output and "drives the racecar only" in out.output, out.output


# ------------------------------------------------------------------------- recording + CLI
def test_recording_round_trip(sim, tmp_path):
    from ncframe.racecar.recording import recorded_entities, write_route_recording

    ev = sim.evaluate(ReferenceController(size=1), seeds=seeds(1), record=True)
    path = write_route_recording(tmp_path / "route.rrd", ev.trajectories[0], summary=ev.row(0))
    entities = recorded_entities(path)
    steps = len(ev.trajectories[0]["time"])
    for name in ("/track/sections", "/track/edges", "/track/start_line", "/track/direction", "/episode"):
        assert entities[name] == 1
    # one static row each (a series' name and colour; a point's size), then one row per step; the route one
    # segment per step after the first; the network's inputs and outputs at every step but the last (the car
    # stopped before its network was asked)
    for name in ("speed", "steering", "position", "heading"):
        assert entities[f"/car/{name}"] == steps + 1, name
    assert entities["/car/route"] == steps
    for name in ("inputs/front", "inputs/left", "inputs/right", "inputs/speed", "inputs/steering",
                 "outputs/speed", "outputs/steering"):
        assert entities[f"/car/{name}"] == steps, name
    inputs, outputs = ev.trajectories[0]["inputs"], ev.trajectories[0]["outputs"]
    assert inputs.shape == (steps, 5) and outputs.shape == (steps, 2)
    assert np.isfinite(inputs[:-1]).all() and np.isnan(inputs[-1]).all() and np.isnan(outputs[-1]).all()
    assert np.all(np.abs(outputs[:-1]) <= 1.0)  # the reference controller answers commands in -1..1


def test_recording_opens_on_a_plan_of_the_track(sim, tmp_path):
    """The default blueprint: a 3D view whose eye looks straight down on the track's centre, the time
    series over the whole drive, the cursor following the end (checked in the viewer: docs/report.md)."""
    from rerun.chunk import RrdReader

    from ncframe.racecar.recording import write_route_recording
    from ncframe.racecar.track import TRACK

    ev = sim.evaluate(ReferenceController(size=1), seeds=seeds(1), record=True)
    path = write_route_recording(tmp_path / "route.rrd", ev.trajectories[0], summary={"fitness": 1 / 3})
    reader = RrdReader(path)
    assert len(reader.blueprints()) == 1
    columns: dict[str, list] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            columns.setdefault(name, []).extend(batch.column(name).to_pylist())
    names = {str(n[0] if isinstance(n, list) else n) for n in columns["ViewBlueprint:display_name"]}
    assert names == {"track and route (seen from above)", "speed (m/s)", "steering angle (rad)", "network inputs",
                     "network outputs", "episode"}
    (x0, y0), (x1, y1) = TRACK.outer
    eye = columns["EyeControls3D:position"][0][0]
    target = columns["EyeControls3D:look_target"][0][0]
    centre = [(x0 + x1) / 2, (y0 + y1) / 2]
    assert eye[:2] == pytest.approx(centre) and target[:2] == pytest.approx(centre)
    assert eye[2] > max(x1 - x0, y1 - y0) and target[2] == 0
    assert len(columns["TimeAxis:view_range"]) == 4 and "TimePanelBlueprint:play_state" in columns
    # the route is drawn up to the time cursor: every segment so far, not only the latest one
    upto = [(str(c.entity_path), c.to_record_batch().column("VisibleTimeRanges:ranges").to_pylist())
            for c in reader.stream(store=reader.blueprints()[0]).to_chunks()
            if "VisibleTimeRanges:ranges" in c.to_record_batch().schema.names]
    assert len(upto) == 1 and "/overrides/car/route/" in upto[0][0]
    assert upto[0][1] == [[{"timeline": "time", "range": {"start": None, "end": 0}}]]
    text = next(c for c in reader.stream().to_chunks() if str(c.entity_path) == "/episode")
    assert "fitness: 0.3333" in str(text.to_record_batch().column("TextDocument:text").to_pylist())


def test_ctrl_c_in_any_command_exits_130_with_one_line(tmp_path, monkeypatch):
    """The shell's convention (128 + SIGINT), as `ncframe pipeline` does, not click's "Aborted!" and status 1."""
    from ncframe.cli import main

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(RacecarSimulator, "evaluate", interrupted)
    out = CliRunner().invoke(main, ["simulate", "--reference", "--record", str(tmp_path / "r.rrd")])
    assert out.exit_code == 130 and "ncframe: interrupted (Ctrl-C)" in out.output, out.output
    assert "Aborted" not in out.output and not (tmp_path / "r.rrd").exists()


def test_the_command_starts_without_the_numerical_libraries_and_ctrl_c_while_they_load_exits_130(monkeypatch):
    """`import ncframe` and the `ncframe` command import numpy, numba, pyarrow... only for the command that runs:
    `ncframe --version` takes a fraction of a second, and a Ctrl-C while a command's libraries load is reported
    as one during the command (before, it was a traceback from inside an import)."""
    import subprocess
    import sys

    import ncframe.cli
    from ncframe.cli import main

    probe = ("import sys, ncframe, ncframe.cli; "
             "print(sorted({'numpy', 'numba', 'pyarrow', 'scipy', 'mujoco', 'rerun', 'pandas'} & set(sys.modules)))")
    assert subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout == "[]\n"

    def interrupted(name, package=None):
        raise KeyboardInterrupt

    typo = CliRunner().invoke(main, ["ru"])  # click suggests from the commands it holds: none, before they load
    assert typo.exit_code == 2 and "Did you mean 'run'?" in typo.output, typo.output
    monkeypatch.setattr(ncframe.cli.importlib, "import_module", interrupted)
    out = CliRunner().invoke(main, ["plugins"])
    assert out.exit_code == 130 and "ncframe: interrupted (Ctrl-C)" in out.output, out.output


@pytest.mark.parametrize("errno_, clean", [(28, True), (30, True), (2, False), (32, False)],
                         ids=["disk-full", "read-only", "missing-file", "broken-pipe"])
def test_only_a_full_disk_or_unwritable_folder_becomes_one_line(monkeypatch, errno_, clean):
    """The user's to fix (ENOSPC, EROFS, EACCES, ...) is one line; any other OSError (a plugin's missing file, a
    broken pipe) keeps its traceback, not advice about disk space."""
    import os

    from ncframe.cli import main

    def fails(self, *args, **kwargs):
        raise OSError(errno_, os.strerror(errno_), "some/file")

    monkeypatch.setattr(RacecarSimulator, "evaluate", fails)
    out = CliRunner().invoke(main, ["simulate", "--reference"])
    assert out.exit_code == 1
    if clean:
        assert "could not read or write some/file" in out.output and "free space" in out.output
    else:  # a traceback (missing file), or click's own quiet exit for a closed pipe
        assert "free space" not in out.output and "could not read or write" not in out.output
        assert isinstance(out.exception, OSError) or errno_ == 32


def test_simulate_command(tmp_path):
    import json

    from ncframe.cli import main

    out = CliRunner().invoke(main, ["simulate", "--reference", "--seed", "1", "--json",
                                    "--record", str(tmp_path / "r.rrd")])
    assert out.exit_code == 0, out.output
    row = json.loads(out.output)
    assert row["reason"] == "finished" and row["laps"] == 3 and (tmp_path / "r.rrd").exists()
    net = layered_network(4, [], 2)
    net.save(tmp_path / "bad.json")
    out = CliRunner().invoke(main, ["simulate", str(tmp_path / "bad.json")])
    assert out.exit_code != 0 and "5 inputs and 2 outputs" in out.output
    good = tmp_path / "good.json"
    layered_network(5, [], 2).save(good)
    text = good.read_text()
    (tmp_path / "notes.txt").write_text("keep me")
    for record, message in ((good, "is the network file itself"), (tmp_path / "notes.txt", "must end in .rrd"),
                            (tmp_path / "nowhere" / "r.rrd", "does not exist"), (tmp_path, "is a directory")):
        out = CliRunner().invoke(main, ["simulate", str(good), "--record", str(record)])
        assert out.exit_code != 0 and message in out.output, out.output
    assert good.read_text() == text and (tmp_path / "notes.txt").read_text() == "keep me"
    assert not (tmp_path / "nowhere").exists()
    from ncframe.racecar import DEFAULTS  # the help states the default without importing MuJoCo: kept equal here

    help_text = " ".join(CliRunner().invoke(main, ["simulate", "--help"]).output.split())
    assert f"the simulator's, {DEFAULTS['noise']})" in help_text


PORTABLE_EPISODES = """
import hashlib, sys
import numpy as np
from ncframe import CompiledNetwork, Network
from ncframe.racecar import RacecarSimulator
net = Network.load(sys.argv[1])
compiled = CompiledNetwork(net)
rng = np.random.default_rng(5)
params = np.tile(net.parameters(), (6, 1)) + rng.normal(0.0, 0.3, (6, compiled.n_params)) * (np.arange(6) > 0)[:, None]
ev = RacecarSimulator(threads=1, noise=0.05).run(
    compiled.bind(params), seeds=[np.random.SeedSequence([9, i]) for i in range(6)], record=True)
digest = hashlib.sha256(ev.fitness.tobytes())
for trajectory in ev.trajectories:
    for key in sorted(trajectory):
        digest.update(np.ascontiguousarray(trajectory[key]).tobytes())
print(digest.hexdigest())
"""


def output_on_other_cpu_paths(script, *args: str) -> tuple[str, dict[str, str]]:
    """What ``python script args`` prints here, and with OpenBLAS and numpy forced onto the kernels and SIMD loops
    another machine would pick (each where this machine can imitate it; the test is skipped where it can do
    neither)."""
    import os
    import subprocess
    import sys

    def output(**env: str) -> str | None:
        done = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                              env={**os.environ, **env}, timeout=300)
        if done.returncode != 0:
            # this machine cannot imitate another CPU that way: numpy refuses the feature names, or the
            # forced OpenBLAS kernel needs instructions this CPU lacks (killed by a signal)
            cannot = ("NPY_DISABLE_CPU_FEATURES" in done.stderr or "cannot disable CPU feature" in done.stderr
                      or "OPENBLAS" in done.stderr.upper() or done.returncode < 0)
            if env and cannot:
                return None
            raise AssertionError(done.stderr)
        return done.stdout.strip()

    here = output()
    others = {
        "OpenBLAS Haswell kernels": output(OPENBLAS_CORETYPE="Haswell"),
        "numpy without AVX-512, AVX2, FMA": output(NPY_DISABLE_CPU_FEATURES="AVX512_SPR AVX512_ICL X86_V4 X86_V3"),
    }
    tried = {name: value for name, value in others.items() if value is not None}
    if not tried:
        pytest.skip("neither OPENBLAS_CORETYPE nor NPY_DISABLE_CPU_FEATURES can be applied on this machine")
    return here, tried


def test_episodes_do_not_depend_on_what_numpy_picks_for_this_cpu(tmp_path):
    """The evaluation avoids OpenBLAS's per-CPU kernels and numpy's per-CPU SIMD loops: forcing other
    ones (as another machine would pick) leaves every fitness and every recorded route bit-identical."""
    from pathlib import Path

    network = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / "trained_complexity_step3.json"
    script = tmp_path / "episodes.py"
    script.write_text(PORTABLE_EPISODES)
    here, tried = output_on_other_cpu_paths(script, str(network))
    assert tried == {name: here for name in tried}


def test_batch_threads_change_no_result_so_they_are_a_speed_setting():
    """``threads`` steps the batch's simulations on several threads; each simulation is stepped alone, so every
    fitness, detail and recorded route is the same on 1 and 2 threads (why it is a speed setting: api.Simulator)."""
    from pathlib import Path

    from ncframe import CompiledNetwork, Network

    network = Network.load(Path(__file__).resolve().parents[1] / "benchmarks" / "data" / "trained_complexity_step3.json")
    compiled = CompiledNetwork(network)
    rng = np.random.default_rng(5)
    params = np.tile(network.parameters(), (6, 1)) + rng.normal(0.0, 0.3, (6, compiled.n_params)) * (np.arange(6) > 0)[:, None]
    runs = [RacecarSimulator(threads=threads).evaluate(compiled.bind(params), seeds=seeds(*range(6)), record=True)
            for threads in (1, 2)]
    assert RacecarSimulator.speed_settings == ("threads",)
    np.testing.assert_array_equal(runs[0].fitness, runs[1].fitness)
    assert runs[0].details.keys() == runs[1].details.keys()
    for key in runs[0].details:
        np.testing.assert_array_equal(runs[0].details[key], runs[1].details[key])
    for one, two in zip(runs[0].trajectories, runs[1].trajectories):
        assert one.keys() == two.keys() and all(np.array_equal(one[k], two[k], equal_nan=True) for k in one)


def test_recorded_inputs_and_outputs_are_each_cars_own_and_recording_changes_nothing(sim):
    """Cars that stop at different steps (the running ones are then a subset, in ids order): each car's
    recorded outputs are its own network's answer to its recorded inputs, and record=True changes no result."""
    from ncframe.compiled import CompiledNetwork

    net = layered_network(5, [3], 2)
    rng = np.random.default_rng(0)
    params = rng.normal(0.0, 1.5, (6, net.parameters().size))
    compiled = CompiledNetwork(net)
    seeds = lambda: [np.random.SeedSequence(i) for i in range(6)]  # noqa: E731
    rec = sim.evaluate(compiled.bind(params), seeds=seeds(), record=True)
    plain = sim.evaluate(compiled.bind(params), seeds=seeds(), record=False)
    np.testing.assert_array_equal(rec.fitness, plain.fitness)
    for key in plain.details:
        np.testing.assert_array_equal(rec.details[key], plain.details[key])
    assert len({len(t["time"]) for t in rec.trajectories}) > 1  # they stopped at different steps
    for i, t in enumerate(rec.trajectories):
        asked = np.isfinite(t["inputs"]).all(axis=1)
        assert asked[:-1].all()
        own = compiled.bind(params[i : i + 1]).act(t["inputs"][asked], np.zeros(int(asked.sum()), dtype=np.intp))
        np.testing.assert_array_equal(own, t["outputs"][asked])
