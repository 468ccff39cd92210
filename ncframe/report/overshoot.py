"""Overshoot after each turn: how far the car swings wide of the new straight before it settles.

The paper compares a good and a poor controller by eye ("the overshoot of the poor controller
is more than twice that of the good controller", Fig. 8/9: "the degree of overshoot when turning
and recovering to drive straight ahead") without a definition, so we fix one. After turn k of a
lap the car settles on some line along the following straight: its *settled line* is its median
lateral offset over the straight's second half (the centreline if it never got there). The
overshoot is how far the car swung *outwards* (away from the infield; every turn of the lap is
a left turn) beyond that line over the straight's first half (from the corner square's exit to
the midpoint), in paper units, 0 if it never did. Cutting the corner on the infield side is not
overshoot, nor is a steady line off the centre. Offsets are clipped at the track's edges (2 units
either side of the centreline): a car that leaves the track over the outer edge has overshot by
as much as the track allows. How far a car leaves the track is measured separately, since the clipped
overshoot cannot show it and a car that loops outside a corner does so before the straight begins: a turn's
*excursion* is the largest distance beyond the track's edge (either edge, not clipped) from the corner square's
entry to the next straight's midpoint, and the turn is flagged ``off_track`` when it is above 0. Where the car is on the lap
is read from the simulator's in-order section count (the ``section`` column of a recorded
trajectory), so a car that never made the turn is not measured on the straight after it; the
windows themselves are cut by the centreline arc length of the nearest track point.

The route is recorded once per control step (25 Hz), and a fast car crosses a window of a few units in two or
three samples; so the route is first interpolated linearly between its samples (:data:`DENSIFY` points per
interval), and every window is measured on what the car did there, however fast it went through. A window
needs one control step's worth of route (:data:`DENSIFY` points); only a car that never got that far into a
straight's second half gets the centreline as its settled line there.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..racecar.track import edge_margin

#: Points per recorded interval of the interpolated route (40 ms / 10 = 4 ms apart at the default control rate).
DENSIFY = 10


def progress(traj: dict[str, np.ndarray], track) -> np.ndarray:
    """Sections entered in order so far (0, 1, ... across laps) at every recorded instant."""
    section = np.asarray(traj["section"], dtype=float)
    if len(section) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.round(np.unwrap(section, period=track.n_sections)).astype(np.int64)


def lap_index(traj: dict[str, np.ndarray], track) -> np.ndarray:
    return np.maximum(0, progress(traj, track) // track.n_sections).astype(np.int64)


def _next_straights(track) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """For each corner: (corner point, unit direction of the straight after it, that straight's length).

    The last corner's straight runs through the start line to the first corner, so its length
    is the two centreline segments joined (2.5 + 20 = 22.5 on the paper's lap).
    """
    pts = np.asarray(track.centreline, dtype=float)
    corners = pts[1:-1]
    out = []
    for k, c in enumerate(corners):
        end = corners[k + 1] if k + 1 < len(corners) else corners[0]
        vec = end - c
        length = float(np.linalg.norm(vec))
        out.append((c, vec / length, length))
    return out


def overshoot(traj: dict[str, np.ndarray], track) -> dict[str, Any]:
    """Per turn and lap: overshoot beyond the settled line, the settled line, where the swing peaked."""
    p = progress(traj, track)
    xy = np.column_stack([traj["x"], traj["y"]]) if len(p) else np.zeros((0, 2))
    xy, p = _densify(xy, p)
    h = track.width / 2
    n, L = track.n_sections, track.section_length
    arc = track.arc_length(xy) if len(p) else np.zeros(0)
    turns = []
    if len(p):
        laps = int(p.max() // n) + 1
        for lap in range(laps):
            for k, ((corner, u, length), cs) in enumerate(zip(_next_straights(track), track.corner_s)):
                lo = lap * n + int(np.floor((cs + h) / L))  # the section holding the corner square's exit
                mid = lap * n + int(np.floor((cs + length / 2) / L))  # ... the straight's midpoint
                end = lap * n + int(np.floor((cs + length - h) / L))  # ... the next corner square's entry
                ahead = (arc - cs) % track.length  # distance past the corner along the lap
                first = (p >= lo) & (p <= mid) & (ahead >= h) & (ahead <= length / 2)
                entry = lap * n + int(np.floor((cs - h) / L))  # the section holding the corner square's entry
                at_turn = (p >= entry) & (p <= mid) & ((arc - (cs - h)) % track.length <= length / 2 + h)
                excursion = float(max(0.0, -edge_margin(track, xy[at_turn]).min())) if at_turn.any() else 0.0
                if first.sum() < DENSIFY:  # less than one control step there: the drive ended, or barely began
                    if excursion > 0.0:  # ... off the track at this corner: no overshoot, but it left the track
                        turns.append({"lap": lap + 1, "turn": k + 1, "corner": [float(corner[0]), float(corner[1])],
                                      "overshoot": None, "settled": None, "peak_lateral": None, "where": None,
                                      "excursion": excursion, "off_track": True, "complete": False})
                    continue
                second = (p >= mid) & (p <= end) & (ahead > length / 2) & (ahead <= length - h)
                lateral = _lateral(xy, corner, u)  # left of travel (+) = the infield, the lap is CCW
                settled = float(np.median(np.clip(lateral[second], -h, h))) if second.sum() >= DENSIFY else 0.0
                outward = settled - np.clip(lateral[first], -h, h)  # how far outside the settled line
                i = int(np.argmax(outward))
                turns.append({
                    "lap": lap + 1, "turn": k + 1, "corner": [float(corner[0]), float(corner[1])],
                    "overshoot": float(max(outward[i], 0.0)), "settled": settled,
                    "peak_lateral": float(lateral[first][i]),
                    "where": [float(xy[first][i, 0]), float(xy[first][i, 1])],
                    "excursion": excursion, "off_track": excursion > 0.0,
                    "complete": bool(p.max() > mid),
                })
    values = [t["overshoot"] for t in turns if t["overshoot"] is not None]
    return {
        "turns": turns,
        "n": len(values),  # turns with an overshoot (the car reached the straight after them)
        "turns_reached": len(turns),  # ... and those it left the track at without reaching that straight
        "mean": float(np.mean(values)) if values else None,
        "max": float(np.max(values)) if values else None,
        "off_track": sum(t["off_track"] for t in turns),
        "max_excursion": max((t["excursion"] for t in turns), default=None),
        "definition": "how far (paper units) the car swung outwards beyond its settled line over the first half of "
                      "the next straight, after each turn; clipped at the track's edge",
        "excursion_definition": "the largest distance (paper units) beyond the track's edge from the corner square's "
                                "entry to the next straight's midpoint, not clipped",
    }


def _densify(xy: np.ndarray, p: np.ndarray, factor: int = DENSIFY) -> tuple[np.ndarray, np.ndarray]:
    """The route interpolated linearly between its recorded samples; each new point takes the section count of
    the nearer recorded sample (a count changes between two samples, never in the middle of a window)."""
    m = len(p)
    if m < 2:
        return xy, p
    u = np.arange((m - 1) * factor + 1) / factor
    at = np.arange(m)
    dense = np.column_stack([np.interp(u, at, xy[:, 0]), np.interp(u, at, xy[:, 1])])
    return dense, p[np.rint(u).astype(np.int64)]


def _lateral(xy: np.ndarray, corner: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Signed distance of each point from the straight through ``corner`` along ``u`` (+ = left of travel)."""
    rel = xy - corner
    return u[0] * rel[:, 1] - u[1] * rel[:, 0]
