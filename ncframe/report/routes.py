"""Rerun recordings under DIR/routes/: each arm's best and worst final controller driving, Fig. 8's good
and Fig. 9's poor controller driving together (``fig8-fig9.rrd``), and every arm's learning curve as scalar
series in one recording.

The route recordings are written by :func:`ncframe.racecar.recording.write_route_recording`
with its default blueprint, :func:`ncframe.racecar.recording.route_blueprint` (the racecar package
owns the track's look, and ``ncframe simulate --record`` gets the same layout); this module chooses
what the episode summary says and the learning curves' layout. Both were checked in the viewer
(docs/report.md, "Checked in the viewer"; tools/viewer_screenshot.sh).
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..atomic import atomic_write_text
from .drive import ROUTE_SEED
from .load import RunData, curve_rows, with_episodes
from .render import Bullets, Heading, Para

CURVES_APP = "ncframe-report"


# matplotlib's tab10, in the order Fig. 7 uses (figures.arm_colours), so an arm has one colour everywhere
TAB10 = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
         (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def arm_colour(i: int) -> tuple[int, int, int]:
    return TAB10[i % len(TAB10)]


def curves_blueprint(arms: list[str]) -> rrb.Blueprint:
    """Mean best fitness per arm on top (one legend entry per arm); below, the same with its +/- sd lines
    (legend hidden: three lines per arm would bury the plot) beside the mean population fitness."""
    spread = [f"- /curves/{a}_{s}" for a in arms for s in ("plus_sd", "minus_sd")]
    # the whole run on the x axis; by default a long series is shown in a window around the time cursor
    whole = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                  end=rrb.TimeRangeBoundary.infinite()))
    return rrb.Blueprint(
        rrb.Vertical(
            # fitness curves rise, so the bottom right corner is where the legend hides the least
            rrb.TimeSeriesView(name="mean best fitness over repeats", origin="/curves",
                               contents=["+ /curves/**", *spread],
                               plot_legend=rrb.PlotLegend("RightBottom"), axis_x=whole),
            rrb.Horizontal(
                rrb.TimeSeriesView(name="mean best fitness +/- one sd (thin lines)", origin="/curves",
                                   plot_legend=rrb.PlotLegend(visible=False), axis_x=whole),
                rrb.TimeSeriesView(name="mean population fitness", origin="/population",
                                   plot_legend=rrb.PlotLegend(visible=False), axis_x=whole),
            ),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed", timeline="generation", play_state="following"),  # cursor at the end
        collapse_panels=True,
    )


FIGURE_OF_ROLE = {"good": "Fig. 8", "poor": "Fig. 9"}
PAIR_FILE = "fig8-fig9.rrd"
SUPERSEDED = ("fig8-good.rrd", "fig9-poor.rrd")  # one-car Fig. 8/9 recordings of reports before the pair file


def _redrive_options(run: RunData, drives: dict[str, Any]) -> dict[str, Any]:
    """The run's noise, and whether ``ncframe simulate`` (the default simulator but for --noise) drives its world."""
    from ..racecar import DEFAULTS as default

    settings = drives["settings"]
    same = all(settings.get(k) == v for k, v in default.items() if k not in ("noise", "threads"))
    return {"noise": float(settings["noise"]), "default_noise": settings["noise"] == default["noise"], "command": same}


def _redrive_command(network: Path, redrive: dict[str, Any]) -> str:
    if not redrive["command"]:
        return "(not with ncframe simulate: this run's simulator settings differ from its defaults)"
    noise = [] if redrive["default_noise"] else ["--noise", f"{redrive['noise']:g}"]
    return shlex.join(["ncframe", "simulate", str(network), "--seed", str(ROUTE_SEED), *noise])


def _summary(run: RunData, c: Any, d: dict[str, Any], network: Path, redrive: dict[str, Any],
             why: str) -> dict[str, str]:
    """The episode text beside a route: which controller, how this drive went, and how to drive it again."""
    from ..racecar.recording import episode_summary

    mean = d["overshoot"]["mean"]
    return {"controller": f"{d['label']}, repeat {c.repeat} ({why})",
            **episode_summary(d, d["trajectory"]),
            "final fitness (training's final evaluation)": f"{d['stored_fitness']:.4g}",
            "mean overshoot": "n/a" if mean is None else f"{mean:.3f} paper units",
            "episode seed": str(ROUTE_SEED), "noise": f"{redrive['noise']:g}",
            "network": network.name,
            "drive it again": _redrive_command(network.relative_to(run.root), redrive)}


