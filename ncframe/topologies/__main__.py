"""``python -m ncframe.topologies``: regenerate the shipped topology JSON files."""

from . import regenerate

regenerate()
