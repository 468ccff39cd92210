"""The paper's figures as PNG (matplotlib's Agg backend: no display needed).

Fig. 7: mean best fitness per generation for every arm, growth lineages continued across
their steps so the drop after each structural change shows, with a band of one sd across
repeats. Fig. 6: drawings of a typical grown network at steps 1-3 for each growth strategy.
Fig. 8/9 (routes of a good and a poor controller) are drawn by :func:`route_figure` from the
re-simulated trajectories of :mod:`ncframe.report.drive`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from ..network import Network  # noqa: E402
from .load import RunData, curve_rows, with_episodes  # noqa: E402
from .render import Image, Para, Table  # noqa: E402

DPI = 110


def _save(fig: Any, path: Path) -> None:
    """savefig into a temporary file beside ``path``, then rename: an interrupted or failed write (a full disk)
    leaves the earlier figure, never half a PNG."""
    from ..atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


def arm_colours(run: RunData) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    return {a.name: cmap(i % 10) for i, a in enumerate(run.arms)}


def make_figures(run: RunData, drives: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write DIR/figures/*.png; returns report blocks and a data summary."""
    folder = run.root / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    blocks: list[Any] = []
    data: dict[str, Any] = {}
    fig7 = learning_curves(run, folder / "fig7_learning_curves.png")
    if fig7 is not None:
        path, drops = fig7
        data["fig7"] = {"path": str(path.relative_to(run.root)), "drop_after_growth": drops}
        evolvers = [a.label for a in run.arms if a.kind not in ("fixed", "growth")]
        trainer = run.trainer
        trained = "GA-trained network" if trainer == "ga" else f"network trained by `{trainer}`"
        generations = "GA generations" if trainer == "ga" else f"`{trainer}`'s generations"
        blocks.append(Image(path, "Fig. 7: learning curves",
                            "Fig. 7 (ours): training fitness, the best single noisy episode of each generation's "
                            f"population, mean over repeats (for a {trained} usually above Table 1's final "
                            "fitness, which re-evaluates the trained network on fresh episodes); band = one standard "
                            "deviation across repeats, clipped to the range the repeats reached. Growth lineages "
                            "continue across their steps (dotted lines mark a structural change); a lineage that grows "
                            "another arm's trained networks begins where that arm's curve ends. Right: the same "
                            "against episodes spent"
                            + (f", where {' and '.join(evolvers)} (whose generations are not {generations}) "
                               "is comparable. An evolver's curve is its population's best of each generation, "
                               "which falls when that genome fails its one episode and no copy of it survives (NEAT "
                               "copies one champion per species); Table 1 scores the best genome seen, on fresh "
                               "episodes." if evolvers else ".")))
        if drops:
            window = drops[0]["window"]
            span = "generation" if window == 1 else f"{window} generations"
            blocks.append(Para("Fitness right after each structural change (the paper: every network loses fitness "
                               f"immediately after an elaboration), as the mean best training fitness over the last "
                               f"{span} before the change and the first {span} after it (single generations are "
                               "noisy maxima): " + "; ".join(
                                   f"{d['label']}: {d['before']:.3g} at the end of step {d['step'] - 1}, "
                                   f"{d['after']:.3g} at the start of step {d['step']} "
                                   f"({'a drop' if d['after'] < d['before'] else 'no drop'})" for d in drops) + "."))
    else:
        blocks.append(Para("Fig. 7: no generation records in this run, so no learning curves."))
    fig6 = network_drawings(run, folder / "fig6_networks.png")
    if fig6 is not None:
        path, chosen = fig6
        data["fig6"] = {"path": str(path.relative_to(run.root)), "lineages": chosen}
        blocks.append(Image(path, "Fig. 6: grown networks",
                            "Fig. 6 (ours): a typical lineage (final fitness nearest the median of its arm's last "
                            f"step) of each growth strategy after {_steps_text(run)}: inputs left, outputs right"
                            + (" (the inputs `speed` and `steering` are the car's actual speed and wheel angle, the "
                               "outputs of the same names its commands)" if run.task == "racecar" else "")
                            + ". Blue connections are positive, red negative, width proportional to |weight|."))
    if drives is not None:
        route_blocks, route_data = route_section(run, drives, folder)
        blocks += route_blocks
        data["routes"] = route_data
    return {"blocks": blocks, "data": data}