def make_routes(run: RunData, drives: dict[str, Any]) -> dict[str, Any]:
    """Write the recordings; returns report blocks and a data summary."""
    folder = run.root / "routes"
    blocks: list[Any] = [Heading(1, "Rerun recordings")]
    data: dict[str, Any] = {"files": []}
    written: list[str] = []
    curves = learning_curve_recording(run, folder / "learning_curves.rrd")
    if curves is not None:
        written.append(f"`{curves.relative_to(run.root)}`: learning curves of every arm (scalar series over the "
                       "`generation` timeline, and over `episodes` spent)")
        data["files"].append(str(curves.relative_to(run.root)))
    if drives.get("note") and not drives.get("drives"):
        blocks.append(Para(drives["note"] + "."))
    else:
        from ..racecar.recording import write_pair_recording, write_route_recording

        redrive = _redrive_options(run, drives)
        for name in SUPERSEDED:  # a report rewritten in a folder of an older one: the pair file replaces them
            (folder / name).unlink(missing_ok=True)
        summaries: dict[tuple[str, int, int], dict[str, str]] = {}
        files: list[Path] = []  # the route recordings written
        figure_of = {(c.arm, c.repeat, c.step): FIGURE_OF_ROLE[c.role] for c in drives["choices"]
                     if c.role in FIGURE_OF_ROLE}
        for c in drives["choices"]:
            key = (c.arm, c.repeat, c.step)
            d = drives["drives"][key]
            if c.role in FIGURE_OF_ROLE:  # Fig. 8/9's controllers are recorded together, below
                stem = f"fig{FIGURE_OF_ROLE[c.role][-1]}-{c.role}"
                network = folder / f"{stem}.json"
                atomic_write_text(network, d["network_json"].rstrip("\n") + "\n")
                summaries[key] = _summary(run, c, d, network, redrive, f"{FIGURE_OF_ROLE[c.role]}'s {c.role} controller")
                continue
            stem = f"{c.arm}-{c.role}"
            path, network = folder / f"{stem}.rrd", folder / f"{stem}.json"
            atomic_write_text(network, d["network_json"].rstrip("\n") + "\n")
            why = f"the {c.role} final controller of its arm"
            if key in figure_of:  # the usual case: Fig. 8's good controller is some arm's best
                why += f"; also {figure_of[key]}'s controller (routes/{PAIR_FILE})"
            summary = _summary(run, c, d, network, redrive, why)
            write_route_recording(path, d["trajectory"], summary=summary, lap=d.get("lap_index"),
                                  name=f"{stem}{' = ' + figure_of[key] if key in figure_of else ''} ({run.root.name})")
            files.append(path)
            data["files"].append(str(path.relative_to(run.root)))
            written.append(f"`{path.relative_to(run.root)}`: {d['label']}, repeat {c.repeat}, {why} (fitness "
                           f"{d['fitness']:.3g} on this drive; its network `{network.relative_to(run.root)}`)")
        pair = {c.role: (c.arm, c.repeat, c.step) for c in drives["choices"] if c.role in FIGURE_OF_ROLE}
        if "good" in pair:
            good, poor = drives["drives"][pair["good"]], drives["drives"].get(pair.get("poor"))
            path = write_pair_recording(folder / PAIR_FILE, good["trajectory"], poor and poor["trajectory"],
                                        good_summary=summaries[pair["good"]], poor_summary=summaries.get(pair.get("poor")),
                                        name=f"Fig. 8 and Fig. 9 ({run.root.name})")
            files.append(path)
            data["files"].append(str(path.relative_to(run.root)))
            written.append(f"`{path.relative_to(run.root)}`: Fig. 8's good controller ({good['label']}, repeat "
                           f"{pair['good'][1]}; fitness {good['fitness']:.3g} on this drive) and " + (
                               f"Fig. 9's poor one ({poor['label']}, repeat {pair['poor'][1]}; {poor['fitness']:.3g}) "
                               "on one track, started together; their networks `routes/fig8-good.json`, "
                               "`routes/fig9-poor.json`" if poor else
                               "no Fig. 9 controller (a single final controller); its network `routes/fig8-good.json`"))
        if files:
            blocks.append(Para(f"Every route is one episode on seed {ROUTE_SEED} (sensor and actuator noise "
                               f"{redrive['noise']:g}); " + (
                                   f"`{_redrive_command(Path('routes/NAME.json'), redrive)}` (from the run folder) "
                                   "drives it again, and `--record OUT.rrd` records it" if redrive["command"] else
                                   "this run's simulator settings differ from `ncframe simulate`'s beyond the "
                                   "noise, so that command would drive another world") + "."))
        if drives.get("note"):
            blocks.append(Para(drives["note"] + "."))
    if written:
        routes_written = len(written) > (1 if curves is not None else 0)
        blocks.append(Para("Open one with `ncframe view FILE.rrd` (or `rerun FILE.rrd`)." + (
            " Route recordings: the track's sections in alternating kerb colours, the start line and the lap's "
            "direction, the route (coloured by lap; in the Fig. 8/9 recording one colour per car) growing along "
            "the `time` timeline, the car's heading, and as scalar series its speed, steering angle and the "
            "network's inputs and outputs." if routes_written else "")))
        blocks.append(Bullets(written))
    return {"blocks": blocks, "data": data}


