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
    """Each lineage's last finished stage (step 3 of a growth lineage, stage 0 otherwise); a start_from lineage
    that has no stage of its own yet has none (its copied step 0 is its source arm's final stage)."""
    st = run.own_stages
    last = st.groupby(["arm", "repeat"])["step"].transform("max")
    return st[st["step"] == last]


def choose(run: RunData, drives: dict[tuple[str, int, int], dict[str, Any]] | None = None) -> list[Choice]:
    """Per arm the best and the worst final controller; plus Fig. 8's good and Fig. 9's poor one.

    The paper's pair both drive the track ("an average lap" of each), the poor one with "a less than average
    fitness", a factor 2 below the good one; overshoot is only comparable over the same turns. So, with the
    re-driven episodes of the final controllers (``drives``): good is the highest final fitness among those
    whose drive finishes; poor, among the others whose drive finishes, has a final fitness below the mean (else
    any) and the drive fitness nearest half the good drive's. Without a finishing pair (or without drives):
    good is the highest final fitness, poor among those below the mean that complete a lap (else reach 8
    sections; else any) the final fitness nearest half the good one's.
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
        pair = _finishing_pair(finals, drives or {}) or _stored_pair(finals)
        out.extend(Choice(str(row["arm"]), int(row["repeat"]), int(row["step"]), role)
                   for role, row in zip(("good", "poor"), pair) if row is not None)
    return out


def _key(row: pd.Series) -> tuple[str, int, int]:
    return (str(row["arm"]), int(row["repeat"]), int(row["step"]))


def _finishing_pair(finals: pd.DataFrame, drives: dict) -> tuple[pd.Series, pd.Series] | None:
    """(good, poor) whose drives both finish, poor the drive fitness nearest half the good one's; else None."""
    found = [drives.get(_key(r)) for _, r in finals.iterrows()]
    fitness = pd.Series([d["fitness"] if d else math.nan for d in found], index=finals.index)
    finished = pd.Series([bool(d) and d["reason"] == "finished" for d in found], index=finals.index)
    if not finished.any():
        return None
    good_index = finals.loc[finished, "final_fitness"].idxmax()
    good_fitness = float(fitness[good_index])
    others = finished & (fitness < good_fitness) & (finals.index != good_index)
    below = others & (finals["final_fitness"] < finals["final_fitness"].mean())
    for pool in (below, others):
        if pool.any():
            poor_index = (fitness[pool] - 0.5 * good_fitness).abs().idxmin()
            return finals.loc[good_index], finals.loc[poor_index]
    return None


def _stored_pair(finals: pd.DataFrame) -> tuple[pd.Series, pd.Series | None]:
    """(good, poor) from the stored final fitness alone (no finishing pair among the drives)."""
    good = finals.loc[finals["final_fitness"].idxmax()]
    others = finals.drop(index=good.name)
    below = others[others["final_fitness"] < finals["final_fitness"].mean()]
    for pool in (below[below["laps"] >= 1], below[below["sections"] >= 8], below, others):
        if not pool.empty:
            target = 0.5 * float(good["final_fitness"])
            return good, pool.loc[(pool["final_fitness"] - target).abs().idxmin()]
    return good, None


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
        "network_json": str(row["network_json"]),
    }


def drive_choices(run: RunData) -> dict[str, Any]:
    """Drive every final controller once, then choose; {'drives': {(arm, repeat, step): drive}, 'choices', 'note'}.

    All final controllers are driven (not only the chosen ones) because Fig. 8/9's pair is chosen by how their
    drives end; a drive is one episode, well under a second.
    """
    sim, note = simulator_for(run)
    if sim is None:
        return {"drives": {}, "choices": [], "note": note, "track": None, "settings": None, "outcomes": []}
    drives: dict[tuple[str, int, int], dict[str, Any]] = {}
    failed: list[str] = []
    for _, row in final_stages(run).iterrows():
        key = _key(row)
        try:
            drives[key] = drive(sim, run, *key)
        except Exception as exc:  # e.g. a recurrent network the compiled policy cannot run: name it, go on
            failed.append(f"{key}: {type(exc).__name__}: {exc}")
    choices = [c for c in choose(run, drives) if (c.arm, c.repeat, c.step) in drives]
    chosen = {(c.arm, c.repeat, c.step) for c in choices}
    # every drive's outcome, for the overshoot-fitness relation over all of them (a pair alone is fragile)
    outcomes = [{"arm": k[0], "repeat": k[1], "step": k[2], "fitness": d["fitness"], "reason": d["reason"],
                 "overshoot": d["overshoot"]["mean"]} for k, d in drives.items()]
    drives = {key: d for key, d in drives.items() if key in chosen}
    note = ("could not re-drive " + "; ".join(failed)) if failed else None
    return {"drives": drives, "choices": choices, "note": note, "track": sim.track, "settings": sim.settings(),
            "outcomes": outcomes}