def route_section(run: RunData, drives: dict[str, Any], folder: Path) -> tuple[list[Any], dict[str, Any]]:
    """Fig. 8/9 and the overshoot after each turn, measured and printed."""
    if not drives.get("drives"):
        return [Para("Fig. 8/9: " + (drives.get("note") or "no controller to re-drive") + ".")], {}
    by_role = {c.role: drives["drives"][(c.arm, c.repeat, c.step)] for c in drives["choices"]
               if c.role in ("good", "poor")}
    blocks: list[Any] = []
    data: dict[str, Any] = {}
    track = drives["track"]
    for role, fig_no, title in (("good", 8, "Fig. 8: the route taken by a good controller"),
                                ("poor", 9, "Fig. 9: the route taken by a poor controller")):
        d = by_role.get(role)
        if d is None:
            continue
        path = route_figure(folder / f"fig{fig_no}_route_{role}.png", track, d, title)
        blocks.append(Image(path, title, f"{title} (ours): {d['label']}, repeat {d['repeat']}, driven once more on "
                                         "a fixed seed; overshoot (paper units) marked where it peaks after each "
                                         "turn, in the lap's colour, and written beside the turn lap by lap "
                                         "(1: lap 1's / 2: lap 2's ...)."))
        data[role] = {k: d[k] for k in ("arm", "repeat", "step", "label", "fitness", "stored_fitness", "sections",
                                        "laps", "time", "reason", "overshoot")}
        data[role]["path"] = str(path.relative_to(run.root))
    good, poor = by_role.get("good"), by_role.get("poor")
    if good and poor:
        rows = []
        turns = sorted({(t["lap"], t["turn"]) for d in (good, poor) for t in d["overshoot"]["turns"]})
        index = {role: {(t["lap"], t["turn"]): t for t in d["overshoot"]["turns"]} for role, d in by_role.items()}
        for key in turns:
            g, p = index["good"].get(key), index["poor"].get(key)
            rows.append([f"lap {key[0]}, turn {key[1]}", _ov(g), _ov(p)])
        gm, pm = good["overshoot"]["mean"], poor["overshoot"]["mean"]
        rows.append(["**mean**", _ov({"overshoot": gm}), _ov({"overshoot": pm})])
        blocks.append(Table(["turn", f"good ({good['label']}, r{good['repeat']})",
                             f"poor ({poor['label']}, r{poor['repeat']})"], rows))
        fit_ratio = good["fitness"] / poor["fitness"] if poor["fitness"] > 0 else math.inf
        data["fitness_ratio"] = fit_ratio
        if _finite(gm) and _finite(pm) and gm > 0:
            ratio = pm / gm
            data["overshoot_ratio"] = ratio
            verdict = ("more than twice, as the paper found" if ratio > 2 else
                       "more, but not twice as much, as the paper found" if ratio > 1 else
                       "no more than the good one: the paper's finding does not hold here")
            blocks.append(Para(
                f"Overshoot after a turn ({good['overshoot']['definition']}): the good controller "
                f"{gm:.3f} on average over {good['overshoot']['n']} turns, the poor one {pm:.3f} over "
                f"{poor['overshoot']['n']} turns: the poor controller overshoots {ratio:.2f} times as much, "
                f"{verdict}. Their fitness on these drives differs by a factor {fit_ratio:.2f} "
                f"(the paper's pair: a factor 2, overshoot more than twice).{_off_track(good, poor)}"))
        else:
            blocks.append(Para("Overshoot could not be compared: one of the controllers passed no turn "
                               f"(good: {good['overshoot']['n']} turns, poor: {poor['overshoot']['n']})."))
    relation = overshoot_relation(drives.get("outcomes") or [])
    if relation is not None:
        data["overshoot_relation"] = relation
        blocks.append(Para(
            f"Over every final controller whose drive finishes ({relation['n']} drives, the same seed), drive "
            f"fitness and mean overshoot have Spearman's rank correlation {relation['spearman_rho']:+.2f} "
            f"(p {relation['p']:.2g}): the paper's observation, poorer controllers overshoot more, predicts a "
            "negative one. This uses every drive, where the pair above is one draw."))
    rows = []
    for c in drives["choices"]:
        if c.role not in ("best", "worst"):
            continue
        d = drives["drives"][(c.arm, c.repeat, c.step)]
        o = d["overshoot"]
        rows.append([d["label"], c.role, str(c.repeat), f"{d['stored_fitness']:.3g}", f"{d['fitness']:.3g}",
                     f"{d['laps']:.0f}", d["reason"], str(o["n"]), _left_track(o), _ov({"overshoot": o["mean"]}),
                     _ov({"overshoot": o["max"]})])
    if rows:
        blocks.append(Para("Every arm's best and worst final controller, driven once on the same seed "
                           "(also recorded for Rerun below)" + _drive_caveat(run) + ":"))
        blocks.append(Table(["controller", "role", "repeat", "final fitness", "this drive", "laps", "end",
                             "turns", "off the track (furthest)", "mean overshoot", "max overshoot"], rows))
    return blocks, data


