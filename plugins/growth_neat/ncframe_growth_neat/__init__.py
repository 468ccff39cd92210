"""ncframe-growth-neat: NEAT as an ncframe plugin, written against ncframe's public API only.

The entry point ``neat = "ncframe_growth_neat"`` (group ``ncframe``) loads this module;
its ``register_growth_strategies`` hook registers :class:`NeatEvolver`.
"""

from __future__ import annotations

from .config import NeatConfig
from .evolver import NeatEvolver
from .hooks import register_growth_strategies

__all__ = ["NeatConfig", "NeatEvolver", "register_growth_strategies"]
