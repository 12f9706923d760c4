# TEMP-SHIM: remove when importers are updated
"""Moved: :mod:`walker_dp_controller.problems.torso` (``torso_use`` and the claims: :mod:`.analysis.torso`)."""
from .analysis.torso import claims, torso_use  # noqa: F401
from .design import save_library  # noqa: F401
from .problems.torso import *  # noqa: F401,F403