def overshoot_relation(outcomes: list[dict[str, Any]], minimum: int = 5) -> dict[str, Any] | None:
    """Spearman's rank correlation of drive fitness and mean overshoot over the drives that finish (all laps:
    the same turns for every car), or None with fewer than ``minimum`` of them."""
    from scipy.stats import spearmanr

    rows = [o for o in outcomes if o["reason"] == "finished" and o["overshoot"] is not None]
    if len(rows) < minimum:
        return None
    fitness, overshoot = [o["fitness"] for o in rows], [o["overshoot"] for o in rows]
    if len(set(fitness)) < 2 or len(set(overshoot)) < 2:
        return None
    rho, p = spearmanr(fitness, overshoot)
    return {"n": len(rows), "spearman_rho": float(rho), "p": float(p)}


def _off_track(good: dict, poor: dict) -> str:
    """How often, and how far, each car left the track at its turns, when either did: the overshoot is clipped at
    the edge and starts after the corner, so it cannot show a car looping outside a corner."""
    g, p = good["overshoot"], poor["overshoot"]
    if not (g["off_track"] or p["off_track"]):
        return ""

    def left(o: dict) -> str:
        reached = o.get("turns_reached", o["n"])
        return (f"{o['off_track']} of its {reached} turns, at most {o['max_excursion']:.2f} units beyond the edge"
                if o["off_track"] else f"none of its {reached} turns")

    return (" The overshoot is clipped at the track's edge and starts at the corner square's exit, so how far a car "
            "leaves the track is counted apart, from the corner square's entry to the next straight's midpoint: the "
            f"good controller left the track at {left(g)}, the poor one at {left(p)}.")


def _drive_caveat(run: RunData) -> str:
    """Said when the drives run on other code than the run did: their episodes may then differ."""
    from ..pipeline.dataset import code_info, describe_code, same_code

    here = code_info()
    made = [s.get("code") for s in (run.manifest or {}).get("sessions") or []]
    if made and all(same_code(here, code) for code in made):
        return ""
    by = ", ".join(dict.fromkeys(describe_code(code) for code in made)) or "unrecorded code"
    return (f"; these drives ran on ncframe {describe_code(here)}, the run on {by}: where the code's arithmetic "
            "changed in between, a drive can differ from the run's episodes")


