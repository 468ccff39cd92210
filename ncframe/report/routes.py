"""Rerun recordings under DIR/routes/: each arm's best and worst final controller driving, and
every arm's learning curve as scalar series in one recording.

The route recordings are written by :func:`ncframe.racecar.recording.write_route_recording`
(the racecar package owns the track's look); this module chooses the blueprint (the layout the
viewer opens on).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .load import RunData
from .render import Bullets, Heading, Para

CURVES_APP = "ncframe-report"


def route_blueprint() -> rrb.Blueprint:
    """Track and route on the left (most of the window), speed / steering / summary on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="track and route", origin="/",
                              contents=["+ /track/**", "+ /car/route", "+ /car/position"]),
            rrb.Vertical(
                rrb.TimeSeriesView(name="speed", origin="/car/speed"),
                rrb.TimeSeriesView(name="steering", origin="/car/steering"),
                rrb.TextDocumentView(name="episode", origin="/episode"),
                row_shares=[2, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def curves_blueprint(arms: list[str]) -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(name="mean best fitness (band: +/- one sd)", origin="/curves"),
            rrb.TimeSeriesView(name="mean population fitness", origin="/population"),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def make_routes(run: RunData, drives: dict[str, Any]) -> dict[str, Any]:
    """Write the recordings; returns report blocks and a data summary."""
    folder = run.root / "routes"
    blocks: list[Any] = [Heading(1, "Rerun recordings")]
    data: dict[str, Any] = {"files": []}
    written: list[str] = []
    curves = learning_curve_recording(run, folder / "learning_curves.rrd")
    if curves is not None:
        written.append(f"`{curves.relative_to(run.root)}`: learning curves of every arm (scalar series over the "
                       "`generation` timeline)")
        data["files"].append(str(curves))
    if drives.get("note") and not drives.get("drives"):
        blocks.append(Para(drives["note"] + "."))
    else:
        from ..racecar.recording import write_route_recording

        bp = route_blueprint()
        for c in drives["choices"]:
            if c.role not in ("best", "worst"):
                continue
            d = drives["drives"][(c.arm, c.repeat, c.step)]
            path = folder / f"{c.arm}-{c.role}.rrd"
            summary = {"controller": f"{d['label']}, repeat {c.repeat} ({c.role} final controller of its arm)",
                       "fitness (this drive)": f"{d['fitness']:.4g}",
                       "final fitness (training's final evaluation)": f"{d['stored_fitness']:.4g}",
                       "sections": d["sections"], "laps": d["laps"], "time": f"{d['time']:.2f} s",
                       "end": d["reason"],
                       "mean overshoot": "n/a" if d["overshoot"]["mean"] is None else f"{d['overshoot']['mean']:.3f}"}
            write_route_recording(path, d["trajectory"], summary=summary, blueprint=bp)
            data["files"].append(str(path))
            written.append(f"`{path.relative_to(run.root)}`: {d['label']}, repeat {c.repeat}, the {c.role} final "
                           f"controller (fitness {d['fitness']:.3g} on this drive)")
        if drives.get("note"):
            blocks.append(Para(drives["note"] + "."))
    if written:
        blocks.append(Para("Open one with `ncframe view FILE.rrd` (or `rerun FILE.rrd`). Route recordings: the "
                           "track's sections in alternating kerb colours, the route growing along the `time` "
                           "timeline, speed and steering as scalar series."))
        blocks.append(Bullets(written))
    return {"blocks": blocks, "data": data}


def learning_curve_recording(run: RunData, path: Path) -> Path | None:
    """Mean best fitness (and +/- sd) and mean population fitness per lineage generation, per arm."""
    gens = run.generations
    if gens.empty:
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    rec = rr.RecordingStream(CURVES_APP, send_properties=False)
    names = []
    try:
        rec.save(str(tmp), default_blueprint=curves_blueprint([a.name for a in run.arms]))
        for arm in run.arms:
            g = gens[gens["arm"] == arm.name]
            if g.empty:
                continue
            names.append(arm.name)
            curve = g.groupby("lineage_generation").agg(best=("best", "mean"), sd=("best", "std"),
                                                        mean=("mean", "mean"), step=("step", "max")).reset_index()
            sd = curve["sd"].fillna(0.0).to_numpy()
            times = [rr.TimeColumn("generation", sequence=curve["lineage_generation"].to_numpy(np.int64))]
            best = curve["best"].to_numpy(float)
            rec.log(f"curves/{arm.name}", rr.SeriesLines(names=arm.label, widths=2.0), static=True)
            rec.send_columns(f"curves/{arm.name}", indexes=times, columns=rr.Scalars.columns(scalars=best))
            for suffix, values in (("plus_sd", best + sd), ("minus_sd", best - sd)):
                rec.log(f"curves/{arm.name}_{suffix}", rr.SeriesLines(names=f"{arm.label} {suffix.replace('_', ' ')}",
                                                                     widths=0.5), static=True)
                rec.send_columns(f"curves/{arm.name}_{suffix}", indexes=times,
                                 columns=rr.Scalars.columns(scalars=values))
            rec.log(f"population/{arm.name}", rr.SeriesLines(names=arm.label), static=True)
            rec.send_columns(f"population/{arm.name}", indexes=times,
                             columns=rr.Scalars.columns(scalars=curve["mean"].to_numpy(float)))
        rec.flush()
        rec.disconnect()
        del rec
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return path
