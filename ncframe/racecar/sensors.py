"""The five network inputs, computed analytically from the car poses (compiled, in kernels.py).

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

from ..errors import SimulationError
from . import kernels
from .track import TRACK, Track

#: Front sensor range (paper units; 1.5 m at the 0.05 m scale): longer than the longest straight plus the track width.
FRONT_RANGE = 30.0
#: Side sensors' range (paper units): one track width (4 units, 0.2 m).
SIDE_RANGE = TRACK.width


class RaySensors:
    """Three range sensors (front, left, right) against the track's two edge rectangles.

    Slab method: a ray inside a rectangle leaves it at the exit distance, a ray outside enters
    it at the entry distance (if it meets it at all); the sensor reads the nearest such
    crossing, capped at the range. Rays start at the car's origin: front along the heading,
    left and right at +-90 degrees.
    """

    def __init__(self, track: Track = TRACK):
        (olo, ohi), (ilo, ihi) = track.outer, track.inner
        self._lo = np.array([olo, ilo], dtype=float)  # (box, axis)
        self._hi = np.array([ohi, ihi], dtype=float)
        self.max_range = np.array([FRONT_RANGE, SIDE_RANGE, SIDE_RANGE])

    def ranges(self, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Front/left/right ranges (k, 3) in paper units for cars at ``xy`` (k, 2) with headings (k, 2) of (cos, sin).

        The evaluator's own compiled computation (``kernels.sense`` calls the same ray), for
        figures, tools and tests.
        """
        xy = np.ascontiguousarray(xy, dtype=float)
        heading = np.ascontiguousarray(heading, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2 or heading.shape != xy.shape:
            raise SimulationError(
                f"range sensors need positions and headings of shape (k, 2) each; got {xy.shape} and {heading.shape}"
            )
        out = np.empty((len(xy), 3))
        kernels.ray_ranges(xy, heading, self._lo, self._hi, self.max_range, out)
        return out
