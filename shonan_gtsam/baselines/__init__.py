"""Baselines the papers compare against, each returning a certified-the-same-way Result."""

from . import bcd, cycle, local, primal_dual  # noqa: F401  (sg.baselines.cycle, ...)
