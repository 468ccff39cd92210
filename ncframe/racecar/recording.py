"""Rerun recordings of a racecar episode: the track's sections, and the car's route over time.

Entities: ``track/sections`` (static boxes, alternating colours), ``track/edges`` (static
outer/inner edge lines), ``car/route`` (the route so far, growing along the ``time`` timeline),
``car/position`` (the car now), ``car/speed`` and ``car/steering`` (scalars), and
``episode`` (a static text summary). Coordinates are paper units.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from .track import TRACK, Track

APPLICATION_ID = "ncframe-racecar"
_MAX_ROUTE_UPDATES = 300  # route strips logged at most this often per episode (file size stays linear-ish)


def _rect_boxes(track: Track):
    mins, sizes, colours, labels = [], [], [], []
    for k, rects in enumerate(track.section_rectangles()):
        for x0, y0, x1, y1 in rects:
            mins.append((x0, y0))
            sizes.append((x1 - x0, y1 - y0))
            colours.append(track.section_colour(k))
            labels.append(str(k))
    return np.array(mins), np.array(sizes), np.array(colours, dtype=np.uint8), labels


def write_route_recording(
    path: str | os.PathLike, trajectory: dict[str, np.ndarray], *, summary: dict[str, Any] | None = None,
    track: Track = TRACK,
) -> Path:
    """Write one episode's ``trajectory`` (from ``evaluate(..., record=True)``) to an .rrd file.

    Written to a temporary file in the same folder and moved into place, so a reader never
    sees half a recording.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    rec = rr.RecordingStream(APPLICATION_ID, send_properties=False)
    rec.save(str(tmp))
    mins, sizes, colours, labels = _rect_boxes(track)
    rec.log("track/sections", rr.Boxes2D(mins=mins, sizes=sizes, colors=colours, labels=labels, draw_order=0.0),
            static=True)
    strips = []
    for lo, hi in (track.outer, track.inner):
        strips.append([(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1]), (lo[0], lo[1])])
    rec.log("track/edges", rr.LineStrips2D(strips, colors=[(40, 40, 40)], radii=0.05, draw_order=1.0), static=True)
    centre = track.centreline
    rec.log("track/centreline", rr.LineStrips2D([centre], colors=[(120, 120, 120)], radii=0.02, draw_order=1.0),
            static=True)
    if summary:
        text = "\n".join(f"{k}: {v}" for k, v in summary.items())
        rec.log("episode", rr.TextDocument(text), static=True)

    t = np.asarray(trajectory["time"], dtype=float)
    xy = np.column_stack([trajectory["x"], trajectory["y"]])
    n = len(t)
    if n:
        times = rr.TimeColumn("time", duration=t)
        rec.send_columns("car/speed", indexes=[times], columns=rr.Scalars.columns(scalars=trajectory["speed"]))
        rec.send_columns("car/steering", indexes=[times],
                         columns=rr.Scalars.columns(scalars=trajectory["steering"]))
        every = max(1, int(np.ceil(n / _MAX_ROUTE_UPDATES)))
        for i in range(n):
            rec.set_time("time", duration=float(t[i]))
            rec.log("car/position", rr.Points2D([xy[i]], radii=0.4, colors=[(30, 90, 220)], draw_order=3.0))
            if i % every == 0 or i == n - 1:
                rec.log("car/route", rr.LineStrips2D([xy[: i + 1]], radii=0.08, colors=[(30, 90, 220)],
                                                     draw_order=2.0))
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
