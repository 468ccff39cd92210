"""The five network inputs, computed analytically from the car poses (vectorised over cars).

Order and scaling (documented in docs/racecar.md):

0. front distance to the next turn: range along the heading to the first track edge,
   / ``FRONT_RANGE`` (paper units), so 0..1;
1. left distance to the track edge, / ``SIDE_RANGE``, 0..1;
2. right distance to the track edge, / ``SIDE_RANGE``, 0..1;
3. actual forward speed / the robot's top speed (about -1..1);
4. actual front-wheel angle / the steering limit (-1..1, positive = left).
"""

from __future__ import annotations

import numpy as np

from .track import TRACK, Track

#: Front sensor range (paper units, 1.8 m): longer than the longest straight plus the track width.
FRONT_RANGE = 30.0
#: Side sensors' range (paper units): one track width (0.3 m).
SIDE_RANGE = TRACK.width

INPUT_LABELS = ("front_distance", "left_distance", "right_distance", "speed", "steering")
OUTPUT_LABELS = ("speed_command", "steering_command")


class RaySensors:
    """Three range sensors (front, left, right) against the track's axis-aligned edges.

    The 8 edges are pre-packed so one call is a handful of numpy operations on (k, 3, 8)
    arrays, with no Python loop over edges.
    """

    def __init__(self, track: Track = TRACK):
        (olo, ohi), (ilo, ihi) = track.outer, track.inner
        # edges perpendicular to x: at x = value, spanning y in [lo, hi]; likewise for y
        self._xv = np.array([olo[0], ohi[0], ilo[0], ihi[0]])
        self._x_span = np.array([[olo[1], ohi[1]], [olo[1], ohi[1]], [ilo[1], ihi[1]], [ilo[1], ihi[1]]])
        self._yv = np.array([olo[1], ohi[1], ilo[1], ihi[1]])
        self._y_span = np.array([[olo[0], ohi[0]], [olo[0], ohi[0]], [ilo[0], ihi[0]], [ilo[0], ihi[0]]])
        self.max_range = np.array([FRONT_RANGE, SIDE_RANGE, SIDE_RANGE])

    def distances(self, xy: np.ndarray, cos_h: np.ndarray, sin_h: np.ndarray) -> np.ndarray:
        """Front/left/right ranges (k, 3) in paper units for cars at ``xy`` (k, 2) with heading (cos, sin)."""
        # ray directions: front (c, s), left (-s, c), right (s, -c)
        dx = np.stack([cos_h, -sin_h, sin_h], axis=1)[:, :, None]  # (k, 3, 1)
        dy = np.stack([sin_h, cos_h, -cos_h], axis=1)[:, :, None]
        x = xy[:, 0, None, None]
        y = xy[:, 1, None, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = (self._xv - x) / dx  # (k, 3, 4): hits of the x = const edges
            wy = y + tx * dy
            okx = (tx > 0) & (wy >= self._x_span[:, 0]) & (wy <= self._x_span[:, 1])
            ty = (self._yv - y) / dy
            wx = x + ty * dx
            oky = (ty > 0) & (wx >= self._y_span[:, 0]) & (wx <= self._y_span[:, 1])
        t = np.concatenate([np.where(okx, tx, np.inf), np.where(oky, ty, np.inf)], axis=2)
        return np.minimum(t.min(axis=2), self.max_range)
