"""The batched racecar evaluator: one MuJoCo simulation per individual, stepped closed-loop together.

Per control step: one compiled pass over the running cars (kernels.py) reads their poses from
the batch's state rows, counts sections, ends the episodes that are over and computes the five
noisy sensors; the whole policy is evaluated once for the running rows; a second compiled pass
turns its outputs into commands and floor drag; ``mujoco.batch.Batch`` steps only the running
simulations.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, ClassVar

import mujoco
import mujoco.batch
import numpy as np

from ..api import Evaluation, Policy, Simulator, as_seed_sequence
from ..errors import ConfigError, SimulationError
from ..topologies import INPUT_LABELS, OUTPUT_LABELS
from .model import CarSpec, build_model
from .rules import FINISHED, REASONS, UNSTABLE, score
from . import kernels
from .sensors import RaySensors
from .track import SCALE, TRACK, TrackGrid

DEFAULTS: dict[str, Any] = {
    "noise": 0.05,  # uniform noise amplitude on every (scaled) input and output
    "time_limit": 120.0,  # s; also the time of a car that does not finish (paper)
    "too_slow": 3.0,  # s allowed between two sections before the car is stopped
    "laps": 3,
    "timestep": 0.01,  # s, MuJoCo physics step
    "control_rate": 25.0,  # Hz: sensors read and network evaluated this often
    "rollover_tilt": 60.0,  # degrees of chassis tilt at which the robot counts as rolled over
    "threads": 1,  # Batch threads; 0 = all cores
}

#: Start pose: centre of the car 1 paper unit past the start line, heading along +x.
START = (1.0, 0.0, 0.0)
_NOISE_CHUNK = 64  # control steps of noise drawn at once per individual
_BAD_WARNINGS = [int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                 int(mujoco.mjtWarning.mjWARN_BADQACC)]


def _number(settings: dict, key: str, lo: float, hi: float, *, integer: bool = False, lo_open: bool = False):
    value = settings[key]
    kind = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or not np.isfinite(value):
        raise ConfigError(f"racecar setting {key!r} must be {'an integer' if integer else 'a finite number'}; got {value!r}")
    if value < lo or value > hi or (lo_open and value == lo):
        raise ConfigError(f"racecar setting {key!r} must lie in {'(' if lo_open else '['}{lo}, {hi}]; got {value!r}")
    return int(value) if integer else float(value)


def validate_settings(given: dict[str, Any]) -> dict[str, Any]:
    """Resolve ``given`` over :data:`DEFAULTS`, raising ConfigError that names the bad key."""
    unknown = sorted(set(given) - set(DEFAULTS))
    if unknown:
        raise ConfigError(f"unknown racecar setting(s) {unknown}; known: {sorted(DEFAULTS)}")
    s = {**DEFAULTS, **given}
    out = {
        "noise": _number(s, "noise", 0.0, 1.0),
        "time_limit": _number(s, "time_limit", 0.0, 3600.0, lo_open=True),
        "too_slow": _number(s, "too_slow", 0.0, 3600.0, lo_open=True),
        "laps": _number(s, "laps", 1, 100, integer=True),
        "timestep": _number(s, "timestep", 1e-4, 0.01),  # below 0.1 ms an episode takes minutes
        "control_rate": _number(s, "control_rate", 0.0, 1000.0, lo_open=True),
        "rollover_tilt": _number(s, "rollover_tilt", 5.0, 175.0),
        "threads": _number(s, "threads", 0, 1024, integer=True),
    }
    substeps = 1.0 / (out["control_rate"] * out["timestep"])
    if abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
        raise ConfigError(
            f"racecar setting 'control_rate' ({out['control_rate']} Hz) must make the control period a whole "
            f"number of physics steps of 'timestep' ({out['timestep']} s)"
        )
    return out


class RacecarSimulator(Simulator):
    """Three-wheeled MuJoCo robot, 3 laps of the paper's 32-section track; fitness = eq. 5."""

    name: ClassVar[str] = "racecar"
    description: ClassVar[str] = "MuJoCo three-wheeled robot on the paper's 32-section track (batched)"
    n_inputs: ClassVar[int] = 5
    n_outputs: ClassVar[int] = 2
    input_labels: ClassVar[tuple[str, ...]] = INPUT_LABELS
    output_labels: ClassVar[tuple[str, ...]] = OUTPUT_LABELS
    speed_settings: ClassVar[tuple[str, ...]] = ("threads",)  # each simulation steps alone, on whichever thread

    def __init__(self, **settings: Any):
        self._settings = validate_settings(settings)
        self.spec = CarSpec(timestep=self._settings["timestep"])
        self.model = build_model(self.spec)
        self.track = TRACK
        self.substeps = int(round(1.0 / (self._settings["control_rate"] * self._settings["timestep"])))
        self.control_dt = self.substeps * self._settings["timestep"]
        self._sensors = RaySensors(self.track)
        m = self.model
        self._steer_q = int(m.jnt_qposadr[m.joint("steer").id])
        spec = self.spec
        self._wheel_bodies = np.array([m.body(b).id for b in ("front_wheel", "rear_left", "rear_right")])
        # wheel contact points in the car frame, paper units (x forward, y left)
        self._wheel_xy = np.array([[spec.front_x, 0.0], [spec.rear_x, spec.rear_track / 2],
                                   [spec.rear_x, -spec.rear_track / 2]]) / SCALE
        # a wheel can be off the track only if the car's centre is this close to an edge (or off)
        self._wheel_reach = float(np.linalg.norm(self._wheel_xy, axis=1).max()) + 0.1
        self._grid = _track_grid()
        self._drag_per_wheel = spec.floor_drag * float(m.body_subtreemass[m.body("car").id]) * 9.81 / 3.0
        self._omega_max = self.spec.max_speed / self.spec.wheel_radius
        self._batches: dict[int, mujoco.batch.Batch] = {}

    def settings(self) -> dict[str, Any]:
        return dict(self._settings)

    def __getstate__(self):  # pickle by settings: batches and models are rebuilt in the worker
        return {"settings": self._settings}

    def __setstate__(self, state):
        self.__init__(**state["settings"])

    def _batch(self, n: int) -> mujoco.batch.Batch:
        batch = self._batches.get(n)
        if batch is None:
            batch = mujoco.batch.Batch(self.model, n, nthread=self._settings["threads"])
            self._batches = {n: batch}  # keep one: populations have one size
        return batch

    # ------------------------------------------------------------------ evaluate
    def evaluate(
        self, policy: Policy, *, seeds: Sequence[np.random.SeedSequence], record: bool = False
    ) -> Evaluation:
        return self.run(policy, seeds=seeds, record=record)

    def run(
        self,
        policy: Policy,
        *,
        seeds: Sequence[np.random.SeedSequence],
        record: bool = False,
        start: np.ndarray | None = None,
    ) -> Evaluation:
        """:meth:`evaluate`, optionally from other start poses.

        ``start`` (B, 3) or (B, 4): x, y (paper units), heading (rad) and optionally roll (rad)
        per individual; the start section is the one the pose lies in.
        """
        size = int(policy.size)
        if getattr(policy, "n_inputs", self.n_inputs) != self.n_inputs or getattr(
            policy, "n_outputs", self.n_outputs
        ) != self.n_outputs:
            raise SimulationError(
                f"simulator 'racecar' needs a controller with {self.n_inputs} inputs and {self.n_outputs} outputs; "
                f"this one has {policy.n_inputs} inputs and {policy.n_outputs} outputs"
            )
        if len(seeds) != size:
            raise ConfigError(f"got {len(seeds)} seeds for a batch of {size} controllers")
        if size == 0:
            return Evaluation(fitness=np.zeros(0), details={k: np.zeros(0) for k in ("sections", "laps", "time")})
        return _Episode(self, policy, seeds, record, start).run()


