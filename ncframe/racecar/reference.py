"""A hand-written reference controller: centre between the side sensors, brake and turn left
before the turn the front sensor sees. It shows the task is solvable and anchors calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sensors import FRONT_RANGE, SIDE_RANGE


@dataclass
class ReferenceController:
    """A :class:`ncframe.api.Policy` for ``size`` identical cars (every row gets the same rule).

    Gains are in paper units of the sensors (see docs/racecar.md); all turns of the
    counter-clockwise lap are left turns, so "turn" means steer left.
    """

    size: int = 1
    n_inputs: int = 5
    n_outputs: int = 2
    turn_distance: float = 4.8  # front range (paper units) at which the car turns left
    brake_distance: float = 10.0  # front range below which the speed target falls
    cruise: float = 0.3  # speed command on straights (fraction of top speed)
    corner: float = 0.1  # speed command in the turns
    centring_gain: float = 0.5  # steering command per paper unit off the centre
    damping: float = 0.28  # steering command per unit of actual steering (anti-wobble)
    outside: float = 0.6  # paper units right of the centreline the car keeps on straights
    committed: float = 0.12  # actual steering (fraction of full lock) that marks a turn under way
    exit_distance: float = 1.5  # front range at which a turn under way ends
    margin: float = 1.0  # paper units by which the left may read closer and still mean "the outer wall"

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        obs = np.asarray(observations, dtype=float)
        front = obs[:, 0] * FRONT_RANGE
        left = obs[:, 1] * SIDE_RANGE
        right = obs[:, 2] * SIDE_RANGE
        steer_now = obs[:, 4]
        # keep a line `outside` units right of the centre, wide for the (left) turns
        offset = (left - right) / 2 - self.outside
        steer = self.centring_gain * offset - self.damping * steer_now
        # A wall close ahead: the lap turns left only, so the inner edge is always on the left.
        # If the left side is at least as open as the right, the wall is the outer edge at a
        # turn: steer left. Otherwise the car is angled into the inner edge: steer right.
        # hysteresis: a turn under way (actual steering left) goes on until the front clears
        turning = steer_now > self.committed
        wall = (front < self.turn_distance) | (turning & (front < self.exit_distance))
        # Mid-turn the geometry can read the other way: a left turn under way (actual steering
        # already left) is carried through.
        turn = np.where((left >= right - self.margin) | turning, 1.0, -1.0)
        steer = np.where(wall, turn, steer)
        ramp = np.clip((front - self.turn_distance) / (self.brake_distance - self.turn_distance), 0.0, 1.0)
        speed = self.corner + (self.cruise - self.corner) * ramp
        return np.column_stack([speed, np.clip(steer, -1.0, 1.0)])