def learning_curve_recording(run: RunData, path: Path) -> Path | None:
    """Mean best fitness (and +/- sd) and mean population fitness per lineage generation, per arm."""
    if run.generations.empty:
        return None
    gens = with_episodes(run, run.generations)  # episodes spent, every arm at once
    from ..racecar.recording import saved_recording

    with saved_recording(path, CURVES_APP, f"learning curves ({path.parent.parent.name})",
                         curves_blueprint([a.name for a in run.arms])) as rec:
        for i, arm in enumerate(run.arms):
            colour = arm_colour(i)
            g = curve_rows(run, arm, gens[gens["arm"] == arm.name])
            if g.empty:
                continue
            curve = g.groupby("lineage_generation").agg(
                best=("best", "mean"), sd=("best", "std"), lo=("best", "min"), hi=("best", "max"),
                mean=("mean", "mean"), step=("step", "max"), episodes=("episodes", "mean")).reset_index()
            sd = curve["sd"].fillna(0.0).to_numpy()
            # two timelines: generations (GA generations), and episodes spent, on which NEAT's curve is comparable
            times = [rr.TimeColumn("generation", sequence=curve["lineage_generation"].to_numpy(np.int64)),
                     rr.TimeColumn("episodes", sequence=np.round(curve["episodes"].to_numpy()).astype(np.int64))]
            best = curve["best"].to_numpy(float)
            rec.log(f"curves/{arm.name}", rr.SeriesLines(names=arm.label, widths=2.0, colors=[colour]),
                    static=True)
            rec.send_columns(f"curves/{arm.name}", indexes=times, columns=rr.Scalars.columns(scalars=best))
            # one sd either side, but never beyond what the repeats reached (as Fig. 7's band)
            for suffix, values in (("plus_sd", np.minimum(best + sd, curve["hi"].to_numpy(float))),
                                   ("minus_sd", np.maximum(best - sd, curve["lo"].to_numpy(float)))):
                name = f"{arm.label} {'+' if suffix == 'plus_sd' else '-'} one sd"
                rec.log(f"curves/{arm.name}_{suffix}", rr.SeriesLines(names=name, widths=0.75, colors=[colour]),
                        static=True)
                rec.send_columns(f"curves/{arm.name}_{suffix}", indexes=times,
                                 columns=rr.Scalars.columns(scalars=values))
            rec.log(f"population/{arm.name}", rr.SeriesLines(names=arm.label, colors=[colour]), static=True)
            rec.send_columns(f"population/{arm.name}", indexes=times,
                             columns=rr.Scalars.columns(scalars=curve["mean"].to_numpy(float)))
    return path
