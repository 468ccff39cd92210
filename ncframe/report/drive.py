"""Re-simulate chosen final controllers on a fixed seed to get their routes (racecar only).

A stage row keeps the trained network, not its trajectory, so routes are re-driven here:
``Network.from_json`` -> one-row population policy -> ``evaluate(..., record=True)`` on
:data:`ROUTE_SEED`, the same noise for every controller so the routes are comparable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..compiled import CompiledNetwork
from ..network import Network
from .load import RunData
from .overshoot import lap_index, overshoot

#: Seed of every re-driven episode (noise on sensors and actuators).
ROUTE_SEED = 20100718


@dataclass(frozen=True)
class Choice:
    arm: str
    repeat: int
    step: int
    role: str  # "best" / "worst" (per arm), "good" / "poor" (Fig. 8 / 9)


def final_stages(run: RunData) -> pd.DataFrame:
    """Each lineage's last finished stage (step 3 of a growth lineage, stage 0 otherwise)."""
    st = run.stages
    last = st.groupby(["arm", "repeat"])["step"].transform("max")
    return st[st["step"] == last]


def choose(run: RunData) -> list[Choice]:
    """Per arm the best and the worst final controller; plus Fig. 8's good and Fig. 9's poor one.

    Good: the highest final fitness of all final controllers. Poor: among final controllers below
    the mean that still complete at least one lap (else: reach 8 sections; else: any), the one
    nearest half the good one's fitness -- the paper's pair differs by about a factor 2.
    """
    finals = final_stages(run)
    out: list[Choice] = []
    for arm in run.arms:
        mine = finals[finals["arm"] == arm.name]
        if mine.empty:
            continue
        best = mine.loc[mine["final_fitness"].idxmax()]
        worst = mine.loc[mine["final_fitness"].idxmin()]
        out.append(Choice(arm.name, int(best["repeat"]), int(best["step"]), "best"))
        if (worst["repeat"], worst["step"]) != (best["repeat"], best["step"]):
            out.append(Choice(arm.name, int(worst["repeat"]), int(worst["step"]), "worst"))
    if not finals.empty:
        good = finals.loc[finals["final_fitness"].idxmax()]
        out.append(Choice(str(good["arm"]), int(good["repeat"]), int(good["step"]), "good"))
        others = finals.drop(index=good.name)
        below = others[others["final_fitness"] < finals["final_fitness"].mean()]
        for pool in (below[below["laps"] >= 1], below[below["sections"] >= 8], below, others):
            if not pool.empty:
                target = 0.5 * float(good["final_fitness"])
                poor = pool.loc[(pool["final_fitness"] - target).abs().idxmin()]
                out.append(Choice(str(poor["arm"]), int(poor["repeat"]), int(poor["step"]), "poor"))
                break
    return out


def simulator_for(run: RunData):
    """The run's simulator with the manifest's settings, or None with the reason."""
    if run.task != "racecar":
        return None, f"routes need the racecar simulator; this run's task is {run.task!r}"
    from ..plugins import get_simulator

    settings = ((run.manifest or {}).get("config") or {}).get("simulator") or {}
    try:
        return get_simulator("racecar")(**settings), None
    except Exception as exc:  # a missing or broken plugin: say so, do not crash the report
        return None, f"routes need the racecar simulator, which could not be built here ({exc})"


def drive(sim, run: RunData, arm: str, repeat: int, step: int) -> dict[str, Any]:
    """One recorded episode of stage (arm, repeat, step)'s trained network."""
    st = run.stages
    row = st[(st["arm"] == arm) & (st["repeat"] == repeat) & (st["step"] == step)].iloc[0]
    net = Network.from_json(row["network_json"], source=f"stage {arm} r{repeat} s{step}")
    policy = CompiledNetwork(net).bind(net.parameters()[None, :])
    ev = sim.evaluate(policy, seeds=[np.random.SeedSequence(ROUTE_SEED)], record=True)
    traj = ev.trajectories[0]
    details = ev.row(0)
    return {
        "arm": arm, "repeat": repeat, "step": step, "label": run.label(arm, step),
        "stored_fitness": float(row["final_fitness"]),
        "fitness": float(details["fitness"]), "sections": float(details.get("sections", math.nan)),
        "laps": float(details.get("laps", math.nan)), "time": float(details.get("time", math.nan)),
        "reason": str(details.get("reason", "")), "trajectory": traj,
        "lap_index": lap_index(traj, sim.track), "overshoot": overshoot(traj, sim.track),
    }


def drive_choices(run: RunData) -> dict[str, Any]:
    """Drive every chosen controller once; {'drives': {(arm, repeat, step): drive}, 'choices', 'note'}."""
    sim, note = simulator_for(run)
    if sim is None:
        return {"drives": {}, "choices": [], "note": note, "track": None}
    choices = choose(run)
    drives: dict[tuple[str, int, int], dict[str, Any]] = {}
    failed: list[str] = []
    for c in choices:
        key = (c.arm, c.repeat, c.step)
        if key in drives or any(f.startswith(f"{key}") for f in failed):
            continue
        try:
            drives[key] = drive(sim, run, *key)
        except Exception as exc:  # e.g. a recurrent network the compiled policy cannot run: name it, go on
            failed.append(f"{key}: {type(exc).__name__}: {exc}")
    choices = [c for c in choices if (c.arm, c.repeat, c.step) in drives]
    note = ("could not re-drive " + "; ".join(failed)) if failed else None
    return {"drives": drives, "choices": choices, "note": note, "track": sim.track}
