# TEMP-SHIM: remove when importers are updated
"""Moved: the roll walker's robustness metrics are :mod:`walker_dp_controller.analysis.robustness.roll`."""
from .analysis.robustness.roll import *  # noqa: F401,F403
from .analysis.robustness.roll import _inward, _most, _t  # noqa: F401
