# TEMP-SHIM: remove when importers are updated
"""Moved: the torso walker's robustness metrics are :mod:`walker_dp_controller.analysis.robustness.torso`."""
from .analysis.robustness.torso import *  # noqa: F401,F403
from .analysis.robustness.torso import _ge, _inward, _loose, _r  # noqa: F401