class _Episode:
    """The state of one batched evaluation (kept out of the simulator so it stays reentrant)."""

    def __init__(self, sim: RacecarSimulator, policy: Policy, seeds, record: bool, start):
        self.sim, self.policy, self.record = sim, policy, record
        s = sim._settings
        self.n = n = int(policy.size)
        self.batch = sim._batch(n)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.ctrl = self.batch.bind("ctrl")
        self.xfrc = self.batch.bind("xfrc_applied")
        self.rngs = [np.random.default_rng(as_seed_sequence(sq)) for sq in seeds]
        self.noise = s["noise"]
        self.cos_tilt = float(np.cos(np.radians(s["rollover_tilt"])))
        self.max_steps = int(np.ceil(s["time_limit"] / sim.control_dt - 1e-9))
        self._place(start)

    def _place(self, start) -> None:
        n, sim = self.n, self.sim
        if start is None:
            start = np.tile(np.array(START, dtype=float), (n, 1))
        start = np.asarray(start, dtype=float)
        if start.shape not in ((n, 3), (n, 4)):
            raise ConfigError(f"start poses must have shape ({n}, 3) or ({n}, 4); got {start.shape}")
        roll = start[:, 3] if start.shape[1] == 4 else np.zeros(n)
        self.batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        # baseline of MuJoCo's instability warnings: a sim whose count rises was reset by MuJoCo
        self.warn0 = self.batch.warning[:, _BAD_WARNINGS, 1].sum(axis=1).copy()
        x, y, yaw = start[:, 0], start[:, 1], start[:, 2]
        on = sim.track.on_track(start[:, :2])
        z = np.where(on, sim.spec.edge_height, 0.0) + sim.spec.wheel_radius + 0.001
        q = _quat(yaw, roll)
        qpos = self.qpos
        qpos[:, 0] = x * SCALE
        qpos[:, 1] = y * SCALE
        qpos[:, 2] = z + np.abs(np.sin(roll)) * sim.spec.rear_track / 2
        qpos[:, 3:7] = q
        self.ctrl[:] = 0.0
        self.batch.forward(stage=mujoco.mjtStage.mjSTAGE_POS)
        # start section: the section the car stands in (off-track starts count from section 0)
        current = sim.track.section_of(start[:, :2])
        self.current = np.where(current < 0, 0, current)

    def run(self) -> Evaluation:
        sim, s, n = self.sim, self.sim._settings, self.n
        n_sec = sim.track.n_sections
        dt = sim.control_dt
        time_limit = s["time_limit"]
        # per-car state, updated in place by the compiled passes (kernels.py)
        reason = np.zeros(n, dtype=np.int64)
        entries = np.zeros(n, dtype=np.int64)
        last_entry = np.zeros(n)
        finish_time = np.full(n, time_limit)
        current = self.current
        nxt = (current + 1) % n_sec
        prev_sec = current.copy()
        prev_x = self.qpos[:, 0] / SCALE
        dragging = np.zeros(n, dtype=np.bool_)
        pose = np.zeros((n, 4))
        cell = np.zeros(n, dtype=np.int64)
        ids = np.arange(n, dtype=np.int64)  # the running cars in ids[:n_run], in order
        n_run = n
        warnings = self.batch.warning[:, _BAD_WARNINGS[0] : _BAD_WARNINGS[-1] + 1, 1]  # live view
        noise_buf = np.zeros((n, _NOISE_CHUNK, 7))
        obs_buf = np.zeros((n, 5))
        drag_ids = np.zeros(n, dtype=np.int64)
        drag_off = np.zeros((n, 3))
        drag_speed = np.zeros(n)
        rec = np.full((8, n, self.max_steps + 1) if self.record else (8, 1, 1), np.nan)
        # what the networks were given (noisy inputs) and what they answered, per car and step: only recorded
        io = np.full((7, n, self.max_steps + 1), np.nan) if self.record else None
        rules = (s["laps"] * n_sec, n_sec, s["too_slow"], self.cos_tilt, SCALE)
        grid = sim._grid
        grid_args = (float(grid.origin[0]), float(grid.origin[1]), float(grid.inv),
                     float(grid._max[0]), float(grid._max[1]), int(grid.shape[1]))
        sensors = sim._sensors
        out_scale = np.array([sim._omega_max, sim.spec.max_steer])
        obs_scale = np.array([1.0 / sim.spec.max_speed, 1.0 / sim.spec.max_steer])
        amp = self.noise
        for step in range(self.max_steps + 1):
            t = step * dt
            final = step == self.max_steps or t >= time_limit - 1e-9
            k = step % _NOISE_CHUNK
            if k == 0 and amp > 0:
                for i in ids[:n_run]:
                    noise_buf[i] = self.rngs[i].uniform(-1.0, 1.0, (_NOISE_CHUNK, 7))
            n_run = kernels.sense(
                step, t, dt, final, self.qpos, self.qvel, warnings, self.warn0, ids, n_run, reason, entries,
                last_entry, finish_time, current, nxt, prev_sec, prev_x, pose, cell, rules, grid_args,
                grid.section_flat, sensors._lo, sensors._hi, sensors.max_range, obs_scale, sim._steer_q,
                noise_buf, k, amp, obs_buf, rec, self.record, kernels.CODES)
            if n_run == 0:
                break
            everyone = n_run == n  # then ids is 0..n-1: the policy and the batch take "all rows"
            out = np.asarray(self.policy.act(obs_buf[:n_run], None if everyone else ids[:n_run]), dtype=float)
            if out.shape != (n_run, 2):
                raise SimulationError(
                    f"the controller returned outputs of shape {out.shape}; expected ({n_run}, 2)"
                )
            if io is not None:
                io[:5, ids[:n_run], step] = obs_buf[:n_run].T
                io[5:, ids[:n_run], step] = out.T
            n_run, n_drag = kernels.command(
                out, ids, n_run, reason, noise_buf, k, amp, out_scale, self.ctrl, self.qvel, pose, cell,
                dragging, grid.margin_flat, sim._wheel_reach, grid.section_flat, grid_args, sim._wheel_xy,
                drag_ids, drag_off, drag_speed, kernels.CODES)
            if n_drag:
                kernels.apply_drag(self.xfrc, self.qvel, sim._wheel_bodies, drag_ids, drag_off, drag_speed,
                                   sim._drag_per_wheel, n_drag)
            if n_run == 0:
                break
            try:
                self.batch.step(ids=None if n_run == n else ids[:n_run], nstep=sim.substeps)
            except mujoco.batch.SimulationError as exc:
                # the others of the call ran to completion; the next sense pass drops these
                reason[np.asarray(exc.ids, dtype=np.int64)] = UNSTABLE
        result = score(entries, reason == FINISHED, finish_time, n_sections=n_sec, laps=s["laps"],
                       time_limit=s["time_limit"])
        details = {
            "sections": result["sections"],
            "laps": result["laps"],
            "time": result["time"],
            "reason": np.array([REASONS[r] for r in reason], dtype=object),
        }
        return Evaluation(fitness=result["fitness"], details=details,
                          trajectories=_trajectories(rec, io) if self.record else None)


@functools.cache
def _track_grid() -> TrackGrid:
    """The lookup grid of the built-in track, built once per process (about half a second)."""
    return TrackGrid(TRACK)


def _quat(yaw: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) of a yaw about z followed by a roll about the car's own x axis."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.stack([cy * cr, cy * sr, sy * sr, sy * cr], axis=1)


def _trajectories(rec: np.ndarray, io: np.ndarray) -> list[dict[str, np.ndarray]]:
    """Per-car trajectories from the (8, cars, steps) table :func:`kernels.sense` fills (NaN: not running)
    and the (7, cars, steps) table of the networks' inputs and outputs (NaN at a car's last step, when it
    stopped before the network was asked)."""
    out = []
    for i in range(rec.shape[1]):
        c = int(np.count_nonzero(~np.isnan(rec[0, i])))  # recorded steps are 0..c-1
        r = rec[:, i, :c]
        out.append({"time": r[0].copy(), "x": r[1].copy(), "y": r[2].copy(), "heading": kernels.headings(r[4], r[3]),
                    "speed": r[5].copy(), "steering": r[6].copy(), "section": r[7].astype(np.int64),
                    "inputs": io[:5, i, :c].T.copy(), "outputs": io[5:, i, :c].T.copy()})
    return out
