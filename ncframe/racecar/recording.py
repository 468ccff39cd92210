"""Rerun recordings of racecar episodes: the track, and each car's route over time.

Entities of a one-car recording (:func:`write_route_recording`): ``track/sections`` (a static mesh of
the 32 section polygons, alternating colours), ``track/edges``, ``track/centreline``,
``track/start_line`` and ``track/direction`` (static: where the lap starts and which way it runs);
under ``car/``: ``route`` (one segment per control step, coloured by lap when the laps are given),
``position`` and ``heading`` (the car now: a point and an arrow), ``speed`` (m/s) and ``steering``
(the steering joint's angle, rad) as scalars, ``inputs/NAME`` (the five noisy values the network
was given) and ``outputs/NAME`` (its two answers, -1..1, before actuator noise); and ``episode`` (a
static text summary). :func:`write_pair_recording` puts two cars on one track (Fig. 8's good and
Fig. 9's poor controller), under ``good/`` and ``poor/``. Coordinates are paper units in the plane
z = 0 (speed is in m/s: 1 m/s is 20 paper units a second). The default blueprint looks straight
down on the track and the routes, like the paper's Fig. 8/9, and opens at the end of the drive; the
route view shows every segment up to the time cursor, so pressing play (or dragging the cursor)
grows the route with the car.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..topologies import INPUT_LABELS, OUTPUT_LABELS
from .track import TRACK, Track

APPLICATION_ID = "ncframe-racecar"
CAR_COLOUR = (30, 90, 220)
POOR_COLOUR = (230, 90, 20)
_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189)]  # inputs, outputs


@dataclass(frozen=True)
class Car:
    """One car in a recording: its entity prefix, its trajectory (``evaluate(..., record=True)``), the
    colour of its route and point, a label shown beside it when the recording holds several cars, and
    optionally each step's lap index (0 for the first lap), which colours a lone car's route by lap."""

    prefix: str
    trajectory: dict[str, np.ndarray]
    colour: tuple[int, int, int] = CAR_COLOUR
    label: str | None = None
    lap: np.ndarray | None = None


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


def _eye(track: Track, cars: Sequence[Car]) -> rrb.EyeControls3D:
    """Above the centre of the track and every route (a car that left the track stays on screen), +y up,
    so the 3D view reads as a plan, not a perspective."""
    (x0, y0), (x1, y1) = track.outer
    for car in cars:
        x, y = np.asarray(car.trajectory["x"], float), np.asarray(car.trajectory["y"], float)
        if np.isfinite(x).any():
            x0, x1 = min(x0, np.nanmin(x)), max(x1, np.nanmax(x))
            y0, y1 = min(y0, np.nanmin(y)), max(y1, np.nanmax(y))
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, 0.0)
    # Rerun's eye sees about 1.1 x height vertically; views are about 1.2 times as wide as tall here
    height = 1.05 * max(x1 - x0, 1.3 * (y1 - y0))
    return rrb.EyeControls3D(position=(centre[0], centre[1], height), look_target=centre, eye_up=(0.0, 1.0, 0.0))


def _series_view(name: str, paths: list[str], legend: bool) -> rrb.TimeSeriesView:
    whole = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                  end=rrb.TimeRangeBoundary.infinite()))  # the whole drive
    return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ {p}" for p in paths], axis_x=whole,
                              plot_legend=rrb.PlotLegend(visible=legend))


def route_blueprint(track: Track = TRACK, cars: Sequence[Car] = ()) -> rrb.Blueprint:
    """Track and routes seen from above on the left; speed, steering, the network's inputs and outputs
    (one car) and the summary on the right.

    A 3D view because the sections are a mesh (2D views draw no filled polygons). ``cars`` (default: one
    ``car``) name the entities and place the eye so that every route is on screen.
    """
    prefixes = [c.prefix for c in cars] or ["car"]
    several = len(prefixes) > 1
    upto_cursor = rrb.VisibleTimeRanges(timeline="time", start=rrb.TimeRangeBoundary.infinite(),
                                        end=rrb.TimeRangeBoundary.cursor_relative())
    plan = rrb.Spatial3DView(
        name="track and route (seen from above)" if not several else "track and routes (seen from above)",
        origin="/", contents=["+ /track/**"] + [f"+ /{p}/{e}" for p in prefixes for e in ("route", "position", "heading")],
        overrides={f"/{p}/route": upto_cursor for p in prefixes},  # the route so far, not only its last segment
        eye_controls=_eye(track, cars), line_grid=rrb.LineGrid3D(visible=False))
    panels = [_series_view("speed (m/s)", [f"/{p}/speed" for p in prefixes], several),
              _series_view("steering angle (rad)", [f"/{p}/steering" for p in prefixes], several)]
    if not several:
        p = prefixes[0]
        panels.append(rrb.Tabs(_series_view("network inputs", [f"/{p}/inputs/**"], True),
                               _series_view("network outputs", [f"/{p}/outputs/**"], True)))
    panels.append(rrb.TextDocumentView(name="episode", origin="/episode"))
    return rrb.Blueprint(
        rrb.Horizontal(plan, rrb.Vertical(*panels, row_shares=[2, 2, 2, 3] if not several else [2, 2, 3]),
                       column_shares=[3, 2]),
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


@contextmanager
def saved_recording(path: Path, application_id: str, name: str, blueprint: Any) -> Iterator[rr.RecordingStream]:
    """A named stream (:func:`named_stream`) saved to a temporary file beside ``path``, opening on ``blueprint``,
    and moved into place when the block ends without an error, so a reader never sees half a recording."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    rec = named_stream(application_id, name)
    try:
        rec.save(str(tmp), default_blueprint=blueprint)
        yield rec
        rec.flush()
        rec.disconnect()
        del rec
        _check_written(tmp, path)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def read_fully(path: str | os.PathLike) -> None:
    """Read an .rrd file's messages; raises what Rerun's reader raises for a damaged one (a file cut short keeps
    its header, and the viewer opens it on nothing, its error only in its own log). A file without its footer,
    as a cut one is, is scanned message by message; an empty but whole recording reads."""
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": what a cut file lacks; the scan says more
        RrdReader(str(path)).recordings()