def _left_track(o: dict[str, Any]) -> str:
    """'3 (6.21)': the turns at which a drive left the track, and how far beyond the edge it got at most."""
    return f"{o['off_track']} ({o['max_excursion']:.2f})" if o["off_track"] else "0"


def _ov(t: dict[str, Any] | None) -> str:
    return "-" if t is None or t.get("overshoot") is None else f"{t['overshoot']:.3f}"


# ------------------------------------------------------------------ Fig. 7
def learning_curves(run: RunData, path: Path) -> tuple[Path, list[dict[str, Any]]] | None:
    gens = run.generations
    if gens.empty:
        return None
    colours = arm_colours(run)
    gens = with_episodes(run, gens)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5), dpi=DPI, sharey=True)
    drops = []
    for arm in run.arms:
        g = gens[gens["arm"] == arm.name]
        if g.empty:
            continue
        label = arm.label
        drawn = curve_rows(run, arm, g)
        for ax, xcol in zip(axes, ("lineage_generation", "episodes")):
            # x per (step, generation) is the mean over repeats (episodes differ slightly between NEAT repeats)
            curve = drawn.groupby(["step", "generation"]).agg(x=(xcol, "mean"), m=("best", "mean"), s=("best", "std"),
                                                          lo=("best", "min"), hi=("best", "max")).reset_index()
            curve = curve.sort_values("x")
            s = curve["s"].fillna(0.0)
            # one sd either side, but never outside what the repeats reached (fitness is not negative)
            low = np.maximum(curve["m"] - s, curve["lo"])
            high = np.minimum(curve["m"] + s, curve["hi"])
            ax.plot(curve["x"], curve["m"], color=colours[arm.name], lw=1.6, label=label,
                    marker="o" if len(curve) == 1 else None)  # one generation: a point, not an invisible line
            ax.fill_between(curve["x"], low, high, color=colours[arm.name], alpha=0.15, lw=0)
            if arm.kind == "growth":
                for step in sorted(set(curve["step"].unique()) - {0}):
                    x0 = curve.loc[curve["step"] == step, "x"].min()
                    ax.axvline(x0, color=colours[arm.name], ls=":", lw=0.8, alpha=0.7)
        if arm.kind == "growth":
            drops += _drops(arm, g)
    axes[0].set_xlabel("generation (growth lineages: generations since the lineage began)")
    axes[1].set_xlabel("episodes spent by the lineage")
    unit = ", sections/s" if run.task == "racecar" else ""
    axes[0].set_ylabel(f"best training fitness in the population{unit} (mean over repeats)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    if any(a.kind == "growth" for a in run.arms):
        axes[0].plot([], [], color="0.4", ls=":", lw=0.8, label="structural change (growth step)")
    axes[0].legend(loc="upper left", fontsize=8)
    repeats = f"{run.repeats} repeats" if run.repeats else "the repeats"
    fig.suptitle(f"Fig. 7: learning speed of the different networks\nline: mean over {repeats} of each arm; band: "
                 "mean ± 1 sd, within the repeats' min and max", fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path, drops


def _drops(arm: Any, g: pd.DataFrame) -> list[dict[str, Any]]:
    """Mean best fitness just before and just after each growth step of one arm, over a window of generations.

    One generation's best is a noisy maximum (one episode per individual), so a window of a tenth of a stage, at
    most 10 generations (10 at the paper's 501), is averaged on each side; a stage of few generations uses one.
    """
    per = g.groupby(["step", "generation"])["best"].mean()
    steps = set(per.index.get_level_values(0))
    out = []
    for step in range(1, arm.steps + 1):
        if step in steps and step - 1 in steps:
            before, after = per.loc[step - 1], per.loc[step]
            window = max(1, min(10, len(before) // 10, len(after) // 10))
            out.append({"arm": arm.name, "label": arm.label, "step": step, "window": window,
                        "before": float(before.iloc[-window:].mean()), "after": float(after.iloc[:window].mean())})
    return out


# ------------------------------------------------------------------ Fig. 6
def typical_lineage(run: RunData, arm: str, last_step: int) -> int | None:
    """The repeat whose final fitness at ``last_step`` is nearest that step's median (ties: lowest repeat)."""
    st = run.stages
    at = st[(st["arm"] == arm) & (st["step"] == last_step)].sort_values("repeat")
    if at.empty:
        return None
    median = at["final_fitness"].median()
    return int(at.iloc[int(np.argmin(np.abs(at["final_fitness"].to_numpy() - median)))]["repeat"])


def _steps_text(run: RunData) -> str:
    """'steps 1-3' (or 'step 1', 'steps 1-2') for the growth arms of this run."""
    steps = max((a.steps for a in run.arms if a.kind == "growth"), default=1)
    return "step 1" if steps <= 1 else f"steps 1-{steps}"


def network_drawings(run: RunData, path: Path) -> tuple[Path, list[dict[str, Any]]] | None:
    growth_arms = [a for a in run.arms if a.kind == "growth" and a.steps >= 1]
    if not growth_arms:
        return None
    steps = max(a.steps for a in growth_arms)
    fig, axes = plt.subplots(len(growth_arms), steps, figsize=(4.2 * steps, 3.6 * len(growth_arms)), dpi=DPI,
                             squeeze=False)
    chosen = []
    st = run.stages
    for row, arm in enumerate(growth_arms):
        available = sorted(st.loc[st["arm"] == arm.name, "step"].unique())
        last = max([s for s in available if s >= 1], default=None)
        repeat = typical_lineage(run, arm.name, last) if last is not None else None
        for col in range(steps):
            ax = axes[row][col]
            ax.set_axis_off()
            step = col + 1
            hit = st[(st["arm"] == arm.name) & (st["step"] == step) & (st["repeat"] == repeat)]
            if hit.empty:
                ax.text(0.5, 0.5, f"{arm.label} step {step}:\nnot finished", ha="center", va="center",
                        transform=ax.transAxes)
                continue
            r = hit.iloc[0]
            net = Network.from_json(r["network_json"], source=f"{arm.name} r{repeat} s{step}")
            draw_network(ax, net)
            cn = "" if pd.isna(r["complexity"]) else f", C_N {r['complexity']:.2f} nats"
            ax.set_title(f"{arm.label} step {step} (repeat {repeat})\n{len(net.hidden)} hidden, "
                         f"{len(net.enabled_connections)} connections{cn}, final fitness {r['final_fitness']:.3g}",
                         fontsize=9)
            chosen.append({"arm": arm.name, "repeat": repeat, "step": step, "hidden": len(net.hidden),
                           "connections": len(net.enabled_connections), "fitness": float(r["final_fitness"])})
    title = (f"Fig. 6: randomly evolved networks (top) and complexified networks (bottom), {_steps_text(run)}"
             if [a.strategy for a in growth_arms] == ["random", "complexity"]
             else f"Fig. 6: grown networks, {_steps_text(run)}")
    fig.suptitle(title + "\nneurons: inputs grey, hidden orange, outputs green; connections: blue positive, red "
                 "negative weight, wider for larger |weight|", fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path, chosen


def _layers(net: Network) -> dict[int, int]:
    """Column of each neuron: inputs 0, hidden by longest path from the inputs, outputs last."""
    depth = {i: 0 for i in net.inputs}
    try:
        order = net.topological_order()
    except Exception:  # recurrent: hidden neurons in one column
        order = None
    if order is None:
        depth.update({h: 1 for h in net.hidden})
        last = 2 if net.hidden else 1
    else:
        incoming: dict[int, list[int]] = {}
        for c in net.enabled_connections:
            incoming.setdefault(c.target, []).append(c.source)
        hidden = set(net.hidden)
        for nid in order:
            if nid in hidden:
                depth[nid] = 1 + max((depth.get(s, 0) for s in incoming.get(nid, [])), default=0)
        last = 1 + max((depth[h] for h in hidden), default=0)
    depth.update({o: last for o in net.outputs})
    return depth


def draw_network(ax, net: Network) -> None:
    depth = _layers(net)
    columns: dict[int, list[int]] = {}
    for n in net.neurons:
        columns.setdefault(depth.get(n.id, 1), []).append(n.id)
    pos = {}
    xmax = max(columns)
    for x, ids in columns.items():
        # hidden columns are nudged up and down alternately so a chain of neurons at the same height
        # does not hide the connections that skip over it
        nudge = 0.0 if x in (0, xmax) else (0.06 if x % 2 else -0.06)
        for k, nid in enumerate(ids):
            pos[nid] = (x, (k + 1) / (len(ids) + 1) + nudge)
    weights = [abs(c.weight) for c in net.enabled_connections] or [1.0]
    scale = max(weights) or 1.0
    for c in net.enabled_connections:
        (x0, y0), (x1, y1) = pos[c.source], pos[c.target]
        colour = "#1f77b4" if c.weight >= 0 else "#d62728"
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                    arrowprops=dict(arrowstyle="-|>", color=colour, lw=0.4 + 2.2 * abs(c.weight) / scale,
                                    alpha=0.75, shrinkA=7, shrinkB=7, mutation_scale=8,
                                    connectionstyle="arc3,rad=0.08" if x1 - x0 > 1 else "arc3,rad=0.0"))
    face = {"input": "#dddddd", "hidden": "#ffd27f", "output": "#9fd89f"}
    for n in net.neurons:
        x, y = pos[n.id]
        ax.scatter([x], [y], s=200, color=face[n.kind], edgecolor="black", zorder=3, lw=0.8)
        if n.kind == "hidden" or not n.label:
            ax.text(x, y, str(n.id), ha="center", va="center", fontsize=6, zorder=4)
        else:  # inputs labelled on the left, outputs on the right
            side = -1 if n.kind == "input" else 1  # offset in points, clear of the marker whatever the x range
            ax.annotate(n.label, (x, y), xytext=(side * 10, 0), textcoords="offset points",
                        ha="right" if side < 0 else "left", va="center", fontsize=7, zorder=4)
    xmax = max(depth.values()) if depth else 1
    ax.set_xlim(-0.9, xmax + 0.9)
    ax.set_ylim(0, 1)


# ---------------------------------------------------------------- Fig. 8/9
def draw_track(ax, track) -> None:
    """The 32 sections in alternating kerb colours on the lower surface (green-grey), the centreline dashed."""
    ax.set_facecolor("#c9d3bd")
    for k, polygons in enumerate(track.section_polygons()):
        colour = np.array(track.section_colour(k)) / 255.0
        for polygon in polygons:
            ax.add_patch(Polygon(np.asarray(polygon), closed=True, facecolor=colour, edgecolor="#999999", lw=0.3,
                                 zorder=1))
    c = np.asarray(track.centreline)
    ax.plot(c[:, 0], c[:, 1], color="#555555", lw=0.8, ls="--", zorder=2, label="centreline (the paper's lap)")
    (olo, ohi) = track.outer
    ax.set_xlim(olo[0] - 1, ohi[0] + 1)
    ax.set_ylim(olo[1] - 1, ohi[1] + 1)
    ax.set_aspect("equal")


def route_figure(path: Path, track, drive: dict[str, Any], title: str) -> Path:
    """One controller's route on the track, coloured by lap, with each turn's overshoot annotated."""
    traj = drive["trajectory"]
    fig, ax = plt.subplots(figsize=(10, 5.6), dpi=DPI)
    draw_track(ax, track)
    x, y = traj["x"], traj["y"]
    lap = drive["lap_index"]
    cmap = plt.get_cmap("viridis")
    n_laps = int(lap.max()) + 1 if len(lap) else 1

    def colour(k: int):
        return cmap(k / max(1, n_laps - 1) * 0.85)

    for k in range(n_laps):
        m = lap == k
        if m.any():
            ax.plot(x[m], y[m], color=colour(k), lw=1.4, zorder=5,
                    label=f"lap {k + 1}" if k < 3 else ("later" if k == 3 else None))
    ax.plot(x[:1], y[:1], "k>", ms=8, zorder=6, label="start")
    if len(x):  # a car that left the track stays in the picture
        (olo, ohi) = track.outer
        ax.set_xlim(min(olo[0], np.nanmin(x)) - 2.5, max(ohi[0], np.nanmax(x)) + 2.5)  # room for the turn labels
        ax.set_ylim(min(olo[1], np.nanmin(y)) - 1, max(ohi[1], np.nanmax(y)) + 1)
    _overshoot_labels(ax, track, drive["overshoot"]["turns"], colour)
    if any(t["overshoot"] is not None for t in drive["overshoot"]["turns"]):
        ax.plot([], [], "o", color="white", mec="black", mew=0.6, ms=4.5, label="overshoot's peak (lap colour)")
    ov = drive["overshoot"]
    mean = "n/a" if ov["mean"] is None else f"{ov['mean']:.2f}"
    t = np.asarray(drive["trajectory"].get("time", []), dtype=float)
    drove = float(t[-1]) if len(t) else 0.0
    ended = ("finished the laps" if drive["reason"] == "finished" else
             f"stopped after {drove:.1f} s ({drive['reason'].replace('_', ' ')}), time counted as {drive['time']:.0f} s")
    ax.set_title(f"{title}\n{drive['label']} (repeat {drive['repeat']}, final fitness {drive['stored_fitness']:.3g}): "
                 f"this drive {drive['fitness']:.3g} = ({drive['laps']:.0f} x 32 + {drive['sections']:.0f} sections)"
                 f" / {drive['time']:.1f} s;\n{ended}; mean overshoot {mean}", fontsize=9)
    ax.set_xlabel("x (paper units)")
    ax.set_ylabel("y (paper units)")
    ax.legend(loc="center", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def _overshoot_labels(ax, track, turns: list[dict[str, Any]], colour) -> None:
    """Each turn's overshoots in one label per turn of the track, lap by lap ("1: 0.26 / 2: 0.48"), set just
    outside the track's nearest outer edge (one lap per line on the left and right edges, where there is
    less room), and each peak marked in its lap's colour."""
    by_turn: dict[int, list[dict[str, Any]]] = {}
    for turn in turns:
        if turn["overshoot"] is not None:
            by_turn.setdefault(turn["turn"], []).append(turn)
    (x0, y0), (x1, y1) = track.outer
    for group in by_turn.values():
        group.sort(key=lambda t: t["lap"])
        where = np.array([t["where"] for t in group], dtype=float)
        for t, (px, py) in zip(group, where):
            ax.plot([px], [py], "o", color=colour(t["lap"] - 1), mec="black", mew=0.6, ms=4.5, zorder=7)
        x, y = where.mean(axis=0)
        edges = {"left": x - x0, "right": x1 - x, "bottom": y - y0, "top": y1 - y}
        edge = min(edges, key=edges.get)
        values = [f"{t['lap']}: {t['overshoot']:.2f}" for t in group]
        if edge in ("left", "right"):
            text = "\n".join(values)
        else:
            text = "\n".join(" / ".join(values[i:i + 3]) for i in range(0, len(values), 3))
        at, offset, ha, va = {
            "left": ((x0, y), (-4, 0), "right", "center"), "right": ((x1, y), (4, 0), "left", "center"),
            "bottom": ((x, y0), (0, -4), "center", "top"), "top": ((x, y1), (0, 4), "center", "bottom"),
        }[edge]
        ax.annotate(text, at, textcoords="offset points", xytext=offset, ha=ha, va=va, fontsize=7, zorder=8,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85})


def _finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)
