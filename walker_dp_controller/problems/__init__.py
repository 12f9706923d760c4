"""DP problems: one module per walker, named by the registry (:mod:`walker_sim.walkers`).

Each module binds a walker model of :mod:`walker_sim.models` (the same code
the simulator runs) to the DP machinery; :mod:`.base` documents what a
problem module provides.  The grid resolutions of the shipped policies are
the defaults.
"""
from __future__ import annotations

from .base import PAPER_VELOCITIES, Problem
from .planar import PAPER_PLANAR_EQUILIBRIA, PlanarGridSpec, PlanarProblem


def module_of(model: str):
    """The problem module of a registered walker name."""
    import importlib
    from walker_sim import walkers
    return importlib.import_module(walkers.get(model).problem)


def standing_bodies() -> list:
    """The registered bodies that stand: those whose problem module has ``standing_spec()``."""
    from walker_sim import walkers
    bodies = dict.fromkeys(walkers.body_of(n) for n in walkers.names())
    return [b for b in bodies if hasattr(module_of(b), "standing_spec")]


def get_problem(model: str, **kwargs):
    """The DP problem of a registered walker name (``planar``, ``torso``, ``torso-vertical``, ``roll``)."""
    return module_of(model).problem(model, **kwargs)


__all__ = ["PAPER_PLANAR_EQUILIBRIA", "PAPER_VELOCITIES", "PlanarGridSpec", "PlanarProblem", "Problem",
           "get_problem", "module_of"]
