# TEMP-SHIM: remove when importers are updated
"""Moved: :mod:`walker_dp_controller.problems.roll` (the claims' analysis: :mod:`.analysis.roll`)."""
from .analysis.roll import (FIG7_PITCH_RATE, alpha_check, fig7_policy, gain_vs_pitch_rate,  # noqa: F401
                            plane_fit, recovery_set, slice_at_pitch_rate)
from .design import save_library  # noqa: F401
from .problems.roll import *  # noqa: F401,F403
