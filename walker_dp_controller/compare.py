# TEMP-SHIM: remove when importers are updated
"""Moved: :mod:`walker_dp_controller.analysis.compare`."""
from .analysis.compare import *  # noqa: F401,F403
from .analysis.compare import _iterate  # noqa: F401
