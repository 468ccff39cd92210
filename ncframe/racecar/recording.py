"""Rerun recordings of a racecar episode: the track's sections, and the car's route over time.

Entities: ``track/sections`` (a static mesh of the 32 section polygons, alternating colours),
``track/edges`` and ``track/centreline`` (static lines), ``car/route`` (the route so far,
growing along the ``time`` timeline), ``car/position`` (the car now), ``car/speed`` (m/s) and
``car/steering`` (rad) as scalars, and ``episode`` (a static text summary). Coordinates are
paper units in the plane z = 0. The default blueprint (:func:`route_blueprint`) looks straight
down on the track, like the paper's Fig. 8/9, and opens at the end of the drive so the whole
route is on screen; press play (or drag the time cursor) to watch it grow.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .track import TRACK, Track

APPLICATION_ID = "ncframe-racecar"
_MAX_ROUTE_UPDATES = 300  # route strips logged at most this often per episode (file size stays linear-ish)


def _section_mesh(track: Track):
    """Vertices, triangles (fans of the convex polygons) and per-vertex colours of the sections."""
    verts, tris, colours = [], [], []
    for k, polys in enumerate(track.section_polygons()):
        for poly in polys:
            base = len(verts)
            verts.extend((x, y, 0.0) for x, y in poly)
            colours.extend([track.section_colour(k)] * len(poly))
            tris.extend((base, base + i, base + i + 1) for i in range(1, len(poly) - 1))
    return np.array(verts), np.array(tris, dtype=np.uint32), np.array(colours, dtype=np.uint8)


def route_blueprint(track: Track = TRACK) -> rrb.Blueprint:
    """Track and route seen from above on the left, speed / steering / summary on the right.

    A 3D view because the sections are a mesh (2D views draw no filled polygons); its eye is
    placed above the track's centre with +y up so it reads as a plan, not a perspective.
    """
    (x0, y0), (x1, y1) = track.outer
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, 0.0)
    # Rerun's eye sees about 1.1 x height vertically; views are about 1.2 times as wide as tall here
    height = 1.05 * max(x1 - x0, 1.3 * (y1 - y0))
    whole = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                  end=rrb.TimeRangeBoundary.infinite()))  # the whole drive
    eye = rrb.EyeControls3D(position=(centre[0], centre[1], height), look_target=centre, eye_up=(0.0, 1.0, 0.0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="track and route (seen from above)", origin="/",
                              contents=["+ /track/**", "+ /car/route", "+ /car/position"],
                              eye_controls=eye, line_grid=rrb.LineGrid3D(visible=False)),
            rrb.Vertical(
                rrb.TimeSeriesView(name="speed (m/s)", origin="/car/speed", plot_legend=rrb.PlotLegend(visible=False),
                                   axis_x=whole),
                rrb.TimeSeriesView(name="steering (rad)", origin="/car/steering",
                                   plot_legend=rrb.PlotLegend(visible=False), axis_x=whole),
                rrb.TextDocumentView(name="episode", origin="/episode"),
                row_shares=[3, 3, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed", timeline="time", play_state="following"),
        collapse_panels=True,
    )


def _readable(value: Any) -> str:
    """Floats to 4 significant digits: the summary is read by a person, the Parquet rows keep full precision."""
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.4g}"
    return str(value)


def episode_summary(details: dict[str, Any], trajectory: dict[str, np.ndarray]) -> dict[str, str]:
    """The episode's text beside its route, labelled for a person: the fitness and its parts, and the time in
    the fitness (the limit for a car that did not finish) told apart from how long the drive lasted."""
    t = np.asarray(trajectory.get("time", []), dtype=float)
    return {"fitness (this drive)": f"{float(details['fitness']):.4g}",
            "laps": _readable(details["laps"]), "sections beyond full laps": _readable(details["sections"]),
            "time in the fitness (finish time, else the limit)": f"{float(details['time']):.2f} s",
            "drive recorded": f"{float(t[-1]) if len(t) else 0.0:.2f} s, ended: {details['reason']}"}


def named_stream(application_id: str, name: str) -> rr.RecordingStream:
    """A recording stream named ``name`` in the viewer, with no ``log_time`` timeline: the wall clock of the
    writing (a few milliseconds) would only be a second, confusing timeline beside the episode's ``time``."""
    rec = rr.RecordingStream(application_id, send_properties=False)
    rec.send_recording_name(name)
    rec.set_log_time_enabled(False)
    return rec


