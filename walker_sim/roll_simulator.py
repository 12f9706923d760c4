# TEMP-SHIM: remove when importers are updated
"""The walker with roll's 1 ms simulator is the core bound to its hooks: :mod:`walker_sim.simulator`."""
from .simulator import Event, HipState, RollHipState, RollSimulator, Simulator  # noqa: F401
