"""The racecar task: the paper's three-wheeled robot on the 32-section track, in MuJoCo."""

from .reference import ReferenceController
from .simulator import DEFAULTS, RacecarSimulator
from .track import SCALE, TRACK, Track

__all__ = ["DEFAULTS", "RacecarSimulator", "ReferenceController", "SCALE", "TRACK", "Track"]
