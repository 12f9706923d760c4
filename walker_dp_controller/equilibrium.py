# TEMP-SHIM: remove when importers are updated
"""Moved: :mod:`walker_dp_controller.problems.planar`."""
from .problems.planar import planar_equilibrium, planar_return_map  # noqa: F401
