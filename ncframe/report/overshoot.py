"""Overshoot after each turn: how far the car swings off the new straight before it settles.

The paper compares a good and a poor controller by eye ("the overshoot of the poor controller
is more than twice that of the good controller") without a definition, so we fix one: after
turn k of a lap, over the first half of the following straight (from the corner square's exit
to the straight's midpoint), the overshoot is the largest distance of the car from that
straight's centreline, in paper units (the track is 4 units wide). Where the car is on the lap
is read from the simulator's in-order section count (the ``section`` column of a recorded
trajectory), so a car that never made the turn is not measured on the straight after it; the
window itself is cut by the centreline arc length of the nearest track point.
"""

from __future__ import annotations

from typing import Any

import numpy as np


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
    """Per turn and lap: overshoot, its signed value (+ = towards the infield) and where it peaked."""
    p = progress(traj, track)
    xy = np.column_stack([traj["x"], traj["y"]]) if len(p) else np.zeros((0, 2))
    h = track.width / 2
    n, L = track.n_sections, track.section_length
    arc = track.arc_length(xy) if len(p) else np.zeros(0)
    turns = []
    if len(p):
        laps = int(p.max() // n) + 1
        for lap in range(laps):
            for k, ((corner, u, length), cs) in enumerate(zip(_next_straights(track), track.corner_s)):
                lo = lap * n + int(np.floor((cs + h) / L))  # the section holding the corner square's exit
                hi = lap * n + int(np.floor((cs + length / 2) / L))  # ... the straight's midpoint
                ahead = (arc - cs) % track.length  # distance past the corner along the lap
                inside = (p >= lo) & (p <= hi) & (ahead >= h) & (ahead <= length / 2)
                if inside.sum() < 3:
                    continue
                rel = xy[inside] - corner
                lateral = u[0] * rel[:, 1] - u[1] * rel[:, 0]  # left of travel (+) = the infield, lap is CCW
                i = int(np.argmax(np.abs(lateral)))
                turns.append({
                    "lap": lap + 1, "turn": k + 1, "corner": [float(corner[0]), float(corner[1])],
                    "overshoot": float(abs(lateral[i])), "signed": float(lateral[i]),
                    "where": [float(xy[inside][i, 0]), float(xy[inside][i, 1])],
                    "complete": bool(p.max() > hi),
                })
    values = [t["overshoot"] for t in turns]
    return {
        "turns": turns,
        "n": len(values),
        "mean": float(np.mean(values)) if values else None,
        "max": float(np.max(values)) if values else None,
        "definition": "largest distance (paper units) from the next straight's centreline over its first half, "
                      "after each turn",
    }