def _check_written(tmp: Path, path: Path) -> None:
    """Read a just-written recording back in full: Rerun's file sink reports a failed write (a full disk) only
    in its log, and a file cut short must not replace ``path``."""
    from ..errors import NcframeError

    try:
        read_fully(tmp)
    except Exception as exc:
        raise NcframeError(f"could not write the recording {path}: it came out damaged ({exc}); is the disk full? "
                           f"{path} was left as it was") from None


def _nanoseconds(seconds) -> np.ndarray:
    """Simulated seconds as whole nanoseconds, so 0.04 s is 40,000,000 ns exactly (a float time column is
    converted with rounding errors of 1 ns)."""
    return np.round(np.asarray(seconds, dtype=float) * 1e9).astype("timedelta64[ns]")


def _flat(points) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    return np.column_stack([points, np.full(len(points), 0.02)])


def _log_track(rec: rr.RecordingStream, track: Track) -> None:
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
    # the start line across the strip where the lap begins (arc length 0), and the way the lap runs
    (sx, sy), heading = track.point_at(0.0)
    across = np.array([-np.sin(heading), np.cos(heading)]) * track.width / 2
    along = np.array([np.cos(heading), np.sin(heading)])
    rec.log("track/start_line", rr.LineStrips3D([_flat([(sx, sy) - across, (sx, sy) + across])], colors=[(20, 20, 20)],
                                                 radii=0.15, labels=["start"], show_labels=True), static=True)
    tail = np.array([sx, sy]) + across * 1.5 + along * 1.0  # in the infield beside the start, along the lap
    rec.log("track/direction", rr.Arrows3D(origins=[(*tail, 0.03)], vectors=[(*(along * 4.0), 0.0)],
                                           colors=[(230, 230, 230)], radii=0.15, labels=["lap direction"],
                                           show_labels=True), static=True)


def _lap_colours(lap: np.ndarray) -> np.ndarray:
    """One colour per lap from viridis, as the report's Fig. 8/9 pictures, but from its blue part on (its dark
    purple end is lost on the viewer's black background, where a car that left the track drives)."""
    from matplotlib import colormaps

    n_laps = int(lap.max()) + 1 if len(lap) else 1
    rgba = colormaps["viridis"](0.35 + 0.6 * lap / max(1, n_laps - 1))
    return np.round(rgba[:, :3] * 255).astype(np.uint8)


