# TEMP-SHIM: remove when importers are updated
"""Moved: :mod:`walker_dp_controller.problems.torso` (and ``torso_use`` to :mod:`.analysis.torso`)."""
from .analysis.torso import claims, torso_use  # noqa: F401
from .problems.torso import *  # noqa: F401,F403
from .problems.torso import (_lookup_many, _table_map, clip_action, equilibria, refine_policies,  # noqa: F401
                             return_map, table_guesses)