def _nanoseconds(seconds) -> np.ndarray:
    """Simulated seconds as whole nanoseconds, so 0.04 s is 40,000,000 ns exactly (a float time column is
    converted with rounding errors of 1 ns)."""
    return np.round(np.asarray(seconds, dtype=float) * 1e9).astype("timedelta64[ns]")


def _flat(points) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    return np.column_stack([points, np.full(len(points), 0.02)])


def write_route_recording(
    path: str | os.PathLike, trajectory: dict[str, np.ndarray], *, summary: dict[str, Any] | None = None,
    track: Track = TRACK, blueprint: Any = None, name: str | None = None,
) -> Path:
    """Write one episode's ``trajectory`` (from ``evaluate(..., record=True)``) to an .rrd file.

    Written to a temporary file in the same folder and moved into place, so a reader never
    sees half a recording. ``blueprint`` (a ``rerun.blueprint.Blueprint``) is the layout the
    viewer opens on; ``name`` (default: the file name without ``.rrd``) is the recording's name in
    the viewer, which tells several files opened together apart.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    rec = named_stream(APPLICATION_ID, name or path.stem)
    rec.save(str(tmp), default_blueprint=route_blueprint(track) if blueprint is None else blueprint)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    verts, tris, colours = _section_mesh(track)
    rec.log("track/sections", rr.Mesh3D(vertex_positions=verts, triangle_indices=tris, vertex_colors=colours),
            static=True)
    strips = []
    for lo, hi in (track.outer, track.inner):
        strips.append(_flat([(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1]), (lo[0], lo[1])]))
    rec.log("track/edges", rr.LineStrips3D(strips, colors=[(40, 40, 40)], radii=0.05), static=True)
    rec.log("track/centreline", rr.LineStrips3D([_flat(track.centreline)], colors=[(120, 120, 120)], radii=0.02),
            static=True)
    if summary:
        text = "\n".join(f"{k}: {_readable(v)}" for k, v in summary.items())
        rec.log("episode", rr.TextDocument(text), static=True)

    t = _nanoseconds(trajectory["time"])
    xyz = np.column_stack([trajectory["x"], trajectory["y"], np.full(len(trajectory["x"]), 0.05)])
    n = len(t)
    if n:
        times = rr.TimeColumn("time", duration=t)
        rec.log("car/speed", rr.SeriesLines(names="speed (m/s)", colors=[(230, 160, 40)]), static=True)
        rec.log("car/steering", rr.SeriesLines(names="steering (rad)", colors=[(120, 200, 80)]), static=True)
        rec.send_columns("car/speed", indexes=[times], columns=rr.Scalars.columns(scalars=trajectory["speed"]))
        rec.send_columns("car/steering", indexes=[times],
                         columns=rr.Scalars.columns(scalars=trajectory["steering"]))
        every = max(1, int(np.ceil(n / _MAX_ROUTE_UPDATES)))
        for i in range(n):
            rec.set_time("time", duration=t[i])
            rec.log("car/position", rr.Points3D([xyz[i]], radii=0.4, colors=[(30, 90, 220)]))
            if i % every == 0 or i == n - 1:
                rec.log("car/route", rr.LineStrips3D([xyz[: i + 1]], radii=0.08, colors=[(30, 90, 220)]))
    rec.flush()
    rec.disconnect()
    del rec
    os.replace(tmp, path)
    return path


def recorded_entities(path: str | os.PathLike) -> dict[str, int]:
    """Entity path -> number of rows in an .rrd file, read back with Rerun's own reader."""
    from rerun.chunk import RrdReader

    counts: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        counts[str(chunk.entity_path)] = counts.get(str(chunk.entity_path), 0) + int(chunk.num_rows)
    return counts