def _log_car(rec: rr.RecordingStream, car: Car) -> None:
    """One car's entities, each sent as whole columns over the ``time`` timeline."""
    traj, p = car.trajectory, car.prefix
    t = _nanoseconds(traj["time"])
    n = len(t)
    if n == 0:
        return
    times = rr.TimeColumn("time", duration=t)
    xyz = np.column_stack([traj["x"], traj["y"], np.full(n, 0.05)])
    labels = {} if car.label is None else {"labels": [car.label], "show_labels": True}
    rec.log(f"{p}/position", rr.Points3D.from_fields(radii=[0.4], colors=[car.colour], **labels), static=True)
    rec.send_columns(f"{p}/position", indexes=[times], columns=rr.Points3D.columns(positions=xyz))
    if "heading" in traj:  # which way the car points, not only where it is
        a = np.asarray(traj["heading"], float)
        rec.log(f"{p}/heading", rr.Arrows3D.from_fields(radii=[0.12], colors=[car.colour]), static=True)
        rec.send_columns(f"{p}/heading", indexes=[times], columns=rr.Arrows3D.columns(
            origins=xyz, vectors=np.column_stack([1.8 * np.cos(a), 1.8 * np.sin(a), np.zeros(n)])))
    if n > 1:  # segment i joins step i-1 to step i, logged at step i's time
        segments = np.stack([xyz[:-1], xyz[1:]], axis=1)
        rec.log(f"{p}/route", rr.LineStrips3D.from_fields(radii=[0.08]), static=True)
        colours = (_lap_colours(np.asarray(car.lap)[1:]) if car.lap is not None and len(car.lap) == n
                   else np.tile(np.array(car.colour, dtype=np.uint8), (n - 1, 1)))
        rec.send_columns(f"{p}/route", indexes=[rr.TimeColumn("time", duration=t[1:])],
                         columns=rr.LineStrips3D.columns(strips=segments, colors=colours))
    who = "" if car.label is None else f"{car.label}: "
    series = [("speed", f"{who}speed (m/s)", car.colour, traj["speed"]),
              ("steering", f"{who}steering angle (rad)", car.colour, traj["steering"])]
    for k, name in enumerate(INPUT_LABELS if "inputs" in traj else ()):
        series.append((f"inputs/{name}", f"input {k}: {name}", _PALETTE[k], traj["inputs"][:, k]))
    for k, name in enumerate(OUTPUT_LABELS if "outputs" in traj else ()):
        series.append((f"outputs/{name}", f"output {k}: {name}", _PALETTE[k], traj["outputs"][:, k]))
    for path, name, colour, values in series:
        values = np.asarray(values, float)
        asked = np.isfinite(values)  # a car's last step has no network inputs or outputs
        rec.log(f"{p}/{path}", rr.SeriesLines(names=name, colors=[colour]), static=True)
        rec.send_columns(f"{p}/{path}", indexes=[rr.TimeColumn("time", duration=t[asked])],
                         columns=rr.Scalars.columns(scalars=values[asked]))


def write_cars_recording(
    path: str | os.PathLike, cars: Sequence[Car], *, text: str | None = None, track: Track = TRACK,
    blueprint: Any = None, name: str | None = None,
) -> Path:
    """Write the ``cars`` driving on ``track`` to an .rrd file, with ``text`` as its episode summary.

    Written to a temporary file in the same folder and moved into place, so a reader never
    sees half a recording. ``blueprint`` (a ``rerun.blueprint.Blueprint``; default
    :func:`route_blueprint` for these cars) is the layout the viewer opens on; ``name`` (default: the
    file name without ``.rrd``) is the recording's name in the viewer, which tells several files opened
    together apart.
    """
    path = Path(path)
    layout = route_blueprint(track, cars) if blueprint is None else blueprint
    with saved_recording(path, APPLICATION_ID, name or path.stem, layout) as rec:
        _log_track(rec, track)
        if text:
            rec.log("episode", rr.TextDocument(text), static=True)
        for car in cars:
            _log_car(rec, car)
    return path


def summary_text(summary: dict[str, Any]) -> str:
    return "\n".join(f"{k}: {_readable(v)}" for k, v in summary.items())


def write_route_recording(
    path: str | os.PathLike, trajectory: dict[str, np.ndarray], *, summary: dict[str, Any] | None = None,
    track: Track = TRACK, blueprint: Any = None, name: str | None = None, lap: np.ndarray | None = None,
) -> Path:
    """Write one episode's ``trajectory`` (from ``evaluate(..., record=True)``) to an .rrd file, as the
    car ``car``; ``summary`` becomes the episode text, ``lap`` (each step's lap index) colours the route
    by lap. See :func:`write_cars_recording` for the rest."""
    return write_cars_recording(path, [Car("car", trajectory, lap=lap)], text=summary_text(summary) if summary else None,
                                track=track, blueprint=blueprint, name=name)


def write_pair_recording(
    path: str | os.PathLike, good: dict[str, np.ndarray], poor: dict[str, np.ndarray] | None, *,
    good_summary: dict[str, Any], poor_summary: dict[str, Any] | None, track: Track = TRACK,
    name: str | None = None,
) -> Path:
    """The paper's Fig. 8 and Fig. 9 in one recording: the good controller's car (``good/``, blue) and the
    poor one's (``poor/``, orange; left out when there is none) on one track, started together, with both
    summaries."""
    cars = [Car("good", good, CAR_COLOUR, "Fig. 8 (good)")]
    summaries = [good_summary]
    if poor is not None:
        cars.append(Car("poor", poor, POOR_COLOUR, "Fig. 9 (poor)"))
        summaries.append(poor_summary or {})
    text = "\n\n".join(f"{car.label}\n{summary_text(s)}" for car, s in zip(cars, summaries))
    return write_cars_recording(path, cars, text=text, track=track, name=name)


def recorded_entities(path: str | os.PathLike) -> dict[str, int]:
    """Entity path -> number of rows in an .rrd file, read back with Rerun's own reader."""
    from rerun.chunk import RrdReader

    counts: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        counts[str(chunk.entity_path)] = counts.get(str(chunk.entity_path), 0) + int(chunk.num_rows)
    return counts
